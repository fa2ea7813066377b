"""Klipper's own shaper selection, re-derived from its documentation and published
values (not from its GPL code), for ``cmmsd calibrate --objective klipper`` and for
Klipper's measure beside cmmsd's.

What this reproduces is the selection of Klipper's ``SHAPER_CALIBRATE`` and
``calibrate_shaper.py`` up to 2025-08 (the classic shaper families; later versions added
"smooth" shapers and changed the EI family, which this does not model):

- **The spectrum it scores.** The PSD divided by ``f + 0.1 Hz`` and zeroed below 5 Hz,
  bins up to 200 Hz (:func:`klipper_power`): Klipper's normalisation, which weighs low
  frequencies more, as their ringing is larger in position.
- **Remaining vibration** (Klipper's measure): for a test damping ``z``, with ``V`` the
  shaper's residual vibration at each bin (the same Singer-Seering ratio as
  :func:`cmmsd.trajectory.residual_vibration`) and ``thr = max(P) / 20`` (vibrations
  reduced twenty-fold count as gone),

      sum max(V P - thr, 0) / sum max(P - thr, 0),

  taken at its worst over the test dampings 0.075, 0.1 and 0.15.
- **Smoothing** (Klipper's measure, in metres here): with ``t_s`` the impulses' centre
  and ``a`` the acceleration (5,000 mm/s^2) and ``v`` the square corner velocity (5 mm/s),
  the larger of ``sqrt(2) sum_{t_i >= t_s} A_i (v + a (t_i - t_s) / 2) (t_i - t_s)`` (a
  90-degree corner) and ``sum_i A_i a (t_i - t_s)^2 / 2`` (a reversal). It reproduces
  every smoothing and ``max_accel`` figure Klipper's documentation prints
  (``tests/reference/test_klipper_rule.py``).
- **A family's frequency**: every 0.2 Hz from the family's lowest test frequency up to
  150 Hz, each shaper designed at damping 0.1; the frequency with the least vibration,
  then, among those within 10 % of that least, the one with the lowest score
  ``smoothing (v^1.5 + 0.2 v + 0.01)``; with ``max_smoothing``, the scan stops at the
  first frequency (from the top) that smooths more, once it has a result, and keeps the
  least vibration found so far.
- **The family**: in the order zv, mzv, ei, 2hump_ei, 3hump_ei, a family replaces the one
  held if its score is 20 % lower, or 5 % lower with 10 % less smoothing.
- **max_accel**: the largest acceleration whose smoothing is at most 0.12 mm, by
  bisection (Klipper prints it rounded to 100 mm/s^2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..trajectory import design_shaper
from ..trajectory.shapers import Shaper, residual_vibration
from ..validation import finite_array

TEST_DAMPINGS = (0.075, 0.1, 0.15)
DESIGN_DAMPING = 0.1
VIBRATION_REDUCTION = 20.0
MIN_FREQUENCY = 5.0          # [Hz] bins below are zeroed
MAX_FREQUENCY = 200.0        # [Hz] bins scored
MAX_SHAPER_FREQUENCY = 150.0  # [Hz] the scan's top (exclusive)
FREQUENCY_STEP = 0.2         # [Hz]
LOWEST_FREQUENCY = {"zv": 21.0, "mzv": 23.0, "zvd": 29.0, "ei": 29.0, "2hump_ei": 39.0,
                    "3hump_ei": 48.0}
AUTOTUNE = ("zv", "mzv", "ei", "2hump_ei", "3hump_ei")
ACCELERATION = 5.0           # [m/s^2] (5,000 mm/s^2) at which smoothing is scored
SQUARE_CORNER_VELOCITY = 5e-3  # [m/s] Klipper's default
TARGET_SMOOTHING = 1.2e-4    # [m] max_accel keeps smoothing at most this


class KlipperRuleError(ParameterError):
    """Invalid input to Klipper's selection."""


@dataclass(frozen=True)
class KlipperFit:
    """One family as Klipper fits it.

    Attributes:
        name: the family.
        frequency: its frequency [Hz].
        vibration: Klipper's remaining vibration [fraction] (worst of its test dampings).
        smoothing: Klipper's smoothing at 5,000 mm/s^2 [m].
        score: ``smoothing (v^1.5 + 0.2 v + 0.01)`` with the smoothing in mm.
        max_acceleration: the largest acceleration [m/s^2] smoothing at most 0.12 mm.
        shaper: the impulses (designed at damping 0.1, Klipper's EI definition).
    """

    name: str
    frequency: float
    vibration: float
    smoothing: float
    score: float
    max_acceleration: float
    shaper: Shaper


def klipper_shaper(name: str, frequency: float, damping: float = DESIGN_DAMPING) -> Shaper:
    """Klipper's shaper of ``name`` at ``frequency`` [Hz]: its definitions are the
    closed forms of :func:`cmmsd.trajectory.design_shaper` with ``ei_definition="klipper"``
    and a 5 % tolerance (derived there; checked equal in the tests)."""
    if name not in LOWEST_FREQUENCY:
        raise KlipperRuleError("name", name, f"must be one of {tuple(LOWEST_FREQUENCY)}")
    return design_shaper(name, frequency, damping, 1.0 / VIBRATION_REDUCTION, "klipper")


def klipper_power(frequencies, power) -> tuple[np.ndarray, np.ndarray]:
    """The spectrum Klipper scores: bins in (0, 200] Hz, power / (f + 0.1 Hz), zero
    below 5 Hz. Returns (frequencies, normalised power)."""
    f = finite_array("frequencies", frequencies, KlipperRuleError, shape=(None,))
    p = finite_array("power", power, KlipperRuleError, shape=(f.size,))
    if np.any(p < 0):
        raise KlipperRuleError("power", "(array)", "must be >= 0 (a PSD)")
    keep = (f > 0) & (f <= MAX_FREQUENCY)
    f, p = f[keep], p[keep]
    normalised = np.where(f < MIN_FREQUENCY, 0.0, p / (f + 0.1))
    if f.size == 0 or not np.any(normalised > 0):
        raise KlipperRuleError("power", "(array)", "must hold power between 5 and 200 Hz")
    return f, normalised


def _remaining(values: np.ndarray, power: np.ndarray) -> np.ndarray:
    """Klipper's remaining vibration for responses ``values`` (..., bins)."""
    threshold = power.max() / VIBRATION_REDUCTION
    total = np.maximum(power - threshold, 0.0).sum()
    return np.maximum(values * power - threshold, 0.0).sum(axis=-1) / total


def klipper_vibration(shaper: Shaper, frequencies: np.ndarray, power: np.ndarray) -> float:
    """Klipper's remaining vibration of ``shaper`` on Klipper's normalised spectrum
    (from :func:`klipper_power`), at the worst of its test dampings."""
    values = residual_vibration(shaper, frequencies[None, :],
                                np.asarray(TEST_DAMPINGS)[:, None])
    return float(_remaining(values, power).max())


def klipper_smoothing(shaper: Shaper, acceleration: float = ACCELERATION,
                      square_corner_velocity: float = SQUARE_CORNER_VELOCITY) -> float:
    """Klipper's smoothing [m] of ``shaper`` at ``acceleration`` [m/s^2] (module doc)."""
    a = np.asarray(shaper.amplitudes)
    t = np.asarray(shaper.times)
    weight = 1.0 / a.sum()
    centre = float(a @ t) * weight
    lag = t - centre
    half = 0.5 * acceleration
    late = lag >= 0
    corner = float(np.sum(a[late] * (square_corner_velocity + half * lag[late]) * lag[late]))
    reversal = float(np.sum(a * half * lag * lag))
    return max(corner * weight * math.sqrt(2.0), reversal * weight)


def klipper_max_acceleration(shaper: Shaper, target: float = TARGET_SMOOTHING,
                             square_corner_velocity: float = SQUARE_CORNER_VELOCITY) -> float:
    """The largest acceleration [m/s^2] whose Klipper smoothing is at most ``target``
    [m]: smoothing grows linearly with the acceleration, so it is solved exactly (Klipper
    bisects to the same value); 0 if the corner alone exceeds it."""
    at_zero = klipper_smoothing(shaper, 0.0, square_corner_velocity)
    if at_zero > target:
        return 0.0
    # both offsets are affine in the acceleration: the maximum crosses target once
    a = np.asarray(shaper.amplitudes)
    t = np.asarray(shaper.times)
    weight = 1.0 / a.sum()
    lag = t - float(a @ t) * weight
    late = lag >= 0
    corner0 = math.sqrt(2.0) * weight * float(np.sum(a[late] * square_corner_velocity
                                                     * lag[late]))
    corner1 = math.sqrt(2.0) * weight * float(np.sum(a[late] * 0.5 * lag[late] ** 2))
    reversal1 = weight * float(np.sum(a * 0.5 * lag * lag))
    limits = [(target - corner0) / corner1 if corner1 > 0 else math.inf,
              target / reversal1 if reversal1 > 0 else math.inf]
    return float(min(limits))


def _score(smoothing: float, vibration: float) -> float:
    millimetres = 1e3 * smoothing
    return millimetres * (vibration ** 1.5 + 0.2 * vibration + 0.01)


def scan_frequencies(name: str) -> np.ndarray:
    """The frequencies Klipper tries for a family [Hz], lowest first."""
    return np.arange(LOWEST_FREQUENCY[name], MAX_SHAPER_FREQUENCY, FREQUENCY_STEP)


def fit_family(name: str, frequencies, power, max_smoothing: float | None = None
               ) -> KlipperFit:
    """Klipper's frequency for one family on the normalised spectrum (module doc).

    Vectorised over the scan: at a fixed design damping a shaper at ``F`` is the one at
    1 Hz with its times divided by ``F``, so its response at a bin ``f`` is the 1 Hz
    shaper's at ``f / F`` and its smoothing terms scale with ``1 / F`` and ``1 / F^2``."""
    f = finite_array("frequencies", frequencies, KlipperRuleError, shape=(None,))
    p = finite_array("power", power, KlipperRuleError, shape=(f.size,))
    if max_smoothing is not None and not (math.isfinite(max_smoothing) and max_smoothing > 0):
        raise KlipperRuleError("max_smoothing", max_smoothing, "must be a length > 0 [m]")
    use = f > 0
    f, p = f[use], p[use]
    if not np.any(p > 0):
        raise KlipperRuleError("power", "(array)", "must hold power above 0 Hz")
    tried = scan_frequencies(name)[::-1]  # Klipper scans from the top down
    unit = klipper_shaper(name, 1.0)
    smoothing = _scaled_smoothing(unit, tried)
    stopped = False
    if max_smoothing is not None:
        over = np.flatnonzero(smoothing > max_smoothing)
        # the scan stops at the first frequency that smooths too much, once it has one,
        # and returns the least vibration so far (no score pass)
        if over.size and over[0] > 0:
            tried, smoothing, stopped = tried[:over[0]], smoothing[:over[0]], True
    # a bin at or under the threshold adds nothing (V <= 1 for positive impulses), so
    # only the bins above it are evaluated: the same sums, a fraction of the work
    threshold = p.max() / VIBRATION_REDUCTION
    total = np.maximum(p - threshold, 0.0).sum()
    above = p > threshold
    values = residual_vibration(unit, f[above][None, None, :] / tried[:, None, None],
                                np.asarray(TEST_DAMPINGS)[None, :, None])
    vibration = (np.maximum(values * p[above] - threshold, 0.0).sum(axis=-1)
                 / total).max(axis=1)
    score = 1e3 * smoothing * (vibration ** 1.5 + 0.2 * vibration + 0.01)
    best = int(np.argmin(vibration))  # the first (highest frequency) of equal minima
    selected = best
    # of the frequencies not much worse than the least vibration, the lowest score,
    # lowest frequency first (a later one replaces it only if strictly lower)
    for k in range(-1 if stopped else tried.size - 1, -1, -1):
        if vibration[k] < vibration[best] * 1.1 and score[k] < score[selected]:
            selected = k
    frequency = float(tried[selected])
    shaper = klipper_shaper(name, frequency)
    return KlipperFit(name, frequency, float(vibration[selected]),
                      float(smoothing[selected]), float(score[selected]),
                      klipper_max_acceleration(shaper), shaper)


def _scaled_smoothing(unit: Shaper, frequencies: np.ndarray) -> np.ndarray:
    """Klipper's smoothing of ``unit`` (a 1 Hz shaper) moved to each frequency."""
    a = np.asarray(unit.amplitudes)
    t = np.asarray(unit.times)
    weight = 1.0 / a.sum()
    lag = t - float(a @ t) * weight
    late = lag >= 0
    half = 0.5 * ACCELERATION
    inverse = 1.0 / frequencies
    corner = math.sqrt(2.0) * weight * (
        SQUARE_CORNER_VELOCITY * float(np.sum(a[late] * lag[late])) * inverse
        + half * float(np.sum(a[late] * lag[late] ** 2)) * inverse ** 2)
    reversal = weight * half * float(np.sum(a * lag * lag)) * inverse ** 2
    return np.maximum(corner, reversal)


def select_family(fits) -> KlipperFit:
    """Klipper's family: in the given order, a fit replaces the one held if its score
    is 20 % lower, or 5 % lower with 10 % less smoothing."""
    held = None
    for fit in fits:
        if (held is None or fit.score * 1.2 < held.score
                or (fit.score * 1.05 < held.score and fit.smoothing * 1.1 < held.smoothing)):
            held = fit
    if held is None:
        raise KlipperRuleError("fits", "empty", "needs at least one family")
    return held


def klipper_calibration(frequencies, power, families=AUTOTUNE,
                        max_smoothing: float | None = None) -> tuple[tuple[KlipperFit, ...],
                                                                     KlipperFit]:
    """Klipper's selection on a PSD (not yet normalised): every family's fit and the
    chosen one."""
    f, p = klipper_power(frequencies, power)
    unknown = [name for name in families if name not in LOWEST_FREQUENCY]
    if unknown or not families:
        raise KlipperRuleError("families", families, f"must be some of {tuple(LOWEST_FREQUENCY)}")
    fits = tuple(fit_family(name, f, p, max_smoothing) for name in families)
    return fits, select_family(fits)
