"""The sampled-data loop, written once and run two ways.

This module defines the step functions of one sample (measure, control, advance the
plant) and the loops over samples and over trials. Imported normally, every function is
compiled by numba (cached on disk; the batch loop runs in parallel). ``reference_module``
loads this very file a second time with the decorators replaced by the identity, so the
same code runs in the Python interpreter: the teaching and test reference (a test holds
the two equal to 1e-9).

Timing of one sample k (t_k = k Ts): measure the encoder and the accelerometers at t_k,
compute the force from them, hold it over [t_k, t_k+1), advance the plant.

The plant of one axis is linear between events, with the state
``z = (x_1..x_N, v_1..v_N, [F], [f_2..f_N])`` (F: the actuator force when the current
loop lags; f_i: the accelerometer filter outputs when they are band-limited) and the
inputs ``w = (u, friction, c_1..c_N-1)`` (u: the force command; friction: the sliding
friction force on mass 1; c_i: the cubic forces of hardening springs). Both the force
command and the friction are constant between events, so ``z <- Phi z + Gamma w`` is
exact there. Two regimes exist: slipping (viscous friction inside A, sliding friction as
the input) and stuck (mass 1 clamped while the rest of the plant moves). An event is a
motor velocity reversal while slipping, or the net force on the stuck motor exceeding
the break-away force. The piece is halved, recursively, down to ``Ts / 2^levels``
wherever a trial step shows an event, and the regime is switched at the end of the
finest piece that holds the event: events are located to ``Ts / 2^levels`` and the
motion between them is exact.

Cubic spring forces are not constant: with hardening springs the sample is cut into
``n_sub`` sub-steps and the cubic forces are held over each at the average of their
values at its start and at a predicted end (Heun's rule, second order).

With a parameter map, the chain's parameters are interpolated at each sample at the
mid-sample workspace position (the axis's own position predicted from its state), and
Phi, Gamma are recomputed from the matrix exponential (Pade 13, scaling and squaring).
"""

from __future__ import annotations

import collections
import math

import numba
import numpy as np

from cmmsd.model import exponential

CONTROLLER_ACCELERATION_FEEDBACK = 0
CONTROLLER_CASCADE = 1
CONTROLLER_OPEN_LOOP = 2

REGIME_SLIP = 0
REGIME_STUCK = 1

STATUS_OK = 0
COLUMN_SUMS_FROM = 16  # states from which the sums run down columns (measured: N >= 8)
STATUS_DIVERGED = 1
STATUS_OUTSIDE_MAP = 2

# the supervision status bits (cmmsd.control.supervision, the exported code's status)
SUPERVISION_START_REFUSED = 1
SUPERVISION_NONFINITE_INPUT = 2
SUPERVISION_FAULT_LATCHED = 4
SUPERVISION_SATURATED = 8

# Streaming metrics, one row per trial
METRIC_RISE_TIME = 0
METRIC_CYCLE_TIME = 1
METRIC_MOTOR_OVERSHOOT = 2
METRIC_LOAD_OVERSHOOT = 3
METRIC_RMS_TRACKING_ERROR = 4
METRIC_MAX_FORCE = 5
METRIC_FINAL_MOTOR_ERROR = 6
METRIC_FINAL_LOAD_ERROR = 7
METRIC_SUPERVISION = 8
N_METRICS = 9

# The kernel's inputs, grouped by what they describe: an effect added to the simulator
# changes one record (and the code that fills it), not every call site. Named tuples
# compile to plain structs in numba, and run_trial unpacks them once, before its loop.
Controller = collections.namedtuple("Controller", "kind params open_loop_force feedforward "
                                                  "start_tolerance hold_samples")
Plant = collections.namedtuple("Plant", "phi gamma masses stiffnesses dampings hardening "
                                        "viscous coulomb static levels n_sub")
Drive = collections.namedtuple("Drive", "lag force_limit delay")
Sensing = collections.namedtuple("Sensing", "encoder_resolution accelerometer_bias "
                                            "filter_rate accelerometer_noise force_noise "
                                            "encoder_dropout")
Workspace = collections.namedtuple("Workspace", "nodes offsets values own_dimension schedule")
Settling = collections.namedtuple("Settling", "target start rise_tolerance cycle_tolerance "
                                              "divergence_limit")
Signals = collections.namedtuple("Signals", "store positions velocities accelerations "
                                            "encoder accelerometers force motor_force "
                                            "force_measured stuck reference")

# The reference loader sets these before executing this file; normal import compiles.
# error_model="numpy": a division by zero gives inf/nan (caught as divergence) instead of
# a branch per division. Hot step functions are inlined into the loop at numba's IR level:
# a numba call with array arguments costs atomic reference counting per array.
jit = globals().get("_JIT_OVERRIDE") or numba.njit(cache=True, error_model="numpy")
hot = globals().get("_JIT_OVERRIDE") or numba.njit(cache=True, error_model="numpy",
                                                   inline="always")
parallel_jit = globals().get("_PARALLEL_JIT_OVERRIDE") or numba.njit(
    cache=True, parallel=True, error_model="numpy")
prange = numba.prange  # plain range when called outside numba



# exp(matrix) by Pade 13 with scaling and squaring (cmmsd.model.exponential), compiled
# into the kernel here, or run by the interpreter in the reference module
expm = jit(exponential.expm.py_func)

@jit
def build_continuous(masses, stiffnesses, dampings, viscous, lag, filter_rate,
                     a_out, g_out):
    """Continuous (A, G) of both regimes for the current parameters.

    lag: current-loop time constant [s] (0: none); filter_rate: accelerometer
    low-pass corner [rad/s] (inf: none)."""
    n = masses.shape[0]
    has_lag = lag > 0.0
    i_force = 2 * n
    i_filter = 2 * n + (1 if has_lag else 0)
    a_out[:, :, :] = 0.0
    g_out[:, :, :] = 0.0
    a = a_out[REGIME_SLIP]
    g = g_out[REGIME_SLIP]
    for i in range(n):
        a[i, n + i] = 1.0
    for s in range(n - 1):
        k, c = stiffnesses[s], dampings[s]
        for mass, other in ((s, s + 1), (s + 1, s)):
            a[n + mass, mass] -= k / masses[mass]
            a[n + mass, other] += k / masses[mass]
            a[n + mass, n + mass] -= c / masses[mass]
            a[n + mass, n + other] += c / masses[mass]
        g[n + s, 2 + s] = -1.0 / masses[s]  # cubic force of spring s pulls s forward
        g[n + s + 1, 2 + s] = 1.0 / masses[s + 1]
    a[n, n] -= viscous / masses[0]
    if has_lag:
        a[n, i_force] += 1.0 / masses[0]
        a[i_force, i_force] = -1.0 / lag
        g[i_force, 0] = 1.0 / lag
    else:
        g[n, 0] = 1.0 / masses[0]
    g[n, 1] = 1.0 / masses[0]
    if math.isfinite(filter_rate):
        for j in range(n - 1):
            row = i_filter + j
            for col in range(a.shape[1]):
                a[row, col] = filter_rate * a[n + 1 + j, col]
            a[row, row] -= filter_rate
            for col in range(g.shape[1]):
                g[row, col] = filter_rate * g[n + 1 + j, col]
    # element by element: an array assigned to a slice is checked for shape, and
    # compiling that check's message costs seconds on a fresh install (measured)
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            a_out[REGIME_STUCK, i, j] = a[i, j]
        for j in range(g.shape[1]):
            g_out[REGIME_STUCK, i, j] = g[i, j]
    a_out[REGIME_STUCK, 0, :] = 0.0  # x_1 frozen
    a_out[REGIME_STUCK, n, :] = 0.0  # v_1 stays 0
    g_out[REGIME_STUCK, 0, :] = 0.0
    g_out[REGIME_STUCK, n, :] = 0.0

@jit
def discretise(a_cont, g_cont, regime, level, period, phi, gamma):
    """Phi, Gamma of one regime for the piece period / 2^level."""
    nz = a_cont.shape[1]
    nw = g_cont.shape[2]
    h = period / 2.0**level
    augmented = np.zeros((nz + nw, nz + nw))
    for i in range(nz):  # element by element (see build_continuous)
        for j in range(nz):
            augmented[i, j] = a_cont[regime, i, j] * h
        for j in range(nw):
            augmented[i, nz + j] = g_cont[regime, i, j] * h
    exponential = expm(augmented)
    for i in range(nz):
        for j in range(nz):
            phi[regime, level, i, j] = exponential[i, j]
        for j in range(nw):
            gamma[regime, level, i, j] = exponential[i, nz + j]

@jit
def linear_step(z, regime, level, w, phi, gamma, out):
    # out = Phi z + Gamma w (the per-sample loop writes the same sum out in place)
    nz = z.shape[0]
    for i in range(nz):
        acc = 0.0
        for j in range(w.shape[0]):
            acc += gamma[regime, level, i, j] * w[j]
        for j in range(nz):
            acc += phi[regime, level, i, j] * z[j]
        out[i] = acc


@jit
def cubic_forces(z, hardening, w):
    for s in range(hardening.shape[0]):
        stretch = z[s] - z[s + 1]
        w[2 + s] = hardening[s] * stretch * stretch * stretch


@hot
def net_force(drive, x1, x2, v1, v2, stiffness, damping, cubic):
    """Force of the drive and of the first spring and damper on mass 1, friction
    excluded (scalars only: the per-sample loop calls it without reference counting)."""
    return drive - (stiffness * (x1 - x2) + damping * (v1 - v2) + cubic)


@jit
def net_motor_force(z, w, stiffnesses, dampings, n, has_lag):
    drive = z[2 * n] if has_lag else w[0]
    if n == 1:
        return drive
    return net_force(drive, z[0], z[1], z[n], z[n + 1], stiffnesses[0], dampings[0], w[2])


@jit
def advance_piece(z, direction, w, phi, gamma, valid, a_cont, g_cont, period,
                  stiffnesses, dampings, n, has_lag, coulomb, static, levels,
                  base_level, trial, stack):
    """Advance ``z`` in place over one piece of length period / 2^base_level that holds
    a friction event; ``direction`` is the sliding direction of mass 1 (+1, -1) or 0
    while it is stuck. Returns the new direction. The piece is halved wherever a trial
    step shows an event, down to period / 2^levels."""
    if direction == 0:
        f = net_motor_force(z, w, stiffnesses, dampings, n, has_lag)
        if abs(f) > static:
            direction = 1 if f > 0.0 else -1
    top = 1
    stack[0] = base_level
    while top > 0:
        top -= 1
        level = stack[top]
        regime = REGIME_STUCK if direction == 0 else REGIME_SLIP
        if not valid[regime, level]:
            discretise(a_cont, g_cont, regime, level, period, phi, gamma)
            valid[regime, level] = True
        w[1] = -direction * coulomb
        linear_step(z, regime, level, w, phi, gamma, trial)
        if direction == 0:
            event = abs(net_motor_force(trial, w, stiffnesses, dampings, n, has_lag)) > static
        else:
            event = direction * trial[n] < 0.0
        if event and level < levels:
            stack[top] = level + 1
            stack[top + 1] = level + 1
            top += 2
            continue
        for i in range(z.shape[0]):
            z[i] = trial[i]
        if event:
            f = net_motor_force(z, w, stiffnesses, dampings, n, has_lag)
            if direction != 0 and abs(f) <= static:
                z[n] = 0.0  # the motor stops within this piece and sticks
                direction = 0
            else:
                direction = 1 if f > 0.0 else -1
    return direction


@hot
def track_band(k, deviation, tolerance, last_out, deviation_out, deviation_after):
    """Streaming settling: the last sample outside the band, its deviation, and the
    deviation of the sample after it (for interpolating the crossing). Scalars only."""
    if deviation > tolerance:
        return k, deviation, deviation_after
    if k == last_out + 1:
        return last_out, deviation_out, deviation
    return last_out, deviation_out, deviation_after


@jit
def _acceleration_rows(a_cont, g_cont, n, acc_t, acc_w_t):
    """The rows of masses 2..N's accelerations in the slipping regime, transposed."""
    for i in range(n - 1):
        for j in range(acc_t.shape[0]):
            acc_t[j, i] = a_cont[REGIME_SLIP, n + 1 + i, j]
        for j in range(acc_w_t.shape[0]):
            acc_w_t[j, i] = g_cont[REGIME_SLIP, n + 1 + i, j]


@hot
def reference_at(segments, segment, t):
    """The reference at time t [s]: ``(segment, position, velocity, acceleration)`` of
    the piecewise-constant jerk profile, rows (start, p0, v0, a0, jerk), searched on from
    ``segment`` (times never decrease); before the first row it rests at the start.
    (The code generator of cmmsd.export writes these expressions, in this order.)"""
    while segment + 1 < segments.shape[0] and t >= segments[segment + 1, 0]:
        segment += 1
    tau = t - segments[segment, 0]
    if tau < 0.0:
        return segment, segments[0, 1], 0.0, 0.0
    jerk = segments[segment, 4]
    a0 = segments[segment, 3]
    v0 = segments[segment, 2]
    position = segments[segment, 1] + v0 * tau + a0 * tau * tau / 2.0 \
        + jerk * tau * tau * tau / 6.0
    return segment, position, v0 + a0 * tau + jerk * tau * tau / 2.0, a0 + jerk * tau


@hot
def quantise(x, resolution):
    if resolution > 0.0:
        return resolution * math.floor(x / resolution + 0.5)
    return x


@jit
def interpolate(nodes, offsets, values, point, out):
    """Multilinear interpolation of ``values`` (n_nodes, n_params), C order over the
    grid axes whose nodes are ``nodes[offsets[d]:offsets[d+1]]``. Returns the index
    of the first coordinate outside its range, or -1."""
    dims = offsets.shape[0] - 1
    cell = np.empty(dims, dtype=np.int64)
    weight = np.empty(dims)
    strides = np.empty(dims, dtype=np.int64)
    stride = 1
    for d in range(dims - 1, -1, -1):
        strides[d] = stride
        stride *= offsets[d + 1] - offsets[d]
    for d in range(dims):
        start, stop = offsets[d], offsets[d + 1]
        size = stop - start
        if size == 1:
            cell[d] = 0
            weight[d] = 0.0
            continue
        q = point[d]
        low, high = nodes[start], nodes[stop - 1]
        if q < low or q > high:
            return d
        i = 0
        while i < size - 2 and q > nodes[start + i + 1]:
            i += 1
        cell[d] = i
        weight[d] = (q - nodes[start + i]) / (nodes[start + i + 1] - nodes[start + i])
    out[:] = 0.0
    for corner in range(2**dims):
        factor = 1.0
        index = 0
        for d in range(dims):
            upper = (corner >> d) & 1
            if offsets[d + 1] - offsets[d] == 1:
                if upper:
                    factor = 0.0
                    break
                index += cell[d] * strides[d]
                continue
            factor *= weight[d] if upper else 1.0 - weight[d]
            index += (cell[d] + upper) * strides[d]
        if factor != 0.0:
            for p in range(out.shape[0]):
                out[p] += factor * values[index, p]
    return -1

@hot
def settle(last_out, deviation_out, deviation_after, tolerance, period, n_samples):
    if last_out < 0:
        return 0.0
    if last_out == n_samples - 1:
        return math.inf
    if deviation_out != deviation_after:
        fraction = (deviation_out - tolerance) / (deviation_out - deviation_after)
    else:
        fraction = 1.0
    return (last_out + fraction) * period

@hot
def control_command(kind, params, a_ref, reference_velocity, velocity, x_ref, enc, period,
                    filter_alpha, filtered_velocity, integral, open_loop_force, k):
    """The command of sample k before the accelerometers' term of eq. (2) (which the
    caller adds, from its own readings) and before the feed-forward and the drive's
    limit: ``(command, filtered_velocity, integral)``, the cascade's filter and integral
    advanced. Shared by run_trial and the modal kernel (inlined: no call, no cost)."""
    if kind == CONTROLLER_ACCELERATION_FEEDBACK:
        # eq. (2): params = [k1, k2, m1, ..., mN]
        command = params[2] * a_ref + params[0] * (reference_velocity - velocity) \
            + params[1] * (x_ref - enc)
    elif kind == CONTROLLER_CASCADE:
        # params = [kp, Kv, Kv/Ti, c_v, m_ff, T_f]: velocity feed-forward c_v,
        # filtered velocity, backward-Euler integral, inertia feed-forward m_ff a^d
        filtered_velocity += filter_alpha * (velocity - filtered_velocity)
        velocity_error = params[0] * (x_ref - enc) + params[3] * reference_velocity \
            - filtered_velocity
        integral += velocity_error * period
        command = params[1] * velocity_error + params[2] * integral + params[4] * a_ref
    else:
        command = open_loop_force[k]
    return command, filtered_velocity, integral


@hot
def supervise(candidate, limit, cascade, integral_before, integral_after, missed,
              hold_samples, last_command, supervision):
    """The supervision of one sample (:mod:`cmmsd.control.supervision`), after the
    control law computed ``candidate`` (the unclipped command, feed-forward included)
    and, for a cascade, the integral ``integral_after`` from ``integral_before``.

    Returns ``(command, integral, accepted, missed, last_command, supervision)``:
    ``accepted`` False means the sample's inputs are discarded (the caller keeps its
    previous encoder, reference and filter states). The exported code does the same
    operations in the same order."""
    if supervision & (SUPERVISION_START_REFUSED | SUPERVISION_FAULT_LATCHED):
        return 0.0, integral_before, False, missed, last_command, supervision
    if not math.isfinite(candidate):
        missed += 1
        supervision |= SUPERVISION_NONFINITE_INPUT
        if missed > hold_samples:
            return 0.0, integral_before, False, missed, last_command, \
                supervision | SUPERVISION_FAULT_LATCHED
        return last_command, integral_before, False, missed, last_command, supervision
    command = min(max(candidate, -limit), limit)
    integral = integral_after
    if command != candidate:
        supervision |= SUPERVISION_SATURATED
        # conditional integration: no integration into the limit
        if cascade and (integral_after - integral_before) * candidate > 0.0:
            integral = integral_before
    return command, integral, True, 0, command, supervision


@hot
def start_refused(encoder, start, tolerance):
    """The start check of sample 0: the encoder beyond ``tolerance`` of the move's
    start, or not finite."""
    return not abs(encoder - start) <= tolerance


@jit
def finish_metrics(metrics, period, n_samples, rise_tolerance, cycle_tolerance,
                   last_out_motor, dev_out_motor, dev_after_motor, last_out_load,
                   dev_out_load, dev_after_load, over_motor, over_load, squared_error,
                   max_force, stop_sample, motor_error, load_error, supervision):
    """A trial's metrics row from its streaming state (every kernel's last step)."""
    metrics[METRIC_RISE_TIME] = settle(last_out_motor, dev_out_motor, dev_after_motor,
                                       rise_tolerance, period, n_samples)
    metrics[METRIC_CYCLE_TIME] = settle(last_out_load, dev_out_load, dev_after_load,
                                        cycle_tolerance, period, n_samples)
    metrics[METRIC_MOTOR_OVERSHOOT] = over_motor
    metrics[METRIC_LOAD_OVERSHOOT] = over_load
    metrics[METRIC_RMS_TRACKING_ERROR] = math.sqrt(squared_error / max(stop_sample, 1))
    metrics[METRIC_MAX_FORCE] = max_force
    metrics[METRIC_FINAL_MOTOR_ERROR] = motor_error
    metrics[METRIC_FINAL_LOAD_ERROR] = load_error
    metrics[METRIC_SUPERVISION] = supervision


@jit
def run_trial(z0, direction0, n_samples, period, segments, controller, plant, drive, sensing,
              workspace, settling, signals, metrics):
    """Run one trial. Returns (status, sample): STATUS_OK, or the status and the
    sample at which the trial stopped. ``metrics`` is filled in every case.

    The records (:data:`Controller`, :data:`Plant`, :data:`Drive`, :data:`Sensing`,
    :data:`Workspace`, :data:`Settling`, :data:`Signals`) are unpacked here, once: the
    per-sample loop below works on their fields as locals."""
    kind, params = controller.kind, controller.params
    open_loop_force, feedforward = controller.open_loop_force, controller.feedforward
    start_tolerance, hold_samples = controller.start_tolerance, controller.hold_samples
    phi_in, gamma_in = plant.phi, plant.gamma
    masses_in, stiffnesses_in, dampings_in = plant.masses, plant.stiffnesses, plant.dampings
    hardening, viscous, coulomb, static = (plant.hardening, plant.viscous, plant.coulomb,
                                           plant.static)
    levels, n_sub = plant.levels, plant.n_sub
    lag, force_limit, delay = drive.lag, drive.force_limit, drive.delay
    encoder_resolution, accelerometer_bias, filter_rate = (
        sensing.encoder_resolution, sensing.accelerometer_bias, sensing.filter_rate)
    accelerometer_noise, force_noise = sensing.accelerometer_noise, sensing.force_noise
    encoder_dropout = sensing.encoder_dropout
    has_dropout = encoder_dropout.shape[0] > 0
    map_nodes, map_offsets, map_values = workspace.nodes, workspace.offsets, workspace.values
    own_dimension, schedule = workspace.own_dimension, workspace.schedule
    target, start, rise_tolerance, cycle_tolerance, divergence_limit = (
        settling.target, settling.start, settling.rise_tolerance, settling.cycle_tolerance,
        settling.divergence_limit)
    store = signals.store
    positions, velocities, accelerations = (signals.positions, signals.velocities,
                                            signals.accelerations)
    encoder, accelerometers, force = signals.encoder, signals.accelerometers, signals.force
    motor_force, force_measured = signals.motor_force, signals.force_measured
    stuck, reference = signals.stuck, signals.reference
    n = masses_in.shape[0]
    nz = z0.shape[0]
    has_lag = lag > 0.0
    has_filter = math.isfinite(filter_rate)
    i_filter = 2 * n + (1 if has_lag else 0)
    nonlinear = False
    for s in range(hardening.shape[0]):
        if hardening[s] != 0.0:
            nonlinear = True
    has_map = map_values.shape[0] > 0
    base_level = 0
    while (1 << base_level) < n_sub:
        base_level += 1

    masses = masses_in.copy()
    stiffnesses = stiffnesses_in.copy()
    dampings = dampings_in.copy()
    nw = 2 + max(n - 1, 0)
    a_cont = np.zeros((2, nz, nz))
    g_cont = np.zeros((2, nz, nw))
    build_continuous(masses, stiffnesses, dampings, viscous, lag, filter_rate,
                     a_cont, g_cont)
    if has_map:
        phi = np.empty((2, levels + 1, nz, nz))
        gamma = np.empty((2, levels + 1, nz, nw))
        valid = np.zeros((2, levels + 1), dtype=np.bool_)
        parameters = np.empty(map_values.shape[1])
        point = np.empty(map_offsets.shape[0] - 1)
    else:
        phi = phi_in
        gamma = gamma_in
        valid = np.ones((2, levels + 1), dtype=np.bool_)
        parameters = np.empty(0)
        point = np.empty(0)

    # transposed copies for the hot sums of a long chain: the base level's step of each
    # regime (made when the regime is first used) and the rows of the accelerations
    by_columns = nz >= COLUMN_SUMS_FROM
    phi_t = np.empty((2, nz, nz) if by_columns else (2, 0, 0))
    gamma_t = np.empty((2, nw, nz) if by_columns else (2, 0, 0))
    transposed = np.zeros(2, dtype=np.bool_)
    acc_t = np.empty((nz, max(n - 1, 0)))
    acc_w_t = np.empty((nw, max(n - 1, 0)))
    acc_sum = np.empty(max(n - 1, 0))
    _acceleration_rows(a_cont, g_cont, n, acc_t, acc_w_t)
    z = z0.copy()
    trial = np.empty(nz)
    predicted = np.empty(nz)
    stack = np.empty(2 * levels + 4, dtype=np.int64)
    meas_acc = np.empty(max(n - 1, 0))
    w = np.zeros(nw)
    w_start = np.zeros(nw)
    previous_encoder = quantise(z[0], encoder_resolution)
    # The velocity error compares like with like: the encoder's backward difference
    # estimates v(t_k - Ts/2), so the reference's own backward difference is used, not
    # v_ref(t_k) (half a sample out of step: 64 um against 6 um of AF tracking error on
    # the Section V jerk move). Before the first sample the reference rests at its start.
    previous_reference = segments[0, 1]
    integral = 0.0
    filtered_velocity = 0.0
    filter_alpha = 1.0
    if kind == CONTROLLER_CASCADE and params[5] > 0.0:
        filter_alpha = -math.expm1(-period / params[5])
    dry = coulomb > 0.0 or static > 0.0
    direction = direction0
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
        if has_map:
            for d in range(point.shape[0]):
                point[d] = schedule[k, d]
            point[own_dimension] = z[0] + z[n] * period / 2.0  # mid-sample position
            if interpolate(map_nodes, map_offsets, map_values, point, parameters) >= 0:
                status = STATUS_OUTSIDE_MAP
                stop_sample = k
                break
            for i in range(n):
                masses[i] = parameters[i]
            for s in range(n - 1):
                stiffnesses[s] = parameters[n + s]
                dampings[s] = parameters[2 * n - 1 + s]
            build_continuous(masses, stiffnesses, dampings, viscous, lag, filter_rate,
                             a_cont, g_cont)
            valid[:, :] = False
            transposed[:] = False
            _acceleration_rows(a_cont, g_cont, n, acc_t, acc_w_t)
        # The exact step is written out in this loop rather than called: numba
        # reference-counts every array passed to a helper, which cost 4x the whole step
        # (see BENCHMARKS.md). The reference and the control law are helpers inlined at
        # numba's IR level (``hot``), which costs nothing (measured), shared with the
        # lockstep and modal kernels.
        segment, x_ref, v_ref, a_ref = reference_at(segments, segment, t)
        # measure at t_k
        enc = quantise(z[0], encoder_resolution)
        if has_dropout and encoder_dropout[k]:
            enc = math.nan  # a lost encoder frame
        if nonlinear:
            cubic_forces(z, hardening, w)
        # the accelerations of masses 2..N; a long chain runs their sums down the columns
        # of the transposed rows (each one's terms in its row's order: the same bits),
        # the masses in vector lanes
        if by_columns:
            for i in range(n - 1):
                acc_sum[i] = 0.0
            for j in range(nz):
                zj = z[j]
                for i in range(n - 1):
                    acc_sum[i] += acc_t[j, i] * zj
            for j in range(2, nw):
                wj = w[j]
                for i in range(n - 1):
                    acc_sum[i] += acc_w_t[j, i] * wj
        for i in range(1, n):
            if by_columns:
                a_i = acc_sum[i - 1]
            else:
                a_i = 0.0
                for j in range(nz):
                    a_i += a_cont[REGIME_SLIP, n + i, j] * z[j]
                for j in range(2, nw):
                    a_i += g_cont[REGIME_SLIP, n + i, j] * w[j]
            if store:
                accelerations[k, i] = a_i
            sensed = z[i_filter + i - 1] if has_filter else a_i
            meas_acc[i - 1] = sensed + accelerometer_bias + accelerometer_noise[k, i - 1]
        # control from the measurements of t_k; velocity by backward difference (over
        # the samples since the last valid one: 1 + missed periods)
        if k == 0 and closed_loop and start_refused(enc, x_ref, start_tolerance):
            supervision |= SUPERVISION_START_REFUSED
        elapsed = period * (1.0 + missed)
        velocity = (enc - previous_encoder) / elapsed
        reference_velocity = (x_ref - previous_reference) / elapsed
        candidate, filtered_next, integral_next = control_command(
            kind, params, a_ref, reference_velocity, velocity, x_ref, enc, period,
            filter_alpha, filtered_velocity, integral, open_loop_force, k)
        if kind == CONTROLLER_ACCELERATION_FEEDBACK:
            for i in range(n - 1):  # eq. (2)'s accelerometers' term
                candidate += params[3 + i] * meas_acc[i]
        if feedforward.shape[0] > 0:
            candidate += feedforward[k]  # a learned feed-forward force (direct ILC)
        if closed_loop:
            command, integral, accepted, missed, last_command, supervision = supervise(
                candidate, force_limit, kind == CONTROLLER_CASCADE, integral, integral_next,
                missed, hold_samples, last_command, supervision)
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
        w[0] = applied
        drive = z[2 * n] if has_lag else applied
        # record row k: the state and measurements at t_k with the command they produced
        if store:
            for i in range(n):
                positions[k, i] = z[i]
                velocities[k, i] = z[n + i]
            for i in range(n - 1):
                accelerometers[k, i] = meas_acc[i]
            if direction == 0:
                f_net = drive if n == 1 else net_force(drive, z[0], z[1], z[n], z[n + 1],
                                                       stiffnesses[0], dampings[0], w[2])
                accelerations[k, 0] = 0.0 if abs(f_net) <= static else (
                    f_net - math.copysign(coulomb, f_net)) / masses[0]
            else:
                a_1 = -direction * coulomb * g_cont[REGIME_SLIP, n, 1]
                for j in range(nz):
                    a_1 += a_cont[REGIME_SLIP, n, j] * z[j]
                a_1 += g_cont[REGIME_SLIP, n, 0] * w[0]
                for j in range(2, nw):
                    a_1 += g_cont[REGIME_SLIP, n, j] * w[j]
                accelerations[k, 0] = a_1
            encoder[k] = enc
            force[k] = applied
            motor_force[k] = drive
            force_measured[k] = drive + force_noise[k]
            stuck[k] = direction == 0
            reference[k, 0] = x_ref
            reference[k, 1] = v_ref
            reference[k, 2] = a_ref
        # streaming metrics
        motor, load = z[0], z[n - 1]
        last_out_motor, dev_out_motor, dev_after_motor = track_band(
            k, abs(motor - target), rise_tolerance, last_out_motor, dev_out_motor,
            dev_after_motor)
        last_out_load, dev_out_load, dev_after_load = track_band(
            k, abs(load - target), cycle_tolerance, last_out_load, dev_out_load,
            dev_after_load)
        over_motor = max(over_motor, sign * (motor - target))
        over_load = max(over_load, sign * (load - target))
        squared_error += (x_ref - motor) ** 2
        max_force = max(max_force, abs(applied))
        # hold the command over [t_k, t_k+1) and advance
        for _ in range(n_sub):
            if dry and direction == 0:
                f_net = drive if n == 1 else net_force(drive, z[0], z[1], z[n], z[n + 1],
                                                       stiffnesses[0], dampings[0], w[2])
                if abs(f_net) > static:
                    direction = 1 if f_net > 0.0 else -1
            regime = REGIME_STUCK if direction == 0 else REGIME_SLIP
            if not valid[regime, base_level]:
                discretise(a_cont, g_cont, regime, base_level, period, phi, gamma)
                valid[regime, base_level] = True
            w[1] = -direction * coulomb
            if nonlinear:
                # Heun: hold the cubic forces at the mean of their start and predicted end
                # values over this sub-step
                cubic_forces(z, hardening, w)
                linear_step(z, regime, base_level, w, phi, gamma, predicted)
                for s in range(2, nw):
                    w_start[s] = w[s]
                cubic_forces(predicted, hardening, w)
                for s in range(2, nw):
                    w[s] = 0.5 * (w[s] + w_start[s])
            # the exact step of this regime: the sums of linear_step, each element's terms
            # in the same order (the same bits). A long chain runs them down the columns
            # of the transposed matrices, so that the rows go through the vector lanes
            # (N = 20: 2.7x faster); a short one as row sums (faster below 16 states)
            if by_columns:
                if not transposed[regime]:
                    for i in range(nz):
                        for j in range(nz):
                            phi_t[regime, j, i] = phi[regime, base_level, i, j]
                        for j in range(nw):
                            gamma_t[regime, j, i] = gamma[regime, base_level, i, j]
                    transposed[regime] = True
                for i in range(nz):
                    trial[i] = 0.0
                for j in range(nw):
                    wj = w[j]
                    for i in range(nz):
                        trial[i] += gamma_t[regime, j, i] * wj
                for j in range(nz):
                    zj = z[j]
                    for i in range(nz):
                        trial[i] += phi_t[regime, j, i] * zj
            else:
                for i in range(nz):
                    acc = 0.0
                    for j in range(nw):
                        acc += gamma[regime, base_level, i, j] * w[j]
                    for j in range(nz):
                        acc += phi[regime, base_level, i, j] * z[j]
                    trial[i] = acc
            event = False
            if dry:
                if direction == 0:
                    end_drive = trial[2 * n] if has_lag else applied
                    f_end = end_drive if n == 1 else net_force(
                        end_drive, trial[0], trial[1], trial[n], trial[n + 1],
                        stiffnesses[0], dampings[0], w[2])
                    event = abs(f_end) > static
                else:
                    event = direction * trial[n] < 0.0
            if event:  # a reversal or a break-away inside this piece: locate it
                direction = advance_piece(z, direction, w, phi, gamma, valid, a_cont, g_cont,
                                          period, stiffnesses, dampings, n, has_lag, coulomb,
                                          static, levels, base_level, trial, stack)
            else:
                for i in range(nz):
                    z[i] = trial[i]
            drive = z[2 * n] if has_lag else applied
        # diverged: a mass farther from the start than the move and the plant allow
        # (divergence_limit [m], derived from them by the caller), or any state beyond
        # 1e9 times that bound (velocities, forces), or not finite
        diverged = False
        for i in range(nz):
            if not math.isfinite(z[i]) or abs(z[i]) > 1e9 * divergence_limit:
                diverged = True
        for i in range(n):
            if abs(z[i] - start) > divergence_limit:
                diverged = True
        if diverged:
            status = STATUS_DIVERGED
            stop_sample = k
            break
    finish_metrics(metrics, period, n_samples, rise_tolerance, cycle_tolerance,
                   last_out_motor, dev_out_motor, dev_after_motor, last_out_load,
                   dev_out_load, dev_after_load, over_motor, over_load, squared_error,
                   max_force, stop_sample, z[0] - target, z[n - 1] - target, supervision)
    return status, stop_sample

@parallel_jit
def run_batch(z0, direction0, n_samples, period, segments, segment_index, plants, plant_index,
              kind, params, accelerometer_noise, force_noise, drive, sensing, settling,
              target, start, supervision, metrics, status, stop_sample):
    """Metrics of many trials in parallel; no signal is kept. Per-trial arrays have
    a leading trial axis; ``plants`` is a :data:`Plant` whose fields have a leading axis
    of the distinct plants (each trial's through ``plant_index``; ``levels`` is shared),
    references are shared through ``segment_index``; ``settling``'s target and start are
    replaced by each trial's; ``supervision`` is ``[start_tolerance, hold_samples]``
    for every trial."""
    n_trials = z0.shape[0]
    n = plants.masses.shape[1]
    workspace = Workspace(np.empty(0), np.zeros(2, dtype=np.int64), np.empty((0, 1)), 0,
                          np.empty((0, 1)))
    signals = Signals(False, np.empty((0, n)), np.empty((0, n)), np.empty((0, n)),
                      np.empty(0), np.empty((0, max(n - 1, 0))), np.empty(0), np.empty(0),
                      np.empty(0), np.empty(0, dtype=np.bool_), np.empty((0, 3)))
    for t in prange(n_trials):
        own = Settling(target[t], start[t], settling.rise_tolerance,
                       settling.cycle_tolerance, settling.divergence_limit)
        trial_sensing = Sensing(sensing.encoder_resolution, sensing.accelerometer_bias,
                                sensing.filter_rate, accelerometer_noise[t], force_noise[t],
                                sensing.encoder_dropout)
        p = plant_index[t]
        plant = Plant(plants.phi[p], plants.gamma[p], plants.masses[p], plants.stiffnesses[p],
                      plants.dampings[p], plants.hardening[p], plants.viscous[p],
                      plants.coulomb[p], plants.static[p], plants.levels, plants.n_sub[p])
        outcome = run_trial(
            z0[t], direction0[t], n_samples, period, segments[segment_index[t]],
            Controller(kind[t], params[t], np.empty(0), np.empty(0), supervision[0],
                       int(supervision[1])), plant,
            drive, trial_sensing, workspace, own, signals, metrics[t])
        status[t] = outcome[0]
        stop_sample[t] = outcome[1]


def reference_module():
    """This file executed again with the decorators replaced by the identity: the same
    step functions, run by the interpreter."""
    global _REFERENCE
    if _REFERENCE is None:
        import importlib.util
        import sys

        spec = importlib.util.spec_from_file_location(__name__ + "_reference", __file__)
        module = importlib.util.module_from_spec(spec)
        module.__dict__["_JIT_OVERRIDE"] = _identity
        module.__dict__["_PARALLEL_JIT_OVERRIDE"] = _identity
        sys.modules[spec.name] = module
        spec.loader.exec_module(module)
        _REFERENCE = module
    return _REFERENCE


def _identity(function):
    return function


_REFERENCE = None
