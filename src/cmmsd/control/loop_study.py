"""One axis's loops as a servo engineer looks at them (``cmmsd loop``): its modes, the
controllers' gains, the margins of every loop, and the data of Bode, Nyquist and step
plots.

The axis is a chain (eq. 1) behind a drive. Its controllers are acceleration feedback
placed with the given masses and bandwidth (Theorem 1; ``k_1 = 2 w m_1``,
``k_2 = w^2 m_1``) and the three cascades tuned by the margin rule of
:mod:`cmmsd.control.baselines` on that plant and drive. Each loop is the sampled loop of
:mod:`cmmsd.control.loops`, which is the simulated loop. The frequency responses are
those systems evaluated on the unit circle. The step is :func:`cmmsd.simulate` of a
short, fast move, frictionless and noiseless, so the plotted step is the loop that runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ControlError
from ..model import Actuator, Chain
from .acceleration_feedback import AccelerationFeedback
from .baselines import BASELINES, BASELINE_DESCRIPTIONS, MarginRule, baseline, tune_for_margins
from .loops import DiscreteSystem, LoopMargins, loop_at_force, margins, pd_loop, \
    position_loop, velocity_loop

STEP_DISTANCE = 1e-3  # [m] the step: a 1 mm move ...
STEP_ACCELERATION = 1e3  # ... at 1000 m/s^2 and 10 m/s: over in 2 ms, a step to the loops
STEP_VELOCITY = 10.0
STEP_DURATION = 1.0  # [s]
SETTLING_BAND = 0.02  # stepinfo's default: within 2 % of the final value


@dataclass(frozen=True, eq=False)
class LoopCurve:
    """One loop: its sampled system, margins, and its response on ``frequencies_hz``."""

    controller: str
    loop: str
    system: DiscreteSystem
    margins: LoopMargins
    frequencies_hz: np.ndarray
    response: np.ndarray  # complex L(e^{j w Ts})


@dataclass(frozen=True, eq=False)
class StepResponse:
    """The motor's and the load's position after a step of ``distance`` [m], and the
    motor's step figures (MATLAB ``stepinfo``: rise 10-90 %, overshoot, 2 % settling)."""

    controller: str
    time: np.ndarray
    motor: np.ndarray
    load: np.ndarray
    distance: float
    rise_time: float
    overshoot_pct: float
    settling_time: float


@dataclass(frozen=True, eq=False)
class LoopStudy:
    chain: Chain
    period: float
    actuator: Actuator
    bandwidth: float
    masses: tuple[float, ...]
    controllers: dict  # name -> controller
    descriptions: dict  # name -> text
    curves: tuple[LoopCurve, ...]
    steps: tuple[StepResponse, ...]
    rule: MarginRule

    def stable(self, name: str) -> bool:
        """The closed loop's spectral radius below 1 (its force-command loop's, which is
        the whole sampled loop): the linear loop with the drive, friction other than
        viscous, quantisation and the force limit left out."""
        return next(c.margins.spectral_radius < 1.0 for c in self.curves
                    if c.controller == name and c.loop == "force")

    def summary(self) -> dict:
        modes = [float(w / (2 * math.pi)) for w in self.chain.natural_frequencies()[1:]]
        return {
            "schema": "cmmsd-loop/1",
            "plant": {"masses_kg": list(self.chain.masses),
                      "stiffnesses_n_per_m": list(self.chain.stiffnesses),
                      "dampings_n_s_per_m": list(self.chain.dampings), "modes_hz": modes},
            "period_s": self.period,
            "drive": {"computation_delay": self.actuator.computation_delay,
                      "current_loop_time_constant_s": self.actuator.current_loop_time_constant,
                      "force_limit_n": (None if self.actuator.force_limit is None
                                        or math.isinf(self.actuator.force_limit)
                                        else self.actuator.force_limit)},
            "acceleration_feedback": {"masses_kg": list(self.masses),
                                      "bandwidth_hz": self.bandwidth / (2 * math.pi)},
            "margin_rule": self.rule.describe(),
            "controllers": {
                name: {"description": self.descriptions[name],
                       "stable": self.stable(name),
                       "gains": controller_gains(controller),
                       "loops": {c.loop: c.margins.summary() for c in self.curves
                                 if c.controller == name},
                       "step": next({"rise_time_s": s.rise_time,
                                     "overshoot_pct": s.overshoot_pct,
                                     "settling_time_s": s.settling_time}
                                    for s in self.steps if s.controller == name)}
                for name, controller in self.controllers.items()},
        }


def controller_gains(controller) -> dict:
    """A controller's gains in SI (the form results.json and loop.json carry)."""
    if isinstance(controller, AccelerationFeedback):
        return {"masses_kg": list(controller.masses),
                "derivative_gain_n_s_per_m": controller.derivative_gain,
                "proportional_gain_n_per_m": controller.proportional_gain}
    return {"position_gain_per_s": controller.position_gain,
            "velocity_gain_n_s_per_m": controller.velocity_gain,
            "integral_time_s": controller.integral_time,
            "velocity_feedforward": controller.velocity_feedforward,
            "acceleration_feedforward_kg": controller.acceleration_feedforward,
            "velocity_filter_s": controller.velocity_filter}


def frequency_axis(period: float, n: int = 1200) -> np.ndarray:
    """Log-spaced frequencies [Hz] from 0.1 Hz to just below the Nyquist frequency."""
    return np.geomspace(0.1, 0.499 / period, n)


def study_loops(chain: Chain, masses: tuple[float, ...], bandwidth: float, period: float,
                actuator: Actuator = Actuator(), rule: MarginRule = MarginRule(),
                viscous: float = 0.0, cascades: bool = True) -> LoopStudy:
    """Every loop of AF (placed with ``masses`` at ``bandwidth`` [rad/s]) and, with
    ``cascades``, of the three baselines tuned by ``rule``, on ``chain`` behind
    ``actuator``, sampled every ``period`` [s]."""
    if len(masses) != chain.n_masses:
        raise ControlError("masses", list(masses), f"must give {chain.n_masses} masses, one "
                           "per mass of the chain")
    af = AccelerationFeedback.from_bandwidth(tuple(masses), bandwidth)
    controllers = {"af": af}
    descriptions = {"af": f"acceleration feedback (Theorem 1), PD placed at "
                          f"{bandwidth / (2 * math.pi):.4g} Hz with m1 = {masses[0]:g} kg"}
    if cascades:
        tuned = tune_for_margins(chain, period, actuator, chain.total_mass, rule, viscous)
        for name in BASELINES:
            controllers[name] = baseline(name, tuned)
            descriptions[name] = BASELINE_DESCRIPTIONS[name]
    frequencies = frequency_axis(period)
    omega = 2 * math.pi * frequencies
    curves = []
    for name, controller in controllers.items():
        systems = {"force": (loop_at_force(chain, controller, period, actuator, viscous), 0)}
        if name == "af":
            systems["pd"] = (pd_loop(chain, controller, period, actuator, viscous), 0)
        else:
            systems["velocity"] = (velocity_loop(chain, controller, period, actuator,
                                                 viscous), 1)
            systems["position"] = (position_loop(chain, controller, period, actuator,
                                                 viscous), 0)
        for loop, (system, free) in systems.items():
            curves.append(LoopCurve(name, loop, system, margins(system, free_positions=free),
                                    frequencies, system.frequency_response(omega)[:, 0, 0]))
    steps = tuple(step_response(chain, controller, period, actuator, name)
                  for name, controller in controllers.items())
    return LoopStudy(chain, period, actuator, bandwidth, tuple(masses), controllers,
                     descriptions, tuple(curves), steps, rule)


def step_response(chain: Chain, controller, period: float, actuator: Actuator,
                  name: str = "controller") -> StepResponse:
    """The simulated step (a 1 mm move at 1000 m/s^2: over within 2 ms) and its figures."""
    from ..sim import simulate
    from ..trajectory import plan_move

    import warnings

    from ..sim import UnstableLoopWarning

    move = plan_move(STEP_DISTANCE, STEP_VELOCITY, STEP_ACCELERATION)
    n = int(round(STEP_DURATION / period))
    with warnings.catch_warnings():  # the study states stability itself, per controller
        warnings.simplefilter("ignore", UnstableLoopWarning)
        trial = simulate(chain, controller, move, n, period=period, actuator=actuator)
    motor = np.asarray(trial.positions[:, 0])
    load = np.asarray(trial.positions[:, -1])
    rise, overshoot, settling = step_info(trial.time, motor, STEP_DISTANCE)
    return StepResponse(name, np.asarray(trial.time), motor, load, STEP_DISTANCE, rise,
                        overshoot, settling)


def step_info(time: np.ndarray, response: np.ndarray, final: float) -> tuple[float, float, float]:
    """Rise time (10 to 90 % of ``final``), overshoot [%] and settling time (within 2 %
    of ``final`` from then on) of a step response, as MATLAB's ``stepinfo``; nan/inf
    where the response never gets there."""
    def first(mask):
        index = np.flatnonzero(mask)
        return float(time[index[0]]) if index.size else math.nan

    rise = first(response >= 0.9 * final) - first(response >= 0.1 * final)
    overshoot = max(0.0, 100.0 * (float(np.max(response)) - final) / final)
    outside = np.flatnonzero(np.abs(response - final) > SETTLING_BAND * abs(final))
    if outside.size == 0:
        settling = float(time[0])
    elif outside[-1] == response.size - 1:
        settling = math.inf
    else:
        settling = float(time[outside[-1] + 1])
    return rise, overshoot, settling
