"""What is measured on a trial: settling (rise and cycle) times and overshoot.

The paper's definitions (Section V): the rise time is when the motor position stays
within 0.2 mm of its reference from then on; the cycle time is when the load stays
within 2 mm. "Its reference" is the final reference position (the target).
"""

from __future__ import annotations

from ..boundary import checked

import math

import numpy as np

from ..errors import ParameterError
from ..validation import finite_array, finite_float, positive

RISE_TOLERANCE = 0.2e-3  # [m]
CYCLE_TOLERANCE = 2e-3  # [m]


@checked(ParameterError)
def settling_time(time: np.ndarray, signal: np.ndarray, target: float, tolerance: float) -> float:
    """The time [s] from which ``|signal - target| <= tolerance`` holds to the end of the
    record, with the last crossing located by linear interpolation between samples.
    ``inf`` when the signal is outside the band at the last sample."""
    tol = positive("tolerance", tolerance, ParameterError)
    target = finite_float("target", target, ParameterError)
    t = finite_array("time", time, ParameterError, shape=(None,))
    if t.size == 0:
        raise ParameterError("time", "empty", "must hold at least one sample")
    if np.any(np.diff(t) <= 0):
        raise ParameterError("time", "(array)", "must increase")
    signal = finite_array("signal", signal, ParameterError, shape=(t.size,))
    deviation = np.abs(signal - target)
    outside = np.flatnonzero(deviation > tol)
    if outside.size == 0:
        return float(t[0])
    last = int(outside[-1])
    if last == t.size - 1:
        return math.inf
    d0, d1 = deviation[last], deviation[last + 1]
    fraction = (d0 - tol) / (d0 - d1) if d0 != d1 else 1.0
    return float(t[last] + fraction * (t[last + 1] - t[last]))


@checked(ParameterError)
def overshoot(signal: np.ndarray, start: float, target: float) -> float:
    """Largest excursion beyond ``target`` in the direction of the move [m] (>= 0)."""
    start = finite_float("start", start, ParameterError)
    target = finite_float("target", target, ParameterError)
    signal = finite_array("signal", signal, ParameterError, shape=(None,))
    if signal.size == 0:
        raise ParameterError("signal", "empty", "must hold at least one sample")
    direction = 1.0 if target >= start else -1.0
    return float(max(0.0, np.max(direction * (np.asarray(signal) - target))))
