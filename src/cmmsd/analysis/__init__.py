"""What is measured: rise and cycle times, overshoot; modes of measured spectra.

The metrics (numpy only) load with the package; the spectral analysis (scipy.signal,
which costs more to import than the simulator that needs the tolerances) loads on the
first use of one of its names (PEP 562), so ``from cmmsd import simulate`` does not
pay for it (issue 24, item 1)."""

from __future__ import annotations

import importlib

from .metrics import CYCLE_TOLERANCE, RISE_TOLERANCE, overshoot, settling_time

_LAZY = {
    "MeasuredSpectrum": "modes", "ModeFit": "modes", "estimate_spectrum": "modes",
    "identify_modes": "modes",
    "Mode": "resonance", "ResonanceError": "resonance", "Spectrum": "resonance",
    "identify_record": "resonance", "identify_records": "resonance",
    "identify_resonances": "resonance", "spectrum": "resonance",
}

__all__ = ["MeasuredSpectrum", "Mode", "ModeFit", "ResonanceError", "Spectrum",
           "estimate_spectrum", "identify_modes", "identify_record", "identify_records",
           "identify_resonances", "spectrum", "CYCLE_TOLERANCE", "RISE_TOLERANCE",
           "overshoot", "settling_time"]


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
