"""The zero-phase Butterworth low-pass of the learners, compiled.

:func:`zero_phase_lowpass` is ``scipy.signal.sosfiltfilt(butter(order, cutoff, fs,
output="sos"), x, axis=0)`` with scipy's defaults (odd extension of ``3 (2 sections + 1
- zero taps)`` samples at each end, the steady-state initial conditions of
``sosfilt_zi`` scaled by the first sample of each pass): the same operations in the
same order, so the same bits (tested against scipy over random designs and signals).
A learning update filters three signals of a few thousand samples; scipy's per-call
set-up (validation, padding, the initial conditions) cost 4x the filtering itself
(451 against 110 us, measured).
"""

from __future__ import annotations

import functools

import numba
import numpy as np
import scipy.signal

from ..errors import LearningError


@functools.lru_cache(maxsize=64)
def _design(order: int, cutoff: float, sample_rate: float):
    """(sos, zi, edge) of the Butterworth low-pass, read-only."""
    sos = scipy.signal.butter(order, cutoff, fs=sample_rate, output="sos")
    zi = scipy.signal.sosfilt_zi(sos)
    # scipy's default pad length: 3 times the taps, less the sections' zero taps
    taps = 2 * sos.shape[0] + 1 - min(int(np.sum(sos[:, 2] == 0)), int(np.sum(sos[:, 5] == 0)))
    for table in (sos, zi):
        table.setflags(write=False)
    return sos, zi, 3 * taps


def zero_phase_lowpass(order: int, cutoff: float, sample_rate: float,
                       x: np.ndarray) -> np.ndarray:
    """``x (n,)`` or ``(n, k)`` low-passed forwards and backwards along its first axis,
    bit for bit ``scipy.signal.sosfiltfilt`` of the same design (see the module)."""
    sos, zi, edge = _design(int(order), float(cutoff), float(sample_rate))
    x = np.asarray(x, dtype=float)
    columns = x.reshape(x.shape[0], -1)
    if columns.shape[0] <= edge:
        raise LearningError("x", f"{columns.shape[0]} samples",
                            f"must be more than the filter's padding ({edge} samples)")
    return _filter_forwards_backwards(sos, zi, np.ascontiguousarray(columns),
                                      edge).reshape(x.shape)


@numba.njit(cache=True, error_model="numpy")
def _filter_in_place(sos, signal, state):
    # direct form II transposed, each sample through the sections in turn
    for k in range(signal.shape[0]):
        x = signal[k]
        for s in range(sos.shape[0]):
            y = sos[s, 0] * x + state[s, 0]
            state[s, 0] = sos[s, 1] * x - sos[s, 4] * y + state[s, 1]
            state[s, 1] = sos[s, 2] * x - sos[s, 5] * y
            x = y
        signal[k] = x


@numba.njit(cache=True, error_model="numpy")
def _filter_forwards_backwards(sos, zi, x, edge):
    n, m = x.shape
    out = np.empty((n, m))
    extended = np.empty(n + 2 * edge)
    backwards = np.empty(n + 2 * edge)
    state = np.empty(zi.shape)
    for c in range(m):
        # odd extension: the signal mirrored through its end points
        first, last = x[0, c], x[n - 1, c]
        for i in range(edge):
            extended[i] = 2 * first - x[edge - i, c]
        for i in range(n):
            extended[edge + i] = x[i, c]
        for i in range(edge):
            extended[edge + n + i] = 2 * last - x[n - 2 - i, c]
        start = extended[0]
        for s in range(zi.shape[0]):
            state[s, 0] = zi[s, 0] * start
            state[s, 1] = zi[s, 1] * start
        _filter_in_place(sos, extended, state)
        for i in range(extended.shape[0]):
            backwards[i] = extended[extended.shape[0] - 1 - i]
        start = backwards[0]
        for s in range(zi.shape[0]):
            state[s, 0] = zi[s, 0] * start
            state[s, 1] = zi[s, 1] * start
        _filter_in_place(sos, backwards, state)
        for i in range(n):
            out[i, c] = backwards[backwards.shape[0] - 1 - edge - i]
    return out
