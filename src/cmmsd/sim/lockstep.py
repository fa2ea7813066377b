"""Many trials of one plant, one reference and one controller kind, in lockstep.

:func:`cmmsd.sim.kernels.run_batch` runs each trial's whole loop before the next. Here
every phase of a sample (the reference, the measurements, the control law, the streaming
metrics, the exact step) is one loop over the trials, on arrays laid out trials-last
(``z[i, t]``), so the compiler runs the trials side by side in the CPU's vector lanes.
The reference is evaluated once per sample for all of them.

Each trial does exactly the operations of :func:`cmmsd.sim.kernels.run_trial`, in the
same order: the metrics are bit for bit those of the one-trial-at-a-time kernel (tested).
A friction event (a velocity reversal, a break-away) needs the halving search of
:func:`cmmsd.sim.kernels.advance_piece`: the few trials that have one in a sample are
peeled off to that scalar path and put back. Linear chains only (hardening springs take
sub-steps; their trials run in ``run_batch``), no parameter map, no stored signals.

:func:`run_lockstep_fused` does the same for the paper's shape (two masses, no current
loop lag, no accelerometer filter) in one pass per sample over blocks of 64 trials, and
gives the same bits (tested); ``simulate_batch`` takes it wherever the shape fits.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from . import kernels
from .kernels import (CONTROLLER_ACCELERATION_FEEDBACK, CONTROLLER_CASCADE, REGIME_SLIP,
                      SUPERVISION_START_REFUSED, REGIME_STUCK, STATUS_DIVERGED, STATUS_OK)


@numba.njit(cache=True, error_model="numpy", nogil=True, inline="always")
def stream_metrics(k, offset, motors, loads, applied, x_ref, target, sign, rise_tolerance,
                   cycle_tolerance, last_out_motor, dev_out_motor, dev_after_motor,
                   last_out_load, dev_out_load, dev_after_load, over_motor, over_load,
                   squared_error, max_force):
    """The streaming metrics of sample ``k`` for every trial, in one pass over them:
    :func:`kernels.track_band` for both bands written as selects (the same values,
    without a branch per trial), the overshoots, the squared tracking error and the
    largest force. The positions are ``offset + motors[t]`` and ``offset + loads[t]``
    (the modal kernel's are relative to the target; 0.0 + x changes no metric)."""
    for t in range(motors.shape[0]):
        motor, load = offset + motors[t], offset + loads[t]
        deviation = abs(motor - target)
        outside = deviation > rise_tolerance
        after = (not outside) & (k == last_out_motor[t] + 1)
        last_out_motor[t] = k if outside else last_out_motor[t]
        dev_out_motor[t] = deviation if outside else dev_out_motor[t]
        dev_after_motor[t] = deviation if after else dev_after_motor[t]
        deviation = abs(load - target)
        outside = deviation > cycle_tolerance
        after = (not outside) & (k == last_out_load[t] + 1)
        last_out_load[t] = k if outside else last_out_load[t]
        dev_out_load[t] = deviation if outside else dev_out_load[t]
        dev_after_load[t] = deviation if after else dev_after_load[t]
        excess_motor, excess_load = sign * (motor - target), sign * (load - target)
        over_motor[t] = excess_motor if excess_motor > over_motor[t] else over_motor[t]
        over_load[t] = excess_load if excess_load > over_load[t] else over_load[t]
        squared_error[t] += (x_ref - motor) ** 2
        magnitude = abs(applied[t])
        max_force[t] = magnitude if magnitude > max_force[t] else max_force[t]


@numba.njit(cache=True, error_model="numpy", nogil=True, inline="always")
def cascade_law(period, x_ref, a_ref, params, encoder, previous_encoder, previous_reference,
                missed, alpha, filtered_velocity, filtered_next, integral, integral_next,
                candidate):
    """Every trial's cascade command of this sample, ``candidate`` (kernels.control_command's
    expressions: P position, PI velocity on the filtered backward difference over the
    samples since the trial's last valid one, the feed-forwards), with the filter's and
    the integral's next values for the supervision to accept or not."""
    for t in range(candidate.shape[0]):
        elapsed = period * (1.0 + missed[t])
        velocity = (encoder[t] - previous_encoder[t]) / elapsed
        reference_velocity = (x_ref - previous_reference[t]) / elapsed
        filtered_next[t] = filtered_velocity[t] + alpha[t] * (velocity - filtered_velocity[t])
        velocity_error = params[0, t] * (x_ref - encoder[t]) \
            + params[3, t] * reference_velocity - filtered_next[t]
        integral_next[t] = integral[t] + velocity_error * period
        candidate[t] = params[1, t] * velocity_error + params[2, t] * integral_next[t] \
            + params[4, t] * a_ref


@numba.njit(cache=True, error_model="numpy", nogil=True, inline="always")
def supervise_all(candidate, applied, x_ref, force_limit, cascade, hold_samples, delay,
                  encoder, previous_encoder, previous_reference, integral, integral_next,
                  filtered_velocity, filtered_next, missed, last_command, supervision,
                  pending):
    """:func:`kernels.supervise` for every trial, then the command applied this sample
    (``applied``, which may be ``candidate`` itself: each trial's candidate is read
    before its command is written): an accepted sample's encoder, reference and filter
    become the trial's last valid ones; with a computation delay the previous command is
    applied and this one held."""
    for t in range(candidate.shape[0]):
        command, integral[t], accepted, missed[t], last_command[t], supervision[t] = \
            kernels.supervise(candidate[t], force_limit, cascade, integral[t],
                              integral_next[t], missed[t], hold_samples, last_command[t],
                              supervision[t])
        if accepted:
            previous_encoder[t] = encoder[t]
            previous_reference[t] = x_ref
            filtered_velocity[t] = filtered_next[t]
        if delay:
            applied[t] = pending[t]
            pending[t] = command
        else:
            applied[t] = command


@numba.njit(cache=True, error_model="numpy", nogil=True)
def run_lockstep(z0, direction0, n_samples, period, segments, kind, params, plant, drive,
                 sensing, noisy, settling, supervision_rules, metrics, status, stop_sample):
    """Run trials ``z0 (nz, T)`` (trials last) of one plant (:data:`kernels.Plant`, its
    tables for every level valid), one reference ``segments`` and one controller
    ``kind`` with their own ``params (P, T)`` and noise (``sensing.accelerometer_noise
    (T, n_samples, N-1)``, read only when ``noisy``); fill ``metrics (T, N_METRICS)``,
    ``status`` and ``stop_sample``; ``supervision_rules`` is ``[start_tolerance,
    hold_samples]`` (:func:`kernels.supervise`, for every trial)."""
    nz, n_trials = z0.shape
    n = plant.masses.shape[0]
    nw = 2 + max(n - 1, 0)
    phi, gamma = plant.phi, plant.gamma
    stiffnesses, dampings = plant.stiffnesses, plant.dampings
    coulomb, static, levels = plant.coulomb, plant.static, plant.levels
    lag, force_limit, delay = drive.lag, drive.force_limit, drive.delay
    resolution, bias = sensing.encoder_resolution, sensing.accelerometer_bias
    filter_rate = sensing.filter_rate
    noise = sensing.accelerometer_noise
    target, start = settling.target, settling.start
    rise_tolerance, cycle_tolerance = settling.rise_tolerance, settling.cycle_tolerance
    divergence_limit = settling.divergence_limit
    has_lag = lag > 0.0
    has_filter = math.isfinite(filter_rate)
    i_filter = 2 * n + (1 if has_lag else 0)
    dry = coulomb > 0.0 or static > 0.0
    k_first = stiffnesses[0] if n > 1 else 0.0
    c_first = dampings[0] if n > 1 else 0.0

    a_cont = np.zeros((2, nz, nz))
    g_cont = np.zeros((2, nz, nw))
    kernels.build_continuous(plant.masses.copy(), stiffnesses.copy(), dampings.copy(),
                             plant.viscous, lag, filter_rate, a_cont, g_cont)
    valid = np.ones((2, levels + 1), dtype=np.bool_)

    z = z0.copy()
    step = np.empty((nz, n_trials))
    measured = np.empty((max(n - 1, 1), n_trials))
    previous_encoder = np.empty(n_trials)
    encoder = np.empty(n_trials)
    applied = np.empty(n_trials)
    pending = np.zeros(n_trials)
    integral = np.zeros(n_trials)
    integral_next = np.zeros(n_trials)
    filtered_velocity = np.zeros(n_trials)
    filtered_next = np.zeros(n_trials)
    previous_reference = np.full(n_trials, segments[0, 1])
    supervision = np.zeros(n_trials, dtype=np.int64)
    missed = np.zeros(n_trials, dtype=np.int64)
    last_command = np.zeros(n_trials)
    start_tolerance = supervision_rules[0]
    hold_samples = int(supervision_rules[1])
    cascade = kind == CONTROLLER_CASCADE
    alpha = np.ones(n_trials)
    direction = direction0.copy()
    stuck = np.empty(n_trials, dtype=np.bool_)
    event = np.zeros(n_trials, dtype=np.bool_)
    diverged = np.zeros(n_trials, dtype=np.bool_)
    sliding = np.zeros(n_trials)
    last_out_motor = np.full(n_trials, -1, dtype=np.int64)
    last_out_load = np.full(n_trials, -1, dtype=np.int64)
    dev_out_motor = np.zeros(n_trials)
    dev_after_motor = np.zeros(n_trials)
    dev_out_load = np.zeros(n_trials)
    dev_after_load = np.zeros(n_trials)
    over_motor = np.zeros(n_trials)
    over_load = np.zeros(n_trials)
    squared_error = np.zeros(n_trials)
    max_force = np.zeros(n_trials)
    # scratch of the scalar event path
    column = np.empty(nz)
    column_trial = np.empty(nz)
    w = np.zeros(nw)
    stack = np.empty(2 * levels + 4, dtype=np.int64)
    for t in range(n_trials):
        previous_encoder[t] = kernels.quantise(z[0, t], resolution)
        status[t] = STATUS_OK
        stop_sample[t] = n_samples
        if kind == CONTROLLER_CASCADE and params[5, t] > 0.0:
            alpha[t] = -math.expm1(-period / params[5, t])
    sign = 1.0 if target >= start else -1.0
    segment = 0
    running = n_trials
    for k in range(n_samples):
        if running == 0:
            break
        # the reference at t_k, once for every trial (run_trial's expressions)
        segment, x_ref, _, a_ref = kernels.reference_at(segments, segment, k * period)
        # measure at t_k (kernels.quantise, its branch taken once for every trial; the
        # floor as a float: the value of math.floor's integer below 2^53 counts, and it
        # stays in the vector lanes)
        motor_positions = z[0]
        if resolution > 0.0:
            for t in range(n_trials):
                encoder[t] = resolution * np.floor(motor_positions[t] / resolution + 0.5)
        else:
            for t in range(n_trials):
                encoder[t] = motor_positions[t]
        for i in range(1, n):
            row = measured[i - 1]
            for t in range(n_trials):
                row[t] = 0.0
            j = 0
            while j + 4 <= nz:  # four columns a pass, as the step below
                c0, c1 = a_cont[REGIME_SLIP, n + i, j], a_cont[REGIME_SLIP, n + i, j + 1]
                c2, c3 = a_cont[REGIME_SLIP, n + i, j + 2], a_cont[REGIME_SLIP, n + i, j + 3]
                z0, z1, z2, z3 = z[j], z[j + 1], z[j + 2], z[j + 3]
                for t in range(n_trials):
                    o = row[t]
                    o += c0 * z0[t]
                    o += c1 * z1[t]
                    o += c2 * z2[t]
                    o += c3 * z3[t]
                    row[t] = o
                j += 4
            while j < nz:
                coefficient = a_cont[REGIME_SLIP, n + i, j]
                zj = z[j]
                for t in range(n_trials):
                    row[t] += coefficient * zj[t]
                j += 1
            # (cubic forces: none, the chain is linear; their zero terms are skipped)
            if has_filter:
                filtered = z[i_filter + i - 1]
                for t in range(n_trials):
                    row[t] = filtered[t]
            if noisy:
                for t in range(n_trials):
                    row[t] = row[t] + bias + noise[t, k, i - 1]
            else:
                for t in range(n_trials):
                    row[t] = row[t] + bias + 0.0
        # the control law of t_k: each trial's candidate command, then its supervision
        # (kernels.supervise, run_trial's operations; backward differences over the
        # samples since the trial's last valid one)
        if k == 0:
            for t in range(n_trials):
                if kernels.start_refused(encoder[t], x_ref, start_tolerance):
                    supervision[t] |= SUPERVISION_START_REFUSED
        if kind == CONTROLLER_ACCELERATION_FEEDBACK:
            for t in range(n_trials):
                elapsed = period * (1.0 + missed[t])
                velocity = (encoder[t] - previous_encoder[t]) / elapsed
                reference_velocity = (x_ref - previous_reference[t]) / elapsed
                applied[t] = params[2, t] * a_ref + params[0, t] * (
                    reference_velocity - velocity) + params[1, t] * (x_ref - encoder[t])
            for i in range(n - 1):
                mass, row = params[3 + i], measured[i]
                for t in range(n_trials):
                    applied[t] += mass[t] * row[t]
        else:
            cascade_law(period, x_ref, a_ref, params, encoder, previous_encoder,
                        previous_reference, missed, alpha, filtered_velocity, filtered_next,
                        integral, integral_next, applied)
        supervise_all(applied, applied, x_ref, force_limit, cascade, hold_samples, delay,
                      encoder, previous_encoder, previous_reference, integral, integral_next,
                      filtered_velocity, filtered_next, missed, last_command, supervision,
                      pending)
        # streaming metrics of t_k
        stream_metrics(k, 0.0, z[0], z[n - 1], applied, x_ref, target, sign, rise_tolerance,
                       cycle_tolerance, last_out_motor, dev_out_motor, dev_after_motor,
                       last_out_load, dev_out_load, dev_after_load, over_motor, over_load,
                       squared_error, max_force)
        # a stuck motor breaks away when the net force exceeds the break-away force
        if dry:
            for t in range(n_trials):
                drive_force = z[2 * n, t] if has_lag else applied[t]
                f_net = drive_force if n == 1 else kernels.net_force(
                    drive_force, z[0, t], z[1, t], z[n, t], z[n + 1, t], k_first, c_first, 0.0)
                breaks = direction[t] == 0 and abs(f_net) > static
                direction[t] = (1 if f_net > 0.0 else -1) if breaks else direction[t]
        for t in range(n_trials):
            stuck[t] = direction[t] == 0
            sliding[t] = -direction[t] * coulomb  # w[1]: the sliding friction force
        # the exact step of each trial's regime: Gamma w + Phi z, in run_trial's order;
        # w = (applied, -direction * coulomb, 0 ..): the terms of its zeros (the cubic
        # forces of a linear chain) are left out, which changes no value but the sign
        # of a zero
        # Four columns of Phi per pass over the trials, each trial's sum kept in a
        # register between them (the terms still added one by one, in run_trial's
        # order): a pass per coefficient read and wrote the sum each time (measured:
        # the passes bounded the kernel, 19.5 ns a trial-sample at N = 2)
        for i in range(nz):
            out = step[i]
            gs0 = gamma[REGIME_STUCK, 0, i, 0]
            gp0 = gamma[REGIME_SLIP, 0, i, 0]
            gs1 = gamma[REGIME_STUCK, 0, i, 1]
            gp1 = gamma[REGIME_SLIP, 0, i, 1]
            j = 0
            if nz >= 4:  # Gamma's terms and Phi's first four in the first pass
                ps0, pp0 = phi[REGIME_STUCK, 0, i, 0], phi[REGIME_SLIP, 0, i, 0]
                ps1, pp1 = phi[REGIME_STUCK, 0, i, 1], phi[REGIME_SLIP, 0, i, 1]
                ps2, pp2 = phi[REGIME_STUCK, 0, i, 2], phi[REGIME_SLIP, 0, i, 2]
                ps3, pp3 = phi[REGIME_STUCK, 0, i, 3], phi[REGIME_SLIP, 0, i, 3]
                z0, z1, z2, z3 = z[0], z[1], z[2], z[3]
                for t in range(n_trials):
                    s = stuck[t]
                    o = 0.0
                    o += (gs0 if s else gp0) * applied[t]
                    o += (gs1 if s else gp1) * sliding[t]
                    o += (ps0 if s else pp0) * z0[t]
                    o += (ps1 if s else pp1) * z1[t]
                    o += (ps2 if s else pp2) * z2[t]
                    o += (ps3 if s else pp3) * z3[t]
                    out[t] = o
                j = 4
            else:
                for t in range(n_trials):
                    s = stuck[t]
                    o = 0.0
                    o += (gs0 if s else gp0) * applied[t]
                    o += (gs1 if s else gp1) * sliding[t]
                    out[t] = o
            while j + 4 <= nz:
                ps0, pp0 = phi[REGIME_STUCK, 0, i, j], phi[REGIME_SLIP, 0, i, j]
                ps1, pp1 = phi[REGIME_STUCK, 0, i, j + 1], phi[REGIME_SLIP, 0, i, j + 1]
                ps2, pp2 = phi[REGIME_STUCK, 0, i, j + 2], phi[REGIME_SLIP, 0, i, j + 2]
                ps3, pp3 = phi[REGIME_STUCK, 0, i, j + 3], phi[REGIME_SLIP, 0, i, j + 3]
                z0, z1, z2, z3 = z[j], z[j + 1], z[j + 2], z[j + 3]
                for t in range(n_trials):
                    s = stuck[t]
                    o = out[t]
                    o += (ps0 if s else pp0) * z0[t]
                    o += (ps1 if s else pp1) * z1[t]
                    o += (ps2 if s else pp2) * z2[t]
                    o += (ps3 if s else pp3) * z3[t]
                    out[t] = o
                j += 4
            while j < nz:
                ps = phi[REGIME_STUCK, 0, i, j]
                pp = phi[REGIME_SLIP, 0, i, j]
                zj = z[j]
                for t in range(n_trials):
                    out[t] += (ps if stuck[t] else pp) * zj[t]
                j += 1
        any_event = False
        if dry:
            for t in range(n_trials):
                end_drive = step[2 * n, t] if has_lag else applied[t]
                f_end = end_drive if n == 1 else kernels.net_force(
                    end_drive, step[0, t], step[1, t], step[n, t], step[n + 1, t],
                    k_first, c_first, 0.0)
                happens = (abs(f_end) > static) if stuck[t] else (
                    direction[t] * step[n, t] < 0.0)
                event[t] = happens and status[t] == STATUS_OK
                any_event = any_event | event[t]
        # the trials without an event take their step; the others keep their state for
        # the scalar path below (put back into the step, then everything copied)
        if any_event:
            for t in range(n_trials):
                if event[t]:
                    for i in range(nz):
                        step[i, t] = z[i, t]
        # the step taken, and checked as run_trial checks it: diverged is a state not
        # finite (value - value is nan: math.isfinite as a vector operation), or beyond
        # 1e9 times the bound, or a mass beyond the bound from the start
        huge = 1e9 * divergence_limit
        for i in range(nz):
            zi, si = z[i], step[i]
            position = i < n
            first_row = i == 0
            for t in range(n_trials):
                value = si[t]
                zi[t] = value
                diverged[t] = (False if first_row else diverged[t]) \
                    | (not (value - value == 0.0)) | (abs(value) > huge) \
                    | (position & (abs(value - start) > divergence_limit))
        if any_event:  # the few trials with an event in this sample, one by one
            for t in range(n_trials):
                if event[t]:
                    for i in range(nz):
                        column[i] = z[i, t]
                    w[0] = applied[t]
                    for j in range(2, nw):
                        w[j] = 0.0
                    direction[t] = kernels.advance_piece(
                        column, direction[t], w, phi, gamma, valid, a_cont, g_cont, period,
                        stiffnesses, dampings, n, has_lag, coulomb, static, levels,
                        np.int64(0), column_trial, stack)  # not a literal: one compile
                    bad = False
                    for i in range(nz):
                        z[i, t] = column[i]
                        bad = bad or not math.isfinite(column[i]) or abs(column[i]) > huge \
                            or (i < n and abs(column[i] - start) > divergence_limit)
                    diverged[t] = bad
        flagged = 0
        for t in range(n_trials):
            flagged += diverged[t]
        if flagged:
            for t in range(n_trials):
                if diverged[t] and status[t] == STATUS_OK:
                    status[t] = STATUS_DIVERGED
                    stop_sample[t] = k
                    running -= 1
    for t in range(n_trials):
        kernels.finish_metrics(metrics[t], period, n_samples, rise_tolerance, cycle_tolerance,
                               last_out_motor[t], dev_out_motor[t], dev_after_motor[t],
                               last_out_load[t], dev_out_load[t], dev_after_load[t],
                               over_motor[t], over_load[t], squared_error[t], max_force[t],
                               stop_sample[t], z[0, t] - target, z[n - 1, t] - target,
                               supervision[t])


# trials a block of the fused pass: the block's state is two arrays of a fixed shape (one
# of floats, one of integers; a row per quantity), so that the compiler needs one run-time
# alias check between them instead of one per pair of the ~30 per-trial arrays (which
# kept such a loop out of the vector lanes), and the block stays in L1 across samples
FUSED_BLOCK = 64
# the rows of the block's float state ...
(_Z0, _Z1, _Z2, _Z3, _PREVIOUS_ENCODER, _PREVIOUS_REFERENCE, _PENDING, _INTEGRAL,
 _FILTERED_VELOCITY, _ALPHA, _LAST_COMMAND, _APPLIED, _DEV_OUT_MOTOR, _DEV_AFTER_MOTOR,
 _DEV_OUT_LOAD, _DEV_AFTER_LOAD, _OVER_MOTOR, _OVER_LOAD, _SQUARED_ERROR, _MAX_FORCE,
 _P0, _P1, _P2, _P3, _P4, _NOISE) = range(26)
# ... and of its integer state
(_DIRECTION, _SUPERVISION, _MISSED, _LAST_OUT_MOTOR, _LAST_OUT_LOAD, _EVENT, _DIVERGED,
 _STATUS) = range(8)


@numba.njit(cache=True, error_model="numpy", nogil=True)
def run_lockstep_fused(z0, direction0, n_samples, period, segments, kind, params, plant,
                       drive, sensing, noisy, settling, supervision_rules, metrics, status,
                       stop_sample):
    """:func:`run_lockstep` for the fixed shape of the paper's axis, two masses with
    neither a current-loop lag nor an accelerometer filter (four states), in one pass per
    sample: every phase of a sample (measure, control law, supervision, metrics,
    break-away, the exact step, the event and divergence tests) in one loop over a block
    of :data:`FUSED_BLOCK` trials whose state is two fixed-shape arrays, read and written
    once a sample, branches written as selects so that the loop runs in the vector lanes.
    The same operations in the same order as :func:`run_lockstep` (and so
    :func:`kernels.run_trial`): the same metrics bit for bit (tested). Arguments as
    :func:`run_lockstep`."""
    nz, n_trials = z0.shape
    n = plant.masses.shape[0]  # 2 (and has_lag False): variables, as run_lockstep passes
    has_lag = drive.lag > 0.0  # them to advance_piece, so that it compiles once
    phi, gamma = plant.phi, plant.gamma
    stiffnesses, dampings = plant.stiffnesses, plant.dampings
    coulomb, static, levels = plant.coulomb, plant.static, plant.levels
    force_limit, delay = drive.force_limit, drive.delay
    resolution, bias = sensing.encoder_resolution, sensing.accelerometer_bias
    noise = sensing.accelerometer_noise
    target, start = settling.target, settling.start
    rise_tolerance, cycle_tolerance = settling.rise_tolerance, settling.cycle_tolerance
    divergence_limit = settling.divergence_limit
    huge = 1e9 * divergence_limit
    dry = coulomb > 0.0 or static > 0.0
    k_first, c_first = stiffnesses[0], dampings[0]
    af = kind == CONTROLLER_ACCELERATION_FEEDBACK
    cascade = kind == CONTROLLER_CASCADE
    quantised = resolution > 0.0
    start_tolerance = supervision_rules[0]
    hold_samples = int(supervision_rules[1])
    blocked_flags = kernels.SUPERVISION_START_REFUSED | kernels.SUPERVISION_FAULT_LATCHED
    saturated_flag = kernels.SUPERVISION_SATURATED
    nonfinite_flag = kernels.SUPERVISION_NONFINITE_INPUT
    latched_flag = kernels.SUPERVISION_FAULT_LATCHED
    sign = 1.0 if target >= start else -1.0

    a_cont = np.zeros((2, nz, nz))
    g_cont = np.zeros((2, nz, 3))
    kernels.build_continuous(plant.masses.copy(), stiffnesses.copy(), dampings.copy(),
                             plant.viscous, 0.0, math.inf, a_cont, g_cont)
    valid = np.ones((2, levels + 1), dtype=np.bool_)
    # the coefficients as scalars (loads from the tables inside the pass would need
    # run-time alias checks against the block): the accelerometer's row of the slipping
    # regime, then Gamma's two columns and Phi, row by row, of the stuck (s) and the
    # slipping (p) regime
    r0, r1 = a_cont[REGIME_SLIP, n + 1, 0], a_cont[REGIME_SLIP, n + 1, 1]
    r2, r3 = a_cont[REGIME_SLIP, n + 1, 2], a_cont[REGIME_SLIP, n + 1, 3]
    st, sp = REGIME_STUCK, REGIME_SLIP
    gs00, gs01, gs10, gs11 = gamma[st, 0, 0, 0], gamma[st, 0, 0, 1], gamma[st, 0, 1, 0], \
        gamma[st, 0, 1, 1]
    gs20, gs21, gs30, gs31 = gamma[st, 0, 2, 0], gamma[st, 0, 2, 1], gamma[st, 0, 3, 0], \
        gamma[st, 0, 3, 1]
    gp00, gp01, gp10, gp11 = gamma[sp, 0, 0, 0], gamma[sp, 0, 0, 1], gamma[sp, 0, 1, 0], \
        gamma[sp, 0, 1, 1]
    gp20, gp21, gp30, gp31 = gamma[sp, 0, 2, 0], gamma[sp, 0, 2, 1], gamma[sp, 0, 3, 0], \
        gamma[sp, 0, 3, 1]
    ps00, ps01, ps02, ps03 = phi[st, 0, 0, 0], phi[st, 0, 0, 1], phi[st, 0, 0, 2], \
        phi[st, 0, 0, 3]
    ps10, ps11, ps12, ps13 = phi[st, 0, 1, 0], phi[st, 0, 1, 1], phi[st, 0, 1, 2], \
        phi[st, 0, 1, 3]
    ps20, ps21, ps22, ps23 = phi[st, 0, 2, 0], phi[st, 0, 2, 1], phi[st, 0, 2, 2], \
        phi[st, 0, 2, 3]
    ps30, ps31, ps32, ps33 = phi[st, 0, 3, 0], phi[st, 0, 3, 1], phi[st, 0, 3, 2], \
        phi[st, 0, 3, 3]
    pp00, pp01, pp02, pp03 = phi[sp, 0, 0, 0], phi[sp, 0, 0, 1], phi[sp, 0, 0, 2], \
        phi[sp, 0, 0, 3]
    pp10, pp11, pp12, pp13 = phi[sp, 0, 1, 0], phi[sp, 0, 1, 1], phi[sp, 0, 1, 2], \
        phi[sp, 0, 1, 3]
    pp20, pp21, pp22, pp23 = phi[sp, 0, 2, 0], phi[sp, 0, 2, 1], phi[sp, 0, 2, 2], \
        phi[sp, 0, 2, 3]
    pp30, pp31, pp32, pp33 = phi[sp, 0, 3, 0], phi[sp, 0, 3, 1], phi[sp, 0, 3, 2], \
        phi[sp, 0, 3, 3]

    f = np.zeros((26, FUSED_BLOCK))
    q = np.zeros((8, FUSED_BLOCK), dtype=np.int64)
    column = np.empty(nz)
    column_trial = np.empty(nz)
    w = np.zeros(3)
    stack = np.empty(2 * levels + 4, dtype=np.int64)
    for low in range(0, n_trials, FUSED_BLOCK):
        size = min(FUSED_BLOCK, n_trials - low)
        # the block's state as run_lockstep starts it (padding lanes: zeros, never read
        # back, and not running, so that they never count as a friction event)
        f[:, :] = 0.0
        q[:, :] = 0
        q[_STATUS, size:] = STATUS_DIVERGED
        for b in range(size):
            t = low + b
            for i in range(4):
                f[_Z0 + i, b] = z0[i, t]
            f[_PREVIOUS_ENCODER, b] = kernels.quantise(z0[0, t], resolution)
            f[_PREVIOUS_REFERENCE, b] = segments[0, 1]
            f[_ALPHA, b] = 1.0
            if cascade and params[5, t] > 0.0:
                f[_ALPHA, b] = -math.expm1(-period / params[5, t])
            for i in range(5):
                f[_P0 + i, b] = params[i, t]
            q[_DIRECTION, b] = direction0[t]
            q[_LAST_OUT_MOTOR, b] = -1
            q[_LAST_OUT_LOAD, b] = -1
            q[_STATUS, b] = STATUS_OK
            stop_sample[t] = n_samples
        segment = 0
        running = size
        for k in range(n_samples):
            if running == 0:
                break
            segment, x_ref, _, a_ref = kernels.reference_at(segments, segment, k * period)
            first = k == 0
            if noisy:  # this sample's noise (a zero row without noise)
                for b in range(size):
                    f[_NOISE, b] = noise[low + b, k, 0]
            events = 0
            divergences = 0
            for b in range(FUSED_BLOCK):
                z_0, z_1, z_2, z_3 = f[_Z0, b], f[_Z1, b], f[_Z2, b], f[_Z3, b]
                d = q[_DIRECTION, b]
                sup = q[_SUPERVISION, b]
                missed = q[_MISSED, b]
                # measure at t_k (kernels.quantise; the accelerometer row as run_lockstep
                # adds it: 0.0, then its four columns, then bias and noise)
                encoder = resolution * np.floor(z_0 / resolution + 0.5) if quantised \
                    else z_0
                row = 0.0
                row += r0 * z_0
                row += r1 * z_1
                row += r2 * z_2
                row += r3 * z_3
                row = row + bias + f[_NOISE, b]
                refused = first and kernels.start_refused(encoder, x_ref, start_tolerance)
                sup = (sup | SUPERVISION_START_REFUSED) if refused else sup
                # the control law of t_k: both laws computed and one selected (a branch
                # would keep the pass out of the vector lanes; the other's values unused)
                elapsed = period * (1.0 + missed)
                velocity = (encoder - f[_PREVIOUS_ENCODER, b]) / elapsed
                reference_velocity = (x_ref - f[_PREVIOUS_REFERENCE, b]) / elapsed
                p0, p1, p2, p3, p4 = f[_P0, b], f[_P1, b], f[_P2, b], f[_P3, b], f[_P4, b]
                law_af = p2 * a_ref + p0 * (reference_velocity - velocity) \
                    + p1 * (x_ref - encoder)
                law_af += p3 * row
                filtered_before = f[_FILTERED_VELOCITY, b]
                cascade_filtered = filtered_before + f[_ALPHA, b] * (
                    velocity - filtered_before)
                velocity_error = p0 * (x_ref - encoder) + p3 * reference_velocity \
                    - cascade_filtered
                integral_before = f[_INTEGRAL, b]
                cascade_integral = integral_before + velocity_error * period
                law_cascade = p1 * velocity_error + p2 * cascade_integral + p4 * a_ref
                candidate = law_af if af else law_cascade
                filtered_next = 0.0 if af else cascade_filtered
                integral_next = 0.0 if af else cascade_integral
                # kernels.supervise, its branches as selects
                blocked = (sup & blocked_flags) != 0
                finite = candidate - candidate == 0.0
                clipped = min(max(candidate, -force_limit), force_limit)
                saturated = clipped != candidate
                missed_now = missed + 1
                latched = missed_now > hold_samples
                last_command = f[_LAST_COMMAND, b]
                held = 0.0 if latched else last_command
                command = 0.0 if blocked else (clipped if finite else held)
                kept = cascade and saturated and \
                    (integral_next - integral_before) * candidate > 0.0
                accepted = finite and not blocked
                f[_INTEGRAL, b] = (integral_before if kept else integral_next) if accepted \
                    else integral_before
                q[_MISSED, b] = missed if blocked else (0 if finite else missed_now)
                f[_LAST_COMMAND, b] = clipped if accepted else last_command
                flagged = (sup | saturated_flag) if saturated else sup
                faulted = sup | nonfinite_flag | (latched_flag if latched else 0)
                sup = sup if blocked else (flagged if finite else faulted)
                q[_SUPERVISION, b] = sup
                f[_PREVIOUS_ENCODER, b] = encoder if accepted else f[_PREVIOUS_ENCODER, b]
                f[_PREVIOUS_REFERENCE, b] = x_ref if accepted else f[_PREVIOUS_REFERENCE, b]
                f[_FILTERED_VELOCITY, b] = filtered_next if accepted else filtered_before
                pending = f[_PENDING, b]
                force = pending if delay else command
                f[_PENDING, b] = command if delay else pending
                f[_APPLIED, b] = force
                # streaming metrics of t_k (kernels.track_band as selects)
                deviation = abs(z_0 - target)
                outside = deviation > rise_tolerance
                last_out = q[_LAST_OUT_MOTOR, b]
                after = (not outside) & (k == last_out + 1)
                q[_LAST_OUT_MOTOR, b] = k if outside else last_out
                f[_DEV_OUT_MOTOR, b] = deviation if outside else f[_DEV_OUT_MOTOR, b]
                f[_DEV_AFTER_MOTOR, b] = deviation if after else f[_DEV_AFTER_MOTOR, b]
                deviation = abs(z_1 - target)
                outside = deviation > cycle_tolerance
                last_out = q[_LAST_OUT_LOAD, b]
                after = (not outside) & (k == last_out + 1)
                q[_LAST_OUT_LOAD, b] = k if outside else last_out
                f[_DEV_OUT_LOAD, b] = deviation if outside else f[_DEV_OUT_LOAD, b]
                f[_DEV_AFTER_LOAD, b] = deviation if after else f[_DEV_AFTER_LOAD, b]
                excess_motor, excess_load = sign * (z_0 - target), sign * (z_1 - target)
                over = f[_OVER_MOTOR, b]
                f[_OVER_MOTOR, b] = excess_motor if excess_motor > over else over
                over = f[_OVER_LOAD, b]
                f[_OVER_LOAD, b] = excess_load if excess_load > over else over
                f[_SQUARED_ERROR, b] += (x_ref - z_0) ** 2
                magnitude = abs(force)
                largest = f[_MAX_FORCE, b]
                f[_MAX_FORCE, b] = magnitude if magnitude > largest else largest
                # break-away at t_k
                f_net = kernels.net_force(force, z_0, z_1, z_2, z_3, k_first, c_first, 0.0)
                breaks = dry and d == 0 and abs(f_net) > static
                d = (1 if f_net > 0.0 else -1) if breaks else d
                s = d == 0
                sliding = -d * coulomb
                # the exact step of the trial's regime, in run_lockstep's order
                o0 = 0.0
                o0 += (gs00 if s else gp00) * force
                o0 += (gs01 if s else gp01) * sliding
                o0 += (ps00 if s else pp00) * z_0
                o0 += (ps01 if s else pp01) * z_1
                o0 += (ps02 if s else pp02) * z_2
                o0 += (ps03 if s else pp03) * z_3
                o1 = 0.0
                o1 += (gs10 if s else gp10) * force
                o1 += (gs11 if s else gp11) * sliding
                o1 += (ps10 if s else pp10) * z_0
                o1 += (ps11 if s else pp11) * z_1
                o1 += (ps12 if s else pp12) * z_2
                o1 += (ps13 if s else pp13) * z_3
                o2 = 0.0
                o2 += (gs20 if s else gp20) * force
                o2 += (gs21 if s else gp21) * sliding
                o2 += (ps20 if s else pp20) * z_0
                o2 += (ps21 if s else pp21) * z_1
                o2 += (ps22 if s else pp22) * z_2
                o2 += (ps23 if s else pp23) * z_3
                o3 = 0.0
                o3 += (gs30 if s else gp30) * force
                o3 += (gs31 if s else gp31) * sliding
                o3 += (ps30 if s else pp30) * z_0
                o3 += (ps31 if s else pp31) * z_1
                o3 += (ps32 if s else pp32) * z_2
                o3 += (ps33 if s else pp33) * z_3
                # a friction event in the sample: the trial keeps its state for the
                # halving search below
                f_end = kernels.net_force(force, o0, o1, o2, o3, k_first, c_first, 0.0)
                happens = ((abs(f_end) > static) if s else (d * o2 < 0.0)) and dry \
                    and q[_STATUS, b] == STATUS_OK
                q[_EVENT, b] = 1 if happens else 0
                events += 1 if happens else 0
                o0 = z_0 if happens else o0
                o1 = z_1 if happens else o1
                o2 = z_2 if happens else o2
                o3 = z_3 if happens else o3
                f[_Z0, b], f[_Z1, b], f[_Z2, b], f[_Z3, b] = o0, o1, o2, o3
                q[_DIRECTION, b] = d
                # diverged (run_lockstep's test: not finite, beyond 1e9 times the bound,
                # a mass beyond the bound from the start)
                bad = (not (o0 - o0 == 0.0)) | (abs(o0) > huge) \
                    | (abs(o0 - start) > divergence_limit)
                bad = bad | (not (o1 - o1 == 0.0)) | (abs(o1) > huge) \
                    | (abs(o1 - start) > divergence_limit)
                bad = bad | (not (o2 - o2 == 0.0)) | (abs(o2) > huge)
                bad = bad | (not (o3 - o3 == 0.0)) | (abs(o3) > huge)
                q[_DIVERGED, b] = 1 if bad else 0
                divergences += 1 if bad else 0
            if events:  # the few trials with an event in this sample, one by one
                for b in range(size):
                    if q[_EVENT, b]:
                        for i in range(nz):
                            column[i] = f[_Z0 + i, b]
                        w[0] = f[_APPLIED, b]
                        w[2] = 0.0
                        q[_DIRECTION, b] = kernels.advance_piece(
                            column, q[_DIRECTION, b], w, phi, gamma, valid, a_cont, g_cont,
                            period, stiffnesses, dampings, n, has_lag, coulomb, static, levels,
                            np.int64(0), column_trial, stack)
                        bad = False
                        for i in range(nz):
                            f[_Z0 + i, b] = column[i]
                            bad = bad or not math.isfinite(column[i]) \
                                or abs(column[i]) > huge \
                                or (i < n and abs(column[i] - start) > divergence_limit)
                        q[_DIVERGED, b] = 1 if bad else 0
                        divergences += 1 if bad else 0
            if divergences:
                for b in range(size):
                    if q[_DIVERGED, b] and q[_STATUS, b] == STATUS_OK:
                        q[_STATUS, b] = STATUS_DIVERGED
                        stop_sample[low + b] = k
                        running -= 1
        for b in range(size):
            t = low + b
            status[t] = q[_STATUS, b]
            kernels.finish_metrics(
                metrics[t], period, n_samples, rise_tolerance, cycle_tolerance,
                q[_LAST_OUT_MOTOR, b], f[_DEV_OUT_MOTOR, b], f[_DEV_AFTER_MOTOR, b],
                q[_LAST_OUT_LOAD, b], f[_DEV_OUT_LOAD, b], f[_DEV_AFTER_LOAD, b],
                f[_OVER_MOTOR, b], f[_OVER_LOAD, b], f[_SQUARED_ERROR, b], f[_MAX_FORCE, b],
                stop_sample[t], f[_Z0, b] - target, f[_Z1, b] - target, q[_SUPERVISION, b])
