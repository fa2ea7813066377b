"""The behaviours of drive code, in the simulator and in the exported code alike
(issue 22, item 2): the start check, anti-windup, non-finite inputs held and never
passed to the output, a latched fault, a move counter that saturates; symbol prefixes
so that several axes link into one program.

Every behaviour is checked twice: on ``cmmsd.simulate`` (its claim, measured) and on
the compiled C in the loop, which must give the simulator's numbers bit for bit in
double precision."""

from __future__ import annotations

import dataclasses
import math
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from cmmsd import plan_move, simulate
from cmmsd.control import Supervision
from cmmsd.control.supervision import (FAULT_LATCHED, NONFINITE_INPUT, SATURATED,
                                       START_REFUSED, status_names)
from cmmsd.errors import ControlError
from cmmsd.experiments import PaperScenario
from cmmsd.export import ExportError, export_from_paper_scenario
from cmmsd.export.c_code import generate_c
from cmmsd.export.sil import CompiledController, compile_c, find_compiler, run_in_the_loop
from cmmsd.export.st_code import block_names, generate_st
from cmmsd.sim import TrialSpec, simulate_batch
from cmmsd.sim.stepper import PlantStepper

from .test_export import SIGNALS, needs_compiler, write_c

SCENARIO = PaperScenario()
OFFSET = 0.3  # [m]: the start the audit tried (on_start_of_move() called at the target)
SETTLE_WITHIN = 2.0  # [s], the bound for a controller that starts from there


@pytest.fixture(scope="module")
def spec():
    return export_from_paper_scenario(SCENARIO, "built-in paper-axis")


def laws(spec):
    yield "af", spec.acceleration_feedback
    for cascade in spec.cascades:
        yield cascade.name, cascade.controller


def offset_state(offset: float = OFFSET) -> np.ndarray:
    n = SCENARIO.chain.n_masses
    return np.concatenate([np.full(n, offset), np.zeros(n)])


def run(law, n_samples=None, **kwargs):
    s = SCENARIO
    return simulate(s.chain, law, kwargs.pop("move"), n_samples or s.n_samples,
                    period=s.period, friction=s.friction, sensors=s.sensors, actuator=s.drive,
                    rng=np.random.default_rng(4), **kwargs)


def settling_time(trial, tolerance: float = 1e-3) -> float:
    """The last time [s] the load is outside ``tolerance`` of the target."""
    target = trial.reference_position[-1]
    outside = np.nonzero(np.abs(trial.positions[:, -1] - target) > tolerance)[0]
    return 0.0 if outside.size == 0 else (outside[-1] + 1) * trial.period


def test_supervision_refuses_bad_parameters():
    for tolerance in (0.0, -1.0, math.nan, "1", True):
        with pytest.raises(ControlError, match="start_tolerance"):
            Supervision(start_tolerance=tolerance)
    for hold in (-1, 1.5, True, 10**7):
        with pytest.raises(ControlError, match="hold_samples"):
            Supervision(hold_samples=hold)
    assert status_names(START_REFUSED | SATURATED) == ("start_refused", "saturated")


def test_from_an_offset_start_every_controller_refuses_or_settles(spec):
    """With the export's supervision (0.1 mm start check) every controller refuses the
    move from 0.3 m away, commanding 0 N; without the check (inf), every cascade settles
    within 2 s thanks to the conditional integral, and acceleration feedback, which has
    no integral to wind up, is the one that must be refused."""
    drive_rules = spec.supervision
    assert drive_rules.start_tolerance == 1e-4
    for name, law in laws(spec):
        refused = run(law, move=spec.move, initial_state=offset_state(),
                      supervision=drive_rules)
        assert int(refused.metrics["supervision"]) & START_REFUSED, name
        assert np.all(refused.force == 0.0), name
    for name, law in laws(spec):
        if name == "af":
            continue
        trial = run(law, 6000, move=spec.move, initial_state=offset_state())
        assert int(trial.metrics["supervision"]) & SATURATED, name  # the limit was reached
        assert settling_time(trial) <= SETTLE_WITHIN, (name, settling_time(trial))


def test_within_the_start_tolerance_the_controller_starts(spec):
    for name, law in laws(spec):
        trial = run(law, move=spec.move, initial_state=offset_state(0.5e-4),
                    supervision=spec.supervision)
        assert not int(trial.metrics["supervision"]) & START_REFUSED, name
        assert np.max(np.abs(trial.force)) > 0.0


def test_a_lost_encoder_frame_holds_the_command_and_never_reaches_the_output(spec):
    for name, law in laws(spec):
        clean = run(law, move=spec.move)
        dropout = np.zeros(SCENARIO.n_samples, dtype=bool)
        dropout[700] = True
        trial = run(law, move=spec.move, encoder_dropout=dropout)
        assert np.all(np.isfinite(trial.force)), name
        status = int(trial.metrics["supervision"])
        assert status & NONFINITE_INPUT and not status & FAULT_LATCHED, name
        # the realistic drive delays the command by one sample: held at 701
        assert trial.force[701] == trial.force[700], name
        # one lost sample, then the loop goes on: the move is made as without it
        assert np.max(np.abs(trial.positions - clean.positions)) < 1e-4, name


def test_more_lost_frames_than_the_hold_latch_a_fault_and_zero_force(spec):
    rules = Supervision(hold_samples=3)
    dropout = np.zeros(SCENARIO.n_samples, dtype=bool)
    dropout[500:504] = True  # four in a row: one over the hold
    for name, law in laws(spec):
        trial = run(law, move=spec.move, encoder_dropout=dropout, supervision=rules)
        status = int(trial.metrics["supervision"])
        assert status & FAULT_LATCHED, name
        assert np.all(trial.force[505:] == 0.0), name  # latched: 0 N to the end
        assert np.all(np.isfinite(trial.force))


def test_a_batch_applies_the_same_supervision_as_simulate(spec):
    """Offset starts and saturation in the lockstep, one-by-one and modal batches: the
    metrics, the supervision bits included, are simulate's."""
    s = SCENARIO
    rules = Supervision(start_tolerance=0.01)
    for name, law in laws(spec):
        offsets = (0.0, 0.005, 0.3)
        specs = [TrialSpec(s.chain, law, spec.move, s.friction, offset_state(o))
                 for o in offsets]
        expected = [simulate(s.chain, law, spec.move, 3000, period=s.period,
                             friction=s.friction, actuator=s.drive, initial_state=z0,
                             supervision=rules).metrics
                    for z0 in (offset_state(o) for o in offsets)]
        for options in ({"lockstep": True}, {"lockstep": False}):
            batch = simulate_batch(specs, 3000, seeds=np.random.SeedSequence(0),
                                   period=s.period, actuator=s.drive, supervision=rules,
                                   step="dense", **options)
            for i, metrics in enumerate(expected):
                for key, value in metrics.items():
                    assert batch.metrics[key][i] == value, (name, options, i, key)
        statuses = [int(m["supervision"]) for m in expected]
        assert statuses[2] & START_REFUSED and not statuses[1] & START_REFUSED
        modal = simulate_batch(specs, 3000, seeds=np.random.SeedSequence(0),
                               period=s.period, actuator=s.drive, supervision=rules,
                               step="modal")
        assert [int(v) for v in modal.metrics["supervision"]] == statuses, name


# --- the same behaviours in the compiled C, bit for bit --------------------------------

@pytest.fixture(scope="module")
def compiled(tmp_path_factory, spec):
    if find_compiler() is None:
        pytest.skip("no C compiler")
    folder = write_c(tmp_path_factory.mktemp("supervised-c"), dataclasses.replace(
        spec, supervision=Supervision(start_tolerance=1e-4, hold_samples=3)))
    return CompiledController.build(folder, "double")


def sil(compiled, law_name, initial_state=None, dropout=None):
    s = SCENARIO
    plant = PlantStepper(s.chain, compiled.segments, s.n_samples, period=s.period,
                         friction=s.friction, sensors=s.sensors, actuator=s.drive,
                         rng=np.random.default_rng(4), initial_state=initial_state)
    return run_in_the_loop(compiled, plant, controller=law_name, encoder_dropout=dropout)


@needs_compiler
@pytest.mark.parametrize("case", ["offset", "within", "dropout", "latched"])
def test_the_compiled_supervision_is_the_simulated_one(spec, compiled, case):
    rules = Supervision(start_tolerance=1e-4, hold_samples=3)
    dropout = None
    z0 = None
    if case == "offset":
        z0 = offset_state()
    elif case == "within":
        z0 = offset_state(0.8e-4)
    else:
        dropout = np.zeros(SCENARIO.n_samples, dtype=bool)
        dropout[[300, 900, 901]] = True
        if case == "latched":
            dropout[1200:1210] = True
    for name, law in laws(spec):
        expected = run(law, move=spec.move, initial_state=z0, supervision=rules,
                       encoder_dropout=dropout)
        got = sil(compiled, name, z0, dropout)
        for signal in ("positions", "velocities", "force", "motor_force"):
            assert np.array_equal(getattr(got, signal), getattr(expected, signal)), \
                (case, name, signal)
        assert got.metrics["supervision"] == expected.metrics["supervision"], (case, name)
        assert np.all(np.isfinite(got.force))


def build_program(tmp_path: Path, sources: list[Path], main: str, *extra: str) -> str:
    compiler = find_compiler()
    (tmp_path / "main.c").write_text(main)
    exe = tmp_path / "program"
    command = [compiler, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2",
               *extra, "-o", str(exe), str(tmp_path / "main.c"), *map(str, sources), "-lm"]
    subprocess.run(command, check=True, capture_output=True, text=True)
    return subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout


@needs_compiler
def test_the_move_counter_saturates_and_never_wraps(tmp_path, spec):
    folder = write_c(tmp_path / "c", spec)
    out = build_program(tmp_path, [folder / "cmmsd_controller.c"], r'''
#include <limits.h>
#include <stdio.h>
#include "cmmsd_controller.h"
int main(void)
{
    cmmsd_move_clock clock;
    cmmsd_reference r, end, far, before;
    long i;
    cmmsd_move_clock_start(&clock);
    for (i = 0; i < CMMSD_MOVE_SAMPLES + 100000L; ++i) {
        cmmsd_move_clock_next(&clock, &r);
    }
    cmmsd_move_reference(CMMSD_MOVE_SAMPLES, &end);
    cmmsd_move_reference(LONG_MAX, &far);
    cmmsd_move_reference(LONG_MIN, &before);
    printf("%ld %d %a %a %a %a %a\n", clock.k, clock.done, r.position, end.position,
           far.position, far.velocity, before.position);
    return 0;
}
''', f"-I{folder}")
    k, done, position, end, far, far_velocity, before = out.split()
    assert int(k) == spec.move_samples and int(done) == 1
    target, start = spec.segments[-1, 1], spec.segments[0, 1]
    assert float.fromhex(position) == float.fromhex(end) == float.fromhex(far) == target
    assert float.fromhex(far_velocity) == 0.0 and float.fromhex(before) == start


@needs_compiler
@pytest.mark.skipif(shutil.which("nm") is None, reason="no nm (binutils) on this machine")
def test_three_prefixed_axes_link_into_one_program(tmp_path, spec):
    """Three exports (a forward move, its return, another axis with other masses), each
    with its own prefix, compiled and linked into one program that runs each axis's
    controller: no symbol is defined twice, and each axis's code is its own."""
    forward = spec
    back = dataclasses.replace(spec, move=plan_move(
        -spec.move.distance, spec.move.v_max, spec.move.a_max, spec.move.j_max,
        start=spec.move.start + spec.move.distance))
    other = dataclasses.replace(spec, acceleration_feedback=type(
        spec.acceleration_feedback).from_bandwidth((150.0, 30.0), 60.0))
    objects = []
    for prefix, axis in (("axis_x_", forward), ("axis_x_back_", back), ("axis_y_", other)):
        folder = write_c(tmp_path / prefix, dataclasses.replace(axis, prefix=prefix))
        text = (folder / "cmmsd_controller.h").read_text()
        assert "cmmsd_af_step" not in text and f"{prefix}af_step" in text
        assert f"{prefix.upper()}CONTROLLER_H" in text and 'extern "C"' in text
        objects.append(compile_c(folder, tmp_path / f"{prefix}.o", shared=False))
    main = "#include <stdio.h>\n" + "".join(
        f'#include "{prefix}/cmmsd_controller.h"\n'
        for prefix in ("axis_x_", "axis_x_back_", "axis_y_")) + r'''
int main(void)
{
    axis_x_af_state x; axis_x_back_af_state b; axis_y_af_state y;
    axis_x_reference rx; axis_x_back_reference rb; axis_y_reference ry;
    double a[1] = {0.0};
    axis_x_move_reference(0, &rx); axis_x_back_move_reference(0, &rb);
    axis_y_move_reference(0, &ry);
    axis_x_af_init(&x, &AXIS_X_AF_LEARNED, rx.position, rx.position);
    axis_x_back_af_init(&b, &AXIS_X_BACK_AF_LEARNED, rb.position, rb.position);
    axis_y_af_init(&y, &AXIS_Y_AF_LEARNED, ry.position, ry.position);
    axis_x_move_reference(100, &rx); axis_x_back_move_reference(100, &rb);
    axis_y_move_reference(100, &ry);
    printf("%a %a %a %a %a\n", rx.position, rb.position,
           axis_x_af_step(&x, &AXIS_X_AF_LEARNED, &rx, rx.position - 1e-5, a),
           axis_x_back_af_step(&b, &AXIS_X_BACK_AF_LEARNED, &rb, rb.position - 1e-5, a),
           axis_y_af_step(&y, &AXIS_Y_AF_LEARNED, &ry, ry.position - 1e-5, a));
    return 0;
}
'''
    out = build_program(tmp_path, objects, main, f"-I{tmp_path}")
    x, b, fx, fb, fy = (float.fromhex(v) for v in out.split())
    assert x == pytest.approx(float(np.ravel(forward.move.at(100 * spec.period)[0])[0]), rel=1e-12)
    assert b == pytest.approx(float(np.ravel(back.move.at(100 * spec.period)[0])[0]), rel=1e-12)
    assert x < 0.45 < b  # the return move runs down from the target
    assert fx != fy and math.isfinite(fb)
    defined = []
    for obj in objects:
        listing = subprocess.run(["nm", "-g", "--defined-only", str(obj)], capture_output=True,
                                 text=True, check=True).stdout
        defined += [line.split()[-1] for line in listing.splitlines() if line.strip()]
    assert len(defined) == len(set(defined)) and len(defined) >= 30


def test_three_prefixed_st_exports_parse_as_one_project(spec):
    blark = pytest.importorskip("blark.parse", reason="the ST grammar test needs blark")
    texts = [generate_st(dataclasses.replace(spec, prefix=prefix), "t")["cmmsd_controller.st"]
             for prefix in ("axis_x_", "axis_x_back_", "axis_y_")]
    project = "\n".join(texts)
    # the texts are the unprefixed one but for the block names (checked below), which
    # the grammar reads in the first block's declaration as in any other: the header and
    # the first block of one prefixed text through it (a whole text: about 30 s)
    end = texts[1].index("END_FUNCTION_BLOCK") + len("END_FUNCTION_BLOCK")
    assert re.search(r"FUNCTION_BLOCK FB_axis_x_back_\w+", texts[1][:end])
    assert blark.parse_source_code(texts[1][:end]).exception is None
    plain = [re.sub(rf"\bFB_{prefix}", "FB_", text)
             for text, prefix in zip(texts, ("axis_x_", "axis_x_back_", "axis_y_"))]
    assert plain[0] == plain[1] == plain[2] == generate_st(spec, "t")["cmmsd_controller.st"]
    names = re.findall(r"^FUNCTION_BLOCK (\w+)", project, re.M)
    n_blocks = len(block_names("axis_x_"))
    assert len(names) == 3 * n_blocks and len(set(names)) == 3 * n_blocks
    assert names[:n_blocks] == list(block_names("axis_x_"))


def test_the_export_refuses_a_bad_prefix(spec):
    for prefix in ("", "X_", "axis", "1axis_", "axis-x_", "a" * 40 + "_", "axis__"):
        with pytest.raises(ExportError, match="prefix"):
            dataclasses.replace(spec, prefix=prefix)



