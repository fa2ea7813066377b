"""Klipper's selection (``cmmsd.calibration.klipper_rule``) against what Klipper
publishes and against an independent re-statement of its documented formulas.

Layers:
- published values: every smoothing and ``max_accel`` figure in Klipper's
  ``Measuring_Resonances`` documentation (shaper and frequency in, the printed figure
  out), and the three published family choices from their printed (vibration,
  smoothing) pairs;
- the shaper definitions: Klipper's closed forms (K = exp(-z pi / sqrt(1 - z^2)),
  t_d = 1 / (f sqrt(1 - z^2)), the documented amplitude formulas) written out here;
- an oracle: the whole scan re-stated as plain loops over frequencies and bins, with
  the residual as Klipper documents it (sums of W sin and W cos), run on simulated
  printer spectra; the module must choose the same family and frequency.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cmmsd.calibration import klipper_rule as kr

# (family, frequency [Hz], smoothing [mm], max_accel [mm/s^2]) as Klipper's documentation
# prints them (docs/Measuring_Resonances.md: the "Max smoothing" examples and the
# SHAPER_CALIBRATE example)
PUBLISHED = [
    ("zv", 57.8, 0.053, 13000), ("mzv", 34.8, 0.168, 3600), ("ei", 48.8, 0.135, 4400),
    ("2hump_ei", 45.2, 0.264, 2200), ("3hump_ei", 48.0, 0.356, 1500),
    ("zv", 55.4, 0.057, 12000), ("mzv", 34.6, 0.170, 3500), ("ei", 48.2, 0.139, 4300),
    ("2hump_ei", 52.0, 0.200, 3000), ("3hump_ei", 72.6, 0.155, 3900),
    ("zv", 39.0, 0.105, 5900), ("mzv", 36.8, 0.150, 4000), ("ei", 36.6, 0.240, 2500),
    ("2hump_ei", 48.0, 0.234, 2500), ("3hump_ei", 59.0, 0.235, 2500),
]

# the three published runs: (family, vibrations [%], smoothing [mm]) and the choice
PUBLISHED_RUNS = [
    ([("zv", 20.3, 0.053), ("mzv", 3.6, 0.168), ("ei", 4.9, 0.135), ("2hump_ei", 0.1, 0.264),
      ("3hump_ei", 0.0, 0.356)], "2hump_ei"),
    ([("zv", 19.7, 0.057), ("mzv", 3.6, 0.170), ("ei", 4.8, 0.139), ("2hump_ei", 2.7, 0.200),
      ("3hump_ei", 1.4, 0.155)], "3hump_ei"),
    ([("zv", 13.2, 0.105), ("mzv", 1.7, 0.150), ("ei", 2.2, 0.240), ("2hump_ei", 0.0, 0.234),
      ("3hump_ei", 0.0, 0.235)], "mzv"),
]


@pytest.mark.parametrize("name, frequency, smoothing, max_accel", PUBLISHED)
def test_smoothing_and_max_accel_are_klipper_s_published_figures(name, frequency, smoothing,
                                                                 max_accel):
    shaper = kr.klipper_shaper(name, frequency)
    # printed to three decimals (mm) and max_accel rounded to 100 mm/s^2
    assert round(1e3 * kr.klipper_smoothing(shaper), 3) == pytest.approx(smoothing, abs=1e-9)
    assert round(1e3 * kr.klipper_max_acceleration(shaper) / 100) * 100 == max_accel


@pytest.mark.parametrize("run, chosen", PUBLISHED_RUNS)
def test_the_family_rule_gives_klipper_s_published_choices(run, chosen):
    fits = [kr.KlipperFit(name, 50.0, v / 100, s * 1e-3, kr._score(s * 1e-3, v / 100),
                          0.0, kr.klipper_shaper(name, 50.0)) for name, v, s in run]
    assert kr.select_family(fits).name == chosen


def test_a_planted_rule_change_picks_otherwise():
    """The 1.2 factor decides the first published run: without it the least score wins
    (3hump_ei's 0.00356 > 2hump_ei's 0.0027, so still 2hump), but the third run's mzv
    holds only by the factor (2hump_ei's 0.00234 is lower than mzv's 0.00234...)."""
    run, _ = PUBLISHED_RUNS[2]
    fits = [kr.KlipperFit(name, 50.0, v / 100, s * 1e-3, kr._score(s * 1e-3, v / 100),
                          0.0, kr.klipper_shaper(name, 50.0)) for name, v, s in run]
    least = min(fits, key=lambda f: f.score)
    assert least.name == "2hump_ei" and kr.select_family(fits).name == "mzv"


def _closed_form(name, f, z=0.1, v=0.05):
    """Klipper's documented shaper definitions, written out."""
    df = math.sqrt(1 - z * z)
    k = math.exp(-z * math.pi / df)
    td = 1 / (f * df)
    if name == "zv":
        a, t = [1, k], [0, 0.5 * td]
    elif name == "mzv":
        k = math.exp(-0.75 * z * math.pi / df)
        a1 = 1 - 1 / math.sqrt(2)
        a, t = [a1, (math.sqrt(2) - 1) * k, a1 * k * k], [0, 0.375 * td, 0.75 * td]
    elif name == "zvd":
        a, t = [1, 2 * k, k * k], [0, 0.5 * td, td]
    elif name == "ei":
        a1 = 0.25 * (1 + v)
        a, t = [a1, 0.5 * (1 - v) * k, a1 * k * k], [0, 0.5 * td, td]
    elif name == "2hump_ei":
        x = (v * v * (math.sqrt(1 - v * v) + 1)) ** (1 / 3)
        a1 = (3 * x * x + 2 * x + 3 * v * v) / (16 * x)
        a2 = (0.5 - a1) * k
        a, t = [a1, a2, a2 * k, a1 * k ** 3], [0, 0.5 * td, td, 1.5 * td]
    else:
        k2 = k * k
        a1 = 0.0625 * (1 + 3 * v + 2 * math.sqrt(2 * (v + 1) * v))
        a2 = 0.25 * (1 - v) * k
        a, t = ([a1, a2, (0.5 * (1 + v) - 2 * a1) * k2, a2 * k2, a1 * k2 * k2],
                [0, 0.5 * td, td, 1.5 * td, 2 * td])
    a = np.array(a, dtype=float)
    return a / a.sum(), np.array(t)


@pytest.mark.parametrize("name", list(kr.LOWEST_FREQUENCY))
@pytest.mark.parametrize("frequency", [23.0, 47.3, 131.0])
def test_the_shapers_are_klipper_s_closed_forms(name, frequency):
    shaper = kr.klipper_shaper(name, frequency)
    a, t = _closed_form(name, frequency)
    np.testing.assert_allclose(shaper.amplitudes, a, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(shaper.times, t, rtol=1e-12, atol=1e-15)


def _oracle_response(a, t, f, z):
    """Klipper's documented residual: W = A exp(-z w (T_last - T)), the length of
    (sum W sin(w_d T), sum W cos(w_d T)), over sum A. Plain floats: no array code is
    shared with the implementation under test."""
    w = 2 * math.pi * f
    wd = w * math.sqrt(1 - z * z)
    s = c = 0.0
    for ai, ti in zip(a, t):
        weight = ai * math.exp(-z * w * (t[-1] - ti))
        s += weight * math.sin(wd * ti)
        c += weight * math.cos(wd * ti)
    return math.hypot(s, c) / sum(a)


def _oracle_smoothing(a, t, accel=5000.0, scv=5.0):
    """Klipper's documented smoothing, in mm and mm/s^2."""
    ts = sum(ai * ti for ai, ti in zip(a, t)) / sum(a)
    corner = sum(ai * (scv + accel / 2 * (ti - ts)) * (ti - ts) for ai, ti in zip(a, t)
                 if ti >= ts)
    reversal = sum(ai * accel / 2 * (ti - ts) ** 2 for ai, ti in zip(a, t))
    return max(corner * math.sqrt(2), reversal) / sum(a)


def oracle_selection(frequencies, psd, families=kr.AUTOTUNE):
    """The whole selection re-stated as plain loops (module docstring)."""
    keep = (frequencies > 0) & (frequencies <= 200.0)
    f, p = frequencies[keep], psd[keep] / (frequencies[keep] + 0.1)
    p[f < 5.0] = 0.0
    threshold = p.max() / 20.0
    total = sum(max(x - threshold, 0.0) for x in p)
    chosen = []
    for name in families:
        results = []
        test_freqs = np.arange(kr.LOWEST_FREQUENCY[name], 150.0, 0.2)
        for freq in test_freqs[::-1]:
            a, t = _closed_form(name, freq)
            a, t = [float(x) for x in a], [float(x) for x in t]
            vibrs = 0.0
            for z in (0.075, 0.1, 0.15):
                remaining = sum(max(_oracle_response(a, t, fi, z) * pi - threshold, 0.0)
                                for fi, pi in zip(f, p) if pi > threshold)
                vibrs = max(vibrs, remaining / total)
            smoothing = _oracle_smoothing(a, t)
            score = smoothing * (vibrs ** 1.5 + vibrs * 0.2 + 0.01)
            results.append((freq, vibrs, smoothing, score))
        best = results[0]
        for r in results:
            if r[1] < best[1]:
                best = r
        selected = best
        for r in results[::-1]:
            if r[1] < best[1] * 1.1 and r[3] < selected[3]:
                selected = r
        chosen.append((name,) + selected)
    held = None
    for c in chosen:
        if held is None or c[4] * 1.2 < held[4] or (c[4] * 1.05 < held[4]
                                                    and c[3] * 1.1 < held[3]):
            held = c
    return chosen, held


def simulated_printer_psd(seed: int):
    """A Klipper-like PSD: one to three modes (20-150 Hz, damping 0.02-0.15) seen as
    transmissibility under a chirp whose acceleration grows with frequency (Klipper's
    accel_per_hz), Welch scatter of 40 averages, a floor."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 4))
    modes = np.sort(rng.uniform(20, 150, n))
    dampings = rng.uniform(0.02, 0.15, n)
    residues = rng.uniform(0.3, 1.0, n)
    f = np.arange(0, 400, 3200 / 8192)
    h = np.zeros(f.size, dtype=complex)
    for fi, zi, ri in zip(modes, dampings, residues):
        x = f / fi
        h += ri * (1 + 2j * zi * x) / (1 - x * x + 2j * zi * x)
    psd = (f ** 2 * np.abs(h) ** 2 * rng.chisquare(80, f.size) / 80 + 1.0) * 1e-3
    return f, psd, modes, dampings


@pytest.mark.parametrize("seed", [0, *(pytest.param(s, marks=pytest.mark.slow)
                                       for s in (3, 6, 10))])
def test_the_scan_equals_the_oracle_on_simulated_printer_spectra(seed):
    f, psd, _, _ = simulated_printer_psd(seed)
    fits, chosen = kr.klipper_calibration(f, psd)
    expected, held = oracle_selection(f, psd)
    for fit, (name, freq, vibrs, smoothing, score) in zip(fits, expected):
        assert fit.name == name
        assert fit.frequency == pytest.approx(freq, abs=1e-9)
        assert fit.vibration == pytest.approx(vibrs, rel=1e-9, abs=1e-12)
        assert 1e3 * fit.smoothing == pytest.approx(smoothing, rel=1e-9)
        assert fit.score == pytest.approx(score, rel=1e-9)
    assert chosen.name == held[0]


def test_max_smoothing_stops_the_scan_at_the_limit():
    f, psd, _, _ = simulated_printer_psd(0)  # free choice at 42 Hz: room above it
    kf, kp = kr.klipper_power(f, psd)
    free = kr.fit_family("2hump_ei", kf, kp)
    limit = 0.5 * free.smoothing
    limited = kr.fit_family("2hump_ei", kf, kp, max_smoothing=limit)
    assert limited.smoothing <= limit < free.smoothing
    assert limited.frequency > free.frequency
    assert limited.vibration >= free.vibration


def test_bad_input_is_refused_with_its_name():
    with pytest.raises(kr.KlipperRuleError, match="power"):
        kr.klipper_power(np.arange(10.0), -np.ones(10))
    with pytest.raises(kr.KlipperRuleError, match="name"):
        kr.klipper_shaper("zvdd", 50.0)
    with pytest.raises(kr.KlipperRuleError, match="max_smoothing"):
        kr.fit_family("zv", np.arange(1.0, 10.0), np.ones(9), max_smoothing=-1.0)
