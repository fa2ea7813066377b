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
    kp, kv, ki = controller.kernel_parameters()
    # states: previous x1, integral of the velocity error (backward Euler, as in the loop)
    # e_v = kp (xd - x1) + vd - (x1 - p)/Ts ; I+ = I + e_v Ts ; u = kv e_v + ki I+
    inputs = ["xd", "vd", "x1"]
    ev = np.array([kp, 1.0, -kp - 1.0 / period])  # coefficients on xd, vd, x1
    ev_p = 1.0 / period  # coefficient on the state p
    a = np.array([[0.0, 0.0], [ev_p * period, 1.0]])
    b = np.vstack((np.array([0.0, 0.0, 1.0]), ev * period))
    c = np.array([[kv * ev_p + ki * ev_p * period, ki]])
    d = (kv * ev + ki * ev * period)[None, :]
    return control.ss(a, b, c, d, period, inputs=inputs, outputs=["u"], name="cascade")


@pytest.mark.filterwarnings("ignore:Unused output")  # the cascade ignores accelerometers
@pytest.mark.parametrize("kind", ["af", "cascade"])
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
        controller = CascadeController.symmetric_optimum(chain.total_mass, period)
        law = cascade_controller(controller, period)
        inputs = ["xd", "vd"]
    plant = plant_discrete(chain, period)
    loop = control.interconnect([plant, law], inplist=inputs, outlist=["x1", "u"])
    t, xd, vd, ad = move.sample(period, n_samples)
    signals = {"xd": xd, "vd": vd, "ad": ad}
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
