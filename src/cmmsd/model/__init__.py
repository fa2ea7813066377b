"""What the machine is: the chain of eq. (1), its friction, modes and discretisation."""

from .actuator import Actuator
from .chain import Chain, two_mass_frequency
from .discretize import zoh
from .friction import MotorFriction
from .parameter_map import ParameterMap

__all__ = ["Actuator", "Chain", "MotorFriction", "ParameterMap", "two_mass_frequency", "zoh"]
