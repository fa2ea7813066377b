"""Input shapers against their defining constraints, the literature's insensitivities,
eq. (5), and an integrated oscillator."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from cmmsd import Chain, OpenLoopForce, PlanningError, plan_move, simulate
from cmmsd.trajectory import (JerkRamp, Shaper, ShaperKind, design_shaper, insensitivity,
                              residual_vibration, shape_move, worst_residual_vibration)
from cmmsd.trajectory.shapers import hump_height

ZERO_AT_DESIGN = [ShaperKind.ZV, ShaperKind.ZVD, ShaperKind.ZVDD, ShaperKind.MZV,
                  ShaperKind.EI2]  # the 2-hump EI is zero between its humps


@pytest.mark.parametrize("kind", list(ShaperKind), ids=lambda k: k.value)
@pytest.mark.parametrize("damping", [0.0, 0.02, 0.1, 0.2])
def test_design_constraints(kind, damping):
    shaper = design_shaper(kind, 8.5, damping)
    assert sum(shaper.amplitudes) == pytest.approx(1.0, abs=1e-14)
    assert all(a > 0 for a in shaper.amplitudes)
    if kind in ZERO_AT_DESIGN:
        assert residual_vibration(shaper, 8.5, damping) < 1e-12
    if kind in (ShaperKind.EI, ShaperKind.EI2, ShaperKind.EI3):
        assert hump_height(shaper, 8.5, damping) == pytest.approx(0.05, abs=1e-9)
    if kind in (ShaperKind.EI, ShaperKind.EI3) and damping == 0.0:
        # undamped, the middle hump sits on the design frequency
        assert residual_vibration(shaper, 8.5, damping) == pytest.approx(0.05, abs=1e-12)


def test_zv_family_keeps_its_zero_at_any_damping():
    for kind in ("zv", "zvd", "zvdd", "mzv"):
        assert residual_vibration(design_shaper(kind, 3.0, 0.6), 3.0, 0.6) < 1e-12


def test_zvd_and_zvdd_are_flat_at_the_design_frequency():
    for kind, order in ((ShaperKind.ZVD, 1), (ShaperKind.ZVDD, 2)):
        shaper = design_shaper(kind, 10.0, 0.05)
        h = 1e-4
        v = residual_vibration(shaper, 10.0 * np.array([1 - h, 1 + h]), 0.05)
        assert np.all(v < 10 * h ** (order + 1))  # zero derivatives up to this order


@pytest.mark.parametrize("kind, expected", [(ShaperKind.ZV, 0.06), (ShaperKind.ZVD, 0.29),
                                            (ShaperKind.EI, 0.40)], ids=["zv", "zvd", "ei"])
def test_literature_insensitivity_at_5_percent(kind, expected):
    assert insensitivity(design_shaper(kind, 5.0), 5.0) == pytest.approx(expected, abs=0.01)


def test_jerk_ramp_is_eq5_and_vanishes_at_one_period():
    w = 2 * math.pi * 8.0
    for ramp in (0.01, 0.05, 0.1, 0.2):
        expected = abs(np.sinc(ramp / (2 * math.pi / w)))  # eq. (5) / (A / w^2)
        assert residual_vibration(JerkRamp(ramp), 8.0) == pytest.approx(expected, abs=1e-14)
    assert residual_vibration(JerkRamp(1 / 8.0), 8.0) < 1e-15
    assert residual_vibration(JerkRamp(0.0), 8.0) == 1.0


def test_formula_matches_an_integrated_damped_oscillator():
    f, z = 6.0, 0.08
    w = 2 * math.pi * f
    for shaper in (design_shaper("zv", 6.6, 0.0), design_shaper("ei", 5.5, 0.1),
                   Shaper((0.3, 0.7), (0.0, 0.05))):
        # y'' + 2 z w y' + w^2 y = w^2 * u(t), u the shaped unit step
        def rhs(t, y):
            u = sum(a for a, ti in zip(shaper.amplitudes, shaper.times) if t >= ti)
            return [y[1], w * w * (u - y[0]) - 2 * z * w * y[1]]

        def envelope(solution):
            # the amplitude of the free decay about 1 at the end of the shaper
            y, v = solution.y[:, -1]
            wd = w * math.sqrt(1 - z * z)
            return math.hypot(y - 1, (v + z * w * (y - 1)) / wd)

        end = shaper.duration
        shaped = solve_ivp(rhs, (0, end), [0, 0], rtol=1e-11, atol=1e-13, max_step=1e-3,
                           method="DOP853")
        # V (Singer and Seering) is the shaped vibration at the last impulse relative to
        # the unshaped step's right after the step, 1 / sqrt(1 - z^2)
        unshaped_amplitude = 1.0 / math.sqrt(1 - z * z)
        assert envelope(shaped) / unshaped_amplitude == pytest.approx(
            float(residual_vibration(shaper, f, z)), abs=1e-9)


def test_product_of_shapers_cancels_both_modes():
    both = design_shaper("zv", 5.0, 0.02) * design_shaper("zvd", 13.0, 0.05)
    assert sum(both.amplitudes) == pytest.approx(1.0)
    assert residual_vibration(both, 5.0, 0.02) < 1e-12
    assert residual_vibration(both, 13.0, 0.05) < 1e-12


def test_worst_case_over_uncertain_damping():
    shaper = design_shaper("zv", 8.0, 0.0)
    worst = worst_residual_vibration(shaper, np.array([8.0, 9.0]), (0.0, 0.2))
    assert np.all(worst >= residual_vibration(shaper, np.array([8.0, 9.0]), 0.1))
    assert worst[0] > 0.1  # ZV designed for no damping leaves vibration once damped


@pytest.mark.parametrize("jerk", [math.inf, 34.0])
@pytest.mark.parametrize("kind", ["zv", "zvd", "ei", "3hump_ei"])
def test_shaped_moves_reach_the_target_at_rest_within_the_limits(kind, jerk):
    move = plan_move(0.9, 2.0, 4.0, jerk)
    shaped = shape_move(move, design_shaper(kind, 8.5, 0.02))
    assert shaped.duration == pytest.approx(move.duration + shaped.shaper.duration)
    t = np.linspace(0, shaped.duration, 8001)
    p, v, a, j = shaped.at(t)
    assert np.abs(v).max() <= 2.0 * (1 + 1e-12)
    assert np.abs(a).max() <= 4.0 * (1 + 1e-12)
    assert np.abs(j).max() <= jerk * (1 + 1e-12)
    end = shaped.at(np.array([shaped.duration]))  # (a bang-bang ends on a step of a)
    assert end[0][0] == pytest.approx(0.9, abs=1e-9)
    assert abs(end[1][0]) < 1e-9 and abs(end[2][0]) < 1e-9
    before = shaped.at(np.array([shaped.duration - 1e-9]))
    assert before[0][0] == pytest.approx(0.9, abs=1e-9) and abs(before[1][0]) < 1e-8
    # the simulator's reference (from the segment table) is the exact convolution
    n = int(shaped.duration / 1e-3) + 100
    trial = simulate(Chain((1.0,)), OpenLoopForce(np.zeros(n)), shaped, n)
    p_ref, v_ref, a_ref, _ = shaped.at(trial.time)
    np.testing.assert_allclose(trial.reference_position, p_ref, atol=1e-12)
    np.testing.assert_allclose(trial.reference_velocity, v_ref, atol=1e-11)
    np.testing.assert_allclose(trial.reference_acceleration, a_ref, atol=1e-10)


def test_a_zv_shaped_bang_bang_leaves_no_vibration_on_the_free_mode():
    chain = Chain((200.0, 40.0), (0.95e5,), (0.0,))
    f = chain.natural_frequencies()[1] / (2 * math.pi)
    move = plan_move(0.9, 2.0, 4.0)
    n = 2500
    for shaper, expect_quiet in ((None, False), (design_shaper("zv", f), True)):
        reference = move if shaper is None else shape_move(move, shaper)
        t = np.arange(n) * 1e-3
        # drive the chain's rigid motion exactly with the reference acceleration
        _, _, accel, _ = reference.at(t + 0.5e-3)
        trial = simulate(chain, OpenLoopForce(chain.total_mass * accel), None, n)
        stretch = trial.positions[:, 0] - trial.positions[:, 1]
        after = t > reference.duration + 0.05
        ringing = np.ptp(stretch[after])
        static = 4.0 * 40.0 / 0.95e5  # the stretch during full acceleration
        assert (ringing < 0.02 * static) == expect_quiet, ringing / static


def test_bad_shaper_input():
    with pytest.raises(PlanningError, match=r"frequency=0.0: must be > 0"):
        design_shaper("zv", 0.0)
    with pytest.raises(PlanningError, match=r"damping=1.0: must be in \[0, 1\)"):
        design_shaper("zvd", 5.0, 1.0)
    with pytest.raises(PlanningError, match=r"damping=-0.1"):
        residual_vibration(design_shaper("zv", 5.0), 5.0, -0.1)
    with pytest.raises(PlanningError, match=r"damping=0.3: must be <= 0.2 for the EI"):
        design_shaper("ei", 5.0, 0.3)
    with pytest.raises(PlanningError, match=r"kind='zzv': must be one of"):
        design_shaper("zzv", 5.0)
    with pytest.raises(PlanningError, match=r"amplitudes=.*sum to 1"):
        Shaper((0.5, 0.6), (0.0, 0.1))
    move = plan_move(0.05, 2.0, 4.0, 34.0)
    with pytest.raises(PlanningError, match=r"shaper.duration=.*longer than the move allows"):
        shape_move(move, design_shaper("zvdd", 2.0), max_duration=0.5)


@settings(max_examples=40)
@given(st.floats(2.0, 20.0), st.sampled_from(["zv", "zvd", "mzv", "ei"]))
def test_shaped_segment_table_is_exact_at_every_boundary(frequency, kind):
    # copies whose phase boundaries coincide to an ulp once broke the table
    shaped = shape_move(plan_move(0.9, 2.0, 4.0), design_shaper(kind, frequency))
    table = shaped.segments()
    for row, following in zip(table[:-1], table[1:]):
        mid = 0.5 * (row[0] + following[0])
        tau = mid - row[0]
        p, v, a, j = (x[0] for x in shaped.at(np.array([mid])))
        assert row[1] + row[2] * tau + row[3] * tau**2 / 2 + row[4] * tau**3 / 6 == \
            pytest.approx(p, abs=1e-12)
        assert row[3] + row[4] * tau == pytest.approx(a, abs=1e-9)


@pytest.mark.parametrize("kind", ["ei", "2hump_ei", "3hump_ei"])
@pytest.mark.parametrize("damping,deepest", [(0.02, 0.009), (0.1, 0.04)])
def test_damped_ei_keeps_the_design_point_not_the_other_zeros(kind, damping, deepest):
    # what the damped weighting exp(-z w t_i) really keeps: V at the design frequency is
    # the undamped design's there (0 for the 2-hump EI); the undamped design's other zeros
    # become shallow minima (measured 0.15-0.8 % at 0.02, 0.5-3.8 % at 0.1), not zeros
    ratio = np.linspace(0.3, 1.7, 140_001)
    undamped = residual_vibration(design_shaper(kind, 1.0, 0.0), ratio, 0.0)
    inner = (undamped[1:-1] < undamped[:-2]) & (undamped[1:-1] <= undamped[2:])
    zeros = ratio[1:-1][inner & (undamped[1:-1] < 1e-3)]
    damped = design_shaper(kind, 1.0, damping)
    v = residual_vibration(damped, ratio, damping)
    for zero in zeros:
        if abs(zero - 1.0) < 1e-3:
            assert residual_vibration(damped, 1.0, damping) == pytest.approx(0.0, abs=1e-12)
            continue
        minimum = v[np.abs(ratio - zero) < 0.08].min()
        assert 1e-3 < minimum < deepest
    assert hump_height(damped, 1.0, damping) == pytest.approx(0.05, abs=1e-9)


@pytest.mark.parametrize("kind", ["ei", "2hump_ei", "3hump_ei"])
def test_klipper_ei_definition_keeps_the_undamped_tolerance(kind):
    # Klipper weights the undamped EI by K^i and stops: its humps stay below V_tol
    undamped = design_shaper(kind, 40.0, 0.0)
    klipper = design_shaper(kind, 40.0, 0.1, ei_definition="klipper")
    k = math.exp(-0.1 * math.pi / math.sqrt(1 - 0.01))
    weights = np.array(undamped.amplitudes) * k ** np.arange(len(undamped.amplitudes))
    np.testing.assert_allclose(klipper.amplitudes, weights / weights.sum(), rtol=1e-12)
    assert hump_height(klipper, 40.0, 0.1) < 0.05
    assert hump_height(design_shaper(kind, 40.0, 0.1), 40.0, 0.1) == pytest.approx(0.05,
                                                                                   abs=1e-9)
    with pytest.raises(PlanningError, match="ei_definition"):
        design_shaper(kind, 40.0, 0.1, ei_definition="marlin")
