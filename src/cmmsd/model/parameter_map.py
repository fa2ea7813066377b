"""Modal parameters over the workspace.

The paper's modal masses "vary with the position of the end-effector within the working
space" (M(Q), K(Q), A(Q) of eq. 1). A :class:`ParameterMap` holds every mass, stiffness
and damping of one axis's chain on a regular grid of workspace coordinates; between the
nodes the parameters are interpolated multilinearly (scipy's RegularGridInterpolator with
``method="linear"``, and the same rule inside the compiled simulator). Positive values at
the nodes therefore stay positive everywhere in the map's range.
"""

from __future__ import annotations

from ..boundary import checked, checked_fields

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import ModelError
from .chain import Chain


@checked_fields(ModelError)
@dataclass(frozen=True, eq=False)
class ParameterMap:
    """Chain parameters of one axis on a grid of workspace coordinates.

    Attributes:
        coordinates: names of the workspace coordinates, e.g. ``("x", "z")`` [m].
        grid: one strictly increasing array of node positions per coordinate [m].
        masses: ``(*grid_shape, N)`` [kg], > 0.
        stiffnesses: ``(*grid_shape, N-1)`` [N/m], > 0.
        dampings: ``(*grid_shape, N-1)`` [N s/m], >= 0.
    """

    coordinates: tuple[str, ...]
    grid: tuple[np.ndarray, ...]
    masses: np.ndarray
    stiffnesses: np.ndarray
    dampings: np.ndarray

    def __post_init__(self) -> None:
        coordinates = tuple(self.coordinates)
        if not coordinates or len(set(coordinates)) != len(coordinates):
            raise ModelError("map.coordinates", self.coordinates,
                             "must be one or more distinct names")
        if len(self.grid) != len(coordinates):
            raise ModelError("map.grid", f"{len(self.grid)} axes",
                             f"must have one node array per coordinate ({len(coordinates)})")
        grid = []
        for name, nodes in zip(coordinates, self.grid):
            nodes = np.asarray(nodes, dtype=float)
            if nodes.ndim != 1 or nodes.size < 1 or not np.all(np.isfinite(nodes)):
                raise ModelError(f"map.grid[{name}]", nodes.tolist(),
                                 "must be a 1-D array of finite positions")
            if np.any(np.diff(nodes) <= 0):
                raise ModelError(f"map.grid[{name}]", nodes.tolist(), "must be strictly increasing")
            nodes.setflags(write=False)
            grid.append(nodes)
        shape = tuple(g.size for g in grid)
        masses = self._values("map.masses", self.masses, shape, None, strictly_positive=True)
        n = masses.shape[-1]
        stiffnesses = self._values("map.stiffnesses", self.stiffnesses, shape, n - 1,
                                   strictly_positive=True)
        dampings = self._values("map.dampings", self.dampings, shape, n - 1,
                                strictly_positive=False)
        object.__setattr__(self, "coordinates", coordinates)
        object.__setattr__(self, "grid", tuple(grid))
        object.__setattr__(self, "masses", masses)
        object.__setattr__(self, "stiffnesses", stiffnesses)
        object.__setattr__(self, "dampings", dampings)

    @staticmethod
    def _values(name, values, shape, width, strictly_positive):
        array = np.array(values, dtype=float)
        if array.ndim != len(shape) + 1 or array.shape[:-1] != shape or (
                width is not None and array.shape[-1] != width):
            wanted = (*shape, "N" if width is None else width)
            raise ModelError(name, f"array of shape {array.shape}", f"must have shape {wanted}")
        if not np.all(np.isfinite(array)):
            raise ModelError(name, "array with non-finite entries", "must be finite everywhere")
        bad = array <= 0 if strictly_positive else array < 0
        if np.any(bad):
            index = tuple(int(i) for i in np.unravel_index(int(np.flatnonzero(bad)[0]), array.shape))
            raise ModelError(f"{name}{list(index)}", float(array[index]),
                             "must be > 0 everywhere in the workspace" if strictly_positive
                             else "must be >= 0 everywhere in the workspace")
        array.setflags(write=False)
        return array

    @classmethod
    def constant(cls, chain: Chain, coordinate: str = "x") -> "ParameterMap":
        """A map that is ``chain`` everywhere (one node, any position)."""
        return cls((coordinate,), (np.array([0.0]),), np.array([chain.masses]),
                   np.array([chain.stiffnesses]), np.array([chain.dampings]))

    @classmethod
    def from_function(cls, coordinates: tuple[str, ...], grid: tuple[np.ndarray, ...],
                      chain_at: Callable[..., Chain]) -> "ParameterMap":
        """Sample ``chain_at(**{name: position})`` at every grid node. Between nodes the
        map interpolates linearly: choose the grid fine enough for the function."""
        grid = tuple(np.asarray(g, dtype=float) for g in grid)
        shape = tuple(g.size for g in grid)
        masses = stiffnesses = dampings = None
        for index in np.ndindex(*shape):
            point = {name: float(g[i]) for name, g, i in zip(coordinates, grid, index)}
            chain = chain_at(**point)
            if not isinstance(chain, Chain):
                raise ModelError("chain_at", chain, "must return a cmmsd.model.Chain")
            if masses is None:
                n = chain.n_masses
                masses = np.empty((*shape, n))
                stiffnesses = np.empty((*shape, n - 1))
                dampings = np.empty((*shape, n - 1))
            masses[index], stiffnesses[index], dampings[index] = (
                chain.masses, chain.stiffnesses, chain.dampings)
        return cls(tuple(coordinates), grid, masses, stiffnesses, dampings)

    @property
    def n_masses(self) -> int:
        return int(self.masses.shape[-1])

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(g.size for g in self.grid)

    def bounds(self, coordinate: str) -> tuple[float, float]:
        nodes = self.grid[self.index(coordinate)]
        return float(nodes[0]), float(nodes[-1])

    def index(self, coordinate: str) -> int:
        try:
            return self.coordinates.index(coordinate)
        except ValueError:
            raise ModelError("coordinate", coordinate,
                             f"must be one of the map's coordinates {self.coordinates}") from None

    def check_inside(self, name: str, point: np.ndarray) -> None:
        """Refuse positions outside the map's range, naming the coordinate."""
        point = np.atleast_2d(np.asarray(point, dtype=float))
        for d, (coordinate, nodes) in enumerate(zip(self.coordinates, self.grid)):
            if nodes.size == 1:
                continue  # constant along this coordinate
            low, high = nodes[0], nodes[-1]
            outside = (point[:, d] < low) | (point[:, d] > high)
            if np.any(outside):
                value = float(point[np.flatnonzero(outside)[0], d])
                raise ModelError(f"{name}[{coordinate}]", value,
                                 f"is outside the map's range [{low}, {high}] m")

    def flat_parameters(self) -> np.ndarray:
        """``(n_nodes, 3N-2)``: masses, stiffnesses, dampings per node (C order)."""
        n_nodes = int(np.prod(self.shape))
        return np.ascontiguousarray(np.concatenate(
            (self.masses.reshape(n_nodes, -1), self.stiffnesses.reshape(n_nodes, -1),
             self.dampings.reshape(n_nodes, -1)), axis=1))

    def parameters_at(self, point: np.ndarray) -> np.ndarray:
        """Interpolated ``(3N-2,)`` parameters at one point (or ``(n, 3N-2)`` at many)."""
        point = np.asarray(point, dtype=float)
        self.check_inside("position", point)
        values = self.flat_parameters().reshape(*self.shape, -1)
        active = [d for d, g in enumerate(self.grid) if g.size > 1]
        if not active:
            result = np.broadcast_to(values.reshape(-1), (*point.shape[:-1], values.shape[-1]))
            return np.array(result)
        squeezed = values.reshape(*[self.grid[d].size for d in active], -1)
        import scipy.interpolate  # here: what only a map's evaluation needs

        interpolator = scipy.interpolate.RegularGridInterpolator(
            tuple(self.grid[d] for d in active), squeezed, method="linear")
        result = interpolator(np.atleast_2d(point)[:, active])
        return result[0] if point.ndim == 1 else result

    def chain_at(self, point: np.ndarray | dict[str, float]) -> Chain:
        """The chain at one point of the workspace."""
        if isinstance(point, dict):
            point = np.array([point[name] for name in self.coordinates], dtype=float)
        p = self.parameters_at(np.asarray(point, dtype=float))
        n = self.n_masses
        return Chain(tuple(p[:n]), tuple(p[n:2 * n - 1]), tuple(p[2 * n - 1:]))
