"""A sequence of rest-to-rest moves, such as a pick-and-place cycle."""

from __future__ import annotations

from ..boundary import checked, checked_fields

from dataclasses import dataclass

import numpy as np

from ..errors import PlanningError
from ..validation import finite_float, non_negative
from .move import Move


@checked_fields(PlanningError)
@dataclass(frozen=True)
class Path:
    """Moves run one after another, each from the previous target, with dwells.

    Attributes:
        moves: the moves in order; each must start where the previous one ends.
        start_times: when each move starts [s], non-decreasing, each at or after the
            previous move's end (the axis rests in between).
    """

    moves: tuple[Move, ...]
    start_times: tuple[float, ...]

    def __post_init__(self) -> None:
        moves = tuple(self.moves)
        times = tuple(finite_float(f"start_times[{i}]", t, PlanningError)
                      for i, t in enumerate(self.start_times))
        if not moves:
            raise PlanningError("moves", moves, "must hold at least one move")
        if len(times) != len(moves):
            raise PlanningError("start_times", times, f"must have one entry per move ({len(moves)})")
        non_negative("start_times[0]", times[0], PlanningError)
        for i in range(1, len(moves)):
            if abs(moves[i].start - moves[i - 1].target) > 1e-12 * max(1.0, abs(moves[i].start)):
                raise PlanningError(f"moves[{i}].start", moves[i].start,
                                    f"must equal the previous target {moves[i - 1].target}")
            earliest = times[i - 1] + moves[i - 1].duration
            if times[i] < earliest - 1e-12:
                raise PlanningError(f"start_times[{i}]", times[i],
                                    f"must be >= the end of the previous move ({earliest})")
        object.__setattr__(self, "moves", moves)
        object.__setattr__(self, "start_times", times)

    @classmethod
    def sequence(cls, moves: list[Move], dwell: float = 0.0, start_time: float = 0.0) -> "Path":
        """The moves back to back, with ``dwell`` [s] of rest between them."""
        dwell = non_negative("dwell", dwell, PlanningError)
        times, t = [], start_time
        for move in moves:
            times.append(t)
            t += move.duration + dwell
        return cls(tuple(moves), tuple(times))

    @property
    def start(self) -> float:
        return self.moves[0].start

    @property
    def target(self) -> float:
        return self.moves[-1].target

    @property
    def duration(self) -> float:
        """End of the last move [s] (from t = 0)."""
        return self.start_times[-1] + self.moves[-1].duration

    def segments(self) -> np.ndarray:
        rows = [np.array([[0.0, self.start, 0.0, 0.0, 0.0]])]
        rows += [move.segments(t) for move, t in zip(self.moves, self.start_times)]
        table = np.vstack(rows)
        return table[np.argsort(table[:, 0], kind="stable")]

    def at(self, times: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration at ``times`` [s]."""
        t = np.atleast_1d(np.asarray(times, dtype=float))
        p = np.full(t.shape, self.start)
        v = np.zeros(t.shape)
        a = np.zeros(t.shape)
        for move, t0 in zip(self.moves, self.start_times):
            after = t >= t0
            pm, vm, am, _ = move.at(t[after] - t0)
            p[after], v[after], a[after] = pm, vm, am
        return p, v, a
