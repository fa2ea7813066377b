"""One learning run of the Section V axis as a point of a study: the Jerk Tuning
Algorithm with a chosen learner, under the scenario's noise and friction, with the
planner's stiffness and the first guess of the masses possibly wrong; then one trial
with what was learned, measured.

This is what a sweep (``cmmsd sweep``) runs at every point. Pure: no files.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..analysis import CYCLE_TOLERANCE, RISE_TOLERANCE, settling_time
from ..control import AccelerationFeedback
from ..errors import ExperimentError
from ..learning import (ModalMassEstimator, PooledLearner, StabilityGuard, jerk_from_masses,
                        run_jerk_tuning)
from ..model import Actuator, MotorFriction
from ..sim import simulate
from ..trajectory import plan_move
from .paper import PaperScenario

LEARNERS = ("paper", "pooled")

METRICS = ("mass_error", "learned_jerk", "true_jerk", "jerk_error", "iterations_to_2pct",
           "rise_time", "cycle_time", "residual_vibration", "rms_tracking_error",
           "refused_updates", "learned_m1", "learned_m2")


class PointTimeout(ExperimentError):
    """A point that ran longer than its time allowance."""


@dataclass(frozen=True)
class LearningRun:
    """A learning run of the Section V axis (SI units).

    Attributes:
        axis: the axis, its noise, friction, move, drive and Kalman settings. By default
            the robustness study's as published: the ideal drive and a prior spread of
            100 kg on every mass (``cmmsd reproduce`` runs a realistic drive and a load
            prior of 30 kg; see :class:`PaperScenario`).
        learner: "paper" (the per-sample filter of eqs. 3-4, no stability check) or
            "pooled" (the project's default: pooled with friction terms, stability-checked).
        iterations: learning trials.
        stiffness_error: the planner's and the check's stiffness is the true one times
            (1 + stiffness_error).
        initial_mass_error: when set, the first guess of every mass is the true one times
            (1 + initial_mass_error); otherwise ``axis.initial_masses``.
        friction_scale: the axis's friction (Coulomb, viscous and break-away together)
            times this factor, >= 0.
    """

    axis: PaperScenario = field(default_factory=lambda: PaperScenario(
        prior_std=(100.0, 100.0), drive=Actuator()))
    learner: str = "pooled"
    iterations: int = 4
    stiffness_error: float = 0.0
    initial_mass_error: float | None = None
    friction_scale: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.friction_scale) and self.friction_scale >= 0.0):
            raise ExperimentError("friction_scale", self.friction_scale, "must be >= 0")
        if self.learner not in LEARNERS:
            raise ExperimentError("learner", self.learner, f"must be one of {LEARNERS}")
        if isinstance(self.iterations, bool) or not isinstance(self.iterations, int) \
                or self.iterations < 1:
            raise ExperimentError("iterations", self.iterations, "must be an integer >= 1")
        if not (math.isfinite(self.stiffness_error) and self.stiffness_error > -1.0):
            raise ExperimentError("stiffness_error", self.stiffness_error, "must be > -1")
        if self.initial_mass_error is not None and not (
                math.isfinite(self.initial_mass_error) and self.initial_mass_error > -1.0):
            raise ExperimentError("initial_mass_error", self.initial_mass_error, "must be > -1")

    @property
    def initial_masses(self) -> tuple[float, ...]:
        if self.initial_mass_error is None:
            return self.axis.initial_masses
        return tuple(m * (1.0 + self.initial_mass_error) for m in self.axis.chain.masses)

    @property
    def friction(self) -> MotorFriction:
        f = self.axis.friction
        k = self.friction_scale
        return MotorFriction(coulomb=f.coulomb * k, viscous=f.viscous * k, static=f.static * k)

    @property
    def believed_stiffnesses(self) -> tuple[float, ...]:
        return tuple(k * (1.0 + self.stiffness_error) for k in self.axis.chain.stiffnesses)


def run_learning_point(run: LearningRun, seed: np.random.SeedSequence,
                       timeout: float = math.inf) -> dict[str, float]:
    """Learn for ``run.iterations`` trials, then run one trial with the learned masses and
    jerk and measure it. Raises :class:`PointTimeout` (checked between trials) after
    ``timeout`` seconds."""
    s = run.axis
    start = time.perf_counter()
    streams = iter(seed.spawn(run.iterations + 1))
    stiffnesses = run.believed_stiffnesses
    initial = run.initial_masses
    friction = run.friction

    def trial(masses, jerk):
        if time.perf_counter() - start > timeout:
            raise PointTimeout("timeout", timeout, "seconds allowed to the point were used up")
        move = plan_move(s.distance, s.v_max, s.a_max, jerk)
        controller = AccelerationFeedback.from_bandwidth(masses, s.bandwidth)
        return simulate(s.chain, controller, move, s.n_samples, period=s.period,
                        friction=friction, sensors=s.sensors, actuator=s.drive,
                        rng=np.random.default_rng(next(streams))), move

    if run.learner == "paper":
        learner = ModalMassEstimator(initial, s.prior_std, s.measurement_std, s.drift_std,
                                     s.n_samples)
        guard = None
    else:
        learner = PooledLearner(initial, max(s.prior_std), s.measurement_std)
        guard = StabilityGuard(stiffnesses, s.chain.dampings, s.bandwidth, s.period,
                               actuator=s.drive)
    records = run_jerk_tuning(trial, learner, run.iterations, stiffnesses=stiffnesses,
                              a_max=s.a_max, guard=guard)
    true = np.asarray(s.chain.masses)
    errors = [float(np.max(np.abs(np.asarray(r.learned_masses) / true - 1.0))) for r in records]
    reached = next((k + 1 for k, e in enumerate(errors) if e <= 0.02), None)
    applied = records[-1].masses if records[-1].refused else records[-1].learned_masses
    jerk = jerk_from_masses(applied, stiffnesses, s.a_max)
    final, move = trial(applied, jerk)
    target = move.target
    after = final.time >= move.duration
    true_jerk = s.true_jerk
    out = {
        "mass_error": float(np.max(np.abs(np.asarray(applied) / true - 1.0))),
        "learned_jerk": jerk, "true_jerk": true_jerk, "jerk_error": jerk / true_jerk - 1.0,
        "iterations_to_2pct": math.nan if reached is None else float(reached),
        "rise_time": settling_time(final.time, final.positions[:, 0], target, RISE_TOLERANCE),
        "cycle_time": settling_time(final.time, final.positions[:, -1], target, CYCLE_TOLERANCE),
        "residual_vibration": float(np.max(np.abs(final.positions[after, -1] - target))),
        "rms_tracking_error": float(final.metrics["rms_tracking_error"]),
        "refused_updates": float(sum(r.refused is not None for r in records)),
    }
    for i, m in enumerate(applied):
        out[f"learned_m{i + 1}"] = float(m)
    return out
