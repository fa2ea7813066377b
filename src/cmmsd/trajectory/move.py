"""Time-optimal jerk-limited rest-to-rest moves (the trapezoidal acceleration of Fig. 4).

The move is piecewise-constant jerk: up to seven phases (jerk up, constant acceleration,
jerk down, cruise, and the mirror image). With ``j_max = inf`` the jerk phases vanish and
the profile is the bang-bang acceleration of Fig. 4's limit case; the acceleration then
steps at the phase boundaries, which is why every phase stores its own initial
acceleration.
"""

from __future__ import annotations

from ..boundary import checked, checked_fields

import math
from dataclasses import dataclass

import numpy as np

from ..errors import PlanningError
from ..validation import finite_float, positive, positive_or_inf


@checked_fields(PlanningError)
@dataclass(frozen=True)
class Move:
    """A planned rest-to-rest move starting at ``t = 0`` from position ``start``.

    Attributes:
        start: initial position [m].
        distance: signed displacement [m].
        v_max, a_max, j_max: the limits it was planned with [m/s, m/s^2, m/s^3].
        durations: duration of each phase [s] (zero-length phases are kept, so the
            table always has seven rows: jerk+, accel, jerk-, cruise, jerk-, decel, jerk+).
        jerks: jerk in each phase [m/s^3] (0 in the phases of a bang-bang profile).
        start_accelerations: acceleration at the start of each phase [m/s^2].
    """

    start: float
    distance: float
    v_max: float
    a_max: float
    j_max: float
    durations: tuple[float, ...]
    jerks: tuple[float, ...]
    start_accelerations: tuple[float, ...]

    @property
    def duration(self) -> float:
        """Total duration of the move [s]."""
        return float(sum(self.durations))

    def stretched(self, factor: float) -> "Move":
        """The same profile run ``factor`` (>= 1) times slower: phase durations times the
        factor, accelerations over its square, jerks over its cube. It is the time-optimal
        move for the limits ``v/f, a/f^2, j/f^3`` and lasts exactly ``factor * duration``."""
        f = finite_float("factor", factor, PlanningError)
        if f < 1.0:
            raise PlanningError("factor", factor, "must be >= 1 (a stretch, not a squeeze)")
        # divide step by step: f**3 may overflow where a / f / f / f merely underflows
        return Move(start=self.start, distance=self.distance, v_max=self.v_max / f,
                    a_max=self.a_max / f / f, j_max=self.j_max / f / f / f,
                    durations=tuple(d * f for d in self.durations),
                    jerks=tuple(j / f / f / f for j in self.jerks),
                    start_accelerations=tuple(a / f / f for a in self.start_accelerations))

    def end_state(self) -> tuple[float, float, float]:
        """Position, velocity and acceleration at the end of the last phase, from the
        phase polynomials themselves (not the rest value returned after the move)."""
        p, v, a = self._phase_initial_states()
        d, j = self.durations[-1], self.jerks[-1]
        return (float(p[-1] + v[-1] * d + a[-1] * d * d / 2.0 + j * d**3 / 6.0),
                float(v[-1] + a[-1] * d + j * d * d / 2.0),
                float(a[-1] + j * d))

    @property
    def target(self) -> float:
        return self.start + self.distance

    @property
    def phase_starts(self) -> np.ndarray:
        """Start time of each phase [s]."""
        return np.concatenate(([0.0], np.cumsum(self.durations)[:-1]))

    @property
    def deceleration_start(self) -> float:
        """When the stop stage begins: the end of the cruise phase [s]."""
        return float(sum(self.durations[:4]))

    def phase_table(self) -> list[dict[str, float]]:
        """Rows ``{start, duration, jerk, position, velocity, acceleration}`` (initial values)."""
        p, v, a = self._phase_initial_states()
        return [
            {"start": float(s), "duration": float(d), "jerk": float(j),
             "position": float(pi), "velocity": float(vi), "acceleration": float(ai)}
            for s, d, j, pi, vi, ai in zip(self.phase_starts, self.durations, self.jerks, p, v, a)
        ]

    def _phase_initial_states(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = len(self.durations)
        p = np.empty(n)
        v = np.empty(n)
        a = np.asarray(self.start_accelerations, dtype=float)
        pos, vel = self.start, 0.0
        for i, (d, j) in enumerate(zip(self.durations, self.jerks)):
            p[i], v[i] = pos, vel
            pos = pos + vel * d + a[i] * d * d / 2.0 + j * d**3 / 6.0
            vel = vel + a[i] * d + j * d * d / 2.0
        return p, v, a

    def at(self, times: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Exact position, velocity, acceleration and jerk at ``times`` [s].

        Before 0 the move rests at ``start``; after ``duration`` at ``target``. The
        jerk of a bang-bang profile is reported as 0 (its impulses are not samples).
        """
        t = np.atleast_1d(np.asarray(times, dtype=float))
        p0, v0, a0 = self._phase_initial_states()
        starts = self.phase_starts
        index = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(starts) - 1)
        tau = np.clip(t - starts[index], 0.0, np.asarray(self.durations)[index])
        jerk = np.asarray(self.jerks)[index]
        position = p0[index] + v0[index] * tau + a0[index] * tau**2 / 2.0 + jerk * tau**3 / 6.0
        velocity = v0[index] + a0[index] * tau + jerk * tau**2 / 2.0
        acceleration = a0[index] + jerk * tau
        before, after = t < 0.0, t >= self.duration
        position = np.where(before, self.start, np.where(after, self.target, position))
        velocity = np.where(before | after, 0.0, velocity)
        acceleration = np.where(before | after, 0.0, acceleration)
        jerk = np.where(before | after, 0.0, jerk)
        return position, velocity, acceleration, jerk

    def segments(self, start_time: float = 0.0) -> np.ndarray:
        """``(8, 5)`` rows ``(start time, p0, v0, a0, jerk)``: the seven phases, then rest
        at the target. This is the form the compiled simulator evaluates."""
        p, v, a = self._phase_initial_states()
        rows = np.column_stack((start_time + self.phase_starts, p, v, a, self.jerks))
        rest = np.array([[start_time + self.duration, self.target, 0.0, 0.0, 0.0]])
        return np.vstack((rows, rest))

    def sample(self, period: float, n_samples: int) -> tuple[np.ndarray, ...]:
        """``(t, p, v, a)`` on ``t_k = k * period`` for ``k = 0 .. n_samples-1``."""
        period = positive("period", period, PlanningError)
        t = np.arange(n_samples) * period  # computed from k, never accumulated
        p, v, a, _ = self.at(t)
        return t, p, v, a


@checked(PlanningError)
def plan_move(distance: float, v_max: float, a_max: float, j_max: float = math.inf,
              start: float = 0.0) -> Move:
    """The time-optimal rest-to-rest move over ``distance`` [m] within the limits.

    Args:
        distance: signed displacement [m], non-zero.
        v_max: velocity limit [m/s], > 0.
        a_max: acceleration limit [m/s^2], > 0.
        j_max: jerk limit [m/s^3], > 0; ``inf`` gives the bang-bang acceleration profile.
        start: initial position [m].
    """
    try:
        return _plan_move(distance, v_max, a_max, j_max, start)
    except (OverflowError, ZeroDivisionError):  # limits so extreme the phases overflow
        raise PlanningError("(distance, v_max, a_max, j_max)", (distance, v_max, a_max, j_max),
                            "are too far apart in scale for a move (a phase overflows)") from None


def _plan_move(distance, v_max, a_max, j_max, start) -> Move:
    d = finite_float("distance", distance, PlanningError)
    if d == 0.0:
        raise PlanningError("distance", distance, "must be non-zero")
    v = positive("v_max", v_max, PlanningError)
    a = positive("a_max", a_max, PlanningError)
    j = positive_or_inf("j_max", j_max, PlanningError)
    start = finite_float("start", start, PlanningError)
    length = abs(d)
    sign = 1.0 if d > 0 else -1.0

    if math.isinf(j):
        t_jerk = 0.0
        if v * v / a <= length:  # v_max reached: trapezoidal velocity
            t_acc, peak = v / a, v
        else:  # triangular velocity
            peak = math.sqrt(length * a)
            t_acc = peak / a
        t_cruise = (length - peak * t_acc) / peak if peak == v else 0.0
        a_peak = a
    else:
        # Accelerating from rest to velocity w with limits (a, j): if w >= a^2/j the
        # acceleration saturates, ramp time a/j and constant time w/a - a/j; otherwise a
        # triangle of ramp time sqrt(w/j). Either way it covers w * (total accel time) / 2.
        def accel_phase(w: float) -> tuple[float, float]:
            if w * j >= a * a:
                return a / j, w / a - a / j
            return math.sqrt(w / j), 0.0

        t_jerk, t_acc = accel_phase(v)
        if v * (2.0 * t_jerk + t_acc) <= length:
            peak = v
        elif length * j * j >= 2.0 * a**3:  # a_max still reached: D = w (w/a + a/j)
            peak = 0.5 * a * (-a / j + math.sqrt(a * a / (j * j) + 4.0 * length / a))
        else:  # neither limit reached: D = 2 w sqrt(w/j), w = (D/2)^(2/3) j^(1/3)
            peak = (length / 2.0) ** (2.0 / 3.0) * j ** (1.0 / 3.0)  # no underflow of D^2
        t_jerk, t_acc = accel_phase(peak)
        t_acc = max(t_acc, 0.0)
        t_cruise = (max((length - peak * (2.0 * t_jerk + t_acc)) / peak, 0.0)
                    if peak == v else 0.0)
        a_peak = j * t_jerk

    durations = (t_jerk, t_acc, t_jerk, t_cruise, t_jerk, t_acc, t_jerk)
    if math.isinf(j):
        jerks = (0.0,) * 7
        # phases 2 and 6 carry the constant acceleration; the jerk phases have zero length
        accels = (0.0, a, 0.0, 0.0, 0.0, -a, 0.0)
    else:
        jerks = (j, 0.0, -j, 0.0, -j, 0.0, j)
        accels = (0.0, a_peak, a_peak, 0.0, 0.0, -a_peak, -a_peak)
    return Move(
        start=start, distance=d, v_max=v, a_max=a, j_max=j,
        durations=tuple(float(x) for x in durations),
        jerks=tuple(sign * x for x in jerks),
        start_accelerations=tuple(sign * x for x in accels),
    )
