"""Acceleration feedback, eq. (2) and Theorem 1.

``u = sum_{i>=2} m_i a_i + m_1 a_1^d + k_1 e' + k_2 e`` with ``e = x_1^d - x_1``.
With the true masses, summing the rows of eq. (1) gives the error dynamics
``m_1 e'' + k_1 e' + k_2 e = (disturbances)``: the motor is decoupled from the chain,
whatever its springs and dampers. (The paper's proof writes ``m_1 e'``; the second
derivative is meant. Its k_1, k_2 are PD gains, not spring stiffnesses.)
"""

from __future__ import annotations

from ..boundary import checked, checked_fields

from dataclasses import dataclass

import numpy as np

from ..errors import ControlError
from ..validation import float_tuple, finite_float, positive


@checked_fields(ControlError)
@dataclass(frozen=True)
class AccelerationFeedback:
    """Controller (2) with the masses it believes in and its PD gains.

    Attributes:
        masses: estimated modal masses ``m_1 .. m_N`` [kg] used by the law.
        derivative_gain: ``k_1`` [N s/m].
        proportional_gain: ``k_2`` [N/m].

    ``m_1 s^2 + k_1 s + k_2`` must be Hurwitz; for a second-order polynomial with
    ``m_1 > 0`` that is ``k_1 > 0`` and ``k_2 > 0``.
    """

    masses: tuple[float, ...]
    derivative_gain: float
    proportional_gain: float

    def __post_init__(self) -> None:
        masses = float_tuple("masses", self.masses, ControlError, min_length=1)
        for i, m in enumerate(masses):
            if m <= 0.0:
                raise ControlError(f"masses[{i}]", m, "must be > 0 kg")
        k1 = finite_float("derivative_gain", self.derivative_gain, ControlError)
        k2 = finite_float("proportional_gain", self.proportional_gain, ControlError)
        if not (k1 > 0.0 and k2 > 0.0):
            raise ControlError(
                "(derivative_gain, proportional_gain)", (k1, k2),
                f"m_1 s^2 + k_1 s + k_2 with m_1 = {masses[0]} kg is not Hurwitz; "
                "both gains must be > 0")
        object.__setattr__(self, "masses", masses)
        object.__setattr__(self, "derivative_gain", k1)
        object.__setattr__(self, "proportional_gain", k2)

    @classmethod
    def from_bandwidth(cls, masses: tuple[float, ...] | np.ndarray, bandwidth: float,
                       damping_ratio: float = 1.0) -> "AccelerationFeedback":
        """Place the roots of ``m_1 s^2 + k_1 s + k_2`` at natural frequency ``bandwidth``
        [rad/s] with ``damping_ratio``, using the estimated ``m_1``:
        ``k_1 = 2 zeta w m_1``, ``k_2 = w^2 m_1``. Theorem 1 asks for a bandwidth below the
        noise and the neglected modes."""
        masses = float_tuple("masses", masses.tolist() if isinstance(masses, np.ndarray)
                             and masses.ndim == 1 else masses, ControlError, min_length=1)
        w = positive("bandwidth", bandwidth, ControlError)
        zeta = positive("damping_ratio", damping_ratio, ControlError)
        m1 = masses[0]
        if m1 <= 0.0:
            raise ControlError("masses[0]", m1, "must be > 0 kg")
        return cls(masses=masses, derivative_gain=2.0 * zeta * w * m1,
                   proportional_gain=w * w * m1)

    def error_polynomial(self) -> np.ndarray:
        """Coefficients of ``m_1 s^2 + k_1 s + k_2`` (highest power first)."""
        return np.array([self.masses[0], self.derivative_gain, self.proportional_gain])

    def kernel_parameters(self) -> np.ndarray:
        """Flat parameters for the compiled loop: ``[k_1, k_2, m_1 .. m_N]``."""
        return np.array([self.derivative_gain, self.proportional_gain, *self.masses])
