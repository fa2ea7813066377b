"""The check after tuning (issue 23, item 6) against a time-domain oracle: a two-mode
axis driven through its base by broadband acceleration, once as commanded and once
through the shaper's impulses (delays of whole samples, so the shaper applied is the
one checked), each response simulated by scipy.signal.lsim and its Welch PSD taken.
The prediction (``|H(f)|^2`` of the impulses) must hold at every mode, and a planted
fault (the after-test shaped for another frequency, or not shaped at all) must read as
"worse than predicted"."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from cmmsd.analysis.modes import identify_modes
from cmmsd.analysis.resonance import spectrum
from cmmsd.calibration import CalibrationError
from cmmsd.calibration.verify import shaping_power_gain, verify_shaping
from cmmsd.trajectory.shapers import Shaper, design_shaper

RATE = 3200.0
MODES = ((41.0, 0.04, 0.7), (77.0, 0.07, 0.3))  # frequency [Hz], damping, residue


def _response(acceleration: np.ndarray) -> np.ndarray:
    """Base-driven transmissibility of the modes, each ``(2 z w s + w^2) / (s^2 + 2 z w
    s + w^2)``, summed by residue; plus sensor noise."""
    t = np.arange(acceleration.size) / RATE
    out = np.zeros_like(acceleration)
    for f, z, r in MODES:
        w = 2 * np.pi * f
        system = scipy.signal.lti([2 * z * w, w * w], [1, 2 * z * w, w * w])
        out += r * scipy.signal.lsim(system, acceleration, t)[1]
    return out + np.random.default_rng(5).normal(scale=0.002, size=out.size)


def _on_samples(shaper: Shaper) -> Shaper:
    times = np.round(np.asarray(shaper.times) * RATE) / RATE
    return Shaper(tuple(shaper.amplitudes), tuple(times), shaper.name)


def _shaped(acceleration: np.ndarray, shaper: Shaper) -> np.ndarray:
    out = np.zeros_like(acceleration)
    for a, t in zip(shaper.amplitudes, shaper.times):
        k = int(round(t * RATE))
        out[k:] += a * acceleration[:acceleration.size - k]
    return out


@pytest.fixture(scope="module")
def tests():
    command = np.random.default_rng(3).normal(size=int(60 * RATE))
    before = spectrum(_response(command), 1 / RATE, segment_length=4096)
    fit = identify_modes(before, f_min=10.0, f_max=400.0, n_modes=2, kind="transmissibility")
    return command, before, fit


def test_the_prediction_holds_where_the_shaper_was_applied(tests):
    command, before, fit = tests
    assert sorted(round(m.frequency) for m in fit.modes) == [41, 77]
    for shaper in (design_shaper("zv", 41.0, 0.04), design_shaper("mzv", 77.0, 0.07),
                   design_shaper("ei", 41.0, 0.04)):
        shaper = _on_samples(shaper)
        after = spectrum(_response(_shaped(command, shaper)), 1 / RATE, segment_length=4096)
        result = verify_shaping(before, after, fit, shaper)
        assert result.held, [m.to_dict() for m in result.modes]
        assert all(m.verdict == "held" for m in result.modes), \
            [(m.frequency, m.measured_db, m.predicted_db, m.verdict) for m in result.modes]
        target = min(result.modes, key=lambda m: abs(m.frequency - 1 / (2 * shaper.times[1]))
                     if shaper.name == "zv" else m.predicted_db)
        assert target.measured_db < -6.0  # the shaper removed the vibration it was made for


def test_a_shaper_that_was_not_the_one_applied_reads_worse_than_predicted(tests):
    command, before, fit = tests
    designed = _on_samples(design_shaper("zv", 41.0, 0.04))
    elsewhere = _on_samples(design_shaper("zv", 41.0 * 1.6, 0.04))
    for applied in (elsewhere, None):  # shaped for another frequency; not shaped at all
        signal = command if applied is None else _shaped(command, applied)
        after = spectrum(_response(signal), 1 / RATE, segment_length=4096)
        result = verify_shaping(before, after, fit, designed)
        at_41 = min(result.modes, key=lambda m: abs(m.frequency - 41.0))
        assert at_41.verdict == "worse than predicted" and not result.held


def test_the_jerk_ramp_is_a_moving_average():
    f = np.array([0.0, 25.0, 50.0, 100.0])
    np.testing.assert_allclose(shaping_power_gain(f, ramp_time=0.02), [1.0, 0.405284735, 0.0,
                                                                       0.0], atol=1e-9)
    two = Shaper((0.5, 0.5), (0.0, 0.01), "zv")
    np.testing.assert_allclose(shaping_power_gain(f, two), np.cos(np.pi * f * 0.01) ** 2,
                               atol=1e-12)


def test_bad_input_is_refused_with_its_name(tests):
    _, before, fit = tests
    with pytest.raises(CalibrationError, match="tolerance_db"):
        verify_shaping(before, before, fit, design_shaper("zv", 41.0), tolerance_db=-1.0)
    with pytest.raises(CalibrationError, match="shaping"):
        shaping_power_gain(np.arange(3.0))
    with pytest.raises(CalibrationError, match="ramp_time"):
        shaping_power_gain(np.arange(3.0), ramp_time=float("nan"))
