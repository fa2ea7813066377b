"""Faults while learning on the Section V axis: sensor dropouts and stuck sensors, spikes,
force saturation, a 30 % mass change, and data that would give implausible masses. The
default learner (pooled, friction terms) keeps learning or rolls back, and says so."""

import dataclasses

import numpy as np
import pytest

from cmmsd import AccelerationFeedback, Actuator, Chain, MotorFriction, Sensors, plan_move, simulate
from cmmsd.learning import PooledLearner, StabilityGuard, run_jerk_tuning

AXIS = Chain((200.0, 40.0), (0.95e5,), (80.0,))
FRICTION = MotorFriction(10.0, 5.0, 12.0)
N = 2500


def run_learning(fault=None, chain_at=lambda k: AXIS, actuator=Actuator(), iterations=5,
                 guard=None):
    streams = iter(np.random.SeedSequence(8).spawn(iterations))
    learner = PooledLearner((100.0, 10.0), 100.0, measurement_std=5.0)
    count = {"k": 0}

    def run(masses, jerk):
        k = count["k"]
        count["k"] += 1
        move = plan_move(0.9, 2.0, 4.0, jerk)
        trial = simulate(chain_at(k), AccelerationFeedback.from_bandwidth(masses, 2 * np.pi * 10),
                         move, N, friction=FRICTION, sensors=Sensors(), actuator=actuator,
                         rng=np.random.default_rng(next(streams)))
        return (fault(k, trial) if fault else trial), move

    records = run_jerk_tuning(run, learner, iterations, stiffnesses=(0.95e5,), a_max=4.0,
                              tune_jerk=True, guard=guard)
    return records, learner


def close(masses, true, tolerance=0.02):
    return np.all(np.abs(np.asarray(masses) / np.asarray(true) - 1) <= tolerance)


def test_accelerometer_dropout_is_left_out():
    def dropout(k, trial):
        if k != 1:
            return trial
        accelerometers = trial.accelerometers.copy()
        accelerometers[700:1000] = np.nan
        return dataclasses.replace(trial, accelerometers=accelerometers)

    records, learner = run_learning(dropout)
    assert any("NaN or stuck" in e for e in learner.events)
    assert close(records[-1].learned_masses, AXIS.masses)


def test_stuck_accelerometer_is_detected():
    def stuck(k, trial):
        if k != 1:
            return trial
        accelerometers = trial.accelerometers.copy()
        accelerometers[600:900] = accelerometers[600]
        return dataclasses.replace(trial, accelerometers=accelerometers)

    records, learner = run_learning(stuck)
    assert any("NaN or stuck" in e for e in learner.events)
    assert close(records[-1].learned_masses, AXIS.masses)


def test_force_spikes_are_gated():
    def spikes(k, trial):
        force = trial.force_measured.copy()
        force[np.random.default_rng(k).choice(N, 15, replace=False)] += 4000.0
        return dataclasses.replace(trial, force_measured=force)

    records, learner = run_learning(spikes)
    assert any("spikes in the raw signals" in e for e in learner.events)
    assert close(records[-1].learned_masses, AXIS.masses)


def test_force_saturation_does_not_bias_the_masses():
    records, _ = run_learning(actuator=Actuator(force_limit=800.0))
    saturated = records[0].trial.force
    assert np.abs(saturated).max() == pytest.approx(800.0)
    assert close(records[-1].learned_masses, AXIS.masses)


def test_a_30_percent_mass_change_is_detected_and_relearned():
    heavier = Chain((200.0, 52.0), (0.95e5,), (80.0,))
    records, learner = run_learning(chain_at=lambda k: AXIS if k < 2 else heavier,
                                    iterations=6)
    assert close(records[1].learned_masses, AXIS.masses)
    assert any("change of the masses" in e for e in learner.events)
    assert close(records[-1].learned_masses, heavier.masses)


def test_implausible_data_are_rolled_back():
    def scale_error(k, trial):
        if k != 2:
            return trial
        return dataclasses.replace(trial, accelerometers=trial.accelerometers * 40.0)

    records, learner = run_learning(scale_error)
    assert any("rolled back" in e for e in learner.events)
    # the masses applied never came from the bad trial
    assert all(close(r.masses, AXIS.masses, 0.05) for r in records[2:])
    assert close(records[-1].learned_masses, AXIS.masses)


def test_a_learner_says_when_the_masses_are_not_told_apart():
    # a rigid-looking chain (a very stiff spring, its mode at 616 Hz, sampled at 10 kHz):
    # both masses move as one and only their sum is identifiable
    stiff = Chain((200.0, 40.0), (5e8,), (2000.0,))
    learner = PooledLearner((100.0, 10.0), 100.0, measurement_std=5.0)
    move = plan_move(0.9, 2.0, 4.0, 34.0)
    trial = simulate(stiff, AccelerationFeedback.from_bandwidth((200.0, 40.0), 2 * np.pi * 10),
                     move, 12_000, period=1e-4, friction=FRICTION, sensors=Sensors(),
                     rng=np.random.default_rng(3))
    learner.update(trial, move)
    assert any("do not excite the masses separately" in e for e in learner.events)
    # the Section V axis, whose load rings against the motor, raises no such warning
    _, normal = run_learning(iterations=2)
    assert not any("do not excite" in e for e in normal.events)


GUARD = StabilityGuard(stiffnesses=(0.95e5,), dampings=(80.0,), bandwidth=2 * np.pi * 10,
                       period=1e-3)


def test_masses_that_would_destabilise_the_loop_are_never_applied():
    # from trial 2 on, the load's accelerometer reads half (a gain fault): the learner
    # sees a load twice as heavy, within its plausibility range (3x), and learns it; AF
    # with m2 = 80 kg on the real 40 kg load is unstable (positive acceleration feedback)
    def half_gain(k, trial):
        if k < 2:
            return trial
        return dataclasses.replace(trial, accelerometers=trial.accelerometers * 0.5)

    unguarded, _ = run_learning(half_gain, iterations=4)
    assert unguarded[-1].masses[1] == pytest.approx(80.0, rel=0.05)  # applied without guard
    assert GUARD.spectral_radius(unguarded[-1].masses, AXIS.masses) > 1.0

    records, _ = run_learning(half_gain, iterations=4, guard=GUARD)
    assert records[0].refused is None and records[1].refused is None
    assert all(r.refused and "unstable" in r.refused for r in records[2:])
    for r in records:  # every applied parameter set is stable on the real axis
        assert GUARD.spectral_radius(r.masses, AXIS.masses) < 1.0
    assert close(records[-1].masses, AXIS.masses)


def test_the_guard_does_not_refuse_good_learning():
    records, _ = run_learning(iterations=3, guard=GUARD)
    assert all(r.refused is None for r in records)
    assert close(records[-1].learned_masses, AXIS.masses)
