"""Planning against vibration on the Section V axis, measured against the physical limit.

Every planner plans the same 900 mm move from the masses the learning found; each move
is then run under acceleration feedback with those masses on the true axis (and on an
axis whose masses are 20 % above the learned ones). Pure: no files, no plots.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..analysis import CYCLE_TOLERANCE, RISE_TOLERANCE, settling_time
from ..control import AccelerationFeedback, closed_loop_matrix
from ..learning import jerk_from_masses
from ..model import Chain, two_mass_frequency
from ..sim import simulate
from ..trajectory import (closed_loop_mode, design_shaper, exact_jerk, minimum_time_move,
                          plan_move, shape_move)

PLANNERS = ("bang-bang", "paper jerk, eq. (6)", "exact jerk rule", "closed-loop-aware jerk",
            "ZV", "ZVD", "EI")


@dataclass(frozen=True, eq=False)
class PlannerResult:
    name: str
    reference: object
    move_time: float
    cycle_time: float  # load within 2 mm [s]
    fine_cycle_time: float  # load within 0.2 mm [s]
    residual_vibration: float  # largest load deviation after the reference ends [m]
    residual_vibration_mass_error: float  # the same with the true masses 20 % above
    limit_ratio: float  # move time / the minimum time


@dataclass(frozen=True, eq=False)
class PlannerComparison:
    learned_masses: tuple[float, ...]
    free_mode: float  # [rad/s], eq. (6)'s two-mass frequency of the learned masses
    closed_loop_mode: float  # [rad/s], the mode that rings under AF (learned model)
    minimum_time: float  # [s], the physical limit on the true axis under AF
    rows: tuple[PlannerResult, ...]

    def summary(self) -> dict:
        def finite(x):
            return None if not math.isfinite(x) else float(x)
        return {
            "learned_masses": list(self.learned_masses),
            "free_mode_hz": self.free_mode / (2 * math.pi),
            "closed_loop_mode_hz": self.closed_loop_mode / (2 * math.pi),
            "minimum_time": self.minimum_time,
            "planners": [{"name": r.name, "move_time": r.move_time,
                          "cycle_time": finite(r.cycle_time),
                          "fine_cycle_time": finite(r.fine_cycle_time),
                          "residual_vibration_mm": 1e3 * r.residual_vibration,
                          "residual_vibration_mass_error_mm":
                              1e3 * r.residual_vibration_mass_error,
                          "limit_ratio": r.limit_ratio} for r in self.rows],
        }


def closed_loop_shaper(scenario, masses: tuple[float, ...], kind: str = "zv"):
    """A shaper for the mode that rings under acceleration feedback with ``masses`` (the
    learned model, damping unknown so designed undamped)."""
    s = scenario
    model = Chain(tuple(masses), s.chain.stiffnesses, (0.0,) * len(s.chain.stiffnesses))
    controller = AccelerationFeedback.from_bandwidth(masses, s.bandwidth)
    w_cl, _ = closed_loop_mode(closed_loop_matrix(model, controller, s.period, s.drive), s.period)
    return design_shaper(kind, w_cl / (2 * math.pi), 0.0)


def plan_all(scenario, masses: tuple[float, ...]):
    """The seven references, all designed from ``masses`` and the known stiffness."""
    s = scenario
    stiffness = s.chain.stiffnesses
    free = two_mass_frequency(stiffness[0], load_mass=masses[1], motor_mass=masses[0])
    model = Chain(masses, stiffness, (0.0,) * len(stiffness))  # damping is not learned
    controller = AccelerationFeedback.from_bandwidth(masses, s.bandwidth)
    w_cl, _ = closed_loop_mode(closed_loop_matrix(model, controller, s.period, s.drive), s.period)
    bang = plan_move(s.distance, s.v_max, s.a_max)
    f_cl = w_cl / (2 * math.pi)
    references = {
        "bang-bang": bang,
        "paper jerk, eq. (6)": plan_move(s.distance, s.v_max, s.a_max,
                                         jerk_from_masses(masses, stiffness, s.a_max)),
        "exact jerk rule": exact_jerk(s.distance, s.v_max, s.a_max, free)[1],
        "closed-loop-aware jerk": exact_jerk(s.distance, s.v_max, s.a_max, w_cl)[1],
        "ZV": shape_move(bang, design_shaper("zv", f_cl, 0.0)),
        "ZVD": shape_move(bang, design_shaper("zvd", f_cl, 0.0)),
        "EI": shape_move(bang, design_shaper("ei", f_cl, 0.0)),
    }
    return references, free, w_cl


def compare_planners(scenario, masses: tuple[float, ...], seed: int = 0) -> PlannerComparison:
    s = scenario
    references, free, w_cl = plan_all(s, masses)
    controller = AccelerationFeedback.from_bandwidth(masses, s.bandwidth)
    true_controller = AccelerationFeedback.from_bandwidth(s.chain.masses, s.bandwidth)
    w_true, z_true = closed_loop_mode(closed_loop_matrix(s.chain, true_controller, s.period, s.drive),
                                      s.period)
    limit = minimum_time_move(s.distance, s.a_max, w_true, z_true).duration
    heavier = Chain(tuple(1.2 * m for m in masses), s.chain.stiffnesses, s.chain.dampings)
    streams = iter(np.random.SeedSequence(seed).spawn(2 * len(references)))
    rows = []
    for name in PLANNERS:
        reference = references[name]
        results = []
        for chain in (s.chain, heavier):
            trial = simulate(chain, controller, reference, s.n_samples, period=s.period,
                             friction=s.friction, sensors=s.sensors, actuator=s.drive,
                             rng=np.random.default_rng(next(streams)))
            load = trial.positions[:, -1]
            after = trial.time >= reference.duration
            results.append((trial, float(np.max(np.abs(load[after] - reference.target)))))
        trial = results[0][0]
        load = trial.positions[:, -1]
        rows.append(PlannerResult(
            name=name, reference=reference, move_time=reference.duration,
            cycle_time=settling_time(trial.time, load, reference.target, CYCLE_TOLERANCE),
            fine_cycle_time=settling_time(trial.time, load, reference.target, RISE_TOLERANCE),
            residual_vibration=results[0][1], residual_vibration_mass_error=results[1][1],
            limit_ratio=reference.duration / limit))
    return PlannerComparison(learned_masses=tuple(masses), free_mode=free,
                             closed_loop_mode=w_cl, minimum_time=limit, rows=tuple(rows))


def vibration_against_frequency(reference, ratios: np.ndarray, omega: float,
                                a_max: float) -> np.ndarray:
    """Residual vibration of an undamped mode at ``ratios * omega`` driven by the
    reference's acceleration, relative to that of one acceleration step of a_max
    (``w |integral a(t) e^{jwt} dt| / a_max``), integrated exactly segment by segment
    (the acceleration is linear within each constant-jerk piece)."""
    table = reference.segments()
    starts, a0, jerk = table[:, 0], table[:, 3], table[:, 4]
    lengths = np.diff(starts)
    w = np.asarray(ratios, dtype=float)[:, None] * omega
    iw = 1j * w
    e0 = np.exp(iw * starts[:-1])
    eh = np.exp(iw * lengths)
    # integral over [0, h] of (a0 + j tau) e^{i w (t0 + tau)} d tau
    integral = e0 * (a0[:-1] * (eh - 1) / iw
                     + jerk[:-1] * (lengths * eh / iw - (eh - 1) / iw**2))
    return np.abs(integral.sum(axis=1)) * w[:, 0] / a_max
