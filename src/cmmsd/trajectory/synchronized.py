"""Multi-axis moves that start and finish together.

Each axis's time-optimal profile is planned alone; the slowest sets the duration T, and
every other axis runs its own profile stretched in time by ``s = T / T_i``
(:meth:`Move.stretched`): the same as planning it with the limits ``v/s, a/s^2, j/s^3``,
time-optimal for those limits, ending at T. Straight
lines in the workspace follow when every axis has the same profile shape; otherwise the
axes are only time-synchronised, as in most Cartesian controllers.
"""

from __future__ import annotations

from ..boundary import checked, checked_fields

import numpy as np

from ..errors import PlanningError
from ..validation import finite_array
from .move import Move, plan_move


@checked(PlanningError)
def plan_synchronized(start: np.ndarray, target: np.ndarray, v_max: np.ndarray,
                      a_max: np.ndarray, j_max: np.ndarray) -> list[Move | None]:
    """One move per axis from ``start`` to ``target`` [m], all lasting the same time.

    Args: arrays of one entry per axis; limits in m/s, m/s^2, m/s^3 (``inf`` jerk allowed).
    Returns: a Move per axis, or None for an axis that does not move.
    """
    start = finite_array("start", start, PlanningError, shape=(None,))
    if start.size == 0 or start.size > 64:
        raise PlanningError("start", start.tolist(), "must give 1 to 64 axes")
    target = finite_array("target", target, PlanningError, shape=(start.size,))
    limits = []
    for name, value in (("v_max", v_max), ("a_max", a_max), ("j_max", j_max)):
        try:
            array = np.asarray(value, dtype=float)
        except (TypeError, ValueError, OverflowError):
            raise PlanningError(name, value, "must be numbers, one per axis") from None
        if array.shape not in ((), (start.size,)):
            raise PlanningError(name, f"shape {array.shape}",
                                f"must be one number or one per axis ({start.size})")
        limits.append(np.broadcast_to(array, start.shape))
    alone = []
    for axis in range(start.size):
        distance = target[axis] - start[axis]
        alone.append(None if distance == 0.0 else plan_move(
            distance, limits[0][axis], limits[1][axis], limits[2][axis], start=start[axis]))
    durations = [m.duration for m in alone if m is not None]
    if not durations:
        return [None] * start.size
    total = max(durations)
    moves: list[Move | None] = []
    for move in alone:
        if move is None or move.duration == total:
            moves.append(move)
            continue
        moves.append(move.stretched(total / move.duration))
    return moves
