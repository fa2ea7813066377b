"""What the controller can measure (the paper's Section V robot: motor encoders, an
accelerometer on the load, the motor force from the drive current)."""

from __future__ import annotations

from ..boundary import checked, checked_fields

from dataclasses import dataclass

import math

from ..errors import ModelError
from ..validation import finite_float, non_negative, positive_or_inf


@checked_fields(ModelError)
@dataclass(frozen=True)
class Sensors:
    """Sensor model of a trial.

    Attributes:
        encoder_resolution: quantisation step of the motor encoder [m]; 0 = exact.
        accelerometer_noise: standard deviation of the white noise on each accelerometer
            of masses 2..N [m/s^2].
        force_noise: standard deviation of the white noise on the measured motor force
            [N] (the force is measured, not the command, as from the drive current).
        accelerometer_bias: constant offset of every accelerometer [m/s^2]; 0 by default
            (eq. 1's noise has zero mean).
        accelerometer_bandwidth: cut-off of each accelerometer's first-order low-pass
            [Hz], simulated as a continuous filter before sampling; inf (no band limit) by
            default, as in eq. (1).
    """

    encoder_resolution: float = 1e-6
    accelerometer_noise: float = 0.02
    force_noise: float = 2.0
    accelerometer_bias: float = 0.0
    accelerometer_bandwidth: float = math.inf

    def __post_init__(self) -> None:
        for name in ("encoder_resolution", "accelerometer_noise", "force_noise"):
            object.__setattr__(self, name, non_negative(f"sensors.{name}", getattr(self, name),
                                                        ModelError))
        object.__setattr__(self, "accelerometer_bias", finite_float(
            "sensors.accelerometer_bias", self.accelerometer_bias, ModelError))
        object.__setattr__(self, "accelerometer_bandwidth", positive_or_inf(
            "sensors.accelerometer_bandwidth", self.accelerometer_bandwidth, ModelError))

    @classmethod
    def ideal(cls) -> "Sensors":
        """Exact measurements: no quantisation, no noise."""
        return cls(encoder_resolution=0.0, accelerometer_noise=0.0, force_noise=0.0)
