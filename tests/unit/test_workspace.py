"""The workspace map's building blocks: interpolation weights against scipy's grid
interpolator, the smoothness prior, and the learner's and scheduler's contracts."""

import numpy as np
import pytest
import scipy.interpolate
from hypothesis import given
from hypothesis import strategies as st

from cmmsd import LearningError
from cmmsd.learning import MassMapLearner, schedule_move
from cmmsd.learning.workspace import interpolation_weights, smoothness_information

GRID = (np.array([0.0, 0.3, 1.0]), np.array([0.0, 0.2, 0.5, 0.8]))


@given(st.lists(st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 0.8)), min_size=1, max_size=20),
       st.integers(0, 2**32 - 1))
def test_weights_interpolate_like_scipy(points, seed):
    points = np.array(points)
    values = np.random.default_rng(seed).normal(size=(3, 4))
    weights = interpolation_weights(("x", "z"), GRID, points)
    assert np.all(weights >= -1e-15)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-12)
    oracle = scipy.interpolate.RegularGridInterpolator(GRID, values, method="linear")(points)
    np.testing.assert_allclose(weights @ values.ravel(), oracle, atol=1e-12)


def test_a_one_node_coordinate_is_constant():
    weights = interpolation_weights(("x", "z"), (np.array([0.0]), GRID[1]),
                                    np.array([[5.0, 0.2]]))
    np.testing.assert_allclose(weights, [[0, 1, 0, 0]], atol=1e-15)


def test_points_outside_the_map_name_the_coordinate():
    with pytest.raises(LearningError, match=r"points\[z\].*0\.9.*outside"):
        interpolation_weights(("x", "z"), GRID, np.array([[0.5, 0.9]]))


def test_the_smoothness_prior_leaves_a_linear_trend_free():
    information = smoothness_information(GRID, value_std=1e9, curvature_std=1.0)
    x, z = np.meshgrid(*GRID, indexing="ij")
    linear = (3.0 + 2.0 * x - 5.0 * z + 0.0 * x * z).ravel()
    bilinear = (x * z).ravel()  # no second derivative along either coordinate alone
    curved = (z**2).ravel()
    assert linear @ information @ linear == pytest.approx(0.0, abs=1e-9)
    assert bilinear @ information @ bilinear == pytest.approx(0.0, abs=1e-9)
    # z^2 has d2/dz2 = 2 at the two interior z nodes, for each of the three x nodes
    assert curved @ information @ curved == pytest.approx(3 * 2 * 2.0**2, rel=1e-9)


def test_a_fresh_map_is_not_trusted_and_says_what_it_needs():
    learner = MassMapLearner(("x", "z"), GRID, (100.0, 10.0), 100.0, 150.0, 5.0)
    estimate = learner.masses_at(np.array([[0.5, 0.4]]))
    np.testing.assert_allclose(estimate.mean, [[100.0, 10.0]])
    assert np.all(estimate.std > 25.0)  # the prior: 100 kg per node, smoothed
    plan = schedule_move(learner, (0.1, 0.4), (0.9, 0.4), (0.95e5,), 4.0, 62.8)
    assert not plan.trusted
    assert plan.jerk_interval[0] < plan.jerk < plan.jerk_interval[1]


def test_bad_map_settings_are_refused():
    with pytest.raises(LearningError, match="grid"):
        MassMapLearner(("x", "z"), (np.array([0.0, 0.0]), GRID[1]), (1.0, 1.0), 1.0, 1.0, 1.0)
    with pytest.raises(LearningError, match="curvature_std"):
        MassMapLearner(("x", "z"), GRID, (1.0, 1.0), 1.0, -1.0, 1.0)
    with pytest.raises(LearningError, match="coordinates"):
        MassMapLearner(("x", "x"), GRID, (1.0, 1.0), 1.0, 1.0, 1.0)
