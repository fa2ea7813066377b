"""The known input of a resonance test, divided out of the measured spectrum.

A motion-driven test does not shake the axis with white noise. Klipper's
``TEST_RESONANCES`` moves the toolhead back and forth. At the test frequency f it
accelerates by ``accel_per_hz * f`` in each direction in turn: a square wave whose
frequency sweeps from ``min_freq`` to ``max_freq`` at ``hz_per_sec``. Read as white, that
input tilts the measured PSD by f^2. The tilt pulls a mode's peak towards higher
frequencies and its flank towards lower ones: a 42 Hz mode read at 31.8 Hz on a simulated
sweep.

The input's power spectral density, for a sweep that is slow next to the frequency
(a few hundred cycles per hertz)::

    S_in(f) = A(f)^2 / (2 r T),   A(f) = (4 / pi) accel_per_hz f,

for f in [min_freq, max_freq]. Here A is the amplitude of the square wave's fundamental,
r = hz_per_sec, and T is the record's length, over which Welch averages. The odd
harmonics add sum 1/k^5 - 1 = 0.45 % and are left out. Outside the sweep's band the input
is not known, so the spectrum is cut to the band. Dividing by S_in turns the acceleration
PSD into the squared transmissibility ``|T(f)|^2`` (toolhead acceleration over commanded
acceleration, 1 at low frequency). The modal fit's ``transmissibility`` kind fits exactly
this. The division leaves the estimate's statistics alone: every bin is scaled by a
smooth known factor, so the scatter of its logarithm is the Welch estimate's.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..boundary import checked_fields
from ..validation import positive
from .modes import MeasuredSpectrum, ModeFit, ResonanceError

# Klipper's documented defaults for [resonance_tester] (Config_Reference, as of 2025-08)
KLIPPER_ACCEL_PER_HZ = 75e-3  # [m/s^2 per Hz]: 75 mm/s^2/Hz
KLIPPER_HZ_PER_SEC = 1.0
KLIPPER_MIN_FREQ = 5.0
KLIPPER_MAX_FREQ = 135.0
SQUARE_WAVE_FUNDAMENTAL = 4.0 / math.pi
# a sweep reads a mode's damping only when it takes at least this many of the mode's time
# constants 1/(zeta omega) to cross the half-power band 2 zeta f (4 pi zeta^2 f^2 / r):
# faster, the response lags the sweep and the peak broadens, so the damping reads high
# (a 21 Hz mode at damping 0.02 swept at 1 Hz/s: 2.2 time constants, read 0.025 +- 0.001)
MIN_SWEEP_TIME_CONSTANTS = 10.0


@checked_fields(ResonanceError)
@dataclass(frozen=True)
class SweepInput:
    """A swept square-wave acceleration input (Klipper's ``TEST_RESONANCES``).

    Attributes:
        accel_per_hz: the acceleration per test frequency [m/s^2 per Hz].
        hz_per_sec: the sweep's rate [Hz/s].
        min_freq, max_freq: the swept band [Hz].
    """

    accel_per_hz: float = KLIPPER_ACCEL_PER_HZ
    hz_per_sec: float = KLIPPER_HZ_PER_SEC
    min_freq: float = KLIPPER_MIN_FREQ
    max_freq: float = KLIPPER_MAX_FREQ

    def __post_init__(self) -> None:
        for name in ("accel_per_hz", "hz_per_sec", "min_freq", "max_freq"):
            object.__setattr__(self, name, positive(name, getattr(self, name), ResonanceError))
        if not self.min_freq < self.max_freq:
            raise ResonanceError("min_freq", self.min_freq,
                                 f"must be below max_freq = {self.max_freq:g} Hz")

    @property
    def duration(self) -> float:
        """The sweep's length [s]."""
        return (self.max_freq - self.min_freq) / self.hz_per_sec

    def input_power(self, frequencies: np.ndarray, record_duration: float | None = None
                    ) -> np.ndarray:
        """S_in(f) [(m/s^2)^2/Hz] on ``frequencies`` (0 outside the swept band), averaged
        over a record of ``record_duration`` seconds (default: the sweep's length)."""
        f = np.asarray(frequencies, dtype=float)
        length = self.duration if record_duration is None else float(record_duration)
        amplitude = SQUARE_WAVE_FUNDAMENTAL * self.accel_per_hz * f
        inside = (f >= self.min_freq) & (f <= self.max_freq)
        return np.where(inside, amplitude ** 2 / (2.0 * self.hz_per_sec * length), 0.0)

    def divide(self, spectrum: MeasuredSpectrum) -> MeasuredSpectrum:
        """The squared transmissibility: ``spectrum``'s PSD over S_in, on the swept band."""
        if spectrum.kind != "psd":
            raise ResonanceError(f"{spectrum.source}: kind", spectrum.kind,
                                 "the sweep's input divides a PSD; an FRF has its input "
                                 "divided out already")
        f = spectrum.frequencies
        inside = (f >= self.min_freq) & (f <= self.max_freq)
        if np.count_nonzero(inside) < 8:
            raise ResonanceError(f"{spectrum.source}: band", f"{f[0]:g}-{f[-1]:g} Hz",
                                 f"must overlap the sweep's {self.min_freq:g}-"
                                 f"{self.max_freq:g} Hz by at least 8 bins")
        s_in = self.input_power(f[inside], spectrum.record_duration)
        coherence = None if spectrum.coherence is None else spectrum.coherence[inside]
        return MeasuredSpectrum(f[inside], spectrum.power[inside] / s_in, "psd",
                                spectrum.averages, coherence, spectrum.record_duration,
                                spectrum.segment_length, spectrum.period,
                                f"{spectrum.source} / sweep input", None)

    def time_constants_across(self, frequency: float, damping: float) -> float:
        """The mode's time constants spent crossing its half-power band."""
        return 4.0 * math.pi * damping ** 2 * frequency ** 2 / self.hz_per_sec

    def checked(self, fit: ModeFit) -> ModeFit:
        """``fit`` with every damping the sweep was too fast to read made unresolved: the
        value read (plus two standard deviations) becomes its upper bound, as the lag only
        broadens the peak."""
        modes = []
        for mode in fit.modes:
            crossing = self.time_constants_across(mode.frequency, mode.fitted_damping)
            if mode.resolved and crossing < MIN_SWEEP_TIME_CONSTANTS:
                mode = dataclasses.replace(
                    mode, damping=None, damping_std=None,
                    damping_bound=mode.damping + 2.0 * mode.damping_std,
                    damping_reason=f"the sweep at {self.hz_per_sec:g} Hz/s crosses its "
                    f"half-power band in {crossing:.2g} time constants (< "
                    f"{MIN_SWEEP_TIME_CONSTANTS:g}): the damping reads high")
            modes.append(mode)
        return dataclasses.replace(fit, modes=tuple(modes))

    def describe(self) -> str:
        return (f"the sweep's input divided out: square wave of {self.accel_per_hz * 1e3:g} "
                f"mm/s^2 per Hz, {self.min_freq:g}-{self.max_freq:g} Hz at "
                f"{self.hz_per_sec:g} Hz/s (PSD / S_in = |transmissibility|^2; the band cut "
                "to the sweep's)")
