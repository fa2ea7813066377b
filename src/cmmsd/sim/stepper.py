"""The plant of :func:`cmmsd.sim.simulate`, one sample at a time, for a controller that
runs outside cmmsd: generated code in the loop (software in the loop), or any other
external step function.

Each sample k is split where a drive splits it: :meth:`PlantStepper.measure` returns
what the sensors read at ``t_k`` (encoder, accelerometers, measured force), the
controller computes its command from them, and :meth:`PlantStepper.apply` holds that
command over ``[t_k, t_k+1)`` (saturation, computation delay and current loop as the
actuator has them) and advances the plant exactly. The plant, the friction events, the
sensors and the noise streams are those of ``simulate``: the same compiled step pieces
(:mod:`cmmsd.sim.kernels`), the same matrices, the noise drawn from the trial's generator
in the same order, so a controller that computes what the built-in one computes gives
the trajectory ``simulate`` gives (tested bit for bit with an open-loop force, and
through the generated C code of :mod:`cmmsd.export`).

Not covered: parameter maps (the chain's parameters following the position) and a
learned feed-forward; ``simulate`` runs those.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import SimulationError
from ..model import Actuator, Chain, MotorFriction
from . import kernels
from .sensors import Sensors
from .simulate import (DEFAULT_PERIOD, FRICTION_LEVELS, NONLINEAR_SUBSTEPS, _check_n_samples,
                       _check_sensors_rng, _fill_noise, _filter_rate, _initial, _segments,
                       _state_size, _tables, check_sampling, excursion_bound)
from .trial import Trial


@dataclass(frozen=True)
class Measurement:
    """What the sensors read at ``t_k``: the encoder [m] and the accelerometers of
    masses 2..N [m/s^2] ``(N-1,)``: what the controller's law uses. (The measured motor
    force of row k, as ``simulate`` logs it, is known once the command of row k is
    applied: :attr:`PlantStepper.force_measured`.)"""

    sample: int
    encoder: float
    accelerometers: np.ndarray


class PlantStepper:
    """One trial of ``simulate``'s plant, advanced by an external controller.

    ``reference``: the move the controller follows (a Move, ShapedMove, Path, None, or
    its segment table ``(M, 5)``): the plant starts at rest at its start (or at
    ``initial_state``, as ``simulate``'s), and its span sets the divergence bound, as in
    ``simulate``.

    Call :meth:`measure` then :meth:`apply` once per sample, ``n_samples`` times; then
    :meth:`trial` returns the signals (the reference columns are the ones the controller
    reported to :meth:`apply`, so that the record is the controller's own)."""

    def __init__(self, chain: Chain, reference, n_samples: int, *,
                 period: float = DEFAULT_PERIOD, friction: MotorFriction = MotorFriction(),
                 sensors: Sensors = Sensors.ideal(), actuator: Actuator = Actuator(),
                 rng: np.random.Generator | None = None,
                 initial_state: np.ndarray | None = None) -> None:
        if not isinstance(chain, Chain):
            raise SimulationError("chain", chain, "must be a cmmsd.model.Chain")
        self.n_samples = _check_n_samples(n_samples)
        self.period = check_sampling(chain, period)
        _check_sensors_rng(sensors, rng)
        n = chain.n_masses
        self.chain, self.friction, self.sensors, self.actuator = chain, friction, sensors, actuator
        self.n = n
        self.nz = nz = _state_size(n, actuator, sensors)
        self.nw = 2 + max(n - 1, 0)
        if isinstance(reference, np.ndarray):  # a segment table, as code generators hold it
            segments = np.asarray(reference, dtype=float)
            if segments.ndim != 2 or segments.shape[1] != 5 or not segments.shape[0]:
                raise SimulationError("reference", f"array of shape {segments.shape}",
                                      "must be a segment table (M, 5) or a move")
            self.z, self.direction = _initial(n, nz, None, initial_state, friction)
            if initial_state is None:
                self.z[:n] = segments[0, 1]
        else:
            segments = _segments(reference, 0.0)
            self.z, self.direction = _initial(n, nz, reference, initial_state, friction)
        self.phi, self.gamma = (np.array(t) for t in _tables(
            chain.masses, chain.stiffnesses, chain.dampings, friction.viscous,
            actuator.current_loop_time_constant, _filter_rate(sensors), self.period,
            FRICTION_LEVELS, nz))
        self.a_cont = np.zeros((2, nz, nz))
        self.g_cont = np.zeros((2, nz, self.nw))
        self.masses = np.array(chain.masses)
        self.stiffnesses = np.array(chain.stiffnesses)
        self.dampings = np.array(chain.dampings)
        self.hardening = np.array(chain.hardening)
        kernels.build_continuous(self.masses, self.stiffnesses, self.dampings, friction.viscous,
                                 actuator.current_loop_time_constant, _filter_rate(sensors),
                                 self.a_cont, self.g_cont)
        self.valid = np.ones((2, FRICTION_LEVELS + 1), dtype=np.bool_)
        self.n_sub = 1 if chain.is_linear else NONLINEAR_SUBSTEPS
        self.base_level = 0
        while (1 << self.base_level) < self.n_sub:
            self.base_level += 1
        self.accelerometer_noise = np.empty((self.n_samples, n - 1))
        self.force_noise = np.empty(self.n_samples)
        _fill_noise(sensors, rng, self.accelerometer_noise, self.force_noise)
        self.start = float(segments[0, 1])
        self.bound = excursion_bound(segments, self.z[:n], self.start)
        self.w = np.zeros(self.nw)
        self.pending = 0.0
        self.k = 0
        self._measured = False
        self._trial = np.empty(nz)
        self._predicted = np.empty(nz)
        self._stack = np.empty(2 * FRICTION_LEVELS + 4, dtype=np.int64)
        shape = (self.n_samples, n)
        self.positions, self.velocities, self.accelerations = (np.empty(shape) for _ in range(3))
        self.encoder = np.empty(self.n_samples)
        self.accelerometers = np.empty((self.n_samples, n - 1))
        self.force = np.empty(self.n_samples)
        self.motor_force = np.empty(self.n_samples)
        self.force_measured = np.empty(self.n_samples)
        self.stuck = np.empty(self.n_samples, dtype=np.bool_)
        self.reference = np.zeros((self.n_samples, 3))

    @property
    def has_lag(self) -> bool:
        return self.actuator.current_loop_time_constant > 0.0

    def _drive(self, applied: float) -> float:
        return float(self.z[2 * self.n]) if self.has_lag else applied

    def measure(self) -> Measurement:
        """The sensors at ``t_k`` (the order of ``kernels.run_trial``: encoder, then each
        accelerometer from the state, its filter, bias and noise)."""
        if self._measured:
            raise SimulationError("measure", self.k, "was called twice for one sample: "
                                  "apply a command first")
        if self.k >= self.n_samples:
            raise SimulationError("measure", self.k, f"the trial has {self.n_samples} samples")
        k, n, z, w = self.k, self.n, self.z, self.w
        nz, nw = self.nz, self.nw
        enc = kernels.quantise(float(z[0]), self.sensors.encoder_resolution)
        if not self.chain.is_linear:
            kernels.cubic_forces(z, self.hardening, w)
        has_filter = math.isfinite(self.sensors.accelerometer_bandwidth)
        i_filter = 2 * n + (1 if self.has_lag else 0)
        acc = np.empty(n - 1)
        slip = self.a_cont[kernels.REGIME_SLIP]
        g_slip = self.g_cont[kernels.REGIME_SLIP]
        for i in range(1, n):
            a_i = 0.0
            for j in range(nz):
                a_i += float(slip[n + i, j]) * float(z[j])
            for j in range(2, nw):
                a_i += float(g_slip[n + i, j]) * float(w[j])
            self.accelerations[k, i] = a_i
            sensed = float(z[i_filter + i - 1]) if has_filter else a_i
            acc[i - 1] = sensed + self.sensors.accelerometer_bias \
                + float(self.accelerometer_noise[k, i - 1])
        self.encoder[k] = enc
        self.accelerometers[k] = acc
        self._measured = True
        return Measurement(k, enc, acc.copy())

    def apply(self, command: float, reference: tuple[float, float, float] = (
            math.nan, math.nan, math.nan)) -> None:
        """Hold ``command`` [N] over ``[t_k, t_k+1)`` and advance the plant; ``reference``
        is what the controller followed at ``t_k`` (position, velocity, acceleration),
        kept in the record."""
        if not self._measured:
            raise SimulationError("apply", self.k, "needs measure() of this sample first")
        command = float(command)
        if not math.isfinite(command):
            raise SimulationError("command", command, f"must be finite (sample {self.k})")
        k, n, z, w = self.k, self.n, self.z, self.w
        limit = self.actuator.force_limit
        command = min(max(command, -limit), limit)
        if self.actuator.computation_delay:
            applied, self.pending = self.pending, command
        else:
            applied = command
        w[0] = applied
        drive = self._drive(applied)
        f = self.friction
        static, coulomb = f.static, f.coulomb
        self.positions[k] = z[:n]
        self.velocities[k] = z[n:2 * n]
        if self.direction == 0:
            f_net = drive if n == 1 else kernels.net_force(
                drive, z[0], z[1], z[n], z[n + 1], self.stiffnesses[0], self.dampings[0], w[2])
            self.accelerations[k, 0] = 0.0 if abs(f_net) <= static else (
                f_net - math.copysign(coulomb, f_net)) / self.masses[0]
        else:
            a_1 = -self.direction * coulomb * float(self.g_cont[kernels.REGIME_SLIP, n, 1])
            for j in range(self.nz):
                a_1 += float(self.a_cont[kernels.REGIME_SLIP, n, j]) * float(z[j])
            a_1 += float(self.g_cont[kernels.REGIME_SLIP, n, 0]) * float(w[0])
            for j in range(2, self.nw):
                a_1 += float(self.g_cont[kernels.REGIME_SLIP, n, j]) * float(w[j])
            self.accelerations[k, 0] = a_1
        self.force[k] = applied
        self.motor_force[k] = drive
        self.force_measured[k] = drive + self.force_noise[k]
        self.stuck[k] = self.direction == 0
        self.reference[k] = reference
        self._advance(applied)
        self._measured = False
        self.k += 1

    def _advance(self, applied: float) -> None:
        n, z, w = self.n, self.z, self.w
        f = self.friction
        dry = f.coulomb > 0.0 or f.static > 0.0
        drive = self._drive(applied)
        level = self.base_level
        for _ in range(self.n_sub):
            if dry and self.direction == 0:
                f_net = drive if n == 1 else kernels.net_force(
                    drive, z[0], z[1], z[n], z[n + 1], self.stiffnesses[0], self.dampings[0],
                    w[2])
                if abs(f_net) > f.static:
                    self.direction = 1 if f_net > 0.0 else -1
            regime = kernels.REGIME_STUCK if self.direction == 0 else kernels.REGIME_SLIP
            w[1] = -self.direction * f.coulomb
            if not self.chain.is_linear:
                kernels.cubic_forces(z, self.hardening, w)
                kernels.linear_step(z, regime, level, w, self.phi, self.gamma, self._predicted)
                start = w[2:].copy()
                kernels.cubic_forces(self._predicted, self.hardening, w)
                w[2:] = 0.5 * (w[2:] + start)
            trial = self._trial
            kernels.linear_step(z, regime, level, w, self.phi, self.gamma, trial)
            event = False
            if dry:
                if self.direction == 0:
                    end_drive = trial[2 * n] if self.has_lag else applied
                    f_end = end_drive if n == 1 else kernels.net_force(
                        end_drive, trial[0], trial[1], trial[n], trial[n + 1],
                        self.stiffnesses[0], self.dampings[0], w[2])
                    event = abs(f_end) > f.static
                else:
                    event = self.direction * trial[n] < 0.0
            if event:
                self.direction = int(kernels.advance_piece(
                    z, self.direction, w, self.phi, self.gamma, self.valid, self.a_cont,
                    self.g_cont, self.period, self.stiffnesses, self.dampings, n,
                    self.has_lag, f.coulomb, f.static, FRICTION_LEVELS, level, trial,
                    self._stack))
            else:
                z[:] = trial
            drive = self._drive(applied)
        if not np.all(np.isfinite(z)) or np.any(np.abs(z) > 1e9 * self.bound) or np.any(
                np.abs(z[:n] - self.start) > self.bound):
            raise SimulationError("command", applied, f"the closed loop diverged at sample "
                                  f"{self.k} (t = {self.k * self.period:.6g} s): a mass left "
                                  f"the bound of {self.bound:.6g} m from the start")

    def trial(self) -> Trial:
        """The signals of the samples run so far, as ``simulate`` records them."""
        k = self.k
        return Trial(period=self.period, reference_position=self.reference[:k, 0].copy(),
                     reference_velocity=self.reference[:k, 1].copy(),
                     reference_acceleration=self.reference[:k, 2].copy(),
                     encoder=self.encoder[:k].copy(), accelerometers=self.accelerometers[:k].copy(),
                     force_measured=self.force_measured[:k].copy(),
                     positions=self.positions[:k].copy(), velocities=self.velocities[:k].copy(),
                     accelerations=self.accelerations[:k].copy(), force=self.force[:k].copy(),
                     motor_force=self.motor_force[:k].copy(), stuck=self.stuck[:k].copy())
