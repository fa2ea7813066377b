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

**The recommendation.** Among the candidates whose R is within ``vibration_margin`` of
the least, the one with the shortest reference move (ties: least smoothing); the reason
says so. The exact jerk rule (:func:`exact_jerk`) is evaluated for the reference move
itself, as a move-level candidate; it cancels one undamped mode and is compared on the
move's own residual, so it is reported beside the per-step candidates, not ranked with
them.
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

FAMILIES = tuple(kind.value for kind in ShaperKind)
KLIPPER_FAMILIES = ("zv", "mzv", "zvd", "ei", "2hump_ei", "3hump_ei")
JERK = "jerk"
DEFAULT_DAMPING_RANGE = (0.01, 0.15)  # when no mode's damping is resolved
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
        vibration_margin: candidates within this of the least remaining vibration
            [fraction] compete on time.
        reference: the reference move.
        families: the shaper families to try.
    """

    damping_range: tuple[float, float] | None = None
    tolerance: float = 0.05
    ei_definition: str = "cmmsd"
    vibration_margin: float = 0.005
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
        if not 0 <= self.vibration_margin < 1:
            raise CalibrationError("vibration_margin", self.vibration_margin,
                                   "must be in [0, 1)")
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

    def to_dict(self) -> dict:
        out = {"name": self.name, "frequency_hz": self.frequency,
               "design_damping": self.design_damping,
               "remaining_vibration": self.remaining_vibration,
               "remaining_vibration_at_design_damping": self.remaining_at_design,
               "duration_s": self.duration, "smoothing_m": self.smoothing,
               "max_acceleration_for_0.1mm_smoothing": self.max_acceleration_for_smoothing,
               "reference_move_time_s": self.reference_move_time,
               "time_lost_s": self.time_lost}
        if self.shaper is not None:
            out["times_s"] = list(self.shaper.times)
            out["amplitudes"] = list(self.shaper.amplitudes)
        return out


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


def select(candidates, vibration_margin: float):
    """The recommendation's rule, over any set of candidates: of those whose remaining
    vibration is within ``vibration_margin`` of the set's least, the one with the
    shortest reference move (ties: the least smoothing). None for an empty set."""
    candidates = list(candidates)
    if not candidates:
        return None
    least = min(c.remaining_vibration for c in candidates)
    close = [c for c in candidates if c.remaining_vibration <= least + vibration_margin]
    return min(close, key=lambda c: (c.reference_move_time, c.smoothing))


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


@checked(CalibrationError)
def calibrate(spectrum: MeasuredSpectrum, fit: ModeFit,
              settings: CalibrationSettings = CalibrationSettings()) -> Calibration:
    """Tune every candidate to ``spectrum`` and recommend one (module docstring)."""
    if not fit.modes:
        raise CalibrationError("fit", "no modes", "a calibration needs at least one mode")
    (low, high), source = _damping_range(fit, settings)
    dampings = np.linspace(low, high, 7)
    resolved = [m for m in fit.modes if m.damping is not None]
    weights = _weights(spectrum, fit)
    if not np.any(weights > 0):
        raise CalibrationError("spectrum", "flat", "no power above the floor in the band")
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
        shaper = None if name == JERK else design
        duration = design.duration
        smoothing = _smoothing(shaper, duration, reference.acceleration)
        if name == JERK:
            jerk = reference.acceleration / duration
            move_time = plan_move(reference.distance, 1e9, reference.acceleration, jerk).duration
        else:
            move_time = unshaped + duration
        per_unit = smoothing / reference.acceleration
        candidates.append(Candidate(
            name=name, frequency=best, design_damping=design_damping,
            remaining_vibration=float(fine_values.min()),
            remaining_at_design=remaining_vibration(design, f, weights, [design_damping]),
            duration=float(duration), smoothing=float(smoothing),
            max_acceleration_for_smoothing=float(SMOOTHING_FOR_MAX_ACCELERATION / per_unit)
            if per_unit > 0 else math.inf,
            reference_move_time=float(move_time), time_lost=float(move_time - limit),
            shaper=shaper))
    least = min(c.remaining_vibration for c in candidates)
    close = [c for c in candidates if c.remaining_vibration <= least + settings.vibration_margin]
    chosen = select(candidates, settings.vibration_margin)
    best_vibration = min(candidates, key=lambda c: c.remaining_vibration)
    reason = (f"{chosen.name} at {chosen.frequency:.4g} Hz leaves {100 * chosen.remaining_vibration:.2f} % "
              f"of the vibration at the worst damping of {low:.3g}-{high:.3g}; "
              + (f"the least is {100 * least:.2f} % ({best_vibration.name}), and of the "
                 f"{len(close)} candidates within {100 * settings.vibration_margin:g} points of it "
                 f"{chosen.name} gives the shortest reference move ({chosen.reference_move_time:.4g} s, "
                 f"{1e3 * chosen.time_lost:.3g} ms over the physical limit)"
                 if chosen is not best_vibration else
                 f"no other candidate comes within {100 * settings.vibration_margin:g} points of it"))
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
                       exact_jerk=exact, weights=weights, scan=scan)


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
        out[c.name] = np.array([remaining_vibration(design, f * (1 + e), w, dampings)
                                for e in errors])
    return out
