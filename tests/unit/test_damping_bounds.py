"""An unresolved damping's upper bound is a bound: never below the peak's model-free
half-power damping, never above critical damping (the review found bounds under the
half-power damping in 20 of 80 printer modes, and bounds up to 3.83)."""

import numpy as np
import pytest
import scipy.signal

from cmmsd.analysis.modes import MAX_DAMPING_BOUND, estimate_spectrum, identify_modes


def record(modes, duration, rate=1000.0, noise=0.05, seed=0):
    """White force through the modes' accelerance (bilinear), plus sensor noise."""
    rng = np.random.default_rng(seed)
    force = rng.normal(size=int(duration * rate))
    out = np.zeros_like(force)
    for frequency, damping in modes:
        w = 2 * np.pi * frequency
        b, a = scipy.signal.bilinear([1.0, 0.0, 0.0], [1.0, 2 * damping * w, w * w], fs=rate)
        out += scipy.signal.lfilter(b, a, force)
    return out + noise * np.std(out) * rng.normal(size=out.size), 1 / rate


CASES = [([(40.0, 0.25)], 4.0), ([(30.0, 0.003)], 2.0), ([(60.0, 0.15), (90.0, 0.2)], 2.0),
         ([(25.0, 0.01), (120.0, 0.3)], 3.0), ([(80.0, 0.4)], 8.0), ([(50.0, 0.001)], 1.0)]


@pytest.mark.parametrize("modes,duration", CASES)
@pytest.mark.parametrize("seed", [0, 1])
def test_an_unresolved_bound_lies_between_the_half_power_damping_and_critical(modes, duration,
                                                                            seed):
    x, ts = record(modes, duration, seed=seed)
    spectrum = estimate_spectrum(x, ts, segment_length=256)
    fit = identify_modes(spectrum, f_min=10.0, f_max=300.0, n_modes=len(modes))
    for mode in fit.modes:
        if mode.resolved:
            continue
        assert mode.damping_bound <= MAX_DAMPING_BOUND
        if mode.half_power_damping is not None:
            assert mode.damping_bound >= min(mode.half_power_damping, MAX_DAMPING_BOUND)
