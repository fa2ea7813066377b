"""Exact zero-order-hold discretisation.

``x <- Ad x + Bd u`` is exact for an input held over the period, from the matrix
exponential of the augmented matrix ``[[A, B], [0, 0]]`` (Van Loan's identity).
"""

from __future__ import annotations

import numpy as np

from ..errors import SimulationError
from ..validation import positive
from .exponential import expm_stack


def zoh(a: np.ndarray, b: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(Ad, Bd)`` of ``x' = A x + B u`` with ``u`` held for ``period`` [s].

    ``a (..., n, n)`` and ``b (..., n, m)`` may carry leading batch axes: every system
    of the stack is discretised in one compiled call (:mod:`cmmsd.model.exponential`),
    each exactly as it would be alone."""
    period = positive("period", period, SimulationError)
    a = np.asarray(a, dtype=float)
    if a.ndim < 2:
        a = np.atleast_2d(a)
    batch, n = a.shape[:-2], a.shape[-1]
    b = np.asarray(b, dtype=float).reshape(batch + (n, -1))
    m = b.shape[-1]
    augmented = np.zeros(batch + (n + m, n + m))
    augmented[..., :n, :n] = a
    augmented[..., :n, n:] = b
    stack = np.ascontiguousarray((augmented * period).reshape((-1, n + m, n + m)))
    exponential = expm_stack(stack).reshape(batch + (n + m, n + m))
    return exponential[..., :n, :n], exponential[..., :n, n:]
