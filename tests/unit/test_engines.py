"""The compiled loop and the interpreted reference loop run the same step functions."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cmmsd import (AccelerationFeedback, CascadeController, Chain, MotorFriction, Sensors,
                   SimulationError, plan_move, simulate)


@st.composite
def scenarios(draw):
    n = draw(st.integers(1, 4))
    masses = tuple(draw(st.floats(1.0, 300.0)) for _ in range(n))
    stiffnesses = tuple(draw(st.floats(1e3, 2e5)) for _ in range(n - 1))
    dampings = tuple(draw(st.floats(0.0, 100.0)) for _ in range(n - 1))
    chain = Chain(masses, stiffnesses, dampings)
    if chain.fastest_mode() * 1e-3 >= 3.0:
        chain = Chain(masses, tuple(k * 0.01 for k in stiffnesses), dampings)
    friction = draw(st.sampled_from([
        MotorFriction(), MotorFriction(coulomb=5.0, viscous=2.0, static=8.0),
        MotorFriction(coulomb=20.0)]))
    sensors = draw(st.sampled_from([Sensors.ideal(), Sensors()]))
    estimate = tuple(m * draw(st.floats(0.5, 1.2)) for m in masses)
    controller = draw(st.sampled_from([
        AccelerationFeedback.from_bandwidth(estimate, 2 * np.pi * 8),
        CascadeController.symmetric_optimum(sum(masses), 1e-3)]))
    jerk = draw(st.sampled_from([np.inf, 30.0, 300.0]))
    return chain, friction, sensors, controller, plan_move(0.2, 1.0, 4.0, jerk), draw(
        st.integers(0, 2**32 - 1))


@settings(max_examples=15)
@given(scenarios())
def test_compiled_equals_reference(scenario):
    chain, friction, sensors, controller, move, seed = scenario
    outcomes = []
    for engine in ("compiled", "reference"):
        try:
            outcomes.append(simulate(chain, controller, move, 400, friction=friction,
                                     sensors=sensors, rng=np.random.default_rng(seed),
                                     engine=engine))
        except SimulationError as error:  # an unstable loop must diverge in both
            outcomes.append(str(error))
    compiled, reference = outcomes
    if isinstance(compiled, str) or isinstance(reference, str):
        assert compiled == reference
        return
    for name in ("positions", "velocities", "accelerations", "force", "force_measured",
                 "encoder", "accelerometers"):
        a, b = getattr(compiled, name), getattr(reference, name)
        if b.size == 0:
            continue
        scale = max(1.0, float(np.max(np.abs(b))))
        np.testing.assert_allclose(a / scale, b / scale, rtol=0, atol=1e-9, err_msg=name)
    np.testing.assert_array_equal(compiled.stuck, reference.stuck)


def test_same_seed_same_bits():
    chain = Chain((200.0, 40.0), (0.95e5,), (80.0,))
    controller = AccelerationFeedback.from_bandwidth((180.0, 35.0), 60.0)
    move = plan_move(0.9, 2.0, 4.0, 34.0)
    a, b = (simulate(chain, controller, move, 2000, sensors=Sensors(),
                     friction=MotorFriction(10.0, 5.0, 12.0), rng=np.random.default_rng(11))
            for _ in range(2))
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.force_measured, b.force_measured)


def test_a_long_chains_column_sums_are_the_row_sums_bit_for_bit(monkeypatch):
    """From COLUMN_SUMS_FROM states the compiled step sums down the columns of transposed
    matrices; the reference engine, made to sum rows, gives the same bits."""
    from cmmsd import AccelerationFeedback, Chain, MotorFriction, Sensors, plan_move, simulate
    from cmmsd.sim import kernels

    reference = kernels.reference_module()
    monkeypatch.setattr(reference, "COLUMN_SUMS_FROM", 10**9)
    n = 10
    assert 2 * n >= kernels.COLUMN_SUMS_FROM
    chain = Chain(tuple([200.0] + [30.0] * (n - 1)), (1e5,) * (n - 1), (60.0,) * (n - 1))
    controller = AccelerationFeedback.from_bandwidth(chain.masses, 2 * np.pi * 8)
    kwargs = dict(friction=MotorFriction(coulomb=10.0, viscous=5.0, static=12.0),
                  sensors=Sensors(encoder_resolution=1e-6, accelerometer_noise=0.02,
                                  force_noise=1.0, accelerometer_bandwidth=300.0))
    move = plan_move(0.2, 1.0, 4.0, 40.0)
    compiled = simulate(chain, controller, move, 400, rng=np.random.default_rng(3), **kwargs)
    rows = simulate(chain, controller, move, 400, rng=np.random.default_rng(3),
                    engine="reference", **kwargs)
    for name in ("positions", "velocities", "accelerations", "accelerometers", "force"):
        assert np.array_equal(getattr(compiled, name), getattr(rows, name)), name
    assert compiled.stuck.any()  # friction events on the way
