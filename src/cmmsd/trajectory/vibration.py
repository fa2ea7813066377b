"""The paper's vibration rules (Section IV).

Eq. (5): a jerk-limited acceleration step of height A and ramp time A/J, applied to an
oscillator of angular frequency omega_m, leaves a vibration of amplitude
``A / omega_m^2 * |sinc(pi (A/J) / T_m)|`` with the unnormalised sinc (sin x / x).
numpy's sinc is the normalised one, so the same value is ``np.sinc((A/J) / T_m)``.
Eq. (6): the smallest jerk at which that amplitude vanishes, ``J = A / T_m``.
"""

from __future__ import annotations

from ..boundary import checked, checked_fields

import math

import numpy as np

from ..errors import PlanningError
from ..validation import positive, positive_or_inf, real_array


@checked(PlanningError)
def mode_period(omega_m: float) -> float:
    """``T_m = 2 pi / omega_m`` [s]."""
    return 2.0 * math.pi / positive("omega_m", omega_m, PlanningError)


@checked(PlanningError)
def residual_vibration_amplitude(a_max: float, jerk: float | np.ndarray, omega_m: float) -> np.ndarray:
    """Eq. (5): vibration amplitude [m] left by an acceleration step of height ``a_max``
    [m/s^2] with jerk ``jerk`` [m/s^3] (inf: a pure step) on a mode of ``omega_m`` [rad/s]."""
    a = positive("a_max", a_max, PlanningError)
    period = mode_period(omega_m)
    j = real_array("jerk", jerk, PlanningError)
    if np.any(~(j > 0)):
        raise PlanningError("jerk", jerk, "must be > 0 (inf allowed)")
    ramp_time = a / j  # 0 for an infinite jerk
    return a / (omega_m * omega_m) * np.abs(np.sinc(ramp_time / period))


@checked(PlanningError)
def jerk_for_mode(a_max: float, omega_m: float) -> float:
    """Eq. (6): ``J = A / T_m`` [m/s^3], the first zero of eq. (5)."""
    a = positive("a_max", a_max, PlanningError)
    return a / mode_period(omega_m)


def jerk_limited_ramp_time(a_max: float, jerk: float) -> float:
    """Duration ``A/J`` of the acceleration ramp [s] (0 for infinite jerk)."""
    return positive("a_max", a_max, PlanningError) / positive_or_inf("jerk", jerk, PlanningError)
