"""Several modes fitted jointly to a measured spectrum, with what the record can resolve.

**The spectrum.** A record of acceleration gives the Welch power spectral density (Hann
window, half-overlapping segments, scipy's ``welch``); with a measured input (force,
torque) the H1 frequency response ``P_xy / P_xx`` and its coherence. A spectrum may also
come as a table (Klipper's processed PSD); then the number of averages is unknown.

**The model.** The response of K real modes is a sum of modal terms plus a residual
constant (the rigid-body term and the modes outside the band):

- ``kind="accelerance"`` (acceleration over force, or an acceleration PSD under a
  broadband force): ``H(f) = R0 + sum_k r_k (-f^2) / D_k(f)``;
- ``kind="transmissibility"`` (acceleration over the commanded motion's acceleration,
  a motion-driven axis such as a printer's toolhead during Klipper's sweep):
  ``H(f) = R0 + sum_k r_k (f_k^2 + 2 j z_k f_k f) / D_k(f)``;

with ``D_k(f) = f_k^2 - f^2 + 2 j z_k f_k f`` and real (signed) residues r_k; the model
power is ``|H|^2 + n0 (f / f_ref)^s`` (a floor: the sensor's noise, or a background that
slopes, as a power law pivoting at the fitted band's geometric mean). The fit is to the *expected*
Welch estimate: the model power convolved with the Hann window's spectral kernel (a
PSD), or the response convolved with it before its magnitude is taken (an H1 FRF, whose
cross-spectrum smears H itself), so a peak only a few bins wide is not read as wider
than it is. With the residual constant free, the two kinds span one family
(transmissibility = 1 - accelerance term by term): the kind sets the start and the
residues' meaning, not what can be fitted. The fit is of the logarithms
(a Welch estimate scatters like a scaled chi-square, whose logarithm has a constant
variance), by scipy's ``least_squares`` with bounds; several sign patterns of the
residues start it and the best is kept.

**The uncertainty.** The covariance is ``s^2 (J^T J)^+`` from the fit's Jacobian, with
``s^2`` the residuals' variance (never below the scatter a Welch estimate of that many
averages has) inflated by the bins' correlation when neighbouring bins are fitted (a
Hann window's neighbours are correlated: ``HANN_BIN_CORRELATION``); a broad mode is
fitted on every few bins only (about 16 across its half-power band), nearly
independent. Measured on 24 records of a 45 Hz mode: the errors scatter 0.9-1.2 times the
reported standard deviation (``tests/reference/test_mode_identification.py``).

**The verdict.** The frequency is always reported, with its standard deviation (never 0:
a degenerate fit falls back to the bin width and says so). The damping is reported only
when the record resolves it: the half-power bandwidth ``2 z f`` spans at least
``MIN_BANDWIDTH_BINS`` bins, the fit is not on a bound of the damping and its relative
standard deviation is at most ``MAX_RELATIVE_DAMPING_STD``; otherwise ``damping`` is
None, ``damping_reason`` says why and ``damping_bound`` is an upper bound.
"""

from __future__ import annotations

from ..boundary import checked, checked_fields

import itertools
import math
from dataclasses import dataclass

import numpy as np
import scipy.ndimage
import scipy.optimize
import scipy.signal
import scipy.special
import scipy.stats

from ..errors import ParameterError
from ..validation import finite_array, positive

MIN_BANDWIDTH_BINS = 2.0  # the half-power band must span this many bins for a damping
MAX_RELATIVE_DAMPING_STD = 0.07  # a damping is reported only when known to +-7 % (1 std)
# Welch bins of a Hann window are correlated: the periodogram's correlation is (2/3)^2 at
# one bin and (1/6)^2 at two, so a sum over bins carries 1 + 2 (4/9 + 1/36) times the
# variance independent bins would
HANN_BIN_CORRELATION = 1.0 + 2.0 * (4.0 / 9.0 + 1.0 / 36.0)
DAMPING_BOUNDS = (1e-4, 0.5)
MAX_DAMPING_BOUND = 1.0  # critical damping: an unresolved damping's bound stops there
MIN_PEAK_COHERENCE = 0.7  # an FRF's peak counts where the coherence is at least this
UNRESOLVED_FREQUENCY_STD_BINS = 0.25  # the least frequency std of an unresolved peak
FLOOR_SLOPE_BOUND = 8.0  # the floor's power-law exponent, at most this steep
MIN_PEAK_OVER_FLOOR = 3.0  # a mode's own peak power over the fitted noise floor
MIN_LOCAL_SIGNIFICANCE = 5.0  # a peak's prominence over the scatter of the bins around it
MAX_RELATIVE_FREQUENCY_STD = 0.1  # a mode is placed to +-10 % (1 std), or it is no mode
NOISE_FALSE_ALARM = 0.01  # the chance that noise alone puts one peak over the threshold
WELCH_DOF_PER_AVERAGE = 1.89  # chi-square dof per Hann segment at 50 % overlap (Welch 1967)
KINDS = ("accelerance", "transmissibility")
FRF_ESTIMATORS = ("h1", "h2")


class ResonanceError(ParameterError):
    """Invalid signal, spectrum or frequency range for resonance identification."""


@checked_fields(ResonanceError)
@dataclass(frozen=True, eq=False)
class MeasuredSpectrum:
    """A spectrum to identify modes in.

    Attributes:
        frequencies: bin centres [Hz], uniformly spaced, increasing.
        power: PSD [unit^2/Hz] (``kind="psd"``) or ``|H|^2`` (``kind="frf"``).
        kind: "psd" or "frf".
        averages: the Welch averages behind each bin (None when unknown, as for an
            imported table); sets the scatter a bin has at least.
        coherence: the input-output coherence of an FRF (None for a PSD).
        record_duration: the length of the record(s) it came from [s] (None if unknown).
        segment_length: the Welch segment [samples] (None if unknown).
        period: the sampling period [s] (None if unknown).
        source: what it was computed from, for messages.
        input_power: the excitation's PSD of an FRF (None for a PSD): where it is weak,
            the FRF is noise (its default band stops there).
    """

    frequencies: np.ndarray
    power: np.ndarray
    kind: str = "psd"
    averages: float | None = None
    coherence: np.ndarray | None = None
    record_duration: float | None = None
    segment_length: int | None = None
    period: float | None = None
    source: str = "spectrum"
    input_power: np.ndarray | None = None

    def __post_init__(self) -> None:
        f = finite_array("frequencies", self.frequencies, ResonanceError, shape=(None,))
        p = finite_array("power", self.power, ResonanceError, shape=(f.size,))
        if f.size < 8:
            raise ResonanceError(f"{self.source}: frequencies", f"{f.size} bins",
                                 "a spectrum needs at least 8 bins")
        # a table's frequencies are rounded when written: they must lie within a tenth of
        # a bin of a uniform grid
        index = np.arange(f.size, dtype=float)
        step, start = np.polyfit(index, f, 1)
        if np.any(np.diff(f) <= 0) or np.max(np.abs(f - start - step * index)) > 0.1 * step:
            raise ResonanceError(f"{self.source}: frequencies", "not uniformly spaced",
                                 "the bins must be uniformly spaced and increasing")
        if np.any(p < 0):
            raise ResonanceError(f"{self.source}: power", "negative values",
                                 "a power spectrum is >= 0")
        if self.kind not in ("psd", "frf"):
            raise ResonanceError("kind", self.kind, "must be 'psd' or 'frf'")
        object.__setattr__(self, "frequencies", f)
        object.__setattr__(self, "power", p)

    @property
    def bin_width(self) -> float:
        f = self.frequencies
        return float(f[-1] - f[0]) / (f.size - 1)


@dataclass(frozen=True)
class Mode:
    """An identified mode.

    Attributes:
        frequency: undamped natural frequency [Hz] and ``frequency_std``, its standard
            deviation from the fit's covariance (> 0 always).
        damping: the damping ratio, or None when the record does not resolve it
            (``damping_reason`` says why); ``damping_std`` its standard deviation.
        damping_bound: an upper bound of the damping ratio when it is not resolved.
        half_power_damping: the model-free -3 dB bandwidth estimate (None when both
            half-power points are not in the band).
        peak_frequency: the highest bin of the peak [Hz].
        bandwidth_bins: the fitted half-power bandwidth ``2 z f`` in bins.
        residue: the fitted modal residue (signed; in the spectrum's amplitude unit).
        fitted_damping: the fit's damping value even when not resolved (for plotting the
            fitted model; not a measurement then).
        damping_source: what resolved the damping: the spectrum's modal fit, or, from a
            force-driven record, ERA in the time domain (:mod:`cmmsd.analysis.realization`).
    """

    frequency: float
    frequency_std: float
    damping: float | None
    damping_std: float | None
    damping_reason: str | None
    damping_bound: float | None
    half_power_damping: float | None
    peak_frequency: float
    bandwidth_bins: float
    residue: float = 0.0
    fitted_damping: float = 0.0
    damping_source: str = "frequency-domain fit"

    @property
    def resolved(self) -> bool:
        """True when the damping is reported (the record resolves it)."""
        return self.damping is not None

    def to_dict(self) -> dict:
        return {"frequency_hz": self.frequency, "frequency_std_hz": self.frequency_std,
                "damping": self.damping, "damping_std": self.damping_std,
                "damping_resolved": self.resolved, "damping_reason": self.damping_reason,
                "damping_upper_bound": self.damping_bound,
                "half_power_damping": self.half_power_damping,
                "peak_frequency_hz": self.peak_frequency,
                "bandwidth_bins": self.bandwidth_bins, "damping_source": self.damping_source}


@dataclass(frozen=True, eq=False)
class ModeFit:
    """The joint fit: its modes, the model kind, the fitted band and the model power on
    the spectrum's bins (for plots and residual checks)."""

    modes: tuple[Mode, ...]
    kind: str
    band: tuple[float, float]
    fitted: np.ndarray  # mask of the bins the fit used
    model_power: np.ndarray
    residual_std: float  # std of the log residuals [-]


@checked(ResonanceError)
def estimate_spectrum(signal: np.ndarray, period: float, excitation: np.ndarray | None = None,
                      segment_length: int | None = None, source: str = "signal",
                      estimator: str = "h1") -> MeasuredSpectrum:
    """The Welch PSD of ``signal``, or, with ``excitation``, the FRF and coherence:
    ``estimator`` "h1" (``S_uy / S_uu``: unbiased by noise on the response, low by
    noise on the input) or "h2" (``S_yy / S_yu``: unbiased by noise on the input, high
    by noise on the response; Bendat and Piersol)."""
    if estimator not in FRF_ESTIMATORS:
        raise ResonanceError("estimator", estimator, f"must be one of {FRF_ESTIMATORS}")
    x = finite_array("signal", signal, ResonanceError, shape=(None,))
    ts = positive("period", period, ResonanceError)
    if not 1e-9 <= ts <= 1e3:
        raise ResonanceError("period", ts, "must be a sampling period in [1e-9, 1e3] s")
    n = int(segment_length or x.size)
    n = max(8, min(n, x.size))
    fs = 1.0 / ts
    averages = _welch_averages(x.size, n)
    if excitation is None:
        f, p = scipy.signal.welch(x, fs=fs, nperseg=n, detrend="constant")
        return MeasuredSpectrum(f, p, "psd", averages, None, x.size * ts, n, ts, source)
    u = finite_array("excitation", excitation, ResonanceError, shape=(x.size,))
    f, pxx = scipy.signal.welch(u, fs=fs, nperseg=n, detrend="constant")
    _, pyy = scipy.signal.welch(x, fs=fs, nperseg=n, detrend="constant")
    _, pxy = scipy.signal.csd(u, x, fs=fs, nperseg=n, detrend="constant")
    with np.errstate(divide="ignore", invalid="ignore"):
        h2 = (np.abs(pxy / pxx) if estimator == "h1" else pyy / np.abs(pxy)) ** 2
        coherence = np.abs(pxy) ** 2 / (pxx * pyy)
    h2[~np.isfinite(h2)] = 0.0
    coherence[~np.isfinite(coherence)] = 0.0
    return MeasuredSpectrum(f, h2, "frf", averages, np.clip(coherence, 0.0, 1.0),
                            x.size * ts, n, ts, source, pxx)


def _welch_averages(samples: int, segment: int) -> float:
    return float(max(1, (samples - segment) // (segment // 2) + 1))


def _bin_averaged(spectrum: MeasuredSpectrum, centres: np.ndarray, width: float,
                  values: np.ndarray) -> np.ndarray:
    """``values`` (a density on ``spectrum``'s bins, each constant over its bin) averaged
    over the bins of ``width`` centred on ``centres``: the power in each new bin is the
    power the old bins put there."""
    f, step = spectrum.frequencies, spectrum.bin_width
    edges = np.concatenate(([f[0] - step / 2], f + step / 2))
    cumulative = np.concatenate(([0.0], np.cumsum(values * step)))
    upper = np.interp(centres + width / 2, edges, cumulative)
    lower = np.interp(centres - width / 2, edges, cumulative)
    return (upper - lower) / width


def on_common_bins(spectra: list[MeasuredSpectrum]) -> tuple[list[MeasuredSpectrum], str | None]:
    """Spectra of one axis put on one set of bins, to be averaged: those of the coarsest,
    inside the band every spectrum covers, each power bin-averaged (the power each bin
    holds is kept; Klipper's PSDs of one printer come at 1.517 and 1.609 Hz bins). The
    note says what was done (None when the bins already agree)."""
    if len(spectra) < 2 or all(
            s.frequencies.shape == spectra[0].frequencies.shape
            and np.allclose(s.frequencies, spectra[0].frequencies, rtol=1e-9, atol=0.0)
            for s in spectra[1:]):
        return list(spectra), None
    coarsest = max(spectra, key=lambda s: s.bin_width)
    width = coarsest.bin_width
    low = max(s.frequencies[0] - s.bin_width / 2 for s in spectra)
    high = min(s.frequencies[-1] + s.bin_width / 2 for s in spectra)
    f = coarsest.frequencies
    centres = f[(f - width / 2 >= low - 1e-9 * width) & (f + width / 2 <= high + 1e-9 * width)]
    if centres.size < 8:
        raise ResonanceError("spectra", f"bins of {[round(s.bin_width, 6) for s in spectra]} Hz",
                             "must share at least 8 bins of the coarsest to be averaged")
    out = []
    for s in spectra:
        same = s is coarsest or (s.frequencies.shape == f.shape and np.allclose(
            s.frequencies, f, rtol=1e-9, atol=0.0))
        keep = np.isin(f, centres)
        power = s.power[keep] if same else _bin_averaged(s, centres, width, s.power)
        coherence = None if s.coherence is None else (
            s.coherence[keep] if same else np.clip(_bin_averaged(s, centres, width,
                                                                 s.coherence), 0.0, 1.0))
        input_power = None if s.input_power is None else (
            s.input_power[keep] if same else _bin_averaged(s, centres, width, s.input_power))
        # a finer spectrum averaged over a coarser bin has at least its own averages
        out.append(MeasuredSpectrum(centres, power, s.kind, s.averages, coherence,
                                    s.record_duration, s.segment_length, s.period,
                                    s.source if same else f"{s.source} (on {width:.4g} Hz bins)",
                                    input_power))
    note = (f"spectra on bins of {', '.join(f'{s.bin_width:.4g}' for s in spectra)} Hz put on "
            f"the coarsest ({width:.4g} Hz, {centres[0]:.4g}-{centres[-1]:.4g} Hz, the band all "
            "cover), each bin's power kept, then averaged")
    return out, note


def average_spectra(spectra: list[MeasuredSpectrum]) -> MeasuredSpectrum:
    """The mean of several spectra on the same bins (as Klipper averages its files)."""
    if not spectra:
        raise ResonanceError("spectra", [], "give at least one spectrum")
    first = spectra[0]
    for other in spectra[1:]:
        if other.kind != first.kind or other.frequencies.shape != first.frequencies.shape \
                or not np.allclose(other.frequencies, first.frequencies, rtol=1e-9, atol=0.0):
            raise ResonanceError(
                f"{other.source}: bins", f"{other.frequencies.size} bins of "
                f"{other.bin_width:.6g} Hz ({other.kind})",
                f"must equal those of {first.source} ({first.frequencies.size} bins of "
                f"{first.bin_width:.6g} Hz, {first.kind}) to be averaged: record the files "
                "at one sampling rate, or average them separately")
    if len(spectra) == 1:
        return first
    power = np.mean([s.power for s in spectra], axis=0)
    averages = (None if any(s.averages is None for s in spectra)
                else float(sum(s.averages for s in spectra)))
    coherence = (None if any(s.coherence is None for s in spectra)
                 else np.mean([s.coherence for s in spectra], axis=0))
    duration = (None if any(s.record_duration is None for s in spectra)
                else float(sum(s.record_duration for s in spectra)))
    input_power = (None if any(s.input_power is None for s in spectra)
                   else np.mean([s.input_power for s in spectra], axis=0))
    return MeasuredSpectrum(first.frequencies, power, first.kind, averages, coherence,
                            duration, first.segment_length, first.period,
                            f"mean of {len(spectra)} spectra ({first.source}, ...)",
                            input_power)


def _hann_kernel(step: float = 0.25, reach: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """The Hann window's power kernel |W(nu)|^2 at offsets nu [bins], normalised to sum 1:
    the expected Welch estimate is the true PSD convolved with it."""
    length = 256
    window = scipy.signal.windows.hann(length, sym=False)
    nu = np.arange(-reach, reach + step / 2, step)
    phase = np.exp(-2j * np.pi * np.outer(nu, np.arange(length)) / length)
    kernel = np.abs(phase @ window) ** 2
    return nu, kernel / kernel.sum()


_KERNEL = _hann_kernel()


def _response(f: np.ndarray, fn: np.ndarray, z: np.ndarray, r: np.ndarray, r0: float,
              kind: str) -> np.ndarray:
    """The modal sum H(f) (see the module's docstring), f of any shape."""
    f_ = f[..., None]
    d = fn * fn - f_ * f_ + 2j * z * fn * f_
    if kind == "accelerance":
        terms = -(f_ * f_) / d
    else:
        terms = (fn * fn + 2j * z * fn * f_) / d
    return r0 + (terms * r).sum(axis=-1)


def model_power(f: np.ndarray, modes_fn, modes_z, residues, r0: float, noise: float,
                kind: str, bin_width: float | None = None, frf: bool = False) -> np.ndarray:
    """The model's power on ``f`` [Hz]; with ``bin_width``, its expected Welch estimate:
    the power convolved with the Hann kernel (a PSD), or the response convolved with it
    before its magnitude is taken (``frf``: an H1 estimate under a flat input)."""
    fn, z, r = (np.asarray(x, dtype=float) for x in (modes_fn, modes_z, residues))
    if bin_width is None:
        return np.abs(_response(np.asarray(f, dtype=float), fn, z, r, r0, kind)) ** 2 + noise
    nu, kernel = _KERNEL
    grid = np.asarray(f, dtype=float)[:, None] + nu * bin_width
    response = _response(grid, fn, z, r, r0, kind)
    if frf:
        return np.abs(response @ kernel) ** 2 + noise
    return (np.abs(response) ** 2) @ kernel + noise


def _half_power(f: np.ndarray, p: np.ndarray, i: int) -> float | None:
    half = p[i] / 2.0
    lo, hi = i, i
    while lo > 0 and p[lo] > half:
        lo -= 1
    while hi < p.size - 1 and p[hi] > half:
        hi += 1
    if not (p[lo] <= half and p[hi] <= half and lo < i < hi):
        return None
    df = f[1] - f[0]
    f1 = f[lo] + (half - p[lo]) / (p[lo + 1] - p[lo]) * df
    f2 = f[hi - 1] + (p[hi - 1] - half) / (p[hi - 1] - p[hi]) * df
    return float((f2 - f1) / (2.0 * f[i]))


def peak_over_noise(spectrum: MeasuredSpectrum, band: np.ndarray, frequency: float,
                    damping: float) -> tuple[float, float] | None:
    """A peak's mean power over its half-power band against the local floor (the median
    of the bins 3 to 3 + max(5, 16 bins) half-widths away), and the ratio the estimate's
    own scatter reaches there with chance ``NOISE_FALSE_ALARM`` over the band:

    - a PSD: each Welch bin is the floor times chi-square with 1.89 dof per average, over
      its dof (the floor corrected for the chi-square median);
    - an FRF: ``ln |H1|^2`` scatters by ``sqrt(2 (1 - g^2) / (K g^2))`` per bin (Bendat
      and Piersol), ``g^2`` the coherence around the peak and K the averages; a normal
      quantile over the mean of the peak's bins.

    None where it cannot be said: unknown averages (an imported table), an FRF without
    coherence, too few bins around the peak."""
    if spectrum.averages is None or (spectrum.kind == "frf" and spectrum.coherence is None):
        return None
    f, p, df = spectrum.frequencies, spectrum.power, spectrum.bin_width
    half = max(damping * frequency, df / 2.0)
    distance = np.abs(f - frequency)
    near = band & (distance <= half)
    if not np.any(near):
        near = band & (distance <= df)
    ring = band & (distance >= 3.0 * half) & (distance <= 3.0 * half + max(5.0 * half,
                                                                          16.0 * df))
    if np.count_nonzero(near) == 0 or np.count_nonzero(ring) < 6:
        return None
    width = int(np.count_nonzero(near))
    positions = max(1.0, np.count_nonzero(band) / width)
    correlated = width / HANN_BIN_CORRELATION if width > 1 else 1.0  # independent bins
    if spectrum.kind == "frf":
        coherence = float(np.clip(np.median(spectrum.coherence[near | ring]), 1e-3, 1 - 1e-9))
        scatter = math.sqrt(2.0 * (1.0 - coherence) / (spectrum.averages * coherence))
        floor = float(np.median(p[ring]))
        threshold = math.exp(float(scipy.stats.norm.isf(NOISE_FALSE_ALARM / positions))
                             * scatter / math.sqrt(correlated))
        return float(np.mean(p[near])) / max(floor, 1e-300), threshold
    dof = WELCH_DOF_PER_AVERAGE * spectrum.averages
    dof_mean = dof * correlated
    floor = float(np.median(p[ring])) / (float(scipy.stats.chi2.median(dof)) / dof)
    threshold = float(scipy.stats.chi2.isf(NOISE_FALSE_ALARM / positions, dof_mean)) / dof_mean
    return float(np.mean(p[near])) / max(floor, 1e-300), threshold


def log_scatter(spectrum: MeasuredSpectrum, band: np.ndarray) -> float:
    """The standard deviation of the log of one bin: from the Welch averages when known
    (trigamma of their number), and from the bin-to-bin differences of the spectrum
    itself (robustly: median absolute deviation), whichever is larger."""
    logp = np.log(np.maximum(spectrum.power[band], 1e-300))
    measured = 0.0
    if logp.size > 4:
        second = np.diff(logp, 2)  # removes slopes; the variance of a 2nd difference is 6 s^2
        measured = float(1.4826 * np.median(np.abs(second - np.median(second))) / math.sqrt(6))
    expected = 0.0
    if spectrum.coherence is not None and spectrum.averages is not None:
        # an H1 estimate: |H|^2 scatters by 2 sqrt((1 - g^2) / (2 K g^2)) relative
        g2 = np.clip(np.median(spectrum.coherence[band]), 0.01, 0.999)
        expected = 2.0 * math.sqrt((1.0 - g2) / (2.0 * spectrum.averages * g2))
    elif spectrum.averages is not None:
        expected = math.sqrt(float(scipy.special.polygamma(1, spectrum.averages)))
    return max(measured, expected)


def _smoothing_width(spectrum: MeasuredSpectrum, band: np.ndarray) -> int:
    scatter = log_scatter(spectrum, band)
    width = int(min(7, max(1, math.ceil((scatter / 0.1) ** 2))))
    return width + 1 - width % 2


def smoothed_power(spectrum: MeasuredSpectrum, band: np.ndarray) -> np.ndarray:
    """The power averaged in log over a few bins, enough to bring the scatter of one bin
    to about 0.1 in log (for picking peaks and starting the fit, never for the fit)."""
    width = _smoothing_width(spectrum, band)
    logp = np.log(np.maximum(spectrum.power, 1e-300 + np.max(spectrum.power) * 1e-30))
    if width > 1:
        width += 1 - width % 2
        kernel = np.ones(width) / width
        padded = np.pad(logp, width // 2, mode="edge")
        logp = np.convolve(padded, kernel, mode="valid")
    return np.exp(logp)


def find_peaks(spectrum: MeasuredSpectrum, f_min: float, f_max: float, n_modes: int,
               min_prominence: float = 2.0) -> list[int]:
    """The bins of the ``n_modes`` most significant peaks in ``[f_min, f_max]``: each
    stands ``min_prominence`` times and four times the band's log-scatter above its
    surroundings (in the smoothed spectrum), and ``MIN_LOCAL_SIGNIFICANCE`` times the
    scatter of the bins around it; an FRF's peak also has a coherence of at least
    ``MIN_PEAK_COHERENCE`` within three bins. They are ranked by prominence over local
    scatter. Raises if there is none."""
    f, p = spectrum.frequencies, spectrum.power
    band = (f >= f_min) & (f <= f_max) & (f > 0)
    if np.count_nonzero(band) < 8:
        raise ResonanceError(f"{spectrum.source}: band", (f_min, f_max),
                             f"holds {np.count_nonzero(band)} bins of {spectrum.bin_width:.4g} Hz; "
                             "widen --fmin/--fmax or use a longer record (finer bins)")
    smooth = smoothed_power(spectrum, band)
    logp = np.log(smooth)
    scatter = log_scatter(MeasuredSpectrum(f, smooth, spectrum.kind, None, None, None, None,
                                           None, spectrum.source), band)
    threshold = max(math.log(min_prominence), 4.0 * scatter)
    # the band's bins only: a peak must fall by the threshold on both sides inside it
    inside = np.flatnonzero(band)
    peaks, properties = scipy.signal.find_peaks(logp[inside], prominence=threshold)
    candidates = [(int(inside[i]), q) for i, q in zip(peaks, properties["prominences"])]
    # a peak must also stand out of its *local* noise: the scatter of the bins around it
    # (a running median of the second differences), which is larger where the sensor's
    # noise dominates than the band's typical scatter says
    raw = np.log(np.maximum(p, 1e-300 + np.max(p) * 1e-30))
    second = np.abs(np.diff(raw, 2))
    local = scipy.ndimage.median_filter(second, size=41, mode="nearest")
    # |d2| of Gaussian scatter s has a median 0.674 sqrt(6) s; the smoothing divides by
    # the square root of its width
    width = _smoothing_width(spectrum, band)
    local_scatter = np.concatenate([[local[0]], local, [local[-1]]]) / (0.674 * math.sqrt(6)) \
        / math.sqrt(width)
    candidates = [(i, q / max(local_scatter[i], 1e-12)) for i, q in candidates
                  if q >= MIN_LOCAL_SIGNIFICANCE * local_scatter[i]]
    if spectrum.coherence is not None:
        # a resonance of an FRF is coherent with the input around it (at a peak narrower
        # than a bin the H1 coherence dips, so the best of a few bins counts); where the
        # coherence is low all around, the peak is the noise's
        candidates = [(i, q) for i, q in candidates
                      if float(np.max(spectrum.coherence[max(0, i - 3):i + 4]))
                      >= MIN_PEAK_COHERENCE]
    if not candidates:
        raise ResonanceError(f"{spectrum.source}: spectrum", "no peak above the noise",
                             f"between {f_min:g} and {f_max:g} Hz no peak stands "
                             f"{math.exp(threshold):.3g} times above its surroundings (the "
                             f"noise scatters by {scatter:.2g} in log); record with a stronger "
                             "excitation or a longer record, or change --fmin/--fmax")
    # the most significant: prominence over the local scatter
    chosen = [i for i, _ in sorted(candidates, key=lambda item: -item[1])[:n_modes]]
    return sorted(chosen)


@checked(ResonanceError)
def identify_modes(spectrum: MeasuredSpectrum, *, f_min: float | None = None,
                   f_max: float | None = None, n_modes: int = 3, kind: str = "accelerance",
                   min_prominence: float = 2.0, peaks: list[int] | None = None) -> ModeFit:
    """Fit up to ``n_modes`` modes jointly (see the module's docstring).

    Args:
        spectrum: the measured spectrum.
        f_min, f_max: the band [Hz] (default: the spectrum's, above 0).
        n_modes: the most prominent peaks to fit, at most.
        kind: "accelerance" or "transmissibility", the modal terms' kind.
        min_prominence: a peak stands this many times above its surroundings.
        peaks: the bins to fit (default: :func:`find_peaks`).
    """
    if kind not in KINDS:
        raise ResonanceError("kind", kind, f"must be one of {KINDS}")
    if isinstance(n_modes, bool) or not isinstance(n_modes, int) or not 1 <= n_modes <= 50:
        raise ResonanceError("n_modes", n_modes, "must be an integer in [1, 50]")
    f, p = spectrum.frequencies, spectrum.power
    df = spectrum.bin_width
    # by default the bins that hold data: a table's bins of exactly zero power (Klipper's
    # below its test band) are no measurement, and their log would swamp the fit
    held = f[(f > 0) & (p > 0)] if np.any((f > 0) & (p > 0)) else f[f > 0]
    low = float(held[0]) if f_min is None else positive("f_min", f_min, ResonanceError)
    high = float(held[-1]) if f_max is None else positive("f_max", f_max, ResonanceError)
    if low >= high:
        raise ResonanceError("f_min", low, f"must be below f_max = {high:g} Hz")
    chosen = peaks if peaks is not None else find_peaks(spectrum, low, high, n_modes,
                                                        min_prominence)
    band = (f >= low) & (f <= high) & (f > 0)
    # starts: the peak bin and the half-power damping of the smoothed spectrum (the raw
    # one's scatter makes crossings early), or a width of 1.5 bins
    smooth = smoothed_power(spectrum, band)
    fn0, z0 = [], []
    for i in chosen:
        half = _half_power(f, smooth, i)
        fn0.append(float(f[i]))
        z0.append(float(np.clip(half if half else 1.5 * df / f[i], 2e-4, 0.3)))
    fn0, z0 = np.array(fn0), np.array(z0)
    # the fitted bins: a neighbourhood of each peak, several half-power widths wide, at a
    # stride that keeps about 16 bins across each half-power band (a broad mode does not
    # need every bin of a spectrum made fine for a narrow one, and fewer, farther bins are
    # less correlated); near every peak the finest stride any mode asks for wins
    stride = np.full(f.size, np.iinfo(np.int64).max, dtype=np.int64)
    for fk, zk in zip(fn0, z0):
        reach = max(10.0 * zk * fk, 16.0 * df)
        near = (f >= fk - reach) & (f <= fk + reach)
        step = max(1, int(2.0 * zk * fk / (16.0 * df)))
        stride[near] = np.minimum(stride[near], step)
    index = np.arange(f.size)
    fitted = band & (stride < np.iinfo(np.int64).max) & (index % np.maximum(stride, 1) == 0)
    thinned = int(np.max(np.where(fitted, stride, 1)))
    scale = float(np.median(p[fitted])) or float(np.max(p[fitted])) or 1.0
    pf = np.maximum(p[fitted] / scale, 1e-300)
    ff = f[fitted]
    weights = np.ones(ff.size)
    if spectrum.coherence is not None:  # an H1 FRF scatters by sqrt((1 - g^2) / g^2)
        g2 = np.clip(spectrum.coherence[fitted], 0.01, 0.999)
        weights = np.sqrt(g2 / (1.0 - g2))
        weights = weights / np.sqrt(np.mean(weights ** 2))
    k = len(chosen)
    n_params = 3 * k + 3
    floor_start = max(float(np.quantile(pf, 0.05)) * 0.1, 1e-12)
    lower = np.concatenate([np.maximum(fn0 - 4.0 * np.maximum(z0 * fn0, df), low),
                            np.full(k, math.log(DAMPING_BOUNDS[0])), np.full(k, -np.inf),
                            [-np.inf, math.log(1e-14), -FLOOR_SLOPE_BOUND]])
    upper = np.concatenate([np.minimum(fn0 + 4.0 * np.maximum(z0 * fn0, df), high),
                            np.full(k, math.log(DAMPING_BOUNDS[1])), np.full(k, np.inf),
                            [np.inf, math.log(max(float(pf.max()), 1e-12)), FLOOR_SLOPE_BOUND]])
    logp_measured = np.log(pf)

    reference = math.exp(float(np.mean(np.log(ff))))  # the floor's power law pivots here
    floor_shape = np.log(ff / reference)

    def unpack(theta):
        # the floor n0 (f / f_ref)^s: a sensor's noise, or a background that slopes
        noise = math.exp(theta[3 * k + 1]) * np.exp(theta[3 * k + 2] * floor_shape)
        return theta[:k], np.exp(theta[k:2 * k]), theta[2 * k:3 * k], theta[3 * k], noise

    nu, kernel = _KERNEL
    grid = ff[:, None] + nu * df  # the Hann kernel's offsets around each fitted bin
    grid2 = grid * grid
    kind_sign = 1.0 if kind == "accelerance" else -1.0  # transmissibility = 1 - accelerance
    frf = spectrum.kind == "frf"

    def terms(theta):
        fn, z, r, r0, noise = unpack(theta)
        d = fn * fn - grid2[..., None] + 2j * z * fn * grid[..., None]
        g = -grid2[..., None] / d
        if kind != "accelerance":
            g = 1.0 - g  # (f_k^2 + 2 j z_k f_k f) / D_k = 1 + f^2 / D_k
        h = r0 + g @ r
        if frf:  # H1 = smeared cross-spectrum over the flat input's: H itself is smeared
            hs = h @ kernel
            power = np.abs(hs) ** 2 + noise
        else:
            hs = None
            power = (np.abs(h) ** 2) @ kernel + noise
        return fn, z, r, noise, d, g, h, hs, power

    def residuals(theta):
        power = terms(theta)[-1]
        return weights * (np.log(np.maximum(power, 1e-300)) - logp_measured)

    def jacobian(theta):
        # analytic: d log P = dP / P, dP = 2 Re(conj(H) dH) convolved with the kernel
        fn, z, r, noise, d, g, h, hs, power = terms(theta)
        common = kind_sign * grid2[..., None] / (d * d)  # d g / d D times -1 (accelerance)
        dh = np.empty(grid.shape + (n_params,), dtype=complex)
        dh[..., :k] = r * common * (2.0 * fn + 2j * z * grid[..., None])
        dh[..., k:2 * k] = r * common * (2j * fn * grid[..., None]) * z
        dh[..., 2 * k:3 * k] = g
        dh[..., 3 * k] = 1.0
        dh[..., 3 * k + 1:] = 0.0
        if frf:
            dhs = np.einsum("m,nmp->np", kernel, dh)
            dp = 2.0 * np.real(np.conj(hs)[:, None] * dhs)
        else:
            dp = np.einsum("m,nmp->np", kernel, 2.0 * np.real(np.conj(h)[..., None] * dh))
        dp[:, 3 * k + 1] = noise
        dp[:, 3 * k + 2] = noise * floor_shape
        return weights[:, None] * dp / np.maximum(power, 1e-300)[:, None]

    best = None
    for signs in itertools.product((1.0, -1.0), repeat=k - 1):
        residue_signs = np.concatenate([[1.0], signs])
        heights = np.array([pf[np.argmin(np.abs(ff - fk))] for fk in fn0])
        r_start = residue_signs * np.sqrt(heights) * 2.0 * z0
        start = np.concatenate([fn0, np.log(z0), r_start, [0.0],
                                [math.log(min(floor_start, float(pf.max()) * 0.5)), 0.0]])
        margin = 1e-9 * (1.0 + np.abs(start))
        start = np.clip(start, np.where(np.isfinite(lower), lower + margin, lower),
                        np.where(np.isfinite(upper), upper - margin, upper))
        try:
            result = scipy.optimize.least_squares(residuals, start, jac=jacobian,
                                                  bounds=(lower, upper), x_scale="jac",
                                                  max_nfev=500)
        except (ValueError, np.linalg.LinAlgError):
            continue
        if np.all(np.isfinite(result.x)) and (best is None or result.cost < best.cost):
            best = result
    if best is None:
        raise ResonanceError(f"{spectrum.source}: fit", "failed from every start",
                             "the spectrum cannot be fitted by the modal model; narrow "
                             "--fmin/--fmax around the peaks")
    fn, z, r, r0, noise = unpack(best.x)
    # a mode whose own peak does not rise above the fitted noise floor is the noise's
    # bump, not a resonance: fit again without it
    peak_power = (r / (2.0 * z)) ** 2
    floor_at = math.exp(best.x[3 * k + 1]) * (fn / reference) ** best.x[3 * k + 2]
    weak = [j for j in range(k) if peak_power[j] < MIN_PEAK_OVER_FLOOR * floor_at[j]]
    if weak and len(weak) == k:
        raise ResonanceError(f"{spectrum.source}: spectrum", "no peak above the noise",
                             f"between {low:g} and {high:g} Hz the peaks found "
                             f"({', '.join(f'{fn[j]:.4g} Hz' for j in weak)}) do not rise "
                             f"{MIN_PEAK_OVER_FLOOR:g} times above the fitted noise floor; "
                             "record with a stronger excitation or a longer record, or "
                             "change --fmin/--fmax")
    if weak and peaks is None:
        kept = [i for j, i in enumerate(chosen) if j not in weak]
        return identify_modes(spectrum, f_min=low, f_max=high, n_modes=n_modes, kind=kind,
                              min_prominence=min_prominence, peaks=kept)
    n_points = ff.size
    dof = max(1, n_points - n_params)
    scatter = log_scatter(spectrum, band)
    variance = max(float(np.sum(best.fun ** 2)) / dof, scatter ** 2)
    if thinned < 3:  # bins two or more apart are nearly uncorrelated
        variance *= HANN_BIN_CORRELATION
    jac = np.asarray(best.jac, dtype=float)
    # nuisance parameters that stopped mattering (a noise floor pushed to its bound far
    # below the spectrum) have a zero column: they are held fixed, not counted as free
    norms = np.linalg.norm(jac, axis=0)
    free = norms > 1e-8 * max(float(norms.max()), 1e-300)
    free[:3 * k] = True  # the modes' own parameters always count
    cov = np.full((n_params, n_params), np.nan)
    degenerate = not np.all(np.isfinite(jac))
    if not degenerate:
        sub = jac[:, free]
        singular = np.linalg.svd(sub, compute_uv=False)
        degenerate = singular.size == 0 or singular[-1] <= 1e-10 * singular[0]
        cov[np.ix_(free, free)] = np.linalg.pinv(sub.T @ sub) * variance
    model_all = np.full(f.shape, np.nan)
    band_floor = math.exp(best.x[3 * k + 1]) * (f[band] / reference) ** best.x[3 * k + 2]
    model_all[band] = model_power(f[band], fn, z, r, r0, band_floor, kind, df,
                                  spectrum.kind == "frf") * scale
    modes = []
    for j, i in enumerate(chosen):
        f_std = math.sqrt(cov[j, j]) if np.isfinite(cov[j, j]) and cov[j, j] > 0 else 0.0
        zlog_std = (math.sqrt(cov[k + j, k + j])
                    if np.isfinite(cov[k + j, k + j]) and cov[k + j, k + j] > 0 else 0.0)
        bandwidth = 2.0 * z[j] * fn[j] / df
        reason = None
        on_bound = (best.x[k + j] <= lower[k + j] + 0.02
                    or best.x[k + j] >= upper[k + j] - 0.02)
        if degenerate or f_std == 0.0 or zlog_std == 0.0:
            reason = ("the fit is degenerate (its Jacobian is singular): the frequency's "
                      "standard deviation is the bin width")
            f_std = max(f_std, df)
        elif bandwidth < MIN_BANDWIDTH_BINS:
            # a peak narrower than the bins is the window's shape: its centre is known to
            # a fraction of a bin at best, whatever the fit's curvature says
            f_std = max(f_std, UNRESOLVED_FREQUENCY_STD_BINS * df)
            needed = MIN_BANDWIDTH_BINS * df / (2.0 * z[j] * fn[j])
            reason = (f"the half-power bandwidth ({2 * z[j] * fn[j]:.3g} Hz) spans "
                      f"{bandwidth:.2g} bins of {df:.3g} Hz, fewer than "
                      f"{MIN_BANDWIDTH_BINS:g}: the record does not resolve it (bins "
                      f"{needed:.2g} times finer, a record that much longer, would)")
        elif on_bound:
            reason = "the fitted damping sits on its bound"
        elif zlog_std > MAX_RELATIVE_DAMPING_STD:
            reason = (f"the fit leaves it uncertain by {100 * zlog_std:.0f} % (more than "
                      f"{100 * MAX_RELATIVE_DAMPING_STD:.0f} %)")
        if f_std < 1e-9 * fn[j]:  # a numerically exact fit of noise-free data
            f_std = 1e-9 * fn[j]
        if reason is None:
            damping, damping_std, bound = float(z[j]), float(z[j] * zlog_std), None
        else:
            damping, damping_std = None, None
            # an upper bound: the fit's value two of its (log) stds up, never below what
            # the bins can show or the peak's half-power width (a model-free, window-
            # broadened and so high reading), and never above critical damping, where a
            # mode no longer rings (beyond it the bound says nothing)
            half_power = _half_power(f, p, i)
            bound = float(min(max(z[j] * (1.0 + 2.0 * max(zlog_std, 0.0)),
                                  MIN_BANDWIDTH_BINS * df / (2.0 * fn[j]),
                                  half_power or 0.0), MAX_DAMPING_BOUND))
        modes.append(Mode(frequency=float(fn[j]), frequency_std=float(f_std), damping=damping,
                          damping_std=damping_std, damping_reason=reason, damping_bound=bound,
                          half_power_damping=_half_power(f, p, i), peak_frequency=float(f[i]),
                          bandwidth_bins=float(bandwidth), residue=float(r[j] * math.sqrt(scale)),
                          fitted_damping=float(z[j])))
    # a "mode" the fit cannot place within MAX_RELATIVE_FREQUENCY_STD is a broad bump of
    # the spectrum's shape (a knee, the noise's ripple) that a very damped term absorbed,
    # and a peak that stands above the noise floor around it by less than the estimate's
    # own scatter reaches by chance over the band is the noise's: neither is a resonance,
    # so each is dropped and the rest fitted again
    unplaced, why = [], []
    for j, m in enumerate(modes):
        if m.frequency_std > MAX_RELATIVE_FREQUENCY_STD * m.frequency:
            unplaced.append(j)
            why.append(f"{m.frequency:.4g} +- {m.frequency_std:.2g} Hz: not placed within "
                       f"{100 * MAX_RELATIVE_FREQUENCY_STD:.0f} % of its frequency")
        elif (standing := peak_over_noise(spectrum, band, m.frequency, m.fitted_damping)) \
                is not None and standing[0] < standing[1]:
            unplaced.append(j)
            why.append(f"{m.frequency:.4g} Hz: {standing[0]:.3g} times the noise floor "
                       f"around it, where the noise alone reaches {standing[1]:.3g} times "
                       f"(false alarm {NOISE_FALSE_ALARM:g})")
    if unplaced and len(unplaced) == k:
        raise ResonanceError(f"{spectrum.source}: spectrum", "no peak above the noise",
                             f"between {low:g} and {high:g} Hz the peaks found are the "
                             f"spectrum's shape or its noise, not resonances ({'; '.join(why)}); "
                             "record with a stronger excitation or a longer record, or "
                             "change --fmin/--fmax")
    if unplaced:
        kept = [i for j, i in enumerate(chosen) if j not in unplaced]
        return identify_modes(spectrum, f_min=low, f_max=high, n_modes=n_modes, kind=kind,
                              min_prominence=min_prominence, peaks=kept)
    order = np.argsort([m.frequency for m in modes])
    residual_std = float(np.sqrt(np.mean(best.fun ** 2)))
    return ModeFit(tuple(modes[i] for i in order), kind, (low, high), fitted, model_all,
                   residual_std)
