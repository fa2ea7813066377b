"""What a sweep is: axes over the keys of a base learning run, replicates, seeds.

A sweep file (TOML, ``kind = "sweep"``) holds the sweep's settings in ``[sweep]``, its
axes in ``[[sweep.axes]]`` and the base point in ``[scenario]`` (the fields of
:class:`cmmsd.experiments.learning_run.LearningRun`; the axis is ``[scenario.axis]``).
Every axis names a key of the base by its dotted path (``axis.sensors.accelerometer_noise``,
``axis.chain.stiffnesses[0]``, ``learner``) and its values: a list (``values``), an
inclusive grid (``grid = [start, stop, count]``, ``log = true`` for a geometric one), or
``random = [low, high, count]`` draws (uniform; log-uniform with ``log``) taken from the
sweep's seed. The points are every combination of the axes' values, each run
``replicates`` times. Point ``i`` gets the seed ``SeedSequence(seed, spawn_key=(i,))``:
the same on every executor, and independent of which points run together.

Every point is built (and so validated) before any work starts: an unknown key, a value
of the wrong type or out of range is an error naming the file and the key.
"""

from __future__ import annotations

import hashlib
import itertools
import re
import json
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..experiments.learning_run import METRICS, LearningRun
from ..io.scenario_files import (ScenarioFileError, file_seed, from_plain, read_toml,
                                 replace_path, to_plain)

SWEEP_SCHEMA_VERSION = 1


class SweepSpecError(ScenarioFileError):
    """A sweep file that cannot be run as written."""


@dataclass(frozen=True)
class SweepAxis:
    """One axis: a dotted ``key`` of the base point and its values (exactly one of
    ``values``, ``grid`` = (start, stop, count), ``random`` = (low, high, count))."""

    key: str
    values: tuple[typing.Any, ...] = ()
    grid: tuple[float, float, int] | None = None
    random: tuple[float, float, int] | None = None
    log: bool = False

    def __post_init__(self) -> None:
        given = [name for name in ("values", "grid", "random")
                 if (getattr(self, name) if name != "values" else self.values)]
        if len(given) != 1:
            raise SweepSpecError(f"axis {self.key}", given or "nothing",
                                 "must give exactly one of values, grid or random")
        for name in ("grid", "random"):
            spec = getattr(self, name)
            if spec is None:
                continue
            low, high, count = spec
            if count < 1:
                raise SweepSpecError(f"axis {self.key}.{name}", list(spec),
                                     "is empty: its count must be >= 1")
            if not (math.isfinite(low) and math.isfinite(high)):
                raise SweepSpecError(f"axis {self.key}.{name}", list(spec), "must be finite")
            if self.log and (low <= 0 or high <= 0):
                raise SweepSpecError(f"axis {self.key}.{name}", list(spec),
                                     "must be > 0 on a log scale")
        for value in self.values:
            if not isinstance(value, (bool, int, float, str)):
                raise SweepSpecError(f"axis {self.key}.values", value,
                                     "must be numbers, strings or booleans")

    def draw(self, rng: np.random.Generator) -> list:
        if self.values:
            return list(self.values)
        low, high, count = self.grid if self.grid is not None else self.random
        if self.grid is not None:
            points = (np.geomspace(low, high, count) if self.log
                      else np.linspace(low, high, count))
        else:
            u = rng.random(count)
            points = (np.exp(np.log(low) + u * (np.log(high) - np.log(low))) if self.log
                      else low + u * (high - low))
        return [float(x) for x in points]


@dataclass(frozen=True)
class SweepSpec:
    """The sweep's settings.

    Attributes:
        axes: the axes (their product is the set of points).
        replicates: runs of every combination, each with its own seed.
        metrics: the metrics kept (see ``cmmsd.experiments.learning_run.METRICS``).
        points_per_task: points one task runs, so that a task amortises scheduling; by
            default (None) the points to run are split into about 4 tasks per worker,
            at most 32 points each (load balance, and little lost with a killed task).
        timeout: seconds a point may run; a point over it is recorded as timed out.
        holds: what "the method holds" means at a point, for the summary: every listed
            metric within its bound in absolute value (``{jerk_error = 0.02}``), and the
            point ran.
    """

    axes: tuple[SweepAxis, ...] = ()
    replicates: int = 1
    metrics: tuple[str, ...] = METRICS
    points_per_task: int | None = None
    timeout: float = 600.0
    holds: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for metric, bound in self.holds.items():
            if metric not in self.metrics:
                raise SweepSpecError(f"holds.{metric}", bound, "must bound a kept metric "
                                     f"({list(self.metrics)})")
            if not (bound >= 0):
                raise SweepSpecError(f"holds.{metric}", bound, "must be >= 0")
        for name in ("replicates", "points_per_task"):
            value = getattr(self, name)
            if name == "points_per_task" and value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise SweepSpecError(name, value, "must be an integer >= 1")
        if not (self.timeout > 0):
            raise SweepSpecError("timeout", self.timeout, "must be > 0 s")
        unknown = [m for m in self.metrics if m not in METRICS]
        if unknown or not self.metrics:
            raise SweepSpecError("metrics", unknown or list(self.metrics),
                                 f"must be some of {list(METRICS)}")
        keys = [a.key for a in self.axes]
        if len(set(keys)) != len(keys):
            raise SweepSpecError("axes", keys, "must not repeat a key")


@dataclass(frozen=True, eq=False)
class Point:
    """One point: its index (its seed's spawn key), replicate, axis values and run."""

    index: int
    replicate: int
    values: dict
    run: LearningRun


@dataclass(frozen=True, eq=False)
class Sweep:
    """A parsed sweep file: settings, base point, seed, and every point, validated."""

    name: str
    spec: SweepSpec
    base: LearningRun
    seed: int
    points: tuple[Point, ...]
    axis_values: dict = field(default_factory=dict)

    @property
    def digest(self) -> str:
        """Identifies the sweep's content: results of another digest are not mixed in.
        How the points are grouped into tasks changes no result, so it is left out."""
        spec = to_plain(self.spec)
        spec.pop("points_per_task", None)
        text = json.dumps({"version": SWEEP_SCHEMA_VERSION, "spec": spec,
                           "base": to_plain(self.base), "seed": self.seed},
                          sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def point_seed(self, index: int) -> np.random.SeedSequence:
        return np.random.SeedSequence(self.seed, spawn_key=(index,))


MAX_POINTS = 100_000  # every point is built and validated before any work starts
SAFE_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9._-]{0,63}")


def parse_sweep(data: dict, source: str = "sweep") -> Sweep:
    """A sweep from the plain data of a sweep file."""
    if data.get("kind") != "sweep":
        raise SweepSpecError(f"{source}: kind", data.get("kind"), "must be 'sweep'")
    seed = file_seed(data, source, {"kind", "seed", "name", "sweep", "scenario"}, SweepSpecError)
    try:
        spec = from_plain(SweepSpec, data.get("sweep", {}), source, "sweep")
    except ScenarioFileError as error:
        raise SweepSpecError(error.name, error.value, error.allowed) from None
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not SAFE_NAME.fullmatch(name):
        raise SweepSpecError(f"{source}: name", name,
                             "must be 1-64 letters, digits, '.', '_' or '-', not starting "
                             "with '.' (it names the default output folder sweep-NAME)")
    # the size before anything is drawn or built: a 1e8-point grid is refused at once
    counts = [len(axis.values) if axis.values else int((axis.grid or axis.random)[2])
              for axis in spec.axes]
    total = math.prod(counts) * spec.replicates
    if total > MAX_POINTS:
        raise SweepSpecError(f"{source}: sweep", f"{total:.3g} points ({' x '.join(map(str, counts))}"
                             f" x {spec.replicates} replicates)",
                             f"must have at most {MAX_POINTS:,} points; split the sweep")
    base = from_plain(LearningRun, data.get("scenario", {}), source, "scenario")
    rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))  # the random axes' draws
    axis_values = {axis.key: axis.draw(rng) for axis in spec.axes}
    points = []
    combinations = itertools.product(*axis_values.values()) if spec.axes else [()]
    for combination in combinations:
        values = dict(zip(axis_values, combination))
        run = replace_point(base, values, source)
        for replicate in range(spec.replicates):
            points.append(Point(len(points), replicate, values, run))
    return Sweep(name=name, spec=spec, base=base,
                 seed=seed, points=tuple(points), axis_values=axis_values)


def load_sweep(path) -> Sweep:
    """Read and validate a sweep file: every point is built before it returns."""
    return parse_sweep(read_toml(path), str(path))


def sweep_document(sweep_name: str, spec: SweepSpec, base: LearningRun, seed: int) -> dict:
    """The plain data of a sweep file (what ``cmmsd scenario show`` prints)."""
    return {"kind": "sweep", "name": sweep_name, "seed": seed, "sweep": to_plain(spec),
            "scenario": to_plain(base)}


def task_size(spec: SweepSpec, n_points: int, workers: int) -> int:
    """Points per task: the spec's, or about 4 tasks per worker, 1 to 32 points each."""
    if spec.points_per_task is not None:
        return spec.points_per_task
    return max(1, min(32, math.ceil(n_points / (4 * max(workers, 1)))))


def chunks(points, size: int) -> list[list]:
    return [list(points[i:i + size]) for i in range(0, len(points), size)]


def replace_point(run: LearningRun, values: dict, source: str = "sweep") -> LearningRun:
    """The run of a point from the base and its axis values (what a worker rebuilds)."""
    for key, value in values.items():
        run = replace_path(run, key, value, source, "scenario.")
    return run

