"""Indirect against direct learning on the Section V axis. Indirect: acceleration
feedback whose masses were learned (the paper). Direct: the industrial cascade (the
``pi-vff`` baseline, tuned by the margin rule on the drive) with an inverse-model ILC of
a feed-forward force, its model the rigid-body mass the cascade was tuned on behind the
same drive. Both run on the scenario's drive, and then on a move neither learned. Pure."""

from __future__ import annotations

import numpy as np

from ..control import AccelerationFeedback, CascadeController, feedforward_loop
from ..learning.ilc import InverseModelILC, loop_response
from ..model import Chain
from ..sim import simulate
from ..trajectory import plan_move


def _metrics(trial, reference):
    motor = trial.positions[:, 0]
    load = trial.positions[:, -1]
    after = trial.time >= reference.duration
    return {"rms_tracking_error_um": 1e6 * float(np.sqrt(np.mean(
                (trial.reference_position - motor) ** 2))),
            "cycle_time": float(trial.metrics["cycle_time"]),
            "residual_vibration_mm": 1e3 * float(np.max(np.abs(load[after] - reference.target)))}


def ilc_response(scenario, controller: CascadeController):
    """G from the feed-forward force to the tracking error, of the rigid-body model
    behind the scenario's drive."""
    s = scenario
    closed, entry, error = feedforward_loop(Chain((s.chain.total_mass,)), controller, s.period,
                                            s.drive)
    return loop_response(closed, entry, error, s.period, s.n_samples)


def compare_direct_indirect(scenario, learned_masses, seed: int = 0,
                            iterations: int = 6, other_distance: float = 0.6,
                            cascade: CascadeController | None = None) -> dict:
    """``cascade``: the baseline the ILC runs on (default: ``pi-vff`` by the margin rule
    on the scenario's drive)."""
    s = scenario
    streams = iter(np.random.SeedSequence([seed, 77]).spawn(iterations + 4))
    move = plan_move(s.distance, s.v_max, s.a_max, s.true_jerk)
    other = plan_move(other_distance, s.v_max, s.a_max, s.true_jerk)
    if cascade is None:
        from ..control.baselines import baseline, tune_for_margins

        cascade = baseline("pi-vff", tune_for_margins(s.chain, s.period, s.drive,
                                                      s.chain.total_mass, s.margin_rule,
                                                      s.friction.viscous))

    def run(controller, reference, feedforward=None):
        return simulate(s.chain, controller, reference, s.n_samples, period=s.period,
                        friction=s.friction, sensors=s.sensors, actuator=s.drive,
                        rng=np.random.default_rng(next(streams)), feedforward=feedforward)

    ilc = InverseModelILC(ilc_response(s, cascade), s.period, s.n_samples)
    feedforward = np.zeros(s.n_samples)
    direct = []
    for _ in range(iterations):
        trial = run(cascade, move, feedforward)
        direct.append(_metrics(trial, move))
        feedforward = ilc.update(feedforward, trial.reference_position - trial.encoder)
    af = AccelerationFeedback.from_bandwidth(tuple(learned_masses), s.bandwidth)
    return {
        "direct_iterations": direct,
        "indirect": _metrics(run(af, move), move),
        "other_distance": other_distance,
        "direct_on_other_move": _metrics(run(cascade, other, feedforward), other),
        "cascade_on_other_move": _metrics(run(cascade, other), other),
        "indirect_on_other_move": _metrics(run(af, other), other),
    }
