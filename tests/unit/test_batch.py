"""Batches: bit-identical to single runs, metrics equal to those of the stored signals."""

import math

import numpy as np
import pytest

from cmmsd import (AccelerationFeedback, CascadeController, Chain, MotorFriction, Sensors,
                   SimulationError, TrialSpec, plan_move, simulate, simulate_batch)
from cmmsd.analysis import CYCLE_TOLERANCE, RISE_TOLERANCE, overshoot, settling_time
from cmmsd.sim import METRIC_NAMES

SENSORS = Sensors()
N_SAMPLES = 1500


def specs():
    rng = np.random.default_rng(0)
    moves = [plan_move(0.9, 2.0, 4.0, j) for j in (math.inf, 34.0, 65.0)]
    out = []
    for i in range(23):
        m2 = rng.uniform(20, 60)
        chain = Chain((200.0, m2), (0.95e5,), (80.0,),
                      hardening=(2e10,) if i % 7 == 3 else None)
        friction = MotorFriction(10.0, 5.0, 12.0) if i % 2 else MotorFriction()
        controller = (AccelerationFeedback.from_bandwidth((rng.uniform(100, 200), m2 * 0.8),
                                                          2 * np.pi * 10)
                      if i % 3 else CascadeController.symmetric_optimum(200 + m2, 1e-3))
        out.append(TrialSpec(chain, controller, moves[i % 3], friction))
    return out


def single(spec, generator):
    return simulate(spec.chain, spec.controller, spec.reference, N_SAMPLES,
                    friction=spec.friction, sensors=SENSORS, rng=generator)


def python_metrics(trial, move):
    t = trial.time
    motor, load = trial.positions[:, 0], trial.positions[:, -1]
    return {
        "rise_time": settling_time(t, motor, move.target, RISE_TOLERANCE),
        "cycle_time": settling_time(t, load, move.target, CYCLE_TOLERANCE),
        "motor_overshoot": overshoot(motor, move.start, move.target),
        "load_overshoot": overshoot(load, move.start, move.target),
        "rms_tracking_error": float(np.sqrt(np.mean((trial.reference_position - motor) ** 2))),
        "max_force": float(np.abs(trial.force).max()),
    }


@pytest.mark.parametrize("chunk_size", [512, 5])
def test_batch_equals_single_runs_bit_for_bit(chunk_size):
    batch_specs = specs()
    seeds = np.random.SeedSequence(2024)
    result = simulate_batch(batch_specs, N_SAMPLES, seeds=seeds, sensors=SENSORS,
                            chunk_size=chunk_size)
    children = np.random.SeedSequence(2024).spawn(len(batch_specs))
    for i, spec in enumerate(batch_specs):
        trial = single(spec, np.random.default_rng(children[i]))
        for name in METRIC_NAMES:  # the same trial, computed in parallel: every bit equal
            assert result.metrics[name][i] == trial.metrics[name], (i, name)


def test_streaming_metrics_equal_the_definitions_on_the_signals():
    for spec in specs()[:9]:
        trial = single(spec, np.random.default_rng(3))
        for name, value in python_metrics(trial, spec.reference).items():
            got = trial.metrics[name]
            if math.isinf(value):
                assert math.isinf(got), name
            else:
                assert got == pytest.approx(value, rel=1e-12, abs=1e-15), name


def test_batch_runs_on_the_reference_engine_too():
    batch_specs = specs()[:4]
    a = simulate_batch(batch_specs, 300, seeds=np.random.SeedSequence(1), sensors=SENSORS)
    b = simulate_batch(batch_specs, 300, seeds=np.random.SeedSequence(1), sensors=SENSORS,
                       engine="reference")
    for name in METRIC_NAMES:
        np.testing.assert_allclose(a.metrics[name], b.metrics[name], rtol=1e-9, atol=1e-12)


def test_batch_refuses_trials_that_disagree():
    spec = specs()[1]
    seeds = np.random.SeedSequence(0)
    with pytest.raises(SimulationError, match=r"specs\[1\].n_samples=99: must equal"):
        simulate_batch([spec, TrialSpec(spec.chain, spec.controller, spec.reference,
                                        n_samples=99)], 100, seeds=seeds)
    with pytest.raises(SimulationError, match=r"specs\[1\].period=0.002: must equal"):
        simulate_batch([spec, TrialSpec(spec.chain, spec.controller, spec.reference,
                                        period=0.002)], 100, seeds=seeds)
    three = Chain((1.0, 1.0, 1.0), (10.0, 10.0), (0.0, 0.0))
    with pytest.raises(SimulationError, match=r"specs\[1\].chain=.*N = 2"):
        simulate_batch([spec, TrialSpec(three, CascadeController(14, 100, 0.01), None)], 100,
                       seeds=seeds)
    with pytest.raises(SimulationError, match="seeds"):
        simulate_batch([spec], 100, seeds=1)


def test_metrics_only_batch_keeps_memory_bounded():
    """Only one chunk's noise is ever allocated; no signal is kept. A batch whose signals
    would need 2000 x 4000 x 15 doubles (about 1 GB) stays below 60 MB."""
    import tracemalloc

    chain = Chain((200.0, 40.0), (0.95e5,), (80.0,))
    controller = AccelerationFeedback.from_bandwidth(chain.masses, 2 * np.pi * 10)
    move = plan_move(0.9, 2.0, 4.0, 34.0)
    specs = [TrialSpec(chain, controller, move) for _ in range(2000)]
    simulate_batch(specs[:2], 4000, seeds=np.random.SeedSequence(0), sensors=SENSORS)
    tracemalloc.start()
    result = simulate_batch(specs, 4000, seeds=np.random.SeedSequence(0), sensors=SENSORS,
                            chunk_size=256)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert result.n_trials == 2000
    assert peak < 60e6, peak


def test_each_trial_s_loop_radius_is_its_own_when_objects_are_shared():
    """The batch computes a loop's radius once per distinct chain, controller and viscous
    friction (issue 24, item 4); trials sharing the chain but not the controller, or the
    controller but not the friction, still get their own radius, equal to simulate's."""
    import warnings

    import numpy as np

    from cmmsd import (AccelerationFeedback, Chain, MotorFriction, Sensors, TrialSpec,
                       plan_move, simulate, simulate_batch)

    chain = Chain((200.0, 40.0), (0.95e5,), (80.0,))
    move = plan_move(0.9, 2.0, 4.0, 34.0)
    tuned = AccelerationFeedback.from_bandwidth(chain.masses, 2 * np.pi * 10)
    over = AccelerationFeedback.from_bandwidth((600.0, 120.0), 2 * np.pi * 10)
    dry, sticky = MotorFriction(10.0, 5.0, 12.0), MotorFriction(10.0, 400.0, 12.0)
    specs = [TrialSpec(chain, c, move, f) for c, f in
             ((tuned, dry), (over, dry), (tuned, sticky), (tuned, dry))]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        batch = simulate_batch(specs, 500, seeds=np.random.SeedSequence(0),
                               sensors=Sensors.ideal())
        alone = [simulate(chain, s.controller, move, 500, friction=s.friction,
                          sensors=Sensors.ideal()).spectral_radius for s in specs]
    np.testing.assert_allclose(batch.spectral_radius, alone, rtol=1e-12)
    assert len(set(np.round(batch.spectral_radius, 12))) == 3
