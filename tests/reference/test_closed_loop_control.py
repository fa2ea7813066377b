"""The sampled acceleration-feedback loop against python-control: the same loop built
independently as interconnected discrete-time systems (plant by control.c2d, controller
as its own state-space system), simulated with control.forced_response."""

import control
import numpy as np
import pytest

from cmmsd import AccelerationFeedback, CascadeController, Chain, plan_move, simulate


def plant_discrete(chain, period):
    a, b = chain.state_space()
    n = chain.n_masses
    # outputs: motor position, then accelerations of masses 2..N (they do not depend on u)
    c = np.vstack((np.eye(2 * n)[:1], a[n + 1:]))
    d = np.zeros((n, 1))
    continuous = control.ss(a, b, c, d, inputs=["u"],
                            outputs=["x1"] + [f"a{i}" for i in range(2, n + 1)], name="plant")
    return control.c2d(continuous, period, method="zoh")


def af_controller(controller, n, period):
    k1, k2 = controller.derivative_gain, controller.proportional_gain
    m = controller.masses
    # state: previous motor position; v = (x1 - x1_prev) / Ts
    inputs = ["xd", "vd", "ad", "x1"] + [f"a{i}" for i in range(2, n + 1)]
    # u = k2 xd + k1 vd + m1 ad - (k2 + k1/Ts) x1 + (k1/Ts) x1_prev + sum m_i a_i
    d = np.array([[k2, k1, m[0], -k2 - k1 / period, *m[1:]]])
    a = np.zeros((1, 1))
    b = np.zeros((1, len(inputs)))
    b[0, 3] = 1.0
    c = np.array([[k1 / period]])
    return control.ss(a, b, c, d, period, inputs=inputs, outputs=["u"], name="af")


def cascade_controller(controller, period):
    kp, kv, ki, cv, mff, tf = controller.kernel_parameters()
    alpha = 1.0 - np.exp(-period / tf) if tf > 0 else 1.0
    # states: previous x1 p, previous filtered velocity f, integral I (backward Euler)
    # f+ = (1 - alpha) f + alpha (x1 - p)/Ts
    # e_v = kp (xd - x1) + cv vd - f+ ; I+ = I + e_v Ts ; u = kv e_v + ki I+ + mff ad
    inputs = ["xd", "vd", "ad", "x1"]
    f_state = np.array([-alpha / period, 1.0 - alpha, 0.0])  # f+ on (p, f, I)
    f_input = np.array([0.0, 0.0, 0.0, alpha / period])      # f+ on (xd, vd, ad, x1)
    ev_state = -f_state
    ev_input = np.array([kp, cv, 0.0, -kp]) - f_input
    a = np.vstack((np.zeros(3), f_state, ev_state * period + np.array([0.0, 0.0, 1.0])))
    b = np.vstack((np.array([0.0, 0.0, 0.0, 1.0]), f_input, ev_input * period))
    c = (kv + ki * period) * ev_state[None, :] + np.array([[0.0, 0.0, ki]])
    d = (kv + ki * period) * ev_input[None, :] + np.array([[0.0, 0.0, mff, 0.0]])
    return control.ss(a, b, c, d, period, inputs=inputs, outputs=["u"], name="cascade")


def backward_difference(x, period):
    """The reference's own backward difference, which the controllers compare with the
    encoder's (before the first sample the reference rests at its start)."""
    return np.diff(x, prepend=x[0]) / period


@pytest.mark.filterwarnings("ignore:Unused output")  # the cascade ignores accelerometers
@pytest.mark.parametrize("kind", ["af", "cascade", "cascade-paper", "cascade-ff-filter"])
def test_sampled_loop_matches_python_control(kind):
    chain = Chain((200.0, 40.0, 15.0), (0.95e5, 4e4), (80.0, 20.0))
    period = 1e-3
    n_samples = 2500
    move = plan_move(0.9, 2.0, 4.0, 34.0)
    if kind == "af":
        controller = AccelerationFeedback.from_bandwidth((150.0, 30.0, 10.0), 2 * np.pi * 10)
        law = af_controller(controller, chain.n_masses, period)
        inputs = ["xd", "vd", "ad"]
    else:
        from dataclasses import replace
        controller = CascadeController.symmetric_optimum(chain.total_mass, period)
        if kind == "cascade-paper":
            controller = replace(controller, velocity_feedforward=False)
        elif kind == "cascade-ff-filter":
            controller = replace(controller, velocity_gain=controller.velocity_gain / 3,
                                 acceleration_feedforward=chain.total_mass,
                                 velocity_filter=1e-3)
        law = cascade_controller(controller, period)
        inputs = ["xd", "vd", "ad"]
    plant = plant_discrete(chain, period)
    loop = control.interconnect([plant, law], inplist=inputs, outlist=["x1", "u"])
    t, xd, _, ad = move.sample(period, n_samples)
    signals = {"xd": xd, "vd": backward_difference(xd, period), "ad": ad}
    response = control.forced_response(loop, T=t, U=np.vstack([signals[k] for k in inputs]))
    trial = simulate(chain, controller, move, n_samples, period=period)
    np.testing.assert_allclose(trial.positions[:, 0], response.outputs[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(trial.force, response.outputs[1], rtol=0,
                               atol=1e-9 * np.abs(trial.force).max())


def test_the_stability_guard_predicts_what_the_simulator_does():
    from cmmsd.learning import StabilityGuard

    axis = Chain((200.0, 40.0), (0.95e5,), (80.0,))
    guard = StabilityGuard(stiffnesses=(0.95e5,), dampings=(80.0,),
                           bandwidth=2 * np.pi * 10, period=1e-3)
    start = np.array([0.0, 1e-4, 0.0, 0.0])  # the load displaced by 0.1 mm, at rest
    for masses, stable in (((200.0, 40.0), True), ((200.0, 80.0), False)):
        radius = guard.spectral_radius(masses, axis.masses)
        assert (radius < 1.0) == stable
        trial = simulate(axis, AccelerationFeedback.from_bandwidth(masses, 2 * np.pi * 10),
                         None, 8000, initial_state=start)
        swing = np.abs(trial.positions[:, 1] - trial.positions[:, 0])
        early, late = swing[:1000].max(), swing[-1000:].max()
        # the load's swing decays or grows by the spectral radius per sample
        assert (late < early) == stable
        assert late / early == pytest.approx(radius ** 7000, rel=0.3)
    assert guard.refusal((200.0, 40.0)) is None
    # a load of 10 kg, three deviations below the estimate, makes this loop unstable
    assert "unstable" in guard.refusal((200.0, 40.0), accepted=None, std=(0.0, 10.0))
