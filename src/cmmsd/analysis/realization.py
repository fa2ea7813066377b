"""Damping from input-output records in the time domain (issue 23, item 11): the
eigensystem realisation algorithm (ERA; Juang and Pappa 1985) on the impulse response of
the H1 FRF. Pure.

Why: a frequency-domain fit resolves a damping only where the mode's half-power band
spans a few bins, and the bins are at best 1 / (a quarter of the record): a 30 Hz mode at
damping 0.005 (0.3 Hz wide) is never resolved from 8 s. Its impulse response, though,
decays over 1 / (zeta omega) = 1.1 s, which 8 s hold several times over, and ERA reads
the decay directly.

How:

- H1 = S_uy / S_uu from three half-overlapping Hann segments of half the record each.
- Its impulse response h is the true one times the window's normalised autocorrelation
  rho(tau) (the lag window a Welch estimate applies; Bendat and Piersol, ch. 9): h is
  divided by rho over the first third of the segment, where rho is above 0.3.
- That response is sub-sampled to about 4 samples per period of the band's top (the
  modes' free decay is a sum of exponentials at any sampling of it), H1 cut above the
  band with a cosine taper first, so nothing aliases onto a mode.
- ERA at three model orders (two per mode of the fit, plus 4, 8 and 12 for the rest of
  the response); at each, the pole nearest each fitted frequency (within 3 % of it).
- The damping is the mean over the three segments' jackknife (each estimate from two of
  the three segments) and orders; its std the jackknife's, or half the spread over
  orders where that is larger. It is reported when that std is at most 7 % of it and the
  segment held at least MIN_TIME_CONSTANTS of the mode's time constants (else the
  response is cut before it decays, and the damping reads high).

Checked (tests/reference/test_realization.py): on the exact impulse response of a
sampled two-mode system ERA gives its frequencies to 1e-6 and dampings to 1e-5 (and
equals the tests' own ERA); on
simulated force-driven records (30-60 s, damping 0.004-0.02, 2 % sensor noise) every
damping the frequency-domain fit left unresolved is within 10 % and 3 std."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MIN_TIME_CONSTANTS = 4.0  # the segment holds at least this many of a mode's 1 / (z w)
MAX_RELATIVE_STD = 0.07  # the same rule as the frequency-domain fit's
EXTRA_ORDERS = (4, 8, 12)  # model states beyond two per mode: the rest of the response
MATCH = 0.03  # a pole within 3 % of a fitted frequency is that mode's
MAX_HANKEL_ROWS = 400
LAG_WINDOW_FLOOR = 0.3  # the window's autocorrelation is divided out where it is above


@dataclass(frozen=True)
class TimeDomainDamping:
    """ERA's reading of one mode: ``damping`` and ``damping_std``, or ``reason`` (None
    when resolved) and the values anyway (``damping`` may be None where no pole matched)."""

    frequency: float
    damping: float | None
    damping_std: float | None
    reason: str | None


def _segment_spectra(signal: np.ndarray, excitation: np.ndarray, length: int):
    """Each half-overlapping Hann segment's cross and input spectra (one row per segment,
    scipy's spectrogram of each signal, its scaling common to both and so cancelled in
    H1), and the window."""
    import scipy.signal

    window = scipy.signal.get_window("hann", length)

    def segments(x):
        return scipy.signal.spectrogram(x, window=window, noverlap=length // 2,
                                        detrend="constant", mode="complex")[2].T

    ys, us = segments(signal), segments(excitation)
    return np.conj(us) * ys, np.abs(us) ** 2, window


def _impulse_response(cross: np.ndarray, power: np.ndarray, window: np.ndarray,
                      period: float, top: float) -> tuple[np.ndarray, int]:
    """The H1 impulse response, lag-window corrected and sub-sampled: (h, step)."""
    length = window.size
    h1 = cross.sum(axis=0) / np.maximum(power.sum(axis=0), 1e-300)
    f = np.fft.rfftfreq(length, period)
    edge = 1.2 * top  # a cosine taper from the band's top to 1.2 times it
    taper = np.where(f <= top, 1.0, np.where(f >= edge, 0.0,
                     0.5 * (1 + np.cos(math.pi * (f - top) / (edge - top)))))
    h = np.fft.irfft(h1 * taper, length)
    lag = np.correlate(window, window, "full")[length - 1:] / np.sum(window * window)
    below = np.flatnonzero(lag < LAG_WINDOW_FLOOR)
    usable = min(int(below[0]) if below.size else length, length // 3)
    step = max(1, int(1.0 / (4.0 * edge * period)))
    return (h[:usable] / lag[:usable])[::step], step


def era_poles(markov: np.ndarray, period: float, order: int,
              rows: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """ERA of one impulse response ``markov`` (h[0] the direct term, left out) at
    ``order`` states: the natural frequencies [Hz] and damping ratios of its poles with a
    positive imaginary part."""
    h = np.asarray(markov, dtype=float)
    rows = rows or min(MAX_HANKEL_ROWS, (h.size - 2) // 2)
    columns = min(rows, h.size - rows - 2)
    if columns < order or rows < order:
        return np.empty(0), np.empty(0)
    index = np.arange(rows)[:, None] + np.arange(columns)[None, :]
    h0, h1 = h[1 + index], h[2 + index]
    u, s, vt = np.linalg.svd(h0, full_matrices=False)
    u, s, vt = u[:, :order], s[:order], vt[:order]
    if s[-1] <= 0:
        return np.empty(0), np.empty(0)
    scale = np.diag(s ** -0.5)
    a = scale @ u.T @ h1 @ vt.T @ scale
    poles = np.log(np.linalg.eigvals(a).astype(complex)) / period
    upper = poles[poles.imag > 0]
    return np.abs(upper) / (2 * math.pi), -upper.real / np.abs(upper)


def time_domain_dampings(signals: list[np.ndarray], excitations: list[np.ndarray],
                         period: float, frequencies: list[float], top: float
                         ) -> list[TimeDomainDamping]:
    """ERA's damping of each mode at ``frequencies`` [Hz] from force-driven records
    (``top``: the band's top [Hz]); see the module's note."""
    k = len(frequencies)
    orders = [2 * k + extra for extra in EXTRA_ORDERS]
    per_record = []  # (record, jackknife leave-out, order) -> dampings by mode
    shortest = min(x.size for x in signals)
    length = (shortest // 2) - (shortest // 2) % 2
    for x, u in zip(signals, excitations):
        cross, power, window = _segment_spectra(np.asarray(x, float), np.asarray(u, float),
                                                length)
        n = cross.shape[0]  # 3: segments of half the record, half-overlapping
        subsets = [np.delete(np.arange(n), i) for i in range(n)]  # the jackknife's
        estimates = []
        for keep in subsets:
            h, step = _impulse_response(cross[keep], power[keep], window, period, top)
            by_order = []
            for order in orders:
                fp, zp = era_poles(h, period * step, order)
                row = []
                for target in frequencies:
                    near = np.flatnonzero((np.abs(fp - target) <= MATCH * target)
                                          & (zp > 0) & (zp < 1))
                    row.append(float(zp[near[np.argmin(np.abs(fp[near] - target))]])
                               if near.size else math.nan)
                by_order.append(row)
            estimates.append(by_order)
        per_record.append(np.array(estimates))  # (subsets, orders, modes)
    segment_duration = length * period
    out = []
    for j, target in enumerate(frequencies):
        values = np.concatenate([e[:, :, j].ravel() for e in per_record])
        if not np.all(np.isfinite(values)):
            out.append(TimeDomainDamping(target, None, None,
                                         "ERA found no pole within 3 % of it at every model "
                                         "order"))
            continue
        mean = float(np.mean(values))
        jack = []
        for e in per_record:
            subsets = np.mean(e[:, :, j], axis=1)
            n = subsets.size
            jack.append(math.sqrt((n - 1) / n * np.sum((subsets - subsets.mean()) ** 2)))
        spread = max(float(np.ptp(np.mean(e[:, :, j], axis=0))) for e in per_record) / 2
        std = max(math.sqrt(np.mean(np.square(jack)) / len(jack)), spread, 1e-12 * mean)
        constants = segment_duration * mean * 2 * math.pi * target
        if constants < MIN_TIME_CONSTANTS:
            reason = (f"the record's half ({segment_duration:.3g} s) holds "
                      f"{constants:.2g} of the mode's time constants, fewer than "
                      f"{MIN_TIME_CONSTANTS:g}: its impulse response is cut before it decays")
        elif std > MAX_RELATIVE_STD * mean:
            reason = (f"ERA leaves it uncertain by {100 * std / mean:.0f} % (more than "
                      f"{100 * MAX_RELATIVE_STD:.0f} %)")
        else:
            reason = None
        out.append(TimeDomainDamping(target, mean, std, reason))
    return out
