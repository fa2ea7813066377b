"""cmmsd export: the generated C and Structured Text, checked as a controls engineer
checks code before loading it on a drive, and in the loop against the simulator.

The C tests compile with the system's C compiler and load the code through cffi; they
skip, naming what is missing, without a compiler."""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, strategies as st

from cmmsd import AccelerationFeedback, Chain, MotorFriction, Sensors, plan_move, simulate
from cmmsd.cli import main
from cmmsd.experiments import PaperScenario
from cmmsd.export import ExportError, export_from_paper_scenario
from cmmsd.export.c_code import generate_c
from cmmsd.export.documents import export_document
from cmmsd.export.sil import STRICT_FLAGS, CompiledController, compile_c, find_compiler, \
    relative_deviation, run_in_the_loop
from cmmsd.export.spec import ControllerExport, tuned_cascades
from cmmsd.export.st_code import generate_st, st_real
from cmmsd.io.logs import LogSchema, read_log, write_log_csv
from cmmsd.model import Actuator
from cmmsd.sim.stepper import PlantStepper

COMPILER = find_compiler()
needs_compiler = pytest.mark.skipif(COMPILER is None, reason="no C compiler (cc, gcc, clang "
                                                               "or $CC) on this machine")
pytest.importorskip("cffi", reason="software in the loop needs cffi (pip install "
                                   "'cmmsd[sil]')")
SIGNALS = ("positions", "velocities", "accelerations", "encoder", "accelerometers", "force",
           "motor_force", "force_measured", "reference_position", "reference_velocity",
           "reference_acceleration")
SCENARIO = PaperScenario()
# measured on the Section V axis (AF and the three baselines): positions 3.0e-7 to 7.1e-7
# of their peak, force 1.2 % to 3.1 % of its peak (a float encoder reading near 0.9 m is
# 6e-8 m coarse, and a count that changes one sample apart kicks the derivative term by
# k_1 * 1 um / Ts: the closed loops stay together, the counts do not)
FLOAT_POSITION_BOUND = 2e-6
FLOAT_FORCE_BOUND = 0.05


def write_c(folder: Path, spec: ControllerExport) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in generate_c(spec, "test").items():
        (folder / name).write_text(text)
    (folder / "export.json").write_text(json.dumps(export_document(spec, "c", "test")))
    return folder


@pytest.fixture(scope="module")
def paper_spec() -> ControllerExport:
    return export_from_paper_scenario(SCENARIO, "built-in paper-axis")


@pytest.fixture(scope="module")
def paper_code(tmp_path_factory, paper_spec) -> Path:
    return write_c(tmp_path_factory.mktemp("paper-c"), paper_spec)


def three_mass_spec() -> tuple[ControllerExport, Chain]:
    chain = SCENARIO.second_mode_chain
    af = AccelerationFeedback.from_bandwidth((170.0, 25.0, 35.0), SCENARIO.bandwidth)
    family, _ = tuned_cascades(chain, 1e-3, Actuator(), SCENARIO.margin_rule, 0.0)
    move = plan_move(-0.3, 1.5, 3.0, 50.0, start=0.2)
    return ControllerExport(period=1e-3, n_masses=3, move=move, acceleration_feedback=af,
                            cascades=family[:1], force_limit=400.0, source="test"), chain


def rigid_spec() -> ControllerExport:
    af = AccelerationFeedback.from_bandwidth((12.0,), 2 * math.pi * 8)
    return ControllerExport(period=5e-4, n_masses=1, move=plan_move(0.1, 0.5, 2.0),
                            acceleration_feedback=af, source="test", precision="float")


@needs_compiler
@pytest.mark.parametrize("precision", ["double", "float"])
def test_the_generated_c_compiles_with_every_warning_an_error(tmp_path, paper_code, precision):
    for folder in (paper_code, write_c(tmp_path / "three", three_mass_spec()[0]),
                   write_c(tmp_path / "rigid", rigid_spec())):
        compile_c(folder, tmp_path / f"{folder.name}.o", precision=precision, shared=False)
    assert "-Werror" in STRICT_FLAGS and "-pedantic" in STRICT_FLAGS and "-std=c99" in STRICT_FLAGS


@needs_compiler
@pytest.mark.skipif(shutil.which("nm") is None, reason="no nm (binutils) on this machine")
def test_the_object_allocates_nothing_prints_nothing_and_has_no_writable_globals(tmp_path,
                                                                                 paper_code):
    obj = compile_c(paper_code, tmp_path / "controller.o", shared=False)
    listing = subprocess.run(["nm", str(obj)], capture_output=True, text=True, check=True).stdout
    symbols = [line.split() for line in listing.splitlines() if line.strip()]
    undefined = {s[-1] for s in symbols if s[0] == "U"}
    forbidden = {"malloc", "calloc", "realloc", "free", "printf", "sprintf", "snprintf",
                 "fprintf", "puts", "putchar", "fwrite", "fopen", "abort", "exit"}
    assert not undefined & forbidden, undefined
    assert undefined <= {"floor", "log10", "pow", "llround", "sqrt"}, undefined  # math.h only
    writable = [s for s in symbols if len(s) == 3 and s[1] in "DdBbCc"]
    assert not writable, f"writable data (globals) in the object: {writable}"


@needs_compiler
@pytest.mark.parametrize("controller", ["af", "pi-paper", "pi-vff", "pi-vff-aff"])
def test_the_compiled_controller_in_the_loop_is_the_simulated_one(paper_code, paper_spec,
                                                                  controller):
    """Section V axis with its friction, noisy sensors and realistic drive (delay, current
    loop, force limit): every signal of the closed loop equals simulate's to 1e-12."""
    s = SCENARIO
    compiled = CompiledController.build(paper_code, "double")
    law = paper_spec.acceleration_feedback if controller == "af" else next(
        c.controller for c in paper_spec.cascades if c.name == controller)
    kwargs = dict(period=s.period, friction=s.friction, sensors=s.sensors, actuator=s.drive)
    expected = simulate(s.chain, law, paper_spec.move, s.n_samples,
                        rng=np.random.default_rng(11), **kwargs)
    plant = PlantStepper(s.chain, compiled.segments, s.n_samples,
                         rng=np.random.default_rng(11), **kwargs)
    got = run_in_the_loop(compiled, plant, controller=controller)
    for name in SIGNALS:
        assert relative_deviation(getattr(got, name), getattr(expected, name)) <= 1e-12, name
    assert np.array_equal(got.stuck, expected.stuck)
    assert np.ptp(expected.positions[:, -1]) > 0.8  # the move was made


@needs_compiler
def test_a_three_mass_chain_with_filtered_accelerometers_matches_too(tmp_path):
    spec, chain = three_mass_spec()
    code = write_c(tmp_path / "three", spec)
    compiled = CompiledController.build(code, "double")
    kwargs = dict(period=1e-3, friction=MotorFriction(coulomb=5.0, viscous=2.0, static=8.0),
                  sensors=Sensors(encoder_resolution=1e-7, accelerometer_noise=0.05,
                                  force_noise=1.0, accelerometer_bias=0.01,
                                  accelerometer_bandwidth=300.0),
                  actuator=Actuator(force_limit=400.0))
    for name, law in (("af", spec.acceleration_feedback),
                      (spec.cascades[0].name, spec.cascades[0].controller)):
        expected = simulate(chain, law, spec.move, 1500, rng=np.random.default_rng(3),
                            **kwargs)
        plant = PlantStepper(chain, compiled.segments, 1500, rng=np.random.default_rng(3),
                             **kwargs)
        got = run_in_the_loop(compiled, plant, controller=name)
        for signal in SIGNALS:
            assert relative_deviation(getattr(got, signal), getattr(expected, signal)) \
                <= 1e-12, (name, signal)
        assert np.max(np.abs(expected.force)) == pytest.approx(400.0)  # the clip was hit


@needs_compiler
def test_the_float_variant_stays_within_its_stated_bound(paper_code, paper_spec):
    s = SCENARIO
    compiled = CompiledController.build(paper_code, "float")
    kwargs = dict(period=s.period, friction=s.friction, sensors=s.sensors, actuator=s.drive)
    worst_position = worst_force = 0.0
    for name in ["af"] + [c.name for c in paper_spec.cascades]:
        law = paper_spec.acceleration_feedback if name == "af" else next(
            c.controller for c in paper_spec.cascades if c.name == name)
        expected = simulate(s.chain, law, paper_spec.move, s.n_samples,
                            rng=np.random.default_rng(5), **kwargs)
        plant = PlantStepper(s.chain, compiled.segments, s.n_samples,
                             rng=np.random.default_rng(5), **kwargs)
        got = run_in_the_loop(compiled, plant, controller=name)
        worst_position = max(worst_position, relative_deviation(got.positions,
                                                                expected.positions))
        worst_force = max(worst_force, relative_deviation(got.force, expected.force))
    assert worst_position <= FLOAT_POSITION_BOUND
    assert worst_force <= FLOAT_FORCE_BOUND
    assert worst_position > 0  # it is single precision: not the double's bits


@needs_compiler
def test_the_generated_logger_writes_what_cmmsd_learn_reads(tmp_path, paper_code, paper_spec):
    s = SCENARIO
    compiled = CompiledController.build(paper_code, "double")
    kwargs = dict(period=s.period, friction=s.friction, sensors=s.sensors, actuator=s.drive)
    plant = PlantStepper(s.chain, compiled.segments, s.n_samples,
                         rng=np.random.default_rng(2), **kwargs)
    trial = run_in_the_loop(compiled, plant, log=tmp_path / "trial.csv")
    from cmmsd.io.export_files import log_schema_document

    schema_path = tmp_path / "schema.json"
    schema_path.write_text(json.dumps(log_schema_document(2, s.period)))
    log = read_log(tmp_path / "trial.csv", LogSchema.from_file(schema_path))
    assert log.n_samples == s.n_samples and log.period == pytest.approx(s.period, rel=1e-12)
    for name, logged in (("encoder", log.encoder), ("force_measured", log.force_measured),
                         ("reference_position", log.reference_position),
                         ("accelerometers", log.accelerometers)):
        assert relative_deviation(logged, getattr(trial, name)) <= 1e-15, name
    # the same layout simulate's own export writes
    write_log_csv(tmp_path / "simulated.csv", trial)
    identity, columns = (tmp_path / "trial.csv").read_text().splitlines()[:2]
    assert (tmp_path / "simulated.csv").read_text().splitlines()[0] == columns
    assert identity == f"# cmmsd log: export {paper_spec.identity}, session state none"


@pytest.fixture(scope="module")
def number_formatter(tmp_path_factory, paper_code):
    if COMPILER is None:
        pytest.skip("no C compiler")
    compiled = CompiledController.build(paper_code, "double")
    row = compiled.ffi.new("char[]", 512)
    acc = compiled.ffi.new("cmmsd_real[]", 1)

    def format_number(value: float) -> str:
        acc[0] = value
        length = compiled.lib.cmmsd_log_row(row, 512, 0, value, 0.0, 0.0, acc)
        return compiled.ffi.buffer(row, length)[:].decode().strip().split(",")[1]
    return format_number


@given(st.floats(allow_nan=False, allow_infinity=False))
def test_the_logger_writes_every_double_within_two_ulp(number_formatter, value):
    text = number_formatter(value)
    parsed = float(text)
    assert abs(parsed - value) <= 2 * math.ulp(value), (value, text)
    assert len(text) <= 25


def test_st_literals_read_back_as_the_same_double():
    for value in (0.0, -0.0, 1e-3, 1.0 / 3.0, -2.5e-300, 5e-324, 1.7976931348623157e308,
                  123456789.125, 1e22):
        text = st_real(value)
        assert re.fullmatch(r"-?\d+\.\d+(E[+-]?\d+)?", text), text
        assert float(text) == value
    assert st_real(math.inf) == "1.7976931348623157E308"


def _st_blocks(text: str) -> dict[str, str]:
    """The function blocks of an ST text, by name."""
    return {m.group(1): m.group(0) for m in re.finditer(
        r"^FUNCTION_BLOCK (\w+).*?^END_FUNCTION_BLOCK$", text, re.M | re.S)}


def _structure(block: str) -> str:
    """A block's text without its comments and with every number 0: what the grammar
    sees of it."""
    text = re.sub(r"\(\*.*?\*\)", "", block, flags=re.S)
    text = re.sub(r"'[^']*'", "''", text)
    text = re.sub(r"-?\b\d+(\.\d+)?(E[-+]?\d+)?\b", "0", text)
    return re.sub(r"\[0(, 0)*\]", "[0]", text)  # a list of constants, whatever its length


@pytest.mark.parametrize("which", [pytest.param("paper", marks=pytest.mark.slow), "three",
                                   "rigid"])
def test_the_structured_text_is_parsed_by_an_iec_61131_3_grammar(paper_spec, which):
    blark = pytest.importorskip("blark.parse", reason="the ST grammar test needs blark")
    spec = {"paper": lambda: paper_spec, "three": lambda: three_mass_spec()[0],
            "rigid": rigid_spec}[which]()
    text = generate_st(spec, "test")["cmmsd_controller.st"]
    expected = ["FB_JerkLimitedMove", "FB_MovePlanner", "FB_AccelerationFeedback",
                "FB_Cascade", "FB_TrialLog"]
    assert re.findall(r"^FUNCTION_BLOCK (\w+)", text, re.M) == expected
    # a block whose text is the paper export's but for its numbers and comments needs no
    # second parse (blark takes 30-50 s a text): the others' blocks that differ are parsed
    blocks = _st_blocks(text)
    if which != "paper":
        paper = _st_blocks(generate_st(paper_spec, "test")["cmmsd_controller.st"])
        blocks = {name: block for name, block in blocks.items()
                  if _structure(block) != _structure(paper[name])}
        assert "FB_TrialLog" in blocks  # its accelerometer columns are N's
    result = blark.parse_source_code("\n".join(blocks.values()))
    assert result.exception is None, result.exception
    names = [str(block.children[2]) for block in result.tree.children]
    assert names == [name for name in expected if name in blocks]
    # the constants are the exported ones, exactly
    starts = re.search(r"SegmentStart : ARRAY\[0\.\.\d+\] OF LREAL := \[([^\]]*)\]", text)
    assert [float(x) for x in starts.group(1).split(",")] == spec.segments[:, 0].tolist()
    masses = re.search(r"Masses : ARRAY\[1\.\.\d+\] OF LREAL := \[([^\]]*)\]", text)
    assert tuple(float(x) for x in masses.group(1).split(",")) == \
        spec.acceleration_feedback.masses


def test_a_comment_cannot_be_closed_by_a_source_name(tmp_path, paper_spec):
    import dataclasses

    blark = pytest.importorskip("blark.parse", reason="the ST grammar test needs blark")
    spec = dataclasses.replace(paper_spec, provenance=(
        ("source", "folder *) evil (* and */ worse /* //"),))
    text = generate_st(spec, "t")["cmmsd_controller.st"]
    # the provenance is in the header's comment alone: the blocks are the benign export's,
    # character for character (the logger's identity hashes no provenance), so the header
    # and the first block are what the grammar must read (the whole text: 33 s)
    first = text.index("FUNCTION_BLOCK ")
    header = text[:first]
    benign = generate_st(paper_spec, "t")["cmmsd_controller.st"]
    assert text[first:] == benign[benign.index("FUNCTION_BLOCK "):]
    first_block = text[first:text.index("END_FUNCTION_BLOCK") + len("END_FUNCTION_BLOCK")]
    assert blark.parse_source_code(header + first_block).exception is None
    if COMPILER is not None:
        compile_c(write_c(tmp_path / "c", spec), tmp_path / "c.o", shared=False)


@needs_compiler
@pytest.mark.parametrize("shaping", ['kind = "zvd"\nfrequency_hz = 5.3\ndamping = 0.02',
                                     'kind = "jerk"\nramp_time_s = 0.118'],
                         ids=["zvd", "jerk-ramp"])
def test_a_shaped_move_from_calibrate_runs_in_the_loop_as_simulated(tmp_path, shaping):
    from cmmsd.io.export_files import read_shaping
    from cmmsd.trajectory.shapers import ShapedMove, design_shaper, shape_move

    (tmp_path / "shaper.toml").write_text("# as cmmsd calibrate writes it\n[shaping]\n"
                                          + shaping + "\n")
    assert main(["export", "paper-axis", "--target", "c", "--out", str(tmp_path / "c"),
                 "--no-cascades", "--shaper", str(tmp_path / "shaper.toml")]) == 0
    document = json.loads((tmp_path / "c" / "export.json").read_text())
    s = SCENARIO
    if "zvd" in shaping:
        assert "shaped" in document["move"]["description"]
        move = shape_move(plan_move(s.distance, s.v_max, s.a_max),
                          design_shaper("zvd", 5.3, 0.02))
        assert isinstance(move, ShapedMove) and len(document["move"]["segments"]["rows"]) > 8
    else:
        move = plan_move(s.distance, s.v_max, s.a_max, s.a_max / 0.118)
        assert "jerk ramp" in document["provenance"]["jerk"]
    assert np.array_equal(np.array(document["move"]["segments"]["rows"]), move.segments())
    law = AccelerationFeedback.from_bandwidth(s.initial_masses, s.bandwidth)
    compiled = CompiledController.build(tmp_path / "c", "double")
    kwargs = dict(period=s.period, friction=s.friction, sensors=s.sensors, actuator=s.drive)
    expected = simulate(s.chain, law, move, s.n_samples, rng=np.random.default_rng(8), **kwargs)
    plant = PlantStepper(s.chain, compiled.segments, s.n_samples,
                         rng=np.random.default_rng(8), **kwargs)
    got = run_in_the_loop(compiled, plant)
    for name in SIGNALS:
        assert relative_deviation(getattr(got, name), getattr(expected, name)) <= 1e-12, name
    with pytest.raises(ExportError, match="is not a shaper.toml"):
        (tmp_path / "bad.toml").write_text("[other]\n")
        read_shaping(tmp_path / "bad.toml")


@pytest.mark.parametrize("which", [pytest.param("paper", marks=pytest.mark.slow), "three",
                                   "rigid"])
def test_the_twincat_pou_files_hold_the_st_blocks_and_parse(tmp_path, paper_spec, which):
    """Beside the .st: one TwinCAT 3 .TcPOU per function block (its declaration and
    implementation), which blark reads as TwinCAT's own files; together they are the
    .st's text."""
    blark = pytest.importorskip("blark.parse", reason="the ST grammar test needs blark")
    spec = {"paper": lambda: paper_spec, "three": lambda: three_mass_spec()[0],
            "rigid": rigid_spec}[which]()
    files = generate_st(spec, "test")
    pous = sorted(name for name in files if name.endswith(".TcPOU"))
    assert pous == ["FB_AccelerationFeedback.TcPOU", "FB_Cascade.TcPOU",
                    "FB_JerkLimitedMove.TcPOU", "FB_MovePlanner.TcPOU", "FB_TrialLog.TcPOU"]
    text = files["cmmsd_controller.st"]
    for name in pous:
        declaration, implementation = re.findall(r"<!\[CDATA\[(.*?)\]\]>", files[name], re.S)
        assert declaration + implementation + "END_FUNCTION_BLOCK\n" in text, name
        if which != "paper":
            continue  # the same blocks, other numbers: the grammar test reads their .st
        (tmp_path / name).write_text(files[name])
        parts = list(blark.parse(tmp_path / name))
        assert [p.identifier.split("/")[-1] for p in parts] == ["declaration",
                                                              "implementation"], name
        assert all(p.exception is None for p in parts), name
    assert generate_st(spec, "test") == files  # the same export, the same object ids
