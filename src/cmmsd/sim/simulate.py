"""Simulate trials of a chain: one with all its signals, or many with their metrics."""

from __future__ import annotations

from ..boundary import checked, checked_fields

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Literal, Sequence

import numpy as np

from ..analysis import CYCLE_TOLERANCE, RISE_TOLERANCE
from ..control import AccelerationFeedback, CascadeController
from ..control.supervision import Supervision
from ..errors import SimulationError
from ..model import Chain, MotorFriction, ParameterMap
from ..trajectory import Move, Path, ShapedMove
from ..validation import finite_array, positive
from . import kernels, modal
from ..model import Actuator
from .loop_stability import loop_spectral_radius, warn_if_unstable
from .sensors import Sensors
from .trial import Trial

DEFAULT_PERIOD = 1e-3  # [s], the paper's dSPACE card runs the loop at 1 kHz
FRICTION_LEVELS = 16  # friction events located to period / 2^16
NONLINEAR_SUBSTEPS = 8  # sub-steps per sample when springs harden (power of two)
# "supervision": the supervision status bits of the trial (cmmsd.control.supervision)
METRIC_NAMES = ("rise_time", "cycle_time", "motor_overshoot", "load_overshoot",
                "rms_tracking_error", "max_force", "final_motor_error", "final_load_error",
                "supervision")


@checked_fields(SimulationError)
@dataclass(frozen=True)
class OpenLoopForce:
    """No feedback: the motor force command is this sequence [N], one value per sample."""

    force: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "force", finite_array("force", self.force, SimulationError,
                                                        shape=(None,)))


Controller = AccelerationFeedback | CascadeController | OpenLoopForce
Reference = Move | Path | ShapedMove


@checked(SimulationError)
def check_sampling(chain: Chain, period: float) -> float:
    """Refuse a period that cannot represent the fastest mode (Nyquist: w_max Ts < pi)."""
    ts = positive("period", period, SimulationError)
    w_max = chain.fastest_mode()
    if w_max * ts >= math.pi:
        raise SimulationError(
            "period", ts,
            f"too coarse for the fastest mode of the chain ({w_max:.6g} rad/s = "
            f"{w_max / (2 * math.pi):.6g} Hz); must be < pi / w_max = {math.pi / w_max:.6g} s")
    return ts


def _filter_rate(sensors: Sensors) -> float:
    return 2.0 * math.pi * sensors.accelerometer_bandwidth


def _state_size(n: int, actuator: Actuator, sensors: Sensors) -> int:
    return (2 * n + (1 if actuator.current_loop_time_constant > 0 else 0)
            + (n - 1 if math.isfinite(sensors.accelerometer_bandwidth) else 0))


@lru_cache(maxsize=256)
def _tables(masses: tuple[float, ...], stiffnesses: tuple[float, ...],
            dampings: tuple[float, ...], viscous: float, lag: float, filter_rate: float,
            period: float, levels: int, nz: int):
    """Exact step matrices of both friction regimes for ``period / 2^level``."""
    import scipy.linalg  # here, not at import: issue 24, item 1 (the tables are cached)

    n = len(masses)
    nw = 2 + max(n - 1, 0)
    a = np.zeros((2, nz, nz))
    g = np.zeros((2, nz, nw))
    kernels.build_continuous(np.array(masses), np.array(stiffnesses),
                                         np.array(dampings), viscous, lag, filter_rate, a, g)
    phi = np.empty((2, levels + 1, nz, nz))
    gamma = np.empty((2, levels + 1, nz, nw))
    for regime in (kernels.REGIME_SLIP, kernels.REGIME_STUCK):
        for level in range(levels + 1):
            h = period / 2.0**level
            augmented = np.zeros((nz + nw, nz + nw))
            augmented[:nz, :nz] = a[regime] * h
            augmented[:nz, nz:] = g[regime] * h
            exponential = scipy.linalg.expm(augmented)
            phi[regime, level] = exponential[:nz, :nz]
            gamma[regime, level] = exponential[:nz, nz:]
    phi.setflags(write=False)
    gamma.setflags(write=False)
    return phi, gamma


@lru_cache(maxsize=256)
def _modal_form(masses: tuple[float, ...], stiffnesses: tuple[float, ...],
                dampings: tuple[float, ...], viscous: float, lag: float, filter_rate: float,
                period: float, nz: int):
    """The plant's modal form (:mod:`cmmsd.sim.modal`), or the reason it has none."""
    n = len(masses)
    phi, gamma = _tables(masses, stiffnesses, dampings, viscous, lag, filter_rate, period,
                         FRICTION_LEVELS, nz)
    a = np.zeros((2, nz, nz))
    g = np.zeros((2, nz, 2 + max(n - 1, 0)))
    kernels.build_continuous(np.array(masses), np.array(stiffnesses), np.array(dampings),
                             viscous, lag, filter_rate, a, g)
    try:
        return modal.modal_form(phi, gamma, a[kernels.REGIME_SLIP], n, lag > 0,
                                math.isfinite(filter_rate))
    except modal.ModalRefusal as refusal:
        return str(refusal)


def _controller_parameters(controller: Controller, n: int, n_samples: int):
    if isinstance(controller, AccelerationFeedback):
        if len(controller.masses) != n:
            raise SimulationError("controller.masses", controller.masses,
                                  f"must have one mass per chain mass ({n})")
        return kernels.CONTROLLER_ACCELERATION_FEEDBACK, controller.kernel_parameters(), None
    if isinstance(controller, CascadeController):
        return kernels.CONTROLLER_CASCADE, controller.kernel_parameters(), None
    if isinstance(controller, OpenLoopForce):
        if controller.force.shape[0] != n_samples:
            raise SimulationError("controller.force", f"{controller.force.shape[0]} samples",
                                  f"must have n_samples = {n_samples} samples")
        return kernels.CONTROLLER_OPEN_LOOP, np.zeros(1), controller.force
    raise SimulationError("controller", controller, "must be AccelerationFeedback, "
                                                    "CascadeController or OpenLoopForce")


def _segments(reference: Reference | None, rest_position: float) -> np.ndarray:
    if reference is None:
        return np.array([[0.0, rest_position, 0.0, 0.0, 0.0]])
    if not isinstance(reference, (Move, Path, ShapedMove)):
        raise SimulationError("reference", reference,
                              "must be a Move, a ShapedMove, a Path or None")
    try:  # a reference is a frozen value: its table is built once (issue 24, item 4)
        return _segment_table(reference).copy()
    except TypeError:  # unhashable (a field holding an array): built each time
        return np.ascontiguousarray(reference.segments())


@lru_cache(maxsize=256)
def _segment_table(reference) -> np.ndarray:
    return np.ascontiguousarray(reference.segments())


def _initial(chain_n: int, nz: int, reference: Reference | None, initial_state,
             friction: MotorFriction) -> tuple[np.ndarray, int]:
    n = chain_n
    start = reference.start if reference is not None else 0.0
    z0 = np.zeros(nz)
    if initial_state is None:
        z0[:n] = start
    else:
        z0[:2 * n] = finite_array("initial_state", initial_state, SimulationError,
                                  shape=(2 * n,))
    v1 = z0[n]
    direction = (0 if friction.has_dry_friction else 1) if v1 == 0.0 else int(np.sign(v1))
    return z0, direction


def _check_sensors_rng(sensors: Sensors, rng) -> None:
    noisy = sensors.accelerometer_noise > 0.0 or sensors.force_noise > 0.0
    if noisy and not isinstance(rng, np.random.Generator):
        raise SimulationError("rng", rng, "a numpy.random.Generator is required when the "
                                          "sensors are noisy (randomness is explicit)")


def _fill_noise(sensors: Sensors, rng, accelerometer_noise: np.ndarray,
                force_noise: np.ndarray) -> None:
    """Draw a trial's noise in place from the trial's own generator: the accelerometers
    ``(n, N-1)`` first, in C order, then the force ``(n,)``; a noise-free sensor draws
    nothing."""
    for sigma, out in ((sensors.accelerometer_noise, accelerometer_noise),
                       (sensors.force_noise, force_noise)):
        if sigma > 0.0:
            rng.standard_normal(out=out)
            out *= sigma
        else:
            out[...] = 0.0


def _supervision_fields(supervision: Supervision) -> tuple[float, int]:
    """The kernel's ``(start_tolerance, hold_samples)`` of a :class:`Supervision`."""
    if not isinstance(supervision, Supervision):
        raise SimulationError("supervision", supervision,
                              "must be a cmmsd.control.Supervision")
    return supervision.start_tolerance, supervision.hold_samples


def _dropout_mask(encoder_dropout, n_samples: int) -> np.ndarray:
    mask = np.asarray(encoder_dropout)
    if mask.dtype != np.bool_ or mask.shape != (n_samples,):
        raise SimulationError("encoder_dropout", f"{mask.dtype} of shape {mask.shape}",
                              f"must be booleans of shape ({n_samples},)")
    return np.ascontiguousarray(mask)


def _engine(name: str):
    return kernels if name == "compiled" else kernels.reference_module()


def _drive_record(kernel, actuator: Actuator):
    return kernel.Drive(actuator.current_loop_time_constant, actuator.force_limit,
                        actuator.computation_delay)


MAX_SAMPLES = 10**8  # samples of one trial at most (about 28 h at 1 kHz)


def _check_n_samples(n_samples) -> int:
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or n_samples < 1:
        raise SimulationError("n_samples", n_samples, "must be an integer >= 1")
    if n_samples > MAX_SAMPLES:
        raise SimulationError("n_samples", n_samples, f"must be at most {MAX_SAMPLES:.0e} "
                              "(split the trial)")
    return int(n_samples)


def _trial_inputs(chain, controller, reference, n_samples, friction, sensors, actuator, rng,
                  initial_state):
    """The checked inputs of one trial: ``(n_samples, N, controller kind, its kernel
    parameters, the open-loop force or None, state size, z0, initial direction)``."""
    if not isinstance(chain, Chain):
        raise SimulationError("chain", chain, "must be a cmmsd.model.Chain")
    n_samples = _check_n_samples(n_samples)
    n = chain.n_masses
    _check_sensors_rng(sensors, rng)
    kind, params, open_loop = _controller_parameters(controller, n, n_samples)
    nz = _state_size(n, actuator, sensors)
    z0, direction0 = _initial(n, nz, reference, initial_state, friction)
    return n_samples, n, kind, params, open_loop, nz, z0, direction0


@checked(SimulationError)
def simulate(
    chain: Chain,
    controller: Controller,
    reference: Reference | None,
    n_samples: int,
    *,
    period: float = DEFAULT_PERIOD,
    friction: MotorFriction = MotorFriction(),
    sensors: Sensors = Sensors.ideal(),
    actuator: Actuator = Actuator(),
    rng: np.random.Generator | None = None,
    initial_state: np.ndarray | None = None,
    parameter_map: ParameterMap | None = None,
    map_coordinate: str | None = None,
    coordinate_schedule: np.ndarray | None = None,
    feedforward: np.ndarray | None = None,
    supervision: Supervision = Supervision(),
    encoder_dropout: np.ndarray | None = None,
    engine: Literal["compiled", "reference"] = "compiled",
    step: Literal["auto", "dense", "modal"] = "auto",
) -> Trial:
    """Run one sampled-data trial of ``n_samples`` samples.

    Args:
        chain: the plant (eq. 1); with a parameter map, it gives N and the hardening,
            and its masses, stiffnesses and dampings are replaced by the map's.
        controller: acceleration feedback (eq. 2), the cascade baseline, or an open-loop
            force sequence.
        reference: the move or path the motor follows (``x_1^d``); None: rest at 0.
        n_samples: number of samples, >= 1.
        period: sampling period ``Ts`` [s].
        friction: friction on the motor mass.
        sensors: encoder quantisation, noise, accelerometer bias and band limit.
        actuator: saturation, current-loop lag, computation delay.
        rng: the trial's random generator; required when the sensors are noisy.
        initial_state: ``(x_1..x_N, v_1..v_N)`` at t = 0 [m, m/s]; default at rest at the
            reference's start.
        parameter_map: chain parameters over the workspace; they follow the axis's own
            position (``map_coordinate``, the motor position) sample by sample.
        map_coordinate: which coordinate of the map is this axis's own position.
        coordinate_schedule: ``(n_samples, D)`` workspace coordinates at the middle of
            every sample, for the map's other coordinates (the other axes' reference
            positions); the own coordinate's column is ignored. Optional for a map of
            the own coordinate only.
        feedforward: ``(n_samples,)`` force [N] added to the controller's command at every
            sample (for example what a direct ILC learned).
        supervision: the controller's start check and non-finite hold
            (:mod:`cmmsd.control.supervision`; anti-windup is always on); default: no
            start check, 5 samples of hold. ``Trial.metrics["supervision"]``: its bits.
        encoder_dropout: ``(n_samples,)`` booleans: where True the encoder reads NaN (a
            lost frame), to test the supervision's hold.
        engine: "compiled" (numba) or "reference" (the same steps, interpreted).
        step: how the plant is advanced. ``"dense"``: the dense exact step, bit for bit
            the reference engine's and ``simulate_batch(step="dense")``'s. ``"modal"``:
            in the chain's modes, as ``simulate_batch(step="modal")`` steps it, every
            signal rebuilt from the modes at each t_k: equal to the dense step's to
            rounding, not bit for bit (tested; where rounding decides a tie, such as a
            motor creeping at 1e-14 m/s against exactly its Coulomb force, the two may
            stick at different samples); for a linear chain under feedback,
            without a parameter map, accelerometer filter or encoder dropout, in the
            compiled engine, else refused. ``"auto"`` (default): the dense step. Measured
            (``bench/long_chains.py``, 10^4 samples, five runs), the modes with every
            signal rebuilt are slower at N = 8 (0.50-0.94x: rebuilding every signal
            costs about what the dense step costs) and faster at N = 20 (1.12-1.83x, and
            2.50-3.17x on a chattering stick-slip chain), but a new plant's
            decomposition (7-111 ms) costs more than such a trial; so only ``"modal"``
            chooses them. ``Trial.in_modes`` says which ran.
    """
    if engine not in ("compiled", "reference"):
        raise SimulationError("engine", engine, "must be 'compiled' or 'reference'")
    if step not in ("auto", "dense", "modal"):
        raise SimulationError("step", step, "must be 'auto', 'dense' or 'modal'")
    n_samples, n, kind, params, open_loop, nz, z0, direction0 = _trial_inputs(
        chain, controller, reference, n_samples, friction, sensors, actuator, rng,
        initial_state)
    if step == "modal":
        unfit = _why_not_in_modes(chain, open_loop, parameter_map, sensors, encoder_dropout,
                                  engine)
        if unfit:
            raise SimulationError("step", step, f"the modal step is refused: {unfit}")
        ts = check_sampling(chain, period)
        form = _modal_form(chain.masses, chain.stiffnesses, chain.dampings, friction.viscous,
                           actuator.current_loop_time_constant, _filter_rate(sensors), ts, nz)
        if isinstance(form, str):
            raise SimulationError("chain", "no accurate modal form",
                                  f"must decompose for step='modal': {form}")
        return _trial_in_modes(chain, controller, kind, params, reference, n_samples, ts,
                               friction, sensors, actuator, rng, z0, direction0, feedforward,
                               supervision, form)

    if parameter_map is not None:
        map_args, chain_start, map_coordinate = _map_arguments(
            chain, parameter_map, map_coordinate, coordinate_schedule, n_samples, z0[0])
        masses, stiffnesses, dampings = (chain_start.masses, chain_start.stiffnesses,
                                         chain_start.dampings)
        ts = check_sampling(chain_start, period)
        _check_map_sampling(parameter_map, ts)
        phi = np.empty((2, FRICTION_LEVELS + 1, nz, nz))  # computed sample by sample
        gamma = np.empty((2, FRICTION_LEVELS + 1, nz, 2 + max(n - 1, 0)))
    else:
        ts = check_sampling(chain, period)
        masses, stiffnesses, dampings = chain.masses, chain.stiffnesses, chain.dampings
        phi, gamma = (np.array(table) for table in _tables(  # writable copies of the cache
            masses, stiffnesses, dampings, friction.viscous, actuator.current_loop_time_constant,
            _filter_rate(sensors), ts, FRICTION_LEVELS, nz))
        map_args = (np.empty(0), np.zeros(2, dtype=np.int64), np.empty((0, 1)), 0,
                    np.empty((0, 1)))
    segments = _segments(reference, 0.0)
    accelerometer_noise, force_noise = np.empty((n_samples, n - 1)), np.empty(n_samples)
    _fill_noise(sensors, rng, accelerometer_noise, force_noise)

    positions = np.empty((n_samples, n))
    velocities = np.empty((n_samples, n))
    accelerations = np.empty((n_samples, n))
    encoder = np.empty(n_samples)
    accelerometers = np.empty((n_samples, n - 1))
    force = np.empty(n_samples)
    motor_force = np.empty(n_samples)
    force_measured = np.empty(n_samples)
    stuck = np.empty(n_samples, dtype=np.bool_)
    reference_signals = np.empty((n_samples, 3))
    metrics = np.empty(kernels.N_METRICS)
    target = float(segments[-1, 1])
    start = float(segments[0, 1])
    # an open-loop force may push the plant anywhere by design: only the loose bound
    bound = 1e9 * max(1.0, float(np.max(np.abs(z0)))) if open_loop is not None else \
        excursion_bound(segments, z0[:n], start)
    kernel = _engine(engine)
    dropout = np.empty(0, dtype=np.bool_) if encoder_dropout is None else \
        _dropout_mask(encoder_dropout, n_samples)
    status, stop = kernel.run_trial(
        z0, direction0, n_samples, ts, segments,
        # contiguous always: a strided array would compile the kernel a second time
        kernel.Controller(kind, params, np.ascontiguousarray(open_loop) if open_loop is not None
                          else np.empty(0),
                          np.empty(0) if feedforward is None else np.ascontiguousarray(
                              finite_array("feedforward", feedforward, SimulationError,
                                           shape=(n_samples,))),
                          *_supervision_fields(supervision)),
        kernel.Plant(phi, gamma, np.array(masses), np.array(stiffnesses), np.array(dampings),
                     np.array(chain.hardening), friction.viscous, friction.coulomb,
                     friction.static, FRICTION_LEVELS,
                     1 if chain.is_linear else NONLINEAR_SUBSTEPS),
        _drive_record(kernel, actuator),
        kernel.Sensing(sensors.encoder_resolution, sensors.accelerometer_bias,
                       _filter_rate(sensors), accelerometer_noise, force_noise, dropout),
        kernel.Workspace(*map_args),
        kernel.Settling(target, start, RISE_TOLERANCE, CYCLE_TOLERANCE, bound),
        kernel.Signals(True, positions, velocities, accelerations, encoder, accelerometers,
                       force, motor_force, force_measured, stuck, reference_signals),
        metrics)
    _raise_for_status(status, stop, ts, controller, parameter_map, map_coordinate)
    radius = None if parameter_map is not None else loop_spectral_radius(
        chain, controller, ts, actuator, sensors.accelerometer_bandwidth, friction.viscous)
    warn_if_unstable(radius, "simulate")
    return Trial(
        period=ts,
        reference_position=reference_signals[:, 0], reference_velocity=reference_signals[:, 1],
        reference_acceleration=reference_signals[:, 2],
        encoder=encoder, accelerometers=accelerometers, force_measured=force_measured,
        positions=positions, velocities=velocities, accelerations=accelerations,
        force=force, motor_force=motor_force, stuck=stuck,
        metrics={name: float(metrics[i]) for i, name in enumerate(METRIC_NAMES)},
        spectral_radius=radius,
    )


@dataclass(frozen=True, eq=False)
class ModalTrace:
    """What the modal step (:mod:`cmmsd.sim.modal`) computes at every sample t_k of one
    trial, ``(n_samples,)`` each [m, m/s, N]: the motor's and the second mass's position
    and velocity, the drive's force (0 without a current-loop lag) and the load's
    position, and the trial's metrics. The second mass's velocity and position and the
    drive's force are those of the modes at every sample (the batch reads them only while
    the motor is stuck)."""

    motor_position: np.ndarray
    second_position: np.ndarray
    motor_velocity: np.ndarray
    second_velocity: np.ndarray
    drive_force: np.ndarray
    load_position: np.ndarray
    metrics: dict[str, float]


@checked(SimulationError)
def simulate_in_modes(
    chain: Chain,
    controller: AccelerationFeedback | CascadeController,
    reference: Reference | None,
    n_samples: int,
    *,
    period: float = DEFAULT_PERIOD,
    friction: MotorFriction = MotorFriction(),
    sensors: Sensors = Sensors.ideal(),
    actuator: Actuator = Actuator(),
    rng: np.random.Generator | None = None,
    initial_state: np.ndarray | None = None,
    supervision: Supervision = Supervision(),
) -> ModalTrace:
    """One trial stepped in the chain's modes, as ``simulate_batch(step="modal")`` steps
    it, with the quantities it computes at every sample: to check the modal step against
    :func:`simulate` (the dense step) on a plant before trusting a batch of it. The
    noise is drawn from ``rng`` as :func:`simulate` draws it. Raises
    :class:`~cmmsd.errors.SimulationError` for a chain without an accurate modal form,
    with hardening springs, or a trial that diverges."""
    n_samples, n, kind, params, open_loop, nz, z0, direction0 = _trial_inputs(
        chain, controller, reference, n_samples, friction, sensors, actuator, rng,
        initial_state)
    if not chain.is_linear:
        raise SimulationError("chain.hardening", chain.hardening,
                              "must be zero: the modal step is for linear chains")
    if open_loop is not None:
        raise SimulationError("controller", controller,
                              "must be AccelerationFeedback or CascadeController")
    ts = check_sampling(chain, period)
    key = (chain.masses, chain.stiffnesses, chain.dampings, friction.viscous,
           actuator.current_loop_time_constant, _filter_rate(sensors), ts)
    form = _modal_form(*key, nz)
    if isinstance(form, str):
        raise SimulationError("chain", "no accurate modal form", f"must decompose: {form}")
    trace, metrics, target, _, _ = _run_in_modes(
        chain, controller, kind, params, reference, n_samples, ts, friction, sensors,
        actuator, rng, z0, direction0, None, supervision, form, modal.N_OUTPUTS)
    positions = trace[:, [modal.OUT_MOTOR_POSITION, modal.OUT_SECOND_POSITION,
                          modal.OUT_LOAD_POSITION]] + target  # the trace is target-relative
    return ModalTrace(positions[:, 0], positions[:, 1], trace[:, modal.OUT_MOTOR_VELOCITY],
                      trace[:, modal.OUT_SECOND_VELOCITY], trace[:, modal.OUT_DRIVE_FORCE],
                      positions[:, 2],
                      {name: float(metrics[i]) for i, name in enumerate(METRIC_NAMES)})


def _run_in_modes(chain, controller, kind, params, reference, n_samples, ts, friction,
                  sensors, actuator, rng, z0, direction0, feedforward, supervision, form,
                  columns: int):
    """``modal.run_trial_modal`` of one checked trial with a trace of ``columns`` per
    sample (``N_OUTPUTS``: the outputs; ``TRACE_MODES + core``: the full trace), the noise
    drawn from ``rng`` as :func:`simulate` draws it. Returns (trace, metrics, target,
    accelerometer noise, force noise); raises for a trial that diverged."""
    n = chain.n_masses
    phi, gamma = (np.array(table) for table in _tables(
        chain.masses, chain.stiffnesses, chain.dampings, friction.viscous,
        actuator.current_loop_time_constant, _filter_rate(sensors), ts, FRICTION_LEVELS,
        z0.shape[0]))
    segments = _segments(reference, 0.0)
    accelerometer_noise, force_noise = np.empty((n_samples, n - 1)), np.empty(n_samples)
    _fill_noise(sensors, rng, accelerometer_noise, force_noise)
    target, start = float(segments[-1, 1]), float(segments[0, 1])
    trace = np.empty((n_samples, columns))
    metrics = np.empty(kernels.N_METRICS)
    status, stop = modal.run_trial_modal(
        z0, direction0, n_samples, ts, segments,
        kernels.Controller(kind, params, np.empty(0), np.empty(0) if feedforward is None
                           else np.ascontiguousarray(finite_array(
                               "feedforward", feedforward, SimulationError,
                               shape=(n_samples,))),
                           *_supervision_fields(supervision)),
        kernels.Plant(phi, gamma, np.array(chain.masses), np.array(chain.stiffnesses),
                      np.array(chain.dampings), np.array(chain.hardening), friction.viscous,
                      friction.coulomb, friction.static, FRICTION_LEVELS, 1),
        _drive_record(kernels, actuator),
        kernels.Sensing(sensors.encoder_resolution, sensors.accelerometer_bias,
                        _filter_rate(sensors), accelerometer_noise, force_noise,
                        np.empty(0, dtype=np.bool_)),
        kernels.Settling(target, start, RISE_TOLERANCE, CYCLE_TOLERANCE,
                         excursion_bound(segments, z0[:n], start)),
        form, trace, metrics)
    _raise_for_status(status, stop, ts, controller, None, None)
    return trace, metrics, target, accelerometer_noise, force_noise


def _why_not_in_modes(chain, open_loop, parameter_map, sensors, encoder_dropout,
                      engine) -> str:
    """Why :func:`simulate` cannot step this trial in modes ("" when it can)."""
    if engine != "compiled":
        return "the modal step exists in the compiled engine only"
    if not chain.is_linear:
        return "the chain has hardening springs (the modal step is for linear chains)"
    if open_loop is not None:
        return "an open-loop force (the modal step is for AF and cascade feedback)"
    if parameter_map is not None:
        return "a parameter map changes the plant sample by sample"
    if math.isfinite(sensors.accelerometer_bandwidth):
        return ("the accelerometers' filters (the modes advance only their weighted sum, "
                "not each reading)")
    if encoder_dropout is not None:
        return "encoder dropout is simulated by the dense step only"
    return ""


def _trial_in_modes(chain, controller, kind, params, reference, n_samples, ts, friction,
                    sensors, actuator, rng, z0, direction0, feedforward, supervision,
                    form) -> Trial:
    """:func:`simulate` stepped in modes: ``modal.run_trial_modal`` with the full trace,
    then every signal rebuilt at each t_k from the modes (the state ``W_r q`` of the
    sample's regime r) and from what the kernel recorded (the command, the drive's force,
    the encoder, the motor's direction, the reference), as the dense kernel records
    them."""
    n = chain.n_masses
    lag = actuator.current_loop_time_constant
    core = form.to_state.shape[-1]
    trace, metrics, target, accelerometer_noise, force_noise = _run_in_modes(
        chain, controller, kind, params, reference, n_samples, ts, friction, sensors,
        actuator, rng, z0, direction0, feedforward, supervision, form,
        modal.TRACE_MODES + core)
    # the state at every t_k from its regime's modes, positions back from the target
    regime = trace[:, modal.TRACE_REGIME]
    modes = trace[:, modal.TRACE_MODES:]
    slipping = regime == kernels.REGIME_SLIP
    if np.all(slipping):  # one regime throughout: one product, no gather
        state = modes @ form.to_state[kernels.REGIME_SLIP].T
    else:
        state = np.empty((n_samples, core))
        for r, rows in ((kernels.REGIME_SLIP, slipping), (kernels.REGIME_STUCK, ~slipping)):
            state[rows] = modes[rows] @ form.to_state[r].T
    positions = state[:, :n] + target
    velocities = np.ascontiguousarray(state[:, n:2 * n])
    # the outputs the metrics read, as the kernel read them (a stuck motor exactly where
    # it stuck: the modes give it only to rounding)
    positions[:, 0] = trace[:, modal.OUT_MOTOR_POSITION] + target
    velocities[:, 0] = trace[:, modal.OUT_MOTOR_VELOCITY]
    positions[:, n - 1] = trace[:, modal.OUT_LOAD_POSITION] + target
    if n > 1:
        positions[:, 1] = trace[:, modal.OUT_SECOND_POSITION] + target
        velocities[:, 1] = trace[:, modal.OUT_SECOND_VELOCITY]
        state[:, 1] = positions[:, 1] - target
        state[:, n + 1] = velocities[:, 1]
    state[:, 0] = positions[:, 0] - target
    state[:, n] = velocities[:, 0]
    applied = trace[:, modal.TRACE_APPLIED].copy()
    drive = trace[:, modal.TRACE_DRIVE_FORCE].copy()
    direction = trace[:, modal.TRACE_DIRECTION]
    a = np.zeros((2, core, core))
    g = np.zeros((2, core, 2 + max(n - 1, 0)))
    kernels.build_continuous(np.array(chain.masses), np.array(chain.stiffnesses),
                             np.array(chain.dampings), friction.viscous, lag,
                             _filter_rate(sensors), a, g)
    slip_a, slip_g = a[kernels.REGIME_SLIP], g[kernels.REGIME_SLIP]
    accelerations = np.empty((n_samples, n))
    # masses 2..N: the springs and dampers on each side (eq. 1; the motor's friction is
    # not in them), O(N) a sample where their rows of A would be O(N^2)
    if n > 1:
        link = np.array(chain.stiffnesses) * (state[:, :n - 1] - state[:, 1:n]) \
            + np.array(chain.dampings) * (state[:, n:2 * n - 1] - state[:, n + 1:2 * n])
        pulled = link.copy()
        pulled[:, :-1] -= link[:, 1:]
        accelerations[:, 1:] = pulled / np.array(chain.masses[1:])
    # the motor: slipping, its row with the command and the Coulomb force of its
    # direction; stuck, the net force's excess over the Coulomb force once it breaks away
    sliding = state @ slip_a[n] + slip_g[n, 0] * applied \
        + slip_g[n, 1] * (-direction * friction.coulomb)
    if n > 1:
        net = drive - (chain.stiffnesses[0] * (state[:, 0] - state[:, 1])
                       + chain.dampings[0] * (state[:, n] - state[:, n + 1]))
    else:
        net = drive
    held = np.where(np.abs(net) <= friction.static, 0.0,
                    (net - np.copysign(friction.coulomb, net)) / chain.masses[0])
    accelerations[:, 0] = np.where(direction == 0, held, sliding)
    accelerometers = accelerations[:, 1:] + sensors.accelerometer_bias + accelerometer_noise
    radius = loop_spectral_radius(chain, controller, ts, actuator,
                                  sensors.accelerometer_bandwidth, friction.viscous)
    warn_if_unstable(radius, "simulate")
    reference_signals = trace[:, modal.TRACE_REFERENCE:modal.TRACE_REFERENCE + 3]
    return Trial(
        period=ts,
        reference_position=reference_signals[:, 0].copy(),
        reference_velocity=reference_signals[:, 1].copy(),
        reference_acceleration=reference_signals[:, 2].copy(),
        encoder=trace[:, modal.TRACE_ENCODER].copy(), accelerometers=accelerometers,
        force_measured=drive + force_noise, positions=positions, velocities=velocities,
        accelerations=accelerations, force=applied, motor_force=drive, stuck=direction == 0,
        metrics={name: float(metrics[i]) for i, name in enumerate(METRIC_NAMES)},
        spectral_radius=radius, in_modes=True,
    )


# the fused lockstep pass (lockstep.run_lockstep_fused) where the shape fits; False runs
# every lockstep chunk in run_lockstep (the benchmarks and tests compare the two)
LOCKSTEP_FUSED = True


def _run_lockstep(pool, z0, direction0, n_samples, ts, segments, kind, params, plants, drive,
                  sensors, acc_noise, force_noise, settling, rules, metrics, status,
                  stop, forms=None) -> None:
    """One chunk in lockstep, its trials split in contiguous slices over numba's
    threads (the kernels release the GIL): in the plant's modes when ``forms`` (its
    stacked modal form) is given (:mod:`cmmsd.sim.lockstep_modal`), else the dense step,
    the paper's shape (two masses, no current-loop lag, no accelerometer filter: four
    states) in the fused pass and every other shape in the pass-per-phase kernel."""
    import numba

    from . import lockstep, lockstep_modal

    plant = kernels.Plant(plants.phi[0], plants.gamma[0], plants.masses[0],
                          plants.stiffnesses[0], plants.dampings[0], plants.hardening[0],
                          float(plants.viscous[0]), float(plants.coulomb[0]),
                          float(plants.static[0]), plants.levels, int(plants.n_sub[0]))
    m = z0.shape[0]
    slices = max(1, min(numba.get_num_threads(), m // 8))
    bounds = np.linspace(0, m, slices + 1).astype(int)
    noisy = sensors.accelerometer_noise > 0.0
    if forms is not None:
        form = modal.ModalForm(*(field[0] for field in forms))
    else:
        kernel = lockstep.run_lockstep_fused if LOCKSTEP_FUSED and z0.shape[1] == 4 \
            and plant.masses.shape[0] == 2 else lockstep.run_lockstep

    def run(a: int, b: int) -> None:
        sensing = kernels.Sensing(sensors.encoder_resolution, sensors.accelerometer_bias,
                                  _filter_rate(sensors), acc_noise[a:b], force_noise[a:b],
                                  np.empty(0, dtype=np.bool_))
        common = (np.ascontiguousarray(z0[a:b].T), direction0[a:b].copy(), n_samples, ts,
                  segments, kind, np.ascontiguousarray(params[a:b].T), plant)
        if forms is not None:
            lockstep_modal.run_lockstep_modal(*common, form, drive, sensing, noisy, settling,
                                              rules, metrics[a:b], status[a:b], stop[a:b])
        else:
            kernel(*common, drive, sensing, noisy, settling, rules, metrics[a:b],
                   status[a:b], stop[a:b])

    list(pool.map(lambda i: run(bounds[i], bounds[i + 1]), range(slices)))


EXCURSION_FACTOR = 100.0  # a mass 100 spans (plus 1 m) from the start has diverged


def excursion_bound(segments: np.ndarray, positions0: np.ndarray, start: float) -> float:
    """How far [m] a mass may get from the reference's start before the trial is called
    diverged: 1 m plus 100 times the span of the reference and of the initial
    positions. No stable loop on a machine axis gets there; an unstable one would
    otherwise return positions kilometres off a millimetre move as if they were data."""
    references = segments[..., 1]
    # the initial positions are few (one per mass): a Python max, the same numbers
    span = max(float(np.max(references) - np.min(references)),
               max(abs(float(x) - start) for x in positions0) if positions0.size else 0.0)
    return 1.0 + EXCURSION_FACTOR * span


def _raise_for_status(status: int, stop: int, period: float, controller, parameter_map,
                      map_coordinate) -> None:
    if status == kernels.STATUS_DIVERGED:
        raise SimulationError(
            "controller", controller,
            f"the closed loop diverged: a mass left the bound the move and the plant allow "
            f"(1 m plus 100 times the move's span from its start; see excursion_bound) at "
            f"sample {stop} (t = {stop * period:.6g} s); the gains are unstable for this "
            f"chain and period")
    if status == kernels.STATUS_OUTSIDE_MAP:
        low, high = parameter_map.bounds(map_coordinate)
        raise SimulationError(
            f"position[{map_coordinate}]", f"at sample {stop} (t = {stop * period:.6g} s)",
            f"left the map's range [{low}, {high}] m")


def _map_arguments(chain: Chain, parameter_map: ParameterMap, map_coordinate: str | None,
                   coordinate_schedule, n_samples: int, own_start: float):
    if not isinstance(parameter_map, ParameterMap):
        raise SimulationError("parameter_map", parameter_map, "must be a ParameterMap")
    if parameter_map.n_masses != chain.n_masses:
        raise SimulationError("parameter_map", f"{parameter_map.n_masses} masses",
                              f"must describe the chain's {chain.n_masses} masses")
    if map_coordinate is None:
        if len(parameter_map.coordinates) != 1:
            raise SimulationError("map_coordinate", None, "must name the axis's own "
                                  f"coordinate among {parameter_map.coordinates}")
        map_coordinate = parameter_map.coordinates[0]
    own = parameter_map.index(map_coordinate)
    d = len(parameter_map.coordinates)
    if coordinate_schedule is None:
        if d != 1:
            raise SimulationError("coordinate_schedule", None,
                                  f"is needed for the map's other coordinates "
                                  f"{tuple(c for c in parameter_map.coordinates if c != map_coordinate)}")
        schedule = np.zeros((n_samples, 1))
    else:
        schedule = finite_array("coordinate_schedule", coordinate_schedule, SimulationError,
                                shape=(n_samples, d)).copy()
    schedule[:, own] = own_start
    parameter_map.check_inside("coordinate_schedule", schedule)
    offsets = np.concatenate(([0], np.cumsum([g.size for g in parameter_map.grid]))).astype(
        np.int64)
    nodes = np.concatenate(parameter_map.grid)
    chain_start = parameter_map.chain_at(schedule[0])
    chain_start = Chain(chain_start.masses, chain_start.stiffnesses, chain_start.dampings,
                        chain.hardening)
    return (nodes, offsets, parameter_map.flat_parameters(), own,
            np.ascontiguousarray(schedule)), chain_start, map_coordinate


def _check_map_sampling(parameter_map: ParameterMap, period: float) -> None:
    # The fastest mode anywhere in the map must be sampled (checked at every node).
    shape = parameter_map.shape
    for index in np.ndindex(*shape):
        chain = Chain(tuple(parameter_map.masses[index]), tuple(parameter_map.stiffnesses[index]),
                      tuple(parameter_map.dampings[index]))
        if chain.fastest_mode() * period >= math.pi:
            position = {c: float(g[i]) for c, g, i in zip(parameter_map.coordinates,
                                                          parameter_map.grid, index)}
            raise SimulationError("period", period, f"too coarse for the fastest mode of the "
                                  f"map at {position} ({chain.fastest_mode():.6g} rad/s)")


@checked_fields(SimulationError)
@dataclass(frozen=True)
class TrialSpec:
    """One trial of a batch: what differs between trials.

    Attributes:
        chain, controller, reference, friction, initial_state: as for :func:`simulate`.
        n_samples, period: optional; when given they must agree with the batch's.
    """

    chain: Chain
    controller: Controller
    reference: Reference | None
    friction: MotorFriction = field(default_factory=MotorFriction)
    initial_state: np.ndarray | None = None
    n_samples: int | None = None
    period: float | None = None


@dataclass(frozen=True, eq=False)
class BatchResult:
    """Metrics of every trial, ``(n_trials,)`` each (names in METRIC_NAMES; times in s,
    overshoots and errors in m, force in N); ``inf`` for a time that never settled.
    ``in_modes[i]``: trial i was stepped in its plant's modes (:mod:`cmmsd.sim.modal`),
    not by the dense step. ``spectral_radius[i]``: of trial i's sampled linear loop
    (:mod:`cmmsd.sim.loop_stability`; NaN where there is no single linear loop);
    ``diverging[i]``: it is 1 or more, so trial i's metrics are a transient of a
    diverging loop, at any length."""

    metrics: dict[str, np.ndarray]
    in_modes: np.ndarray | None = None
    spectral_radius: np.ndarray | None = None

    @property
    def diverging(self) -> np.ndarray:
        if self.spectral_radius is None:
            return np.zeros(self.n_trials, dtype=bool)
        return self.spectral_radius >= 1.0

    @property
    def n_trials(self) -> int:
        return int(next(iter(self.metrics.values())).shape[0])


@checked(SimulationError)
def simulate_batch(
    specs: Sequence[TrialSpec],
    n_samples: int,
    *,
    seeds: np.random.SeedSequence,
    period: float = DEFAULT_PERIOD,
    sensors: Sensors = Sensors.ideal(),
    actuator: Actuator = Actuator(),
    chunk_size: int = 512,
    engine: Literal["compiled", "reference"] = "compiled",
    lockstep: bool = True,
    step: Literal["auto", "dense", "modal"] = "auto",
    supervision: Supervision = Supervision(),
) -> BatchResult:
    """Run many trials on all cores and keep only their metrics.

    Trial i draws its noise from ``np.random.default_rng(seeds.spawn(n_trials)[i])``,
    so its metrics are bit for bit those of ``simulate`` with that generator. Trials
    are run ``chunk_size`` at a time: only one chunk's noise is in memory at once, and
    no signal is kept.

    ``lockstep``: a chunk whose trials share one linear plant, one reference and one
    controller kind runs them side by side in the CPU's vector lanes
    (:mod:`cmmsd.sim.lockstep`), split over numba's threads; the metrics are bit for
    bit the same as one trial at a time (``lockstep=False``, and any other chunk). Such a
    chunk stepped in modes runs in lockstep in its modes (:mod:`cmmsd.sim.lockstep_modal`;
    at N = 20, 0.31-0.47x the time of one modal trial at a time in
    ``bench/long_chains.py``): equal to one modal trial at a time to rounding (its sums
    over the modes in the modes' order; tested to 1e-8 relative), not bit for bit.

    ``step``: how a linear plant is advanced. ``"dense"``: the dense exact step, bit for
    bit ``simulate``'s. ``"modal"``: in the plant's modes (:mod:`cmmsd.sim.modal`), linear
    in N; not the dense step's bits: within 2e-12 of the states' scale where the loop
    does not amplify rounding, and within a few times the dense step's own spread where
    it does (a quantised encoder, chatter, saturation; measured, see the module); a
    plant without an accurate modal form, or with hardening springs, is refused.
    ``"auto"`` (default): the faster of the two where it matters, measured: every chunk
    runs in modes from ``modal.MODAL_FROM`` = 16 states (N >= 8), where the modal step is
    1.5-4x faster than the lockstep batch and 2-4.5x faster than the one-trial dense
    step; dense below (in lockstep where the chunk fits), and
    wherever a plant has hardening springs or no accurate modal form, or has too few
    trial-samples in the batch to repay its decomposition (``modal.MODAL_MIN_TRIAL_SAMPLES``;
    the decomposition costs about 4 ms at N = 8 and 11 ms at N = 20, measured).
    ``BatchResult.in_modes`` says which trials were stepped in modes.

    ``supervision``: every trial's start check and non-finite hold, as for
    :func:`simulate`.
    """
    specs = list(specs)
    if not specs:
        raise SimulationError("specs", specs, "must hold at least one trial")
    n_samples = _check_n_samples(n_samples)
    ts = positive("period", period, SimulationError)
    if not isinstance(seeds, np.random.SeedSequence):
        raise SimulationError("seeds", seeds, "must be a numpy.random.SeedSequence")
    if step not in ("auto", "dense", "modal"):
        raise SimulationError("step", step, "must be 'auto', 'dense' or 'modal'")
    if step == "modal" and engine != "compiled":
        raise SimulationError("step", step, "the modal step exists in the compiled engine "
                                            "only; use step='dense' with engine='reference'")
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise SimulationError("chunk_size", chunk_size, "must be an integer >= 1")
    n = None
    sampled = set()  # chains whose sampling was checked: a Monte-Carlo batch shares a few
    for i, spec in enumerate(specs):
        if not isinstance(spec, TrialSpec):
            raise SimulationError(f"specs[{i}]", spec, "must be a TrialSpec")
        if spec.n_samples is not None and spec.n_samples != n_samples:
            raise SimulationError(f"specs[{i}].n_samples", spec.n_samples,
                                  f"must equal the batch's n_samples = {n_samples}")
        if spec.period is not None and spec.period != ts:
            raise SimulationError(f"specs[{i}].period", spec.period,
                                  f"must equal the batch's period = {ts}")
        if n is None:
            n = spec.chain.n_masses
        elif spec.chain.n_masses != n:
            raise SimulationError(f"specs[{i}].chain", f"{spec.chain.n_masses} masses",
                                  f"all trials of a batch must have N = {n} masses")
        if id(spec.chain) not in sampled:
            check_sampling(spec.chain, ts)
            sampled.add(id(spec.chain))
    children = seeds.spawn(len(specs))
    nz = _state_size(n, actuator, sensors)
    nw = 2 + max(n - 1, 0)
    all_metrics = np.empty((len(specs), kernels.N_METRICS))
    in_modes = np.zeros(len(specs), dtype=bool)
    kernel = _engine(engine)
    # one noise buffer for every chunk, filled by threads (numpy releases the GIL)
    capacity = min(chunk_size, len(specs))
    acc_buffer = np.empty((capacity, n_samples, n - 1))
    force_buffer = np.empty((capacity, 0))  # no signal is kept: the force noise is unused
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        _run_chunks(specs, n, nz, nw, n_samples, ts, sensors, actuator, chunk_size, children,
                    acc_buffer, force_buffer, pool, kernel, all_metrics,
                    lockstep and engine == "compiled", step if engine == "compiled" else "dense",
                    in_modes, np.array(_supervision_fields(supervision), dtype=float))
    # the loop's radius once per distinct (chain, controller, viscous friction): the
    # objects are frozen, so the same objects give the same loop (issue 24, item 4)
    known: dict[tuple, float] = {}

    def radius(spec: TrialSpec) -> float:
        key = (id(spec.chain), id(spec.controller), spec.friction.viscous)
        if key not in known:
            r = loop_spectral_radius(spec.chain, spec.controller, ts, actuator,
                                     sensors.accelerometer_bandwidth, spec.friction.viscous)
            known[key] = np.nan if r is None else r
        return known[key]

    radii = np.array([radius(spec) for spec in specs], dtype=float)
    if np.any(radii >= 1.0):
        worst = int(np.nanargmax(radii))
        warn_if_unstable(float(radii[worst]), f"simulate_batch: {int(np.sum(radii >= 1.0))} of "
                         f"{len(specs)} trials, the worst specs[{worst}]")
    return BatchResult({name: all_metrics[:, i].copy() for i, name in enumerate(METRIC_NAMES)},
                       in_modes, radii)


def _plant_key(spec: TrialSpec) -> tuple:
    return (spec.chain.masses, spec.chain.stiffnesses, spec.chain.dampings,
            spec.chain.hardening, spec.friction)


def _chunk_forms(plant_keys, step, long_enough, actuator, sensors, ts, nz, n_sub, first,
                 plant_index, samples_per_plant):
    """The stacked modal forms of a chunk's plants when the chunk is stepped in modes,
    else None (``step``: see :func:`simulate_batch`; ``long_enough``: the chain is long
    enough for ``auto`` to choose the modes; ``samples_per_plant``: the batch's
    trial-samples of each plant, which must repay its decomposition under ``auto``)."""
    if step == "dense" or (step == "auto" and not long_enough):
        return None
    if step == "auto" and any(samples_per_plant[key] < modal.MODAL_MIN_TRIAL_SAMPLES
                              for key in plant_keys):
        return None
    forms = []
    for index, (ms, ks, cs, k3, fr) in enumerate(plant_keys):
        trial = first + int(np.argmax(plant_index == index))
        if n_sub[index] != 1:
            if step == "modal":
                raise SimulationError(f"specs[{trial}].chain.hardening", k3,
                                      "must be zero with step='modal' (hardening springs "
                                      "are not linear; use step='dense' or 'auto')")
            return None
        form = _modal_form(ms, ks, cs, fr.viscous, actuator.current_loop_time_constant,
                           _filter_rate(sensors), ts, nz)
        if isinstance(form, str):
            if step == "modal":
                raise SimulationError(f"specs[{trial}].chain", "no accurate modal form",
                                      f"must decompose for step='modal': {form}")
            return None
        forms.append(form)
    return modal.stack_forms(forms)


def _run_chunks(specs, n, nz, nw, n_samples, ts, sensors, actuator, chunk_size, children,
                acc_buffer, force_buffer, pool, kernel, all_metrics, lockstep, step,
                in_modes, rules) -> None:
    # a batch shares a few chain, friction, controller and reference objects among many
    # trials: what is derived from them is derived once per object (by identity: the
    # specs hold every object for the whole call) and gathered per trial with numpy
    samples_per_plant: dict[tuple, int] = {}
    plant_keys_by_object: dict[tuple, tuple] = {}
    for spec in specs:
        objects = (id(spec.chain), id(spec.friction))
        key = plant_keys_by_object.get(objects)
        if key is None:
            key = plant_keys_by_object[objects] = _plant_key(spec)
        samples_per_plant[key] = samples_per_plant.get(key, 0) + n_samples

    for first in range(0, len(specs), chunk_size):
        chunk = specs[first:first + chunk_size]
        m = len(chunk)
        plants: dict[tuple, int] = {}
        references: dict[int, int] = {}
        plant_index = np.empty(m, dtype=np.int64)
        segment_index = np.empty(m, dtype=np.int64)
        segment_tables = []
        acc_noise = acc_buffer[:m]
        force_noise = force_buffer[:m]
        controllers: dict[int, int] = {}  # one controller's parameters once a chunk
        controller_rows: list[tuple] = []
        controller_index = np.empty(m, dtype=np.int64)
        plant_of: dict[tuple, int] = {}
        initial_of: dict[tuple, int] = {}  # (reference, initial state, friction)
        initial_rows: list[tuple] = []
        initial_index = np.empty(m, dtype=np.int64)
        for j, spec in enumerate(chunk):
            index = controllers.get(id(spec.controller))
            if index is None:
                kind, p, open_loop = _controller_parameters(spec.controller, n, n_samples)
                if open_loop is not None:
                    raise SimulationError(f"specs[{first + j}].controller", spec.controller,
                                          "open-loop trials are not batched; use simulate")
                index = controllers[id(spec.controller)] = len(controller_rows)
                controller_rows.append((kind, p))
            controller_index[j] = index
            objects = (id(spec.chain), id(spec.friction))
            index = plant_of.get(objects)
            if index is None:
                index = plant_of[objects] = plants.setdefault(plant_keys_by_object[objects],
                                                              len(plants))
            plant_index[j] = index
            ref_key = id(spec.reference)
            if ref_key not in references:
                references[ref_key] = len(segment_tables)
                segment_tables.append(_segments(spec.reference, 0.0))
            segment_index[j] = references[ref_key]
            objects = (ref_key, id(spec.initial_state), id(spec.friction))
            index = initial_of.get(objects)
            if index is None:
                index = initial_of[objects] = len(initial_rows)
                initial_rows.append(_initial(n, nz, spec.reference, spec.initial_state,
                                             spec.friction))
            initial_index[j] = index
        kinds = np.array([kind for kind, _ in controller_rows], dtype=np.int64)[controller_index]
        params = np.zeros((len(controller_rows), max(2 + n, 6)))  # AF: 2 + N; cascade: 6
        for index, (_, p) in enumerate(controller_rows):
            params[index, :p.size] = p
        params = params[controller_index]
        z0 = np.array([row for row, _ in initial_rows]).reshape(-1, nz)[initial_index]
        direction0 = np.array([d for _, d in initial_rows], dtype=np.int64)[initial_index]
        targets = np.array([table[-1, 1] for table in segment_tables])[segment_index]
        starts = np.array([table[0, 1] for table in segment_tables])[segment_index]
        n_plants = len(plants)
        plant_keys = list(plants)  # in index order (dicts keep insertion order)
        phi = np.empty((n_plants, 2, FRICTION_LEVELS + 1, nz, nz))
        gamma = np.empty((n_plants, 2, FRICTION_LEVELS + 1, nz, nw))
        masses = np.empty((n_plants, n))
        stiffnesses = np.empty((n_plants, n - 1))
        dampings = np.empty((n_plants, n - 1))
        hardening = np.empty((n_plants, n - 1))
        viscous = np.empty(n_plants)
        coulomb = np.empty(n_plants)
        static = np.empty(n_plants)
        n_sub = np.empty(n_plants, dtype=np.int64)
        for (ms, ks, cs, k3, fr), index in plants.items():
            n_sub[index] = NONLINEAR_SUBSTEPS if any(k3) else 1
            phi[index], gamma[index] = _tables(ms, ks, cs, fr.viscous,
                                               actuator.current_loop_time_constant,
                                               _filter_rate(sensors), ts, FRICTION_LEVELS, nz)
            masses[index], stiffnesses[index], dampings[index], hardening[index] = ms, ks, cs, k3
            viscous[index], coulomb[index], static[index] = fr.viscous, fr.coulomb, fr.static
        longest = max(t.shape[0] for t in segment_tables)
        segments = np.empty((len(segment_tables), longest, 5))
        for index, table in enumerate(segment_tables):
            segments[index, :table.shape[0]] = table
            segments[index, table.shape[0]:] = table[-1]
            segments[index, table.shape[0]:, 0] = np.inf  # padding is never reached
        # excursion_bound of every trial at once (the largest is the chunk's): the span
        # of each reference table used, and of every initial position from its start
        used = np.unique(segment_index)
        reference_span = max(float(np.max(segments[i, :, 1]) - np.min(segments[i, :, 1]))
                             for i in used)
        initial_span = float(np.max(np.abs(z0[:, :n] - starts[:, None]))) if n else 0.0
        bound = 1.0 + EXCURSION_FACTOR * max(reference_span, initial_span)
        status = np.empty(m, dtype=np.int64)
        stop = np.empty(m, dtype=np.int64)
        plants = kernel.Plant(phi, gamma, masses, stiffnesses, dampings, hardening, viscous,
                              coulomb, static, FRICTION_LEVELS, n_sub)
        drive = _drive_record(kernel, actuator)
        settling = kernel.Settling(0.0, 0.0, RISE_TOLERANCE, CYCLE_TOLERANCE, bound)
        lockstep_fits = lockstep and n_plants == 1 and len(segment_tables) == 1 \
            and n_sub[0] == 1 and bool(np.all(kinds == kinds[0]))
        # auto: the modal step from MODAL_FROM states, where it is the faster; below, the
        # lockstep batch where it fits
        forms = _chunk_forms(plant_keys, step, nz >= modal.MODAL_FROM, actuator, sensors, ts, nz,
                             n_sub, first, plant_index, samples_per_plant)
        # the accelerometers' noise, drawn first from each trial's generator as simulate
        # draws it (the force's noise, drawn after it, changes no metric: not drawn);
        # noise-free, the lockstep and modal kernels read none, the one-trial kernel adds
        # zeros
        if sensors.accelerometer_noise > 0.0:
            list(pool.map(lambda j: _fill_noise(
                sensors, np.random.default_rng(children[first + j]), acc_noise[j],
                np.empty(0)), range(m)))
        elif forms is None and not lockstep_fits:
            acc_noise[...] = 0.0
        if lockstep_fits:  # in lockstep: in modes where forms were made, else dense
            in_modes[first:first + m] = forms is not None
            _run_lockstep(pool, z0, direction0, n_samples, ts, segment_tables[0],
                          int(kinds[0]), params, plants, drive, sensors, acc_noise,
                          force_noise, settling._replace(target=targets[0], start=starts[0]),
                          rules, all_metrics[first:first + m], status, stop, forms)
        elif forms is not None:
            in_modes[first:first + m] = True
            modal.run_batch_modal(
                z0, direction0, n_samples, ts, segments, segment_index, plants, plant_index,
                forms, kinds, params,
                acc_noise if sensors.accelerometer_noise > 0.0 else acc_noise[:, :0], drive,
                kernel.Sensing(sensors.encoder_resolution, sensors.accelerometer_bias,
                               _filter_rate(sensors), np.empty((0, 0)), np.empty(0),
                               np.empty(0, dtype=np.bool_)),
                settling, targets, starts, rules, all_metrics[first:first + m], status, stop)
        else:
            kernel.run_batch(
                z0, direction0, n_samples, ts, segments, segment_index, plants, plant_index,
                kinds, params, acc_noise, force_noise, drive,
                kernel.Sensing(sensors.encoder_resolution, sensors.accelerometer_bias,
                               _filter_rate(sensors), np.empty((0, 0)), np.empty(0),
                               np.empty(0, dtype=np.bool_)),
                settling, targets, starts, rules, all_metrics[first:first + m], status, stop)
        for j in np.flatnonzero(status != kernels.STATUS_OK):  # the first one raises
            _raise_for_status(int(status[j]), int(stop[j]), ts,
                              f"specs[{first + j}].controller", None, None)

