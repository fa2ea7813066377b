"""The plant stepper (cmmsd.sim.stepper) is simulate's plant, sample by sample: driven
by the same forces it gives simulate's trajectory bit for bit, with friction events,
a lagging drive with delay, noisy band-limited sensors and hardening springs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cmmsd import (AccelerationFeedback, Chain, MotorFriction, OpenLoopForce, Sensors,
                   SimulationError, plan_move, simulate)
from cmmsd.model import Actuator
from cmmsd.sim.stepper import PlantStepper

SIGNALS = ("positions", "velocities", "accelerations", "encoder", "accelerometers", "force",
           "motor_force", "force_measured", "stuck")
FRICTION = MotorFriction(coulomb=10.0, viscous=5.0, static=12.0)
SENSORS = Sensors(encoder_resolution=1e-6, accelerometer_noise=0.02, force_noise=2.0,
                  accelerometer_bias=0.003, accelerometer_bandwidth=250.0)


def _equal(a, b) -> None:
    for name in SIGNALS:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


@pytest.mark.parametrize("drive", [Actuator(), Actuator.realistic(force_limit=600.0)],
                         ids=["ideal", "realistic"])
def test_an_external_acceleration_feedback_law_gives_simulates_trial(drive):
    chain = Chain((200.0, 40.0), (0.95e5,), (80.0,))
    move = plan_move(0.9, 2.0, 4.0, 34.0)
    law = AccelerationFeedback.from_bandwidth((190.0, 38.0), 2 * math.pi * 10)
    kwargs = dict(friction=FRICTION, sensors=SENSORS, actuator=drive)
    expected = simulate(chain, law, move, 2500, rng=np.random.default_rng(4), **kwargs)
    plant = PlantStepper(chain, move, 2500, rng=np.random.default_rng(4), **kwargs)
    segments = move.segments()
    previous_encoder, previous_reference = None, segments[0, 1]
    for k in range(2500):
        measured = plant.measure()
        x, v, a = (expected.reference_position[k], expected.reference_velocity[k],
                   expected.reference_acceleration[k])
        if previous_encoder is None:
            previous_encoder = measured.encoder
        velocity = (measured.encoder - previous_encoder) / 1e-3
        reference_velocity = (x - previous_reference) / 1e-3
        previous_encoder, previous_reference = measured.encoder, x
        u = law.masses[0] * a + law.derivative_gain * (reference_velocity - velocity) \
            + law.proportional_gain * (x - measured.encoder)
        u += law.masses[1] * measured.accelerometers[0]
        plant.apply(u, (x, v, a))
    got = plant.trial()
    _equal(got, expected)
    assert expected.stuck.any() and not expected.stuck.all()  # friction events happened


def test_open_loop_forces_on_a_hardening_chain_give_simulates_trial():
    chain = Chain((5.0, 2.0, 1.0), (2e4, 1e4), (3.0, 2.0), hardening=(4e8, 0.0))
    force = 50.0 * np.sin(np.arange(1200) * 2 * math.pi * 1e-3 * 7.0)
    kwargs = dict(friction=MotorFriction(coulomb=1.0, static=1.5), sensors=SENSORS,
                  actuator=Actuator(current_loop_time_constant=2e-4, computation_delay=True))
    expected = simulate(chain, OpenLoopForce(force), None, 1200,
                        rng=np.random.default_rng(9), **kwargs)
    plant = PlantStepper(chain, None, 1200, rng=np.random.default_rng(9), **kwargs)
    for k in range(1200):
        plant.measure()
        plant.apply(force[k])
    _equal(plant.trial(), expected)


def test_the_stepper_refuses_what_a_drive_would_not_do():
    chain = Chain((2.0, 1.0), (1e4,), (1.0,))
    plant = PlantStepper(chain, None, 3)
    with pytest.raises(SimulationError, match="needs measure"):
        plant.apply(1.0)
    plant.measure()
    with pytest.raises(SimulationError, match="called twice"):
        plant.measure()
    with pytest.raises(SimulationError, match="command=nan"):
        plant.apply(math.nan)
    with pytest.raises(SimulationError, match=r"segment table \(M, 5\)"):
        PlantStepper(chain, np.zeros((2, 3)), 3)
    with pytest.raises(SimulationError, match="numpy.random.Generator"):
        PlantStepper(chain, None, 3, sensors=Sensors(accelerometer_noise=0.1))
    for _ in range(3):
        plant.apply(0.0)
        if plant.k < 3:
            plant.measure()
    with pytest.raises(SimulationError, match="3 samples"):
        plant.measure()


def test_a_diverging_loop_is_stopped_with_a_clear_error():
    chain = Chain((2.0, 1.0), (1e4,), (1.0,))
    plant = PlantStepper(chain, plan_move(0.01, 0.1, 1.0), 5000)
    with pytest.raises(SimulationError, match="diverged at sample"):
        for _ in range(5000):
            plant.measure()
            plant.apply(1e7)
