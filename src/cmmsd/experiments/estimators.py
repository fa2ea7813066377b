"""The estimators measured against each other on the Section V axis (with its noise and
friction): the paper's per-sample filter, and the pooled estimator with and without
friction terms, in the servo learning (bang-bang, the same move each iteration) and in
the servo-and-jerk learning (a new move each iteration). Pure."""

from __future__ import annotations

import math

import numpy as np

from ..control import AccelerationFeedback
from ..learning import ModalMassEstimator, PooledLearner, run_jerk_tuning
from ..sim import simulate
from ..trajectory import plan_move


def learners(s):
    return {
        "paper filter (per sample, eqs. 3-4)": lambda: ModalMassEstimator(
            s.initial_masses, s.prior_std, s.measurement_std, s.drift_std, s.n_samples),
        "pooled, the paper's model": lambda: PooledLearner(
            s.initial_masses, 100.0, s.measurement_std, friction=None),
        "pooled, with friction terms": lambda: PooledLearner(
            s.initial_masses, 100.0, s.measurement_std),
    }


def compare_estimators(scenario, seed: int = 0, tolerance: float = 0.02) -> list[dict]:
    s = scenario
    true = np.asarray(s.chain.masses)
    rows = []
    for index, (name, make) in enumerate(learners(s).items()):
        for tune_jerk in (False, True):
            streams = iter(np.random.SeedSequence([seed, index, int(tune_jerk)]).spawn(
                s.n_iterations))

            def run(masses, jerk):
                move = plan_move(s.distance, s.v_max, s.a_max, jerk)
                controller = AccelerationFeedback.from_bandwidth(masses, s.bandwidth)
                return simulate(s.chain, controller, move, s.n_samples, period=s.period,
                                friction=s.friction, sensors=s.sensors, actuator=s.drive,
                                rng=np.random.default_rng(next(streams))), move

            records = run_jerk_tuning(run, make(), s.n_iterations,
                                      stiffnesses=s.chain.stiffnesses, a_max=s.a_max,
                                      tune_jerk=tune_jerk, fixed_jerk=math.inf)
            errors = [float(np.max(np.abs(np.asarray(r.learned_masses) / true - 1)))
                      for r in records]
            reached = next((k + 1 for k, e in enumerate(errors) if e <= tolerance), None)
            rows.append({"estimator": name,
                         "learning": "servo and jerk" if tune_jerk else "servo (bang-bang)",
                         "updates_to_tolerance": reached, "tolerance": tolerance,
                         "final_error": errors[-1], "errors": errors,
                         "final_masses": list(records[-1].learned_masses)})
    return rows
