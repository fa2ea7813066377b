"""The documents beside the generated code: the target's README (how to run it on a
machine) and ``export.json`` (every exported number, as data)."""

from __future__ import annotations

import math

from .c_code import HEADER, SOURCE
from .spec import ControllerExport
from .st_code import FILE as ST_FILE

SCHEMA_FILE = "cmmsd_log_schema.json"
SETTINGS_FILE = "cmmsd_session.toml"

# [Hz] the regression's low-pass for sessions learning from this code's logs. The
# encoder's quantisation, differentiated twice for the motor's acceleration, is also in
# the force: the loop feeds it through k1 (25 N per count at 1 kHz with the Section V
# axis's learned gains). Regressor and force then share that noise, and with the session
# default of 100 Hz five trials through files biased m2 upward by +0.8 to +2.3 % (six
# seeds; +1.2 % without any sensor noise, -0.02 % with a 1 nm encoder). At 25 Hz, above
# the flexible mode, with this file's other settings, m2 ended -0.31 to -0.72 %.
SESSION_CUTOFF = 25.0


def session_settings(scenario) -> str:
    """``cmmsd_session.toml``: the settings (a scenario file of kind learn) of a session
    that learns from the logs of a Section V scenario's export: its chain's springs and
    dampers (eq. 6 and the stability check), the exported masses as the prior, the
    scenario's measurement noise and the low-pass of :data:`SESSION_CUTOFF`."""
    from ..io.scenario_files import dumps_toml

    s = scenario
    return dumps_toml({"kind": "learn", "scenario": {
        "log_schema": SCHEMA_FILE, "n_masses": s.chain.n_masses, "friction": True,
        "cutoff": SESSION_CUTOFF, "prior_masses": list(s.initial_masses),
        "prior_std": 100.0, "measurement_std": s.measurement_std,
        "bandwidth": s.bandwidth, "a_max": s.a_max,
        "stiffnesses": list(s.chain.stiffnesses), "dampings": list(s.chain.dampings)}})


def export_document(spec: ControllerExport, target: str, version: str) -> dict:
    """``export.json``: what was exported, with its provenance (schema cmmsd-export/1)."""
    af = spec.acceleration_feedback

    def number(x: float):
        return float(x) if math.isfinite(x) else None  # JSON has no inf: null is "none"

    return {
        "schema": "cmmsd-export/1", "cmmsd_version": version, "target": target,
        "source": spec.source, "precision": spec.precision, "period": spec.period,
        "n_masses": spec.n_masses, "force_limit": number(spec.force_limit),
        "prefix": spec.prefix,
        "supervision": {"start_tolerance": number(spec.supervision.start_tolerance),
                        "hold_samples": spec.supervision.hold_samples,
                        "anti_windup": "conditional integration",
                        "status_bits": {"start_refused": 1, "nonfinite_input": 2,
                                        "fault_latched": 4, "saturated": 8}},
        "acceleration_feedback": {"masses": list(af.masses),
                                  "derivative_gain": af.derivative_gain,
                                  "proportional_gain": af.proportional_gain},
        "friction_feedforward": None if spec.friction_feedforward is None else {
            "viscous": spec.friction_feedforward.viscous,
            "coulomb": spec.friction_feedforward.coulomb,
            "offset": spec.friction_feedforward.offset,
            "law": "b v^d(t_k) + c sign(v^d(t_k)) + f_0, added to the acceleration "
                   "feedback's command before the clip"},
        "cascades": [{"name": c.name, "description": c.description,
                      "position_gain": c.controller.position_gain,
                      "velocity_gain": c.controller.velocity_gain,
                      "integral_time": c.controller.integral_time,
                      "velocity_feedforward": c.controller.velocity_feedforward,
                      "acceleration_feedforward": c.controller.acceleration_feedforward,
                      "velocity_filter": c.controller.velocity_filter}
                     for c in spec.cascades],
        "move": {"description": spec.move_description, "duration": spec.move.duration,
                 "samples": spec.move_samples,
                 "segments": {"columns": ["start", "p0", "v0", "a0", "jerk"],
                              "rows": spec.segments.tolist()}},
        "provenance": {key: value for key, value in spec.provenance},
        "notes": list(spec.notes),
    }


def target_readme(spec: ControllerExport, target: str, version: str,
                  settings_file: bool = False) -> str:
    """How to run the exported code on a machine, and what remains for the user;
    ``settings_file``: the export holds :data:`SETTINGS_FILE`."""
    n = spec.n_masses
    af = spec.acceleration_feedback
    notes = "".join(f"> **Note.** {note}\n\n" for note in spec.notes)
    if target == "c":
        files = (f"- `{HEADER}`, `{SOURCE}`: the move, the controllers, the logger (C99; "
                 "no allocation, no globals but constant tables, no recursion; `math.h` "
                 "for the logger's number formatting and `stddef.h` for `NULL` only; no "
                 "MISRA C:2012 required-rule finding of cppcheck's addon, the advisory "
                 "ones listed in cmmsd's docs/export.md).\n")
        calling = f"""```c
#include "{HEADER}"

static cmmsd_af_state state;
static cmmsd_reference reference;
static cmmsd_move_clock clock;

int on_start_of_move(void)        /* before the first sample; 0: started */
{{
    cmmsd_move_clock_start(&clock);
    cmmsd_move_reference(0, &reference);
    /* the start check: refused (CMMSD_STATUS_START_REFUSED, 0 N) unless the encoder
     * reads within the exported start tolerance of the move's start */
    return cmmsd_af_init(&state, &CMMSD_AF_LEARNED, read_encoder_m(), reference.position);
}}

void every_sample(void)           /* called every Ts = {spec.period!r} s */
{{
    cmmsd_real accelerometers[CMMSD_ACCELEROMETER_SLOTS];
    cmmsd_real encoder, force;
    cmmsd_move_clock_next(&clock, &reference);     /* x^d(t_k); k saturates: no wrap */
    encoder = read_encoder_m();                    /* sample everything at t_k */
    read_accelerometers_m_s2(accelerometers);      /* masses 2..N */
    force = cmmsd_af_step(&state, &CMMSD_AF_LEARNED, &reference, encoder, accelerometers);
    write_force_command_n(force);                  /* finite, held until t_k+1 */
    if (state.status & CMMSD_STATUS_FAULT_LATCHED) {{
        report_fault(state.status);                /* non-finite inputs: 0 N */
    }}
}}
```

`clock.done` is 1 once the move has ended (the reference rests at the target). The
supervision (start check, non-finite inputs held for at most `hold_samples` samples
and never passed to the output, then 0 N and a latched fault; anti-windup in the
cascades) is what `cmmsd.simulate(supervision=...)` models, bit for bit.

The cascade baselines run the same way with `cmmsd_cascade_state`,
`cmmsd_cascade_init` and `cmmsd_cascade_step(&state, &CMMSD_CASCADE_PI_VFF, ...)`.

**Compile** with `-std=c99` and without value-changing optimisations (no `-ffast-math`;
`-ffp-contract=off` if you use GNU C mode): then, in double precision, every command
is the simulator's to the last bit (tested in the loop). `-DCMMSD_REAL=float` builds the
single-precision variant (for an FPU without doubles); its measured deviation is in
cmmsd's README.

**Log a trial** with `cmmsd_log_header` and `cmmsd_log_row` (one call per sample, into a
buffer of `CMMSD_LOG_ROW_CAPACITY` bytes; the text is the file's content: write it to
storage as your platform does).
"""
    else:
        files = (f"- `{ST_FILE}`: `FB_JerkLimitedMove`, `FB_MovePlanner`, "
                 "`FB_AccelerationFeedback`, `FB_Cascade`, `FB_TrialLog` (IEC 61131-3 "
                 "Structured Text, LREAL), and each as a TwinCAT 3 `.TcPOU` file.\n")
        calling = f"""```
PROGRAM Axis
VAR
    Move : FB_JerkLimitedMove;
    Servo : FB_AccelerationFeedback;
    StartMove : BOOL;  (* TRUE from the cycle the move begins *)
    TaskCycleS : LREAL;  (* the task's cycle time [s], as the runtime reports it *)
END_VAR
(* a task of cycle time Ts = {spec.period!r} s *)
Move(Start := StartMove);  (* its own sample count, saturating at the end: Done *)
Servo(Reset := StartMove, ReferencePosition := Move.Position,
      ReferenceAcceleration := Move.Acceleration, MoveVelocity := Move.Velocity,
      TaskCycle := TaskCycleS,  (* the task's cycle time [s] from the runtime: checked *)
      Encoder := EncoderM{
      ", Accelerometers := AccelerometersM" if n > 1 else ""});
ForceCommandN := Servo.Force;  (* finite; Servo.Status: 1 start refused, 4 fault, 16 cycle *)
END_PROGRAM
```

`Start` and `Reset` act on their rising edges: held TRUE they do nothing more.

The gains are `VAR_INPUT`s with the learned values as defaults: a new export changes the
defaults; a running program may also set them, and the block takes them at standstill
(`ChangeRefused` while the reference moves; `ChangeWhileMoving := TRUE` takes them at
once; the cascade's change is bumpless). `FB_Cascade` is the baseline, with the same
inputs but the accelerometers and the friction feed-forward, and `ParameterSet` 1..n to
choose an exported baseline.

**Log a trial** with `FB_TrialLog`: write its `IdentityLine` and `ColumnLine` once,
then its `Row` every cycle (each ends with its line feed; the file writing is the PLC's,
e.g. TwinCAT's `FB_FilePuts` into a buffer flushed outside the task). `Sample` is the
trial's own count k (the time column is k Ts). The lines are the C logger's, character
for character, in the columns of `{SCHEMA_FILE}` (`t,encoder,force,reference,
accelerometer_2..`) with 17 significant digits, so that `cmmsd learn` reads them and
checks the export they came from.
"""
    if settings_file:
        create = (f"`cmmsd learn SESSION LOG --settings {SETTINGS_FILE}` (written here: "
                  "this axis's springs and dampers, the exported masses as the prior, the "
                  f"schema, and a {SESSION_CUTOFF:g} Hz low-pass)")
        why = (f"\n  Why the {SESSION_CUTOFF:g} Hz low-pass: the encoder's quantisation, "
               "differentiated twice for the motor's acceleration, is also in the force "
               "(the loop feeds it through k_1), so a regression that keeps it (the session "
               "default of 100 Hz) biases m_2 upward, more with every trial of a learned "
               "controller (+0.8 to +2.3 % after five trials through files on the Section "
               "V axis, six seeds; +1.2 % with no sensor noise at all, -0.02 % with a 1 nm "
               f"encoder). At {SESSION_CUTOFF:g} Hz, above the axis's flexible mode, with "
               "this file's other settings, the same five trials left m_2 between -0.31 "
               "and -0.72 % of the axis's, m_1 within 0.17 %.\n")
    else:
        create, why = f"`--schema {SCHEMA_FILE}`", ""
    settings_line = (f"- `{SETTINGS_FILE}`: the settings of a session that learns from "
                     "these logs.\n") if settings_file else ""
    return f"""# The learned controller, exported for a machine ({target.upper()})

Generated by cmmsd {version} (`cmmsd export`) from {spec.source}. Do not edit the code:
export again when the session has learned more.

{notes}## What is here

{files}- `{SCHEMA_FILE}`: the schema `cmmsd learn --schema` reads the trial logs with.
{settings_line}- `export.json`: every exported number and where it came from.

## The controller

Acceleration feedback (eq. 2), for a chain of N = {n} masses:
`u = m_1 a^d + k_1 (v^d - v) + k_2 (x^d - x) + sum_(i>=2) m_i a_i`, clipped to
+-{spec.force_limit:g} N, with masses {list(af.masses)} kg, k_1 = {af.derivative_gain:.6g} N s/m,
k_2 = {af.proportional_gain:.6g} N/m. `v` and `v^d` are the backward differences of the
encoder and of the reference over one sample. The move: {spec.move_description}.

## Calling it every Ts

{calling}
## When to measure what, signs and units

- SI units throughout: m, m/s, m/s^2, N, kg, s. The encoder in metres at the motor.
- Sample the encoder and the accelerometers of masses 2..N at the same instant t_k,
  compute, and apply the force from then until t_k+1 (zero-order hold). A drive that
  applies it one sample later (computation delay) is what cmmsd's realistic drive
  simulates; the loop's margins were checked for the drive named in the header.
- Positive force pushes the motor towards larger encoder readings; an accelerometer
  reads positive when its mass accelerates that way. Check both signs on the machine
  before closing the loop (a wrong sign is positive feedback).
- The logged force is the motor force of each sample as the drive reports it (from the
  current), not the command.

## What remains for you

- The drive's I/O: reading the encoder and accelerometers, writing the force command,
  in the units above.
- The real-time scheduling: calling the step exactly every Ts, with a bounded
  execution time (the step's cost is in cmmsd's BENCHMARKS.md).
- Safety: limits, enable and stop logic, watchdogs. The exported clip is the only
  limit the code applies.
- Storage of the logs, and running `cmmsd learn SESSION LOG` then `cmmsd export` again
  after each trial. A session reads logs with the schema it was created with: create it
  with {create}, or change an existing one's once with
  `cmmsd learn SESSION LOG --schema {SCHEMA_FILE} --reconfigure`.
{why}"""
