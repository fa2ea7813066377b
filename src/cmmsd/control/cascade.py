"""The industrial baseline: cascaded P position and PI velocity loops.

``v_cmd = k_p (x^d - x_1) + c_v v^d`` (velocity feed-forward when ``c_v = 1``), then
``u = K_v e_v + (K_v / T_i) * integral(e_v) + m_ff a^d`` with ``e_v = v_cmd - v_f``,
``v_f`` the encoder's backward-difference velocity, optionally through a first-order
filter, and ``m_ff a^d`` the acceleration (inertia) feed-forward. Only the motor encoder
is used, as in the paper's comparison (k_p = 14 1/s). The paper's P-PI is read literally
with no feed-forward at all; which feed-forward a baseline has decides most of the
paper's timing claims, so each baseline states it (``cmmsd.control.baselines``).

The velocity PI has two tuning rules here. :meth:`CascadeController.symmetric_optimum`
(Kessler): the plant is the rigid-body mass ``m`` behind the loop's small lag
``T_sigma``, and with the ratio ``a = 2``: ``K_v = m / (a T_sigma)``,
``T_i = a^2 T_sigma``, a crossover ``1 / (a T_sigma)`` and 37 degrees of phase margin
on that model. On a flexible plant with a real drive that rule can leave too little
margin; :func:`cmmsd.control.baselines.tune_for_margins` is the rule a commissioning
engineer would accept, measured on the sampled loop.
"""

from __future__ import annotations

from ..boundary import checked, checked_fields

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ControlError
from ..validation import non_negative, positive


@checked_fields(ControlError)
@dataclass(frozen=True)
class CascadeController:
    """P position loop around a PI velocity loop.

    Attributes:
        position_gain: ``k_p`` [1/s].
        velocity_gain: ``K_v`` [N s/m].
        integral_time: ``T_i`` [s] of the velocity PI.
        velocity_feedforward: add the reference velocity to the velocity command.
        acceleration_feedforward: ``m_ff`` [kg]: add ``m_ff a^d`` to the force command
            (0: none; a drive is commissioned with the rigid-body mass).
        velocity_filter: time constant [s] of a first-order filter on the encoder's
            velocity (0: none), discretised exactly (``alpha = 1 - exp(-Ts / T_f)``).
    """

    position_gain: float
    velocity_gain: float
    integral_time: float
    velocity_feedforward: bool = True
    acceleration_feedforward: float = 0.0
    velocity_filter: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_gain",
                           positive("position_gain", self.position_gain, ControlError))
        object.__setattr__(self, "velocity_gain",
                           positive("velocity_gain", self.velocity_gain, ControlError))
        object.__setattr__(self, "integral_time",
                           positive("integral_time", self.integral_time, ControlError))
        if not isinstance(self.velocity_feedforward, bool):
            raise ControlError("velocity_feedforward", self.velocity_feedforward,
                               "must be True or False")
        object.__setattr__(self, "acceleration_feedforward", non_negative(
            "acceleration_feedforward", self.acceleration_feedforward, ControlError))
        object.__setattr__(self, "velocity_filter", non_negative(
            "velocity_filter", self.velocity_filter, ControlError))

    @classmethod
    def symmetric_optimum(cls, rigid_mass: float, sample_period: float,
                          position_gain: float = 14.0, ratio: float = 2.0,
                          small_time_constant: float | None = None) -> "CascadeController":
        """Tune the velocity PI by the symmetric optimum for a rigid mass [kg] sampled
        every ``sample_period`` [s]; ``position_gain`` [1/s] is the paper's 14.
        ``small_time_constant`` is T_sigma [s], by default 1.5 sample periods; a drive
        with a velocity filter or a slower current loop has a larger one. Velocity
        feed-forward, nothing else."""
        m = positive("rigid_mass", rigid_mass, ControlError)
        ts = positive("sample_period", sample_period, ControlError)
        a = positive("ratio", ratio, ControlError)
        if a <= 1.0:
            raise ControlError("ratio", a, "must be > 1 for a positive phase margin")
        t_sigma = 1.5 * ts if small_time_constant is None else positive(
            "small_time_constant", small_time_constant, ControlError)
        return cls(position_gain=position_gain, velocity_gain=m / (a * t_sigma),
                   integral_time=a * a * t_sigma)

    def filter_coefficient(self, period: float) -> float:
        """``alpha`` of the velocity filter ``v_f <- v_f + alpha (v - v_f)`` (1: none)."""
        if self.velocity_filter == 0.0:
            return 1.0
        return -math.expm1(-period / self.velocity_filter)

    def kernel_parameters(self) -> np.ndarray:
        """Flat parameters for the compiled loop:
        ``[k_p, K_v, K_v / T_i, c_v, m_ff, T_f]``."""
        return np.array([self.position_gain, self.velocity_gain,
                         self.velocity_gain / self.integral_time,
                         1.0 if self.velocity_feedforward else 0.0,
                         self.acceleration_feedforward, self.velocity_filter])
