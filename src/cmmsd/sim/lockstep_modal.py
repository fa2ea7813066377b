"""Many trials of one long linear chain in lockstep, stepped in its modes.

:func:`cmmsd.sim.modal.run_trial_modal` steps one trial in its plant's modes. Its step is
O(N), but its per-sample scalar part (the reference, the control law, the supervision,
the streaming metrics) then costs as much as the step itself. Here, as in
:mod:`cmmsd.sim.lockstep`, every phase of a sample is one loop over the trials, on arrays
laid out trials-last (``q[j, t]``), so that part runs in the CPU's vector lanes, and so
does the modal step: one pass over the trials per mode, then the few quantities a sample
reads from the step's end in passes of one or two sums each. A trial with a friction
event in a sample is peeled off to run_trial_modal's halving search in modes
(``modal._advance_piece_modal``) and put back.

Each trial does run_trial_modal's operations in its order; only its sums over the modes
are added here in the modes' order, where run_trial_modal may reassociate them (its
``FASTMATH``): the metrics agree with run_trial_modal's to rounding (tested), not bit for
bit. One plant, one reference and one controller kind per call; linear chains only.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from . import kernels
from .lockstep import cascade_law, stream_metrics, supervise_all
from .kernels import (CONTROLLER_ACCELERATION_FEEDBACK, CONTROLLER_CASCADE, REGIME_SLIP,
                      REGIME_STUCK, STATUS_DIVERGED, STATUS_OK, SUPERVISION_START_REFUSED)
from .modal import (FASTMATH, N_OUTPUTS, OUT_DRIVE_FORCE, OUT_LOAD_POSITION,
                    OUT_MOTOR_POSITION, OUT_MOTOR_VELOCITY, OUT_SECOND_POSITION,
                    OUT_SECOND_VELOCITY, _advance_piece_modal, _change_basis, _observe,
                    _to_modes)


@numba.njit(cache=True, error_model="numpy", nogil=True, fastmath=FASTMATH)
def run_lockstep_modal(z0, direction0, n_samples, period, segments, kind, params, plant,
                       form, drive, sensing, noisy, settling, supervision_rules, metrics,
                       status, stop_sample):
    """Run trials ``z0 (nz, T)`` (trials last) of one plant (:data:`kernels.Plant`) in the
    modes of ``form`` (its :data:`cmmsd.sim.modal.ModalForm`), one reference ``segments``
    and one controller ``kind`` with their own ``params (P, T)`` and noise
    (``sensing.accelerometer_noise (T, n_samples, N-1)``, read only when ``noisy``); fill
    ``metrics (T, N_METRICS)``, ``status`` and ``stop_sample``; ``supervision_rules`` is
    ``[start_tolerance, hold_samples]``."""
    nz, n_trials = z0.shape
    n = plant.masses.shape[0]
    stiffnesses, dampings = plant.stiffnesses, plant.dampings
    coulomb, static = plant.coulomb, plant.static
    lag, force_limit, delay = drive.lag, drive.force_limit, drive.delay
    resolution, bias = sensing.encoder_resolution, sensing.accelerometer_bias
    noise = sensing.accelerometer_noise
    target, start = settling.target, settling.start
    rise_tolerance, cycle_tolerance = settling.rise_tolerance, settling.cycle_tolerance
    divergence_limit = settling.divergence_limit
    has_lag = lag > 0.0
    core = 2 * n + (1 if has_lag else 0)
    has_filter = nz > core
    k_first = stiffnesses[0] if n > 1 else 0.0
    c_first = dampings[0] if n > 1 else 0.0
    dry = coulomb > 0.0 or static > 0.0
    af = kind == CONTROLLER_ACCELERATION_FEEDBACK
    cascade = kind == CONTROLLER_CASCADE
    levels = form.lower.shape[1] - 1
    n_levels = levels + 1
    start_tolerance = supervision_rules[0]
    hold_samples = int(supervision_rules[1])

    # the AF law's weighted readings, per trial, as run_trial_modal builds them from its
    # controller's masses (the same loops, the same order)
    weights = np.zeros((max(n - 1, 0), n_trials))
    # noise-free, the bias's part of eq. (2), sum_i m_i bias, is the same every sample
    bias_terms = np.zeros(n_trials)
    if af:
        for i in range(n - 1):
            for t in range(n_trials):
                weights[i, t] = params[3 + i, t]
                bias_terms[t] += weights[i, t] * bias
    held = n_trials if has_filter else 1
    weighted_levels = np.zeros((held, 2, n_levels, core))
    weighted_inputs = np.zeros((held, 2, n_levels, 2))
    weighted = np.zeros((n_trials, 2, core))
    for t in range(n_trials):
        for r in range(2):
            for i in range(n - 1):
                w = weights[i, t]
                if has_filter:
                    for level in range(n_levels):
                        for j in range(core):
                            weighted_levels[t, r, level, j] += w * form.filter_rows[r, level, i, j]
                        weighted_inputs[t, r, level, 0] += w * form.filter_inputs[r, level, i, 0]
                        weighted_inputs[t, r, level, 1] += w * form.filter_inputs[r, level, i, 1]
                else:
                    for j in range(core):
                        weighted[t, r, j] += w * form.sensed[r, i, j]
            if has_filter:
                for j in range(core):
                    weighted[t, r, j] = weighted_levels[t, r, 0, j]
    # the same, trials last, for the vector passes (level 0: a sample without an event)
    lane_weighted = np.empty((2, core, n_trials))
    lane_inputs = np.zeros((2, 2, n_trials))
    for t in range(n_trials):
        for r in range(2):
            for j in range(core):
                lane_weighted[r, j, t] = weighted[t, r, j]
            if has_filter:
                lane_inputs[r, 0, t] = weighted_inputs[t, r, 0, 0]
                lane_inputs[r, 1, t] = weighted_inputs[t, r, 0, 1]

    # one trial's scratch for the scalar paths (start, break-away, events, divergence)
    q_column = np.zeros(core + 2)
    trial_column = np.zeros(core + 2)
    y_column = np.empty(N_OUTPUTS)
    z_column = np.empty(nz)
    stack = np.empty(2 * levels + 4, dtype=np.int64)

    # the state in modes, padded with a zero row at each end, trials last
    q = np.zeros((core + 2, n_trials))
    trial = np.zeros((core + 2, n_trials))
    y = np.empty((N_OUTPUTS, n_trials))
    readings = np.empty(n_trials)
    filtered_sum = np.empty(n_trials)
    bound = np.empty(n_trials)
    direction = direction0.copy()
    origin = target
    for t in range(n_trials):
        regime = REGIME_STUCK if direction[t] == 0 else REGIME_SLIP
        for i in range(nz):
            z_column[i] = z0[i, t]
        _to_modes(form, regime, z_column, origin, n, q_column)
        reading, first_bound = _observe(form, regime, q_column, weighted[t], y_column)
        bound[t] = first_bound
        if has_filter:
            reading = 0.0
            for i in range(n - 1):
                reading += weights[i, t] * z0[core + i, t]
        readings[t] = reading
        filtered_sum[t] = reading
        for j in range(core + 2):
            q[j, t] = q_column[j]
        for r in range(N_OUTPUTS):
            y[r, t] = y_column[r]
    divergence_margin = divergence_limit - abs(origin - start) - abs(origin) / 1e9

    encoder = np.empty(n_trials)
    previous_encoder = np.empty(n_trials)
    previous_reference = np.full(n_trials, segments[0, 1])
    candidate = np.empty(n_trials)
    applied = np.empty(n_trials)
    pending = np.zeros(n_trials)
    integral = np.zeros(n_trials)
    integral_next = np.zeros(n_trials)
    filtered_velocity = np.zeros(n_trials)
    filtered_next = np.zeros(n_trials)
    alpha = np.ones(n_trials)
    supervision = np.zeros(n_trials, dtype=np.int64)
    missed = np.zeros(n_trials, dtype=np.int64)
    last_command = np.zeros(n_trials)
    stuck = np.empty(n_trials, dtype=np.bool_)
    sliding = np.empty(n_trials)
    event = np.zeros(n_trials, dtype=np.bool_)
    next_sum = np.empty(n_trials)
    sum_x1 = np.empty(n_trials)
    sum_v1 = np.empty(n_trials)
    sum_x2 = np.empty(n_trials)
    sum_v2 = np.empty(n_trials)
    sum_force = np.empty(n_trials)
    sum_load = np.empty(n_trials)
    sum_bound = np.empty(n_trials)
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
    for t in range(n_trials):
        previous_encoder[t] = kernels.quantise(z0[0, t], resolution)
        status[t] = STATUS_OK
        stop_sample[t] = n_samples
        if cascade and params[5, t] > 0.0:
            alpha[t] = -math.expm1(-period / params[5, t])
    sign = 1.0 if target >= start else -1.0
    segment = 0
    running = n_trials
    for k in range(n_samples):
        if running == 0:
            break
        segment, x_ref, _, a_ref = kernels.reference_at(segments, segment, k * period)
        motor_out = y[OUT_MOTOR_POSITION]
        if resolution > 0.0:  # kernels.quantise, the floor as a float (in the lanes)
            for t in range(n_trials):
                encoder[t] = resolution * np.floor((origin + motor_out[t]) / resolution + 0.5)
        else:
            for t in range(n_trials):
                encoder[t] = origin + motor_out[t]
        if k == 0:
            for t in range(n_trials):
                if kernels.start_refused(encoder[t], x_ref, start_tolerance):
                    supervision[t] |= SUPERVISION_START_REFUSED
        # the control law (kernels.control_command's expressions), then eq. (2)'s
        # sum_i m_i (reading_i + bias + noise_i) as run_trial_modal adds it
        if af:
            for t in range(n_trials):
                elapsed = period * (1.0 + missed[t])
                velocity = (encoder[t] - previous_encoder[t]) / elapsed
                reference_velocity = (x_ref - previous_reference[t]) / elapsed
                c = params[2, t] * a_ref + params[0, t] * (reference_velocity - velocity) \
                    + params[1, t] * (x_ref - encoder[t])
                candidate[t] = c + readings[t]
            if noisy:
                for i in range(n - 1):
                    w = weights[i]
                    for t in range(n_trials):
                        candidate[t] += w[t] * (bias + noise[t, k, i])
            elif bias != 0.0:  # the same sum every sample: added once, summed once
                for t in range(n_trials):
                    candidate[t] += bias_terms[t]
        else:
            cascade_law(period, x_ref, a_ref, params, encoder, previous_encoder,
                        previous_reference, missed, alpha, filtered_velocity, filtered_next,
                        integral, integral_next, candidate)
        supervise_all(candidate, applied, x_ref, force_limit, cascade, hold_samples, delay,
                      encoder, previous_encoder, previous_reference, integral, integral_next,
                      filtered_velocity, filtered_next, missed, last_command, supervision,
                      pending)
        # streaming metrics of t_k (the lockstep batch's pass; the modes' positions are
        # relative to the target)
        stream_metrics(k, origin, motor_out, y[OUT_LOAD_POSITION], applied, x_ref, target,
                       sign, rise_tolerance, cycle_tolerance, last_out_motor, dev_out_motor,
                       dev_after_motor, last_out_load, dev_out_load, dev_after_load,
                       over_motor, over_load, squared_error, max_force)
        # a stuck motor breaks away at t_k: the same state in the slipping modes (O(N^2),
        # for the few trials it happens to)
        if dry:
            for t in range(n_trials):
                if direction[t] == 0:
                    drive_force = y[OUT_DRIVE_FORCE, t] if has_lag else applied[t]
                    f_net = drive_force if n == 1 else kernels.net_force(
                        drive_force, y[OUT_MOTOR_POSITION, t], y[OUT_SECOND_POSITION, t],
                        y[OUT_MOTOR_VELOCITY, t], y[OUT_SECOND_VELOCITY, t], k_first,
                        c_first, 0.0)
                    if abs(f_net) > static:
                        direction[t] = 1 if f_net > 0.0 else -1
                        for j in range(core + 2):
                            q_column[j] = q[j, t]
                        _change_basis(form.change, np.int64(REGIME_SLIP), q_column,
                                      trial_column)
                        for j in range(core + 2):
                            q[j, t] = q_column[j]
        any_stuck = False
        all_stuck = True
        for t in range(n_trials):
            stuck[t] = direction[t] == 0
            sliding[t] = -direction[t] * coulomb
            any_stuck = any_stuck | stuck[t]
            all_stuck = all_stuck & stuck[t]
        # the step in modes (each mode from itself and its block's partner) and what is
        # read from its end, in passes over the modes with the trials inner
        for t in range(n_trials):
            s = stuck[t]
            pole = form.filter_pole[REGIME_STUCK, 0] if s else form.filter_pole[REGIME_SLIP, 0]
            r = REGIME_STUCK if s else REGIME_SLIP
            next_sum[t] = pole * filtered_sum[t] + lane_inputs[r, 0, t] * applied[t] \
                + lane_inputs[r, 1, t] * sliding[t]
            sum_x1[t] = 0.0
            sum_v1[t] = 0.0
            sum_x2[t] = 0.0
            sum_v2[t] = 0.0
            sum_force[t] = 0.0
            sum_load[t] = 0.0
            sum_bound[t] = 0.0
        if not any_stuck:
            # every trial slipping: the slipping regime's coefficients, no select
            _step_in_regime(form, REGIME_SLIP, q, trial, applied, sliding)
            _read_motor(form, trial, sum_x1, sum_v1)
            _read_load_and_bound(form, REGIME_SLIP, trial, sum_load, sum_bound)
            _read_weighted(lane_weighted[REGIME_SLIP], q if has_filter else trial, next_sum)
        elif all_stuck:
            # every trial stuck (a settled batch): the stuck regime's, no select; a stuck
            # motor's position and velocity are never read from the modes
            _step_in_regime(form, REGIME_STUCK, q, trial, applied, sliding)
            _read_load_and_bound(form, REGIME_STUCK, trial, sum_load, sum_bound)
            _read_weighted(lane_weighted[REGIME_STUCK], q if has_filter else trial, next_sum)
            _read_break_away(form, trial, sum_x2, sum_v2, sum_force)
        else:  # some trials stuck: each regime's coefficient chosen per trial by a select,
            # in the same passes
            for j in range(core):
                a_s, a_p = form.inputs[REGIME_STUCK, 0, j, 0], form.inputs[REGIME_SLIP, 0, j, 0]
                f_s, f_p = form.inputs[REGIME_STUCK, 0, j, 1], form.inputs[REGIME_SLIP, 0, j, 1]
                l_s, l_p = form.lower[REGIME_STUCK, 0, j], form.lower[REGIME_SLIP, 0, j]
                d_s, d_p = form.diagonal[REGIME_STUCK, 0, j], form.diagonal[REGIME_SLIP, 0, j]
                u_s, u_p = form.upper[REGIME_STUCK, 0, j], form.upper[REGIME_SLIP, 0, j]
                below, here, above, out = q[j], q[j + 1], q[j + 2], trial[j + 1]
                for t in range(n_trials):
                    s = stuck[t]
                    out[t] = (a_s if s else a_p) * applied[t] + (f_s if s else f_p) * sliding[t] \
                        + (l_s if s else l_p) * below[t] + (d_s if s else d_p) * here[t] \
                        + (u_s if s else u_p) * above[t]
            # the motor's position and velocity are read for the slipping trials only (a
            # stuck motor stays where it stuck, at rest): the slipping rows, no select
            _read_motor(form, trial, sum_x1, sum_v1)
            for j in range(core):
                ol_s = form.outputs[REGIME_STUCK, OUT_LOAD_POSITION, j]
                ol_p = form.outputs[REGIME_SLIP, OUT_LOAD_POSITION, j]
                b_s = form.divergence_bound[REGIME_STUCK, j]
                b_p = form.divergence_bound[REGIME_SLIP, j]
                out = trial[j + 1]
                for t in range(n_trials):
                    s = stuck[t]
                    sum_load[t] += (ol_s if s else ol_p) * out[t]
                    sum_bound[t] += (b_s if s else b_p) * abs(out[t])
            for j in range(core):
                w_s, w_p = lane_weighted[REGIME_STUCK, j], lane_weighted[REGIME_SLIP, j]
                read = q[j + 1] if has_filter else trial[j + 1]
                for t in range(n_trials):
                    next_sum[t] += (w_s[t] if stuck[t] else w_p[t]) * read[t]
            # the break-away test of a stuck trial reads the second mass and the force
            for j in range(core):
                ox2_s = form.outputs[REGIME_STUCK, OUT_SECOND_POSITION, j]
                ov2_s = form.outputs[REGIME_STUCK, OUT_SECOND_VELOCITY, j]
                of_s = form.outputs[REGIME_STUCK, OUT_DRIVE_FORCE, j]
                out = trial[j + 1]
                for t in range(n_trials):
                    v = out[t] if stuck[t] else 0.0
                    sum_x2[t] += ox2_s * v
                    sum_v2[t] += ov2_s * v
                    sum_force[t] += of_s * v
        # the friction events of this sample (run_trial_modal's tests)
        any_event = False
        if dry:
            for t in range(n_trials):
                s = stuck[t]
                end_drive = sum_force[t] if has_lag else applied[t]
                x1 = y[OUT_MOTOR_POSITION, t] if s else sum_x1[t]
                v1 = 0.0 if s else sum_v1[t]
                f_end = end_drive if n == 1 else kernels.net_force(
                    end_drive, x1, sum_x2[t], v1, sum_v2[t], k_first, c_first, 0.0)
                happens = (abs(f_end) > static) if s else (direction[t] * sum_v1[t] < 0.0)
                event[t] = happens and status[t] == STATUS_OK
                any_event = any_event | event[t]
        # the trials without an event take their step; the others keep their state for
        # the halving search below
        if any_event:
            for t in range(n_trials):
                if event[t]:
                    for j in range(core + 2):
                        trial[j, t] = q[j, t]
        q, trial = trial, q
        for t in range(n_trials):
            if not event[t]:
                s = stuck[t]
                if not s:
                    y[OUT_MOTOR_POSITION, t] = sum_x1[t]
                y[OUT_MOTOR_VELOCITY, t] = 0.0 if s else sum_v1[t]
                y[OUT_SECOND_POSITION, t] = sum_x2[t]
                y[OUT_SECOND_VELOCITY, t] = sum_v2[t]
                y[OUT_DRIVE_FORCE, t] = sum_force[t]
                y[OUT_LOAD_POSITION, t] = sum_load[t]
                bound[t] = sum_bound[t]
                readings[t] = next_sum[t]
                filtered_sum[t] = next_sum[t]
        if any_event:  # the halving search in modes, one trial at a time
            for t in range(n_trials):
                if event[t]:
                    for j in range(core + 2):
                        q_column[j] = q[j, t]
                    for r in range(N_OUTPUTS):
                        y_column[r] = y[r, t]
                    level_rows = weighted_levels[t if has_filter else 0]
                    level_inputs = weighted_inputs[t if has_filter else 0]
                    new_direction, motor_at_rest, filtered_end = _advance_piece_modal(
                        form, q_column, trial_column, y_column, direction[t], applied[t],
                        coulomb, static, levels, n, has_lag, has_filter, k_first, c_first,
                        stack, level_rows, level_inputs, filtered_sum[t])
                    regime = REGIME_STUCK if new_direction == 0 else REGIME_SLIP
                    reading, event_bound = _observe(form, regime, q_column, weighted[t],
                                                    y_column)
                    bound[t] = event_bound
                    if new_direction == 0:
                        y_column[OUT_MOTOR_POSITION] = motor_at_rest
                        y_column[OUT_MOTOR_VELOCITY] = 0.0
                    if has_filter:
                        reading = filtered_end
                    readings[t] = reading
                    filtered_sum[t] = reading
                    direction[t] = new_direction
                    for j in range(core + 2):
                        q[j, t] = q_column[j]
                    for r in range(N_OUTPUTS):
                        y[r, t] = y_column[r]
        # diverged (run_trial_modal's test): the bound from the modes first, the physical
        # state only for a trial whose bound does not clear it
        for t in range(n_trials):
            if not bound[t] <= divergence_margin and status[t] == STATUS_OK:
                regime = REGIME_STUCK if direction[t] == 0 else REGIME_SLIP
                diverged = False
                for i in range(core):
                    acc = 0.0
                    for j in range(core):
                        acc += form.to_state[regime, i, j] * q[j + 1, t]
                    if i < n:
                        acc += origin
                    if not math.isfinite(acc) or abs(acc) > 1e9 * divergence_limit:
                        diverged = True
                    if i < n and abs(acc - start) > divergence_limit:
                        diverged = True
                if diverged:
                    status[t] = STATUS_DIVERGED
                    stop_sample[t] = k
                    running -= 1
    for t in range(n_trials):
        kernels.finish_metrics(metrics[t], period, n_samples, rise_tolerance, cycle_tolerance,
                               last_out_motor[t], dev_out_motor[t], dev_after_motor[t],
                               last_out_load[t], dev_out_load[t], dev_after_load[t],
                               over_motor[t], over_load[t], squared_error[t], max_force[t],
                               stop_sample[t], origin + y[OUT_MOTOR_POSITION, t] - target,
                               origin + y[OUT_LOAD_POSITION, t] - target, supervision[t])


# The modal step's passes, over every trial of the chunk. Each loop reads or writes few
# arrays, so that it is vectorised: one loop writing the step and every sum was not (too
# many arrays for the compiler's overlap checks; measured at N = 20, the step's part of a
# sample went from 65 to 24-27 ns a trial in a standalone copy). Every sum is added in
# the modes' order.
@numba.njit(cache=True, error_model="numpy", nogil=True, fastmath=FASTMATH)
def _step_in_regime(form, regime, q, trial, applied, sliding):
    """trial = the step of every trial from q, all in ``regime`` (one pass a mode)."""
    n_trials = applied.shape[0]
    for j in range(trial.shape[0] - 2):
        a0, f0 = form.inputs[regime, 0, j, 0], form.inputs[regime, 0, j, 1]
        l0, d0, u0 = form.lower[regime, 0, j], form.diagonal[regime, 0, j], \
            form.upper[regime, 0, j]
        below, here, above, out = q[j], q[j + 1], q[j + 2], trial[j + 1]
        for t in range(n_trials):
            out[t] = a0 * applied[t] + f0 * sliding[t] + l0 * below[t] + d0 * here[t] \
                + u0 * above[t]


@numba.njit(cache=True, error_model="numpy", nogil=True, fastmath=FASTMATH)
def _read_motor(form, trial, sum_x1, sum_v1):
    """The motor's position and velocity from the slipping modes (read for slipping
    trials only)."""
    for j in range(trial.shape[0] - 2):
        x0 = form.outputs[REGIME_SLIP, OUT_MOTOR_POSITION, j]
        w0 = form.outputs[REGIME_SLIP, OUT_MOTOR_VELOCITY, j]
        out = trial[j + 1]
        for t in range(sum_x1.shape[0]):
            sum_x1[t] += x0 * out[t]
            sum_v1[t] += w0 * out[t]


@numba.njit(cache=True, error_model="numpy", nogil=True, fastmath=FASTMATH)
def _read_load_and_bound(form, regime, trial, sum_load, sum_bound):
    """The load's position and the divergence bound, every trial in ``regime``."""
    for j in range(trial.shape[0] - 2):
        g0 = form.outputs[regime, OUT_LOAD_POSITION, j]
        b0 = form.divergence_bound[regime, j]
        out = trial[j + 1]
        for t in range(sum_load.shape[0]):
            sum_load[t] += g0 * out[t]
            sum_bound[t] += b0 * abs(out[t])


@numba.njit(cache=True, error_model="numpy", nogil=True, fastmath=FASTMATH)
def _read_weighted(weights, modes, next_sum):
    """The AF law's next readings: each trial's weighted row (``weights (nz, T)``) times
    ``modes`` (the step's end, or its start with filters)."""
    for j in range(weights.shape[0]):
        row, read = weights[j], modes[j + 1]
        for t in range(next_sum.shape[0]):
            next_sum[t] += row[t] * read[t]


@numba.njit(cache=True, error_model="numpy", nogil=True, fastmath=FASTMATH)
def _read_break_away(form, trial, sum_x2, sum_v2, sum_force):
    """What the break-away test reads, every trial stuck: the second mass and the
    drive's force from the stuck modes."""
    for j in range(trial.shape[0] - 2):
        ox2 = form.outputs[REGIME_STUCK, OUT_SECOND_POSITION, j]
        ov2 = form.outputs[REGIME_STUCK, OUT_SECOND_VELOCITY, j]
        of = form.outputs[REGIME_STUCK, OUT_DRIVE_FORCE, j]
        out = trial[j + 1]
        for t in range(sum_x2.shape[0]):
            sum_x2[t] += ox2 * out[t]
            sum_v2[t] += ov2 * out[t]
            sum_force[t] += of * out[t]
