"""Learning the robot's X axis over its workspace, and scheduling moves it never learned.

The X axis of :class:`RobotScenario` carries the Z column: its load-side modal mass grows
as Z extends, and its belt stiffness falls along X. A :class:`MassMapLearner` over
(x, z) learns from a few training moves, repeated with the jerk re-planned from the map
after every trial (the Jerk Tuning Algorithm across the workspace), every sample tagged
with the (x, z) where it was taken. Then, for test moves at places never learned, the
map schedules the acceleration-feedback masses and the eq. (6) jerk, and these are
compared with each test move's *own learned optimum*: the same pooled learner run on
that move alone for ``own_iterations`` trials, as if it had been learned in place.

The stiffness along X is known to the planner (the paper's premise: it varies less and
is taken as known); only the masses are learned. Pure: no files, no plots.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ..control import AccelerationFeedback
from ..errors import ExperimentError
from ..learning import PooledLearner, jerk_from_masses, run_jerk_tuning
from ..learning.workspace import MassMapLearner, schedule_move
from ..model import Chain
from ..sim import Sensors, simulate
from ..trajectory import Path, plan_synchronized
from .robot import AXES, RobotScenario, move_settle_times


@dataclass(frozen=True)
class WorkspaceStudy:
    """The study's moves and learning settings (SI units).

    Attributes:
        robot: the robot whose X axis is learned (its maps are the truth).
        training: X-axis moves ``(x_start, x_end, z_start, z_end)`` [m] that are learned.
        tests: moves never learned, in the same form.
        rounds: how often the training moves are run (in turn).
        own_iterations: trials of each test move's own learning.
        grid_x, grid_z: the map's nodes [m].
        initial_masses: the first guess everywhere [kg].
        mass_std, curvature_std, measurement_std: the map's prior [kg], its curvature
            prior [kg/m^2] and sqrt(R) [N].
        sensors: the X axis's sensors.
        settle: time simulated after each move [s].
    """

    robot: RobotScenario = field(default_factory=RobotScenario)
    training: tuple[tuple[float, float, float, float], ...] = (
        (0.1, 0.9, 0.1, 0.1), (0.9, 0.1, 0.7, 0.7), (0.1, 0.9, 0.7, 0.1))
    tests: tuple[tuple[float, float, float, float], ...] = (
        (0.2, 0.6, 0.4, 0.4), (0.95, 0.45, 0.25, 0.25), (0.0, 0.5, 0.55, 0.55),
        (0.3, 0.95, 0.8, 0.8))
    rounds: int = 3
    own_iterations: int = 4
    grid_x: tuple[float, ...] = (0.0, 0.5, 1.0)
    grid_z: tuple[float, ...] = (0.0, 0.4, 0.8)
    initial_masses: tuple[float, float] = (100.0, 10.0)
    mass_std: float = 100.0
    curvature_std: float = 150.0
    measurement_std: float = 5.0
    sensors: Sensors = field(default_factory=lambda: Sensors(
        encoder_resolution=1e-6, accelerometer_noise=0.02, force_noise=2.0))
    settle: float = 0.6

    def __post_init__(self) -> None:
        for name in ("training", "tests"):
            moves = getattr(self, name)
            if not moves:
                raise ExperimentError(name, moves, "must hold at least one move")
            for i, move in enumerate(moves):
                if len(move) != 4 or abs(move[1] - move[0]) < 1e-3:
                    raise ExperimentError(f"{name}[{i}]", move,
                                          "must be (x_start, x_end, z_start, z_end) [m] "
                                          "with an X travel of at least 1 mm")
                for value, axis in zip(move, "xxzz"):
                    low, high = self.robot.maps["x"].bounds(axis)
                    if not low <= value <= high:
                        raise ExperimentError(f"{name}[{i}]", move,
                                              f"{axis} must lie in [{low}, {high}] m")
        for name in ("rounds", "own_iterations"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ExperimentError(name, value, "must be an integer >= 1")


def _points(move) -> tuple[np.ndarray, np.ndarray]:
    x0, x1, z0, z1 = move
    return np.array([x0, z0]), np.array([x1, z1])


def true_chain(study: WorkspaceStudy, point) -> Chain:
    return study.robot.maps["x"].chain_at(np.asarray(point, dtype=float))


def run_x_move(study: WorkspaceStudy, move, masses, jerk: float, rng: np.random.Generator):
    """One X-axis trial of ``move`` under AF with ``masses`` and ``jerk``; the Z column
    moves with it (synchronised) when its start and end differ. Returns the trial, the X
    move and the (x, z) workspace position of every sample."""
    robot = study.robot
    (x0, z0), (x1, z1) = _points(move)
    start = np.array([x0, 0.05, z0])
    end = np.array([x1, 0.05, z1])
    z_jerk = jerk_from_masses(robot.maps["z"].chain_at(np.array([z0])).masses,
                              robot.maps["z"].chain_at(np.array([z0])).stiffnesses,
                              robot.a_max)
    moves = plan_synchronized(start, end, np.full(3, robot.v_max), np.full(3, robot.a_max),
                              np.array([jerk, 1.0, z_jerk]))
    x_move = moves[0]
    n_samples = int(math.ceil((x_move.duration + study.settle) / robot.period))
    mid = (np.arange(n_samples) + 0.5) * robot.period
    z = moves[2].at(mid)[0] if moves[2] is not None else np.full(n_samples, z0)
    schedule = np.column_stack((np.zeros(n_samples), z))  # x: the axis's own position
    template = true_chain(study, (x0, z0))
    trial = simulate(template, AccelerationFeedback.from_bandwidth(masses, robot.bandwidth),
                     x_move, n_samples, period=robot.period, friction=robot.friction,
                     sensors=study.sensors, rng=rng, parameter_map=robot.maps["x"],
                     map_coordinate="x", coordinate_schedule=schedule)
    # the tag of each sample: where the axis measured itself (encoder) and the column's z
    sample_z = moves[2].at(trial.time)[0] if moves[2] is not None else np.full(n_samples, z0)
    positions = np.column_stack((np.clip(trial.encoder, *robot.maps["x"].bounds("x")),
                                 sample_z))
    trial = dataclasses.replace(trial, workspace_positions={"z": sample_z})
    return trial, x_move, positions


def _settle(trial, move) -> float | None:
    return move_settle_times(trial, Path((move,), (0.0,)), (0.0,), (move.duration,))[0]


def run_workspace_study(study: WorkspaceStudy = WorkspaceStudy(), seed: int = 0) -> dict:
    """Learn the map from the training moves, then schedule every test move from it and
    compare with the test move's own learned optimum and with the truth."""
    s = study
    robot = s.robot
    seeds = np.random.SeedSequence(seed)
    training_seeds, test_seeds = seeds.spawn(2)
    learner = MassMapLearner(AXES[::2], (np.array(s.grid_x), np.array(s.grid_z)),
                             s.initial_masses, s.mass_std, s.curvature_std, s.measurement_std)
    training_log = []
    streams = iter(training_seeds.spawn(s.rounds * len(s.training)))
    for round_index in range(s.rounds):
        for index, move in enumerate(s.training):
            start, end = _points(move)
            stiffness = true_chain(s, end).stiffnesses
            plan = schedule_move(learner, start, end, stiffness, robot.a_max, robot.bandwidth)
            trial, x_move, positions = run_x_move(s, move, plan.masses, plan.jerk,
                                                  np.random.default_rng(next(streams)))
            learned = learner.update(trial, x_move, positions)
            truth = true_chain(s, 0.5 * (start + end)).masses
            training_log.append({
                "round": round_index, "move": list(move), "jerk": plan.jerk,
                "masses_used": list(plan.masses), "learned_at_centre": learned.tolist(),
                "true_at_centre": list(truth), "settle_time": _settle(trial, x_move)})
    tests = []
    for index, (move, sequence) in enumerate(zip(s.tests, test_seeds.spawn(len(s.tests)))):
        start, end = _points(move)
        truth_end = true_chain(s, end)
        stiffness = truth_end.stiffnesses
        plan = schedule_move(learner, start, end, stiffness, robot.a_max, robot.bandwidth)
        map_seed, own_seed = sequence.spawn(2)
        trial, x_move, _ = run_x_move(s, move, plan.masses, plan.jerk,
                                      np.random.default_rng(map_seed))
        own_streams = iter(own_seed.spawn(s.own_iterations + 1))

        def own_trial(masses, jerk, move=move, streams=own_streams):
            trial, x_move, _ = run_x_move(s, move, masses, jerk,
                                          np.random.default_rng(next(streams)))
            return trial, x_move

        own = PooledLearner(s.initial_masses, s.mass_std, s.measurement_std)
        records = run_jerk_tuning(own_trial, own, s.own_iterations, stiffnesses=stiffness,
                                  a_max=robot.a_max)
        own_masses = records[-1].learned_masses
        own_jerk = jerk_from_masses(own_masses, stiffness, robot.a_max)
        own_run, own_move = own_trial(own_masses, own_jerk)
        true_jerk = jerk_from_masses(truth_end.masses, stiffness, robot.a_max)
        tests.append({
            "move": list(move),
            "map": {"masses": list(plan.end_masses), "std": list(plan.end_masses_std),
                    "jerk": plan.jerk, "jerk_interval": list(plan.jerk_interval),
                    "trusted": plan.trusted, "settle_time": _settle(trial, x_move),
                    "rms_tracking_error": trial.metrics["rms_tracking_error"]},
            "own": {"masses": list(own_masses), "jerk": own_jerk,
                    "settle_time": _settle(own_run, own_move),
                    "rms_tracking_error": own_run.metrics["rms_tracking_error"]},
            "true": {"masses": list(truth_end.masses), "jerk": true_jerk},
            "jerk_error_vs_own": plan.jerk / own_jerk - 1.0,
            "jerk_error_vs_true": plan.jerk / true_jerk - 1.0,
            "mass_error_vs_true": float(np.max(np.abs(np.asarray(plan.end_masses)
                                                      / truth_end.masses - 1.0))),
        })
    grid_points = np.array([(x, z) for x in np.linspace(0, 1, 11)
                            for z in np.linspace(0, 0.8, 9)])
    estimate = learner.masses_at(grid_points)
    truth = np.array([true_chain(s, p).masses for p in grid_points])
    return {"schema_version": 1, "seed": seed, "training": training_log, "tests": tests,
            "map": {"points": grid_points.tolist(), "mean": estimate.mean.tolist(),
                    "std": estimate.std.tolist(), "true": truth.tolist(),
                    "grid": [list(s.grid_x), list(s.grid_z)],
                    "node_masses": learner.node_masses.tolist()},
            "friction": {name: learner.parameters[name] for name in ("viscous", "coulomb",
                                                                       "offset")},
            "events": list(getattr(learner, "events", []))}
