"""The learners' compiled zero-phase low-pass against scipy.signal.sosfiltfilt: the same
bits over random designs (orders 1-8, odd orders with a first-order section included),
cut-offs, lengths and columns, and the same refusal of a signal shorter than the pad."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal
from hypothesis import given, settings, strategies as st

from cmmsd.errors import LearningError
from cmmsd.learning.zero_phase import zero_phase_lowpass


@settings(max_examples=60)
@given(order=st.integers(1, 8), cutoff=st.floats(0.5, 450.0), n=st.integers(60, 3000),
       columns=st.integers(0, 4), seed=st.integers(0, 2**31 - 1))
def test_zero_phase_lowpass_is_scipys_sosfiltfilt_bit_for_bit(order, cutoff, n, columns,
                                                              seed):
    rng = np.random.default_rng(seed)
    shape = (n,) if columns == 0 else (n, columns)
    x = np.cumsum(rng.normal(size=shape), axis=0) * 10.0 ** rng.uniform(-6, 3)
    sos = scipy.signal.butter(order, cutoff, fs=1000.0, output="sos")
    edge = 3 * (2 * sos.shape[0] + 1 - min(np.sum(sos[:, 2] == 0), np.sum(sos[:, 5] == 0)))
    if n <= edge:
        with pytest.raises(LearningError, match="padding"):
            zero_phase_lowpass(order, cutoff, 1000.0, x)
        with pytest.raises(ValueError):
            scipy.signal.sosfiltfilt(sos, x, axis=0)
        return
    ours = zero_phase_lowpass(order, cutoff, 1000.0, x)
    np.testing.assert_array_equal(ours, scipy.signal.sosfiltfilt(sos, x, axis=0))
    assert ours.shape == x.shape


def test_a_constant_passes_unchanged():
    # the steady-state start of both passes: no transient at either end (analytic)
    x = np.full(1000, 0.9)
    np.testing.assert_allclose(zero_phase_lowpass(4, 25.0, 1000.0, x), x, rtol=0, atol=1e-14)
