"""The Section V robot as a whole: a three-axis Cartesian pick-and-place robot.

Strokes X 1000 mm, Y 400 mm, Z 800 mm, 120 m/min and 4 m/s^2 on every axis (Fig. 3).
Each axis is a two-mass chain whose modal parameters depend on where the robot is:

- X (the gantry, which carries Y and Z): its load-side modal mass grows as the Z column
  extends (more of the column hangs below the carriage), and its stiffness falls along
  its own travel (a longer free belt span); at x = 0, z = 0.315 m it is the paper's axis
  (200 kg, 40 kg, K = 0.95e5 N/m).
- Y (carries Z): the load mass grows and the stiffness falls as Z extends.
- Z (the vertical column): the stiffness falls as it extends. Gravity is taken as
  compensated by the drive (weight balance), so it does not enter eq. (1).

These maps are this project's illustration, not measured data: the paper states only
that the modal masses vary with the end-effector position and that K varies less.

Every axis runs acceleration feedback (eq. 2) with the masses of its map at the start
of the cycle and its jerk from eq. (6) at that place; the three axes follow
synchronised moves (all finish together) with dwells between them. Each axis is
simulated with its map followed sample by sample at its own motor position, the other
coordinates at the other axes' reference positions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..analysis import CYCLE_TOLERANCE, settling_time
from ..control import AccelerationFeedback
from ..errors import ExperimentError
from ..learning import jerk_from_masses
from ..model import Chain, MotorFriction, ParameterMap
from ..sim import Sensors, Trial, simulate
from ..trajectory import Move, Path, plan_synchronized

AXES = ("x", "y", "z")
STROKES = {"x": (0.0, 1.0), "y": (0.0, 0.4), "z": (0.0, 0.8)}


def _grid(axis: str, points: int = 9) -> np.ndarray:
    low, high = STROKES[axis]
    return np.linspace(low, high, points)


def x_axis_map() -> ParameterMap:
    def chain(x: float, z: float) -> Chain:
        load = 40.0 + 30.0 * (z - 0.315) / 0.8  # column below the carriage
        stiffness = 0.95e5 * (1.0 - 0.15 * x)  # longer free belt span
        return Chain((200.0, load), (stiffness,), (80.0,))
    return ParameterMap.from_function(("x", "z"), (_grid("x"), _grid("z")), chain)


def y_axis_map() -> ParameterMap:
    def chain(y: float, z: float) -> Chain:
        return Chain((60.0, 15.0 + 10.0 * z / 0.8), (6e4 * (1.0 - 0.3 * z / 0.8),), (30.0,))
    return ParameterMap.from_function(("y", "z"), (_grid("y", 5), _grid("z")), chain)


def z_axis_map() -> ParameterMap:
    def chain(z: float) -> Chain:
        return Chain((20.0, 8.0), (4e4 * (1.0 - 0.4 * z / 0.8),), (15.0,))
    return ParameterMap.from_function(("z",), (_grid("z"),), chain)


@dataclass(frozen=True, eq=False)
class RobotScenario:
    """The robot, its cycle and its sensors (SI units).

    Attributes:
        maps: one ParameterMap per axis, keyed "x", "y", "z".
        waypoints: ``(n_points, 3)`` end-effector positions of the cycle [m]; the cycle
            moves through them in order.
        dwell: rest between moves [s].
        v_max, a_max: limits of every axis [m/s, m/s^2].
        bandwidth: acceleration-feedback bandwidth [rad/s].
        friction: friction on every motor.
        sensors: the sensors of every axis.
        settle: time simulated after the last move [s].
        period: sampling period [s].
    """

    maps: dict[str, ParameterMap] = field(default_factory=lambda: {
        "x": x_axis_map(), "y": y_axis_map(), "z": z_axis_map()})
    waypoints: np.ndarray = field(default_factory=lambda: np.array([
        [0.1, 0.05, 0.1], [0.1, 0.05, 0.7], [0.1, 0.05, 0.1],    # pick: down, up
        [0.9, 0.35, 0.1], [0.9, 0.35, 0.7], [0.9, 0.35, 0.1],    # travel, place: down, up
        [0.1, 0.05, 0.1]]))                                       # back
    dwell: float = 0.2
    v_max: float = 2.0
    a_max: float = 4.0
    bandwidth: float = 2.0 * math.pi * 10.0
    friction: MotorFriction = field(default_factory=lambda: MotorFriction(10.0, 5.0, 12.0))
    sensors: Sensors = field(default_factory=Sensors)
    settle: float = 0.6
    period: float = 1e-3

    def __post_init__(self) -> None:
        if set(self.maps) != set(AXES):
            raise ExperimentError("maps", sorted(self.maps), f"must have the axes {AXES}")
        points = np.asarray(self.waypoints, dtype=float)
        if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] < 2:
            raise ExperimentError("waypoints", points.shape, "must be (n_points >= 2, 3) [m]")
        for d, axis in enumerate(AXES):
            low, high = STROKES[axis]
            outside = (points[:, d] < low) | (points[:, d] > high)
            if np.any(outside):
                raise ExperimentError(f"waypoints[{int(np.flatnonzero(outside)[0])}][{axis}]",
                                      float(points[outside, d][0]),
                                      f"must lie within the {axis} stroke [{low}, {high}] m")
        object.__setattr__(self, "waypoints", points)

    def chain_at(self, axis: str, point: np.ndarray) -> Chain:
        parameter_map = self.maps[axis]
        coordinates = np.array([point[AXES.index(c)] for c in parameter_map.coordinates])
        return parameter_map.chain_at(coordinates)


@dataclass(frozen=True, eq=False)
class AxisRun:
    axis: str
    path: Path
    trial: Trial
    jerk: float
    masses: tuple[float, ...]
    move_settle_times: tuple[float | None, ...]  # per move, load within 2 mm [s after start]


@dataclass(frozen=True, eq=False)
class RobotRun:
    """The trials of every axis of one simulated cycle, with per-move settling."""

    name: str
    seed: int
    period: float
    move_starts: tuple[float, ...]
    move_ends: tuple[float, ...]
    axes: dict[str, AxisRun]
    waypoints: np.ndarray | None = None
    dwell: float = 0.0

    def summary(self) -> dict:
        per_move = []
        names = list(self.axes)
        for i, (start, end) in enumerate(zip(self.move_starts, self.move_ends)):
            settled = [self.axes[a].move_settle_times[i] for a in names]
            finite = [x for x in settled if x is not None]
            per_move.append({
                "start": start, "planned_duration": end - start,
                "settle_time": dict(zip(names, settled)),
                "settled_after": (max(finite) if len(finite) == len(names) else None),
            })
        return {
            "schema_version": 1, "scenario": self.name, "seed": self.seed,
            "waypoints": None if self.waypoints is None else self.waypoints.tolist(),
            "dwell": self.dwell,
            "cycle_planned": self.move_ends[-1],
            "axes": {a: {"jerk": _finite(r.jerk), "masses_at_start": list(r.masses),
                         "rms_tracking_error": r.trial.metrics["rms_tracking_error"],
                         "max_force": r.trial.metrics["max_force"]}
                     for a, r in self.axes.items()},
            "moves": per_move,
            "settings": {"period": self.period, "cycle_tolerance": CYCLE_TOLERANCE},
        }


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def run_robot_cycle(scenario: RobotScenario = RobotScenario(), seed: int = 0) -> RobotRun:
    """Plan the cycle, simulate every axis through it, measure each move's settling."""
    s = scenario
    start_point = s.waypoints[0]
    jerks, masses = {}, {}
    for axis in AXES:
        chain = s.chain_at(axis, start_point)
        masses[axis] = chain.masses
        jerks[axis] = jerk_from_masses(chain.masses, chain.stiffnesses, s.a_max)
    limits = [np.array([lim[a] for a in AXES]) if isinstance(lim, dict) else np.full(3, lim)
              for lim in (s.v_max, s.a_max, jerks)]
    per_axis_moves: dict[str, list[tuple[float, Move]]] = {a: [] for a in AXES}
    move_starts, move_ends = [], []
    t = 0.0
    for p0, p1 in zip(s.waypoints[:-1], s.waypoints[1:]):
        moves = plan_synchronized(p0, p1, *limits)
        duration = max(m.duration for m in moves if m is not None)
        move_starts.append(t)
        move_ends.append(t + duration)
        for axis, move in zip(AXES, moves):
            if move is not None:
                per_axis_moves[axis].append((t, move))
        t += duration + s.dwell
    n_samples = int(math.ceil((move_ends[-1] + s.settle) / s.period))
    paths = {}
    for axis in AXES:
        items = per_axis_moves[axis]
        if not items:
            raise ExperimentError("waypoints", s.waypoints.tolist(), f"the {axis} axis never moves")
        paths[axis] = Path(tuple(m for _, m in items), tuple(t0 for t0, _ in items))
    # other axes enter each map through their reference positions, at mid-sample
    mid = (np.arange(n_samples) + 0.5) * s.period
    references = np.column_stack([paths[a].at(mid)[0] for a in AXES])
    streams = np.random.SeedSequence(seed).spawn(len(AXES))
    runs = {}
    for d, axis in enumerate(AXES):
        parameter_map = s.maps[axis]
        schedule = np.column_stack([references[:, AXES.index(c)]
                                    for c in parameter_map.coordinates])
        controller = AccelerationFeedback.from_bandwidth(masses[axis], s.bandwidth)
        trial = simulate(Chain(masses[axis], (1.0,), (0.0,)), controller, paths[axis], n_samples,
                         period=s.period, friction=s.friction, sensors=s.sensors,
                         rng=np.random.default_rng(streams[d]), parameter_map=parameter_map,
                         map_coordinate=axis, coordinate_schedule=schedule)
        runs[axis] = AxisRun(axis=axis, path=paths[axis], trial=trial, jerk=jerks[axis],
                             masses=masses[axis],
                             move_settle_times=move_settle_times(trial, paths[axis],
                                                                 move_starts, move_ends))
    return RobotRun(name="robot", seed=seed, period=s.period, move_starts=tuple(move_starts),
                    move_ends=tuple(move_ends), axes=runs, waypoints=s.waypoints,
                    dwell=s.dwell)


def move_settle_times(trial: Trial, path: Path, move_starts, move_ends) -> tuple:
    """Per move: when the load stays within 2 mm of that move's target, counted from the
    move's start and looked for until the next move starts (None: not within that time)."""
    out = []
    for i, (start, end) in enumerate(zip(move_starts, move_ends)):
        stop = move_starts[i + 1] if i + 1 < len(move_starts) else math.inf
        window = (trial.time >= start) & (trial.time < stop)
        target = path.at(np.array([end]))[0][0]
        value = settling_time(trial.time[window], trial.positions[window, -1], target,
                              CYCLE_TOLERANCE)
        out.append(value - start if math.isfinite(value) else None)
    return tuple(out)


def run_paper_axis(scenario=None, seed: int = 0) -> RobotRun:
    """The Section V axis alone, once: acceleration feedback with the true masses and the
    eq. (6) jerk of the true masses, over the paper's 900 mm move, on the scenario's
    drive."""
    from .paper import PaperScenario

    s = scenario or PaperScenario()
    jerk = s.true_jerk
    from ..trajectory import plan_move

    move = plan_move(s.distance, s.v_max, s.a_max, jerk)
    path = Path((move,), (0.0,))
    controller = AccelerationFeedback.from_bandwidth(s.chain.masses, s.bandwidth)
    trial = simulate(s.chain, controller, path, s.n_samples, period=s.period,
                     friction=s.friction, sensors=s.sensors, actuator=s.drive,
                     rng=np.random.default_rng(np.random.SeedSequence(seed)))
    run = AxisRun(axis="x", path=path, trial=trial, jerk=jerk, masses=s.chain.masses,
                  move_settle_times=move_settle_times(trial, path, (0.0,), (move.duration,)))
    return RobotRun(name="paper", seed=seed, period=s.period, move_starts=(0.0,),
                    move_ends=(move.duration,), axes={"x": run})
