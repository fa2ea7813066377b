"""Friction on the motor mass.

The paper blames "unmodelled nonlinear dynamics such as dry friction" for the vibration
that remains after tuning; eq. (1) has no friction term, so all of it defaults to zero.
"""

from __future__ import annotations

from ..boundary import checked, checked_fields

from dataclasses import dataclass

from ..errors import ModelError
from ..validation import non_negative


@checked_fields(ModelError)
@dataclass(frozen=True)
class MotorFriction:
    """Coulomb, viscous and static friction acting on mass 1 (the motor side).

    Attributes:
        coulomb: sliding friction force magnitude ``F_c`` [N].
        viscous: viscous coefficient ``F_v`` [N s/m].
        static: break-away force ``F_s >= F_c`` [N]; ``None`` means ``F_s = F_c``
            (no stiction peak). While the motor mass is at rest it stays there as long as
            the net force of motor and chain on it is at most ``F_s``.
    """

    coulomb: float = 0.0
    viscous: float = 0.0
    static: float | None = None

    def __post_init__(self) -> None:
        coulomb = non_negative("friction.coulomb", self.coulomb, ModelError)
        viscous = non_negative("friction.viscous", self.viscous, ModelError)
        static = coulomb if self.static is None else non_negative(
            "friction.static", self.static, ModelError)
        if static < coulomb:
            raise ModelError("friction.static", static,
                             f"must be >= friction.coulomb = {coulomb} N")
        object.__setattr__(self, "coulomb", coulomb)
        object.__setattr__(self, "viscous", viscous)
        object.__setattr__(self, "static", static)

    @property
    def has_dry_friction(self) -> bool:
        return self.coulomb > 0.0 or (self.static or 0.0) > 0.0
