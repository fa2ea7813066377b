"""The matrix exponential, compiled: Pade 13 with scaling and squaring.

Used where matrices are exponentiated in numbers that Python's per-call overhead would
dominate: the simulator's tables under a parameter map (sample by sample, inside the
compiled kernel) and the sampled plants of the stability check (a few hundred small
matrices per learning update; scipy's batched ``expm`` costs 12 us a matrix there
against 3.4 us, measured).
"""

from __future__ import annotations

import math

import numba
import numpy as np

# Pade 13 of Higham (2005), "The scaling and squaring method for the matrix exponential
# revisited", SIAM J. Matrix Anal. Appl. 26(4), Table 2.3 and eq. (2.3).
PADE13 = np.array([64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
                   1187353796428800.0, 129060195264000.0, 10559470521600.0, 670442572800.0,
                   33522128640.0, 1323241920.0, 40840800.0, 960960.0, 16380.0, 182.0, 1.0])
THETA13 = 5.371920351148152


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
    result = np.ascontiguousarray(np.linalg.solve(v - u, v + u))
    for _ in range(squarings):
        result = result @ result
    return result


@numba.njit(cache=True, error_model="numpy")
def expm_stack(stack):
    """exp of every matrix of ``stack (P, n, n)``, each exactly as :func:`expm` alone."""
    out = np.empty_like(stack)
    for p in range(stack.shape[0]):
        out[p] = expm(stack[p])
    return out
