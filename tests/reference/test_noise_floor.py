"""Peaks above the noise floor only (issue 26, item 9): a PSD peak counts as a mode when
it stands above the noise around it by more than the Welch estimate's own chi-square
scatter reaches by chance over the band, and when the fit places it within 10 % of its
frequency. Checked on white noise (no modes, on 12 records), on the chi-square law the
threshold rests on (its false-alarm rate on 200 records of noise: 5 measured, 2
nominal), and on weak modes that must stay found."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from cmmsd.analysis.modes import (NOISE_FALSE_ALARM, ResonanceError, estimate_spectrum,
                                  peak_over_noise)
from cmmsd.analysis.resonance import identify_resonances

from .test_mode_identification import modal_record

PERIOD = 1e-3


@pytest.mark.parametrize("seed", range(12))
def test_white_noise_gives_no_mode(seed):
    """Before the floor test, noise like this gave "modes" (a move log read as a PSD
    gave 69.6 +- 52 Hz and 370 +- 64 Hz)."""
    noise = np.random.default_rng(seed).normal(size=20_000)
    with pytest.raises(ResonanceError, match="no peak above the noise"):
        identify_resonances(noise, PERIOD, f_min=5.0)


def test_the_threshold_holds_its_false_alarm_rate_on_noise():
    """Over 200 records of white noise, the share whose most standing bin passes the
    threshold is the nominal false alarm within its binomial scatter (and within 3x):
    the dof per Welch average (1.89) is neither optimistic nor far too strict."""
    alarms = 0
    for seed in range(200):
        x = np.random.default_rng(1000 + seed).normal(size=8192)
        spec = estimate_spectrum(x, PERIOD, None, 512, "noise")
        band = (spec.frequencies >= 20.0) & (spec.frequencies <= 400.0)
        worst = 0.0
        for f in spec.frequencies[band]:
            ratio, threshold = peak_over_noise(spec, band, float(f), 1e-6)
            worst = max(worst, ratio / threshold)
        alarms += worst > 1.0
    assert alarms <= 3 * 200 * NOISE_FALSE_ALARM + 2  # 8 of 200 at most (2 expected)


@pytest.mark.parametrize("frequency,damping,noise", [(40.0, 0.02, 4.0), (120.0, 0.05, 2.0),
                                                      (25.0, 0.1, 2.0)])
def test_a_weak_mode_over_noise_is_still_found(frequency, damping, noise):
    """A mode whose PSD peak is only 4-13 times the sensor noise floor is kept."""
    y, _ = modal_record([frequency], [damping], [1.0], PERIOD, 60_000, seed=3, noise=noise)
    f, p = scipy.signal.welch(y, fs=1 / PERIOD, nperseg=4096)
    peak = p[np.argmin(np.abs(f - frequency))] / np.median(p[f > 300])
    assert peak < 15  # weak: the floor test decides
    modes, _ = identify_resonances(y, PERIOD, f_min=10.0)
    nearest = min(modes, key=lambda m: abs(m.frequency - frequency))
    assert abs(nearest.frequency - frequency) <= 0.02 * frequency


def test_an_frf_reports_no_mode_where_its_power_has_no_peak():
    """A force-driven record of 30 and 75 Hz modes: before the FRF's floor test, a third
    "mode" at 14.6 Hz (damping 0.0007) was fitted where |H|^2 is flat (0.75-1.2 times its
    surroundings, coherence 0.92-0.98)."""
    y, u = modal_record([30.0, 75.0], [0.005, 0.01], [1.0, 0.5], PERIOD, 30_000, seed=1,
                        noise=0.02)
    modes, spec = identify_resonances(y, PERIOD, u, f_min=1.0)
    assert spec.kind == "frf"
    assert [round(m.frequency) for m in modes] == [30, 75]
