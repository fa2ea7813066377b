"""The sampled loops as linear systems, with the drive's lags: what a servo engineer
measures before commissioning a controller.

The plant of one axis seen by the controller is the chain (eq. 1) behind the drive: the
command of sample k is held over a sample (zero-order hold), optionally one sample late
(computation delay) and through the current loop's first-order lag; it is measured at
t_k by the encoder (``x_1``) and the accelerometers (``a_2 .. a_N``). Each controller is
a discrete-time system from those measurements to the force command, written exactly as
the simulator's loop computes it (``cmmsd.sim.kernels``), so the closed loop here is the
simulator's frictionless, noiseless loop (tested against it) and every figure below
belongs to the loop that is simulated.

Loops are broken where a servo engineer breaks them:

- ``force``: at the force command, for every controller (the loop the drive closes);
  for acceleration feedback the return ratio there holds the load's resonance fed back
  positively, so only its modulus margin and the spectral radius are meaningful;
- ``pd``: acceleration feedback's PD loop, broken at the PD's output with the
  acceleration feedback closed (Theorem 1's designed loop);
- ``velocity``: the cascade's velocity loop, the position loop open (``k_p = 0``);
- ``position``: the cascade's position loop, broken at the position error with the
  velocity loop closed.

From a loop's return ratio ``L(e^{j w Ts})`` come the crossover (the highest
``|L| = 1``: the loop's bandwidth; below it a resonance and an antiresonance may cross
too), the phase margin (the least over every gain crossover of the angle between ``L``
and -1, lead or lag; with a stable closed loop this is how much phase may change before
a crossover reaches -1), the gain margin (the least
``1/|L|`` over the phase crossovers with ``|L| < 1``; a phase crossover with ``|L| > 1``
is a gain-reduction margin, reported apart), the modulus margin ``min |1 + L|`` and the
spectral radius of the closed loop. The accelerometers' band limit of ``Sensors`` and
friction other than viscous are not part of these linear loops.
"""

from __future__ import annotations

from ..boundary import checked, checked_fields

import functools
import math
import typing
from dataclasses import dataclass

import numpy as np

from ..errors import ControlError
from ..model import Actuator, Chain, zoh
from ..validation import positive
from .acceleration_feedback import AccelerationFeedback
from .cascade import CascadeController

N_FREQUENCIES = 4000


@checked_fields(ControlError)
@dataclass(frozen=True, eq=False)
class DiscreteSystem:
    """``s+ = a s + b u``, ``y = c s + d u``, sampled every ``period`` [s]."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    period: float

    def __post_init__(self) -> None:
        a = square_matrix_of("a", self.a)
        n = a.shape[0]
        shapes = {"b": (n, None), "c": (None, n)}
        arrays = {"a": a}
        for name in ("b", "c", "d"):
            array = np.asarray(getattr(self, name), dtype=float)
            if array.ndim != 2 or not np.all(np.isfinite(array)):
                raise ControlError(name, f"shape {array.shape}", "must be a finite matrix")
            want = shapes.get(name)
            if want is not None and any(w is not None and w != h
                                        for w, h in zip(want, array.shape)):
                raise ControlError(name, f"shape {array.shape}", f"must fit a ({n} states)")
            arrays[name] = array
        if arrays["d"].shape != (arrays["c"].shape[0], arrays["b"].shape[1]):
            raise ControlError("d", f"shape {arrays['d'].shape}",
                               "must be (outputs of c, inputs of b)")
        for name, array in arrays.items():
            object.__setattr__(self, name, array)
        object.__setattr__(self, "period", positive("period", self.period, ControlError))

    def frequency_response(self, omega: np.ndarray) -> np.ndarray:
        """``(len(omega), n_outputs, n_inputs)`` complex response at ``z = e^{j w Ts}``,
        ``omega`` in rad/s."""
        omega = np.asarray(omega, dtype=float)
        z = np.exp(1j * omega * self.period)
        n = self.a.shape[0]
        if z.size == 1:  # the root finders' scalar calls: one solve, the same LAPACK call
            # (bit for bit the stacked path's values) without the stack's set-up
            x = np.linalg.solve(z.reshape(()) * np.eye(n) - self.a, self.b)
            return (self.c @ x + self.d)[None]
        resolvent = z[:, None, None] * np.eye(n) - self.a
        x = np.linalg.solve(resolvent, np.broadcast_to(self.b, (z.size,) + self.b.shape))
        return self.c @ x + self.d


MAX_MASSES = 1000  # masses of a chain a loop is built for, at most


def square_matrix_of(name: str, value) -> np.ndarray:
    from ..validation import square_matrix

    return square_matrix(name, value, ControlError)


def _check_period(chain: Chain, period: float) -> float:
    """A sampling period that represents the chain's fastest mode (w Ts < pi), as the
    simulator requires: beyond it the sampled loop is not the machine's."""
    ts = positive("period", period, ControlError)
    w_max = chain.fastest_mode()
    if w_max * ts >= math.pi:
        raise ControlError("period", ts, f"too coarse for the chain's fastest mode "
                           f"({w_max:.6g} rad/s); must be < pi / w_max = {math.pi / w_max:.6g} s")
    if ts > 1e3:
        raise ControlError("period", ts, "must be at most 1000 s")
    return ts


@checked(ControlError)
def plant_with_drive(chain: Chain, period: float, actuator: Actuator = Actuator(),
                     viscous: float = 0.0,
                     accelerometer_bandwidth: float = math.inf) -> DiscreteSystem:
    """The sampled plant from the force command to the measurements ``(x_1, a_2..a_N)``.

    States: ``(x_1..x_N, v_1..v_N[, F][, f_2..f_N][, u_pending])``; ``F`` is the force of
    a current loop with a lag, ``f_i`` the accelerometers' first-order low-passes of
    ``accelerometer_bandwidth`` [Hz] (as :class:`cmmsd.sim.Sensors` models them: then
    they are what is measured), ``u_pending`` the command of the previous sample when
    the drive computes one sample late. ``viscous`` [N s/m] is the motor's viscous
    friction."""
    if not isinstance(chain, Chain):
        raise ControlError("chain", chain, "must be a cmmsd.model.Chain")
    ad, bd, c = _sampled_plants(np.array([chain.masses]), chain, period, actuator, viscous,
                                accelerometer_bandwidth)
    return DiscreteSystem(ad[0], bd[0], c[0], np.zeros((chain.n_masses, 1)), period)


def _sampled_plants(masses: np.ndarray, chain: Chain, period: float, actuator: Actuator,
                    viscous: float, accelerometer_bandwidth: float = math.inf
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(Ad, Bd, C)`` of :func:`plant_with_drive` for plants that differ from ``chain``
    only in their masses, ``masses (P, N)``: one batched matrix exponential (the same
    Pade approximant per matrix, so each plant's matrices are those of its own call)."""
    if not isinstance(actuator, Actuator):
        raise ControlError("actuator", actuator, "must be a cmmsd.model.Actuator")
    _check_period(chain, period)
    p, n = masses.shape
    m_inv = 1.0 / masses
    a = np.zeros((p, 2 * n, 2 * n))  # Chain.state_space, for every mass set at once
    a[:, :n, n:] = np.eye(n)
    a[:, n:, :n] = -m_inv[:, :, None] * chain.stiffness_matrix()
    a[:, n:, n:] = -m_inv[:, :, None] * chain.damping_matrix()
    a[:, n, n] -= viscous / masses[:, 0]
    lag = actuator.current_loop_time_constant
    if lag > 0.0:
        nz = 2 * n + 1
        a_full = np.zeros((p, nz, nz))
        a_full[:, :2 * n, :2 * n] = a
        a_full[:, n, 2 * n] = 1.0 / masses[:, 0]
        a_full[:, 2 * n, 2 * n] = -1.0 / lag
        b_full = np.zeros((p, nz, 1))
        b_full[:, 2 * n, 0] = 1.0 / lag
    else:
        nz = 2 * n
        a_full = a
        b_full = np.zeros((p, nz, 1))
        b_full[:, n, 0] = m_inv[:, 0]
    filtered = math.isfinite(accelerometer_bandwidth) and n > 1
    if filtered:  # f_i' = w (a_i - f_i): the loads' accelerations through the low-pass
        w = 2.0 * math.pi * accelerometer_bandwidth
        core = nz
        nz = core + n - 1
        grown = np.zeros((p, nz, nz))
        grown[:, :core, :core] = a_full
        grown[:, core:, :2 * n] = w * a[:, n + 1:, :]
        grown[:, core:, core:] = -w * np.eye(n - 1)
        a_full = grown
        b_full = np.concatenate((b_full, np.zeros((p, n - 1, 1))), axis=1)
    ad, bd = zoh(a_full, b_full, period)
    # measured at t_k: the motor position and the load accelerations, which depend on
    # positions and velocities only (the drive's force acts on mass 1), or their filters
    c = np.zeros((p, n, nz))
    c[:, 0, 0] = 1.0
    if filtered:
        c[:, 1:, nz - (n - 1):] = np.eye(n - 1)
    else:
        c[:, 1:, :2 * n] = a[:, n + 1:, :]
    if actuator.computation_delay:
        ad2 = np.zeros((p, nz + 1, nz + 1))
        ad2[:, :nz, :nz] = ad
        ad2[:, :nz, nz] = bd[:, :, 0]
        bd2 = np.zeros((p, nz + 1, 1))
        bd2[:, nz, 0] = 1.0
        ad, bd, c = ad2, bd2, np.concatenate((c, np.zeros((p, n, 1))), axis=2)
    return ad, bd, c


@checked(ControlError)
def controller_system(controller: AccelerationFeedback | CascadeController, n_masses: int,
                      period: float, *, open_position_loop: bool = False) -> DiscreteSystem:
    """The feedback part of a controller (references at rest): inputs
    ``(x_1, a_2..a_N)``, output the force command, as the simulator computes it.

    With ``open_position_loop`` the cascade gets a second block of inputs: its position
    error (``x^d - x_1`` in operation) enters apart from the encoder, so that the
    position loop can be broken there; the velocity is still taken from ``x_1``."""
    ts = positive("period", period, ControlError)
    if not 1 <= n_masses <= MAX_MASSES:
        raise ControlError("n_masses", n_masses, f"must be in [1, {MAX_MASSES}]")
    return DiscreteSystem(*_law_matrices(controller, n_masses, ts, open_position_loop), ts)


class _Law(typing.NamedTuple):
    """A controller's state space as :func:`controller_system` builds it, unchecked."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray


def _law_matrices(controller, n_masses: int, ts: float, open_position_loop: bool = False
                  ) -> _Law:
    """The matrices of :func:`controller_system` (its arguments checked by the caller)."""
    if isinstance(controller, AccelerationFeedback):
        if len(controller.masses) != n_masses:
            raise ControlError("controller.masses", controller.masses,
                               f"must have one mass per chain mass ({n_masses})")
        k1, k2 = controller.derivative_gain, controller.proportional_gain
        # state: the previous encoder reading; v = (x_1 - x_1,prev) / Ts
        a = np.zeros((1, 1))
        b = np.zeros((1, n_masses))
        b[0, 0] = 1.0
        c = np.array([[k1 / ts]])
        d = np.array([[-(k2 + k1 / ts), *controller.masses[1:]]])
        return _Law(a, b, c, d)
    if not isinstance(controller, CascadeController):
        raise ControlError("controller", controller,
                           "must be AccelerationFeedback or CascadeController")
    kp, kv, ki = controller.kernel_parameters()[:3]
    alpha = controller.filter_coefficient(ts)
    filtered = alpha < 1.0
    # states: previous encoder q, [previous filtered velocity], integral I;
    # inputs: x_1, [position error]
    n_states = 3 if filtered else 2
    i_int = n_states - 1
    vf_state = np.zeros(n_states)  # v_f in terms of the states ...
    vf_state[0] = -alpha / ts
    if filtered:
        vf_state[1] = 1.0 - alpha
    vf_x1 = alpha / ts  # ... and of x_1
    n_in = n_masses + (1 if open_position_loop else 0)
    ev_state = -vf_state
    ev_input = np.zeros(n_in)
    ev_input[0] = -vf_x1 - (0.0 if open_position_loop else kp)
    if open_position_loop:
        ev_input[n_masses] = kp
    a = np.zeros((n_states, n_states))
    b = np.zeros((n_states, n_in))
    b[0, 0] = 1.0  # q+ = x_1
    if filtered:
        a[1] = vf_state
        b[1, 0] = vf_x1
    a[i_int] = ts * ev_state
    a[i_int, i_int] += 1.0
    b[i_int] = ts * ev_input
    g = kv + ki * ts  # u = Kv e_v + Ki (I_prev + Ts e_v)
    c = (g * ev_state)[None, :]
    c[0, i_int] += ki
    d = (g * ev_input)[None, :]
    return _Law(a, b, c, d)


def _series(plant: DiscreteSystem, law: DiscreteSystem, sign: float) -> DiscreteSystem:
    """``sign * law(plant(u))`` as one system, state ``(plant, law)``; the law's inputs
    beyond the plant's outputs are left open and become the system's extra inputs."""
    n_p, n_c = plant.a.shape[0], law.a.shape[0]
    n_y = plant.c.shape[0]
    extra = law.b.shape[1] - n_y
    a = np.zeros((n_p + n_c, n_p + n_c))
    a[:n_p, :n_p] = plant.a
    a[n_p:, :n_p] = law.b[:, :n_y] @ plant.c
    a[n_p:, n_p:] = law.a
    b = np.zeros((n_p + n_c, 1 + extra))
    b[:n_p, :1] = plant.b
    b[n_p:, 1:] = law.b[:, n_y:]
    c = sign * np.hstack((law.d[:, :n_y] @ plant.c, law.c))
    d = np.zeros((1, 1 + extra))
    d[:, 1:] = sign * law.d[:, n_y:]
    return DiscreteSystem(a, b, c, d, plant.period)


@checked(ControlError)
def loop_at_force(chain: Chain, controller: AccelerationFeedback | CascadeController,
                  period: float, actuator: Actuator = Actuator(), viscous: float = 0.0,
                  *, open_position_loop: bool = False,
                  accelerometer_bandwidth: float = math.inf) -> DiscreteSystem:
    """The return ratio ``L`` broken at the force command: inject a force, and ``L``
    is minus what the controller sends back (the loop is ``u = u_in - L u``)."""
    plant = plant_with_drive(chain, period, actuator, viscous, accelerometer_bandwidth)
    law = controller_system(controller, chain.n_masses, period,
                            open_position_loop=open_position_loop)
    loop = _series(plant, law, -1.0)
    return DiscreteSystem(loop.a, loop.b[:, :1], loop.c, loop.d[:, :1], period)


@checked(ControlError)
def velocity_loop(chain: Chain, controller: CascadeController, period: float,
                  actuator: Actuator = Actuator(), viscous: float = 0.0) -> DiscreteSystem:
    """The cascade's velocity loop: broken at the force command with the position loop
    open (its error input held at 0)."""
    _check_cascade(controller)
    return loop_at_force(chain, controller, period, actuator, viscous,
                         open_position_loop=True)


@checked(ControlError)
def position_loop(chain: Chain, controller: CascadeController, period: float,
                  actuator: Actuator = Actuator(), viscous: float = 0.0) -> DiscreteSystem:
    """The cascade's position loop, broken at the position error with the velocity loop
    closed: ``L_p`` maps the injected position error to ``x_1``."""
    _check_cascade(controller)
    plant = plant_with_drive(chain, period, actuator, viscous)
    law = controller_system(controller, chain.n_masses, period, open_position_loop=True)
    open_loop = _series(plant, law, 1.0)  # inputs (u, e_p), output u
    # close the velocity loop: u = (its output), the second input is the injection
    a = open_loop.a + open_loop.b[:, :1] @ open_loop.c
    b = open_loop.b[:, 1:] + open_loop.b[:, :1] @ open_loop.d[:, 1:]
    n_p = plant.a.shape[0]
    c = np.zeros((1, a.shape[0]))
    c[0, :n_p] = plant.c[0]
    return DiscreteSystem(a, b, c, np.zeros((1, 1)), period)


@checked(ControlError)
def pd_loop(chain: Chain, controller: AccelerationFeedback, period: float,
            actuator: Actuator = Actuator(), viscous: float = 0.0) -> DiscreteSystem:
    """Acceleration feedback's PD loop (Theorem 1's ``m_1 s^2 + k_1 s + k_2``): broken at
    the PD part's output with the acceleration feedback ``sum m_i a_i`` closed, so that
    ``L`` maps an injected force to minus the PD's answer."""
    if not isinstance(controller, AccelerationFeedback):
        raise ControlError("controller", controller, "must be AccelerationFeedback")
    plant = plant_with_drive(chain, period, actuator, viscous)
    law = controller_system(controller, chain.n_masses, period)
    # the plant with u = w + sum m_i a_i: the acceleration feedback closed inside it
    feedback = law.d[:, 1:] @ plant.c[1:]
    inner = DiscreteSystem(plant.a + plant.b @ feedback, plant.b, plant.c[:1],
                           np.zeros((1, 1)), period)
    pd = DiscreteSystem(law.a, law.b[:, :1], law.c, law.d[:, :1], period)
    return _series(inner, pd, -1.0)


def _check_cascade(controller) -> None:
    if not isinstance(controller, CascadeController):
        raise ControlError("controller", controller, "must be a CascadeController")


@checked(ControlError)
def closed_loop_matrix(chain: Chain, controller: AccelerationFeedback | CascadeController,
                       period: float, actuator: Actuator = Actuator(),
                       viscous: float = 0.0,
                       accelerometer_bandwidth: float = math.inf) -> np.ndarray:
    """``A_cl`` of the sampled loop (measure at t_k, compute, hold, advance exactly):
    state ``(plant with drive[, accelerometer filters], controller)``."""
    loop = loop_at_force(chain, controller, period, actuator, viscous,
                         accelerometer_bandwidth=accelerometer_bandwidth)
    return loop.a - loop.b @ loop.c


@checked(ControlError)
def closed_loop_matrices(chain: Chain, masses, controller: AccelerationFeedback |
                         CascadeController, period: float, actuator: Actuator = Actuator(),
                         viscous: float = 0.0,
                         accelerometer_bandwidth: float = math.inf) -> np.ndarray:
    """``A_cl`` of :func:`closed_loop_matrix` for many plants at once, ``(P, n, n)``: the
    chain's springs and dampers with each row of ``masses (P, N)`` [kg], under one
    controller. Built in one batch (one matrix exponential call, stacked products),
    each matrix equal to its own :func:`closed_loop_matrix` (tested bit for bit)."""
    if not isinstance(chain, Chain):
        raise ControlError("chain", chain, "must be a cmmsd.model.Chain")
    masses = np.asarray(masses, dtype=float)
    n = chain.n_masses
    if masses.ndim != 2 or masses.shape[1] != n or not np.all(np.isfinite(masses)) \
            or np.any(masses <= 0):
        raise ControlError("masses", masses.tolist() if masses.size < 20 else masses.shape,
                           f"must be finite masses > 0 kg, shape (P, {n})")
    ad, bd, c = _sampled_plants(masses, chain, period, actuator, viscous,
                                accelerometer_bandwidth)
    return _closed_loops(ad, bd, c, controller_system(controller, n, period), n)


def _closed_loops(ad: np.ndarray, bd: np.ndarray, c: np.ndarray,
                  law: DiscreteSystem | _Law, n: int) -> np.ndarray:
    """``A_cl`` of each sampled plant ``(ad, bd, c)`` of :func:`_sampled_plants` under the
    controller's state space ``law`` (new arrays: the plants are only read)."""
    p, n_p = ad.shape[:2]
    n_c = law.a.shape[0]
    # _series(plant, law, -1) and u = u_in - L u, stacked
    a = np.zeros((p, n_p + n_c, n_p + n_c))
    a[:, :n_p, :n_p] = ad
    a[:, n_p:, :n_p] = law.b[:, :n] @ c
    a[:, n_p:, n_p:] = law.a
    b = np.zeros((p, n_p + n_c, 1))
    b[:, :n_p] = bd
    feedback = np.empty((p, law.c.shape[0], n_p + n_c))  # -(D C, C_law), filled in place
    np.negative(law.d[:, :n] @ c, out=feedback[:, :, :n_p])
    np.negative(law.c, out=feedback[:, :, n_p:])
    return a - b @ feedback


@functools.lru_cache(maxsize=64)
def _sampled_plant(chain: Chain, period: float, actuator: Actuator, viscous: float,
                   accelerometer_bandwidth: float) -> tuple[np.ndarray, ...]:
    """:func:`_sampled_plants` of the chain's own masses, read-only, cached: a learning
    run checks a new controller on the same plant before every trial."""
    matrices = _sampled_plants(np.array([chain.masses]), chain, period, actuator, viscous,
                               accelerometer_bandwidth)
    for matrix in matrices:
        matrix.setflags(write=False)
    return matrices


def closed_loop_on_chain(chain: Chain, controller: AccelerationFeedback | CascadeController,
                         period: float, actuator: Actuator = Actuator(), viscous: float = 0.0,
                         accelerometer_bandwidth: float = math.inf) -> np.ndarray:
    """:func:`closed_loop_matrix` with the sampled plant cached per (chain, period, drive,
    viscous friction, accelerometers): the same matrix bit for bit (the same code;
    tested). For callers that have checked their arguments, which are hashable (the
    simulator's check, itself cached on them)."""
    ad, bd, c = _sampled_plant(chain, period, actuator, viscous, accelerometer_bandwidth)
    law = _law_matrices(controller, chain.n_masses, period)  # as controller_system's
    return _closed_loops(ad, bd, c, law, chain.n_masses)[0]


@checked(ControlError)
def spectral_radius(matrix: np.ndarray) -> float:
    """The largest modulus of the eigenvalues of a square matrix."""
    from ..validation import square_matrix

    return float(np.max(np.abs(np.linalg.eigvals(square_matrix("matrix", matrix,
                                                                ControlError)))))


def spectral_radii(matrices: np.ndarray) -> np.ndarray:
    """The spectral radius of each matrix of a stack ``(P, n, n)``."""
    return np.max(np.abs(np.linalg.eigvals(matrices)), axis=-1)


@dataclass(frozen=True)
class LoopMargins:
    """What a loop's return ratio says (SI units, degrees, decibels).

    Attributes:
        crossover_hz: the highest gain crossover ``|L| = 1`` [Hz] (nan: none).
        phase_margin_deg: the least angle between ``L`` and -1 over every gain
            crossover [deg], in [0, 180].
        phase_margin_hz: where that least margin is [Hz].
        gain_margin_db: ``-20 log10 |L|`` at the phase crossovers with ``|L| < 1``,
            the least [dB] (inf: no such crossover).
        gain_margin_hz: where [Hz].
        gain_reduction_margin_db: at phase crossovers with ``|L| > 1``: how far the gain
            may fall [dB, negative] (-inf: no such crossover).
        modulus_margin: ``min |1 + L|`` (``= 1 / max |S|``).
        spectral_radius: of the closed loop; < 1 is asymptotically stable.
    """

    crossover_hz: float
    phase_margin_deg: float
    phase_margin_hz: float
    gain_margin_db: float
    gain_margin_hz: float
    gain_reduction_margin_db: float
    modulus_margin: float
    spectral_radius: float

    @property
    def stable(self) -> bool:
        return self.spectral_radius < 1.0

    @property
    def delay_margin_s(self) -> float:
        """The extra loop delay [s] that uses up the least phase margin at its crossover:
        ``PM / (2 pi f_PM)`` (inf without a crossover). A loop with a low crossover
        keeps a long delay margin at a small phase margin, so both are stated."""
        if not (math.isfinite(self.phase_margin_deg) and math.isfinite(self.phase_margin_hz)
                and self.phase_margin_hz > 0):
            return math.inf
        return math.radians(self.phase_margin_deg) / (2 * math.pi * self.phase_margin_hz)

    def meets(self, phase_margin_deg: float, gain_margin_db: float) -> bool:
        return (self.stable and self.phase_margin_deg >= phase_margin_deg
                and self.gain_margin_db >= gain_margin_db
                and self.gain_reduction_margin_db <= -gain_margin_db)

    def summary(self) -> dict:
        def number(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None
        return {"crossover_hz": number(self.crossover_hz),
                "phase_margin_deg": number(self.phase_margin_deg),
                "phase_margin_hz": number(self.phase_margin_hz),
                "gain_margin_db": number(self.gain_margin_db),
                "gain_margin_hz": number(self.gain_margin_hz),
                "gain_reduction_margin_db": number(self.gain_reduction_margin_db),
                "modulus_margin": float(self.modulus_margin),
                "delay_margin_s": number(self.delay_margin_s),
                "spectral_radius": float(self.spectral_radius)}


def frequency_grid(period: float, n: int = N_FREQUENCIES) -> np.ndarray:
    """Frequencies [rad/s] from 0.01 Hz to the Nyquist frequency, log-spaced; the
    Nyquist frequency itself is the last."""
    nyquist = math.pi / period
    return np.concatenate((np.geomspace(2 * math.pi * 0.01, nyquist, n)[:-1], [nyquist]))


def zeros(system: DiscreteSystem) -> np.ndarray:
    """Finite transmission zeros of a SISO system (the Rosenbrock pencil's finite
    generalised eigenvalues)."""
    import scipy.linalg  # here, not at import: issue 24, item 1

    n = system.a.shape[0]
    pencil = np.block([[system.a, system.b], [system.c, system.d]])
    e = np.zeros_like(pencil)
    e[:n, :n] = np.eye(n)
    values = scipy.linalg.eigvals(pencil, e)
    return values[np.isfinite(values)]


def analysis_grid(loop: DiscreteSystem, n: int = N_FREQUENCIES) -> np.ndarray:
    """:func:`frequency_grid`, refined around every lightly damped pole and zero of the
    loop and pole of its closed loop: a resonance and an antiresonance can put two
    crossings closer together than any fixed grid resolves, and a lightly damped
    closed-loop pole makes ``|1 + L|`` dip sharply."""
    nyquist = math.pi / loop.period
    extra = [frequency_grid(loop.period, n)]
    closed = loop.a - loop.b @ loop.c / (1.0 + loop.d[0, 0])
    for root in np.concatenate((np.linalg.eigvals(loop.a), zeros(loop),
                                np.linalg.eigvals(closed))):
        radius, angle = abs(root), abs(np.angle(root))
        if radius < 0.5 or not (0.0 < angle < math.pi):
            continue
        centre = angle / loop.period
        width = max(abs(1.0 - radius), 1e-7) / loop.period
        offsets = width * np.geomspace(1e-3, 200.0, 120)
        extra.append(np.clip(np.concatenate((centre - offsets, centre + offsets, [centre])),
                             1e-3, nyquist))
    return np.unique(np.concatenate(extra))


def _crossings(f, omega: np.ndarray, values: np.ndarray) -> list[float]:
    import scipy.optimize  # here, not at import: issue 24, item 1
    found = []
    for i in np.nonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0)[0]:
        found.append(scipy.optimize.brentq(f, omega[i], omega[i + 1], xtol=1e-12, rtol=1e-13))
    return found


def _sweep(loop: DiscreteSystem):
    """The loop's response on its analysis grid, and the gain and phase crossovers."""
    if loop.b.shape[1] != 1 or loop.c.shape[0] != 1:
        raise ControlError("loop", f"{loop.c.shape[0]} x {loop.b.shape[1]}", "must be SISO")
    omega = analysis_grid(loop)

    def response(w):
        return loop.frequency_response(np.atleast_1d(w))[:, 0, 0]

    values = response(omega)
    gains = _crossings(lambda w: abs(response(w)[0]) - 1.0, omega, np.abs(values) - 1.0)
    phases = [w for w in _crossings(lambda w: response(w)[0].imag, omega, values.imag)
              if response(w)[0].real < 0.0]
    if values[-1].real < 0.0:
        phases.append(omega[-1])
    return omega, values, response, np.array(gains), np.array(phases)


def crossover_frequencies(loop: DiscreteSystem) -> tuple[np.ndarray, np.ndarray]:
    """``(gain crossovers, phase crossovers)`` [rad/s] of a SISO return ratio: where
    ``|L| = 1``, and where ``L`` is on the negative real axis (the Nyquist frequency
    included when ``L`` is negative there)."""
    return _sweep(loop)[3:]


@checked(ControlError)
def margins(loop: DiscreteSystem, free_positions: int = 0) -> LoopMargins:
    """Margins of a SISO return ratio ``L`` (closed as ``u = u_in - L u``).
    ``free_positions``: eigenvalues at z = 1 that the loop leaves alone by design (a
    velocity loop does not hold the position), left out of the spectral radius."""
    import scipy.optimize  # here, not at import: issue 24, item 1
    omega, values, response, gains, candidates = _sweep(loop)
    # the phase margin at a crossover: how far L is from -1 along the unit circle,
    # lead or lag (a flexible plant's resonance crosses |L| = 1 far from -1 too)
    phases = [abs(((math.degrees(np.angle(response(w)[0])) + 360.0) % 360.0) - 180.0)
              for w in gains]
    if phases:
        worst = int(np.argmin(phases))
        crossover, pm, pm_w = float(np.max(gains)), phases[worst], gains[worst]
    else:  # |L| never reaches 1: no crossover, and no phase to lose
        crossover, pm, pm_w = math.nan, math.inf, math.nan
    increase, reduction = (math.inf, math.nan), (-math.inf, math.nan)
    for w in candidates:
        magnitude = abs(response(w)[0])
        margin_db = -20.0 * math.log10(magnitude)
        if magnitude < 1.0 and margin_db < increase[0]:
            increase = (margin_db, w)
        elif magnitude >= 1.0 and margin_db > reduction[0]:
            reduction = (margin_db, w)
    # modulus margin: the least distance to -1, refined around the grid's minimum
    distance = np.abs(1.0 + values)
    i = int(np.argmin(distance))
    low, high = omega[max(i - 1, 0)], omega[min(i + 1, omega.size - 1)]
    refined = scipy.optimize.minimize_scalar(lambda w: abs(1.0 + response(w)[0]),
                                             bounds=(low, high), method="bounded",
                                             options={"xatol": 1e-10})
    modulus = min(float(distance[i]), float(refined.fun))
    eigenvalues = np.linalg.eigvals(loop.a - loop.b @ loop.c / (1.0 + loop.d[0, 0]))
    for _ in range(free_positions):
        eigenvalues = np.delete(eigenvalues, np.argmin(np.abs(eigenvalues - 1.0)))
    radius = float(np.max(np.abs(eigenvalues)))
    to_hz = 1.0 / (2.0 * math.pi)
    return LoopMargins(
        crossover_hz=crossover * to_hz, phase_margin_deg=pm, phase_margin_hz=pm_w * to_hz,
        gain_margin_db=increase[0], gain_margin_hz=increase[1] * to_hz,
        gain_reduction_margin_db=reduction[0], modulus_margin=modulus,
        spectral_radius=radius)


def each_loop(chain: Chain, controller: AccelerationFeedback | CascadeController,
              period: float, actuator: Actuator = Actuator(), viscous: float = 0.0):
    """``(name, margins)`` of every loop of :func:`loop_figures`, in its order, each
    computed when it is reached (a caller that stops at the first failing loop computes
    none after it)."""
    yield "force", margins(loop_at_force(chain, controller, period, actuator, viscous))
    if isinstance(controller, AccelerationFeedback):
        yield "pd", margins(pd_loop(chain, controller, period, actuator, viscous))
    if isinstance(controller, CascadeController):
        yield "velocity", margins(velocity_loop(chain, controller, period, actuator, viscous),
                                  free_positions=1)
        yield "position", margins(position_loop(chain, controller, period, actuator, viscous))


@checked(ControlError)
def loop_figures(chain: Chain, controller: AccelerationFeedback | CascadeController,
                 period: float, actuator: Actuator = Actuator(),
                 viscous: float = 0.0) -> dict[str, LoopMargins]:
    """Every loop of a controller on this plant and drive: ``force`` for all, ``pd``
    for acceleration feedback, ``velocity`` and ``position`` for the cascade."""
    return dict(each_loop(chain, controller, period, actuator, viscous))
