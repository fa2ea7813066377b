"""The Jerk Tuning Algorithm in simulation."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from cmmsd import AccelerationFeedback, Chain, LearningError, plan_move, simulate
from cmmsd.learning import (ModalMassEstimator, regression_signals, run_jerk_tuning,
                            stop_stage_mean)

CHAIN = Chain((200.0, 40.0), (0.95e5,), (80.0,))
N_SAMPLES = 2000


def noiseless_trial(masses, jerk):
    move = plan_move(0.9, 2.0, 4.0, jerk)
    controller = AccelerationFeedback.from_bandwidth(masses, 2 * np.pi * 10)
    return simulate(CHAIN, controller, move, N_SAMPLES), move


@pytest.mark.parametrize("tune_jerk", [False, True])
def test_estimator_converges_to_the_true_masses_without_noise(tune_jerk):
    estimator = ModalMassEstimator((100.0, 10.0), (100.0, 100.0), measurement_std=1.0,
                                   drift_std=0.0, n_samples=N_SAMPLES)
    records = run_jerk_tuning(noiseless_trial, estimator, 5, stiffnesses=(0.95e5,),
                              a_max=4.0, tune_jerk=tune_jerk)
    np.testing.assert_allclose(records[-1].learned_masses, CHAIN.masses, rtol=5e-3)
    if tune_jerk:
        assert records[0].jerk == pytest.approx(65.08, abs=0.01)
        assert records[-1].jerk == pytest.approx(34.0, rel=0.01)
    else:
        assert all(math.isinf(r.jerk) for r in records)
    # each record's masses are the previous record's learned masses
    for before, after in zip(records, records[1:]):
        assert after.masses == before.learned_masses


def test_regression_is_consistent_with_the_true_masses():
    trial, move = noiseless_trial((150.0, 20.0), math.inf)
    accelerations, force = regression_signals(trial)
    residual = force - accelerations @ np.asarray(CHAIN.masses)
    window = (trial.time > move.deceleration_start) & (trial.time < move.duration)
    rms = np.sqrt(np.mean(force[window] ** 2))
    assert np.sqrt(np.mean(residual[window] ** 2)) < 1e-3 * rms


def test_estimator_shapes_and_prior():
    estimator = ModalMassEstimator((100.0, 10.0), (50.0, 20.0), 5.0, 0.1, 300)
    assert estimator.masses.shape == (300, 2)
    assert estimator.covariances.shape == (300, 2, 2)
    np.testing.assert_array_equal(estimator.covariances[7], np.diag([2500.0, 400.0]))
    with pytest.raises(LearningError, match="accelerations"):
        estimator.update(np.zeros((300, 3)), np.zeros(300))
    with pytest.raises(LearningError, match="force"):
        estimator.update(np.zeros((300, 2)), np.zeros(299))
    with pytest.raises(LearningError, match="accelerations"):
        estimator.update(np.full((300, 2), np.nan), np.zeros(300))


def test_stop_stage_mean_takes_the_window():
    masses = np.arange(20.0).reshape(10, 2)
    t = np.arange(10) * 0.1
    np.testing.assert_allclose(stop_stage_mean(masses, t, 0.25, 0.55), [8.0, 9.0])
    with pytest.raises(LearningError, match="stop stage"):
        stop_stage_mean(masses, t, 5.0, 6.0)


def test_pooled_learner_converges_without_noise():
    from cmmsd.learning import PooledLearner

    learner = PooledLearner((100.0, 10.0), 100.0, measurement_std=1.0, friction=None,
                            drift_std=0.0)
    records = run_jerk_tuning(noiseless_trial, learner, 4, stiffnesses=(0.95e5,), a_max=4.0,
                              tune_jerk=False)
    np.testing.assert_allclose(records[-1].learned_masses, CHAIN.masses, rtol=5e-3)


def test_pooled_learner_recovers_the_simulated_friction():
    from cmmsd import MotorFriction
    from cmmsd.learning import PooledLearner

    from cmmsd import Path

    friction = MotorFriction(coulomb=15.0, viscous=30.0)

    def trial_with_friction(masses, jerk):
        # out and back: only a velocity of both signs separates Coulomb friction from an
        # offset (on a one-way move sign(v) is 1 whenever the axis moves)
        out = plan_move(0.45, 1.0, 4.0, jerk)
        back = plan_move(-0.45, 1.0, 4.0, jerk, start=0.45)
        path = Path.sequence([out, back], dwell=0.1)
        controller = AccelerationFeedback.from_bandwidth(masses, 2 * np.pi * 10)
        return simulate(CHAIN, controller, path, 3000, friction=friction), path

    learner = PooledLearner((100.0, 10.0), 100.0, measurement_std=1.0, drift_std=0.0)
    records = run_jerk_tuning(trial_with_friction, learner, 4, stiffnesses=(0.95e5,),
                              a_max=4.0, tune_jerk=False, fixed_jerk=60.0)
    parameters = learner.parameters
    assert parameters["viscous"] == pytest.approx(30.0, rel=0.05)
    assert parameters["coulomb"] == pytest.approx(15.0, rel=0.1)
    assert abs(parameters["offset"]) < 1.0
    np.testing.assert_allclose(records[-1].learned_masses, CHAIN.masses, rtol=0.01)


@given(st.integers(2, 8).flatmap(lambda n: st.tuples(
    st.lists(st.floats(0.5, 500.0), min_size=n, max_size=n),
    st.lists(st.floats(1e3, 1e7), min_size=n - 1, max_size=n - 1))))
@settings(max_examples=60, deadline=None, derandomize=True)
def test_the_first_mode_of_the_jerk_rule_is_the_chain_s(chain_values):
    """jerk_from_masses's tridiagonal first mode equals Chain.natural_frequencies()[1]
    (scipy's generalised eigh of the full matrices), to 1e-9 relative."""
    from cmmsd.learning.jerk_tuning import first_mode

    masses, stiffnesses = (tuple(v) for v in chain_values)
    chain = Chain(masses, stiffnesses, (0.0,) * len(stiffnesses))
    assert first_mode(masses, stiffnesses) == pytest.approx(chain.natural_frequencies()[1],
                                                            rel=1e-9)
