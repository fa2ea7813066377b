"""The controllers compare like with like: the encoder's backward difference against the
reference's own backward difference (both estimate the velocity half a sample back)."""

import math

import numpy as np

from cmmsd import AccelerationFeedback, Chain, plan_move, simulate
from cmmsd.io.report import PAPER_THRESHOLDS
from cmmsd.sim import Sensors


def test_theorem_1_sampled_tracking_error_is_at_the_sampling_and_quantisation_level():
    """Exact masses, no friction, no noise: what is left of Theorem 1's tracking error is
    the zero-order hold of a force that changes within the sample (about Ts/2 of the
    jerk's force rate over the PD stiffness) and the encoder's resolution."""
    axis = Chain((200.0, 40.0), (0.95e5,), (80.0,))
    jerk, period, bandwidth = 34.0, 1e-3, 2 * math.pi * 10
    move = plan_move(0.9, 2.0, 4.0, jerk)
    controller = AccelerationFeedback.from_bandwidth(axis.masses, bandwidth)
    trial = simulate(axis, controller, move, 2500, period=period,
                     sensors=Sensors(encoder_resolution=1e-6, accelerometer_noise=0.0,
                                     force_noise=0.0))
    error = np.abs(trial.reference_position - trial.positions[:, 0])
    hold = period / 2 * axis.total_mass * jerk / controller.proportional_gain
    assert error.max() <= 1.5 * hold + 1e-6
    assert hold < 6e-6  # 5.2 um here, against 64 um with v_ref(t_k) in the comparison
    # without quantisation the same bound holds, and the error is not below half of it
    # (the hold is what remains, not a lucky cancellation)
    ideal = simulate(axis, controller, move, 2500, period=period)
    unquantised = np.abs(ideal.reference_position - ideal.positions[:, 0]).max()
    assert 0.5 * hold <= unquantised <= 1.5 * hold


def test_the_controllers_see_the_references_backward_difference():
    axis = Chain((200.0, 40.0), (0.95e5,), (80.0,))
    move = plan_move(0.9, 2.0, 4.0, 34.0)
    controller = AccelerationFeedback.from_bandwidth(axis.masses, 2 * math.pi * 10)
    trial = simulate(axis, controller, move, 300)
    x, a = trial.reference_position, trial.reference_acceleration
    v = np.diff(x, prepend=x[0]) / trial.period
    enc = trial.encoder
    v_enc = np.diff(enc, prepend=enc[0]) / trial.period
    k1, k2 = controller.derivative_gain, controller.proportional_gain
    expected = 200.0 * a + k1 * (v - v_enc) + k2 * (x - enc) + 40.0 * trial.accelerometers[:, 0]
    np.testing.assert_allclose(trial.force, expected, rtol=1e-12, atol=1e-9)


def test_the_reports_thresholds_are_the_papers_numbers():
    assert PAPER_THRESHOLDS == {"convergence_iterations": 3, "initial_jerk": 65.0,
                                "learned_jerk": 34.0, "rise_time_gain_pct": 20.0,
                                "overshoot_limit_mm": 0.2, "cycle_time_gain_pct": 10.0}
