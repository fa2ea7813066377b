"""The behaviours of drive code around a control law, shared by the simulator and the
exported code (``cmmsd export``) so that a simulated trial stays the truth of what runs.

Every sample, whatever the controller:

1. **Start check** (sample 0): the encoder must read within ``start_tolerance`` of the
   move's start; otherwise the controller refuses the move (status
   :data:`START_REFUSED`), commands 0 N for the whole trial and changes no state: a
   controller started 0.3 m away would otherwise command its full gain times the offset
   (788 N/mm with learned AF gains). A non-finite reading at sample 0 is refused too.
2. **Non-finite inputs** never reach the output: when the command computed from the
   sample's inputs (encoder, accelerometers, the controller's own states) is not finite,
   the sample's inputs are discarded (no state changes), the last valid command is held
   and :data:`NONFINITE_INPUT` is set. The next valid sample's backward differences span
   the samples since the last valid one (``(x_k - x_last) / ((1 + missed) Ts)``), so a
   lost reading does not kick the derivative term. After more than ``hold_samples``
   consecutive non-finite samples the controller commands 0 N and latches
   :data:`FAULT_LATCHED` until it is started again.
3. **Anti-windup** of the cascades' integral, by conditional integration (clamping):
   when the command is clipped at the force limit and the sample's integral increment
   has the sign of the unclipped command, the increment is undone. Where the command is
   never clipped the numbers are those of the plain PI, bit for bit.
4. The command is clipped to the force limit (:data:`SATURATED` is set the first time).

The status is a set of bits (``Trial.metrics["supervision"]``, the exported
``state.status``).

5. **A change of parameters** (a new parameter block, another exported set) is taken
   between two samples only at standstill: when the coming sample's reference is where
   the last one was and does not accelerate (:func:`change_allowed`); while the
   reference moves it is refused (:data:`CHANGE_REFUSED_MOVING`, the active parameters
   stay) unless asked for. A cascade's change is bumpless: its integral is rescaled so
   that the integral's force ``K_v / T_i * integral`` (the friction or load it holds) is
   the same under the new gains (:func:`bumpless_integral`); at standstill the rest of
   the command is the gains times errors of a few encoder counts. The simulator runs one
   controller per trial; the exported code's change is tested against these functions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..boundary import checked_fields
from ..errors import ControlError

START_REFUSED = 1    # the encoder was beyond start_tolerance of the move's start
NONFINITE_INPUT = 2  # a sample's command was not finite: held, its inputs discarded
FAULT_LATCHED = 4    # more than hold_samples non-finite samples in a row: 0 N until restart
SATURATED = 8        # the command was clipped at the force limit at least once

STATUS_BITS = {"start_refused": START_REFUSED, "nonfinite_input": NONFINITE_INPUT,
               "fault_latched": FAULT_LATCHED, "saturated": SATURATED}

MAX_HOLD_SAMPLES = 1_000_000

CHANGE_OK = 0
CHANGE_REFUSED_MOVING = 1  # the reference moves: the active parameters stay


def change_allowed(previous_reference: float, reference_position: float,
                   reference_acceleration: float, while_moving: bool = False) -> bool:
    """Whether a parameter change may be taken before the coming sample: at standstill
    (the reference where the previous sample's was, no acceleration), or when asked for
    while moving."""
    return bool(while_moving) or (reference_position == previous_reference
                                  and reference_acceleration == 0.0)


def bumpless_integral(integral: float, integral_gain: float, next_integral_gain: float) -> float:
    """The cascade integral under ``next_integral_gain`` [N/m] that gives the force
    ``integral_gain * integral`` of the active gains (the exported code's operations);
    0 under a new integral gain of 0."""
    return integral * (integral_gain / next_integral_gain) if next_integral_gain != 0 else 0.0


def status_names(status: float | int) -> tuple[str, ...]:
    """The names of the bits set in a supervision status (``()``: none)."""
    value = int(status)
    return tuple(name for name, bit in STATUS_BITS.items() if value & bit)


@checked_fields(ControlError)
@dataclass(frozen=True)
class Supervision:
    """The supervision rules a controller runs under (see the module's text).

    Attributes:
        start_tolerance: the largest distance [m] between the encoder and the move's
            start at sample 0 that the controller starts from (inf: no start check,
            the simulator's default, for trials from a chosen initial error).
        hold_samples: consecutive non-finite samples over which the last valid command
            is held before the controller commands 0 N and latches a fault.
    """

    start_tolerance: float = math.inf
    hold_samples: int = 5

    def __post_init__(self) -> None:
        tolerance = self.start_tolerance
        if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float)) \
                or math.isnan(tolerance) or tolerance <= 0.0:
            raise ControlError("start_tolerance", tolerance,
                               "must be a number of metres > 0 (inf: no start check)")
        object.__setattr__(self, "start_tolerance", float(tolerance))
        hold = self.hold_samples
        if isinstance(hold, bool) or not isinstance(hold, int) \
                or not 0 <= hold <= MAX_HOLD_SAMPLES:
            raise ControlError("hold_samples", hold,
                               f"must be an integer in [0, {MAX_HOLD_SAMPLES}]")

    @classmethod
    def for_drive(cls, start_tolerance: float = 1e-4, hold_samples: int = 5) -> "Supervision":
        """What ``cmmsd export`` writes by default: a 0.1 mm start check (with learned AF
        gains of 788 N/mm, a 79 N step at most) and 5 samples of hold."""
        return cls(start_tolerance, hold_samples)
