"""The learners' compiled screening helpers against scipy and numpy: the same values,
exactly, over random signals, window sizes and lengths (edges included)."""

from __future__ import annotations

import numpy as np
import scipy.signal
from hypothesis import given, settings, strategies as st

from cmmsd.learning.screening import median_filter, window_counts


@settings(max_examples=60)
@given(n=st.integers(1, 400), size=st.sampled_from([1, 3, 5, 9, 11, 51]),
       seed=st.integers(0, 2**31 - 1), ties=st.booleans())
def test_median_filter_is_scipys_medfilt(n, size, seed, ties):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=n) * 100.0
    if ties:
        x = np.round(x / 50.0) * 50.0  # repeated values and zeros, like the padding
    if size > n:
        return  # scipy warns and pads; median_filter hands such a call to scipy
    np.testing.assert_array_equal(median_filter(x, size), scipy.signal.medfilt(x, size))


def test_median_filter_hands_non_finite_signals_to_scipy():
    x = np.array([1.0, np.nan, 3.0, 4.0, np.inf, 0.0, 2.0])
    np.testing.assert_array_equal(median_filter(x, 3), scipy.signal.medfilt(x, 3))


@settings(max_examples=60)
@given(n=st.integers(1, 400), window=st.integers(1, 120), density=st.floats(0.0, 1.0),
       seed=st.integers(0, 2**31 - 1))
def test_window_counts_are_numpys_convolution_with_ones(n, window, density, seed):
    flags = np.random.default_rng(seed).random(n) < density
    expected = np.convolve(flags.astype(float), np.ones(window), mode="same")
    np.testing.assert_array_equal(window_counts(flags, window), expected)
