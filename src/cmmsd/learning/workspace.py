"""Workspace maps of the modal masses: the interpolation the paper promises but never gives.

The masses are unknowns at the nodes of a grid over workspace coordinates, and between
the nodes they are multilinear in position (degree-1 B-splines: the same rule as
:class:`cmmsd.model.ParameterMap` and the simulator). A sample taken at position ``q``
then gives one linear equation in the node masses,

    u = sum_i m_i(q) a_i + friction = sum_{n,i} w_n(q) a_i M_{n,i} + friction,

so every sample of every trial, tagged with where it was taken, updates one Gaussian
over all node masses (the pooled, friction-aware learner with these rows). Nodes that no
trial came near are held by a smoothness prior, a Gaussian Markov random field that
penalises the second differences of the masses along each coordinate (``curvature_std``
[kg/m^2]): a straight trend between and beyond the learned places costs nothing, so the
map interpolates linearly between them and extrapolates their trend, with an uncertainty
that grows with the distance from the data. The uncertainty at any place is
``w(q)^T Sigma w(q)`` per mass.

:func:`schedule_move` turns the map into the acceleration-feedback masses and the eq. (6)
jerk of any new move, with the spread of the jerk over +-2 standard deviations of the
masses and a flag when the map is not sure enough there.
"""

from __future__ import annotations

from ..boundary import checked, checked_fields

import itertools
import math
from dataclasses import dataclass

import numpy as np
import scipy.interpolate

from ..control import AccelerationFeedback
from ..errors import LearningError
from ..sim import Trial
from ..validation import finite_array, positive
from .jerk_tuning import jerk_from_masses
from .learners import PooledLearner
from .pooled import FrictionTerms, PooledEstimator
from .regression import DEFAULT_CUTOFF


def _check_grid(coordinates, grid) -> tuple[tuple[str, ...], tuple[np.ndarray, ...]]:
    coordinates = tuple(coordinates)
    if not coordinates or len(set(coordinates)) != len(coordinates):
        raise LearningError("coordinates", coordinates, "must be one or more distinct names")
    if len(grid) != len(coordinates):
        raise LearningError("grid", f"{len(grid)} node arrays",
                            f"must have one per coordinate ({len(coordinates)})")
    nodes = []
    for name, g in zip(coordinates, grid):
        g = np.asarray(g, dtype=float)
        if g.ndim != 1 or g.size < 1 or not np.all(np.isfinite(g)) or np.any(np.diff(g) <= 0):
            raise LearningError(f"grid[{name}]", np.asarray(g).tolist(),
                                "must be a strictly increasing 1-D array of finite positions [m]")
        nodes.append(g)
    return coordinates, tuple(nodes)


def _check_points(coordinates, grid, points) -> np.ndarray:
    """``points`` as a finite ``(n, D)`` array inside the grid's range, or an error
    naming the coordinate."""
    points = np.atleast_2d(np.asarray(points, dtype=float))
    if points.shape[1] != len(coordinates) or not np.all(np.isfinite(points)):
        raise LearningError("points", f"array of shape {points.shape}",
                            f"must be finite, with one column per coordinate {coordinates}")
    for d, (name, nodes) in enumerate(zip(coordinates, grid)):
        if nodes.size == 1:
            continue
        outside = (points[:, d] < nodes[0]) | (points[:, d] > nodes[-1])
        if np.any(outside):
            raise LearningError(f"points[{name}]", float(points[outside, d][0]),
                                f"is outside the map's range [{nodes[0]}, {nodes[-1]}] m")
    return points


def _centre(positions: np.ndarray) -> np.ndarray:
    """The middle of the box of positions a trial covered."""
    return 0.5 * (positions.min(axis=0) + positions.max(axis=0))


def interpolation_weights(coordinates, grid, points) -> np.ndarray:
    """``(n_points, n_nodes)`` multilinear weights of the grid nodes (C order over the
    grid's shape) at ``points`` ``(n_points, D)``; each row sums to 1. Points outside the
    grid's range are refused, naming the coordinate."""
    coordinates, grid = _check_grid(coordinates, grid)
    points = _check_points(coordinates, grid, points)
    weights = np.ones((points.shape[0], 1))
    for d, nodes in enumerate(grid):
        x = points[:, d]
        if nodes.size == 1:
            factor = np.ones((x.size, 1))  # constant along this coordinate
        else:
            # degree-1 B-splines on these knots are the hat functions of linear interpolation
            knots = np.concatenate(([nodes[0]], nodes, [nodes[-1]]))
            factor = scipy.interpolate.BSpline.design_matrix(x, knots, 1).toarray()
        weights = (weights[:, :, None] * factor[:, None, :]).reshape(x.size, -1)
    return weights


def smoothness_information(grid, value_std: float, curvature_std: float) -> np.ndarray:
    """The GMRF prior information of one field on the grid's nodes:
    ``I / value_std^2 + sum_d D_d^T D_d / curvature_std^2``, D_d the second divided
    differences along coordinate d [1/m^2] (a linear trend is not penalised)."""
    shape = tuple(g.size for g in grid)
    size = int(np.prod(shape))
    information = np.eye(size) / value_std**2
    for d, nodes in enumerate(grid):
        if nodes.size < 3:
            continue
        h = np.diff(nodes)
        second = np.zeros((nodes.size - 2, nodes.size))
        for j in range(nodes.size - 2):
            h1, h2 = h[j], h[j + 1]
            second[j, j:j + 3] = 2.0 / (h1 * h2 * (h1 + h2)) * np.array([h2, -(h1 + h2), h1])
        # along coordinate d, independently for every node of the other coordinates
        before = int(np.prod(shape[:d]))
        after = int(np.prod(shape[d + 1:]))
        operator = np.kron(np.kron(np.eye(before), second), np.eye(after))
        information += operator.T @ operator / curvature_std**2
    return information


@dataclass(frozen=True, eq=False)
class MassEstimate:
    """Masses at some places: ``mean`` and ``std`` ``(n_points, N)`` [kg]."""

    points: np.ndarray
    mean: np.ndarray
    std: np.ndarray


@checked_fields(LearningError)
class MassMapLearner(PooledLearner):
    """The modal masses over the workspace, learned from position-tagged samples.

    Args:
        coordinates: names of the workspace coordinates of the map, e.g. ``("x", "z")``.
        grid: node positions per coordinate [m].
        initial_masses: prior mean of the masses, the same at every node [kg].
        mass_std: prior standard deviation of each node's masses [kg].
        curvature_std: prior standard deviation of the masses' second derivative along
            each coordinate [kg/m^2]: how sharply the masses may bend between nodes.
        measurement_std, friction, friction_std, drift_std, cutoff: as
            :class:`PooledLearner` (the friction terms are one set for the whole axis).
        own_coordinate: the coordinate that is this axis's own position (its encoder).

    ``update(trial, move, positions)`` takes the workspace position of every sample of
    the trial, ``(n_samples, D)`` in the order of ``coordinates``; without it, the
    positions are the encoder for ``own_coordinate`` and the trial's
    ``workspace_positions`` for the others (what a log carries).
    """

    def __init__(self, coordinates, grid, initial_masses, mass_std: float,
                 curvature_std: float, measurement_std: float,
                 friction: FrictionTerms | None = FrictionTerms(deadband=1e-3),
                 friction_std: float = 1e3, drift_std: float = 0.1,
                 cutoff: float = DEFAULT_CUTOFF, own_coordinate: str | None = None) -> None:
        self.coordinates, self.grid = _check_grid(coordinates, grid)
        self.own_coordinate = self.coordinates[0] if own_coordinate is None else own_coordinate
        if self.own_coordinate not in self.coordinates:
            raise LearningError("own_coordinate", own_coordinate,
                                f"must be one of the coordinates {self.coordinates}")
        masses = np.asarray(initial_masses, dtype=float)
        if masses.ndim != 1 or masses.size < 1 or np.any(masses <= 0):
            raise LearningError("initial_masses", initial_masses, "must be masses > 0 kg")
        positive("mass_std", mass_std, LearningError)
        self._curvature_std = positive("curvature_std", curvature_std, LearningError)
        self.shape = tuple(g.size for g in self.grid)
        self.n_nodes = int(np.prod(self.shape))
        self._centre = None  # the middle of the positions the last trial covered
        super().__init__(masses, mass_std, measurement_std, friction=friction,
                         friction_std=friction_std, drift_std=drift_std, cutoff=cutoff)
        self.name = "workspace map, pooled with friction terms" if friction is not None \
            else "workspace map, the paper's model"

    def _new_estimator(self, masses, mass_std, measurement_std, friction_std,
                       drift_std) -> PooledEstimator:
        """The pooled estimator over (node masses, friction), with the GMRF prior."""
        n = masses.size
        k = self.n_nodes * n
        n_terms = self._n_terms
        # the node masses are ordered (node, mass): parameter node * N + i is M[node, i]
        field = smoothness_information(self.grid, mass_std, self._curvature_std)
        self._mass_prior_information = np.kron(field, np.eye(n))
        information = np.zeros((k + n_terms, k + n_terms))
        information[:k, :k] = self._mass_prior_information
        information[k:, k:] = np.eye(n_terms) / friction_std**2
        names = [f"M[{node}]{i + 1}" for node in range(self.n_nodes) for i in range(n)] + (
            [] if self.friction is None else self.friction.names())
        prior = np.concatenate((np.tile(masses, self.n_nodes), np.zeros(n_terms)))
        return PooledEstimator(names, prior, np.ones(prior.size), measurement_std,
                               np.concatenate((np.full(k, drift_std), np.zeros(n_terms))),
                               prior_information=information)

    def positions_of(self, trial: Trial) -> np.ndarray:
        """Each sample's position: the encoder for the own coordinate, the trial's
        ``workspace_positions`` for the others."""
        logged = trial.workspace_positions or {}
        columns = []
        for name in self.coordinates:
            if name == self.own_coordinate:
                columns.append(trial.encoder)
            elif name in logged:
                columns.append(np.asarray(logged[name], dtype=float))
            else:
                raise LearningError("trial.workspace_positions", sorted(logged),
                                    f"must hold the position '{name}' of every sample "
                                    f"(log it as position_{name}) to learn the map")
        return np.column_stack(columns)

    def _positions(self, trial: Trial, positions) -> np.ndarray:
        if positions is None:
            positions = self.positions_of(trial)
        return finite_array("positions", positions, LearningError,
                            shape=(trial.n_samples, len(self.coordinates)))

    def update(self, trial: Trial, move, positions=None) -> np.ndarray:
        """Learn from one trial taken at ``positions``; return the masses at the middle
        of the positions it covered [kg]."""
        positions = self._positions(trial, positions)
        _check_points(self.coordinates, self.grid, positions)  # refuse outside, before work
        self._learn(trial, positions)
        self._centre = _centre(positions)
        return self.masses_at(self._centre).mean[0]

    @property
    def mass_std(self) -> np.ndarray | None:
        """Standard deviations of the masses last returned by ``update`` [kg]."""
        return None if self._centre is None else self.masses_at(self._centre).std[0]

    def _weights(self, points) -> np.ndarray:
        return interpolation_weights(self.coordinates, self.grid, points)

    def _rows(self, observation, samples, positions):
        n = self.n_masses
        weights = self._weights(positions[samples])
        accelerations = observation[:, :n]
        rows = (weights[:, :, None] * accelerations[:, None, :]).reshape(len(samples), -1)
        return np.column_stack((rows, observation[:, n:]))

    def _forget_masses(self, information):
        k = self.n_mass_parameters
        information = information.copy()
        information[:k, :] = 0.0
        information[:, :k] = 0.0
        information[:k, :k] = self._mass_prior_information
        return information

    def _point_rows(self, points) -> np.ndarray:
        """``(n_points, N, k)``: the rows that give each mass at each point."""
        weights = self._weights(points)
        n = self.n_masses
        return (weights[:, None, :, None] * np.eye(n)[None, :, None, :]).reshape(
            weights.shape[0], n, -1)

    def _mass_information(self, state, positions):
        rows = self._point_rows(_centre(positions))[0]
        k = self.n_mass_parameters
        covariance = np.linalg.inv(state.information)[:k, :k]
        return np.linalg.inv(rows @ covariance @ rows.T)

    def masses_at(self, points) -> MassEstimate:
        """The learned masses and their standard deviations at ``points`` ``(n, D)``."""
        points = np.atleast_2d(np.asarray(points, dtype=float))
        rows = self._point_rows(points)
        state = self.estimator.state
        k = self.n_mass_parameters
        covariance = np.linalg.inv(state.information)[:k, :k]
        mean = rows @ state.mean[:k]
        variance = np.einsum("pik,kl,pil->pi", rows, covariance, rows)
        return MassEstimate(points=points, mean=mean, std=np.sqrt(np.maximum(variance, 0.0)))

    @property
    def node_masses(self) -> np.ndarray:
        """The learned masses at the nodes, ``(*grid_shape, N)`` [kg]."""
        k = self.n_mass_parameters
        return self.estimator.state.mean[:k].reshape(*self.shape, self.n_masses)


@dataclass(frozen=True, eq=False)
class MoveSchedule:
    """What the map gives a new move.

    Attributes:
        masses, masses_std: the controller's masses, at the middle of the move [kg].
        controller: acceleration feedback with those masses.
        end_masses, end_masses_std: the masses where the move ends [kg].
        jerk: eq. (6) with the masses and the known stiffnesses where the move ends
            (its residual vibration is the end point's) [m/s^3].
        jerk_interval: the lowest and highest eq. (6) jerk over the corners of
            end_masses +- 2 end_masses_std [m/s^3].
        trusted: every mass's standard deviation is within ``tolerance`` of its mean.
    """

    masses: tuple[float, ...]
    masses_std: tuple[float, ...]
    controller: AccelerationFeedback
    end_masses: tuple[float, ...]
    end_masses_std: tuple[float, ...]
    jerk: float
    jerk_interval: tuple[float, float]
    trusted: bool


@checked(LearningError)
def schedule_move(learner: MassMapLearner, start, end, stiffnesses, a_max: float,
                  bandwidth: float, tolerance: float = 0.05) -> MoveSchedule:
    """The acceleration-feedback masses and the eq. (6) jerk of a move from ``start`` to
    ``end`` (workspace positions in the learner's coordinates), from the learned map.

    ``stiffnesses`` [N/m] are the chain's at the end point (known, as the paper assumes:
    "K varies less"). ``tolerance``: the largest relative standard deviation of a mass for
    the schedule to count as trusted."""
    start = np.asarray(start, dtype=float)
    end = np.asarray(end, dtype=float)
    estimate = learner.masses_at(np.vstack((0.5 * (start + end), end)))
    mid_mean, end_mean = estimate.mean
    mid_std, end_std = estimate.std
    if np.any(mid_mean <= 0) or np.any(end_mean <= 0):
        raise LearningError("map masses", np.round(estimate.mean, 3).tolist(),
                            "must be > 0 kg where the move runs; learn there first")
    jerk = jerk_from_masses(end_mean, stiffnesses, a_max)
    corners = []
    for signs in itertools.product((-2.0, 2.0), repeat=end_mean.size):
        masses = np.maximum(end_mean + np.array(signs) * end_std, 1e-3 * end_mean)
        corners.append(jerk_from_masses(masses, stiffnesses, a_max))
    relative = np.concatenate((mid_std / mid_mean, end_std / end_mean))
    return MoveSchedule(
        masses=tuple(float(m) for m in mid_mean), masses_std=tuple(float(s) for s in mid_std),
        controller=AccelerationFeedback.from_bandwidth(mid_mean, bandwidth),
        end_masses=tuple(float(m) for m in end_mean),
        end_masses_std=tuple(float(s) for s in end_std), jerk=jerk,
        jerk_interval=(float(min(corners)), float(max(corners))),
        trusted=bool(np.all(relative <= tolerance)) and math.isfinite(jerk))
