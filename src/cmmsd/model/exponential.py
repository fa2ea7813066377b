"""The matrix exponential, compiled: Pade 13 with scaling and squaring.

Used where matrices are exponentiated in numbers that Python's per-call overhead would
dominate: the simulator's tables under a parameter map (sample by sample, inside the
compiled kernel) and the sampled plants of the stability check (a few hundred small
matrices per learning update; scipy's batched ``expm`` costs 12 us a matrix there
against 3.4 us, measured).

The Pade quotient is solved by LAPACK's ``dgesv`` through the same entry point numba's
``np.linalg.solve`` calls (``numba_xgesv``), with the same column-major copies, so the
result is bit for bit the one ``np.linalg.solve`` gives inside numba (tested). Called
directly because ``np.linalg.solve``'s checks build their error messages from the
shapes, and compiling that string formatting was half of this module's cold compile
(about 7 of 16 s on a fresh install, measured).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba.extending import overload


def _solve_in_place(factors, solution):
    """LAPACK ``dgesv`` on the column-major buffers ``factors`` (overwritten by its LU
    factors) and ``solution`` (the right-hand sides, overwritten by the solution);
    returns LAPACK's status. Typed in numba only (:func:`_solve_in_place_typed`)."""
    raise NotImplementedError("compiled only")


@overload(_solve_in_place)
def _solve_in_place_typed(factors, solution):
    # resolved when a kernel is compiled, not at import (numba.np.linalg imports scipy,
    # which `from cmmsd import simulate` must not load; a cached kernel never gets here)
    from numba.np.linalg import F_INT_nptype, _LAPACK

    gesv = _LAPACK().numba_xgesv(numba.types.float64)  # what np.linalg.solve calls
    kind = ord("d")

    def implementation(factors, solution):
        n = factors.shape[0]
        pivots = np.empty(n, dtype=F_INT_nptype)
        return gesv(kind, n, solution.shape[0], factors.ctypes, n, pivots.ctypes,
                    solution.ctypes, n)
    return implementation


# Pade 13 of Higham (2005), "The scaling and squaring method for the matrix exponential
# revisited", SIAM J. Matrix Anal. Appl. 26(4), Table 2.3 and eq. (2.3).
PADE13 = np.array([64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
                   1187353796428800.0, 129060195264000.0, 10559470521600.0, 670442572800.0,
                   33522128640.0, 1323241920.0, 40840800.0, 960960.0, 16380.0, 182.0, 1.0])
THETA13 = 5.371920351148152


@numba.njit(cache=True, error_model="numpy")
def _solve(a, b):
    """``a^-1 b`` for square ``a, b (n, n)``, as numba's ``np.linalg.solve``: LAPACK
    ``dgesv`` on column-major copies (the C-order copies of the transposes)."""
    factors = np.ascontiguousarray(a.T)
    solution = np.ascontiguousarray(b.T)
    if _solve_in_place(factors, solution) != 0:
        # a fixed message: compiling a formatted one is the cost this function avoids
        raise ZeroDivisionError("the Pade denominator of expm is singular")
    return np.ascontiguousarray(solution.T)


@numba.njit(cache=True, error_model="numpy")
def expm(matrix):
    """exp(matrix) by Pade 13 with scaling and squaring."""
    n = matrix.shape[0]
    norm = 0.0
    for j in range(n):
        column = 0.0
        for i in range(n):
            column += abs(matrix[i, j])
        norm = max(norm, column)
    squarings = 0
    if norm > THETA13:
        squarings = int(math.ceil(math.log2(norm / THETA13)))
    a = np.ascontiguousarray(matrix) / 2.0**squarings
    identity = np.eye(n)
    a2 = a @ a
    a4 = a2 @ a2
    a6 = a4 @ a2
    u = a @ (a6 @ (PADE13[13] * a6 + PADE13[11] * a4 + PADE13[9] * a2)
             + PADE13[7] * a6 + PADE13[5] * a4 + PADE13[3] * a2 + PADE13[1] * identity)
    v = (a6 @ (PADE13[12] * a6 + PADE13[10] * a4 + PADE13[8] * a2)
         + PADE13[6] * a6 + PADE13[4] * a4 + PADE13[2] * a2 + PADE13[0] * identity)
    result = _solve(v - u, v + u)
    for _ in range(squarings):
        result = result @ result
    return result


@numba.njit(cache=True, error_model="numpy")
def expm_stack(stack):
    """exp of every matrix of ``stack (P, n, n)``, each exactly as :func:`expm` alone."""
    out = np.empty_like(stack)
    n = stack.shape[1]
    for p in range(stack.shape[0]):
        exponential = expm(stack[p])
        for i in range(n):  # element by element: no shape check (see the module)
            for j in range(n):
                out[p, i, j] = exponential[i, j]
    return out
