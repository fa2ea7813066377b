"""klipper.cfg when the recommendation is not a Klipper shaper (issue 23, item 3): the
recommendation's own rule among Klipper's families, never the least vibration whatever
it costs, both costs stated, and max_accel advice."""

from __future__ import annotations

import re
from types import SimpleNamespace

import pytest

from cmmsd.calibration.recommend import Candidate, CalibrationSettings
from cmmsd.io.calibration_files import klipper_choice, klipper_section


def candidate(name, vibration, move_time, smoothing, frequency=50.0, design_damping=0.1):
    # Klipper's measures: twice cmmsd's smoothing, max_accel from it as Klipper's rule
    # would (0.12 mm at 5000 mm/s^2 scaled, no corner term here)
    return Candidate(name=name, frequency=frequency, design_damping=design_damping,
                     remaining_vibration=vibration, remaining_at_design=vibration,
                     duration=0.02, smoothing=smoothing,
                     max_acceleration_for_smoothing=1e-4 / (smoothing / 5.0),
                     reference_move_time=move_time, time_lost=move_time - 0.2,
                     klipper_vibration=vibration / 2, klipper_smoothing=2 * smoothing,
                     klipper_max_acceleration=1.2e-4 / (2 * smoothing / 5.0))


def calibration(candidates, recommended):
    return SimpleNamespace(candidates=tuple(candidates), recommended=recommended,
                           settings=CalibrationSettings(), design_damping=0.1)


def test_a_jerk_recommendation_writes_the_rule_s_klipper_choice_with_both_costs():
    jerk = candidate("jerk", 0.010, 0.230, 4e-4, frequency=20.0)
    ei3 = candidate("3hump_ei", 0.011, 0.300, 3e-4)  # the least vibration of Klipper's
    mzv = candidate("mzv", 0.014, 0.240, 5e-5)       # within the 5 % tolerance, faster
    zv = candidate("zv", 0.080, 0.210, 2e-5)         # fastest, but over the tolerance
    cal = calibration([jerk, ei3, mzv, zv], jerk)
    assert klipper_choice(cal) is mzv  # not 3hump_ei (least vibration), not zv (fastest)
    text = klipper_section(cal, "y")
    assert "shaper_type_y: mzv" in text and "shaper_freq_y: 50.0" in text
    assert "NOT the recommendation" in text
    assert re.search(r"recommended: jerk at 20\.0 Hz: 1\.00 % .* 0\.4 mm smoothing", text)
    assert re.search(r"written: +mzv at 50\.0 Hz: 1\.40 % .* 0\.05 mm smoothing", text)
    assert "objective machine" in text
    # max_accel: the candidate's own figure by Klipper's rule: 5 * 0.12 / 0.1
    assert "at most 6000 mm/s^2" in text and "Klipper's rule" in text


def test_a_damping_above_klipper_s_limit_is_clamped_and_said():
    ei3 = candidate("3hump_ei", 0.011, 0.300, 3e-4, design_damping=0.25)
    text = klipper_section(calibration([ei3], ei3), "x")
    assert "damping_ratio_x: 0.200" in text and "above the 0.2 Klipper accepts" in text


def test_a_klipper_recommendation_is_written_as_it_is():
    mzv = candidate("mzv", 0.014, 0.240, 5e-5)
    cal = calibration([mzv, candidate("ei", 0.012, 0.26, 8e-5)], mzv)
    text = klipper_section(cal, "x")
    assert klipper_choice(cal) is mzv and "NOT the recommendation" not in text
    assert "shaper_type_x: mzv" in text


@pytest.mark.parametrize("axis", ["z"])
def test_no_key_is_written_for_an_axis_klipper_cannot_shape(axis):
    mzv = candidate("mzv", 0.014, 0.240, 5e-5)
    text = klipper_section(calibration([mzv], mzv), axis)
    assert "shaper_type" not in text and "z axis" in text


def test_an_unresolved_damping_designs_over_the_default_range_not_its_bound():
    """Issue 23, build item 2: a mode whose damping the data cannot resolve gets the
    stated default range, never 0 to the resolution's bound (0.216 here)."""
    from cmmsd.calibration.recommend import DEFAULT_DAMPING_RANGE, _damping_range

    resolved = SimpleNamespace(damping=0.05, damping_std=0.005, damping_bound=None)
    unresolved = SimpleNamespace(damping=None, damping_std=None, damping_bound=0.216)
    settings = CalibrationSettings()
    (low, high), source = _damping_range(SimpleNamespace(modes=[resolved, unresolved]),
                                         settings)
    assert (low, high) == (0.04, 0.15) and "not the resolution's bound" in source
    assert DEFAULT_DAMPING_RANGE == (0.075, 0.15)  # Klipper's test dampings
    (low, high), _ = _damping_range(SimpleNamespace(modes=[resolved]), settings)
    assert (low, high) == pytest.approx((0.04, 0.06))
    assert _damping_range(SimpleNamespace(modes=[unresolved]), settings)[0] == \
        DEFAULT_DAMPING_RANGE
    given = CalibrationSettings(damping_range=(0.075, 0.15))
    assert _damping_range(SimpleNamespace(modes=[unresolved]), given) == (
        (0.075, 0.15), "given")
