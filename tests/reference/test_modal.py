"""The modal step of long chains (cmmsd.sim.modal) against the dense exact step.

The oracle is :func:`cmmsd.simulate` (the dense step, itself tested against scipy and
python-control elsewhere) and scipy's eigenvalues. The claims tested:

- the block-diagonal form reproduces Phi (both friction regimes, a defective rigid body
  without viscous friction, a lagging drive), with Phi's eigenvalues;
- in a loop that does not amplify rounding (an exact encoder, no saturation, no
  chatter) the modal trajectory equals the dense one to 2e-12 of the states' scale over
  10^5 samples (1e-11 for the second mass's velocity), also through stick-slip and with
  noise, filters, a lagging, delayed drive and the cascade; against a long-double truth
  its own error is at most 2e-12 (or 5x the dense step's);
- where the loop amplifies rounding (a quantised encoder leaves it open inside a count;
  chatter, hunting and saturation decide on rounding), the two differ by no more than a
  few times the dense step differs from itself when the same physics is run from
  another origin, and by far less than one count;
- simulate_batch's routing (auto, dense, modal), its refusals, and divergence.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings, strategies as st

from cmmsd import (AccelerationFeedback, CascadeController, Chain, MotorFriction, Sensors,
                   SimulationError, TrialSpec, plan_move, simulate, simulate_batch)
from cmmsd.model import Actuator
from cmmsd.sim import simulate_in_modes
from cmmsd.sim import modal
import importlib

simulate_module = importlib.import_module("cmmsd.sim.simulate")

MOVE = plan_move(0.9, 2.0, 4.0, 34.0)
FRICTION = MotorFriction(coulomb=30.0, viscous=5.0, static=40.0)


def split_axis(n: int) -> Chain:
    """The Section V axis with its 40 kg load split over n - 1 masses."""
    load = 40.0 / (n - 1)
    return Chain((200.0,) + (load,) * (n - 1), (0.95e5 * (n - 1),) * (n - 1),
                 (80.0,) * (n - 1))


def heavy_chain(n: int) -> Chain:
    """A 200 kg motor and n - 1 masses of 40 kg: it chatters in stick-slip."""
    return Chain((200.0,) + (40.0,) * (n - 1), (0.95e5,) * (n - 1), (80.0,) * (n - 1))


def tables(chain: Chain, viscous: float, lag: float = 0.0):
    nz = 2 * chain.n_masses + (1 if lag > 0 else 0)
    return simulate_module._tables(chain.masses, chain.stiffnesses, chain.dampings, viscous,
                                   lag, np.inf, 1e-3, 16, nz)


def deviations(chain, controller, n_samples, *, friction=MotorFriction(), sensors=None,
               actuator=Actuator(), seed=3):
    """(dense trial, modal trace, deviations of the positions, of the motor's velocity and
    of the second mass's velocity, each relative to the peak of its kind)."""
    sensors = sensors or Sensors.ideal()
    move = MOVE
    dense = simulate(chain, controller, move, n_samples, friction=friction, sensors=sensors,
                     actuator=actuator, rng=np.random.default_rng(seed))
    trace = simulate_in_modes(chain, controller, move, n_samples, friction=friction,
                              sensors=sensors, actuator=actuator,
                              rng=np.random.default_rng(seed))
    positions = np.abs(dense.positions).max()
    velocities = np.abs(dense.velocities).max()
    position_error = max(np.abs(trace.motor_position - dense.positions[:, 0]).max(),
                         np.abs(trace.load_position - dense.positions[:, -1]).max(),
                         np.abs(trace.second_position - dense.positions[:, 1]).max())
    motor_velocity_error = np.abs(trace.motor_velocity - dense.velocities[:, 0]).max()
    second_velocity_error = np.abs(trace.second_velocity - dense.velocities[:, 1]).max()
    return (dense, trace, position_error / positions, motor_velocity_error / velocities,
            second_velocity_error / velocities)


def assert_tracks_the_dense_step(position_error, motor_velocity_error,
                                 second_velocity_error):
    # 2e-12, not the 1e-12: the modes round in a basis of cond ~1e2-1e3, and
    # over random chains the worst measured is 1.3e-12 (the modal step's own error
    # against the long-double truth, see test_modal_step_error_against_the_truth)
    assert position_error <= 2e-12
    assert motor_velocity_error <= 2e-12
    # the second mass's velocity is the least accurate output of either step (the dense
    # step's own error is 2.3e-12 of the peak velocity at N = 20 against the truth)
    assert second_velocity_error <= 1e-11


@pytest.mark.parametrize("n", [2, 3, 8, 20])
@pytest.mark.parametrize("viscous", [0.0, 5.0])
@pytest.mark.parametrize("lag", [0.0, 1 / (2 * np.pi * 1500)])
def test_block_diagonal_form_reproduces_phi_and_its_eigenvalues(n, viscous, lag):
    phi, _ = tables(split_axis(n), viscous, lag)
    for regime in (0, 1):
        w, lower, diagonal, upper = modal.block_diagonal(phi[regime, 0])
        d = np.diag(diagonal) + np.diag(lower[1:], -1) + np.diag(upper[:-1], 1)
        # blocks of one or two: no mode is coupled to both its neighbours' partners
        assert not np.any((upper[:-1] != 0) & (upper[1:] != 0))
        assert np.all((lower[1:] != 0) <= (upper[:-1] != 0) | (lower[1:] == 0))
        reconstructed = w @ d @ np.linalg.inv(w)
        assert np.max(np.abs(reconstructed - phi[regime, 0])) <= 1e-14 * np.max(
            np.abs(phi[regime, 0]))
        ours = np.sort_complex(np.linalg.eigvals(d))
        oracle = np.sort_complex(scipy.linalg.eigvals(phi[regime, 0]))
        assert np.max(np.abs(ours - oracle)) < 1e-7  # a defective pair splits by sqrt(eps)


def test_the_rigid_body_without_viscous_friction_is_one_jordan_block():
    # no viscous friction: the rigid body's eigenvalue 1 is defective (a double integrator)
    phi, _ = tables(split_axis(8), 0.0)
    w, lower, diagonal, upper = modal.block_diagonal(phi[0, 0])
    near_one = np.flatnonzero(np.abs(diagonal - 1.0) < 1e-6)
    assert near_one.size == 2
    i, j = near_one
    assert j == i + 1 and upper[i] != 0.0  # one coupled 2x2 block


@pytest.mark.parametrize("n", [8, 20])
@pytest.mark.parametrize("case", ["frictionless", "viscous", "stick-slip", "drive-filter",
                                  "cascade"])
def test_modal_trajectory_equals_the_dense_one_with_an_exact_encoder(n, case):
    chain = split_axis(n)
    controller = AccelerationFeedback.from_bandwidth(chain.masses, 2 * np.pi * 10)
    friction, sensors, actuator = MotorFriction(), Sensors.ideal(), Actuator()
    n_samples = 100_000
    if case == "viscous":
        friction = MotorFriction(viscous=5.0)
    elif case == "stick-slip":
        friction, n_samples = FRICTION, 30_000
    elif case == "drive-filter":
        # viscous friction only: with dry friction and noise the motor chatters (see
        # test_where_the_loop_amplifies_rounding_modal_is_within_the_dense_steps_spread)
        friction = MotorFriction(viscous=5.0)
        sensors = Sensors(encoder_resolution=0.0, accelerometer_noise=0.02,
                          accelerometer_bandwidth=300.0, force_noise=0.0)
        # no force limit: a saturating drive opens the loop and amplifies rounding (ibid.)
        actuator = Actuator(current_loop_time_constant=1e-4, computation_delay=True)
        n_samples = 30_000
    elif case == "cascade":
        # 5000 samples: later the PI integrator and the dry friction hunt (see below)
        friction = FRICTION
        controller = cascade(chain)
        n_samples = 5_000
    dense, trace, *errors = deviations(chain, controller, n_samples, friction=friction,
                                       sensors=sensors, actuator=actuator)
    assert_tracks_the_dense_step(*errors)
    if friction.has_dry_friction:
        assert 0 < dense.stuck.sum() < n_samples  # stick and slip both happened
    for name, value in dense.metrics.items():
        scale = {"rise_time": 1.0, "cycle_time": 1.0, "max_force": dense.metrics["max_force"]}
        assert abs(trace.metrics[name] - value) <= 1e-9 * scale.get(name, 1.0), name


def test_with_a_quantised_encoder_modal_stays_far_within_a_count_of_the_dense_step():
    # The loop is open inside an encoder count, so it integrates any difference of
    # rounding. Measured over 2 10^4 samples: 5e-12 (N = 8) and 2e-11 (N = 20) of the
    # positions' scale, against 1e-12 for the dense step run from other origins (the
    # same physics, other roundings): the modes round more (cond W ~ 1e3).
    for chain, noise in ((split_axis(8), 0.0), (split_axis(20), 0.02)):
        sensors = Sensors(encoder_resolution=1e-6, accelerometer_noise=noise,
                          force_noise=0.0)
        controller = AccelerationFeedback.from_bandwidth(chain.masses, 2 * np.pi * 10)
        dense, trace, position_error, *_ = deviations(
            chain, controller, 20_000, friction=FRICTION, sensors=sensors,
            actuator=Actuator.realistic())
        assert position_error <= 1e-10
        assert np.abs(trace.motor_position - dense.positions[:, 0]).max() < 0.01e-6


def cascade(chain: Chain) -> CascadeController:
    return CascadeController(12.0, chain.total_mass * 40, 0.05, True, chain.total_mass, 1e-3)


NOISY = Sensors(encoder_resolution=0.0, accelerometer_noise=0.02, force_noise=0.0)
FILTERED = Sensors(encoder_resolution=0.0, accelerometer_noise=0.02,
                   accelerometer_bandwidth=300.0, force_noise=0.0)


@pytest.mark.parametrize("chain,law,sensors,friction,n_samples", [
    (heavy_chain(10), "af", NOISY, FRICTION, 20_000),
    (split_axis(8), "af", FILTERED, FRICTION, 20_000),
    (split_axis(20), "af", FILTERED, FRICTION, 20_000),
    (split_axis(8), "af", FILTERED, MotorFriction(viscous=5.0), 10_000),
    (split_axis(8), "cascade", Sensors.ideal(), FRICTION, 30_000),
], ids=["chatter-heavy-10", "chatter-8", "chatter-20", "saturation-8", "cascade-hunting-8"])
def test_where_the_loop_amplifies_rounding_modal_is_within_the_dense_steps_spread(
        chain, law, sensors, friction, n_samples):
    # A motor that sticks and slips every few samples (noise and dry friction) or hunts (a
    # PI integrator and dry friction) decides its events on rounding, and a saturating
    # drive opens the loop: the dense step differs from itself run from another origin
    # (the same physics, other roundings) by 1e-11 (chatter, saturation) up to 4e-5 of
    # the scale (hunting), measured
    if law == "af":
        controller = AccelerationFeedback.from_bandwidth(chain.masses, 2 * np.pi * 10)
        actuator = Actuator.realistic(force_limit=900.0)
    else:  # the cascade's gains hold on the ideal drive only
        controller, actuator = cascade(chain), Actuator()
    dense, trace, position_error, motor_velocity_error, _ = deviations(
        chain, controller, n_samples, friction=friction, sensors=sensors, actuator=actuator)
    assert law == "cascade" or np.abs(dense.force).max() == 900.0  # the drive saturates
    own_position = own_velocity = 0.0
    for origin in (-0.9, 3.0):
        shifted = simulate(chain, controller, plan_move(0.9, 2.0, 4.0, 34.0, start=origin),
                           n_samples, friction=friction, sensors=sensors, actuator=actuator,
                           rng=np.random.default_rng(3))
        own_position = max(own_position, np.abs(shifted.positions[:, 0] - origin
                                                - dense.positions[:, 0]).max())
        own_velocity = max(own_velocity, np.abs(shifted.velocities[:, 0]
                                                - dense.velocities[:, 0]).max())
    own_position /= np.abs(dense.positions).max()
    own_velocity /= np.abs(dense.velocities).max()
    assert position_error <= max(1e-12, 4 * own_position)
    assert motor_velocity_error <= max(1e-12, 4 * own_velocity)


def _long_double_truth(chain, controller, n_samples, period=1e-3):
    """An independent oracle: the frictionless AF loop with ideal sensors, its exact step
    from a Taylor series with scaling and squaring, all in long double (64-bit
    mantissa), written from eq. (1) and eq. (2) without cmmsd's kernels."""
    ld = np.longdouble
    n = chain.n_masses
    m = np.diag(np.array(chain.masses, dtype=ld))
    k = np.zeros((n, n), dtype=ld)
    c = np.zeros((n, n), dtype=ld)
    for s, (ks, cs) in enumerate(zip(chain.stiffnesses, chain.dampings)):
        for matrix, value in ((k, ks), (c, cs)):
            matrix[s:s + 2, s:s + 2] += ld(value) * np.array([[1, -1], [-1, 1]], dtype=ld)
    m_inv = np.linalg.inv(m.astype(float)).astype(ld)  # diagonal: exact enough
    m_inv = np.diag(1 / np.diag(m))
    a = np.zeros((2 * n, 2 * n), dtype=ld)
    a[:n, n:] = np.eye(n, dtype=ld)
    a[n:, :n] = -m_inv @ k
    a[n:, n:] = -m_inv @ c
    augmented = np.zeros((2 * n + 1, 2 * n + 1), dtype=ld)
    augmented[:2 * n, :2 * n] = a * ld(period)
    augmented[n, 2 * n] = m_inv[0, 0] * ld(period)
    squarings = max(0, int(np.ceil(np.log2(float(np.abs(augmented).sum(axis=0).max()) / 0.05))))
    scaled = augmented / ld(2) ** squarings
    term = np.eye(2 * n + 1, dtype=ld)
    exponential = term.copy()
    for order in range(1, 25):
        term = term @ scaled / ld(order)
        exponential = exponential + term
    for _ in range(squarings):
        exponential = exponential @ exponential
    phi, gamma = exponential[:2 * n, :2 * n], exponential[:2 * n, 2 * n]
    segments = MOVE.segments()
    z = np.zeros(2 * n, dtype=ld)
    z[:n] = ld(MOVE.start)
    gains = [ld(controller.derivative_gain), ld(controller.proportional_gain)]
    masses = [ld(value) for value in controller.masses]
    previous_position, previous_reference, row = z[0], ld(segments[0, 1]), 0
    states = np.empty((n_samples, 2 * n), dtype=ld)
    for sample in range(n_samples):
        states[sample] = z
        t = sample * period
        while row + 1 < segments.shape[0] and t >= segments[row + 1, 0]:
            row += 1
        tau = ld(t) - ld(segments[row, 0])
        start_, p0, v0, a0, jerk = (ld(value) for value in segments[row])
        x_ref = p0 + v0 * tau + a0 * tau * tau / 2 + jerk * tau ** 3 / 6
        a_ref = a0 + jerk * tau
        velocity = (z[0] - previous_position) / ld(period)
        reference_velocity = (x_ref - previous_reference) / ld(period)
        previous_position, previous_reference = z[0], x_ref
        accelerations = a[n + 1:] @ z
        force = masses[0] * a_ref + gains[0] * (reference_velocity - velocity) \
            + gains[1] * (x_ref - z[0]) + sum(masses[1 + i] * accelerations[i]
                                                for i in range(n - 1))
        z = phi @ z + gamma * force
    return states.astype(float)


@pytest.mark.parametrize("chain", [split_axis(8), split_axis(20), Chain(
    (166.5, 82.05, 29.42, 120.0, 60.0), (1.5e5, 9e4, 4e4, 1.2e5), (30.0, 80.0, 10.0, 60.0))],
    ids=["split-8", "split-20", "uneven-5"])
def test_modal_step_error_against_the_truth(chain):
    n = chain.n_masses
    controller = AccelerationFeedback.from_bandwidth(chain.masses, 2 * np.pi * 8)
    truth = _long_double_truth(chain, controller, 3000)
    dense = simulate(chain, controller, MOVE, 3000)
    trace = simulate_in_modes(chain, controller, MOVE, 3000)
    positions, velocities = np.abs(truth[:, :n]).max(), np.abs(truth[:, n:]).max()
    for ours, theirs, column, scale, floor in (
            (trace.motor_position, dense.positions[:, 0], 0, positions, 2e-12),
            (trace.load_position, dense.positions[:, -1], n - 1, positions, 2e-12),
            (trace.motor_velocity, dense.velocities[:, 0], n, velocities, 2e-12),
            (trace.second_velocity, dense.velocities[:, 1], n + 1, velocities, 1e-11)):
        dense_error = np.abs(theirs - truth[:, column]).max() / scale
        modal_error = np.abs(ours - truth[:, column]).max() / scale
        assert dense_error < 1e-11  # the oracle agrees with the dense step
        # the modal step is within 2e-12 of the truth (1e-11 for the second mass's
        # velocity), or within 5x the dense step's own error where that is larger
        assert modal_error <= max(5 * dense_error, floor), column


@settings(max_examples=20)
@given(n=st.integers(4, 12), seed=st.integers(0, 2**31 - 1), viscous=st.booleans(),
       lag=st.booleans())
def test_random_chains_decompose_or_are_refused_and_then_track_the_dense_step(
        n, seed, viscous, lag):
    rng = np.random.default_rng(seed)
    chain = Chain(tuple(rng.uniform(20.0, 250.0, n)), tuple(rng.uniform(3e4, 2e5, n - 1)),
                  tuple(rng.uniform(5.0, 120.0, n - 1)))
    try:
        simulate_module.check_sampling(chain, 1e-3)
    except SimulationError:
        return  # a mode beyond Nyquist: no sampled trial exists
    controller = AccelerationFeedback.from_bandwidth(chain.masses, 2 * np.pi * 6)
    friction = MotorFriction(viscous=rng.uniform(1, 20)) if viscous else MotorFriction()
    actuator = Actuator(current_loop_time_constant=2e-4) if lag else Actuator()
    try:
        _, _, *errors = deviations(chain, controller, 5_000, friction=friction,
                                   actuator=actuator)
    except SimulationError as error:
        assert "modal form" in str(error)  # refused, with the reason: the batch goes dense
        return
    assert_tracks_the_dense_step(*errors)


def _specs(chain, n_trials=6, friction=FRICTION):
    controller = AccelerationFeedback.from_bandwidth(chain.masses, 2 * np.pi * 10)
    return [TrialSpec(chain, controller, MOVE, friction) for _ in range(n_trials)]


def test_batch_routes_long_chains_to_the_modes_and_agrees_with_the_dense_step():
    specs = _specs(split_axis(20), 14)  # 42,000 trial-samples of the plant: auto takes modes
    sensors = Sensors(encoder_resolution=0.0, accelerometer_noise=0.02, force_noise=0.0)
    runs = {"auto": {}, "dense": {}, "modal": {}, "one-trial modal": {"lockstep": False}}
    results = {name: simulate_batch(specs, 3000, seeds=np.random.SeedSequence(5),
                                    step=name.split()[-1], sensors=sensors, **options)
               for name, options in runs.items()}
    assert all(results[name].in_modes.all() for name in ("auto", "modal", "one-trial modal"))
    assert not results["dense"].in_modes.any()
    for name, dense in results["dense"].metrics.items():
        scale = np.maximum(np.abs(dense), 1.0 if "time" in name else 1e-3)
        for modes in ("modal", "one-trial modal"):  # lockstep in modes, and one at a time
            assert np.all(np.abs(results[modes].metrics[name] - dense) <= 1e-9 * scale), \
                (modes, name)
        np.testing.assert_array_equal(results["auto"].metrics[name],
                                      results["modal"].metrics[name])
    # a batch's one-trial modal trial is the single modal trial (the same noise streams)
    child = np.random.SeedSequence(5).spawn(len(specs))[2]
    single = simulate_in_modes(specs[2].chain, specs[2].controller, MOVE, 3000,
                               friction=FRICTION, sensors=sensors,
                               rng=np.random.default_rng(child))
    for name, values in results["one-trial modal"].metrics.items():
        assert values[2] == single.metrics[name], name


def test_auto_steps_in_modes_from_sixteen_states_lockstep_or_not():
    for chain, lockstep, expected in ((split_axis(2), False, False),
                                      (split_axis(6), True, False),
                                      (split_axis(7), False, False),
                                      (split_axis(8), True, True),
                                      (split_axis(10), False, True),
                                      (split_axis(14), True, True)):
        result = simulate_batch(_specs(chain, 2), 20_000, seeds=np.random.SeedSequence(1),
                                lockstep=lockstep)
        assert result.in_modes.tolist() == [expected] * 2, (chain.n_masses, lockstep)


def test_auto_keeps_the_dense_step_where_the_decomposition_would_not_repay_itself():
    # 3 x 3000 trial-samples of one plant: the decomposition (11 ms at N = 20) costs more
    # than the modal step saves there; step="modal" still takes it when asked
    specs = _specs(split_axis(20), 3)
    assert 3 * 3000 < modal.MODAL_MIN_TRIAL_SAMPLES
    assert not simulate_batch(specs, 3000, seeds=np.random.SeedSequence(1)).in_modes.any()
    assert simulate_batch(specs, 3000, seeds=np.random.SeedSequence(1),
                          step="modal").in_modes.all()


def test_modal_step_refusals_name_the_reason(monkeypatch):
    hardening = Chain(split_axis(8).masses, split_axis(8).stiffnesses,
                      split_axis(8).dampings, (1e9,) * 7)
    with pytest.raises(SimulationError, match="hardening"):
        simulate_batch(_specs(hardening, 2), 200, seeds=np.random.SeedSequence(1),
                       step="modal")
    with pytest.raises(SimulationError, match="step"):
        simulate_batch(_specs(split_axis(8), 2), 200, seeds=np.random.SeedSequence(1),
                       step="fast")
    with pytest.raises(SimulationError, match="compiled engine"):
        simulate_batch(_specs(split_axis(8), 2), 200, seeds=np.random.SeedSequence(1),
                       step="modal", engine="reference")
    # a plant the decomposition refuses: auto falls back to the dense step, modal says why
    monkeypatch.setattr(modal, "MAX_RESIDUAL", 0.0)
    simulate_module._modal_form.cache_clear()
    try:
        auto = simulate_batch(_specs(split_axis(20), 2), 20_000,
                              seeds=np.random.SeedSequence(1))
        assert not auto.in_modes.any()
        with pytest.raises(SimulationError, match="misses Phi"):
            simulate_batch(_specs(split_axis(20), 2), 300, seeds=np.random.SeedSequence(1),
                           step="modal")
    finally:
        simulate_module._modal_form.cache_clear()


def test_a_diverging_trial_is_refused_at_the_same_sample_as_by_the_dense_step():
    chain = split_axis(10)
    # a bandwidth far beyond what 1 kHz sampling can hold: the sampled loop is unstable
    unstable = AccelerationFeedback.from_bandwidth(chain.masses, 2 * np.pi * 400)
    messages = []
    for step in ("dense", "modal"):
        with pytest.raises(SimulationError, match="diverged") as raised:
            simulate_batch([TrialSpec(chain, unstable, MOVE)], 5000,
                           seeds=np.random.SeedSequence(1), step=step)
        messages.append(str(raised.value))
    assert messages[0] == messages[1]
