"""The physical limit of a rest-to-rest move, and the jerk rules that approach it.

**Minimum time.** A rigid motion whose acceleration is bounded by ``A``, carrying one
mode (angular frequency w, damping z) that must be at rest at the end: by Pontryagin the
time-optimal acceleration is bang-bang, and for this fourth-order system it has three
switches (Singh and Vadali 1993 for the two-mass benchmark; Hegerfeldt 2023 in general).
The switching times solve four equations: the rigid motion ends at rest at the target,
and the mode's displacement and velocity are zero. No planner that keeps the acceleration
within ``A`` can do the move with zero residual vibration in less time.

**Jerk rules.** A jerk-limited acceleration pulse is a boxcar of the jerk time T_j
convolved with a step pair T_j + T_a apart, so its residual vibration on an undamped mode
vanishes when ``T_j`` or ``T_j + T_a`` is a whole number of periods. Eq. (6), J = A/T_m,
is the first case when a_max is reached; :func:`exact_jerk` finds the largest jerk (the
shortest move) meeting either case for the move actually planned.

**The mode that rings.** Eq. (6) uses the free two-mass frequency. Under acceleration
feedback (or a stiff cascade) the motor is held to its reference, and the load rings
against it: :func:`closed_loop_mode` finds the lightly damped pole of the sampled closed
loop.
"""

from __future__ import annotations

from ..boundary import checked, checked_fields

import functools
import math
from dataclasses import dataclass

import numpy as np

from ..errors import PlanningError
from ..validation import positive, positive_or_inf, square_matrix
from .move import Move, plan_move


@dataclass(frozen=True)
class MinimumTimeMove:
    """The time-optimal bang-bang acceleration: +A from 0, then the sign flips at each of
    ``switch_times`` [s]; it ends at ``duration`` [s]."""

    distance: float
    acceleration: float
    switch_times: tuple[float, float, float]
    duration: float
    peak_velocity: float

    def acceleration_at(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        flips = np.searchsorted(np.asarray(self.switch_times), t, side="right")
        sign = np.where(flips % 2 == 0, 1.0, -1.0) * math.copysign(1.0, self.distance)
        return np.where((t >= 0) & (t < self.duration), sign * self.acceleration, 0.0)


def _conditions(times, distance, a, w, z):
    s1, s2, s3, end = times
    jumps = np.array([a, -2 * a, 2 * a, -2 * a, a])  # acceleration steps at 0, s1, s2, s3, T
    at = np.array([0.0, s1, s2, s3, end])
    # rigid motion: velocity and position at T from the acceleration steps
    velocity = float(np.sum(jumps[:-1] * (end - at[:-1])))
    position = float(np.sum(jumps[:-1] * (end - at[:-1]) ** 2 / 2))
    # the mode y'' + 2 z w y' + w^2 y = -a(t): zero displacement and velocity at T
    wd = w * math.sqrt(1 - z * z)
    tau = end - at
    decay = np.exp(-z * w * tau)
    y = np.sum(jumps * (1 - decay * (np.cos(wd * tau) + z * w / wd * np.sin(wd * tau)))) / w**2
    v = np.sum(jumps * decay * np.sin(wd * tau)) / wd
    return [velocity, position - abs(distance), y * w, v]


@checked(PlanningError)
def minimum_time_move(distance: float, acceleration: float, omega: float,
                      damping: float = 0.0) -> MinimumTimeMove:
    """The shortest rest-to-rest move over ``distance`` [m] with ``|acceleration| <= A``
    [m/s^2] that leaves a mode of ``omega`` [rad/s] and ``damping`` at rest."""
    d = abs(positive("distance", abs(distance), PlanningError)) if distance != 0 else 0.0
    if d == 0.0:
        raise PlanningError("distance", distance, "must be non-zero")
    a = positive("acceleration", acceleration, PlanningError)
    w = positive("omega", omega, PlanningError)
    if not 1e-6 <= w <= 1e7:
        raise PlanningError("omega", omega, "must be a mode in [1e-6, 1e7] rad/s")
    z = float(damping)
    if not 0.0 <= z < 1.0:
        raise PlanningError("damping", damping, "must be in [0, 1)")
    s1, s2, s3, end = _minimum_time_switches(d, a, w, z)
    peak = a * s1  # the velocity at the first switch is the largest
    return MinimumTimeMove(distance=float(distance), acceleration=a, switch_times=(s1, s2, s3),
                           duration=end, peak_velocity=peak)


@functools.lru_cache(maxsize=256)
def _minimum_time_switches(d: float, a: float, w: float, z: float):
    """The switches and the end of the shortest move (pure, so cached: a calibration asks
    for the same mode once per objective and per report)."""
    import scipy.optimize  # here, not at import: issue 24, item 1
    bang = 2.0 * math.sqrt(d / a)  # the rigid bang-bang: a lower bound of the answer
    best = None
    # multi-start over the final time (from the rigid bang-bang up to three periods more)
    # and the first switch, keeping the shortest valid solution
    period = 2 * math.pi / w
    for guess_end in bang + np.arange(0.05, 3.0, 0.1) * period:
        for first in (0.15, 0.25, 0.35, 0.45):
            guess = np.array([first * guess_end, 0.5 * guess_end, (1 - first) * guess_end,
                              guess_end])
            solution, info, status, _ = scipy.optimize.fsolve(
                _conditions, guess, args=(d, a, w, z), full_output=True, xtol=1e-14)
            s1, s2, s3, end = solution
            ok = (status == 1 and 0 < s1 < s2 < s3 < end and end >= bang * (1 - 1e-9)
                  and np.max(np.abs(_conditions(solution, d, a, w, z))) < 1e-9 * max(1.0, d))
            if ok and (best is None or end < best[3]):
                best = solution
    if best is None:
        raise PlanningError("omega", w, "no three-switch minimum-time move found")
    return tuple(float(x) for x in best)


@checked(PlanningError)
def exact_jerk(distance: float, v_max: float, a_max: float, omega: float,
               j_max: float = math.inf) -> tuple[float, Move]:
    """The largest jerk (up to ``j_max``) for which the planned move leaves no vibration on
    an undamped mode of ``omega`` [rad/s]: its jerk time, or its jerk time plus its
    constant-acceleration time, is a whole number of periods. Returns (jerk, move)."""
    w = positive("omega", omega, PlanningError)
    if not 1e-6 <= w <= 1e7:
        raise PlanningError("omega", omega, "must be a mode in [1e-6, 1e7] rad/s")
    cap = positive_or_inf("j_max", j_max, PlanningError)
    plan_move(distance, v_max, a_max)  # the move's own checks, before the search
    period = 2 * math.pi / w
    import scipy.optimize  # here, not at import: issue 24, item 1

    def timings(j):
        move = plan_move(distance, v_max, a_max, j)
        return move.durations[0], move.durations[0] + move.durations[1]

    # J from tiny (long ramps) to the cap; both timings decrease with J
    high = cap if math.isfinite(cap) else a_max / (1e-4 * period)
    # small jerks give long ramps: low enough for a ramp of a period even on short moves
    low = min(a_max / (20 * period), abs(distance) / (16 * period**3))
    grid = np.geomspace(low, high, 400)
    best = None
    for which in (0, 1):
        values = np.array([timings(j)[which] / period for j in grid])
        for n in range(1, int(values.max()) + 1):
            f = values - n
            for k in np.flatnonzero(np.sign(f[:-1]) * np.sign(f[1:]) <= 0):
                root = scipy.optimize.brentq(lambda j: timings(j)[which] / period - n,
                                             grid[k], grid[k + 1], xtol=1e-12, rtol=1e-13)
                if best is None or root > best:
                    best = root
    if best is None:
        raise PlanningError("omega", omega, "no jerk up to j_max cancels this mode")
    return best, plan_move(distance, v_max, a_max, best)


@checked(PlanningError)
def closed_loop_mode(a_closed: np.ndarray, period: float) -> tuple[float, float]:
    """The least damped oscillatory pole of a sampled closed loop ``z+ = A_cl z``:
    its undamped angular frequency [rad/s] and damping ratio (from s = ln(lambda) / Ts)."""
    ts = positive("period", period, PlanningError)
    eigenvalues = np.linalg.eigvals(square_matrix("a_closed", a_closed, PlanningError))
    s = np.log(eigenvalues.astype(complex)) / ts
    oscillatory = s[(np.abs(s.imag) > 1e-6) & (np.abs(s.imag) < math.pi / ts * 0.999)]
    if oscillatory.size == 0:
        raise PlanningError("a_closed", "no oscillatory pole", "the loop has no mode to shape")
    zeta = -oscillatory.real / np.abs(oscillatory)
    k = int(np.argmin(zeta))
    return float(np.abs(oscillatory[k])), float(zeta[k])
