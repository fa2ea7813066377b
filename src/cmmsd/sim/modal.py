"""The exact step of a long linear chain in modal coordinates: linear cost in N.

The dense step ``z <- Phi z + Gamma w`` of :mod:`cmmsd.sim.kernels` costs O(nz^2) per
sample. Between friction events ``Phi`` is constant, so in the coordinates ``q = W^-1 z``
of its invariant subspaces it is block diagonal: ``q <- D q + W^-1 Gamma w`` with 1x1
blocks (real modes), 2x2 blocks (a vibration mode's complex pair, or the rigid body's
position and velocity, which form a Jordan block when there is no viscous friction):
D is tridiagonal. Eigenvalues are kept together in one block when they are close and
their eigenvectors nearly parallel; a cluster of more than two that does not split is
refused. A metrics-only trial then needs from ``q`` just a few physical quantities per
sample (the motor's and the second mass's position and velocity, the drive's force, the
load's position, the accelerometers' weighted sum in the AF law): O(nz) each.

The motor's friction regimes are handled exactly: each regime (slipping, stuck) has its
own decomposition, and a sample whose step shows an event (a reversal, a break-away)
runs the halving search of :func:`cmmsd.sim.kernels.advance_piece` in modes: every piece
length of a regime shares the regime's modes (exp(A h) has A's invariant subspaces for
every h), so each piece is a tridiagonal step of its level, O(N); only a change of
regime changes the basis, O(N^2). While the motor is stuck its position and velocity
are held exactly, as in the dense search.

The modal step is not the same floating-point sums as the dense one (and its sums are
reassociated, to run in vector lanes). Measured (tests/reference/test_modal.py):

- in a loop that does not amplify rounding (an exact encoder, no saturation, no chatter)
  it equals the dense step to 2e-12 of the states' scale over 10^5 samples (1e-11 for
  the second mass's velocity); against a long-double truth its error is at most 2e-12,
  up to 100x the dense step's own in some chains (it rounds in a basis of cond 1e2-1e3);
- where the loop amplifies rounding (a quantised encoder leaves it open inside a count;
  stick-slip chatter, PI hunting and saturation decide on rounding) the two differ by a
  few times what the dense step differs from itself when the same physics is run from
  another origin: 1e-11 of the scale, up to 4e-5 when a PI hunts; far below a count.

The decomposition is refused (and the dense step used) when its residual exceeds
MAX_RESIDUAL or its basis is ill-conditioned. The dense step remains the reference and
is what :func:`cmmsd.sim.simulate` runs.
"""

from __future__ import annotations

import collections
import math

import numba
import numpy as np

from . import kernels
from .kernels import (CONTROLLER_ACCELERATION_FEEDBACK, CONTROLLER_CASCADE,
                      CONTROLLER_OPEN_LOOP, REGIME_SLIP, SUPERVISION_START_REFUSED,
                      REGIME_STUCK, STATUS_DIVERGED, STATUS_OK)

# The sums over the modes may be reassociated, so that they run in vector lanes (the
# modal step is not the dense step's sums anyway); no flag that assumes finite values:
# divergence is still detected by non-finite states
FASTMATH = {"reassoc", "contract"}
# states from which a metrics-only trial steps in modes: there the modal step beats both
# the one-trial dense step and the lockstep batch (dense, trials in vector lanes). Measured
# per trial-sample with stiction, best of 15 on one thread: N = 6 80 against 75 ns
# (lockstep, modal), N = 8 126 against 85, N = 12 172 against 92, N = 20 444 against 111
MODAL_FROM = 16
# trial-samples of one plant in a batch from which its decomposition is repaid (measured:
# 4 ms at N = 8 against 0.15 us saved a sample, 11 ms at N = 20 against 0.55 us: 2-3e4)
MODAL_MIN_TRIAL_SAMPLES = 40_000
CLUSTER_DISTANCE = 1e-3  # eigenvalues of Phi closer than this share one block when
PARALLEL_LIMIT = 0.9  # ... the cosine between their eigenvectors exceeds this
# |W D W^-1 - Phi| / |Phi| (max norms) allowed, for every piece length (measured: up to
# 3e-15 for a sample, 1.1e-14 for the finest pieces of N = 20, where Phi is near I)
MAX_RESIDUAL = 4e-14
MAX_CONDITION = 1e6  # cond(W) of the balanced decomposition allowed

# rows of ModalForm.outputs: the physical quantities a metrics-only sample needs
OUT_MOTOR_POSITION = 0
OUT_SECOND_POSITION = 1
OUT_MOTOR_VELOCITY = 2
OUT_SECOND_VELOCITY = 3
OUT_DRIVE_FORCE = 4
OUT_LOAD_POSITION = 5
N_OUTPUTS = 6
# a full trace (what simulate() records when it steps in modes): after the outputs, per
# t_k, the drive's command as applied, the drive's force, the encoder's reading, the
# motor's direction (0: stuck), the reference's position, velocity and acceleration,
# the regime of the modes, then the modes themselves (q in that regime's basis)
TRACE_APPLIED = N_OUTPUTS
TRACE_DRIVE_FORCE = N_OUTPUTS + 1
TRACE_ENCODER = N_OUTPUTS + 2
TRACE_DIRECTION = N_OUTPUTS + 3
TRACE_REFERENCE = N_OUTPUTS + 4  # three columns: x, v, a
TRACE_REGIME = N_OUTPUTS + 7
TRACE_MODES = N_OUTPUTS + 8
# run_trial_modal's per-sample rows (level 0, per regime): the step's two input columns
# and three diagonals, the N_OUTPUTS output rows, the readings' row, the divergence bound
ROW_APPLIED, ROW_FRICTION, ROW_LOWER, ROW_DIAGONAL, ROW_UPPER, ROW_OUTPUTS = range(6)
ROW_WEIGHTED = ROW_OUTPUTS + N_OUTPUTS
ROW_BOUND = ROW_WEIGHTED + 1
N_ROWS = ROW_BOUND + 1

# Per regime (leading axis: REGIME_SLIP, REGIME_STUCK), over the core of the state
# (nz = 2N, +1 with a lagging drive), and per piece length where it matters (axis L:
# level l is the period / 2^l). lower, diagonal, upper (2, L, nz): the three diagonals of
# the block-diagonal D (blocks of one or two); inputs (2, L, nz, 2): W^-1 Gamma's force
# and friction columns; to_state: W; to_modal: W^-1 (2, nz, nz); change[r]: W_r^-1
# W_other (a regime switch); outputs (2, N_OUTPUTS, nz): rows of the physical quantities
# in modes; sensed (2, N-1, nz): the unfiltered accelerometers' readings (before bias and
# noise) in modes; filter_rows (2, L, N-1, nz), filter_inputs (2, L, N-1, 2),
# filter_pole (2, L): how the filtered readings advance over a piece (zero-sized without
# filters); divergence_bound (2, nz): per mode, max(max over the position rows of |W|,
# max over all rows of |W| / 1e9), for a cheap sufficient divergence test.
ModalForm = collections.namedtuple(
    "ModalForm", "lower diagonal upper inputs to_state to_modal change outputs sensed "
                 "filter_rows filter_inputs filter_pole divergence_bound")


class ModalRefusal(ValueError):
    """The decomposition would not reproduce the dense step to the stated accuracy."""


def _clusters(eigenvalues: np.ndarray, vectors: np.ndarray) -> list[list[int]]:
    """Indices of eigenvalues grouped with their conjugates and with the eigenvalues that
    are close to them and whose eigenvectors are nearly parallel (a defective or nearly
    defective cluster, such as the rigid body's position and velocity)."""
    m = eigenvalues.shape[0]
    parent = list(range(m))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    distance = np.abs(eigenvalues[:, None] - eigenvalues[None, :])
    unit = vectors / np.linalg.norm(vectors, axis=0)
    parallel = np.abs(unit.conj().T @ unit)
    for i in range(m):
        for j in range(i + 1, m):
            conjugates = abs(eigenvalues[i] - np.conj(eigenvalues[j])) \
                <= 1e-12 * abs(eigenvalues[i]) and eigenvalues[i].imag != 0.0
            if conjugates or (distance[i, j] <= CLUSTER_DISTANCE
                              and parallel[i, j] > PARALLEL_LIMIT):
                parent[root(i)] = root(j)
    groups: dict[int, list[int]] = {}
    for i in range(m):
        groups.setdefault(root(i), []).append(i)
    return sorted(groups.values(), key=lambda g: -float(np.max(np.abs(eigenvalues[g]))))


def block_diagonal(phi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(W, lower, diagonal, upper)`` with ``phi = W D W^-1``, D block diagonal with
    blocks of one or two, held as its three diagonals (``lower[i] = D[i, i-1]``,
    ``upper[i] = D[i, i+1]``). Raises :class:`ModalRefusal`."""
    w, blocks = _modal_basis(phi)
    return (w,) + _tridiagonal(phi, w, np.linalg.inv(w), blocks)


def _modal_basis(phi: np.ndarray) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """W, whose columns span phi's invariant subspaces, and each column's block (first,
    last column). Raises :class:`ModalRefusal`."""
    import scipy.linalg  # here, not at import: issue 24, item 1

    # balancing first: the states mix metres, m/s, N and m/s^2, and the eigenvectors of
    # the unbalanced matrix are needlessly ill-conditioned (cond 2e4 with filters)
    balanced, (scale, _) = scipy.linalg.matrix_balance(phi, permute=False, separate=True)
    eigenvalues, vectors = scipy.linalg.eig(balanced)
    columns = []
    blocks = []
    unit = vectors / np.linalg.norm(vectors, axis=0)
    for group in _clusters(eigenvalues, vectors):
        values = eigenvalues[group]
        simple_real = len(group) == 1 and values[0].imag == 0.0
        # a conjugate pair whose eigenvectors are well apart (a nearly real pair with
        # nearly parallel ones, e.g. a defective rigid body split by rounding, takes the
        # Schur path)
        simple_pair = (len(group) == 2 and values[0].imag != 0.0
                       and abs(values[0] - np.conj(values[1])) <= 1e-12 * abs(values[0])
                       and abs(np.vdot(unit[:, group[0]], unit[:, group[1]]))
                       <= PARALLEL_LIMIT)
        if simple_real:
            basis = vectors[:, group[0]].real[:, None]
        elif simple_pair:
            # the pair's real invariant plane, orthonormalised: Re v and Im v themselves
            # can be far from orthogonal, and every such pair costs digits
            v = vectors[:, group[0]]
            basis, _ = np.linalg.qr(np.stack([v.real, v.imag], axis=1))
        else:
            # an orthonormal basis of the cluster's invariant subspace, from the real
            # Schur form ordered to put the cluster's eigenvalues first
            def selected(re, im):
                nearest = np.argmin(np.abs(eigenvalues - complex(re, im)))
                return nearest in group

            _, schur_vectors, count = scipy.linalg.schur(balanced, output="real",
                                                         sort=selected)
            if count != len(group):
                raise ModalRefusal(f"the Schur reordering kept {count} of a cluster of "
                                   f"{len(group)} eigenvalues")
            basis = schur_vectors[:, :count]
        first = len(columns)
        columns.extend(basis.T)
        blocks.extend([(first, first + basis.shape[1])] * basis.shape[1])
    w_balanced = np.array(columns).T
    condition = np.linalg.cond(w_balanced)
    if not condition <= MAX_CONDITION:
        raise ModalRefusal(f"the modal basis is ill-conditioned (cond {condition:.3g} > "
                           f"{MAX_CONDITION:g})")
    return scale[:, None] * w_balanced, blocks


def _tridiagonal(phi, w, w_inverse, blocks) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The three diagonals of ``W^-1 phi W`` in the blocks of the basis (any phi that
    shares the basis's invariant subspaces: every piece length of one regime does).
    Raises :class:`ModalRefusal` when what is left out is more than rounding."""
    nz = phi.shape[0]
    full = w_inverse @ phi @ w
    dynamics = np.zeros((nz, nz))
    for i, (a, b) in enumerate(blocks):
        block = full[a:b, a:b]
        if b - a > 2:
            # a cluster of equal, non-defective eigenvalues: its block is that eigenvalue
            # times the identity, up to rounding, and its diagonal is kept
            off = np.abs(block - np.diag(np.diag(block)))
            if np.max(off) > 64 * np.finfo(float).eps * np.max(np.abs(block)):
                raise ModalRefusal(f"a cluster of {b - a} eigenvalues does not split into "
                                   f"blocks of at most two")
            dynamics[i, i] = full[i, i]
        else:
            dynamics[i, a:b] = full[i, a:b]
    residual = np.max(np.abs(w @ dynamics @ w_inverse - phi)) / np.max(np.abs(phi))
    if not residual <= MAX_RESIDUAL:
        raise ModalRefusal(f"the block-diagonal form misses Phi by {residual:.3g} "
                           f"(> {MAX_RESIDUAL:g})")
    # blocks of one or two: D is tridiagonal
    lower = np.concatenate([[0.0], np.diag(dynamics, -1)])
    upper = np.concatenate([np.diag(dynamics, 1), [0.0]])
    return lower, np.diag(dynamics).copy(), upper


def modal_form(phi: np.ndarray, gamma: np.ndarray, a_slip: np.ndarray, n: int,
               has_lag: bool, has_filter: bool) -> ModalForm:
    """The modal form of both regimes of a linear chain from its exact-step tables of
    every piece length, ``phi (2, L, nz, nz)``, ``gamma (2, L, nz, nw)`` (level l: the
    period / 2^l), and its continuous slipping ``a_slip``. The pieces of one regime share
    its modes (exp(A h) has A's invariant subspaces for every h), so one basis per regime
    serves every level: the friction events' halving search runs in modes too.

    Only the core of the state (the masses and the drive's force) is decomposed. The
    accelerometers' filters do not act back on it and share one pole, so the AF law,
    which reads them only through their weighted sum, needs that one sum: it is
    advanced as a scalar (its rows are ``filter_rows``, ``filter_inputs`` and
    ``filter_pole``). Decomposing the filters with the core would mix their equal poles
    into the modes and lose three digits (cond 3e6, measured).
    Raises :class:`ModalRefusal` when a regime cannot be decomposed accurately."""
    nz = phi.shape[-1]
    n_levels = phi.shape[1]
    core = 2 * n + (1 if has_lag else 0)
    n_filters = (n - 1) if has_filter else 0
    lower = np.empty((2, n_levels, core))
    diagonal = np.empty((2, n_levels, core))
    upper = np.empty((2, n_levels, core))
    inputs = np.empty((2, n_levels, core, 2))
    to_state = np.empty((2, core, core))
    to_modal = np.empty((2, core, core))
    outputs = np.zeros((2, N_OUTPUTS, core))
    sensed = np.zeros((2, max(n - 1, 0), core))
    filter_rows = np.zeros((2, n_levels, n_filters, core))
    filter_inputs = np.zeros((2, n_levels, n_filters, 2))
    filter_pole = np.zeros((2, n_levels))
    divergence_bound = np.empty((2, core))
    physical = np.zeros((N_OUTPUTS, core))
    physical[OUT_MOTOR_POSITION, 0] = 1.0
    physical[OUT_MOTOR_VELOCITY, n] = 1.0
    if n > 1:
        physical[OUT_SECOND_POSITION, 1] = 1.0
        physical[OUT_SECOND_VELOCITY, n + 1] = 1.0
    if has_lag:
        physical[OUT_DRIVE_FORCE, 2 * n] = 1.0
    physical[OUT_LOAD_POSITION, n - 1] = 1.0
    for regime in (REGIME_SLIP, REGIME_STUCK):
        if nz > core and np.any(phi[regime, :, :core, core:] != 0.0):
            raise ModalRefusal("the accelerometer filters act back on the chain")
        w, blocks = _modal_basis(phi[regime, 0, :core, :core])
        w_inverse = np.linalg.inv(w)
        to_state[regime], to_modal[regime] = w, w_inverse
        for level in range(n_levels):
            lower[regime, level], diagonal[regime, level], upper[regime, level] = \
                _tridiagonal(phi[regime, level, :core, :core], w, w_inverse, blocks)
            inputs[regime, level] = w_inverse @ gamma[regime, level][:core, :2]
            if has_filter:
                filter_rows[regime, level] = phi[regime, level, core:, :core] @ w
                filter_inputs[regime, level] = gamma[regime, level][core:, :2]
                poles = np.diag(phi[regime, level, core:, core:])
                off = phi[regime, level, core:, core:] - np.diag(poles)
                if np.any(off != 0.0) or np.ptp(poles) > 4 * np.finfo(float).eps * poles[0]:
                    raise ModalRefusal("the accelerometer filters do not share one pole")
                filter_pole[regime, level] = poles[0]
        outputs[regime] = physical @ w
        if not has_filter:
            sensed[regime] = a_slip[n + 1:2 * n, :core] @ w
        divergence_bound[regime] = np.maximum(np.max(np.abs(w[:n]), axis=0),
                                              np.max(np.abs(w), axis=0) / 1e9)
    change = np.stack([to_modal[REGIME_SLIP] @ to_state[REGIME_STUCK],
                       to_modal[REGIME_STUCK] @ to_state[REGIME_SLIP]])
    return ModalForm(lower, diagonal, upper, inputs, to_state, to_modal, change, outputs,
                     sensed, filter_rows, filter_inputs, filter_pole, divergence_bound)


@numba.njit(cache=True, error_model="numpy")
def _observe(form, regime, q, weighted, y):
    """The outputs ``y`` of the modes ``q[1:-1]`` (q is padded with a zero at each end)
    and ``(weighted row . q, divergence bound)``: the slow path, after an event and at
    the start."""
    core = q.shape[0] - 2
    readings = bound = 0.0
    for r in range(N_OUTPUTS):
        y[r] = 0.0
    for j in range(core):
        v = q[j + 1]
        for r in range(N_OUTPUTS):
            y[r] += form.outputs[regime, r, j] * v
        readings += weighted[regime, j] * v
        bound += form.divergence_bound[regime, j] * abs(v)
    return readings, bound


@numba.njit(cache=True, error_model="numpy", inline="always")
def _mode_step(inputs, lower, diagonal, upper, regime, level, j, q, applied, friction):
    """Mode j at the end of a piece of level ``level`` (q padded: q[j + 1] is mode j)."""
    return inputs[regime, level, j, 0] * applied + inputs[regime, level, j, 1] * friction \
        + lower[regime, level, j] * q[j] + diagonal[regime, level, j] * q[j + 1] \
        + upper[regime, level, j] * q[j + 2]


@numba.njit(cache=True, error_model="numpy")
def _change_basis(change, to, q, scratch):
    """q <- change[to] q (the same state in the other regime's modes). Callers pass
    ``to`` as np.int64: a literal regime constant would compile one copy per value."""
    core = q.shape[0] - 2
    for i in range(core):
        acc = 0.0
        for j in range(core):
            acc += change[to, i, j] * q[j + 1]
        scratch[i + 1] = acc
    for i in range(core):
        q[i + 1] = scratch[i + 1]


@numba.njit(cache=True, error_model="numpy")
def _advance_piece_modal(form, q, trial, y, direction, applied, coulomb, static, levels, n,
                         has_lag, has_filter, k_first, c_first, stack, weighted_levels,
                         weighted_inputs, filtered_sum):
    """:func:`cmmsd.sim.kernels.advance_piece` in modes: advance ``q`` over one sample
    that holds a friction event, halving a piece wherever its trial step shows one, down
    to period / 2^levels, each piece a tridiagonal step of its level (O(N), not the dense
    O(N^2)); the basis changes (O(N^2)) only when the regime does. ``y`` holds the
    outputs at the start and receives them at the end. While the motor is stuck its
    position is the one it stuck at and its velocity 0, exactly, as in the dense search.
    Returns (direction, the motor's stuck position, the filters' weighted sum)."""
    core = q.shape[0] - 2
    motor_at_rest = y[OUT_MOTOR_POSITION]
    if direction == 0:
        drive = y[OUT_DRIVE_FORCE] if has_lag else applied
        f = drive if n == 1 else kernels.net_force(
            drive, y[OUT_MOTOR_POSITION], y[OUT_SECOND_POSITION], 0.0,
            y[OUT_SECOND_VELOCITY], k_first, c_first, 0.0)
        if abs(f) > static:
            direction = 1 if f > 0.0 else -1
            _change_basis(form.change, np.int64(REGIME_SLIP), q, trial)
    top = 1
    stack[0] = 0
    while top > 0:
        top -= 1
        level = stack[top]
        regime = REGIME_STUCK if direction == 0 else REGIME_SLIP
        friction = -direction * coulomb
        x1 = x2 = v1 = v2 = force_end = x_load = 0.0
        for j in range(core):
            v = _mode_step(form.inputs, form.lower, form.diagonal, form.upper, regime, level,
                           j, q, applied, friction)
            trial[j + 1] = v
            x1 += form.outputs[regime, OUT_MOTOR_POSITION, j] * v
            x2 += form.outputs[regime, OUT_SECOND_POSITION, j] * v
            v1 += form.outputs[regime, OUT_MOTOR_VELOCITY, j] * v
            v2 += form.outputs[regime, OUT_SECOND_VELOCITY, j] * v
            force_end += form.outputs[regime, OUT_DRIVE_FORCE, j] * v
            x_load += form.outputs[regime, OUT_LOAD_POSITION, j] * v
        if direction == 0:
            x1, v1 = motor_at_rest, 0.0
        drive = force_end if has_lag else applied
        if direction == 0:
            event = abs(drive if n == 1 else kernels.net_force(
                drive, x1, x2, v1, v2, k_first, c_first, 0.0)) > static
        else:
            event = direction * v1 < 0.0
        if event and level < levels:
            stack[top] = level + 1
            stack[top + 1] = level + 1
            top += 2
            continue
        if has_filter:  # the filters over this piece, from its start
            advanced = form.filter_pole[regime, level] * filtered_sum \
                + weighted_inputs[regime, level, 0] * applied \
                + weighted_inputs[regime, level, 1] * friction
            for j in range(core):
                advanced += weighted_levels[regime, level, j] * q[j + 1]
            filtered_sum = advanced
        for j in range(core):
            q[j + 1] = trial[j + 1]
        y[OUT_MOTOR_POSITION], y[OUT_SECOND_POSITION] = x1, x2
        y[OUT_MOTOR_VELOCITY], y[OUT_SECOND_VELOCITY] = v1, v2
        y[OUT_DRIVE_FORCE], y[OUT_LOAD_POSITION] = force_end, x_load
        if event:
            f = drive if n == 1 else kernels.net_force(drive, x1, x2, v1, v2, k_first,
                                                       c_first, 0.0)
            if direction != 0 and abs(f) <= static:
                # the motor stops within this piece and sticks: its velocity set to 0
                # (q - v1 W^-1 e_v1 in the stuck modes), its position held from here
                _change_basis(form.change, np.int64(REGIME_STUCK), q, trial)
                for j in range(core):
                    q[j + 1] -= v1 * form.to_modal[REGIME_STUCK, j, n]
                y[OUT_MOTOR_VELOCITY] = 0.0
                motor_at_rest = x1
                direction = 0
            else:
                if direction == 0:
                    _change_basis(form.change, np.int64(REGIME_SLIP), q, trial)
                direction = 1 if f > 0.0 else -1
    return direction, motor_at_rest, filtered_sum


@numba.njit(cache=True, error_model="numpy")
def _to_modes(form, regime, z, origin, n, q):
    """q[1:-1] = W^-1 (z - origin on the positions), over the core of z."""
    core = q.shape[0] - 2
    for i in range(core):
        acc = 0.0
        for j in range(core):
            acc += form.to_modal[regime, i, j] * (z[j] - origin if j < n else z[j])
        q[i + 1] = acc


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def run_trial_modal(z0, direction0, n_samples, period, segments, controller, plant, drive,
                    sensing, settling, form, trace, metrics):
    """:func:`cmmsd.sim.kernels.run_trial` for a linear chain without a parameter map,
    one sub-step per sample and no stored signal, stepped in the modes of ``form`` (a
    :data:`ModalForm`). Returns (status, sample) and fills ``metrics``; ``trace``
    ``(n_samples, N_OUTPUTS)``, when it has rows, receives the outputs at each t_k,
    positions relative to the target (for the tests); with ``TRACE_MODES + core``
    columns, the full trace (see ``TRACE_APPLIED``) from which :func:`cmmsd.sim.simulate`
    rebuilds every signal."""
    kind, params = controller.kind, controller.params
    open_loop_force, feedforward = controller.open_loop_force, controller.feedforward
    start_tolerance, hold_samples = controller.start_tolerance, controller.hold_samples
    stiffnesses, dampings = plant.stiffnesses, plant.dampings
    coulomb, static = plant.coulomb, plant.static
    lag, force_limit, delay = drive.lag, drive.force_limit, drive.delay
    encoder_resolution, accelerometer_bias = sensing.encoder_resolution, \
        sensing.accelerometer_bias
    accelerometer_noise = sensing.accelerometer_noise
    # noise-free trials pass no rows: the zeros they would add are not read
    noise_free = accelerometer_noise.shape[0] == 0
    target, start = settling.target, settling.start
    rise_tolerance, cycle_tolerance = settling.rise_tolerance, settling.cycle_tolerance
    divergence_limit = settling.divergence_limit
    n = plant.masses.shape[0]
    nz = z0.shape[0]
    has_lag = lag > 0.0
    core = 2 * n + (1 if has_lag else 0)
    has_filter = nz > core
    k_first = stiffnesses[0] if n > 1 else 0.0
    c_first = dampings[0] if n > 1 else 0.0
    dry = coulomb > 0.0 or static > 0.0
    af = kind == CONTROLLER_ACCELERATION_FEEDBACK
    tracing = trace.shape[0] > 0
    full_trace = tracing and trace.shape[1] > N_OUTPUTS
    lower, diagonal, upper, inputs = form.lower, form.diagonal, form.upper, form.inputs
    outputs, divergence_bound = form.outputs, form.divergence_bound
    to_state, change, filter_pole = form.to_state, form.change, form.filter_pole

    levels = form.lower.shape[1] - 1  # the friction events' finest piece: Ts / 2^levels
    stack = np.empty(2 * levels + 4, dtype=np.int64)
    # the modes, padded with a zero at each end for the tridiagonal step
    q = np.zeros(core + 2)
    trial = np.zeros(core + 2)
    y = np.empty(N_OUTPUTS)
    # The AF law reads the accelerometers only through sum_i m_i reading_i: one row of
    # the modes per regime (unfiltered: of the state at t_k; filtered: the row that
    # advances the filters' weighted sum, a scalar state, see modal_form)
    weights = np.zeros(max(n - 1, 0))
    if af:
        for i in range(n - 1):
            weights[i] = params[3 + i]
    n_levels = form.lower.shape[1]
    weighted_levels = np.zeros((2, n_levels, core))
    weighted_inputs = np.zeros((2, n_levels, 2))
    weighted = np.zeros((2, core))
    for r in range(2):
        for i in range(n - 1):
            if has_filter:
                for level in range(n_levels):
                    for j in range(core):
                        weighted_levels[r, level, j] += weights[i] \
                            * form.filter_rows[r, level, i, j]
                    weighted_inputs[r, level, 0] += weights[i] \
                        * form.filter_inputs[r, level, i, 0]
                    weighted_inputs[r, level, 1] += weights[i] \
                        * form.filter_inputs[r, level, i, 1]
            else:
                for j in range(core):
                    weighted[r, j] += weights[i] * form.sensed[r, i, j]
        if has_filter:
            for j in range(core):
                weighted[r, j] = weighted_levels[r, 0, j]

    # The per-sample pass reads its coefficients as contiguous rows, one block per regime
    # (the step's inputs and diagonals at the sample's level, the outputs read, the
    # readings' row and the divergence bound): indexed in place from the 4-D form the
    # pass did not vectorise (measured at N = 20: 103 against 41 ns for the loop alone)
    rows = np.empty((2, N_ROWS, core))
    for r in range(2):
        for j in range(core):
            rows[r, ROW_APPLIED, j] = inputs[r, 0, j, 0]
            rows[r, ROW_FRICTION, j] = inputs[r, 0, j, 1]
            rows[r, ROW_LOWER, j] = lower[r, 0, j]
            rows[r, ROW_DIAGONAL, j] = diagonal[r, 0, j]
            rows[r, ROW_UPPER, j] = upper[r, 0, j]
            for o in range(N_OUTPUTS):
                rows[r, ROW_OUTPUTS + o, j] = outputs[r, o, j]
            rows[r, ROW_WEIGHTED, j] = weighted[r, j]
            rows[r, ROW_BOUND, j] = divergence_bound[r, j]

    # The modes hold the state relative to the target, every position shifted by it:
    # the chain moves freely, so the shift is exact, and a state at rest on the target
    # is near zero, where the modes' rounding is smallest (measured: with a quantised
    # encoder, 10^4 samples of N = 2 track the dense step to 7e-13 shifted, 1.4e-11 not)
    origin = target
    direction = direction0
    regime = REGIME_STUCK if direction == 0 else REGIME_SLIP
    _to_modes(form, regime, z0, origin, n, q)
    readings, bound = _observe(form, regime, q, weighted, y)
    if has_filter:
        readings = 0.0
        for i in range(n - 1):
            readings += weights[i] * z0[core + i]
    filtered_sum = readings
    # sum_j divergence_bound_j |q_j| <= divergence_margin implies every position within
    # divergence_limit of the start and every state within 1e9 divergence_limit
    divergence_margin = divergence_limit - abs(origin - start) - abs(origin) / 1e9

    previous_encoder = kernels.quantise(z0[0], encoder_resolution)
    previous_reference = segments[0, 1]
    integral = 0.0
    filtered_velocity = 0.0
    filter_alpha = 1.0
    if kind == CONTROLLER_CASCADE and params[5] > 0.0:
        filter_alpha = -math.expm1(-period / params[5])
    pending = 0.0
    segment = 0
    supervision = 0
    missed = 0
    last_command = 0.0
    closed_loop = kind != CONTROLLER_OPEN_LOOP
    sign = 1.0 if target >= start else -1.0
    last_out_motor, last_out_load = -1, -1
    dev_out_motor = dev_after_motor = dev_out_load = dev_after_load = 0.0
    over_motor = over_load = 0.0
    squared_error = 0.0
    max_force = 0.0
    status = STATUS_OK
    stop_sample = n_samples
    for k in range(n_samples):
        t = k * period
        if tracing:
            for r in range(N_OUTPUTS):
                trace[k, r] = y[r]
        segment, x_ref, v_ref, a_ref = kernels.reference_at(segments, segment, t)
        enc = kernels.quantise(origin + y[OUT_MOTOR_POSITION], encoder_resolution)
        if full_trace:
            trace[k, TRACE_ENCODER] = enc
            trace[k, TRACE_DIRECTION] = direction
            trace[k, TRACE_REFERENCE] = x_ref
            trace[k, TRACE_REFERENCE + 1] = v_ref
            trace[k, TRACE_REFERENCE + 2] = a_ref
            trace[k, TRACE_REGIME] = regime
            for j in range(core):
                trace[k, TRACE_MODES + j] = q[j + 1]
        # run_trial's supervision (cmmsd.control.supervision), the same operations
        if k == 0 and closed_loop and kernels.start_refused(enc, x_ref, start_tolerance):
            supervision |= SUPERVISION_START_REFUSED
        elapsed = period * (1.0 + missed)
        velocity = (enc - previous_encoder) / elapsed
        reference_velocity = (x_ref - previous_reference) / elapsed
        candidate, filtered_next, integral_next = kernels.control_command(
            kind, params, a_ref, reference_velocity, velocity, x_ref, enc, period,
            filter_alpha, filtered_velocity, integral, open_loop_force, k)
        if af:
            # eq. (2)'s sum_i m_i (reading_i + bias + noise_i), taken as the readings'
            # weighted sum, then the bias's and the noise's
            candidate += readings
            for i in range(n - 1):
                candidate += weights[i] * (accelerometer_bias + (
                    0.0 if noise_free else accelerometer_noise[k, i]))
        if feedforward.shape[0] > 0:
            candidate += feedforward[k]
        if closed_loop:
            command, integral, accepted, missed, last_command, supervision = \
                kernels.supervise(candidate, force_limit, kind == CONTROLLER_CASCADE,
                                  integral, integral_next, missed, hold_samples, last_command,
                                  supervision)
            if accepted:
                previous_encoder = enc
                previous_reference = x_ref
                filtered_velocity = filtered_next
        else:
            command = min(max(candidate, -force_limit), force_limit)
        if delay:
            applied = pending
            pending = command
        else:
            applied = command
        drive_force = y[OUT_DRIVE_FORCE] if has_lag else applied
        if full_trace:
            trace[k, TRACE_APPLIED] = applied
            trace[k, TRACE_DRIVE_FORCE] = drive_force
        motor, load = origin + y[OUT_MOTOR_POSITION], origin + y[OUT_LOAD_POSITION]
        last_out_motor, dev_out_motor, dev_after_motor = kernels.track_band(
            k, abs(motor - target), rise_tolerance, last_out_motor, dev_out_motor,
            dev_after_motor)
        last_out_load, dev_out_load, dev_after_load = kernels.track_band(
            k, abs(load - target), cycle_tolerance, last_out_load, dev_out_load,
            dev_after_load)
        over_motor = max(over_motor, sign * (motor - target))
        over_load = max(over_load, sign * (load - target))
        squared_error += (x_ref - motor) ** 2
        max_force = max(max_force, abs(applied))
        # hold the command over [t_k, t_k+1) and advance
        if dry and direction == 0:
            f_net = drive_force if n == 1 else kernels.net_force(
                drive_force, y[OUT_MOTOR_POSITION], y[OUT_SECOND_POSITION],
                y[OUT_MOTOR_VELOCITY], y[OUT_SECOND_VELOCITY], k_first, c_first, 0.0)
            if abs(f_net) > static:
                direction = 1 if f_net > 0.0 else -1
                # the motor breaks away at t_k: the same state in the slipping modes
                _change_basis(change, np.int64(REGIME_SLIP), q, trial)
                regime = REGIME_SLIP
        friction = -direction * coulomb
        # the step and everything read from its end state, in one pass over the modes
        # (D tridiagonal: each mode from itself and its block's partner). The second
        # mass, its velocity and the drive's force are read only while the motor is
        # stuck (the break-away test) or traced; slipping, the pass skips them
        next_sum = filter_pole[regime, 0] * filtered_sum \
            + weighted_inputs[regime, 0, 0] * applied + weighted_inputs[regime, 0, 1] * friction
        x1 = v1 = x_load = x2 = v2 = force_end = 0.0
        end_bound = 0.0
        block = rows[regime]
        by_applied, by_friction = block[ROW_APPLIED], block[ROW_FRICTION]
        by_lower, by_diagonal, by_upper = block[ROW_LOWER], block[ROW_DIAGONAL], \
            block[ROW_UPPER]
        to_x1, to_v1 = block[ROW_OUTPUTS + OUT_MOTOR_POSITION], \
            block[ROW_OUTPUTS + OUT_MOTOR_VELOCITY]
        to_x2, to_v2 = block[ROW_OUTPUTS + OUT_SECOND_POSITION], \
            block[ROW_OUTPUTS + OUT_SECOND_VELOCITY]
        to_force, to_load = block[ROW_OUTPUTS + OUT_DRIVE_FORCE], \
            block[ROW_OUTPUTS + OUT_LOAD_POSITION]
        to_sum, to_bound = block[ROW_WEIGHTED], block[ROW_BOUND]
        if has_filter:  # the filters advance from the sample's start
            for j in range(core):
                next_sum += to_sum[j] * q[j + 1]
        if direction == 0:
            # stuck: the motor stays where it stuck, at rest, exactly (the dense step's
            # rows for it are the identity), so only the rest is read from the modes
            x1 = y[OUT_MOTOR_POSITION]
            for j in range(core):
                v = by_applied[j] * applied + by_friction[j] * friction \
                    + by_lower[j] * q[j] + by_diagonal[j] * q[j + 1] + by_upper[j] * q[j + 2]
                trial[j + 1] = v
                x_load += to_load[j] * v
                end_bound += to_bound[j] * abs(v)
                x2 += to_x2[j] * v
                v2 += to_v2[j] * v
                force_end += to_force[j] * v
            if not has_filter:
                for j in range(core):
                    next_sum += to_sum[j] * trial[j + 1]
        else:
            for j in range(core):
                v = by_applied[j] * applied + by_friction[j] * friction \
                    + by_lower[j] * q[j] + by_diagonal[j] * q[j + 1] + by_upper[j] * q[j + 2]
                trial[j + 1] = v
                x1 += to_x1[j] * v
                v1 += to_v1[j] * v
                x_load += to_load[j] * v
                end_bound += to_bound[j] * abs(v)
            if not has_filter:
                for j in range(core):
                    next_sum += to_sum[j] * trial[j + 1]
            if tracing:  # the tests' trace has every output at every sample
                for j in range(core):
                    x2 += to_x2[j] * trial[j + 1]
                    v2 += to_v2[j] * trial[j + 1]
                    force_end += to_force[j] * trial[j + 1]
        event = False
        if dry:
            if direction == 0:
                end_drive = force_end if has_lag else applied
                f_end = end_drive if n == 1 else kernels.net_force(
                    end_drive, x1, x2, v1, v2, k_first, c_first, 0.0)
                event = abs(f_end) > static
            else:
                event = direction * v1 < 0.0
        if event:
            # the halving search, in modes; then the outputs, the readings' row and the
            # divergence bound of where it ended
            direction, motor_at_rest, filtered_end = _advance_piece_modal(
                form, q, trial, y, direction, applied, coulomb, static, levels, n, has_lag,
                has_filter, k_first, c_first, stack, weighted_levels, weighted_inputs,
                filtered_sum)
            regime = REGIME_STUCK if direction == 0 else REGIME_SLIP
            next_sum, bound = _observe(form, regime, q, weighted, y)
            if direction == 0:
                y[OUT_MOTOR_POSITION], y[OUT_MOTOR_VELOCITY] = motor_at_rest, 0.0
            if has_filter:
                next_sum = filtered_end
        else:
            q, trial = trial, q
            y[OUT_MOTOR_POSITION] = x1
            y[OUT_SECOND_POSITION] = x2
            y[OUT_MOTOR_VELOCITY] = v1
            y[OUT_SECOND_VELOCITY] = v2
            y[OUT_DRIVE_FORCE] = force_end
            y[OUT_LOAD_POSITION] = x_load
            bound = end_bound
        # the AF law's next readings: the filters' weighted sum, or the readings' row of
        # the new state
        readings = next_sum
        filtered_sum = next_sum
        # diverged (as run_trial, over the chain and the drive): a sufficient bound on
        # |x_i - start| and |z_i| from the modes first, the physical state only when
        # the bound does not clear it
        if not bound <= divergence_margin:
            diverged = False
            for i in range(core):
                acc = 0.0
                for j in range(core):
                    acc += to_state[regime, i, j] * q[j + 1]
                if i < n:
                    acc += origin
                if not math.isfinite(acc) or abs(acc) > 1e9 * divergence_limit:
                    diverged = True
                if i < n and abs(acc - start) > divergence_limit:
                    diverged = True
            if diverged:
                status = STATUS_DIVERGED
                stop_sample = k
                break
    kernels.finish_metrics(metrics, period, n_samples, rise_tolerance, cycle_tolerance,
                           last_out_motor, dev_out_motor, dev_after_motor, last_out_load,
                           dev_out_load, dev_after_load, over_motor, over_load,
                           squared_error, max_force, stop_sample,
                           origin + y[OUT_MOTOR_POSITION] - target,
                           origin + y[OUT_LOAD_POSITION] - target, supervision)
    return status, stop_sample


@numba.njit(cache=True, parallel=True, error_model="numpy")
def run_batch_modal(z0, direction0, n_samples, period, segments, segment_index, plants,
                    plant_index, forms, kind, params, accelerometer_noise, drive, sensing,
                    settling, target, start, supervision, metrics, status, stop_sample):
    """:func:`cmmsd.sim.kernels.run_batch` with every trial stepped in the modes of its
    plant: ``forms`` is a :data:`ModalForm` whose fields have a leading axis of the
    distinct plants, as ``plants``'."""
    n_trials = z0.shape[0]
    no_trace = np.empty((0, N_OUTPUTS))
    for t in numba.prange(n_trials):
        own = kernels.Settling(target[t], start[t], settling.rise_tolerance,
                               settling.cycle_tolerance, settling.divergence_limit)
        trial_sensing = kernels.Sensing(sensing.encoder_resolution,
                                        sensing.accelerometer_bias, sensing.filter_rate,
                                        accelerometer_noise[t], np.empty(0),
                                        sensing.encoder_dropout)
        p = plant_index[t]
        plant = kernels.Plant(plants.phi[p], plants.gamma[p], plants.masses[p],
                              plants.stiffnesses[p], plants.dampings[p], plants.hardening[p],
                              plants.viscous[p], plants.coulomb[p], plants.static[p],
                              plants.levels, plants.n_sub[p])
        form = ModalForm(forms.lower[p], forms.diagonal[p], forms.upper[p], forms.inputs[p],
                         forms.to_state[p], forms.to_modal[p], forms.change[p],
                         forms.outputs[p], forms.sensed[p], forms.filter_rows[p],
                         forms.filter_inputs[p], forms.filter_pole[p],
                         forms.divergence_bound[p])
        outcome = run_trial_modal(
            z0[t], direction0[t], n_samples, period, segments[segment_index[t]],
            kernels.Controller(kind[t], params[t], np.empty(0), np.empty(0), supervision[0],
                               int(supervision[1])), plant,
            drive, trial_sensing, own, form, no_trace, metrics[t])
        status[t] = outcome[0]
        stop_sample[t] = outcome[1]


def stack_forms(forms: list[ModalForm]) -> ModalForm:
    """The forms of several plants as one :data:`ModalForm` with a leading plant axis."""
    return ModalForm(*(np.ascontiguousarray(np.stack(fields)) for fields in zip(*forms)))
