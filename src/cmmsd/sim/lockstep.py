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
"""

from __future__ import annotations

import math

import numba
import numpy as np

from . import kernels
from .kernels import (CONTROLLER_ACCELERATION_FEEDBACK, CONTROLLER_CASCADE, REGIME_SLIP,
                      SUPERVISION_START_REFUSED, REGIME_STUCK, STATUS_DIVERGED, STATUS_OK)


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
            for t in range(n_trials):
                elapsed = period * (1.0 + missed[t])
                velocity = (encoder[t] - previous_encoder[t]) / elapsed
                reference_velocity = (x_ref - previous_reference[t]) / elapsed
                filtered_next[t] = filtered_velocity[t] + alpha[t] * (
                    velocity - filtered_velocity[t])
                velocity_error = params[0, t] * (x_ref - encoder[t]) \
                    + params[3, t] * reference_velocity - filtered_next[t]
                integral_next[t] = integral[t] + velocity_error * period
                applied[t] = params[1, t] * velocity_error + params[2, t] * integral_next[t] \
                    + params[4, t] * a_ref
        for t in range(n_trials):
            command, integral[t], accepted, missed[t], last_command[t], supervision[t] = \
                kernels.supervise(applied[t], force_limit, cascade, integral[t],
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
        # streaming metrics of t_k: kernels.track_band for both bands written as selects
        # over the trials (the same values, without a branch per trial), in one pass
        motors, loads = z[0], z[n - 1]
        for t in range(n_trials):
            motor, load = motors[t], loads[t]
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
