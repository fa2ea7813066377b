"""What is measured: rise and cycle times, overshoot; modes of measured spectra."""

from .modes import MeasuredSpectrum, ModeFit, estimate_spectrum, identify_modes
from .resonance import (Mode, ResonanceError, Spectrum, identify_record, identify_records,
                        identify_resonances, spectrum)
from .metrics import CYCLE_TOLERANCE, RISE_TOLERANCE, overshoot, settling_time

__all__ = ["MeasuredSpectrum", "Mode", "ModeFit", "ResonanceError", "Spectrum",
           "estimate_spectrum", "identify_modes", "identify_record", "identify_records",
           "identify_resonances", "spectrum", "CYCLE_TOLERANCE", "RISE_TOLERANCE",
           "overshoot", "settling_time"]
