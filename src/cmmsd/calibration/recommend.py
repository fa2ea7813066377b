"""From a measured spectrum to a tuned move: every shaper family and the jerk-limited
move, each tuned to the measured spectrum, compared, and one recommended.

**Remaining vibration.** Every bin of the measured spectrum is read as a mode at that
frequency; what a candidate leaves of it is its residual vibration ``V(f, z)`` per
acceleration step (:func:`cmmsd.trajectory.residual_vibration`, Singer and Seering's
measure; for the jerk ramp, eq. (5) with damping), taken at the worst damping of the
stated range. The remaining vibration of the axis is the power-weighted RMS

    R = sqrt( sum_i P_i V(f_i, z_worst)^2 / sum_i P_i ),   P_i = max(PSD_i - floor, 0),

over the fitted band, with ``floor`` the band's 10th-percentile power (the sensor's
noise, which no shaper moves). R is the RMS acceleration of the ringing left, as a
fraction of the unshaped one. The bins counted are the resonances' neighbourhoods (four
half-power widths each side of each fitted mode): elsewhere the spectrum holds the
commanded motion and the noise, not ringing. Each family's design frequency is scanned
from half the lowest mode to 1.5 times the highest, and the one with the least R kept:
the measured spectrum decides, the fitted modes only say where to look.

**Cost.** A shaper delays every move by its duration and rounds every corner: a constant
acceleration ``a`` through a shaper lags the unshaped path by ``a Var(t) / 2`` beyond the
delay (the impulses' time variance), its *smoothing* at the reference acceleration. The
jerk ramp of duration ``T_r`` costs ``T_r`` per acceleration change and smooths by
``a T_r^2 / 24``. Each candidate's time on a stated reference move (distance, the
acceleration limit, no velocity limit) is set against the physical limit, the
minimum-time move that leaves the dominant mode (undamped) at rest
(:func:`minimum_time_move`); a candidate that does not cancel that mode exactly may come
out faster (a negative time lost): it buys the time with vibration.

**The recommendation** follows a stated objective (``objective``), and every figure says
which measure it is:

- ``"machine"`` (the default): of the candidates on the Pareto front of (remaining
  vibration, smoothing) whose remaining vibration is at most ``vibration_tolerance``, the
  shortest reference move (ties: the least smoothing);
- ``"smoothing"``: of the same, the least smoothing at the reference acceleration (ties:
  the shortest move);
- ``"klipper"``: Klipper's own selection (:mod:`cmmsd.calibration.klipper_rule`): its
  families tuned by its scan and score on its normalised spectrum, chosen by its rule.

The vibration and smoothing the tolerance, the front and the ranking use are those of
``measure``: ``"cmmsd"`` (R and ``a Var(t)/2`` above) or ``"klipper"`` (Klipper's
measures, :func:`klipper_rule.klipper_vibration` and :func:`klipper_rule.klipper_smoothing`
at 5,000 mm/s^2); both are computed for every candidate. The jerk ramp is never chosen when an impulse shaper with
at most a third of its smoothing meets the tolerance. When no candidate meets the
tolerance the one with the least vibration on the front is chosen, and the reason says
so. The runner-up (the next by the same rule) and why it lost are stated. Candidates are
tuned two ways: by cmmsd (each family's frequency where R is least, designed at the
design damping) and by Klipper's scan (``tuned_by="klipper"``, damping 0.1); all compete
under the same rule. The exact jerk rule (:func:`exact_jerk`) is evaluated for the
reference move itself, as a move-level candidate; it cancels one undamped mode and is
compared on the move's own residual, so it is reported beside the per-step candidates,
not ranked with them.
"""

from __future__ import annotations

from ..boundary import checked, checked_fields

import math
from dataclasses import dataclass, field

import numpy as np

from ..analysis.modes import MeasuredSpectrum, ModeFit
from ..errors import ParameterError
from ..validation import finite_array
from ..trajectory import design_shaper, minimum_time_move, plan_move
from ..trajectory.limits import exact_jerk
from ..trajectory.shapers import (EI_MAX_DAMPING, JerkRamp, Shaper, ShaperKind,
                                  residual_vibration)
from . import klipper_rule

FAMILIES = tuple(kind.value for kind in ShaperKind)
KLIPPER_FAMILIES = ("zv", "mzv", "zvd", "ei", "2hump_ei", "3hump_ei")
JERK = "jerk"
# when a mode's damping is not resolved: Klipper's test dampings (0.075, 0.1, 0.15), the
# range printers are tuned over; --damping-range states another
DEFAULT_DAMPING_RANGE = (klipper_rule.TEST_DAMPINGS[0], klipper_rule.TEST_DAMPINGS[-1])
OBJECTIVES = ("machine", "smoothing", "klipper")
MEASURES = ("cmmsd", "klipper")
JERK_SMOOTHING_RATIO = 3.0  # the jerk ramp loses to an impulse shaper of 1/3 its smoothing
MAX_DAMPING = 0.3
SMOOTHING_FOR_MAX_ACCELERATION = 1e-4  # [m]: a candidate's max_acceleration_for_smoothing
FLOOR_QUANTILE = 0.1


class CalibrationError(ParameterError):
    """Invalid settings of a calibration."""


@checked_fields(CalibrationError)
@dataclass(frozen=True)
class ReferenceMove:
    """The move the costs are stated for: ``distance`` [m] at ``acceleration`` [m/s^2],
    no velocity limit (so the physical limit is the exact minimum time)."""

    distance: float = 0.05
    acceleration: float = 5.0

    def __post_init__(self) -> None:
        for name, most in (("distance", 100.0), ("acceleration", 1e4)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or not 0 < value <= most:
                raise CalibrationError(name, value, f"must be a number in (0, {most:g}] "
                                       "(a machine axis's reference move, SI)")


@checked_fields(CalibrationError)
@dataclass(frozen=True)
class CalibrationSettings:
    """What decides a calibration, stated in its report.

    Attributes:
        damping_range: (low, high) damping ratios the vibration is taken at its worst
            over; None: from the identified modes (each resolved damping +- 2 std, each
            unresolved one from 0 to its bound), or ``DEFAULT_DAMPING_RANGE``.
        tolerance: V_tol of the EI family.
        ei_definition: "cmmsd" or "klipper" (see :func:`design_shaper`).
        objective: "machine", "smoothing" or "klipper" (module docstring).
        vibration_tolerance: the remaining vibration a candidate may leave [fraction] to
            be chosen by the machine and smoothing objectives.
        measure: the vibration those objectives use: "cmmsd" or "klipper".
        max_smoothing: Klipper's ``max_smoothing`` [m] for its scan (None: none).
        reference: the reference move.
        families: the shaper families to try.
    """

    damping_range: tuple[float, float] | None = None
    tolerance: float = 0.05
    ei_definition: str = "cmmsd"
    objective: str = "machine"
    vibration_tolerance: float = 0.05
    measure: str = "cmmsd"
    max_smoothing: float | None = None
    reference: ReferenceMove = field(default_factory=ReferenceMove)
    families: tuple[str, ...] = FAMILIES

    def __post_init__(self) -> None:
        if self.damping_range is not None:
            if len(self.damping_range) != 2:
                raise CalibrationError("damping_range", self.damping_range,
                                       "must be (low, high)")
            low, high = (float(x) for x in self.damping_range)
            if not (math.isfinite(low) and math.isfinite(high) and 0 <= low <= high < 1):
                raise CalibrationError("damping_range", self.damping_range,
                                       "must satisfy 0 <= low <= high < 1")
        if not 0 < self.tolerance < 1:
            raise CalibrationError("tolerance", self.tolerance, "must be in (0, 1)")
        if self.objective not in OBJECTIVES:
            raise CalibrationError("objective", self.objective, f"must be one of {OBJECTIVES}")
        if self.measure not in MEASURES:
            raise CalibrationError("measure", self.measure, f"must be one of {MEASURES}")
        if isinstance(self.vibration_tolerance, bool) or not isinstance(
                self.vibration_tolerance, (int, float)) or not 0 < self.vibration_tolerance < 1:
            raise CalibrationError("vibration_tolerance", self.vibration_tolerance,
                                   "must be a fraction in (0, 1) (0.05 is 5 %)")
        if self.max_smoothing is not None and (
                isinstance(self.max_smoothing, bool)
                or not isinstance(self.max_smoothing, (int, float))
                or not math.isfinite(self.max_smoothing) or not 0 < self.max_smoothing < 1):
            raise CalibrationError("max_smoothing", self.max_smoothing,
                                   "must be a length in (0, 1) m (Klipper's 0.2 is 2e-4 m)")
        unknown = [f for f in self.families if f not in FAMILIES]
        if unknown or not self.families:
            raise CalibrationError("families", self.families, f"must be some of {FAMILIES}")


@dataclass(frozen=True)
class Candidate:
    """One tuned candidate.

    Attributes:
        name: the shaper family or ``"jerk"``.
        frequency: its design frequency [Hz] (for the jerk ramp ``1 / T_r``).
        design_damping: the damping it was designed for.
        remaining_vibration: R at the worst damping of the range [fraction].
        remaining_at_design: R at the design damping [fraction].
        duration: what it adds to each move [s] (the ramp time for the jerk ramp).
        smoothing: the path lag beyond the delay at the reference acceleration [m].
        max_acceleration_for_smoothing: the acceleration giving 0.1 mm of smoothing.
        reference_move_time: the reference move with this candidate [s].
        time_lost: that time minus the physical limit [s].
        shaper: the impulses (None for the jerk ramp).
        tuned_by: "cmmsd" (its frequency where R is least) or "klipper" (Klipper's scan).
        klipper_vibration: Klipper's remaining vibration [fraction] on Klipper's spectrum.
        klipper_smoothing: Klipper's smoothing at 5,000 mm/s^2 [m].
        klipper_max_acceleration: the acceleration [m/s^2] at 0.12 mm of Klipper's
            smoothing.
        klipper_score: Klipper's score (smoothing in mm x its vibration polynomial).
    """

    name: str
    frequency: float
    design_damping: float
    remaining_vibration: float
    remaining_at_design: float
    duration: float
    smoothing: float
    max_acceleration_for_smoothing: float
    reference_move_time: float
    time_lost: float
    shaper: Shaper | None = None
    tuned_by: str = "cmmsd"
    klipper_vibration: float = math.nan
    klipper_smoothing: float = math.nan
    klipper_max_acceleration: float = math.nan
    klipper_score: float = math.nan

    @property
    def label(self) -> str:
        """Unique among a calibration's candidates: the family, marked when Klipper's
        scan tuned it."""
        return self.name if self.tuned_by == "cmmsd" else f"{self.name} (klipper)"

    def vibration(self, measure: str) -> float:
        """The remaining vibration by ``measure`` ("cmmsd" or "klipper")."""
        return self.remaining_vibration if measure == "cmmsd" else self.klipper_vibration

    def smoothing_by(self, measure: str) -> float:
        """The smoothing by ``measure`` [m]: cmmsd's ``a Var(t)/2`` at the reference
        acceleration, or Klipper's (the corner velocity included) at 5,000 mm/s^2.
        A measure names both halves of the trade, so vibration and smoothing are never
        read by different rules in one decision."""
        return self.smoothing if measure == "cmmsd" else self.klipper_smoothing

    def to_dict(self) -> dict:
        out = {"name": self.name, "label": self.label, "tuned_by": self.tuned_by,
               "frequency_hz": self.frequency,
               "design_damping": self.design_damping,
               "remaining_vibration": self.remaining_vibration,
               "remaining_vibration_at_design_damping": self.remaining_at_design,
               "duration_s": self.duration, "smoothing_m": self.smoothing,
               "max_acceleration_for_0.1mm_smoothing": self.max_acceleration_for_smoothing,
               "reference_move_time_s": self.reference_move_time,
               "time_lost_s": self.time_lost,
               "klipper_remaining_vibration": _number(self.klipper_vibration),
               "klipper_smoothing_m": _number(self.klipper_smoothing),
               "klipper_max_accel_m_s2": _number(self.klipper_max_acceleration),
               "klipper_score": _number(self.klipper_score)}
        if self.shaper is not None:
            out["times_s"] = list(self.shaper.times)
            out["amplitudes"] = list(self.shaper.amplitudes)
        return out


def _number(value: float) -> float | None:
    return value if math.isfinite(value) else None


@dataclass(frozen=True, eq=False)
class Calibration:
    """The result: the spectrum, the modes, every candidate, the recommendation."""

    spectrum: MeasuredSpectrum
    fit: ModeFit
    settings: CalibrationSettings
    damping_range: tuple[float, float]
    damping_range_source: str
    design_damping: float
    candidates: tuple[Candidate, ...]
    recommended: Candidate
    reason: str
    physical_limit: float
    unshaped_move_time: float
    exact_jerk: dict | None
    weights: np.ndarray  # P_i on the spectrum's bins (0 outside the band)
    scan: dict = field(default_factory=dict)  # family -> (frequencies, R)
    runner_up: Candidate | None = None
    runner_up_reason: str = ""
    pareto: tuple[str, ...] = ()  # labels of the candidates on the objective's front
    klipper_recommended: Candidate | None = None  # Klipper's own choice, always computed


def _damping_range(fit: ModeFit, settings: CalibrationSettings) -> tuple[tuple[float, float], str]:
    if settings.damping_range is not None:
        return tuple(map(float, settings.damping_range)), "given"
    # an unresolved damping says the data cannot tell it, not that it may lie anywhere up
    # to the resolution's bound (issue 23): such a mode gets the stated default range
    lows, highs = [], []
    for mode in fit.modes:
        if mode.damping is not None:
            lows.append(max(0.0, mode.damping - 2 * mode.damping_std))
            highs.append(mode.damping + 2 * mode.damping_std)
        else:
            lows.append(DEFAULT_DAMPING_RANGE[0])
            highs.append(DEFAULT_DAMPING_RANGE[1])
    default = f"default {DEFAULT_DAMPING_RANGE[0]:g}-{DEFAULT_DAMPING_RANGE[1]:g}"
    if not fit.modes or all(m.damping is None for m in fit.modes):
        return DEFAULT_DAMPING_RANGE, (f"{default} (no mode's damping is resolved; a "
                                       "resolution's bound is not a range the data gives)")
    low, high = min(lows), min(max(highs), MAX_DAMPING)
    source = (f"identified modes (resolved: +-2 std; unresolved: the {default}, not the "
              "resolution's bound)")
    return (float(low), float(max(high, low))), source


def _weights(spectrum: MeasuredSpectrum, fit: ModeFit) -> np.ndarray:
    """P_i: the measured power above the band's floor, in the resonances' neighbourhoods
    (four half-power widths, at least four bins, each side of each fitted mode): the
    ringing. Elsewhere the spectrum is the commanded motion or the noise, which a shaper
    tuned to the modes neither causes nor removes."""
    f, p = spectrum.frequencies, spectrum.power
    band = (f >= fit.band[0]) & (f <= fit.band[1]) & (f > 0)
    floor = float(np.quantile(p[band], FLOOR_QUANTILE))
    near = np.zeros(f.size, dtype=bool)
    for mode in fit.modes:
        z = mode.damping if mode.damping is not None else min(mode.fitted_damping,
                                                               mode.damping_bound or 1.0)
        reach = max(4.0 * z * mode.frequency, 4.0 * spectrum.bin_width)
        near |= np.abs(f - mode.frequency) <= reach
    return np.where(band & near, np.maximum(p - floor, 0.0), 0.0)


@checked(CalibrationError)
def remaining_vibration(candidate: Shaper | JerkRamp, frequencies: np.ndarray,
                        weights: np.ndarray, dampings) -> float:
    """R of the module's docstring: the power-weighted RMS of V at the worst damping."""
    frequencies = finite_array("frequencies", frequencies, CalibrationError, shape=(None,))
    weights = finite_array("weights", weights, CalibrationError,
                           shape=(frequencies.size,))
    dampings = finite_array("dampings", dampings, CalibrationError, shape=(None,))
    if dampings.size == 0 or np.any(dampings < 0) or np.any(dampings >= 1):
        raise CalibrationError("dampings", dampings.tolist(), "must be dampings in [0, 1)")
    if np.any(weights < 0) or not np.any(weights > 0):
        raise CalibrationError("weights", "(array)", "must be >= 0, at least one > 0")
    use = weights > 0
    f, w = frequencies[use], weights[use]
    v = residual_vibration(candidate, f[:, None], dampings[None, :]).max(axis=1)
    return float(math.sqrt(np.sum(w * v * v) / np.sum(w)))


def _scan(unit: Shaper | JerkRamp, design_frequencies: np.ndarray, frequencies: np.ndarray,
          weights: np.ndarray, dampings: np.ndarray) -> np.ndarray:
    """R for the design ``unit`` (made for 1 Hz) scaled to each design frequency: V
    depends on the ratio of the mode's frequency to the design's only."""
    use = weights > 0
    f, w = frequencies[use], weights[use]
    ratio = f[None, :] / design_frequencies[:, None]
    v = residual_vibration(unit, ratio[..., None], dampings[None, None, :]).max(axis=-1)
    return np.sqrt((v * v) @ w / np.sum(w))


def _scaled(unit: Shaper, frequency: float, name: str) -> Shaper:
    return Shaper(unit.amplitudes, tuple(t / frequency for t in unit.times), name)


def pareto_front(candidates, measure: str) -> list:
    """The candidates no other beats in both remaining vibration and smoothing, each by
    ``measure`` (one at least strictly)."""
    candidates = list(candidates)

    def smoothing(c):
        return c.smoothing_by(measure)

    front = []
    for c in candidates:
        v, s = c.vibration(measure), smoothing(c)
        dominated = any(o is not c and o.vibration(measure) <= v and smoothing(o) <= s
                        and (o.vibration(measure) < v or smoothing(o) < s)
                        for o in candidates)
        if not dominated:
            front.append(c)
    return front


def choose(candidates, objective: str, tolerance: float, measure: str):
    """The rule of the module's docstring over any set of candidates, for the machine
    and smoothing objectives: (chosen, runner-up, the runner-up's reason, the front).
    (None, None, "", []) for an empty set."""
    candidates = list(candidates)
    if not candidates:
        return None, None, "", []
    front = pareto_front(candidates, measure)
    impulse_ok = [c for c in candidates if c.name != JERK
                  and c.vibration(measure) <= tolerance]
    # the jerk ramp never wins against an impulse shaper of a third of its smoothing
    excluded = [c for c in front if c.name == JERK and any(
        o.smoothing_by(measure) * JERK_SMOOTHING_RATIO <= c.smoothing_by(measure)
        for o in impulse_ok)]
    feasible = [c for c in front if c.vibration(measure) <= tolerance and c not in excluded]
    if objective == "smoothing":
        key = lambda c: (c.smoothing_by(measure), c.reference_move_time)  # noqa: E731
    else:
        key = lambda c: (c.reference_move_time, c.smoothing_by(measure))  # noqa: E731
    ranked = sorted(feasible, key=key)
    if ranked:
        chosen = ranked[0]
        if len(ranked) > 1:
            runner = ranked[1]
            reason = (f"it also meets the {100 * tolerance:g} % tolerance but "
                      + (f"smooths {1e6 * (runner.smoothing_by(measure) - chosen.smoothing_by(measure)):.3g}"
                         f" µm more ({measure}'s measure)"
                         if objective == "smoothing" else
                         f"takes {1e3 * (runner.reference_move_time - chosen.reference_move_time):.3g}"
                         " ms longer on the reference move"))
            return chosen, runner, reason, front
        rest = sorted((c for c in front if c is not chosen),
                      key=lambda c: c.vibration(measure))
        if rest:
            runner = rest[0]
            if runner in excluded:
                return chosen, runner, (
                    f"an impulse shaper with at most 1/{JERK_SMOOTHING_RATIO:g} of its "
                    f"smoothing meets the {100 * tolerance:g} % tolerance"), front
            return chosen, runner, (f"it leaves {100 * runner.vibration(measure):.2f} % "
                                    f"({measure}'s measure), over the "
                                    f"{100 * tolerance:g} % tolerance"), front
        return chosen, None, "", front
    ranked = sorted(front, key=lambda c: c.vibration(measure))
    chosen = ranked[0]
    runner = ranked[1] if len(ranked) > 1 else None
    reason = ("no candidate meets the tolerance either; it leaves more vibration"
              if runner is not None else "")
    return chosen, runner, reason, front


def _smoothing(shaper: Shaper | None, ramp: float, acceleration: float) -> float:
    if shaper is None:
        return acceleration * ramp * ramp / 24.0
    t, a = np.asarray(shaper.times), np.asarray(shaper.amplitudes)
    mean = float(a @ t)
    return acceleration * float(a @ (t - mean) ** 2) / 2.0


def _design(name: str, frequency: float, damping: float, settings: CalibrationSettings):
    if name == JERK:
        return JerkRamp(1.0 / frequency)
    z = min(damping, EI_MAX_DAMPING) if "ei" in name else damping
    return design_shaper(name, frequency, z, settings.tolerance, settings.ei_definition)


def _jerk_klipper_smoothing(ramp: float, acceleration: float = klipper_rule.ACCELERATION,
                            corner_velocity: float = klipper_rule.SQUARE_CORNER_VELOCITY
                            ) -> float:
    """Klipper's smoothing measure applied to the jerk ramp, read as a boxcar of impulses
    of length ``ramp`` (the same sums as integrals): the 90-degree corner's
    sqrt(2) (v T / 8 + a T^2 / 48) against the reversal's a T^2 / 24."""
    corner = math.sqrt(2.0) * (corner_velocity * ramp / 8.0 + acceleration * ramp ** 2 / 48.0)
    return max(corner, acceleration * ramp ** 2 / 24.0)


def _klipper_figures(design, klipper_f, klipper_p) -> dict:
    """Klipper's measures of any candidate, so that every contender is scored alike."""
    vibration = float(klipper_rule._remaining(
        residual_vibration(design, klipper_f[None, :],
                           np.asarray(klipper_rule.TEST_DAMPINGS)[:, None]),
        klipper_p).max())
    if isinstance(design, JerkRamp):
        ramp, target = design.duration, klipper_rule.TARGET_SMOOTHING
        smoothing = _jerk_klipper_smoothing(ramp)
        # both terms are affine in the acceleration, as for an impulse shaper
        corner0 = math.sqrt(2.0) * klipper_rule.SQUARE_CORNER_VELOCITY * ramp / 8.0
        corner1 = math.sqrt(2.0) * ramp ** 2 / 48.0
        accel = (min((target - corner0) / corner1, 24.0 * target / ramp ** 2)
                 if corner0 < target else 0.0)
    else:
        smoothing = klipper_rule.klipper_smoothing(design)
        accel = klipper_rule.klipper_max_acceleration(design)
    return {"klipper_vibration": vibration, "klipper_smoothing": float(smoothing),
            "klipper_max_acceleration": float(accel),
            "klipper_score": klipper_rule._score(smoothing, vibration)}


@checked(CalibrationError)
def calibrate(spectrum: MeasuredSpectrum, fit: ModeFit,
              settings: CalibrationSettings = CalibrationSettings(),
              klipper_spectrum: MeasuredSpectrum | None = None) -> Calibration:
    """Tune every candidate to ``spectrum`` and recommend one (module docstring).

    ``klipper_spectrum``: the spectrum Klipper's measure and scan read (Klipper sums the
    accelerometer's three axes, a table's ``psd_xyz``); default ``spectrum``."""
    if not fit.modes:
        raise CalibrationError("fit", "no modes", "a calibration needs at least one mode")
    (low, high), source = _damping_range(fit, settings)
    dampings = np.linspace(low, high, 7)
    resolved = [m for m in fit.modes if m.damping is not None]
    weights = _weights(spectrum, fit)
    if not np.any(weights > 0):
        raise CalibrationError("spectrum", "flat", "no power above the floor in the band")
    scored = klipper_spectrum if klipper_spectrum is not None else spectrum
    try:
        klipper_f, klipper_p = klipper_rule.klipper_power(scored.frequencies, scored.power)
    except klipper_rule.KlipperRuleError as error:
        raise CalibrationError("klipper_spectrum", error.value, error.allowed) from None
    f = spectrum.frequencies
    # the dominant mode: the one whose neighbourhood holds most of the excess power
    shares = []
    for mode in fit.modes:
        near = np.abs(f - mode.frequency) <= max(3 * mode.fitted_damping * mode.frequency,
                                                 3 * spectrum.bin_width)
        shares.append(float(np.sum(weights[near])))
    dominant = fit.modes[int(np.argmax(shares))]
    if resolved:
        total = sum(shares[i] for i, m in enumerate(fit.modes) if m.damping is not None)
        design_damping = float(sum(shares[i] * m.damping for i, m in enumerate(fit.modes)
                                   if m.damping is not None) / max(total, 1e-300)) \
            if total > 0 else float(np.mean([m.damping for m in resolved]))
    else:
        design_damping = 0.5 * (low + high)
    design_damping = float(min(max(design_damping, low), high))
    reference = settings.reference
    # the undamped dominant mode: its three-switch solution is the one the tests confirm
    # against the two-mass benchmark and a linear program (damped, the multi-start can
    # land on a longer local solution)
    limit = minimum_time_move(reference.distance, reference.acceleration,
                              2 * math.pi * dominant.frequency, 0.0).duration
    unshaped = plan_move(reference.distance, 1e9, reference.acceleration).duration

    def candidate(name, design, frequency, damping, tuned_by, vibration=None):
        shaper = None if name == JERK else design
        duration = design.duration
        smoothing = _smoothing(shaper, duration, reference.acceleration)
        if name == JERK:
            jerk = reference.acceleration / duration
            move_time = plan_move(reference.distance, 1e9, reference.acceleration,
                                  jerk).duration
        else:
            move_time = unshaped + duration
        per_unit = smoothing / reference.acceleration
        return Candidate(
            name=name, frequency=float(frequency), design_damping=float(damping),
            remaining_vibration=float(vibration if vibration is not None else
                                      remaining_vibration(design, f, weights, dampings)),
            remaining_at_design=remaining_vibration(design, f, weights, [design_damping]),
            duration=float(duration), smoothing=float(smoothing),
            max_acceleration_for_smoothing=float(SMOOTHING_FOR_MAX_ACCELERATION / per_unit)
            if per_unit > 0 else math.inf,
            reference_move_time=float(move_time), time_lost=float(move_time - limit),
            shaper=shaper, tuned_by=tuned_by,
            **_klipper_figures(design, klipper_f, klipper_p))

    lowest = min(m.frequency for m in fit.modes)
    highest = max(m.frequency for m in fit.modes)
    grid = np.geomspace(0.5 * lowest, 1.5 * highest, 160)
    candidates, scan = [], {}
    for name in tuple(settings.families) + (JERK,):
        unit = _design(name, 1.0, design_damping, settings)
        values = _scan(unit, grid, f, weights, dampings)
        k = int(np.argmin(values))
        fine = np.linspace(grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)], 41)
        fine_values = _scan(unit, fine, f, weights, dampings)
        best = float(fine[int(np.argmin(fine_values))])
        scan[name] = (grid, values)
        design = JerkRamp(1.0 / best) if name == JERK else _scaled(unit, best, name)
        candidates.append(candidate(name, design, best, design_damping, "cmmsd",
                                    float(fine_values.min())))
    # Klipper's own scan of its families, on its spectrum (klipper_rule)
    fits = tuple(klipper_rule.fit_family(name, klipper_f, klipper_p, settings.max_smoothing)
                 for name in klipper_rule.AUTOTUNE)
    klipper_choice = klipper_rule.select_family(fits)
    tuned = {}
    for fitted in fits:
        tuned[fitted.name] = candidate(fitted.name, fitted.shaper, fitted.frequency,
                                       klipper_rule.DESIGN_DAMPING, "klipper")
        candidates.append(tuned[fitted.name])
    klipper_recommended = tuned[klipper_choice.name]
    objective, tolerance, measure = (settings.objective, settings.vibration_tolerance,
                                     settings.measure)
    if objective == "klipper":
        chosen = klipper_recommended
        klipper_set = [tuned[name] for name in klipper_rule.AUTOTUNE]
        others = sorted((c for c in klipper_set if c is not chosen),
                        key=lambda c: c.klipper_score)
        runner = others[0] if others else None
        front = pareto_front(klipper_set, "klipper")
        runner_reason = "" if runner is None else (
            f"Klipper's rule keeps the family held unless another's score is 20 % lower, "
            f"or 5 % lower with 10 % less smoothing: its score {runner.klipper_score:.4g} "
            f"against {chosen.klipper_score:.4g}")
        reason = (f"objective klipper (Klipper's own selection, as of 2025-08): "
                  f"{chosen.name} at {chosen.frequency:.1f} Hz, Klipper's remaining "
                  f"vibration {100 * chosen.klipper_vibration:.2f} % at its test dampings "
                  f"0.075-0.15, smoothing {1e3 * chosen.klipper_smoothing:.3f} mm at "
                  f"5000 mm/s^2 (score {chosen.klipper_score:.4g}); by cmmsd's measure "
                  f"{100 * chosen.remaining_vibration:.2f} % at the worst damping of "
                  f"{low:.3g}-{high:.3g}, {1e3 * chosen.time_lost:.3g} ms lost")
    else:
        chosen, runner, runner_reason, front = choose(candidates, objective, tolerance,
                                                      measure)
        met = chosen.vibration(measure) <= tolerance
        goal = ("the shortest reference move" if objective == "machine"
                else f"the least smoothing at {reference.acceleration:g} m/s^2")
        reason = (f"objective {objective} ({goal} among the candidates on the Pareto front "
                  f"of vibration and smoothing that leave at most {100 * tolerance:g} % by "
                  f"{measure}'s measure): " if met else
                  f"objective {objective}: no candidate on the Pareto front leaves at most "
                  f"{100 * tolerance:g} % by {measure}'s measure, so the least vibration: ")
        reason += (f"{chosen.label} at {chosen.frequency:.4g} Hz leaves "
                   f"{100 * chosen.remaining_vibration:.2f} % (cmmsd's measure, worst damping "
                   f"of {low:.3g}-{high:.3g}) and {100 * chosen.klipper_vibration:.2f} % "
                   f"(Klipper's), smooths {1e6 * chosen.smoothing:.3g} µm at "
                   f"{reference.acceleration:g} m/s^2 and loses "
                   f"{1e3 * chosen.time_lost:.3g} ms against the physical limit")
    if runner is not None:
        reason += (f"; the runner-up is {runner.label} at {runner.frequency:.4g} Hz: "
                   f"{runner_reason}")
    exact = None
    try:
        j, move = exact_jerk(reference.distance, 1e9, reference.acceleration,
                             2 * math.pi * dominant.frequency)
        exact = {"jerk_m_s3": float(j), "move_time_s": float(move.duration),
                 "time_lost_s": float(move.duration - limit),
                 "mode_hz": float(dominant.frequency),
                 "note": "cancels the dominant mode undamped on the reference move itself "
                         "(a move-level rule: not ranked with the per-step candidates)"}
    except ParameterError:
        exact = None
    return Calibration(spectrum=spectrum, fit=fit, settings=settings, damping_range=(low, high),
                       damping_range_source=source, design_damping=design_damping,
                       candidates=tuple(candidates), recommended=chosen, reason=reason,
                       physical_limit=float(limit), unshaped_move_time=float(unshaped),
                       exact_jerk=exact, weights=weights, scan=scan, runner_up=runner,
                       runner_up_reason=runner_reason,
                       pareto=tuple(c.label for c in front),
                       klipper_recommended=klipper_recommended)


@checked(CalibrationError)
def robustness(calibration: Calibration, errors: np.ndarray) -> dict[str, np.ndarray]:
    """Each candidate's R when the axis's frequencies are off by ``errors`` (fractions):
    the spectrum scaled in frequency, the candidate kept."""
    f, w = calibration.spectrum.frequencies, calibration.weights
    low, high = calibration.damping_range
    dampings = np.linspace(low, high, 7)
    out = {}
    for c in calibration.candidates:
        design = c.shaper if c.shaper is not None else JerkRamp(c.duration)
        out[c.label] = np.array([remaining_vibration(design, f * (1 + e), w, dampings)
                                for e in errors])
    return out
