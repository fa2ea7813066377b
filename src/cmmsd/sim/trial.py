"""One trial's signals, time-major, named.

A simulated trial and an imported log are the same type: the measured signals are
always there; the true states are there only when they are known (simulation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Trial:
    """Signals of one run, row k at ``t_k = k * period``.

    Measured (what a real machine logs):

    - reference_position, reference_velocity, reference_acceleration: ``x_1^d`` and its
      derivatives [m, m/s, m/s^2], shape ``(n_samples,)``.
    - encoder: motor position from the encoder [m], ``(n_samples,)``.
    - accelerometers: accelerations of masses 2..N [m/s^2], ``(n_samples, N-1)``.
    - force_measured: motor force measured from the drive current [N], ``(n_samples,)``.

    Known in simulation only (None for a log):

    - positions, velocities, accelerations: true states of all masses,
      ``(n_samples, N)`` [m, m/s, m/s^2]; the motor acceleration of row k is the
      one just after ``t_k`` (with the force of row k applied).
    - force: force command held over ``[t_k, t_k+1)`` [N] (after saturation and delay).
    - motor_force: the drive's force on mass 1 at ``t_k`` [N] (the command, or the
      current loop's output when it lags).
    - stuck: whether the motor mass was stuck by static friction at ``t_k``.
    - metrics: the simulator's streaming metrics of the trial (see
      ``cmmsd.sim.METRIC_NAMES``), the same numbers a batch reports.
    - spectral_radius: of the sampled linear loop the trial ran
      (:mod:`cmmsd.sim.loop_stability`); None where there is no single linear
      loop (an open-loop force, hardening springs, a workspace map). 1 or more:
      the trial is ``diverging``, its numbers a transient, at any length.
    - in_modes: the trial was stepped in the chain's modes (``simulate``'s ``step``):
      its signals equal the dense step's to rounding, not bit for bit.

    Optional in either:

    - workspace_positions: positions of the other axes logged with the trial, by
      workspace coordinate name, each ``(n_samples,)`` [m] (where in the workspace
      each sample was taken, for learning a map of the masses).
    """

    period: float
    reference_position: np.ndarray
    reference_velocity: np.ndarray
    reference_acceleration: np.ndarray
    encoder: np.ndarray
    accelerometers: np.ndarray
    force_measured: np.ndarray
    positions: np.ndarray | None = None
    velocities: np.ndarray | None = None
    accelerations: np.ndarray | None = None
    force: np.ndarray | None = None
    motor_force: np.ndarray | None = None
    stuck: np.ndarray | None = None
    metrics: dict[str, float] | None = None
    workspace_positions: dict[str, np.ndarray] | None = None
    spectral_radius: float | None = None
    in_modes: bool = False

    @property
    def diverging(self) -> bool:
        """Whether the loop the trial ran is unstable (spectral radius >= 1)."""
        return self.spectral_radius is not None and not self.spectral_radius < 1.0

    @property
    def n_samples(self) -> int:
        return int(self.encoder.shape[0])

    @property
    def n_masses(self) -> int:
        return int(self.accelerometers.shape[1]) + 1

    @property
    def time(self) -> np.ndarray:
        """``t_k = k * period`` [s], computed from k."""
        return np.arange(self.n_samples) * self.period
