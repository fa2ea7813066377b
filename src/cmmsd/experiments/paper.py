"""The paper's Section V experiment, simulated.

The X axis of the 3-axis pick-and-place robot as a two-mass chain with the paper's
stiffness K = 0.95e5 N/m. The true masses are chosen so that eq. (6) gives the paper's
learned jerk of 34 m/s^3 (reduced mass m1 m2 / (m1 + m2) = 33.3 kg: 200 kg and 40 kg);
the initial guess (100, 10) kg gives its initial 65 m/s^3. The damping (80 N s/m, about
2 % of critical), the friction and the sensor noise are this project's choices, stated
in :class:`PaperScenario`, not the paper's (it gives none).

Pure: no files, no plots. ``run_reproduction`` returns a :class:`Reproduction` whose
``summary()`` is the content of ``results.json``.
"""

from __future__ import annotations

import math
import warnings
from typing import TYPE_CHECKING
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from ..analysis import CYCLE_TOLERANCE, RISE_TOLERANCE, overshoot, settling_time
from ..control import AccelerationFeedback, CascadeController, closed_loop_matrix, loop_figures
from ..control.baselines import (BASELINE_DESCRIPTIONS, BASELINES, MarginRule, baseline,
                                 tune_for_margins)
from ..control.loop_study import controller_gains
from ..control.loops import spectral_radius
from ..errors import ControlError, ExperimentError
from ..learning import (IterationRecord, ModalMassEstimator, StabilityGuard, jerk_from_masses,
                        run_jerk_tuning)
from ..model import Actuator, Chain, MotorFriction
from ..sim import Sensors, Trial, simulate
from ..trajectory import Move, plan_move
from ..validation import positive

if TYPE_CHECKING:
    from .planners import PlannerComparison

SCHEMA_VERSION = 2
FINE_TOLERANCE = 0.2e-3  # [m]: the load band that separates servos (the 2 mm band does not)


@dataclass(frozen=True)
class PaperScenario:
    """Everything the reproduction runs with (SI units).

    Attributes:
        chain: the true axis (masses [kg], stiffness [N/m], damping [N s/m]).
        friction: friction on the motor mass.
        sensors: encoder resolution and noise levels.
        distance, v_max, a_max: the move: 900 mm, 120 m/min, 4 m/s^2.
        initial_masses: the controller's first guess [kg].
        bandwidth: natural frequency of ``m1 s^2 + k1 s + k2`` [rad/s], critically damped.
        position_gain: the cascade's k_p [1/s] (the paper's 14).
        prior_std, measurement_std, drift_std: the Kalman filter's sqrt(P0) per mass [kg],
            sqrt(R) [N] and sqrt(Omega) per mass [kg]. The load's prior spread is 3x its
            first guess, so that the first update approaches the load mass from below
            (Theorem 1: underestimated masses keep AF stable). With 100 kg it overshoots
            to 1.8x (73 kg) and that trial's sampled loop on the drive is unstable
            (spectral radius 1.0010); every trial's radius is recorded.
        n_iterations: learning trials per learning run.
        tuned_iteration: the trial reported as "tuned" (the paper's "after 3 iterations").
        trial_duration: length of every trial [s] (the move and its settling).
        period: sampling period [s].
        baseline_slowdowns: factors on the symmetric-optimum cascade's small time
            constant T_sigma for the baseline-sensitivity study.
        drive: the drive every controller runs on (``Actuator.realistic()``: one sample
            of computation delay, a 1.5 kHz current loop, a 2.5 kN force limit;
            ``Actuator()`` is the ideal drive of eq. (1)).
        margin_rule: how the baselines' velocity PI is tuned on that drive.
        fixed_gain_mass: the m1 [kg] with which the "fixed gains" variant of AF places
            its PD gains once (the true motor mass: the gains tuned AF ends with); the
            default AF places them from each estimate of m1.
        stability_guard: apply learned masses only when the sampled loop they make is
            stable (``StabilityGuard`` on the drive) on every plant within 3 standard
            deviations of them and on the masses last applied. Off by default: it cannot
            see an overestimate the filter is sure of (the 1.8x first update above
            passes it), and with the per-sample filter's spread after bang-bang trials
            its box holds loads of half the estimate, so it refuses every servo update
            (measured: the servo learning then never leaves the first guess). The prior
            above is what keeps the default run stable; the radii show it.
        second_mode_chain: a three-mass variant of the axis on which the same rules
            are run: its second mode (37 Hz) lies near the cascade's velocity crossover
            (31 Hz on the two-mass axis), where it binds the margin rule (K_v 25.0k
            against 37.5k with that mode made rigid); an earlier variant's 54 Hz mode,
            on a 20 kg middle mass, bound nothing (K_v +3.5 %).
    """

    chain: Chain = field(default_factory=lambda: Chain((200.0, 40.0), (0.95e5,), (80.0,)))
    friction: MotorFriction = field(default_factory=lambda: MotorFriction(
        coulomb=10.0, viscous=5.0, static=12.0))
    sensors: Sensors = field(default_factory=lambda: Sensors(
        encoder_resolution=1e-6, accelerometer_noise=0.02, force_noise=2.0))
    distance: float = 0.9
    v_max: float = 2.0
    a_max: float = 4.0
    initial_masses: tuple[float, ...] = (100.0, 10.0)
    bandwidth: float = 2.0 * math.pi * 10.0
    position_gain: float = 14.0
    prior_std: tuple[float, ...] = (100.0, 30.0)
    measurement_std: float = 5.0
    drift_std: float = 0.1
    n_iterations: int = 6
    tuned_iteration: int = 3
    trial_duration: float = 2.5
    period: float = 1e-3
    baseline_slowdowns: tuple[float, ...] = (1.0, 2.0, 4.0, 8.0, 16.0)
    drive: Actuator = field(default_factory=Actuator.realistic)
    margin_rule: MarginRule = field(default_factory=MarginRule)
    fixed_gain_mass: float = 200.0
    stability_guard: bool = False
    second_mode_chain: Chain = field(default_factory=lambda: Chain(
        (150.0, 50.0, 40.0), (2.0e6, 0.95e5), (400.0, 80.0)))

    def __post_init__(self) -> None:
        if not isinstance(self.drive, Actuator):
            raise ExperimentError("drive", self.drive, "must be a cmmsd.model.Actuator")
        positive("fixed_gain_mass", self.fixed_gain_mass, ExperimentError)
        if self.second_mode_chain.n_masses != 3:
            raise ExperimentError("second_mode_chain", self.second_mode_chain.masses,
                                  "must be a chain of three masses")
        if len(self.initial_masses) != self.chain.n_masses:
            raise ExperimentError("initial_masses", self.initial_masses,
                                  f"must have {self.chain.n_masses} entries, one per mass")
        if not isinstance(self.n_iterations, int) or self.n_iterations < 2:
            raise ExperimentError("n_iterations", self.n_iterations, "must be an integer >= 2")
        if not isinstance(self.tuned_iteration, int) or not (
                0 < self.tuned_iteration < self.n_iterations):
            raise ExperimentError("tuned_iteration", self.tuned_iteration,
                                  f"must be an integer in 1 .. n_iterations-1 = "
                                  f"{self.n_iterations - 1}")
        longest = plan_move(self.distance, self.v_max, self.a_max,
                            jerk_from_masses(self.initial_masses, self.chain.stiffnesses,
                                             self.a_max) / 4.0).duration
        if self.trial_duration <= longest:
            raise ExperimentError("trial_duration", self.trial_duration,
                                  f"must exceed the longest move it may run ({longest:.3f} s)")

    @property
    def n_samples(self) -> int:
        return int(round(self.trial_duration / self.period))

    @property
    def true_jerk(self) -> float:
        """Eq. (6) with the true masses [m/s^3]."""
        return jerk_from_masses(self.chain.masses, self.chain.stiffnesses, self.a_max)


@dataclass(frozen=True)
class Run:
    """One trial with its move and its measured figures of merit.

    ``settling`` holds, per band (``load_2mm``, ``load_0p2mm``, ``motor_0p2mm``), the
    time [s] from which the mass stays within it, from the move's start
    (``from_start``) and after the move's end (``after_move_end``); inf: never."""

    label: str
    trial: Trial
    move: Move
    rise_time: float
    cycle_time: float
    motor_overshoot: float
    load_overshoot: float
    settling: dict = field(default_factory=dict, compare=False)


@dataclass(frozen=True)
class ControllerFigures:
    """A controller of the comparison with its loops measured on the drive."""

    name: str
    description: str
    controller: AccelerationFeedback | CascadeController
    loops: dict  # loop name -> LoopMargins

    def summary(self) -> dict:
        """One rule for every controller (issue 25, item 4): the margins are the least
        over every loop the controller has, the loop at the force command included (AF
        was once shown by its PD loop alone, 61.4 deg, where at the force command it has
        31.5 deg); the delay margin is the least over the same loops."""
        primary = self.loops["pd" if "pd" in self.loops else "velocity"]
        whole = self.loops["force"]
        margins_of = list(self.loops.values())
        least_phase = min(margins_of, key=lambda m: m.phase_margin_deg)
        return {
            "crossover_hz": _json_float(primary.crossover_hz),
            "phase_margin_deg": _json_float(least_phase.phase_margin_deg),
            "phase_margin_loop": next(k for k, m in self.loops.items() if m is least_phase),
            "phase_margin_hz": _json_float(least_phase.phase_margin_hz),
            "gain_margin_db": _json_float(min(m.gain_margin_db for m in margins_of)),
            "delay_margin_s": _json_float(min(m.delay_margin_s for m in margins_of)),
            "modulus_margin": whole.modulus_margin,
            "spectral_radius": whole.spectral_radius,
            # the tuned gains a referee needs to rebuild the loop (issue 25, item 10), SI
            "gains": controller_gains(self.controller),
            "loops": {k: m.summary() for k, m in self.loops.items()},
        }


@dataclass(frozen=True, eq=False)
class SecondModeCheck:
    """The three-mass variant: the same rules on a plant with a second mode."""

    chain: Chain
    modes_hz: tuple[float, ...]
    controllers: dict  # name -> ControllerFigures
    bang_bang: dict  # name -> Run
    jerk: dict  # name -> Run (eq. (6) of the first mode; AF with its learned masses)
    learning: tuple[IterationRecord, ...]
    trial_spectral_radius: tuple[float, ...]
    rigid: ControllerFigures | None = None  # the baselines' tuning with the mode made rigid

    def summary(self) -> dict:
        return {
            "masses": list(self.chain.masses), "stiffnesses": list(self.chain.stiffnesses),
            "dampings": list(self.chain.dampings), "modes_hz": list(self.modes_hz),
            "rigid_second_mode": None if self.rigid is None else {
                "masses": [self.chain.masses[0] + self.chain.masses[1],
                           *self.chain.masses[2:]],
                **self.rigid.summary()},
            "controllers": {k: c.summary() for k, c in self.controllers.items()},
            "bang_bang": {k: _run_summary(r) for k, r in self.bang_bang.items()},
            "jerk": {k: _run_summary(r) for k, r in self.jerk.items()},
            # what each iteration ran with (its figures) and what it learned (the next's)
            "iteration_masses": [list(r.masses) for r in self.learning],
            "learned_masses": [list(r.learned_masses) for r in self.learning],
            "trial_spectral_radius": list(self.trial_spectral_radius),
        }


@dataclass(frozen=True, eq=False)
class Reproduction:
    scenario: PaperScenario
    seed: int
    cascade_bang_bang: Run  # the pi-vff baseline, kept under its old name
    cascade_jerk: Run
    servo_learning: tuple[IterationRecord, ...]
    combined_learning: tuple[IterationRecord, ...]
    af_initial: Run  # servo learning, iteration 0 (bang-bang)
    af_tuned_servo: Run  # servo learning, tuned iteration (bang-bang)
    af_initial_jerk: Run  # combined learning, iteration 0 (jerk 65)
    af_tuned: Run  # combined learning, tuned iteration
    baseline_sensitivity: tuple[tuple[float, float, Run, object], ...]
    # (T_sigma, design crossover, run, LoopMargins of its velocity loop)
    baselines: dict = field(default_factory=dict)  # name -> (ControllerFigures, bang, jerk)
    af_figures: ControllerFigures | None = None
    af_fixed_initial: Run | None = None  # fixed PD gains, initial masses, bang-bang
    af_fixed_figures: ControllerFigures | None = None
    trial_spectral_radius: dict = field(default_factory=dict)  # learning run -> radii
    refusals: dict = field(default_factory=dict)  # learning run -> refusals
    second_mode: SecondModeCheck | None = None
    underestimate: dict | None = None  # underestimate_check
    # the load's prior spread varied (issue 25, items 4 and 7): (learner, spread [kg], the
    # combined learning's records, each trial's spectral radius)
    prior_study: tuple = ()
    # the baselines' tuning choices varied one at a time, K_v retuned by the same rule
    # (issue 25, items 1, 3 and 5): (choice, value, MarginRule, period, K_v, {baseline:
    # (bang-bang Run, eq. (6) Run)})
    tuning_study: tuple = ()
    # every mass of AF, and pi-vff-aff's feed-forward mass, 15 % under the truth (issue
    # 25, item 8): label -> Run
    misestimate: dict = field(default_factory=dict)
    jerk_sweep: tuple = ()  # (factor of eq. (6)'s jerk or None: bang-bang, jerk, runs)
    planners: "PlannerComparison | None" = None
    shaper_learning: tuple[IterationRecord, ...] = ()
    estimator_study: tuple[dict, ...] = ()
    direct_learning: dict | None = None

    def summary(self) -> dict:
        """The content of ``results.json`` (schema in docs/results.md)."""
        s = self.scenario
        true = np.asarray(s.chain.masses)

        def iterations(records: tuple[IterationRecord, ...]) -> list[dict]:
            return [{"masses": list(r.masses), "jerk": _json_float(r.jerk),
                     "learned_masses": list(r.learned_masses), "refused": r.refused}
                    for r in records]

        def converged_at(records: tuple[IterationRecord, ...], tolerance: float) -> int | None:
            for r in records:
                if np.all(np.abs(np.asarray(r.masses) - true) <= tolerance * true):
                    return r.iteration
            return None

        tuned = self.combined_learning[s.tuned_iteration]
        rise = {"conventional": self.cascade_bang_bang.rise_time,
                "af_initial": self.af_initial.rise_time,
                "af_tuned": self.af_tuned_servo.rise_time}
        runs4 = {"cascade_bang_bang": self.cascade_bang_bang, "cascade_jerk": self.cascade_jerk,
                 "af_initial": self.af_initial_jerk, "af_tuned": self.af_tuned}
        all_runs = [self.cascade_bang_bang, self.cascade_jerk, self.af_initial,
                    self.af_tuned_servo, self.af_initial_jerk, self.af_tuned]
        if self.af_fixed_initial is not None:
            all_runs.append(self.af_fixed_initial)
        for _, bang, jerk in self.baselines.values():
            all_runs += [bang, jerk]
        baselines = {}
        for name, (figures, bang, jerk) in self.baselines.items():
            row = figures.summary()
            row.update({
                "description": figures.description,
                "rise_time": _json_float(bang.rise_time),
                "cycle_time_2mm": _json_float(jerk.settling["load_2mm"]["from_start"]),
                "cycle_time_0p2mm": _json_float(jerk.settling["load_0p2mm"]["from_start"]),
                # the same baseline on the bang-bang move: Fig. 7's comparison
                "bang_bang_cycle_time_2mm": _json_float(
                    bang.settling["load_2mm"]["from_start"]),
                "settle_after_move_end": {k: _json_float(v["after_move_end"])
                                          for k, v in jerk.settling.items()},
                "overshoot_mm": 1e3 * bang.motor_overshoot,
                "jerk_move_overshoot_mm": 1e3 * jerk.motor_overshoot,
                "rise_time_gain_pct": _gain(bang.rise_time, self.af_tuned_servo.rise_time),
                "cycle_time_gain_pct": _gain(jerk.cycle_time, self.af_tuned.cycle_time),
                "cycle_time_0p2mm_gain_pct": _gain(
                    jerk.settling["load_0p2mm"]["from_start"],
                    self.af_tuned.settling["load_0p2mm"]["from_start"]),
                "af_initial_rise_time_gain_pct": _gain(bang.rise_time, self.af_initial.rise_time),
                "af_fixed_initial_rise_time_gain_pct": None if self.af_fixed_initial is None
                else _gain(bang.rise_time, self.af_fixed_initial.rise_time),
            })
            baselines[name] = row
        radii = [r for run in self.trial_spectral_radius.values() for r in run]
        return {
            "schema_version": SCHEMA_VERSION,
            "seed": self.seed,
            "true_masses": list(s.chain.masses),
            "initial_masses": list(s.initial_masses),
            "stiffness": s.chain.stiffnesses[0],
            "true_jerk": s.true_jerk,
            "initial_jerk": _json_float(self.combined_learning[0].jerk),
            "final_jerk": _json_float(self.combined_learning[-1].jerk),
            "tuned_iteration": s.tuned_iteration,
            "tuned_jerk": _json_float(tuned.jerk),
            "tuned_masses": list(tuned.masses),
            "iterations": iterations(self.combined_learning),
            "servo_iterations": iterations(self.servo_learning),
            "converged_iteration_5pct": converged_at(self.combined_learning, 0.05),
            "converged_iteration_2pct": converged_at(self.combined_learning, 0.02),
            "servo_converged_iteration_5pct": converged_at(self.servo_learning, 0.05),
            "rise_time": {k: _json_float(v) for k, v in rise.items()},
            "cycle_time": {k: _json_float(r.cycle_time) for k, r in runs4.items()},
            "overshoot_mm": {k: 1e3 * r.motor_overshoot for k, r in runs4.items()},
            "load_overshoot_mm": {k: 1e3 * r.load_overshoot for k, r in runs4.items()},
            "af_initial_bang_bang_overshoot_mm": 1e3 * self.af_initial.motor_overshoot,
            "af_tuned_bang_bang_overshoot_mm": 1e3 * self.af_tuned_servo.motor_overshoot,
            "move_duration": {k: r.move.duration for k, r in runs4.items()},
            "runs": {r.label: _run_summary(r) for r in all_runs},
            "baseline_sensitivity": [
                {"small_time_constant": t_sigma,
                 "velocity_crossover_hz": crossover / (2 * math.pi),
                 "measured_velocity_crossover_hz": _json_float(loops.crossover_hz),
                 "phase_margin_deg": _json_float(loops.phase_margin_deg),
                 "gain_margin_db": _json_float(loops.gain_margin_db),
                 "stable": loops.stable,
                 "rise_time": _json_float(run.rise_time),
                 "motor_overshoot_mm": 1e3 * run.motor_overshoot,
                 "af_rise_time_gain_pct": _gain(run.rise_time, self.af_tuned_servo.rise_time)}
                for t_sigma, crossover, run, loops in self.baseline_sensitivity],
            "rise_time_gain_pct": _gain(rise["conventional"], rise["af_tuned"]),
            "cycle_time_gain_pct": _gain(self.cascade_jerk.cycle_time, self.af_tuned.cycle_time),
            "baselines": baselines,
            "af": None if self.af_figures is None else self.af_figures.summary(),
            "af_fixed_gains": None if self.af_fixed_figures is None else dict(
                self.af_fixed_figures.summary(), gain_mass=s.fixed_gain_mass),
            "drive": _drive_summary(s.drive),
            "margin_rule": {"phase_margin_deg": s.margin_rule.phase_margin_deg,
                            "gain_margin_db": s.margin_rule.gain_margin_db,
                            "position_gain": s.margin_rule.position_gain,
                            "integral_ratio": s.margin_rule.integral_ratio,
                            "velocity_filter": s.margin_rule.velocity_filter,
                            "description": s.margin_rule.describe()},
            "trial_spectral_radius": list(self.trial_spectral_radius.get("combined", [])),
            "trial_spectral_radius_by_run": {k: list(v)
                                             for k, v in self.trial_spectral_radius.items()},
            "max_trial_spectral_radius": max(radii) if radii else None,
            "unstable_trials": [{"learning": k, "iteration": i, "spectral_radius": r}
                                for k, v in self.trial_spectral_radius.items()
                                for i, r in enumerate(v) if r >= 1.0],
            "refusals": {k: list(v) for k, v in self.refusals.items()},
            "underestimated_masses_stability": self.underestimate,
            "jerk_sweep": [
                {"factor_of_eq6": factor, "jerk_m_s3": None if math.isinf(jerk) else jerk,
                 **{name: {"load_2mm_s": run.settling["load_2mm"]["from_start"],
                           "load_0p2mm_s": run.settling["load_0p2mm"]["from_start"]}
                    for name, run in runs.items()}}
                for factor, jerk, runs in self.jerk_sweep],
            "tuning_sensitivity": [
                {"varied": choice, "value": value,
                 "position_gain_per_s": rule.position_gain,
                 "integral_ratio": rule.integral_ratio,
                 "velocity_filter_s": rule.velocity_filter,
                 "period_s": period,
                 "velocity_gain_n_s_per_m": k_v,
                 # AF at the same loop rate where the variant changes it (else AF's
                 # default runs): one rule for every contender (issue 25, item 3)
                 "af_period_s": period if "af" in runs else self.scenario.period,
                 "baselines": {
                     name: {"rise_time_gain_pct": _gain(bang.rise_time,
                                                        runs.get("af", (self.af_tuned_servo,))[0]
                                                        .rise_time),
                            "cycle_time_gain_pct": _gain(jerk.cycle_time,
                                                         (runs["af"][1] if "af" in runs
                                                          else self.af_tuned).cycle_time),
                            "cycle_time_0p2mm_gain_pct": _gain(
                                jerk.settling["load_0p2mm"]["from_start"],
                                (runs["af"][1] if "af" in runs else self.af_tuned)
                                .settling["load_0p2mm"]["from_start"])}
                     for name, (bang, jerk) in runs.items() if name != "af"}}
                for choice, value, rule, period, k_v, runs in self.tuning_study],
            "misestimated_masses": None if not self.misestimate else {
                "factor": MISESTIMATE,
                "motor_overshoot_mm": {k: 1e3 * r.motor_overshoot
                                       for k, r in self.misestimate.items()},
                "jerk": {k: _json_float(r.move.j_max) for k, r in self.misestimate.items()}},
            "prior_sensitivity": [
                {"learner": learner, "load_prior_std_kg": spread,
                 "converged_iteration_5pct": converged_at(records, 0.05),
                 "final_masses": list(records[-1].masses),
                 "masses_at_tuned_iteration": list(records[min(s.tuned_iteration,
                                                               len(records) - 1)].masses),
                 "max_trial_spectral_radius": max(radii),
                 "unstable_trials": sum(r >= 1.0 for r in radii)}
                for learner, spread, records, radii in self.prior_study],
            "second_mode": None if self.second_mode is None else self.second_mode.summary(),
            "planners": None if self.planners is None else self.planners.summary(),
            "estimator_study": list(self.estimator_study),
            "direct_learning": self.direct_learning,
            "shaper_iterations": [
                {"masses": list(r.masses), "shaper": r.plan.name,
                 "shaper_duration": r.plan.duration,
                 "learned_masses": list(r.learned_masses),
                 "cycle_time": _json_float(measure("shaper", r.trial, r.move).cycle_time)}
                for r in self.shaper_learning],
            "settings": {
                "period": s.period, "trial_duration": s.trial_duration,
                "distance": s.distance, "v_max": s.v_max, "a_max": s.a_max,
                "damping": s.chain.dampings[0], "bandwidth": s.bandwidth,
                "position_gain": s.position_gain,
                "friction": {"coulomb": s.friction.coulomb, "viscous": s.friction.viscous,
                             "static": s.friction.static},
                "sensors": {"encoder_resolution": s.sensors.encoder_resolution,
                            "accelerometer_noise": s.sensors.accelerometer_noise,
                            "force_noise": s.sensors.force_noise},
                "estimator": {"prior_std": list(s.prior_std),
                              "measurement_std": s.measurement_std, "drift_std": s.drift_std},
                "stability_guard": s.stability_guard,
                "rise_tolerance": RISE_TOLERANCE, "cycle_tolerance": CYCLE_TOLERANCE,
                "fine_tolerance": FINE_TOLERANCE,
            },
        }


def _drive_summary(drive: Actuator) -> dict:
    lag = drive.current_loop_time_constant
    return {"ideal": drive.is_ideal,
            "force_limit": _json_float(drive.force_limit),
            "current_loop_time_constant": lag,
            "current_loop_bandwidth_hz": None if lag == 0 else 1.0 / (2 * math.pi * lag),
            "computation_delay": drive.computation_delay}


def _run_summary(r: Run) -> dict:
    return {"move_duration": r.move.duration,
            "jerk": _json_float(r.move.j_max),
            "rise_time": _json_float(r.rise_time),
            "cycle_time": _json_float(r.cycle_time),
            "motor_overshoot_mm": 1e3 * r.motor_overshoot,
            "load_overshoot_mm": 1e3 * r.load_overshoot,
            "settling": {band: {k: _json_float(v) for k, v in times.items()}
                         for band, times in r.settling.items()}}


def _json_float(x: float) -> float | None:
    """inf (never settled, or bang-bang jerk) is written as null in JSON."""
    return None if not math.isfinite(x) else float(x)


def _gain(baseline: float, new: float) -> float | None:
    if not (math.isfinite(baseline) and math.isfinite(new)) or baseline == 0.0:
        return None
    return 100.0 * (baseline - new) / baseline


def _run_shaped(s: PaperScenario, masses, reference, streams) -> tuple[Trial, object]:
    controller = AccelerationFeedback.from_bandwidth(masses, s.bandwidth)
    return simulate(s.chain, controller, reference, s.n_samples, period=s.period,
                    friction=s.friction, sensors=s.sensors, actuator=s.drive,
                    rng=np.random.default_rng(next(streams))), reference


SETTLING_BANDS = (("load_2mm", -1, CYCLE_TOLERANCE), ("load_0p2mm", -1, FINE_TOLERANCE),
                  ("motor_0p2mm", 0, RISE_TOLERANCE))


def measure(label: str, trial: Trial, move: Move) -> Run:
    t = trial.time
    motor, load = trial.positions[:, 0], trial.positions[:, -1]
    settling = {}
    for band, mass, tolerance in SETTLING_BANDS:
        from_start = settling_time(t, trial.positions[:, mass], move.target, tolerance)
        settling[band] = {"from_start": from_start,
                          "after_move_end": from_start - move.duration}
    return Run(label=label, trial=trial, move=move,
               rise_time=settling_time(t, motor, move.target, RISE_TOLERANCE),
               cycle_time=settling_time(t, load, move.target, CYCLE_TOLERANCE),
               motor_overshoot=overshoot(motor, move.start, move.target),
               load_overshoot=overshoot(load, move.start, move.target),
               settling=settling)


def _guard(s: PaperScenario, chain: Chain) -> StabilityGuard | None:
    if not s.stability_guard:
        return None
    return StabilityGuard(stiffnesses=chain.stiffnesses, dampings=chain.dampings,
                          bandwidth=s.bandwidth, period=s.period, actuator=s.drive)


def trial_radius(s: PaperScenario, chain: Chain, masses) -> float:
    """Spectral radius of the sampled loop that a learning trial ran: AF with these
    masses on the true plant and the drive (viscous friction included, dry friction
    and noise not)."""
    controller = AccelerationFeedback.from_bandwidth(masses, s.bandwidth)
    return spectral_radius(closed_loop_matrix(chain, controller, s.period, s.drive,
                                              s.friction.viscous))


MISESTIMATE = 0.85  # every estimated mass this fraction of the truth (issue 25, item 8)
# the baselines' tuning choices, one varied at a time (the scenario's rule first, run
# again with new noise): the position gain k_p [1/s], the velocity filter [s], the PI's
# integral ratio (T_i = ratio m / K_v)
TUNING_VARIANTS = (("default", 0.0), ("position_gain", 20.0), ("position_gain", 25.0),
                   ("position_gain", 30.0), ("velocity_filter", 0.0),
                   ("velocity_filter", 2e-3), ("integral_ratio", 8.0),
                   # drives close the speed loop at 62.5-250 us (issue 25, item 3)
                   ("period", 250e-6), ("period", 125e-6), ("fast drive", 125e-6))
JERK_SWEEP = (0.5, 0.75, 1.0, 1.5, 2.0, None)  # x eq. (6)'s jerk of the true masses; None: bang-bang
PRIOR_SPREADS = (30.0, 50.0, 70.0, 100.0, 150.0)  # the load's sqrt(P0) [kg]: the default first
# the learners of the prior study (issue 25, item 4): the paper's filter, and the pooled
# learner (with friction terms, the one cmmsd learn uses) with the same prior
PRIOR_LEARNERS = ("paper filter", "pooled, with friction terms")
UNDERESTIMATE_GRID = (20, 25)  # points of m1_hat / m1 and m2_hat / m2 over [0.1, 1]


def underestimate_check(s: PaperScenario, chain: Chain) -> dict:
    """Section V's "under-estimated masses keep AF stable", tested (issue 25, item 8):
    AF placed with every estimate of a grid of m_hat = ratio x m (each ratio in
    [0.1, 1]) on the true plant and the drive; the largest spectral radius and where."""
    worst, at = -1.0, None
    low, high = 0.1, 1.0
    m1_ratios = np.linspace(low, high, UNDERESTIMATE_GRID[0])
    m2_ratios = np.linspace(low, high, UNDERESTIMATE_GRID[1])
    radii = np.empty((m1_ratios.size, m2_ratios.size))
    for i, a in enumerate(m1_ratios):
        for j, b in enumerate(m2_ratios):
            ratios = (float(a), float(b)) + (float(b),) * (chain.n_masses - 2)
            radius = trial_radius(s, chain, tuple(r * m for r, m in zip(ratios,
                                                                        chain.masses)))
            radii[i, j] = radius
            if radius > worst:
                worst, at = radius, ratios
    return {"ratio_range": [low, high], "grid": list(UNDERESTIMATE_GRID),
            "points": UNDERESTIMATE_GRID[0] * UNDERESTIMATE_GRID[1],
            "largest_spectral_radius": worst, "at_ratios": list(at), "stable": worst < 1.0,
            # the whole grid (rows: m1_hat / m1, columns: m2_hat / m2), for the figure
            "m1_ratios": m1_ratios.tolist(), "m2_ratios": m2_ratios.tolist(),
            "spectral_radii": radii.tolist()}


def tune_baselines(s: PaperScenario, chain: Chain) -> dict:
    """The margin rule on this plant and drive, and the family of baselines from it,
    each with its loops measured."""
    tuned = tune_for_margins(chain, s.period, s.drive, chain.total_mass, s.margin_rule,
                             s.friction.viscous)
    family = {}
    for name in BASELINES:
        controller = baseline(name, tuned)
        family[name] = ControllerFigures(name, BASELINE_DESCRIPTIONS[name], controller,
                                         tuned.loops)
    return family


def _af_figures(s: PaperScenario, chain: Chain, controller: AccelerationFeedback,
                name: str, description: str) -> ControllerFigures:
    return ControllerFigures(name, description, controller,
                             loop_figures(chain, controller, s.period, s.drive,
                                          s.friction.viscous))


def run_reproduction(scenario: PaperScenario = PaperScenario(), seed: int = 0,
                     progress: Callable[[str], None] | None = None,
                     before_trials: Callable[[], None] | None = None) -> Reproduction:
    """Run every trial of Section V and measure it. ``seed`` seeds one SeedSequence from
    which each trial gets its own generator, in a fixed order. ``before_trials`` is
    called once, after the baselines' tuning (which simulates nothing) and before the
    first trial: the command line waits there for kernels it compiles meanwhile in
    another process (:class:`cmmsd.sim.warmup.BackgroundCompile`)."""
    s = scenario
    root = np.random.SeedSequence(seed)
    streams = iter(lambda: root.spawn(1)[0], None)  # child i, however many trials there are
    step = progress or (lambda message: None)

    def trial(controller, jerk: float, chain: Chain = s.chain) -> tuple[Trial, Move]:
        move = plan_move(s.distance, s.v_max, s.a_max, jerk)
        return simulate(chain, controller, move, s.n_samples, period=s.period,
                        friction=s.friction, sensors=s.sensors, actuator=s.drive,
                        rng=np.random.default_rng(next(streams))), move

    step("tuning the baselines on the drive")
    family = tune_baselines(s, s.chain)
    if before_trials is not None:  # the caller compiles meanwhile: the tuning first
        step("tuning the baselines of the later studies")
        tune_ahead(s)
        step("compiling the simulator's kernels")
        before_trials()
    baselines = {}
    for name, figures in family.items():
        step(f"baseline {name}")
        baselines[name] = (figures,
                           measure(f"{name}_bang_bang", *trial(figures.controller, math.inf)),
                           measure(f"{name}_jerk", *trial(figures.controller, s.true_jerk)))
    # continuity: "conventional" / "cascade_*" is the velocity-feed-forward baseline
    cascade_bb = replace(baselines["pi-vff"][1], label="cascade_bang_bang")
    cascade_j = replace(baselines["pi-vff"][2], label="cascade_jerk")

    step("baseline sensitivity (symmetric optimum)")
    sensitivity = []
    for slowdown in s.baseline_slowdowns:
        t_sigma = 1.5 * s.period * slowdown
        softer = CascadeController.symmetric_optimum(
            s.chain.total_mass, s.period, s.position_gain, small_time_constant=t_sigma)
        loops = loop_figures(s.chain, softer, s.period, s.drive, s.friction.viscous)
        if loops["force"].stable:
            run = measure(f"cascade_so_bang_bang_x{slowdown:g}", *trial(softer, math.inf))
        else:  # an unstable tuning is reported, not simulated
            run = None
        sensitivity.append((t_sigma, 1.0 / (2.0 * t_sigma), run, loops["velocity"]))
    sensitivity = tuple((t, c, r, m) for t, c, r, m in sensitivity if r is not None)

    def af_trial(masses: tuple[float, ...], jerk: float) -> tuple[Trial, Move]:
        return trial(AccelerationFeedback.from_bandwidth(masses, s.bandwidth), jerk)

    def estimator(initial=s.initial_masses, prior=s.prior_std) -> ModalMassEstimator:
        return ModalMassEstimator(initial, prior, s.measurement_std, s.drift_std, s.n_samples)

    guard = _guard(s, s.chain)
    step("servo learning (bang-bang)")
    servo = tuple(run_jerk_tuning(af_trial, estimator(), s.n_iterations,
                                  stiffnesses=s.chain.stiffnesses, a_max=s.a_max,
                                  tune_jerk=False, fixed_jerk=math.inf, guard=guard))
    step("servo and jerk learning")
    combined = tuple(run_jerk_tuning(af_trial, estimator(), s.n_iterations,
                                     stiffnesses=s.chain.stiffnesses, a_max=s.a_max,
                                     tune_jerk=True, guard=guard))
    step("AF with fixed gains")
    fixed = AccelerationFeedback.from_bandwidth(
        (s.fixed_gain_mass,) + tuple(s.initial_masses[1:]), s.bandwidth)
    fixed = AccelerationFeedback(tuple(s.initial_masses), fixed.derivative_gain,
                                 fixed.proportional_gain)
    af_fixed_initial = measure("af_fixed_initial", *trial(fixed, math.inf))

    def as_run(label: str, record: IterationRecord) -> Run:
        return measure(label, record.trial, record.move)

    step("servo and shaper learning")
    from .planners import closed_loop_shaper, compare_planners
    from ..trajectory import shape_move

    def shaped_trial(masses: tuple[float, ...], shaper) -> tuple[Trial, object]:
        bang = plan_move(s.distance, s.v_max, s.a_max)
        return _run_shaped(s, masses, shape_move(bang, shaper), streams)

    shaper_runs = tuple(run_jerk_tuning(shaped_trial, estimator(), s.n_iterations,
                                        stiffnesses=s.chain.stiffnesses, a_max=s.a_max,
                                        design=lambda m: closed_loop_shaper(s, m, "zv"),
                                        guard=guard))
    learning = {"servo": servo, "combined": combined, "shaper": shaper_runs}
    radii = {k: tuple(trial_radius(s, s.chain, r.masses) for r in v)
             for k, v in learning.items()}
    refusals = {k: tuple({"iteration": r.iteration, "refused": r.refused} for r in v
                         if r.refused) for k, v in learning.items()}
    tuned_masses = combined[s.tuned_iteration].masses
    af_figures = _af_figures(s, s.chain, AccelerationFeedback.from_bandwidth(
        tuned_masses, s.bandwidth), "af", f"AF, iteration {s.tuned_iteration} masses")
    af_fixed_figures = _af_figures(s, s.chain, fixed, "af_fixed",
                                   f"AF, initial masses, PD gains placed with m1 = "
                                   f"{s.fixed_gain_mass:g} kg")
    step("under-estimated masses: a grid of estimates")
    underestimate = underestimate_check(s, s.chain)
    step("second mode: the three-mass axis")
    second = run_second_mode(s, streams)
    step("planners against the physical limit")
    planners = compare_planners(s, tuned_masses, seed)
    step("estimators against each other")
    from .estimators import compare_estimators

    study = tuple(compare_estimators(s, seed))
    step("indirect against direct learning")
    from .direct import compare_direct_indirect

    direct = compare_direct_indirect(s, tuned_masses, seed,
                                     cascade=baselines["pi-vff"][0].controller)
    step("the load's prior spread varied")
    prior_study = []

    def vary_the_prior(learner: str, make: Callable) -> None:
        """The combined learning with the load's sqrt(P0) at each spread, by ``make(prior)``."""
        from ..sim import UnstableLoopWarning

        for spread in PRIOR_SPREADS:
            prior = tuple(s.prior_std[:-1]) + (spread,)
            with warnings.catch_warnings():  # the study records every trial's radius and
                # the report states the unstable ones per spread: no raw warning besides
                warnings.simplefilter("ignore", UnstableLoopWarning)
                records = tuple(run_jerk_tuning(af_trial, make(prior), s.n_iterations,
                                                stiffnesses=s.chain.stiffnesses,
                                                a_max=s.a_max, tune_jerk=True, guard=guard))
            prior_study.append((learner, spread, records,
                                tuple(trial_radius(s, s.chain, r.masses) for r in records)))

    # last, so that every run above keeps its noise
    vary_the_prior(PRIOR_LEARNERS[0], lambda prior: estimator(prior=prior))
    step("the baselines' tuning choices varied")
    tuning_study = []
    def trial_at(controller, jerk: float, period: float) -> tuple[Trial, Move]:
        """A trial of the same duration sampled every ``period`` (a drive's loop rate)."""
        move = plan_move(s.distance, s.v_max, s.a_max, jerk)
        return simulate(s.chain, controller, move, int(round(s.n_samples * s.period / period)),
                        period=period, friction=s.friction, sensors=s.sensors,
                        actuator=s.drive, rng=np.random.default_rng(next(streams))), move

    for choice, value in TUNING_VARIANTS:  # last too: every run above keeps its noise
        period, rule = _tuning_variant(s, choice, value)
        try:
            tuned_k = tune_for_margins(s.chain, period, s.drive, s.chain.total_mass, rule,
                                       s.friction.viscous)
        except ControlError:  # no gain meets the rule with this choice: nothing to compare
            continue
        runs = {}
        for name in BASELINES:
            controller = baseline(name, tuned_k)
            label = f"{name}_{choice}_{value:g}"
            runs[name] = (measure(f"{label}_bang_bang", *trial_at(controller, math.inf, period)),
                          measure(f"{label}_jerk", *trial_at(controller, s.true_jerk, period)))
        if period != s.period:  # one rule for every contender: AF at the same loop rate
            servo_record, jerk_record = servo[s.tuned_iteration], combined[s.tuned_iteration]
            label = f"af_{choice}_{value:g}"
            runs["af"] = (
                measure(f"{label}_bang_bang", *trial_at(AccelerationFeedback.from_bandwidth(
                    servo_record.masses, s.bandwidth), math.inf, period)),
                measure(f"{label}_jerk", *trial_at(AccelerationFeedback.from_bandwidth(
                    jerk_record.masses, s.bandwidth), jerk_record.jerk, period)))
        tuning_study.append((choice, value, rule, period, tuned_k.controller.velocity_gain,
                             runs))
    step("masses 15 % under the truth")
    low = tuple(MISESTIMATE * m for m in s.chain.masses)
    af_low = AccelerationFeedback.from_bandwidth(low, s.bandwidth)
    jerk_low = jerk_from_masses(low, s.chain.stiffnesses, s.a_max)
    aff = baselines["pi-vff-aff"][0].controller
    aff_low = replace(aff, acceleration_feedforward=MISESTIMATE * aff.acceleration_feedforward)
    misestimate = {
        "af_bang_bang": measure("af_low_bang_bang", *trial(af_low, math.inf)),
        "af_jerk": measure("af_low_jerk", *trial(af_low, jerk_low)),
        "pi-vff-aff_bang_bang": measure("aff_low_bang_bang", *trial(aff_low, math.inf)),
        "pi-vff-aff_jerk": measure("aff_low_jerk", *trial(aff_low, s.true_jerk)),
    }
    step("the jerk swept")
    # the jerk of the move varied around eq. (6)'s (issue 25, item 3): the load's entry
    # into both bands for tuned AF and the strongest baseline (last: every run above
    # keeps its noise)
    tuned_af = AccelerationFeedback.from_bandwidth(combined[s.tuned_iteration].masses,
                                                   s.bandwidth)
    jerk_sweep = []
    for factor in JERK_SWEEP:
        jerk = math.inf if factor is None else factor * s.true_jerk
        jerk_sweep.append((factor, jerk, {
            "af": measure(f"af_jerk_sweep_{factor}", *trial(tuned_af, jerk)),
            "pi-vff-aff": measure(f"aff_jerk_sweep_{factor}", *trial(aff, jerk))}))
    step("the pooled learner's prior varied")
    from ..learning import PooledLearner

    vary_the_prior(PRIOR_LEARNERS[1], lambda prior: PooledLearner(  # last: the rest keep noise
        s.initial_masses, prior, s.measurement_std))
    return Reproduction(
        scenario=s, seed=seed, cascade_bang_bang=cascade_bb, cascade_jerk=cascade_j,
        planners=planners, shaper_learning=shaper_runs, estimator_study=study,
        direct_learning=direct,
        servo_learning=servo, combined_learning=combined,
        af_initial=as_run("af_initial", servo[0]),
        af_tuned_servo=as_run("af_tuned_servo", servo[s.tuned_iteration]),
        af_initial_jerk=as_run("af_initial_jerk", combined[0]),
        af_tuned=as_run("af_tuned", combined[s.tuned_iteration]),
        baseline_sensitivity=sensitivity, baselines=baselines, af_figures=af_figures,
        af_fixed_initial=af_fixed_initial, af_fixed_figures=af_fixed_figures,
        trial_spectral_radius=radii, refusals=refusals, second_mode=second,
        underestimate=underestimate, prior_study=tuple(prior_study),
        tuning_study=tuple(tuning_study), misestimate=misestimate,
        jerk_sweep=tuple(jerk_sweep),
    )


def _tuning_variant(s: PaperScenario, choice: str, value: float) -> tuple[float, MarginRule]:
    """The cascade's period and margin rule of one of :data:`TUNING_VARIANTS`."""
    period, changes = s.period, {}
    if choice == "period":  # the cascade at a drive's loop rate (AF stays at s.period)
        period = value
    elif choice == "fast drive":  # 125 us and a 0.25 ms velocity filter
        period, changes = value, {"velocity_filter": 0.25e-3}
    elif choice != "default":
        changes = {choice: value}
    return period, replace(s.margin_rule, **changes)


def _second_mode_chains(s: PaperScenario) -> tuple[Chain, Chain]:
    """The three-mass axis, and the same with its first two masses as one (the plant
    without the second mode)."""
    chain = s.second_mode_chain
    return chain, Chain((chain.masses[0] + chain.masses[1], *chain.masses[2:]),
                        chain.stiffnesses[1:], chain.dampings[1:])


def tune_ahead(s: PaperScenario) -> None:
    """Every tuning of the margin rule that :func:`run_reproduction` asks for after its
    first trial, done now: the rule is deterministic and cached per process
    (``tune_for_margins``), so each is the same when asked again, and on a fresh install
    these seconds overlap the compiling of the simulator in another process."""
    for choice, value in TUNING_VARIANTS:
        period, rule = _tuning_variant(s, choice, value)
        try:
            tune_for_margins(s.chain, period, s.drive, s.chain.total_mass, rule,
                             s.friction.viscous)
        except ControlError:  # run_reproduction skips this variant as well
            pass
    for chain in _second_mode_chains(s):
        tune_baselines(s, chain)


def run_second_mode(s: PaperScenario, streams) -> SecondModeCheck:
    """The same baselines (same rule, the three-mass plant's rigid-body mass) and AF
    (the same learning, its masses from a first guess at half the truth) on the
    three-mass axis; the moves as in Section V, the jerk from eq. (6) of the first
    mode (the true masses for the baselines, the learned ones for AF)."""
    chain, rigid_chain = _second_mode_chains(s)
    modes = tuple(float(w / (2 * math.pi)) for w in chain.natural_frequencies()[1:])

    def trial(controller, jerk: float) -> tuple[Trial, Move]:
        move = plan_move(s.distance, s.v_max, s.a_max, jerk)
        return simulate(chain, controller, move, s.n_samples, period=s.period,
                        friction=s.friction, sensors=s.sensors, actuator=s.drive,
                        rng=np.random.default_rng(next(streams))), move

    true_jerk = jerk_from_masses(chain.masses, chain.stiffnesses, s.a_max)
    family = tune_baselines(s, chain)
    # does the second mode bind? The same rule on the plant with it made rigid (the
    # first two masses as one): the K_v the mode costs
    rigid = next(iter(tune_baselines(s, rigid_chain).values()))
    controllers, bang_bang, jerk = dict(family), {}, {}
    for name, figures in family.items():
        bang_bang[name] = measure(f"{name}_bang_bang", *trial(figures.controller, math.inf))
        jerk[name] = measure(f"{name}_jerk", *trial(figures.controller, true_jerk))

    def af_trial(masses, plan):
        return trial(AccelerationFeedback.from_bandwidth(masses, s.bandwidth), plan)

    initial = tuple(0.5 * m for m in chain.masses)
    # the axis's prior rule: the motor's spread on the motor, the load's on both others
    prior = (s.prior_std[0], s.prior_std[-1], s.prior_std[-1])
    estimator = ModalMassEstimator(initial, prior, s.measurement_std, s.drift_std,
                                   s.n_samples)
    learning = tuple(run_jerk_tuning(af_trial, estimator, s.n_iterations,
                                     stiffnesses=chain.stiffnesses, a_max=s.a_max,
                                     tune_jerk=True, guard=_guard(s, chain)))
    record = learning[s.tuned_iteration]
    af = AccelerationFeedback.from_bandwidth(record.masses, s.bandwidth)
    controllers["af"] = _af_figures(s, chain, af, "af",
                                    f"AF, iteration {s.tuned_iteration} masses")
    bang_bang["af"] = measure("af_bang_bang", *trial(af, math.inf))
    jerk["af"] = measure("af_jerk", record.trial, record.move)
    radii = tuple(trial_radius(s, chain, r.masses) for r in learning)
    return SecondModeCheck(chain=chain, modes_hz=modes, controllers=controllers,
                           bang_bang=bang_bang, jerk=jerk, learning=learning,
                           trial_spectral_radius=radii, rigid=rigid)
