"""Damping from force-driven records in the time domain (issue 23, item 11): ERA on the
H1 impulse response, the Welch lag window divided out (cmmsd.analysis.realization).

Layers: ERA itself against the exact poles of a known sampled system (analytic) and
against the tests' own ERA; the window correction (without it the damping reads high);
on simulated records, dampings the spectrum leaves unresolved resolved within 3 std and
10 %, a record too short for the decay left unresolved with its reason, and a PSD-only
record untouched."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal

from cmmsd.analysis.realization import (_impulse_response, _segment_spectra, era_poles,
                                        time_domain_dampings)
from cmmsd.analysis.resonance import identify_resonances

from .test_mode_identification import era_modes, modal_record

PERIOD = 1e-3


def sampled_modes(frequencies, dampings, period, n):
    """The exact impulse response of a sum of modes sampled at ``period`` (zero-order
    hold), and its exact discrete poles as (frequency, damping)."""
    a, b, c = [], [], []
    for f, z in zip(frequencies, dampings):
        w = 2 * math.pi * f
        a.append([[0, 1], [-w * w, -2 * z * w]])
        b.append([[0], [1]])
        c.append([1, 0])
    size = 2 * len(frequencies)
    big_a = np.zeros((size, size))
    for i, block in enumerate(a):
        big_a[2 * i:2 * i + 2, 2 * i:2 * i + 2] = block
    big_b = np.vstack(b)
    big_c = np.hstack(c)[None, :]
    ad, bd, cd, dd, _ = scipy.signal.cont2discrete((big_a, big_b, big_c, [[0]]), period)
    x = bd[:, 0]
    h = [0.0]
    for _ in range(n - 1):
        h.append((cd @ x).item())
        x = ad @ x
    return np.array(h)


def test_era_recovers_the_exact_poles_of_a_sampled_system():
    frequencies, dampings = [12.0, 47.0], [0.004, 0.02]
    h = sampled_modes(frequencies, dampings, PERIOD, 2000)
    f, z = era_poles(h, PERIOD, order=4)
    order = np.argsort(f)
    np.testing.assert_allclose(f[order], frequencies, rtol=1e-6)
    np.testing.assert_allclose(z[order], dampings, rtol=1e-5)
    oracle = era_modes(h, PERIOD, order=4, rows=200)  # the tests' own ERA
    np.testing.assert_allclose(sorted(f), [m[0] for m in oracle], rtol=1e-8)


def test_the_lag_window_is_divided_out():
    """Without dividing by the Hann window's autocorrelation the impulse response decays
    faster than the mode: its ERA damping reads high (0.005 as 0.0052, against 0.0050
    corrected, on the first third of a 15 s segment)."""
    y, u = modal_record([30.0], [0.005], [1.0], PERIOD, 30_000, seed=1, noise=0.01)
    cross, power, window = _segment_spectra(y, u, 15_000)
    h, step = _impulse_response(cross, power, window, PERIOD, 60.0)
    f, z = era_poles(h, PERIOD * step, order=6)
    corrected = z[np.argmin(np.abs(f - 30.0))]
    h1 = cross.sum(axis=0) / power.sum(axis=0)
    raw = np.fft.irfft(h1, 15_000)[:5000:step]
    f, z = era_poles(raw, PERIOD * step, order=6)
    uncorrected = z[np.argmin(np.abs(f - 30.0))]
    assert abs(corrected / 0.005 - 1) < 0.02
    assert uncorrected > 1.03 * 0.005 and uncorrected > corrected


@pytest.mark.parametrize("frequencies, dampings, n, seed", [
    ([30.0, 75.0], [0.005, 0.01], 30_000, 1),
    ([30.0, 75.0], [0.005, 0.01], 30_000, 2),
    ([8.2, 37.0], [0.01, 0.02], 40_000, 3),
    ([20.0], [0.004], 60_000, 4),
])
def test_dampings_the_spectrum_leaves_open_are_resolved_in_the_time_domain(
        frequencies, dampings, n, seed):
    y, u = modal_record(frequencies, dampings, [1.0, 0.5][:len(frequencies)], PERIOD, n,
                        seed=seed, noise=0.02)
    modes, _ = identify_resonances(y, PERIOD, u, f_min=5.0, n_modes=len(frequencies))
    by_era = 0
    for true_f, true_z in zip(frequencies, dampings):
        mode = min(modes, key=lambda m: abs(m.frequency - true_f))
        assert abs(mode.frequency / true_f - 1) < 0.01
        assert mode.resolved, mode.damping_reason
        assert abs(mode.damping - true_z) <= 3 * mode.damping_std + 0.02 * true_z
        assert abs(mode.damping / true_z - 1) <= 0.10
        by_era += mode.damping_source.startswith("time domain")
    assert by_era >= 1  # at least one of them the spectrum alone could not resolve


def test_a_record_too_short_for_the_decay_stays_unresolved_saying_why():
    y, u = modal_record([30.0], [0.002], [1.0], PERIOD, 8300, seed=1, noise=0.02)
    reading, = time_domain_dampings([y], [u], PERIOD, [30.0], 40.0)
    assert reading.reason is not None and "time constants" in reading.reason
    modes, _ = identify_resonances(y, PERIOD, u, f_min=5.0, n_modes=1)
    assert not modes[0].resolved and "in the time domain" in modes[0].damping_reason


def test_a_psd_alone_is_not_read_in_the_time_domain():
    y, _ = modal_record([30.0], [0.005], [1.0], PERIOD, 30_000, seed=1, noise=0.02)
    modes, _ = identify_resonances(y, PERIOD, f_min=5.0, n_modes=1)
    assert all(m.damping_source == "frequency-domain fit" for m in modes)
