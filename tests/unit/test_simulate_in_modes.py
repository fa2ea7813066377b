"""simulate() stepped in the chain's modes (``step="modal"``) against the dense step
(``step="dense"``): every signal of the Trial at every t_k equal to rounding (the modes'
sums are not the dense step's), the stuck samples the same, over random chains, drives,
sensors, both laws, stiction and feed-forward; ``"auto"`` is the dense step; and the
refusals of ``"modal"``."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from cmmsd import (AccelerationFeedback, Chain, MotorFriction, Sensors, SimulationError,
                   plan_move, simulate)
from cmmsd.model import ParameterMap
from cmmsd.sim.simulate import OpenLoopForce

from .test_lockstep import DRIVES, SENSORS, _chain, random_friction_and_move, random_law

SIGNALS = ("positions", "velocities", "accelerations", "encoder", "accelerometers",
           "force", "motor_force", "force_measured", "reference_position",
           "reference_velocity", "reference_acceleration")
UNFILTERED = SENSORS[:2]  # the third has accelerometer filters: dense only


def assert_same_trial(in_modes, dense, tolerance: float = 1e-8) -> None:
    """Every signal within ``tolerance`` of its own largest value, the stuck samples and
    the supervision bits the same, every metric within rounding (a settling time within
    one sample of a band's edge)."""
    assert in_modes.in_modes and not dense.in_modes
    np.testing.assert_array_equal(in_modes.stuck, dense.stuck)
    for name in SIGNALS:
        a, b = getattr(in_modes, name), getattr(dense, name)
        assert a.shape == b.shape, name
        scale = max(float(np.max(np.abs(b))), 1e-9)
        assert np.max(np.abs(a - b)) <= tolerance * scale, (name, np.max(np.abs(a - b)), scale)
    for name, value in dense.metrics.items():
        other = in_modes.metrics[name]
        if name == "supervision" or not math.isfinite(value):
            assert other == value or (math.isnan(other) and math.isnan(value)), name
        elif "time" in name:
            assert abs(other - value) <= dense.period * (1 + 1e-9), name
        else:
            assert abs(other - value) <= 1e-7 * max(abs(value), 1e-3), (name, other, value)
    assert in_modes.spectral_radius == dense.spectral_radius


@settings(max_examples=30, deadline=None)
@given(n=st.integers(2, 10), drive=st.integers(0, 2), sensors=st.integers(0, 1),
       dry=st.booleans(), cascade=st.booleans(), feedforward=st.booleans(),
       seed=st.integers(0, 2**31 - 1))
def test_every_signal_in_modes_is_the_dense_steps_to_rounding(
        n, drive, sensors, dry, cascade, feedforward, seed):
    rng = np.random.default_rng(seed)
    chain = _chain(n, rng)
    friction, move = random_friction_and_move(rng, dry)
    controller = random_law(chain, rng, cascade)
    n_samples = 1500
    kwargs = dict(friction=friction, actuator=DRIVES[drive], sensors=UNFILTERED[sensors],
                  feedforward=rng.normal(0.0, 20.0, n_samples) if feedforward else None)
    try:
        dense = simulate(chain, controller, move, n_samples, step="dense",
                         rng=np.random.default_rng(seed), **kwargs)
    except SimulationError as error:  # a diverging draw: the modes refuse it too
        with pytest.raises(SimulationError) as refused:
            simulate(chain, controller, move, n_samples, step="modal",
                     rng=np.random.default_rng(seed), **kwargs)
        assert "diverged" in str(error) and "diverged" in str(refused.value)
        return
    in_modes = simulate(chain, controller, move, n_samples, step="modal",
                        rng=np.random.default_rng(seed), **kwargs)
    assert_same_trial(in_modes, dense)


LONG = Chain((200.0,) + (40.0,) * 7, (0.95e5,) * 7, (80.0,) * 7)  # N = 8: 16 states
STICTION = MotorFriction(coulomb=30.0, viscous=5.0, static=40.0)
MOVE = plan_move(0.9, 2.0, 4.0, 34.0)
LAW = AccelerationFeedback.from_bandwidth(LONG.masses, 2 * np.pi * 8)
FILTERED = Sensors(encoder_resolution=0.0, accelerometer_noise=0.0, force_noise=0.0,
                   accelerometer_bandwidth=300.0)


@pytest.mark.parametrize("drive, noisy, scale", [(0, True, 1.0), (2, False, 0.9)])
def test_a_sticking_motor_gives_the_dense_steps_signals_in_modes(drive, noisy, scale):
    """A heavy motor with stiction sticks and breaks away many times: the stuck regime's
    basis, the held motor, its acceleration from the net force, the change of basis."""
    sensors = Sensors(encoder_resolution=1e-6, accelerometer_noise=0.05, force_noise=1.0,
                      accelerometer_bias=0.02) if noisy else Sensors.ideal()
    law = AccelerationFeedback.from_bandwidth(tuple(np.array(LONG.masses) * scale),
                                              2 * np.pi * 8)
    kwargs = dict(friction=STICTION, sensors=sensors, actuator=DRIVES[drive])
    dense = simulate(LONG, law, MOVE, 4000, step="dense", rng=np.random.default_rng(4),
                     **kwargs)
    in_modes = simulate(LONG, law, MOVE, 4000, step="modal", rng=np.random.default_rng(4),
                        **kwargs)
    stuck = dense.stuck.astype(int)
    assert np.count_nonzero(np.diff(stuck) == -1) >= 5 and 100 < stuck.sum() < 3900
    assert_same_trial(in_modes, dense)


def test_auto_is_the_dense_step_and_modal_the_modes():
    """``auto`` keeps the dense step (the modes are faster only for a chattering trial,
    which is not known before it runs; BENCHMARKS.md), bit for bit ``step="dense"``."""
    kwargs = dict(friction=STICTION, sensors=Sensors.ideal())
    auto = simulate(LONG, LAW, MOVE, 2000, **kwargs)
    dense = simulate(LONG, LAW, MOVE, 2000, step="dense", **kwargs)
    assert not auto.in_modes and not dense.in_modes
    np.testing.assert_array_equal(auto.positions, dense.positions)
    assert simulate(LONG, LAW, MOVE, 10, step="modal", **kwargs).in_modes


@pytest.mark.parametrize("case, kwargs, why", [
    ("filters", dict(sensors=FILTERED), "filters"),
    ("dropout", dict(encoder_dropout=np.zeros(50, bool)), "dropout"),
    ("reference engine", dict(engine="reference"), "compiled engine"),
    ("hardening", dict(chain=Chain(LONG.masses, LONG.stiffnesses, LONG.dampings,
                                   (1e9,) * 7)), "hardening"),
    ("open loop", dict(controller=OpenLoopForce(np.zeros(50))), "open-loop"),
    ("map", dict(parameter_map=ParameterMap.constant(LONG)),
     "parameter map"),
])
def test_the_modal_step_is_refused_where_it_cannot_run(case, kwargs, why):
    arguments = dict(chain=LONG, controller=LAW, reference=MOVE, n_samples=50)
    arguments.update(kwargs)
    with pytest.raises(SimulationError) as refused:
        simulate(step="modal", **arguments)
    assert refused.value.name == "step" and why in str(refused.value), str(refused.value)


def test_step_must_be_named():
    with pytest.raises(SimulationError) as refused:
        simulate(LONG, LAW, MOVE, 50, step="modes")
    assert refused.value.name == "step" and "'modal'" in str(refused.value)
