"""How time passes: the sampled-data loop, actuators, sensors and trial records."""

from ..model import Actuator
from .loop_stability import UnstableLoopWarning, loop_spectral_radius
from .sensors import Sensors
from .simulate import (DEFAULT_PERIOD, METRIC_NAMES, BatchResult, ModalTrace, OpenLoopForce,
                       TrialSpec, check_sampling, simulate, simulate_batch, simulate_in_modes)
from .trial import Trial

__all__ = ["Actuator", "BatchResult", "DEFAULT_PERIOD", "METRIC_NAMES", "ModalTrace",
           "OpenLoopForce", "Sensors", "Trial", "TrialSpec", "check_sampling", "simulate",
           "simulate_batch", "simulate_in_modes", "UnstableLoopWarning",
           "loop_spectral_radius"]
