"""Input shapers: impulse sequences convolved with the planned move.

A shaper is data: amplitudes that sum to 1 and increasing times, checked once. For a mode
of angular frequency w and damping ratio z, an impulse sequence leaves the percentage
residual vibration (Singer and Seering 1990)::

    V(w, z) = exp(-z w t_n) |sum_i A_i exp((z w + j w_d) t_i)|,   w_d = w sqrt(1 - z^2),

relative to an unshaped step: the shaped vibration amplitude at the last impulse over
the unshaped step's amplitude right after the step. The designs here follow from their constraints in the
literature and are derived in this module, not copied:

- ZV, ZVD, ZVDD (Singer and Seering; Singhose): V = 0 at the design point, with zero
  first (ZVD) and second (ZVDD) derivatives against frequency. Impulses every half damped
  period with binomial weights of K = exp(-z pi / sqrt(1 - z^2)), exactly.
- MZV (Singhose's "modified ZV"): three impulses 3/8 of a damped period apart, the
  amplitudes solved from V = 0 at the design point; shorter than ZVD (0.75 periods against
  1), more robust than ZV.
- EI, 2-hump EI, 3-hump EI (Singhose, Seering and Singer 1997): V rises to the tolerance
  ``V_tol`` on one, two or three humps around the design frequency rather than staying at
  0, which widens the band where V <= V_tol. The undamped closed forms are used; with
  damping, the impulses are placed at the damped period and weighted by exp(-z w t_i).
  That weighting turns the damped problem *at the design frequency* into the undamped
  one, so V there is what the undamped design has there (0 for the 2-hump EI); the other
  zeros of the undamped design do not survive: they become shallow minima (measured: V
  0.15-0.8 % at damping 0.02, 0.5-3.8 % at 0.1; ``tests/reference/test_shapers.py``).
  Damping also lowers the humps, so by default (``ei_definition="cmmsd"``) the undamped
  tolerance is re-solved until the highest hump is exactly ``V_tol``. Klipper keeps the
  undamped tolerance (its humps stay below ``V_tol``): ``ei_definition="klipper"`` gives
  its definition, to compare like with like.

A jerk-limited acceleration ramp of duration T_r is the bang-bang profile convolved with
a boxcar of that length: :class:`JerkRamp` gives its residual vibration, eq. (5) when
z = 0.
"""

from __future__ import annotations

from ..boundary import checked, checked_fields

import enum
import math
from dataclasses import dataclass

import numpy as np

from ..errors import PlanningError
from ..validation import finite_float, positive, real_array
from .move import Move


EI_MAX_DAMPING = 0.2


class ShaperKind(enum.Enum):
    ZV = "zv"
    ZVD = "zvd"
    ZVDD = "zvdd"
    MZV = "mzv"
    EI = "ei"
    EI2 = "2hump_ei"
    EI3 = "3hump_ei"


@checked_fields(PlanningError)
@dataclass(frozen=True)
class Shaper:
    """An impulse sequence: ``amplitudes`` (sum 1, each > 0) at ``times`` [s] (from 0,
    increasing). ``name`` says what it was designed as."""

    amplitudes: tuple[float, ...]
    times: tuple[float, ...]
    name: str = "custom"

    def __post_init__(self) -> None:
        amplitudes = tuple(finite_float(f"amplitudes[{i}]", a, PlanningError)
                           for i, a in enumerate(self.amplitudes))
        times = tuple(finite_float(f"times[{i}]", t, PlanningError)
                      for i, t in enumerate(self.times))
        if not amplitudes or len(amplitudes) != len(times):
            raise PlanningError("times", times, f"must have one time per amplitude "
                                f"({len(amplitudes)})")
        if abs(sum(amplitudes) - 1.0) > 1e-12:
            raise PlanningError("amplitudes", amplitudes, "must sum to 1")
        if any(a <= 0.0 for a in amplitudes):
            raise PlanningError("amplitudes", amplitudes, "must all be > 0 (no negative impulses)")
        if times[0] != 0.0 or any(b <= a for a, b in zip(times, times[1:])):
            raise PlanningError("times", times, "must start at 0 and increase strictly")
        object.__setattr__(self, "amplitudes", amplitudes)
        object.__setattr__(self, "times", times)

    @property
    def duration(self) -> float:
        """Time from the first to the last impulse [s]: what the shaper adds to a move."""
        return self.times[-1]

    def __mul__(self, other: "Shaper") -> "Shaper":
        """Convolution: a shaper for the modes of both (N > 2 chains)."""
        if not isinstance(other, Shaper):
            return NotImplemented
        impulses: dict[float, float] = {}
        for a1, t1 in zip(self.amplitudes, self.times):
            for a2, t2 in zip(other.amplitudes, other.times):
                key = round(t1 + t2, 15)
                impulses[key] = impulses.get(key, 0.0) + a1 * a2
        times = sorted(impulses)
        amplitudes = np.array([impulses[t] for t in times])
        amplitudes /= amplitudes.sum()
        return Shaper(tuple(amplitudes), tuple(times), f"{self.name}*{other.name}")


@checked_fields(PlanningError)
@dataclass(frozen=True)
class JerkRamp:
    """The acceleration ramp of a jerk-limited move, a boxcar of ``duration`` = A/J [s]."""

    duration: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "duration", finite_float("duration", self.duration,
                                                          PlanningError))
        if self.duration < 0.0:
            raise PlanningError("duration", self.duration, "must be >= 0 s")


def _check_mode(frequency: float, damping: float) -> tuple[float, float]:
    f = positive("frequency", frequency, PlanningError)
    z = finite_float("damping", damping, PlanningError)
    if not 0.0 <= z < 1.0:
        raise PlanningError("damping", damping, "must be in [0, 1)")
    return f, z


EI_DEFINITIONS = ("cmmsd", "klipper")


@checked(PlanningError)
def design_shaper(kind: ShaperKind | str, frequency: float, damping: float = 0.0,
                  tolerance: float = 0.05, ei_definition: str = "cmmsd") -> Shaper:
    """Design a shaper for one mode.

    Args:
        kind: a :class:`ShaperKind` or its value ("zv", "zvd", "zvdd", "mzv", "ei",
            "2hump_ei", "3hump_ei").
        frequency: the mode's undamped natural frequency [Hz], > 0.
        damping: its damping ratio, in [0, 1).
        tolerance: V_tol of the EI family (fraction, in (0, 1)).
        ei_definition: "cmmsd" (the highest hump re-solved to exactly ``tolerance`` with
            damping) or "klipper" (the undamped tolerance kept; humps lower).
    """
    if ei_definition not in EI_DEFINITIONS:
        raise PlanningError("ei_definition", ei_definition, f"must be one of {EI_DEFINITIONS}")
    try:
        kind = ShaperKind(kind)
    except ValueError:
        raise PlanningError("kind", kind, "must be one of "
                            + ", ".join(k.value for k in ShaperKind)) from None
    f, z = _check_mode(frequency, damping)
    w = 2.0 * math.pi * f
    wd = w * math.sqrt(1.0 - z * z)
    half = math.pi / wd  # half a damped period
    k = math.exp(-z * math.pi / math.sqrt(1.0 - z * z))
    if kind in (ShaperKind.ZV, ShaperKind.ZVD, ShaperKind.ZVDD):
        order = {ShaperKind.ZV: 1, ShaperKind.ZVD: 2, ShaperKind.ZVDD: 3}[kind]
        weights = np.array([math.comb(order, i) * k**i for i in range(order + 1)])
        return Shaper(tuple(weights / weights.sum()),
                      tuple(i * half for i in range(order + 1)), kind.value)
    if kind is ShaperKind.MZV:
        # three impulses 3/8 of a damped period apart: solve sum A = 1 and V(w) = 0
        step = 0.75 * half
        times = np.array([0.0, step, 2 * step])
        decay = np.exp(z * w * times)
        matrix = np.vstack((np.ones(3), decay * np.cos(wd * times), decay * np.sin(wd * times)))
        amplitudes = np.linalg.solve(matrix, np.array([1.0, 0.0, 0.0]))
        return Shaper(tuple(amplitudes / amplitudes.sum()), tuple(times), kind.value)
    v = positive("tolerance", tolerance, PlanningError)
    if v >= 1.0:
        raise PlanningError("tolerance", tolerance, "must be in (0, 1)")
    if z > EI_MAX_DAMPING:
        raise PlanningError("damping", damping, f"must be <= {EI_MAX_DAMPING} for the EI "
                            "shapers (their humps merge beyond); use ZVD or ZVDD")
    humps = {ShaperKind.EI: 1, ShaperKind.EI2: 2, ShaperKind.EI3: 3}[kind]
    times = tuple(i * half for i in range(humps + 2))

    def damped(v_undamped: float) -> Shaper:
        base = _undamped_ei(humps, v_undamped)
        weighted = base * np.exp(-z * w * np.asarray(times))
        return Shaper(tuple(weighted / weighted.sum()), times, kind.value)

    if z == 0.0 or ei_definition == "klipper":
        return damped(v)
    import scipy.optimize  # here, not at import: issue 24, item 1

    def excess(v_undamped: float) -> float:
        return hump_height(damped(v_undamped), f, z) - v

    # damping lowers the humps, so the undamped tolerance that gives V_tol lies above it
    low, high = v, min(0.49, 2.0 * v)
    while excess(high) < 0.0:
        if high >= 0.49:
            raise PlanningError("tolerance", tolerance, f"cannot be met by a {kind.value} "
                                f"shaper at damping {z}; use a smaller tolerance")
        low, high = high, min(0.49, 2.0 * high)
    if not excess(low) < 0.0:  # damping should lower the humps; hostile values may not
        raise PlanningError("(frequency, damping, tolerance)", (frequency, damping, tolerance),
                            f"do not bracket the {kind.value} shaper's tolerance; use a "
                            "frequency and damping of a real mode")
    v_undamped = scipy.optimize.brentq(excess, low, high, xtol=1e-15, rtol=1e-14)
    return damped(v_undamped)


def hump_height(shaper: Shaper, frequency: float, damping: float = 0.0) -> float:
    """The highest local maximum of V below 0.5 within +-60 % of ``frequency`` [Hz]: the
    humps of an EI-family shaper (V at the design point if V has no hump there)."""
    import scipy.optimize  # here, not at import: issue 24, item 1
    ratio = np.linspace(0.4, 1.6, 12001)
    v = residual_vibration(shaper, ratio * frequency, damping)
    interior = (v[1:-1] > v[:-2]) & (v[1:-1] >= v[2:]) & (v[1:-1] < 0.5)
    if not np.any(interior):
        return float(residual_vibration(shaper, frequency, damping))
    index = 1 + np.flatnonzero(interior)
    # refine each hump with a bounded scalar search around its grid point
    best = 0.0
    for i in index:
        result = scipy.optimize.minimize_scalar(
            lambda r: -float(residual_vibration(shaper, r * frequency, damping)),
            bounds=(ratio[i - 1], ratio[i + 1]), method="bounded",
            options={"xatol": 1e-12})
        best = max(best, -result.fun)
    return float(best)


def _undamped_ei(humps: int, v: float) -> np.ndarray:
    if humps == 1:
        return np.array([(1 + v) / 4, (1 - v) / 2, (1 + v) / 4])
    if humps == 2:
        x = (v * v * (math.sqrt(1 - v * v) + 1)) ** (1.0 / 3.0)
        a1 = (3 * x * x + 2 * x + 3 * v * v) / (16 * x)
        return np.array([a1, 0.5 - a1, 0.5 - a1, a1])
    a1 = (1 + 3 * v + 2 * math.sqrt(2 * v * (v + 1))) / 16
    a2 = (1 - v) / 4
    return np.array([a1, a2, 1 - 2 * (a1 + a2), a2, a1])


@checked(PlanningError)
def residual_vibration(shaper: Shaper | JerkRamp, frequencies, damping=0.0) -> np.ndarray:
    """Percentage residual vibration (as a fraction of the unshaped step's) of a mode at
    ``frequencies`` [Hz] with ``damping`` (broadcast together), vectorised."""
    f = real_array("frequencies", frequencies, PlanningError)
    z = real_array("damping", damping, PlanningError)
    try:
        np.broadcast(f, z)
    except ValueError:
        raise PlanningError("damping", f"shape {z.shape}", f"must broadcast with the "
                            f"frequencies' shape {f.shape}") from None
    if f.size == 0:
        raise PlanningError("frequencies", frequencies, "must hold at least one frequency")
    if np.any(~(f > 0)) or not np.all(np.isfinite(f)):
        raise PlanningError("frequencies", frequencies, "must all be finite and > 0 Hz")
    if np.any((z < 0) | (z >= 1)) or not np.all(np.isfinite(z)):
        raise PlanningError("damping", damping, "must be in [0, 1)")
    w = 2.0 * np.pi * f
    wd = w * np.sqrt(1.0 - z * z)
    if isinstance(shaper, JerkRamp):
        tr = shaper.duration
        if tr == 0.0:
            return np.ones(np.broadcast(f, z).shape)
        s = z * w + 1j * wd
        return np.abs(np.exp(-z * w * tr) * np.expm1(s * tr) / (s * tr))
    t = np.asarray(shaper.times)
    a = np.asarray(shaper.amplitudes)
    w_, wd_, z_ = (np.asarray(x)[..., None] for x in np.broadcast_arrays(w, wd, z))
    terms = a * np.exp(z_ * w_ * (t - t[-1])) * np.exp(1j * wd_ * t)
    return np.abs(terms.sum(axis=-1))


@checked(PlanningError)
def worst_residual_vibration(shaper: Shaper | JerkRamp, frequencies, damping_range,
                             n_damping: int = 21) -> np.ndarray:
    """The largest residual vibration at each frequency [Hz] over damping ratios spread
    evenly across ``damping_range = (low, high)`` (for an uncertain damping)."""
    try:
        shape = np.shape(damping_range)
    except (ValueError, TypeError):  # a ragged nest
        shape = ()
    if isinstance(damping_range, (str, bytes, dict)) or shape != (2,):
        raise PlanningError("damping_range", damping_range, "must be (low, high)")
    low, high = (finite_float("damping_range[0]", damping_range[0], PlanningError),
                 finite_float("damping_range[1]", damping_range[1], PlanningError))
    if isinstance(n_damping, bool) or not isinstance(n_damping, int) \
            or not 1 <= n_damping <= 10_000:
        raise PlanningError("n_damping", n_damping, "must be an integer in [1, 10000]")
    if not 0.0 <= low <= high < 1.0:
        raise PlanningError("damping_range", damping_range, "must satisfy 0 <= low <= high < 1")
    dampings = np.linspace(low, high, n_damping)
    f = real_array("frequencies", frequencies, PlanningError)
    return residual_vibration(shaper, f[..., None], dampings).max(axis=-1)


@checked(PlanningError)
def insensitivity(shaper: Shaper, frequency: float, damping: float = 0.0,
                  tolerance: float = 0.05) -> float:
    """Width of the frequency band around ``frequency`` [Hz] (continuous with it) where the
    residual vibration stays at or below ``tolerance``, as a fraction of ``frequency``."""
    f, z = _check_mode(frequency, damping)
    ratio = np.linspace(0.2, 1.8, 16001)
    inside = residual_vibration(shaper, ratio * f, z) <= tolerance * (1 + 1e-9)
    centre = int(np.argmin(np.abs(ratio - 1.0)))
    if not inside[centre]:
        return 0.0
    lo = centre
    while lo > 0 and inside[lo - 1]:
        lo -= 1
    hi = centre
    while hi < ratio.size - 1 and inside[hi + 1]:
        hi += 1
    return float(ratio[hi] - ratio[lo])


@checked_fields(PlanningError)
@dataclass(frozen=True)
class ShapedMove:
    """A move convolved exactly with a shaper: ``sum_i A_i move(t - t_i)``. Its velocity,
    acceleration and jerk stay within the move's limits (a convex combination), it ends at
    the same target at rest, ``shaper.duration`` later."""

    move: Move
    shaper: Shaper

    @property
    def start(self) -> float:
        return self.move.start

    @property
    def target(self) -> float:
        return self.move.target

    @property
    def duration(self) -> float:
        return self.move.duration + self.shaper.duration

    @property
    def deceleration_start(self) -> float:
        """When the first copy starts to decelerate: the stop stage begins [s]."""
        return self.move.deceleration_start

    def at(self, times):
        t = np.atleast_1d(np.asarray(times, dtype=float))
        out = [np.zeros(t.shape) for _ in range(4)]
        for a, ti in zip(self.shaper.amplitudes, self.shaper.times):
            for acc, part in zip(out, self.move.at(t - ti)):
                acc += a * part
        return tuple(out)

    def segments(self, start_time: float = 0.0) -> np.ndarray:
        """Rows ``(start, p0, v0, a0, jerk)``: the sum of shifted moves is again a
        piecewise-constant-jerk profile, cut at every phase boundary of every copy."""
        starts = self.move.phase_starts
        cuts = np.unique(np.concatenate(
            [starts + ti for ti in self.shaper.times]
            + [[ti + self.move.duration] for ti in self.shaper.times]))
        rows = []
        for i, cut in enumerate(cuts[:-1]):
            # evaluate inside the piece, never on a boundary (where a copy's phase is
            # ambiguous to an ulp), and run its cubic back to the cut
            mid = 0.5 * (cut + cuts[i + 1])
            p, v, a, j = (x[0] for x in self.at(np.array([mid])))
            tau = cut - mid
            rows.append((start_time + cut, p + v * tau + a * tau**2 / 2 + j * tau**3 / 6,
                         v + a * tau + j * tau**2 / 2, a + j * tau, j))
        rows.append((start_time + cuts[-1], self.target, 0.0, 0.0, 0.0))
        table = np.array(rows)
        table[-1, 2:] = 0.0  # at rest after the last copy ends
        table[-1, 1] = self.target
        return table


@checked(PlanningError)
def shape_move(move: Move, shaper: Shaper, max_duration: float | None = None) -> ShapedMove:
    """Convolve ``move`` with ``shaper``; refuse it if the result would outlast
    ``max_duration`` [s] (for example the time a cycle allows)."""
    if max_duration is not None:
        limit = positive("max_duration", max_duration, PlanningError)
        if move.duration + shaper.duration > limit:
            raise PlanningError("shaper.duration", shaper.duration,
                                f"is longer than the move allows: {move.duration:.6g} s + "
                                f"{shaper.duration:.6g} s > max_duration = {limit:.6g} s")
    return ShapedMove(move, shaper)
