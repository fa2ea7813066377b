"""The lockstep batch in modes (cmmsd.sim.lockstep_modal) against the one-trial modal step
(cmmsd.sim.modal.run_trial_modal, ``lockstep=False``): the same metrics to rounding (its
sums over the modes are added in the modes' order, the one-trial kernel may reassociate
them), over randomised batches of one long chain, one reference and one controller kind,
friction events peeled to the halving search in modes included; the same refusal for a
trial that diverges; and simulate_batch routes a lockstep-fitting long chain to it."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from cmmsd import (AccelerationFeedback, Chain, MotorFriction, Sensors, SimulationError,
                   TrialSpec, plan_move, simulate_batch)
from cmmsd.sim import lockstep_modal, modal, simulate_in_modes
from cmmsd.sim.simulate import DEFAULT_PERIOD

from .test_lockstep import DRIVES, SENSORS, _chain, random_friction_and_move, random_law

N_SAMPLES = 1000


def _specs(rng, n: int, dry: bool, cascade: bool, n_trials: int) -> list[TrialSpec]:
    chain = _chain(n, rng)
    friction, move = random_friction_and_move(rng, dry)
    return [TrialSpec(chain, random_law(chain, rng, cascade), move, friction)
            for _ in range(n_trials)]


def _assert_close(together, one_at_a_time, period: float) -> None:
    for name, values in one_at_a_time.metrics.items():
        other = together.metrics[name]
        if name == "supervision":
            np.testing.assert_array_equal(other, values, err_msg=name)
            continue
        scale = np.maximum(np.abs(values), 1.0 if "time" in name else 1e-3)
        with np.errstate(invalid="ignore"):  # inf - inf: equal, tested first
            close = (other == values) | (np.abs(other - values) <= 1e-8 * scale)
        if "time" in name:  # a band crossing within rounding of its edge: one sample
            close |= np.abs(other - values) <= period * (1 + 1e-9)
        assert np.all(close | (np.isnan(values) & np.isnan(other))), \
            (name, other[~close], values[~close])


@settings(max_examples=20, deadline=None)
@given(n=st.integers(4, 11), drive=st.integers(0, 2), sensors=st.integers(0, 2),
       dry=st.booleans(), cascade=st.booleans(), seed=st.integers(0, 2**31 - 1),
       n_trials=st.integers(1, 24))
def test_lockstep_modal_metrics_are_those_of_one_modal_trial_at_a_time(
        n, drive, sensors, dry, cascade, seed, n_trials):
    rng = np.random.default_rng(seed)
    specs = _specs(rng, n, dry, cascade, n_trials)
    kwargs = dict(sensors=SENSORS[sensors], actuator=DRIVES[drive], step="modal",
                  chunk_size=int(rng.integers(1, 64)))
    try:
        one_at_a_time = simulate_batch(specs, N_SAMPLES, lockstep=False,
                                       seeds=np.random.SeedSequence(seed), **kwargs)
    except SimulationError as error:  # a diverging draw: both refuse it alike
        with pytest.raises(SimulationError) as second:
            simulate_batch(specs, N_SAMPLES, lockstep=True,
                           seeds=np.random.SeedSequence(seed), **kwargs)
        assert str(second.value) == str(error)
        return
    together = simulate_batch(specs, N_SAMPLES, lockstep=True,
                              seeds=np.random.SeedSequence(seed), **kwargs)
    assert together.in_modes.all() and one_at_a_time.in_modes.all()
    _assert_close(together, one_at_a_time, DEFAULT_PERIOD)


def test_stick_slip_events_are_peeled_to_the_halving_search_and_agree():
    """A heavy motor on a long chain with stiction: it sticks and breaks away many times
    (the select pass, the break-away's change of basis and the halving search), and
    every trial agrees with its one-at-a-time modal run."""
    chain = Chain((200.0,) + (40.0,) * 9, (0.95e5,) * 9, (80.0,) * 9)
    friction = MotorFriction(coulomb=30.0, viscous=5.0, static=40.0)
    move = plan_move(0.9, 2.0, 4.0, 34.0)
    rng = np.random.default_rng(3)
    specs = [TrialSpec(chain, AccelerationFeedback.from_bandwidth(
        tuple(np.array(chain.masses) * rng.uniform(0.8, 1.0, 10)), 2 * np.pi * 8), move,
        friction) for _ in range(12)]
    sensors = Sensors(encoder_resolution=1e-6, accelerometer_noise=0.0, force_noise=0.0)
    trial = simulate_in_modes(chain, specs[0].controller, move, 3000, friction=friction,
                              sensors=sensors)
    stuck = (trial.motor_velocity == 0.0).astype(int)  # the modes hold a stuck motor at 0
    assert np.count_nonzero(np.diff(stuck) == -1) >= 2  # it broke away more than once
    runs = [simulate_batch(specs, 3000, seeds=np.random.SeedSequence(2), step="modal",
                           sensors=sensors, lockstep=lockstep) for lockstep in (True, False)]
    _assert_close(runs[0], runs[1], DEFAULT_PERIOD)


def test_a_diverging_long_chain_trial_is_refused_as_one_at_a_time_refuses_it():
    chain = Chain((200.0,) + (40.0,) * 7, (0.95e5,) * 7, (80.0,) * 7)
    move = plan_move(0.9, 2.0, 4.0, 34.0)
    good = AccelerationFeedback.from_bandwidth(chain.masses, 2 * np.pi * 10)
    # the second mass taken 25x: the loop diverges within 3000 samples
    bad = AccelerationFeedback.from_bandwidth((200.0, 1000.0) + (40.0,) * 6, 2 * np.pi * 10)
    specs = [TrialSpec(chain, good, move)] * 5 + [TrialSpec(chain, bad, move)] * 3
    messages = []
    for lockstep in (False, True):
        with pytest.raises(SimulationError, match=r"specs\[5\].controller") as error:
            simulate_batch(specs, 3000, seeds=np.random.SeedSequence(0), lockstep=lockstep,
                           step="modal")
        messages.append(str(error.value))
    assert messages[0] == messages[1]


def test_simulate_batch_routes_a_fitting_long_chain_batch_here_and_only_it(monkeypatch):
    calls = []
    original = lockstep_modal.run_lockstep_modal

    def counting(*args):
        calls.append(args[0].shape[1])  # the chunk's trials (trials last)
        return original(*args)

    monkeypatch.setattr(lockstep_modal, "run_lockstep_modal", counting)
    chain = Chain((200.0,) + (40.0,) * 9, (0.95e5,) * 9, (80.0,) * 9)
    move = plan_move(0.9, 2.0, 4.0, 34.0)
    law = AccelerationFeedback.from_bandwidth(chain.masses, 2 * np.pi * 10)
    specs = [TrialSpec(chain, law, move)] * 14  # 42,000 trial-samples: auto takes modes
    assert 14 * 3000 >= modal.MODAL_MIN_TRIAL_SAMPLES
    # defaults (auto, lockstep) in chunks of 8 and 6
    assert simulate_batch(specs, 3000, seeds=np.random.SeedSequence(0),
                          chunk_size=8).in_modes.all()
    assert calls == [8, 6]
    calls.clear()
    assert simulate_batch(specs, 3000, seeds=np.random.SeedSequence(0),
                          lockstep=False).in_modes.all()
    other_move = plan_move(0.5, 2.0, 4.0, 34.0)  # two references: not lockstep
    assert simulate_batch(specs[:7] + [TrialSpec(chain, law, other_move)] * 7, 3000,
                          seeds=np.random.SeedSequence(0)).in_modes.all()
    assert calls == []
