"""Compiled helpers of the learners' screening of raw samples (spikes, stuck sensors).

Each is a numpy/scipy call written out for 1-D signals of a trial's length, where the
library's per-call set-up costs more than the work (measured: ``scipy.signal.medfilt``
of 2,500 samples 79 us, ``np.convolve`` with a 50-sample window 40 us a call). The
results are the library's exactly: a median is a selection (no arithmetic), and the
window counts of 0/1 flags are small integers, exact in any order (tested against
scipy and numpy).
"""

from __future__ import annotations

import numba
import numpy as np
import scipy.signal


def median_filter(x: np.ndarray, size: int) -> np.ndarray:
    """``scipy.signal.medfilt(x, size)`` of a finite 1-D signal (odd ``size``; zeros
    beyond the ends, as scipy pads). A signal with NaN or inf goes to scipy itself,
    whose ordering of them this does not reproduce."""
    x = np.asarray(x, dtype=float)
    if size % 2 != 1 or size > x.shape[0] or not np.all(np.isfinite(x)):
        return scipy.signal.medfilt(x, size)
    return _median_filter(x, size)


def window_counts(flags: np.ndarray, window: int) -> np.ndarray:
    """``np.convolve(flags, np.ones(window), mode="same")`` of 0/1 ``flags``: how many
    are set in the window ``[i - window // 2, i + (window - 1) // 2]`` around each i."""
    flags = np.asarray(flags)
    if window > flags.shape[0]:
        return np.convolve(flags.astype(float), np.ones(window), mode="same")
    return _window_counts(flags.astype(np.int64), window)


@numba.njit(cache=True)
def _median_filter(x, size):
    # the window kept sorted as it slides: the sample leaving it taken out, the one
    # entering put in its place (a few moves a sample instead of a sort)
    n = x.shape[0]
    half = size // 2
    out = np.empty(n)
    window = np.empty(size)
    for j in range(size):  # the first window, sorted: zeros (the padding), x[0..half]
        k = j - half
        _insert(window, j, x[k] if 0 <= k < n else 0.0)
    out[0] = window[half]
    for i in range(1, n):
        leaving = x[i - half - 1] if i - half - 1 >= 0 else 0.0
        entering = x[i + half] if i + half < n else 0.0
        m = 0
        while m < size - 1 and window[m] != leaving:
            m += 1
        for k in range(m, size - 1):  # close the gap
            window[k] = window[k + 1]
        _insert(window, size - 1, entering)
        out[i] = window[half]
    return out


@numba.njit(cache=True, inline="always")
def _insert(window, last, value):
    """Put value into the sorted window[:last] (its slot ``last`` free)."""
    m = last
    while m > 0 and window[m - 1] > value:
        window[m] = window[m - 1]
        m -= 1
    window[m] = value


@numba.njit(cache=True)
def _window_counts(flags, window):
    n = flags.shape[0]
    before, after = window // 2, (window - 1) // 2
    out = np.empty(n)
    count = 0
    for k in range(min(after, n - 1) + 1):
        count += flags[k]
    for i in range(n):
        out[i] = count
        # slide: the sample entering at i + 1 + after, the one leaving at i - before
        if i + 1 + after < n:
            count += flags[i + 1 + after]
        if i - before >= 0:
            count -= flags[i - before]
    return out
