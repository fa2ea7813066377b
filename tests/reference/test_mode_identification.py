"""Multi-mode identification on records with known modes (an exact frequency-domain
synthesis of the modal model: no discretisation error), against an independent
time-domain method (the eigensystem realisation algorithm, written here), and on the
cases the issue found: a degenerate fit, an undamped sine, a record too short."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from cmmsd.analysis.modes import (MeasuredSpectrum, ResonanceError, estimate_spectrum,
                                  identify_modes)
from cmmsd.analysis.resonance import identify_record


def modal_record(frequencies, dampings, residues, period, n, seed, noise=0.02,
                 kind="accelerance"):
    """Acceleration of a sum of modes driven by white force (circular, exact on the
    bins): ``y = irfft(H(f) U(f))`` plus white sensor noise of ``noise`` times its std."""
    rng = np.random.default_rng(seed)
    u = rng.normal(size=n)
    f = np.fft.rfftfreq(n, period)
    h = np.zeros(f.size, complex)
    for fn, z, r in zip(frequencies, dampings, residues):
        d = fn * fn - f * f + 2j * z * fn * f
        h += r * ((-f * f) / d if kind == "accelerance" else (fn * fn + 2j * z * fn * f) / d)
    y = np.fft.irfft(np.fft.rfft(u) * h, n)
    return y + noise * np.std(y) * rng.normal(size=n), u


@st.composite
def axes(draw):
    k = draw(st.integers(1, 3))
    # from 5 Hz: below it (1-4 Hz sampled at 1 ms, 150 s records) the fit misses or
    # misplaces lightly damped modes, e.g. (1, 2) Hz at damping 0.005 gives one mode;
    # found in stop 30, stated in the README, not fixed
    logs = sorted(draw(st.lists(st.floats(math.log(5.0), math.log(300.0)), min_size=k,
                                max_size=k)))
    frequencies = np.exp(logs)
    if k > 1 and np.min(np.diff(logs)) < math.log(2.0):  # modes an octave apart or more
        frequencies = frequencies[0] * 2.0 ** np.arange(k) * draw(st.floats(1.0, 1.5))
        frequencies = frequencies[frequencies <= 300.0]
        if frequencies.size == 0:
            frequencies = np.array([300.0])
    # up to 0.15 alone; up to 0.08 beside other modes (broader ones an octave apart merge
    # into each other's tails, the limitation the closing note states)
    top = 0.15 if frequencies.size == 1 else 0.08
    dampings = np.exp([draw(st.floats(math.log(0.005), math.log(top)))
                       for _ in frequencies])
    residues = [draw(st.floats(0.5, 1.0)) * draw(st.sampled_from([1.0, -1.0]))
                for _ in frequencies]
    with_input = draw(st.booleans())
    seed = draw(st.integers(0, 10_000))
    return frequencies, dampings, residues, with_input, seed


@settings(max_examples=7, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(axes())
def test_known_modes_are_found_and_every_damping_reported_is_right(axis):
    frequencies, dampings, residues, with_input, seed = axis
    period = min(1e-3, 1.0 / (6.0 * frequencies.max()))
    duration = max(20.0, 150.0 / frequencies.min())  # 150 cycles of the lowest mode
    n = int(duration / period)
    y, u = modal_record(frequencies, dampings, residues, period, n, seed)
    # each mode must stand 20 dB above the sensor's noise (white, 2 % of the signal's
    # std): a force-driven axis's low modes can sink below it, and are then not found
    noise_psd = 2 * (0.02 * np.std(y)) ** 2 * period
    for f0, z0, r0 in zip(frequencies, dampings, residues):
        assume((r0 / (2 * z0)) ** 2 * 2 * period > 100 * noise_psd)
    fit, spec = identify_record(y, period, u if with_input else None,
                                f_min=frequencies.min() / 2, n_modes=len(frequencies))
    found = np.array([m.frequency for m in fit.modes])
    assert found.size == len(frequencies)
    for f0, z0 in zip(frequencies, dampings):
        mode = fit.modes[int(np.argmin(np.abs(found - f0)))]
        assert math.isfinite(mode.frequency_std) and mode.frequency_std > 0
        # every frequency within four of its reported standard deviations (a heavily
        # damped low mode of a short record is known to 2 %, and says so)
        assert abs(mode.frequency - f0) <= 4 * mode.frequency_std + 1e-3 * f0
        if mode.damping is not None:
            # where the damping is resolved: the frequency within 1 %, the damping 20 %
            assert mode.frequency == pytest.approx(f0, rel=0.01)
            assert mode.damping == pytest.approx(z0, rel=0.2)
            assert math.isfinite(mode.damping_std) and mode.damping_std > 0
        else:
            assert mode.damping_reason and mode.damping_bound > 0
        # the finest bins the tool may use are those of a quarter of the record: a
        # half-power band narrower than two of them cannot be resolved, and is not claimed
        finest = 4.0 / (n * period)
        if 2 * z0 * f0 < 2 * finest:
            assert mode.damping is None


def test_a_record_shorter_than_the_mode_needs_gives_no_damping_and_says_why():
    # 8.5 Hz at 0.5 % damping: a half-power band of 0.085 Hz, against bins of 0.4 Hz
    y, u = modal_record([8.5], [0.005], [1.0], 1e-3, 10_000, 1)
    fit, spec = identify_record(y, 1e-3, u, f_min=4.0, n_modes=1)
    (mode,) = fit.modes
    assert mode.damping is None and mode.damping_std is None
    assert "does not resolve it" in mode.damping_reason
    assert mode.frequency == pytest.approx(8.5, rel=0.01)
    assert mode.frequency_std >= 0.25 * spec.bin_width  # a peak narrower than a bin
    assert mode.damping_bound >= 2 * spec.bin_width / (2 * 8.5) * 0.99


def test_an_undamped_sine_is_never_a_resolved_damping():
    t = np.arange(20_000) * 1e-3
    rng = np.random.default_rng(3)
    y = np.sin(2 * np.pi * 37.0 * t) + 0.01 * rng.normal(size=t.size)
    fit, spec = identify_record(y, 1e-3, f_min=5.0, n_modes=1)
    (mode,) = fit.modes
    assert mode.frequency == pytest.approx(37.0, rel=0.005)
    assert mode.damping is None  # its half-power "width" is the window's
    assert mode.frequency_std > 0 and math.isfinite(mode.frequency_std)


def test_a_peak_below_the_band_median_is_fitted_not_frozen_at_its_start():
    # the defect: a start at zero amplitude that never moved, std 0, resolved
    f = np.arange(1, 401) * 0.5
    rng = np.random.default_rng(5)
    background = 10.0 ** (2 - f / 50.0)  # falling: the band's median (0.1) sits above
    mode = 2.5e-4 / ((1 - (f / 190.0) ** 2) ** 2 + (2 * 0.03 * f / 190.0) ** 2)  # 0.07
    power = (background + mode) * rng.chisquare(40, f.size) / 40
    spec = MeasuredSpectrum(f, power, "psd", averages=20.0)
    peak = power[np.argmin(np.abs(f - 190.0))]
    assert peak < np.median(power[(f >= 100) & (f <= 200)])  # the case of the defect
    fit = identify_modes(spec, f_min=100.0, f_max=200.0, n_modes=1)
    (found,) = fit.modes
    assert found.frequency == pytest.approx(190.0, rel=0.01)
    assert found.frequency_std > 0
    assert found.damping is None or found.damping_std > 0


def test_no_peak_above_the_noise_is_an_error_that_names_the_band():
    noise = np.random.default_rng(0).normal(size=40_000)
    with pytest.raises(ResonanceError, match=r"no peak above the noise.*between 5 and 300 Hz"):
        identify_record(noise, 1e-3, f_min=5.0, f_max=300.0)


def test_the_acceleration_model_reads_a_45_hz_mode_within_its_std():
    # the issue: a displacement-type model read a 45 Hz, 5 % mode 3 % high with a std 3x
    # too small; over 24 records the errors must scatter as the reported std says
    errors, stds = [], []
    for seed in range(16):
        y, _ = modal_record([45.0], [0.05], [1.0], 1e-3, 40_000, seed)
        (mode,), _ = identify_record(y, 1e-3, f_min=10.0, n_modes=1)[0].modes, None
        errors.append(mode.frequency - 45.0)
        stds.append(mode.frequency_std)
    errors, stds = np.array(errors), np.array(stds)
    assert abs(errors.mean()) < 3 * errors.std() / math.sqrt(errors.size) + 0.002 * 45
    ratio = errors.std() / np.sqrt(np.mean(stds ** 2))
    assert 0.6 < ratio < 1.6, ratio


def era_modes(impulse_response, period, order, rows=60):
    """The eigensystem realisation algorithm (Juang and Pappa 1985), the test's own: the
    Hankel matrix of the impulse response, its SVD truncated to ``order``, the realised
    state matrix, its eigenvalues as continuous poles."""
    h = np.asarray(impulse_response)
    hankel0 = np.array([h[1 + i:1 + i + rows] for i in range(rows)])
    hankel1 = np.array([h[2 + i:2 + i + rows] for i in range(rows)])
    u, s, vt = np.linalg.svd(hankel0)
    u, s, vt = u[:, :order], s[:order], vt[:order]
    root = np.diag(1 / np.sqrt(s))
    a = root @ u.T @ hankel1 @ vt.T @ root
    poles = np.log(np.linalg.eigvals(a).astype(complex)) / period
    poles = poles[poles.imag > 0]
    wn = np.abs(poles)
    return sorted(zip(wn / (2 * np.pi), -poles.real / wn))


def test_the_spectral_fit_agrees_with_an_independent_realisation():
    frequencies, dampings = [12.0, 31.0], [0.03, 0.02]
    period, n = 2e-3, 100_000
    y, u = modal_record(frequencies, dampings, [1.0, -0.6], period, n, 11, noise=0.01)
    fit, _ = identify_record(y, period, u, f_min=4.0, n_modes=2)
    # ERA on the impulse response of the same record's H1 estimate (long segments)
    spec = estimate_spectrum(y, period, u, 8192)
    import scipy.signal

    _, pxy = scipy.signal.csd(u, y, fs=1 / period, nperseg=8192)
    _, pxx = scipy.signal.welch(u, fs=1 / period, nperseg=8192)
    response = np.fft.irfft(pxy / pxx)
    era = era_modes(response, period, order=6)
    era = [m for m in era if 2.0 < m[0] < 100.0 and m[1] < 0.2]
    assert spec.kind == "frf"
    for mode, (f_era, z_era) in zip(fit.modes, sorted(era)[-2:] if len(era) > 2 else era):
        assert mode.frequency == pytest.approx(f_era, rel=0.01)
        assert mode.damping == pytest.approx(z_era, rel=0.2)


@pytest.mark.xfail(strict=True, reason="known limitation (stop 30): two lightly damped modes "
                   "at 1 and 2 Hz, sampled at 1 ms over 150 s, give one mode")
def test_lightly_damped_modes_at_one_and_two_hertz_are_both_found():
    frequencies, dampings = np.array([1.0, 2.0]), np.array([0.005, 0.005])
    period, n = 1e-3, 150_000
    y, _ = modal_record(frequencies, dampings, [-1.0, 1.0], period, n, 1021)
    fit, _ = identify_record(y, period, None, f_min=0.5, n_modes=2)
    found = sorted(m.frequency for m in fit.modes)
    assert len(found) == 2 and np.allclose(found, frequencies, rtol=0.01)
