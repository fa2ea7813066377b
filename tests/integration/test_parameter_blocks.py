"""Run-time parameter blocks (issue 22, item 1): a new controller loaded by the code on
the drive without rebuilding it, checked on load by the generated C exactly as by
``cmmsd.export.parameter_block``."""

from __future__ import annotations

import dataclasses
import json
import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from cmmsd import AccelerationFeedback, simulate
from cmmsd.cli import main
from cmmsd.experiments import PaperScenario
from cmmsd.export import ExportError, export_from_paper_scenario
from cmmsd.export.parameter_block import (KIND_ACCELERATION_FEEDBACK, KIND_CASCADE,
                                          ParameterBlockError, af_block, block_size,
                                          cascade_block, decode_block, encode_block)
from cmmsd.export.sil import CompiledController, find_compiler, load_parameter_block, \
    run_in_the_loop
from cmmsd.sim.stepper import PlantStepper

from .test_export import needs_compiler, write_c

SCENARIO = PaperScenario()
DIGEST = "ab" * 32


@pytest.fixture(scope="module")
def spec():
    return export_from_paper_scenario(SCENARIO, "built-in paper-axis")


@pytest.fixture(scope="module")
def compiled(tmp_path_factory, spec):
    if find_compiler() is None:
        pytest.skip("no C compiler")
    pytest.importorskip("cffi")
    return CompiledController.build(write_c(tmp_path_factory.mktemp("blocks"), spec),
                                    "double")


def decode(block: bytes, kind=KIND_ACCELERATION_FEEDBACK, n=2, period=1e-3):
    return decode_block(block, kind=kind, n_masses=n, period=period)


def test_a_block_reads_back_what_was_written(spec):
    block = af_block(spec, DIGEST)
    assert len(block) == block_size(KIND_ACCELERATION_FEEDBACK, 2) == 84 + 8 * 7
    read = decode(block)
    af = spec.acceleration_feedback
    assert read.values == (af.derivative_gain, af.proportional_gain, *af.masses, 0.0, 0.0, 0.0)
    assert read.digest == bytes.fromhex(DIGEST) and read.period == spec.period
    assert read.force_limit == spec.force_limit
    assert read.start_tolerance == spec.supervision.start_tolerance
    cascade = decode(cascade_block(spec, spec.cascades[0]), kind=KIND_CASCADE)
    assert cascade.values[1] == spec.cascades[0].controller.velocity_gain


def corrupted(block: bytes, position: int, value: int) -> bytes:
    data = bytearray(block)
    data[position] = value
    return bytes(data)


@settings(max_examples=150, derandomize=True, deadline=None)
@given(st.data())
def test_any_changed_byte_is_refused(spec, data):
    block = af_block(spec, DIGEST)
    position = data.draw(st.integers(0, len(block) - 1))
    value = data.draw(st.integers(0, 255).filter(lambda v: v != block[position]))
    with pytest.raises(ParameterBlockError) as refused:
        decode(corrupted(block, position, value))
    assert refused.value.code in (2, 3, 4)  # magic, version or the CRC


CASES = [("short", 1), ("kind", 5), ("masses", 6), ("period", 7), ("negative mass", 8),
         ("nan gain", 8), ("zero limit", 8)]


def bad_block(spec, case: str) -> bytes:
    af = spec.acceleration_feedback
    values = [af.derivative_gain, af.proportional_gain, *af.masses, 0.0, 0.0, 0.0]
    options = dict(period=spec.period, force_limit=800.0, start_tolerance=1e-4,
                   hold_samples=5)
    kind, n = KIND_ACCELERATION_FEEDBACK, 2
    if case == "short":
        return af_block(spec)[:-1]
    if case == "kind":  # an AF block's size with the cascade's kind, its CRC right
        body = bytearray(encode_block(kind, n, values, **options)[:-4])
        body[12:16] = struct.pack("<I", KIND_CASCADE)
        return bytes(body) + struct.pack("<I", zlib.crc32(bytes(body)))
    if case == "masses":  # a cascade's block (its size is N's alone) for 3 masses
        return encode_block(KIND_CASCADE, 3, [14.0, 3e4, 1e5, 1.0, 0.0, 1.0], **options)
    if case == "period":
        return encode_block(kind, n, values, **{**options, "period": 5e-4})
    if case == "negative mass":
        return encode_block(kind, n, values[:3] + [-1.0] + values[4:], **options)
    if case == "nan gain":
        return encode_block(kind, n, [float("nan")] + values[1:], **options)
    return encode_block(kind, n, values, **{**options, "force_limit": 0.0})


@pytest.mark.parametrize("case, code", CASES)
def test_every_check_has_its_code(spec, case, code):
    with pytest.raises(ParameterBlockError) as refused:
        decode(bad_block(spec, case), kind=KIND_CASCADE if case == "masses" else
               KIND_ACCELERATION_FEEDBACK)
    assert refused.value.code == code


@needs_compiler
def test_the_generated_loader_loads_exactly_the_exported_constants(compiled, spec):
    loaded = load_parameter_block(compiled, af_block(spec, DIGEST), "af")
    const = compiled.lib.CMMSD_AF_LEARNED
    for field in ("derivative_gain", "proportional_gain", "force_limit", "start_tolerance",
                  "hold_samples"):
        assert getattr(loaded, field) == getattr(const, field), field
    assert list(loaded.masses) == list(const.masses)
    for cascade in spec.cascades:
        loaded = load_parameter_block(compiled, cascade_block(spec, cascade), "cascade")
        const = getattr(compiled.lib, "CMMSD_CASCADE_" + cascade.identifier)
        for field in ("position_gain", "velocity_gain", "integral_gain",
                      "velocity_feedforward", "acceleration_feedforward",
                      "filter_coefficient", "force_limit"):
            assert getattr(loaded, field) == getattr(const, field), (cascade.name, field)
    digest = compiled.ffi.new("unsigned char[32]")
    compiled.lib.cmmsd_block_digest(af_block(spec, DIGEST), digest)
    assert bytes(digest) == bytes.fromhex(DIGEST)


@needs_compiler
@pytest.mark.parametrize("case, code", CASES)
def test_the_generated_loader_refuses_what_python_refuses(compiled, spec, case, code):
    block = bad_block(spec, case)
    ffi, lib = compiled.ffi, compiled.lib
    kind = "cascade" if case == "masses" else "af"
    params = ffi.new(f"cmmsd_{kind}_params *")
    params.force_limit = 123.0
    load = getattr(lib, f"cmmsd_{kind}_params_load")
    assert load(ffi.from_buffer("unsigned char[]", block), len(block), spec.period,
                params) == code
    assert params.force_limit == 123.0  # untouched


@needs_compiler
def test_the_loader_checks_the_task_cycle_and_every_byte(compiled, spec):
    block = af_block(spec)
    ffi, lib = compiled.ffi, compiled.lib
    params = ffi.new("cmmsd_af_params *")
    buffer = ffi.from_buffer("unsigned char[]", block)
    assert lib.cmmsd_af_params_load(buffer, len(block), 1e-3, params) == 0
    assert lib.cmmsd_af_params_load(buffer, len(block), 1.25e-3, params) == 7  # task cycle
    for position in range(0, len(block), 7):
        bad = corrupted(block, position, block[position] ^ 0x10)
        code = lib.cmmsd_af_params_load(ffi.from_buffer("unsigned char[]", bad), len(bad),
                                        1e-3, params)
        with pytest.raises(ParameterBlockError) as refused:
            decode(bad)
        assert code == refused.value.code, position


@needs_compiler
def test_a_new_block_at_standstill_runs_the_new_controller_without_rebuilding(compiled,
                                                                              spec):
    """The code was exported with the scenario's first guess; the block carries another
    controller (the true masses): the loop with the loaded block is the simulated loop
    of that controller, bit for bit."""
    s = SCENARIO
    learned = AccelerationFeedback.from_bandwidth(s.chain.masses, s.bandwidth)
    assert learned.masses != spec.acceleration_feedback.masses
    block = af_block(dataclasses.replace(spec, acceleration_feedback=learned))
    kwargs = dict(period=s.period, friction=s.friction, sensors=s.sensors, actuator=s.drive)
    expected = simulate(s.chain, learned, spec.move, s.n_samples,
                        rng=np.random.default_rng(8), **kwargs)
    plant = PlantStepper(s.chain, compiled.segments, s.n_samples,
                         rng=np.random.default_rng(8), **kwargs)
    got = run_in_the_loop(compiled, plant, parameter_block=block)
    assert np.array_equal(got.force, expected.force)
    assert np.array_equal(got.positions, expected.positions)
    with pytest.raises(ExportError, match="error 4"):
        run_in_the_loop(compiled, PlantStepper(s.chain, compiled.segments, 10, **{
            **kwargs, "sensors": s.sensors.__class__.ideal()}),
            parameter_block=corrupted(block, 90, block[90] ^ 1))


def test_params_only_writes_the_blocks_and_no_code(tmp_path, capsys):
    out = tmp_path / "blocks"
    assert main(["export", "paper-axis", "--target", "c", "--out", str(out),
                 "--params-only"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert "cmmsd_af_params.bin" in names and not any(n.endswith((".c", ".h")) for n in names)
    document = json.loads((out / "export.json").read_text())
    assert document["params_only"] is True
    block = (out / "cmmsd_af_params.bin").read_bytes()
    assert document["parameter_blocks"]["cmmsd_af_params.bin"]["crc32"] == \
        f"{zlib.crc32(block[:-4]):08x}"
    decode(block)
