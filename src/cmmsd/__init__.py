"""cmmsd: learning acceleration-feedback control of chained mass-spring-damper axes.

Importing cmmsd is cheap: the names below are loaded on first use (PEP 562), so the
command line answers ``--help`` without compiling the numerical core. Loading any of
them loads the numerical core only (no matplotlib, no file formats).
"""

from __future__ import annotations

import importlib

from .errors import (CmmsdError, ControlError, ExperimentError, LearningError, ModelError,
                     ParameterError, PlanningError, SimulationError)

__version__ = "0.1.0"

_LAZY = {
    "AccelerationFeedback": "control", "CascadeController": "control",
    "Chain": "model", "MotorFriction": "model", "ParameterMap": "model",
    "two_mass_frequency": "model",
    "Actuator": "sim", "BatchResult": "sim", "OpenLoopForce": "sim", "Sensors": "sim",
    "Trial": "sim", "TrialSpec": "sim", "simulate": "sim", "simulate_batch": "sim",
    "Move": "trajectory", "Path": "trajectory", "jerk_for_mode": "trajectory",
    "plan_move": "trajectory", "residual_vibration_amplitude": "trajectory",
}

__all__ = [
    "AccelerationFeedback", "Actuator", "BatchResult", "CascadeController", "Chain",
    "CmmsdError", "ControlError", "ExperimentError", "LearningError", "ModelError", "Move",
    "MotorFriction", "OpenLoopForce", "ParameterError", "ParameterMap", "Path",
    "PlanningError", "Sensors", "SimulationError", "Trial", "TrialSpec", "jerk_for_mode",
    "plan_move", "residual_vibration_amplitude", "simulate", "simulate_batch",
    "two_mass_frequency",
]


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'cmmsd' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # once loaded, a plain attribute
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
