"""The learned friction as a feed-forward force (``cmmsd export --friction-ff``).

A learning session with friction terms estimates, with the masses, the motor force's
viscous, Coulomb and offset terms (``F = m a + b v + c sign(v) + f_0``). Fed forward
from the reference, they are the force the motor needs beyond the inertia:

    u_ff(t_k) = b v^d(t_k) + c sign(v^d(t_k)) + f_0

computed from the reference velocity only, so it adds no feedback: the loop, its
margins and its spectral radius are the controller's without it. Where the reference
rests, ``sign(0) = 0``: no Coulomb term at standstill (a term there would push against
static friction with nothing moving it back).

The exported C and ST add these operations, in this order, to the acceleration
feedback's command before the supervision (clip, non-finite hold), as ``cmmsd.simulate``
adds its ``feedforward`` array: a simulated trial with :meth:`FrictionFeedforward.force`
of the reference's velocities is the exported code's, bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..boundary import checked_fields
from ..errors import ControlError


@checked_fields(ControlError)
@dataclass(frozen=True)
class FrictionFeedforward:
    """The friction feed-forward's terms.

    Attributes:
        viscous: b [N s/m].
        coulomb: c [N].
        offset: f_0 [N], the force the motor holds at rest (a bias, gravity on a tilted
            axis).
    """

    viscous: float = 0.0
    coulomb: float = 0.0
    offset: float = 0.0

    def __post_init__(self) -> None:
        for name in ("viscous", "coulomb", "offset"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise ControlError(name, value, "must be a finite number [N s/m or N]")
            object.__setattr__(self, name, float(value))

    @classmethod
    def from_learned(cls, parameters: dict) -> "FrictionFeedforward":
        """From a session's learned ``parameters`` (``viscous``, ``coulomb``, ``offset``)."""
        missing = [name for name in ("viscous", "coulomb", "offset") if name not in parameters]
        if missing:
            raise ControlError("parameters", sorted(parameters), "must hold the learned "
                               f"friction terms ({', '.join(missing)} missing: a session "
                               "that learns friction terms)")
        return cls(parameters["viscous"], parameters["coulomb"], parameters["offset"])

    def force(self, reference_velocity) -> np.ndarray:
        """The feed-forward force [N] at the reference velocities [m/s] (the exported
        code's operations, in its order)."""
        v = np.asarray(reference_velocity, dtype=float)
        return self.viscous * v + self.coulomb * np.sign(v) + self.offset


def reference_velocities(segments: np.ndarray, n_samples: int, period: float) -> np.ndarray:
    """The reference velocity v^d(t_k), t_k = k Ts, of a move's segment table, evaluated
    as the simulator's kernel and the exported code evaluate it."""
    from ..sim.kernels import reference_module

    reference_at = reference_module().reference_at
    table = np.ascontiguousarray(segments, dtype=float)
    velocities = np.empty(n_samples)
    segment = 0
    for k in range(n_samples):
        segment, _, velocities[k], _ = reference_at(table, segment, k * period)
    return velocities
