"""The verification kit that travels with an export (issue 22, item 4): reference
vectors from ``cmmsd.simulate`` and a self-test in C that replays them on the target.

For every exported controller, one closed-loop trial of the simulator on the exported
plant records what the controller read at every sample (encoder, accelerometers; one
encoder frame lost on purpose, so that the supervision's hold is replayed too) and the
command it gave. ``cmmsd_selftest.c`` feeds the recorded readings to the generated
step, sample by sample, and compares each command with the recorded one:

- double (``CMMSD_REAL=double``): every command within 1e-12 of the trial's peak
  command, and the number of commands that are not the simulator's bit for bit (0
  unless the compiler contracted floating operations into FMA or reordered them);
- float: within the bound of :func:`float_bound`, an error model of the replay.

The float error model (``eps = 2^-24``, the unit roundoff of binary32): an encoder
reading reaches the code rounded by at most ``eps X`` (``X`` the largest position of
the trial, its stroke from 0), the reference by at most ``eps (4 X + 2 V T)`` (its
polynomial, and ``t_k`` rounded, drifting at velocity ``V`` over the trial's ``T``);
``2 dx`` is the sum of the two, and a backward difference of each over ``Ts`` is off by
at most twice its rounding over ``Ts``, ``4 dx / Ts`` for the pair. Acceleration feedback: ``du <= 2 k_2 dx + 4 k_1 dx / Ts +
6 eps (|u|max + m_1 A + sum_i m_i |a_i|max)``. A cascade: ``de <= 2 k_p dx + 4 dx / Ts
+ 4 eps |e|max`` on its velocity error; its integral sums backward differences whose
rounding errors telescope, so after n samples its error is at most ``dI = (6 + 8 /
alpha) dx + 2 k_p n Ts dx + n eps (|I|max + Ts |e|max)`` (``alpha`` the velocity
filter's coefficient), and ``du <= K_v de + (K_v / T_i) dI + 6 eps (|u|max + m_ff A)``;
``|e|max`` and ``|I|max`` are the trial's, replayed in double. Worst cases, summed: the measured deviations lie well inside
(tested on the host's float build and under QEMU on a Cortex-M4F).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..control import AccelerationFeedback, CascadeController
from .c_code import c_real, prefixed
from .spec import ControllerExport

SOURCE = "cmmsd_selftest.c"
DOUBLE_TOLERANCE = 1e-12  # relative to the trial's peak command
EPS_FLOAT = 2.0 ** -24
DROPOUT_SAMPLE = 400  # one encoder frame lost in every vector (the hold is replayed)


@dataclass(frozen=True)
class Vector:
    """One controller's recorded closed-loop trial: ``encoder (n,)``, ``accelerometers
    (n, N-1)``, ``command (n,)`` [m, m/s^2, N] and the float bound [N]."""

    name: str
    encoder: np.ndarray
    accelerometers: np.ndarray
    command: np.ndarray
    float_bound: float


def float_bound(law, trial, command: np.ndarray, period: float, v_max: float,
                friction_feedforward=None) -> float:
    """The float error model of the module's text, for one recorded trial [N]; with the
    acceleration feedback's ``friction_feedforward`` (b, c, f_0): its terms' rounding,
    b times the reference velocity's, and ``2 |c|`` where the velocity's sign near zero can
    differ between float and double."""
    eps = EPS_FLOAT
    n = command.shape[0]
    finite = np.isfinite(trial.encoder[:n])
    positions = np.concatenate([np.abs(trial.encoder[:n][finite]),
                                np.abs(trial.reference_position[:n])])
    x_max = float(np.max(positions))
    drift = 2.0 * v_max * n * period
    dx_encoder = eps * x_max  # a reading rounded to float
    dx_reference = eps * (4.0 * x_max + drift)  # the polynomial of a rounded t_k
    dx = 0.5 * (dx_encoder + dx_reference)  # so that 2 dx is one of each
    a_ref = float(np.max(np.abs(trial.reference_acceleration[:n])))
    u_max = float(np.max(np.abs(command)))
    if isinstance(law, AccelerationFeedback):
        accelerometer_terms = sum(
            m * float(np.max(np.abs(trial.accelerometers[:n, i]))) for i, m in
            enumerate(law.masses[1:]))
        bound = (2.0 * law.proportional_gain * dx + 4.0 * law.derivative_gain * dx / period
                 + 6.0 * eps * (u_max + law.masses[0] * a_ref + accelerometer_terms))
        if friction_feedforward is not None:
            b, c, f0 = (abs(friction_feedforward.viscous), abs(friction_feedforward.coulomb),
                        abs(friction_feedforward.offset))
            v_ref = float(np.max(np.abs(trial.reference_velocity[:n])))
            dv = eps * (4.0 * v_ref + 2.0 * a_ref * n * period)
            bound += 6.0 * eps * (b * v_ref + c + f0) + b * dv + 2.0 * c
        return bound
    p = law.kernel_parameters()
    kp, kv, ki, mff = p[0], p[1], p[2], p[4]
    alpha = law.filter_coefficient(period)
    error_max, integral_max = _cascade_magnitudes(law, trial, n, period)
    de = 2.0 * kp * dx + 4.0 * dx / period + 4.0 * eps * error_max
    # the integral of the velocity error sums backward differences, whose rounding
    # errors telescope (the filtered ones within 2 / alpha samples of theirs): what
    # accumulates over the n samples is the position term's and the sum's own rounding
    d_integral = (6.0 + 8.0 / alpha) * dx + 2.0 * kp * n * period * dx \
        + n * eps * (integral_max + period * error_max)
    return kv * de + ki * d_integral + 6.0 * eps * (u_max + mff * a_ref)


def _cascade_magnitudes(law, trial, n: int, period: float) -> tuple[float, float]:
    """The largest velocity error [m/s] and integral [m] of the cascade over the
    recorded readings, replayed in double (for the error model's sizes only)."""
    p = law.kernel_parameters()
    alpha = law.filter_coefficient(period)
    encoder, reference = trial.encoder[:n], trial.reference_position[:n]
    previous_encoder, previous_reference = encoder[0], reference[0]
    filtered = integral = 0.0
    error_max = integral_max = 0.0
    missed = 0
    for k in range(n):
        if not np.isfinite(encoder[k]):
            missed += 1
            continue
        elapsed = period * (1.0 + missed)
        velocity = (encoder[k] - previous_encoder) / elapsed
        reference_velocity = (reference[k] - previous_reference) / elapsed
        filtered += alpha * (velocity - filtered)
        error = p[0] * (reference[k] - encoder[k]) + p[3] * reference_velocity - filtered
        integral += error * period
        error_max, integral_max = max(error_max, abs(error)), max(integral_max, abs(integral))
        previous_encoder, previous_reference, missed = encoder[k], reference[k], 0
    return error_max, integral_max


def reference_vectors(spec: ControllerExport, chain, *, friction, sensors, actuator,
                      seed: int = 0, n_samples: int | None = None) -> list[Vector]:
    """One recorded closed-loop trial per exported controller on ``chain`` (the plant
    the export was tuned for) through ``actuator`` (its force limit the export's),
    under the export's supervision, with the encoder frame of :data:`DROPOUT_SAMPLE`
    lost; ``move_samples + 500`` samples unless ``n_samples``."""
    import dataclasses

    from ..control.friction_feedforward import reference_velocities
    from ..sim import simulate

    # the code clips at the export's limit: the recorded trial does too
    actuator = dataclasses.replace(actuator, force_limit=spec.force_limit)
    n = n_samples or spec.move_samples + 500
    dropout = np.zeros(n, dtype=bool)
    if n > DROPOUT_SAMPLE:
        dropout[DROPOUT_SAMPLE] = True
    laws: list[tuple[str, AccelerationFeedback | CascadeController]] = [
        ("af", spec.acceleration_feedback)]
    laws += [(c.name, c.controller) for c in spec.cascades]
    delay = 1 if actuator.computation_delay else 0
    vectors = []
    ff = spec.friction_feedforward
    for name, law in laws:
        # the acceleration feedback's learned friction feed-forward, as the code adds it
        feedforward = ff.force(reference_velocities(spec.segments, n, spec.period)) \
            if name == "af" and ff is not None else None
        trial = simulate(chain, law, spec.move, n, period=spec.period, friction=friction,
                         sensors=sensors, actuator=actuator, rng=np.random.default_rng(seed),
                         supervision=spec.supervision, encoder_dropout=dropout,
                         feedforward=feedforward)
        # with a computation delay the command of sample k is applied at k + 1
        command = np.ascontiguousarray(trial.force[delay:])
        m = command.shape[0]
        base = spec.move.move if hasattr(spec.move, "move") else spec.move
        vectors.append(Vector(name, np.ascontiguousarray(trial.encoder[:m]),
                              np.ascontiguousarray(trial.accelerometers[:m]), command,
                              float_bound(law, trial, command, spec.period, base.v_max,
                                          ff if name == "af" else None)))
    return vectors


def _array(values) -> str:
    items = []
    for v in np.ravel(values):
        items.append("NAN" if np.isnan(v) else c_real(float(v)))
    lines = [", ".join(items[i:i + 4]) for i in range(0, len(items), 4)]
    return "{\n    " + ",\n    ".join(lines) + "\n}"


def generate_selftest(spec: ControllerExport, vectors: list[Vector], version: str) -> str:
    """``cmmsd_selftest.c``: the vectors and ``cmmsd_selftest()``; with
    ``-DCMMSD_SELFTEST_MAIN`` a ``main`` that prints one line per controller."""
    n = spec.n_masses
    slots = max(n - 1, 1)
    blocks, table = [], []
    for index, vector in enumerate(vectors):
        m = vector.command.shape[0]
        acc = vector.accelerometers if n > 1 else np.zeros((m, 1))
        blocks.append(
            f"static const double VECTOR_{index}_ENCODER[{m}] = {_array(vector.encoder)};\n"
            f"static const double VECTOR_{index}_ACCELEROMETERS[{m * slots}] = "
            f"{_array(acc)};\n"
            f"static const double VECTOR_{index}_COMMAND[{m}] = {_array(vector.command)};\n")
        if vector.name == "af":
            params = "&CMMSD_AF_LEARNED"
        else:
            identifier = vector.name.replace("-", "_").upper()
            params = f"&CMMSD_CASCADE_{identifier}"
        table.append(f'    {{"{vector.name}", {index}, {m}L, VECTOR_{index}_ENCODER, '
                     f"VECTOR_{index}_ACCELEROMETERS, VECTOR_{index}_COMMAND, "
                     f"{'0' if vector.name == 'af' else '1'}, "
                     f"{'(const void *)' + params}, {c_real(vector.float_bound)}}}")
    text = f"""/* Generated by cmmsd {version} (`cmmsd export`): the verification kit.
 *
 * Reference vectors: for every exported controller, one closed-loop trial of
 * cmmsd.simulate on the exported plant, under the export's supervision, with one
 * encoder frame lost at sample {DROPOUT_SAMPLE}: what the controller read at every sample
 * and the command it gave. cmmsd_selftest() replays them through the generated step
 * and reports, per controller, the worst deviation against the stated tolerance:
 * double: 1e-12 of the peak command, and the count of commands that are not the
 * simulator's bit for bit (non-zero: the compiler contracted or reordered floating
 * operations; compile with -ffp-contract=off); float: the error model's bound
 * (cmmsd.export.selftest, docs/export.md).
 *
 * Build the test on the target with the controller, e.g.
 *   cc -std=c99 -DCMMSD_SELFTEST_MAIN cmmsd_controller.c cmmsd_selftest.c -lm
 */
#include <math.h>
#ifdef CMMSD_SELFTEST_MAIN
#include <stdio.h>
#endif

#include "cmmsd_controller.h"

#if defined(__FAST_MATH__)
#error "cmmsd: -ffast-math breaks the supervision (isfinite) and the stated equality"
#endif

typedef struct {{
    const char *name;
    int index;
    long samples;
    const double *encoder;
    const double *accelerometers;
    const double *command;
    int cascade;
    const void *params;
    double float_bound;
}} cmmsd_selftest_vector;

{"".join(blocks)}
static const cmmsd_selftest_vector CMMSD_SELFTEST_VECTORS[{len(vectors)}] = {{
{",".join(chr(10) + line for line in table).lstrip(chr(10))}
}};

#define CMMSD_SELFTEST_COUNT {len(vectors)}

typedef struct {{
    const char *name;
    double worst;      /* [N] */
    double peak;       /* [N] */
    double tolerance;  /* [N] */
    long inexact;      /* commands not the simulator's bit for bit */
    int passed;
}} cmmsd_selftest_result;

/* Replay vector i; returns 1 when it passes. */
int cmmsd_selftest_one(int i, cmmsd_selftest_result *result);
/* Replay every vector; returns the number that failed (0: passed). */
int cmmsd_selftest(cmmsd_selftest_result results[CMMSD_SELFTEST_COUNT]);

int cmmsd_selftest_one(int i, cmmsd_selftest_result *result)
{{
    const cmmsd_selftest_vector *v = &CMMSD_SELFTEST_VECTORS[i];
    cmmsd_move_clock clock;
    cmmsd_reference reference;
    cmmsd_af_state af;
    cmmsd_cascade_state cascade;
    cmmsd_real accelerometers[CMMSD_ACCELEROMETER_SLOTS];
    double worst = 0.0, peak = 0.0;
    long k, inexact = 0;
    int j;
    cmmsd_move_clock_start(&clock);
    cmmsd_move_reference(0, &reference);
    if (v->cascade) {{
        (void)cmmsd_cascade_init(&cascade, (const cmmsd_cascade_params *)v->params,
                                 (cmmsd_real)v->encoder[0], reference.position);
    }} else {{
        (void)cmmsd_af_init(&af, (const cmmsd_af_params *)v->params,
                            (cmmsd_real)v->encoder[0], reference.position);
    }}
    for (k = 0; k < v->samples; ++k) {{
        double command, deviation;
        cmmsd_move_clock_next(&clock, &reference);
        for (j = 0; j < CMMSD_ACCELEROMETER_SLOTS; ++j) {{
            accelerometers[j] = (cmmsd_real)v->accelerometers[k * CMMSD_ACCELEROMETER_SLOTS + j];
        }}
        if (v->cascade) {{
            command = (double)cmmsd_cascade_step(&cascade,
                                                 (const cmmsd_cascade_params *)v->params,
                                                 &reference, (cmmsd_real)v->encoder[k]);
        }} else {{
            command = (double)cmmsd_af_step(&af, (const cmmsd_af_params *)v->params,
                                            &reference, (cmmsd_real)v->encoder[k],
                                            accelerometers);
        }}
        deviation = command - v->command[k];
        deviation = deviation < 0 ? -deviation : deviation;
        if (!(deviation <= worst)) {{
            worst = deviation;  /* a NaN command is the worst there is */
        }}
        if (command != v->command[k]) {{
            ++inexact;
        }}
        if (fabs(v->command[k]) > peak) {{
            peak = fabs(v->command[k]);
        }}
    }}
    result->name = v->name;
    result->worst = worst;
    result->peak = peak;
    result->tolerance = sizeof(cmmsd_real) < sizeof(double) ? v->float_bound
        : {c_real(DOUBLE_TOLERANCE)} * peak;
    result->inexact = inexact;
    result->passed = worst <= result->tolerance;
    return result->passed;
}}

int cmmsd_selftest(cmmsd_selftest_result results[CMMSD_SELFTEST_COUNT])
{{
    int i, failed = 0;
    for (i = 0; i < CMMSD_SELFTEST_COUNT; ++i) {{
        failed += cmmsd_selftest_one(i, &results[i]) ? 0 : 1;
    }}
    return failed;
}}

#ifdef CMMSD_SELFTEST_MAIN
int main(void)
{{
    cmmsd_selftest_result results[CMMSD_SELFTEST_COUNT];
    int i, failed = cmmsd_selftest(results);
    for (i = 0; i < CMMSD_SELFTEST_COUNT; ++i) {{
        printf("cmmsd selftest %s (%s): worst %.3e N of peak %.3e N, tolerance %.3e N, "
               "%ld not bit-exact: %s\\n", results[i].name,
               sizeof(cmmsd_real) < sizeof(double) ? "float" : "double", results[i].worst,
               results[i].peak, results[i].tolerance, results[i].inexact,
               results[i].passed ? "PASS" : "FAIL");
    }}
    printf("cmmsd selftest: %d of %d failed\\n", failed, CMMSD_SELFTEST_COUNT);
    return failed;
}}
#endif
"""
    return prefixed(text, spec.prefix)
