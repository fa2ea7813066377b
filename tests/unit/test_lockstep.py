"""The lockstep batch kernel (cmmsd.sim.lockstep) against the one-trial-at-a-time kernel:
the same metrics bit for bit, over randomised batches of one plant, one reference and
one controller kind (friction events peeled to the scalar path included), and the same
refusal for a trial that diverges."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from cmmsd import (AccelerationFeedback, CascadeController, Chain, MotorFriction, Sensors,
                   SimulationError, TrialSpec, plan_move, simulate, simulate_batch)
from cmmsd.model import Actuator

DRIVES = (Actuator(), Actuator.realistic(force_limit=900.0),
          Actuator(current_loop_time_constant=2e-4))
SENSORS = (Sensors.ideal(), Sensors(encoder_resolution=1e-6, accelerometer_noise=0.05,
                                    force_noise=1.0, accelerometer_bias=0.01),
           Sensors(encoder_resolution=5e-7, accelerometer_noise=0.02,
                   accelerometer_bandwidth=200.0))


def _chain(n: int, rng) -> Chain:
    masses = tuple(rng.uniform(20.0, 250.0, n))
    return Chain(masses, tuple(rng.uniform(3e4, 2e5, n - 1)), tuple(rng.uniform(5.0, 120.0,
                                                                                n - 1)))


def random_friction_and_move(rng, dry: bool):
    """A motor friction (none unless ``dry``) and a move, drawn for a property test."""
    friction = MotorFriction(coulomb=rng.uniform(2, 15), viscous=rng.uniform(0, 8),
                             static=rng.uniform(15, 25)) if dry else MotorFriction()
    move = plan_move(rng.uniform(-0.5, 0.5) or 0.1, 1.5, 3.0, rng.choice([math.inf, 40.0]))
    return friction, move


def random_law(chain: Chain, rng, cascade: bool):
    """A cascade (filter and feed-forward drawn) or an AF law placed from masses 0.7-1.05
    times the chain's, for a property test."""
    if cascade:
        return CascadeController(rng.uniform(8, 20), chain.total_mass * rng.uniform(20, 60),
                                 rng.uniform(0.02, 0.1), bool(rng.integers(2)),
                                 rng.uniform(0, 1) * chain.total_mass, rng.choice([0.0, 1e-3]))
    return AccelerationFeedback.from_bandwidth(
        tuple(np.array(chain.masses) * rng.uniform(0.7, 1.05, chain.n_masses)), 2 * np.pi * 6)


@settings(max_examples=25)
@given(n=st.integers(1, 3), drive=st.integers(0, 2), sensors=st.integers(0, 2),
       dry=st.booleans(), cascade=st.booleans(), seed=st.integers(0, 2**31 - 1),
       n_trials=st.integers(1, 40))
def test_lockstep_metrics_are_those_of_one_trial_at_a_time(n, drive, sensors, dry, cascade,
                                                            seed, n_trials):
    rng = np.random.default_rng(seed)
    chain = _chain(n, rng)
    friction, move = random_friction_and_move(rng, dry)
    specs = [TrialSpec(chain, random_law(chain, rng, cascade), move, friction)
             for _ in range(n_trials)]
    kwargs = dict(sensors=SENSORS[sensors], actuator=DRIVES[drive],
                  chunk_size=int(rng.integers(1, 64)))
    # a SeedSequence per call: spawning from one twice gives other children
    try:
        one_at_a_time = simulate_batch(specs, 1200, lockstep=False,
                                       seeds=np.random.SeedSequence(seed), **kwargs)
    except SimulationError as error:  # a diverging draw: both refuse it alike
        with pytest.raises(SimulationError) as second:
            simulate_batch(specs, 1200, lockstep=True, seeds=np.random.SeedSequence(seed),
                           **kwargs)
        assert str(second.value) == str(error)
        return
    together = simulate_batch(specs, 1200, lockstep=True, seeds=np.random.SeedSequence(seed),
                              **kwargs)
    for name, values in one_at_a_time.metrics.items():
        assert np.array_equal(together.metrics[name], values, equal_nan=True), name


def test_friction_events_are_peeled_and_match_single_runs():
    """The Section V axis with stick-slip: many events in the lockstep's scalar path, and
    each trial's metrics equal simulate's own."""
    chain = Chain((200.0, 40.0), (0.95e5,), (80.0,))
    friction = MotorFriction(coulomb=10.0, viscous=5.0, static=12.0)
    move = plan_move(0.9, 2.0, 4.0, 34.0)
    sensors = Sensors(encoder_resolution=1e-6, accelerometer_noise=0.02, force_noise=2.0)
    rng = np.random.default_rng(1)
    specs = [TrialSpec(chain, AccelerationFeedback.from_bandwidth(
        (rng.uniform(120, 210), rng.uniform(20, 42)), 2 * np.pi * 10), move, friction)
        for _ in range(16)]
    seeds = np.random.SeedSequence(5)
    batch = simulate_batch(specs, 2500, seeds=seeds, sensors=sensors)
    for i, (spec, child) in enumerate(zip(specs, np.random.SeedSequence(5).spawn(len(specs)))):
        trial = simulate(chain, spec.controller, move, 2500, friction=friction, sensors=sensors,
                         rng=np.random.default_rng(child))
        assert trial.stuck.any()  # the motor did stick: events happened
        for name, value in trial.metrics.items():
            assert batch.metrics[name][i] == value, (i, name)


def test_a_diverging_trial_is_refused_as_one_at_a_time_refuses_it():
    chain = Chain((200.0, 40.0), (0.95e5,), (80.0,))
    move = plan_move(0.9, 2.0, 4.0, 34.0)
    good = AccelerationFeedback.from_bandwidth((200.0, 40.0), 2 * np.pi * 10)
    bad = AccelerationFeedback.from_bandwidth((200.0, 200.0), 2 * np.pi * 10)  # m2 5x: unstable
    specs = [TrialSpec(chain, good, move)] * 5 + [TrialSpec(chain, bad, move)] * 3
    messages = []
    for lockstep in (False, True):
        with pytest.raises(SimulationError, match=r"specs\[5\].controller") as error:
            simulate_batch(specs, 3000, seeds=np.random.SeedSequence(0), lockstep=lockstep)
        # (a fresh SeedSequence each time)
        messages.append(str(error.value))
    assert messages[0] == messages[1]


FUSED_DRIVES = (Actuator(), Actuator(force_limit=400.0, computation_delay=True),
                Actuator(force_limit=150.0))


@settings(max_examples=25, deadline=None)
@given(drive=st.integers(0, 2), noisy=st.booleans(), dry=st.booleans(),
       cascade=st.booleans(), seed=st.integers(0, 2**31 - 1),
       n_trials=st.sampled_from([1, 7, 64, 65, 130, 150]),  # blocks of 64, whole or not
       offset=st.sampled_from([0.0, 0.0, 2e-3, -0.05]))
def test_fused_pass_is_bit_for_bit_the_pass_per_phase(drive, noisy, dry, cascade, seed,
                                                      n_trials, offset):
    """The paper's shape (two masses, no lag, no accelerometer filter) runs in the fused
    pass (lockstep.run_lockstep_fused, blocks of 64 trials: 150 trials are three blocks,
    the last one partial): every metric bit for bit that of the pass-per-phase kernel
    and of one trial at a time, through saturation, the computation delay, the start
    check (trials started off the move's start), stick-slip and the cascade's filter."""
    from cmmsd.control.supervision import Supervision
    from cmmsd.sim import lockstep
    import sys

    with pytest.MonkeyPatch.context() as monkeypatch:
        simulate_module = sys.modules["cmmsd.sim.simulate"]
        calls = []
        fused = lockstep.run_lockstep_fused

        def counting(*args):
            calls.append(args[0].shape[1])
            return fused(*args)

        monkeypatch.setattr(lockstep, "run_lockstep_fused", counting)
        rng = np.random.default_rng(seed)
        chain = _chain(2, rng)
        friction, move = random_friction_and_move(rng, dry)
        specs = []
        for i in range(n_trials):
            start = move.start + (offset if i % 3 == 0 else 0.0)
            specs.append(TrialSpec(chain, random_law(chain, rng, cascade), move, friction,
                                   initial_state=np.array([start, start, 0.0, 0.0])))
        sensors = Sensors(encoder_resolution=1e-6, accelerometer_noise=0.05, force_noise=0.0) \
            if noisy else Sensors.ideal()
        kwargs = dict(sensors=sensors, actuator=FUSED_DRIVES[drive],
                      supervision=Supervision(start_tolerance=1e-3))
        results = {}
        for name, lockstep_on, fused_on in (("fused", True, True), ("per phase", True, False),
                                            ("one at a time", False, True)):
            monkeypatch.setattr(simulate_module, "LOCKSTEP_FUSED", fused_on)
            try:
                results[name] = simulate_batch(specs, 1500, lockstep=lockstep_on,
                                               seeds=np.random.SeedSequence(seed), **kwargs)
            except SimulationError as error:
                results[name] = str(error)
        assert sum(calls) == n_trials  # the fused pass ran every trial once, in its run only
        if isinstance(results["one at a time"], str):
            assert results["fused"] == results["per phase"] == results["one at a time"]
            return
        for name, values in results["one at a time"].metrics.items():
            for kernel in ("fused", "per phase"):
                assert np.array_equal(results[kernel].metrics[name], values, equal_nan=True), \
                    (kernel, name)
