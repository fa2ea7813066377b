"""Exact zero-order-hold discretisation.

``x <- Ad x + Bd u`` is exact for an input held over the period, from the matrix
exponential of the augmented matrix ``[[A, B], [0, 0]]`` (Van Loan's identity).
"""

from __future__ import annotations

from ..boundary import checked, checked_fields

import numpy as np

from ..errors import SimulationError
from ..validation import positive
from .exponential import expm_stack


@checked(SimulationError)
def zoh(a: np.ndarray, b: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(Ad, Bd)`` of ``x' = A x + B u`` with ``u`` held for ``period`` [s].

    ``a (..., n, n)`` and ``b (..., n, m)`` may carry leading batch axes: every system
    of the stack is discretised in one compiled call (:mod:`cmmsd.model.exponential`),
    each exactly as it would be alone."""
    period = positive("period", period, SimulationError)
    try:
        a = np.asarray(a, dtype=float)
        b = np.asarray(b, dtype=float)
    except (TypeError, ValueError, OverflowError) as problem:
        raise SimulationError("(a, b)", "arrays", f"must be arrays of numbers ({problem})") \
            from None
    if a.ndim < 2:
        a = np.atleast_2d(a)
    if a.shape[-1] != a.shape[-2] or a.shape[-1] == 0:
        raise SimulationError("a", f"shape {a.shape}", "must be square matrices (..., n, n)")
    batch, n = a.shape[:-2], a.shape[-1]
    if b.size == 0 or b.size % (n * max(1, int(np.prod(batch)))) != 0:
        raise SimulationError("b", f"shape {b.shape}", f"must be (..., {n}, m), m >= 1")
    b = b.reshape(batch + (n, -1))
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise SimulationError("(a, b)", "non-finite entries", "must be finite")
    m = b.shape[-1]
    augmented = np.zeros(batch + (n + m, n + m))
    augmented[..., :n, :n] = a
    augmented[..., :n, n:] = b
    stack = np.ascontiguousarray((augmented * period).reshape((-1, n + m, n + m)))
    exponential = expm_stack(stack).reshape(batch + (n + m, n + m))
    if not np.all(np.isfinite(exponential)):
        raise SimulationError("period", period, "is too long for these dynamics: the "
                              "exponential of A Ts overflows")
    return exponential[..., :n, :n], exponential[..., :n, n:]
