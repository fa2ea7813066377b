"""The sampled closed loop as a matrix: what the simulator's frictionless, noiseless loop
does, ``w+ = A_cl w``, with the state w = (plant state[, drive states], previous encoder
reading[, filtered velocity, velocity integral]). Its eigenvalues tell which mode rings
under a controller; :mod:`cmmsd.control.loops` builds it and measures its margins."""

from __future__ import annotations

from ..boundary import checked, checked_fields
from ..errors import ControlError

import numpy as np

from ..model import Actuator, Chain
from .acceleration_feedback import AccelerationFeedback
from .cascade import CascadeController
from .loops import closed_loop_matrix, loop_at_force

__all__ = ["closed_loop_matrix", "feedforward_loop"]


@checked(ControlError)
def feedforward_loop(chain: Chain, controller: AccelerationFeedback | CascadeController,
                     period: float, actuator: Actuator = Actuator()
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A_cl, b_ff, c_e)``: the sampled loop, how a feed-forward force added to the
    command enters its state, and the row giving the tracking error ``e = x^d - x_1``
    (with the reference at rest) from the state."""
    loop = loop_at_force(chain, controller, period, actuator)
    closed = loop.a - loop.b @ loop.c
    error = np.zeros(closed.shape[0])
    error[0] = -1.0
    return closed, loop.b[:, 0].copy(), error
