"""The check after tuning (issue 23, item 6): a spectrum measured with the shaper on
against one without, per mode: how much vibration the shaping removed and whether the
prediction held.

**Prediction.** A resonance test excites the axis through the commanded motion; with
the shaping on, the command (and so the excitation at every frequency) passes through
the shaper, a linear filter ``H(f) = sum_i A_i exp(-2 pi j f t_i)`` (the jerk ramp of
duration ``T_r``: a moving average, ``|H| = |sinc(f T_r)|``). The power the after-test
measures in a mode's band is predicted as the before-test's, weighted by ``|H(f)|^2``
bin by bin. A mode's band is its frequency +- its half-power width (``2 zeta f``, zeta
the identified damping, or its bound where unresolved), at least two bins either side.

**Measured.** The after-test's band power over the before-test's, both less the
after-test's noise floor (the median power outside every band, in the fitted range),
in dB. Where the after-test's band is within twice its floor, the measured reduction
is a bound (the mode is at the floor) and the verdict says so.

**Verdict** per mode, with ``tolerance_db`` (default 3 dB, a factor 2 in power):
``held`` when measured and predicted agree within it (or the mode is at the floor and
the prediction does not claim more than the bound); ``better than predicted`` or
``worse than predicted`` otherwise. "Worse" says the shaper did not act where it was
designed to: the mode moved, the damping differs, or the test was not shaped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..analysis.modes import MeasuredSpectrum, ModeFit
from ..boundary import checked
from ..trajectory.shapers import Shaper
from .recommend import CalibrationError

DEFAULT_TOLERANCE_DB = 3.0
FALLBACK_DAMPING = 0.05  # a mode's band when neither its damping nor a bound is known


@checked(CalibrationError)
def shaping_power_gain(frequencies: np.ndarray, shaper: Shaper | None = None,
                       ramp_time: float | None = None) -> np.ndarray:
    """``|H(f)|^2`` of the shaper's impulses (normalised to a unit sum), or of the jerk
    ramp of ``ramp_time`` [s] (module docstring)."""
    f = np.asarray(frequencies, dtype=float)
    if f.ndim != 1 or not np.all(np.isfinite(f)):
        raise CalibrationError("frequencies", frequencies, "must be finite frequencies [Hz]")
    if (shaper is None) == (ramp_time is None):
        raise CalibrationError("shaping", (shaper, ramp_time), "give a shaper or a ramp time")
    if shaper is not None:
        a = np.asarray(shaper.amplitudes, dtype=float)
        t = np.asarray(shaper.times, dtype=float)
        h = np.exp(-2j * np.pi * np.outer(f, t)) @ (a / a.sum())
        return np.abs(h) ** 2
    if not (math.isfinite(ramp_time) and ramp_time > 0):
        raise CalibrationError("ramp_time", ramp_time, "must be a positive time [s]")
    return np.sinc(f * ramp_time) ** 2  # numpy's sinc is sin(pi x) / (pi x)


@dataclass(frozen=True)
class ModeCheck:
    """One mode's check (module docstring); powers in the spectra's unit, ratios in dB
    (negative: less vibration)."""

    frequency: float
    band: tuple[float, float]
    before_power: float
    after_power: float
    floor_power: float
    measured_db: float
    predicted_db: float
    at_floor: bool
    verdict: str

    def to_dict(self) -> dict:
        return {"frequency_hz": self.frequency, "band_hz": list(self.band),
                "before_band_power": self.before_power, "after_band_power": self.after_power,
                "after_floor_power": self.floor_power,
                "measured_reduction_db": self.measured_db,
                "predicted_reduction_db": self.predicted_db,
                "measured_is_a_bound": self.at_floor, "verdict": self.verdict}


@dataclass(frozen=True)
class Verification:
    """Every mode's check, the shaping checked and the tolerance."""

    modes: tuple[ModeCheck, ...]
    shaping: str
    tolerance_db: float

    @property
    def held(self) -> bool:
        return all(m.verdict != "worse than predicted" for m in self.modes)

    def to_dict(self) -> dict:
        return {"shaping": self.shaping, "tolerance_db": self.tolerance_db,
                "prediction_held": self.held, "modes": [m.to_dict() for m in self.modes]}


def after_on_before_grid(before: MeasuredSpectrum, after: MeasuredSpectrum) -> np.ndarray:
    """The after-test's power on the before-test's bins (linear interpolation where the
    bins differ; refused where the after-test does not cover them)."""
    fb, fa = before.frequencies, after.frequencies
    if fa.shape == fb.shape and np.allclose(fa, fb, rtol=1e-9, atol=1e-12):
        return np.asarray(after.power, dtype=float)
    if fa[0] > fb[0] + 1e-9 or fa[-1] < fb[-1] - 1e-9:
        raise CalibrationError("after", after.source, f"covers {fa[0]:.4g}-{fa[-1]:.4g} Hz, "
                               f"not the before-test's {fb[0]:.4g}-{fb[-1]:.4g} Hz")
    return np.interp(fb, fa, after.power)


@checked(CalibrationError)
def verify_shaping(before: MeasuredSpectrum, after: MeasuredSpectrum, fit: ModeFit,
                   shaper: Shaper | None = None, ramp_time: float | None = None,
                   tolerance_db: float = DEFAULT_TOLERANCE_DB, label: str = "") -> Verification:
    """Check the shaping against the two tests at every mode of ``fit`` (the before-
    test's modes); module docstring."""
    if not fit.modes:
        raise CalibrationError("fit", "no modes", "the check needs the before-test's modes")
    if not (math.isfinite(tolerance_db) and tolerance_db > 0):
        raise CalibrationError("tolerance_db", tolerance_db, "must be a positive number of dB")
    f = np.asarray(before.frequencies, dtype=float)
    pb = np.asarray(before.power, dtype=float)
    pa = after_on_before_grid(before, after)
    gain = shaping_power_gain(f, shaper, ramp_time)
    step = float(f[1] - f[0])
    bands = []
    for mode in fit.modes:
        zeta = mode.damping if mode.damping is not None else (
            mode.damping_bound if mode.damping_bound is not None else FALLBACK_DAMPING)
        half = max(2 * zeta * mode.frequency, 2 * step)
        bands.append((mode.frequency - half, mode.frequency + half))
    inside = np.zeros(f.size, dtype=bool)
    for low, high in bands:
        inside |= (f >= low) & (f <= high)
    low_fit, high_fit = fit.band
    outside = ~inside & (f >= low_fit) & (f <= high_fit)
    floor = float(np.median(pa[outside])) if outside.any() else 0.0
    checks = []
    for mode, (low, high) in zip(fit.modes, bands):
        in_band = (f >= low) & (f <= high)
        before_power = float(np.sum(pb[in_band] - floor).clip(min=0.0))
        after_power = float(np.sum(pa[in_band]))
        after_above = max(after_power - floor * int(in_band.sum()), 0.0)
        at_floor = after_power <= 2.0 * floor * int(in_band.sum())
        predicted = float(np.sum(pb[in_band] * gain[in_band]) / np.sum(pb[in_band]))
        measured = (after_above if not at_floor else floor * int(in_band.sum())) / max(
            before_power, np.finfo(float).tiny)
        measured_db = 10 * math.log10(max(measured, 1e-30))
        predicted_db = 10 * math.log10(max(predicted, 1e-30))
        if at_floor:
            verdict = ("held" if predicted_db <= measured_db + tolerance_db
                       else "better than predicted")
        elif abs(measured_db - predicted_db) <= tolerance_db:
            verdict = "held"
        else:
            verdict = ("better than predicted" if measured_db < predicted_db
                       else "worse than predicted")
        checks.append(ModeCheck(float(mode.frequency), (float(low), float(high)), before_power,
                                after_power, floor, measured_db, predicted_db, at_floor,
                                verdict))
    return Verification(tuple(checks), label or (shaper.name if shaper is not None
                                                  else f"jerk ramp {ramp_time:.6g} s"),
                        float(tolerance_db))
