"""Typed errors of cmmsd.

Every message names the parameter, the value it was given and what is allowed, so a
user can fix the call without reading the source.
"""

from __future__ import annotations

from typing import Any


class CmmsdError(Exception):
    """Base class of every error cmmsd raises on purpose."""


class ParameterError(CmmsdError, ValueError):
    """A parameter is outside what is allowed.

    The message reads ``<name>=<value>: <what is allowed>``.
    """

    def __init__(self, name: str, value: Any, allowed: str) -> None:
        self.name = name
        self.value = value
        self.allowed = allowed
        super().__init__(f"{name}={_short_repr(value)}: {allowed}")


class ModelError(ParameterError):
    """Invalid plant description (masses, springs, dampers, friction, sensors)."""


class PlanningError(ParameterError):
    """Invalid move or trajectory request."""


class ControlError(ParameterError):
    """Invalid controller parameters (for example non-Hurwitz gains)."""


class SimulationError(ParameterError):
    """Invalid simulation settings (sampling period, lengths, shapes)."""


class LearningError(ParameterError):
    """Invalid estimator settings or data given to an estimator."""


class ExperimentError(ParameterError):
    """Invalid experiment settings."""


def _short_repr(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 120 else text[:117] + "..."


class MissingDependencyError(CmmsdError, ImportError):
    """An optional library a function needs is not installed; names the extra."""

    def __init__(self, function: str, module: str, extra: str) -> None:
        self.function, self.module, self.extra = function, module, extra
        super().__init__(f"{function} needs the optional package {module!r}, which is not "
                         f"installed: pip install '{extra}' (or pip install {module})")
