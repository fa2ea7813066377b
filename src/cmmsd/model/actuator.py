"""The drive between the controller's command and the force on the motor mass.

Eq. (1) applies the commanded force directly; a real drive saturates, its current loop
lags, and the command of sample k may only be ready at sample k+1. Each effect is off by
default because the paper's model has none of them; :meth:`Actuator.realistic` is a
drive as a commissioning engineer meets it. The drive is part of what the machine is
(the loop analysis in ``cmmsd.control`` needs it as much as the simulator does).
"""

from __future__ import annotations

from ..boundary import checked, checked_fields

import math
from dataclasses import dataclass

from ..errors import ModelError
from ..validation import non_negative, positive, positive_or_inf


@checked_fields(ModelError)
@dataclass(frozen=True)
class Actuator:
    """The drive between the controller's force command and the motor mass.

    Attributes:
        force_limit: the command is clipped to +-force_limit [N]; inf = no saturation.
        current_loop_time_constant: the force follows the command through a first-order
            lag of this time constant [s] (simulated exactly, as a state of the plant);
            0 = the force is the command.
        computation_delay: the command computed from the measurements of t_k is applied
            from t_k+1 on (one sample of computation delay).
    """

    force_limit: float = math.inf
    current_loop_time_constant: float = 0.0
    computation_delay: bool = False

    @classmethod
    def realistic(cls, force_limit: float = 2500.0,
                  current_loop_bandwidth_hz: float = 1500.0) -> "Actuator":
        """A drive as it is commissioned: the command of sample k applied from k+1 (one
        sample of computation delay), a current loop of ``current_loop_bandwidth_hz``
        [Hz] (a first-order lag of time constant 1 / (2 pi f)), and a force limit [N]."""
        bandwidth = positive("current_loop_bandwidth_hz", current_loop_bandwidth_hz,
                             ModelError)
        return cls(force_limit=force_limit,
                   current_loop_time_constant=1.0 / (2.0 * math.pi * bandwidth),
                   computation_delay=True)

    def describe(self) -> str:
        """The drive in words, for reports and stability checks."""
        if self.is_ideal:
            return "the ideal drive of eq. (1)"
        parts = (["one sample of computation delay"] if self.computation_delay else []) + (
            [f"a {1.0 / (2 * math.pi * self.current_loop_time_constant):.0f} Hz current loop"]
            if self.current_loop_time_constant > 0 else []) + (
            [f"a {self.force_limit:g} N force limit"] if math.isfinite(self.force_limit)
            else [])
        return "a drive with " + ", ".join(parts)

    @property
    def is_ideal(self) -> bool:
        return (math.isinf(self.force_limit) and self.current_loop_time_constant == 0.0
                and not self.computation_delay)

    def __post_init__(self) -> None:
        object.__setattr__(self, "force_limit", positive_or_inf(
            "actuator.force_limit", self.force_limit, ModelError))
        object.__setattr__(self, "current_loop_time_constant", non_negative(
            "actuator.current_loop_time_constant", self.current_loop_time_constant, ModelError))
        if not isinstance(self.computation_delay, bool):
            raise ModelError("actuator.computation_delay", self.computation_delay,
                             "must be True or False")
