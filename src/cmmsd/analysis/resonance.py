"""Resonances of a measured record: the spectrum chosen for the record, then the joint
modal fit of :mod:`cmmsd.analysis.modes`.

Without a known excitation the spectrum is the Welch power spectral density of the
signal; with one, the H1 frequency response ``P_xy / P_xx`` (scipy's welch and csd).
The segment length is chosen twice: first for bins of ``f_min / 8`` (the lowest asked
frequency has eight bins below it), then so that the narrowest fitted mode's half-power
bandwidth spans ``TARGET_BANDWIDTH_BINS`` bins: longer segments when it spans fewer (at
most a quarter of the record, ``MIN_AVERAGES`` averages), shorter ones, and so more
averages and less scatter, when the modes are wider than the first pass needed. What the record still cannot resolve is reported as
such (``Mode.damping is None``, with the reason).
"""

from __future__ import annotations

from ..boundary import checked

import math

import numpy as np

from ..validation import finite_array, positive
from .modes import (MeasuredSpectrum, Mode, ModeFit, ResonanceError, average_spectra,
                    estimate_spectrum, identify_modes)

TARGET_BANDWIDTH_BINS = 8.0
MIN_AVERAGES = 7  # half-overlapping segments of a quarter of the record

Spectrum = MeasuredSpectrum  # the name earlier versions used

__all__ = ["Mode", "ModeFit", "ResonanceError", "Spectrum", "default_band", "identify_record",
           "identify_resonances", "spectrum"]


@checked(ResonanceError)
def spectrum(signal: np.ndarray, period: float, excitation: np.ndarray | None = None,
             segment_length: int | None = None) -> MeasuredSpectrum:
    """The Welch PSD (or H1 FRF with ``excitation``) with segments of ``segment_length``
    samples (default: the whole record)."""
    return estimate_spectrum(signal, period, excitation, segment_length)


def default_band(samples: int, period: float) -> tuple[float, float]:
    """The band a record supports: from the frequency whose eight bins fit in a quarter of
    the record (``32 / T``) to 0.8 of the Nyquist frequency [Hz]."""
    duration = samples * period
    if not duration > 0:
        raise ResonanceError("signal", f"{samples} samples", "must hold samples to analyse")
    return 32.0 / duration, 0.4 / period


def check_band(samples: int, period: float, f_min: float, f_max: float,
               source: str = "signal") -> None:
    """Refuse a band the record cannot support, naming the option to change."""
    nyquist = 0.5 / period
    if f_max >= nyquist:
        raise ResonanceError("f_max", f_max, f"must be below the Nyquist frequency {nyquist:g} Hz "
                             f"of {source}, sampled every {period:g} s (lower --fmax, or record "
                             "at a higher rate)")
    if f_min >= f_max:
        raise ResonanceError("f_min", f_min, f"must be below f_max = {f_max:g} Hz")
    shortest = int(math.ceil(8.0 / (f_min * period)))
    if samples < 2 * shortest:
        lowest = 16.0 / (samples * period)
        raise ResonanceError(source, f"{samples} samples ({samples * period:g} s)",
                             f"is too short for modes down to {f_min:g} Hz: needs at least "
                             f"{2 * shortest} samples ({2 * shortest * period:g} s); raise "
                             f"--fmin to {lowest:.3g} Hz or more, or record longer")


@checked(ResonanceError)
def identify_record(signal: np.ndarray, period: float, excitation: np.ndarray | None = None,
                    *, f_min: float | None = None, f_max: float | None = None,
                    n_modes: int = 3, kind: str = "accelerance", min_prominence: float = 2.0,
                    source: str = "signal", estimator: str = "h1"
                    ) -> tuple[ModeFit, MeasuredSpectrum]:
    """The spectrum of one record, chosen for its modes, and their joint fit."""
    x = finite_array("signal", signal, ResonanceError, shape=(None,))
    ts = positive("period", period, ResonanceError)
    if not 1e-9 <= ts <= 1e3:
        raise ResonanceError("period", ts, "must be a sampling period in [1e-9, 1e3] s")
    low_default, high_default = default_band(x.size, ts)
    low = low_default if f_min is None else positive("f_min", f_min, ResonanceError)
    high = high_default if f_max is None else positive("f_max", f_max, ResonanceError)
    check_band(x.size, ts, low, high, source)
    spectra = [estimate_spectrum(x, ts, excitation, int(math.ceil(8.0 / (low * ts))), source,
                                 estimator)]
    if f_max is None:
        high = _excited_top_or_explain(spectra[0], high, low, f_min, x.size, ts)
    fit, spec = _refine(spectra, ts, x.size, low, high, n_modes, kind, min_prominence,
                        lambda length: [estimate_spectrum(x, ts, excitation, length, source,
                                                          estimator)])
    if excitation is None:
        return fit, spec
    return with_time_domain_dampings(fit, [x], [np.asarray(excitation, float)], ts), spec


def with_time_domain_dampings(fit: ModeFit, signals, excitations, period: float) -> ModeFit:
    """``fit`` with each damping the spectrum left unresolved read by ERA from the
    force-driven records (:mod:`cmmsd.analysis.realization`): resolved where ERA resolves
    it, else unresolved with ERA's reason added to the spectrum's."""
    from dataclasses import replace

    from .realization import time_domain_dampings

    if all(m.resolved for m in fit.modes):
        return fit
    readings = time_domain_dampings(signals, excitations, period,
                                    [m.frequency for m in fit.modes], fit.band[1])
    modes = []
    for mode, reading in zip(fit.modes, readings):
        if mode.resolved:
            modes.append(mode)
        elif reading.reason is None:
            modes.append(replace(mode, damping=reading.damping, damping_std=reading.damping_std,
                                 damping_reason=None, damping_bound=None,
                                 damping_source="time domain (ERA on the force and "
                                                "acceleration)"))
        else:
            modes.append(replace(mode, damping_reason=f"{mode.damping_reason}; in the time "
                                 f"domain: {reading.reason}"))
    return replace(fit, modes=tuple(modes))


EXCITED_BAND = 1e-3  # an FRF is read where the input's PSD is above this share of its peak


def excited_band_top(spec: MeasuredSpectrum, high: float) -> float:
    """The highest frequency [Hz] up to ``high`` where an FRF's input still excites the
    axis (its PSD above ``EXCITED_BAND`` of its peak): beyond it the FRF is noise."""
    if spec.input_power is None:
        return high
    f, pxx = spec.frequencies, spec.input_power
    inside = (f > 0) & (f <= high)
    strong = inside & (pxx >= EXCITED_BAND * float(np.max(pxx[inside])))
    return min(high, float(f[np.flatnonzero(strong)[-1]])) if np.any(strong) else high


def _excited_top_or_explain(spec: MeasuredSpectrum, high: float, low: float,
                            f_min: float | None, samples: int, period: float) -> float:
    """The FRF's default top (:func:`excited_band_top`), or, where it leaves no band above
    the lowest frequency the record resolves, an error that says why and what works."""
    top = excited_band_top(spec, high)
    if top > low:
        return top
    duration = samples * period
    # with the default --fmin (32 / T) no lower --fmin helps: the lowest the record allows
    # (16 / T) leaves below this top fewer than the 8 bins a fit needs even at the finest
    # bins (a quarter record's, 4 / T wide); a --fmin the user gave may be lowered
    longer = 48.0 / max(top, 1e-12)  # the record whose 32 / T falls a third below it
    lower = (f", --fmin well below {top:.3g} Hz (this record allows {16.0 / duration:.3g})"
             if f_min is not None and top - 16.0 / duration >= 32.0 / duration else "")
    raise ResonanceError(
        "band", f"{low:.3g}-{top:.3g} Hz",
        f"is empty: the record's input excites the axis only up to {top:.3g} Hz (its PSD "
        f"above {EXCITED_BAND:g} of its peak), and "
        + (f"the {duration:.3g} s record resolves modes from {low:.3g} Hz (32 / its length, "
           "the default --fmin)" if f_min is None else f"--fmin is {low:.3g} Hz")
        + ". A positioning move's log excites little above its own bandwidth, so it is no "
        "resonance test: record a sweep or broadband excitation, or a record of at least "
        f"{longer:.3g} s for modes below {top:.3g} Hz; give --fmax for the FRF's band "
        f"anyway{lower}, or --no-input for the acceleration's PSD alone (its peaks are reported "
        "only where they stand above the noise)")


def _refine(spectra, period, samples, low, high, n_modes, kind, min_prominence, recompute):
    spec = average_spectra(spectra)
    fit = identify_modes(spec, f_min=low, f_max=high, n_modes=n_modes, kind=kind,
                         min_prominence=min_prominence)
    longest = samples // 4  # a quarter of the record: 7 half-overlapping averages
    current = spec.segment_length or samples
    narrowest = min(2.0 * m.fitted_damping * m.frequency for m in fit.modes)
    # the segment that puts TARGET_BANDWIDTH_BINS bins across the narrowest mode: longer
    # when the first pass was too coarse, shorter (more averages, less scatter) when it
    # was finer than the modes need; never below 64 samples or the lowest mode's 4 bins
    lowest = min(m.frequency for m in fit.modes)
    shortest = max(64, int(math.ceil(4.0 / (lowest * period))))
    wanted = int(math.ceil(TARGET_BANDWIDTH_BINS / (max(narrowest, 1e-12) * period)))
    wanted = min(longest, max(shortest, wanted))
    if wanted < current and not all(m.resolved or m.bandwidth_bins >= 2 * TARGET_BANDWIDTH_BINS
                                    for m in fit.modes):
        wanted = current  # coarser bins only for widths the first pass saw clearly
    if abs(wanted - current) > 0.25 * current and wanted != current:
        other = average_spectra(recompute(wanted))
        # the same modes, on the new bins: each one's highest bin near its frequency
        f = other.frequencies
        peaks = []
        for mode in fit.modes:
            reach = max(2.0 * other.bin_width, mode.fitted_damping * mode.frequency)
            near = np.flatnonzero(np.abs(f - mode.frequency) <= reach)
            if near.size:
                peaks.append(int(near[np.argmax(other.power[near])]))
        try:
            fit = identify_modes(other, f_min=low, f_max=high, n_modes=n_modes, kind=kind,
                                 min_prominence=min_prominence, peaks=sorted(set(peaks)))
            spec = other
        except ResonanceError:  # the fit fails at that resolution: keep the first
            pass
    return fit, spec


@checked(ResonanceError)
def identify_records(signals: list[np.ndarray], period: float,
                     excitations: list[np.ndarray | None] | None = None, *,
                     f_min: float | None = None, f_max: float | None = None, n_modes: int = 3,
                     kind: str = "accelerance", min_prominence: float = 2.0,
                     sources: list[str] | None = None, sweep=None, estimator: str = "h1"
                     ) -> tuple[ModeFit, MeasuredSpectrum]:
    """Several records of one axis at one sampling period: their spectra (with one
    segment length, the shortest record's choice) averaged, then fitted. With ``sweep``
    (a :class:`cmmsd.analysis.excitation.SweepInput`), each PSD is divided by the sweep's
    input and the band is cut to the swept one."""
    if not signals:
        raise ResonanceError("signals", [], "give at least one record")
    excitations = excitations or [None] * len(signals)
    sources = sources or [f"record {i + 1}" for i in range(len(signals))]
    xs = [finite_array(f"{name}: signal", s, ResonanceError, shape=(None,))
          for name, s in zip(sources, signals)]
    ts = positive("period", period, ResonanceError)
    if not 1e-9 <= ts <= 1e3:
        raise ResonanceError("period", ts, "must be a sampling period in [1e-9, 1e3] s")
    shortest = min(x.size for x in xs)
    low_default, high_default = default_band(shortest, ts)
    low = low_default if f_min is None else positive("f_min", f_min, ResonanceError)
    high = high_default if f_max is None else positive("f_max", f_max, ResonanceError)
    if sweep is not None:
        if any(u is not None for u in excitations):
            raise ResonanceError("sweep", "a known sweep input", "applies to records without "
                                 "a measured input (an FRF divides its own input out)")
        low = max(low, sweep.min_freq) if f_min is None else low
        high = min(high, sweep.max_freq) if f_max is None else high
    for x, name in zip(xs, sources):
        check_band(x.size, ts, low, high, name)

    def compute(length):
        spectra = [estimate_spectrum(x, ts, u, length, name, estimator)
                   for x, u, name in zip(xs, excitations, sources)]
        return spectra if sweep is None else [sweep.divide(s) for s in spectra]

    length = int(math.ceil(8.0 / (low * ts)))
    if sweep is not None:  # a narrow swept band still gets 64 bins (within 7 averages)
        length = min(max(length, int(math.ceil(64.0 / ((high - low) * ts)))), shortest // 4)
    first = compute(length)
    if f_max is None:
        high = _excited_top_or_explain(average_spectra(first), high, low, f_min, shortest, ts)
    fit, spec = _refine(first, ts, shortest, low, high, n_modes, kind, min_prominence, compute)
    if all(u is not None for u in excitations):  # force-driven: ERA for what is open
        fit = with_time_domain_dampings(fit, xs, [np.asarray(u, float) for u in excitations],
                                        ts)
    return (fit if sweep is None else sweep.checked(fit)), spec


@checked(ResonanceError)
def identify_resonances(signal: np.ndarray, period: float,
                        excitation: np.ndarray | None = None, *, f_min: float = 1.0,
                        f_max: float | None = None, n_modes: int = 3,
                        min_prominence: float = 2.0, kind: str = "accelerance",
                        estimator: str = "h1") -> tuple[list[Mode], MeasuredSpectrum]:
    """The ``n_modes`` most prominent resonances between ``f_min`` and ``f_max`` [Hz] of
    an acceleration record (``f_max`` defaults to 0.8 of the Nyquist frequency): the modes
    by frequency and the spectrum they were read from."""
    if isinstance(n_modes, bool) or not isinstance(n_modes, int) or n_modes < 1:
        raise ResonanceError("n_modes", n_modes, "must be an integer >= 1")
    fit, spec = identify_record(signal, period, excitation, f_min=f_min, f_max=f_max,
                                n_modes=n_modes, kind=kind, min_prominence=min_prominence,
                                estimator=estimator)
    return list(fit.modes), spec
