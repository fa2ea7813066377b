"""An unstable simulation is an error or a flag, never a silent number: a mass that
leaves the bound the move allows (1 m plus 100 spans from its start) stops the trial, and
a trial whose sampled linear loop has a spectral radius of 1 or more is flagged as
diverging at any length, by every kernel (cmmsd.sim.loop_stability)."""

import numpy as np
import pytest

from cmmsd import AccelerationFeedback, CascadeController, Chain, plan_move, simulate
from cmmsd.errors import SimulationError
from cmmsd.sim.simulate import excursion_bound

AXIS = Chain((200.0, 40.0), (0.95e5,), (80.0,))


def test_an_unstable_loop_on_a_millimetre_move_is_an_error_not_kilometres():
    move = plan_move(1e-3, 2.0, 4.0, 34.0)
    # AF that believes the load three times heavier feeds it back positively: unstable
    unstable = AccelerationFeedback.from_bandwidth((200.0, 120.0), 2 * np.pi * 10)
    with pytest.raises(SimulationError, match="diverged") as caught:
        simulate(AXIS, unstable, move, 60_000)
    assert "bound the move and the plant allow" in str(caught.value)
    # a wildly stiff cascade diverges within a few samples, long before 1e9 x anything
    with pytest.raises(SimulationError, match="at sample"):
        simulate(AXIS, CascadeController(14.0, 1e8, 0.01), move, 2_000)


def test_the_bound_is_the_moves_span_and_never_trips_a_stable_run():
    move = plan_move(0.9, 2.0, 4.0, 34.0)
    segments = move.segments()
    assert excursion_bound(segments, np.zeros(2), 0.0) == pytest.approx(1.0 + 100 * 0.9)
    trial = simulate(AXIS, AccelerationFeedback.from_bandwidth(AXIS.masses, 2 * np.pi * 10),
                     move, 2500)
    assert np.abs(trial.positions).max() < 1.0
    # at rest with the load displaced, the initial positions set the span
    assert excursion_bound(np.array([[0.0, 0.0, 0, 0, 0]]), np.array([0.0, 1e-4]), 0.0) == \
        pytest.approx(1.0 + 100 * 1e-4)


# issue 27, item 2: over-estimated load masses whose loops are unstable by 1.0003-1.0025
# per sample, on moves of 1 mm to 0.9 m and trials of 2.5k to 40k samples: each is an
# error (it left the bound) or flagged as diverging, by every kernel
OVER_ESTIMATED = (1.75, 2.2, 3.1)  # m2_hat / m2: radius 1.00032, 1.0011, 1.0026


def _radius(factor):
    from cmmsd.sim import loop_spectral_radius

    return loop_spectral_radius(AXIS, AccelerationFeedback.from_bandwidth(
        (200.0, 40.0 * factor), 2 * np.pi * 10), 1e-3, AXIS_DRIVE)


AXIS_DRIVE = __import__("cmmsd").model.Actuator()


def test_the_grid_spans_the_audits_radii():
    radii = [_radius(f) for f in OVER_ESTIMATED]
    assert min(radii) < 1.00035 and max(radii) > 1.0025
    assert all(r > 1.0 for r in radii)
    assert _radius(1.5) < 1.0  # and a stable one for contrast


@pytest.mark.parametrize("distance", [1e-3, 1e-2, 0.9])
@pytest.mark.parametrize("n_samples", [2_500, 10_000, 40_000])
def test_no_over_estimated_trial_returns_numbers_without_an_error_or_a_flag(distance,
                                                                            n_samples):
    import warnings

    from cmmsd.sim import UnstableLoopWarning

    move = plan_move(distance, 2.0, 4.0, 34.0)
    for factor in OVER_ESTIMATED:
        controller = AccelerationFeedback.from_bandwidth((200.0, 40.0 * factor),
                                                         2 * np.pi * 10)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                trial = simulate(AXIS, controller, move, n_samples)
            except SimulationError as error:
                assert "diverged" in str(error)
                continue
        assert trial.diverging and trial.spectral_radius > 1.0
        assert any(issubclass(w.category, UnstableLoopWarning) for w in caught)


@pytest.mark.parametrize("step, lockstep", [("dense", False), ("dense", True),
                                            ("modal", False)])
def test_a_batch_flags_every_diverging_trial_whichever_kernel_runs_it(step, lockstep):
    import warnings

    from cmmsd import TrialSpec, simulate_batch
    from cmmsd.sim import UnstableLoopWarning

    move = plan_move(1e-2, 2.0, 4.0, 34.0)
    factors = (1.0, 1.5) + OVER_ESTIMATED
    specs = [TrialSpec(AXIS, AccelerationFeedback.from_bandwidth((200.0, 40.0 * f),
                                                                 2 * np.pi * 10), move)
             for f in factors]
    with pytest.warns(UnstableLoopWarning, match="3 of 5 trials"):
        try:
            result = simulate_batch(specs, 2_500, seeds=np.random.SeedSequence(0),
                                    step=step, lockstep=lockstep)
        except SimulationError as error:  # a trial left the bound: the batch is an error
            assert "diverged" in str(error)
            return
    assert result.diverging.tolist() == [False, False, True, True, True]
    np.testing.assert_allclose(result.spectral_radius[2:], [_radius(f) for f in
                                                           OVER_ESTIMATED])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a stable batch warns of nothing
        stable = simulate_batch(specs[:2], 2_500, seeds=np.random.SeedSequence(0), step=step,
                                lockstep=lockstep)
    assert not stable.diverging.any() and np.all(stable.spectral_radius < 1.0)


def test_the_radius_is_the_simulated_loops_with_filters_and_a_realistic_drive():
    import dataclasses

    from cmmsd.control.loops import closed_loop_matrix, plant_with_drive
    from cmmsd.model import Actuator
    from cmmsd.sim import Sensors

    sensors = dataclasses.replace(Sensors.ideal(), accelerometer_bandwidth=300.0)
    for drive in (Actuator(), dataclasses.replace(Actuator.realistic(), force_limit=np.inf)):
        for controller in (AccelerationFeedback.from_bandwidth((200.0, 40.0), 2 * np.pi * 10),
                           CascadeController.symmetric_optimum(240.0, 1e-3)):
            closed = closed_loop_matrix(AXIS, controller, 1e-3, drive,
                                        accelerometer_bandwidth=300.0)
            z0 = np.array([1e-3, -2e-3, 0.0, 0.0])
            trial = simulate(AXIS, controller, None, 300, initial_state=z0, sensors=sensors,
                             actuator=drive)
            state = np.zeros(closed.shape[0])
            state[:4] = z0
            state[plant_with_drive(AXIS, 1e-3, drive, 0.0, 300.0).a.shape[0]] = z0[0]
            # equal up to the two matrix exponentials' accuracy: the simulator's (scipy)
            # and the loop's (cmmsd.model.zoh) differ by up to 9e-10 on entries of the
            # filter-augmented step (a non-normal matrix of norm ~1e3 x Ts; without the
            # filters 1e-16), so positions agree to about 1e-8 relative over 300 samples
            for k in range(300):
                np.testing.assert_allclose(state[:2], trial.positions[k], rtol=0, atol=1e-10)
                state = closed @ state
