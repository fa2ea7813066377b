"""An unstable simulation is an error, never a silent number: a mass that leaves the
bound the move allows (1 m plus 100 spans from its start) stops the trial."""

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
