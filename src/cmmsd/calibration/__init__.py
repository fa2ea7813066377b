"""Calibration: from a measured spectrum to a recommended shaper or jerk (``cmmsd
calibrate``), and the check after tuning (``cmmsd calibrate --verify``)."""

from .recommend import (DEFAULT_DAMPING_RANGE, FAMILIES, JERK, KLIPPER_FAMILIES, Calibration,
                        CalibrationError, CalibrationSettings, Candidate, ReferenceMove,
                        MEASURES, OBJECTIVES, calibrate, choose, pareto_front,
                        remaining_vibration, robustness)
from .verify import ModeCheck, Verification, shaping_power_gain, verify_shaping

__all__ = ["DEFAULT_DAMPING_RANGE", "FAMILIES", "JERK", "KLIPPER_FAMILIES", "Calibration",
           "CalibrationError", "CalibrationSettings", "Candidate", "ReferenceMove", "calibrate",
           "remaining_vibration", "robustness", "OBJECTIVES", "MEASURES", "choose",
           "pareto_front", "ModeCheck", "Verification", "shaping_power_gain",
           "verify_shaping"]
