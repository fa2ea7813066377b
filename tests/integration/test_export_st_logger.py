"""The ST logger (issue 22, item 3): FB_TrialLog, interpreted, writes the C logger's lines
character for character, and `cmmsd learn` learns from a PLC's log as from a drive's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cmmsd.cli import main
from cmmsd.experiments import PaperScenario
from cmmsd.export import export_from_paper_scenario
from cmmsd.export.documents import SETTINGS_FILE, session_settings
from cmmsd.export.sil import CompiledController, find_compiler
from cmmsd.export.st_code import generate_st
from cmmsd.io.export_files import log_schema_document
from cmmsd.io.logs import log_identity
from cmmsd.sim.stepper import PlantStepper

from ..st_interpreter import Instance, load

S = PaperScenario()
# what a number formatter gets wrong: signs, zeros, the ends of the double range,
# subnormals, powers of ten and their neighbours, 17-digit mantissas, NaN
AWKWARD = (0.0, -0.0, 1.0, -1.0, 0.1, 1e-3, 0.999999999999999, 9.999999999999999e22,
           1e23, 1e16, 1e17, 123456789012345678.0, 1.7976931348623157e308,
           2.2250738585072014e-308, 5e-324, -4.9406564584124654e-324, 1e-300, 1e300,
           2.5e-7, 0.3, 2 / 3, math.pi * 1e-5, -123.456, math.inf, -math.inf, math.nan)


@pytest.fixture(scope="module")
def spec():
    return export_from_paper_scenario(S, "built-in paper-axis")


@pytest.fixture(scope="module")
def blocks(spec):
    return load(generate_st(spec, "test")["cmmsd_controller.st"])


def plc_trial(spec, blocks, n_samples=1200):
    """The AF block and the move block in the loop with the simulated axis, every sample
    logged by FB_TrialLog: the lines, and each row's numbers."""
    move, servo = Instance(blocks["FB_JerkLimitedMove"]), \
        Instance(blocks["FB_AccelerationFeedback"])
    log = Instance(blocks["FB_TrialLog"])
    plant = PlantStepper(S.chain, spec.segments, n_samples, period=S.period,
                         friction=S.friction, sensors=S.sensors, actuator=S.drive,
                         rng=np.random.default_rng(4))
    lines = [log.IdentityLine, log.ColumnLine]
    numbers = []
    for k in range(n_samples):
        move(Start=True)
        measured = plant.measure()
        servo(Reset=True, ReferencePosition=move.Position,
              ReferenceAcceleration=move.Acceleration, Encoder=measured.encoder,
              Accelerometers=list(measured.accelerometers))
        plant.apply(servo.Force, (move.Position, move.Velocity, move.Acceleration))
        row = (k, measured.encoder, float(plant.force_measured[k]),
               move.Position, *measured.accelerometers)
        log(Sample=row[0], Encoder=row[1], Force=row[2], ReferencePosition=row[3],
            Accelerometers=list(row[4:]))
        lines.append(log.Row)
        numbers.append(row)
    return lines, numbers


@pytest.mark.skipif(find_compiler() is None, reason="no C compiler on this machine")
def test_the_plc_logs_the_c_logger_s_lines(tmp_path, spec, blocks):
    pytest.importorskip("cffi")
    from .test_export import write_c

    compiled = CompiledController.build(write_c(tmp_path / "c", spec), "double")
    ffi, lib = compiled.ffi, compiled.lib
    header = ffi.new("char[]", 512)
    assert lib.cmmsd_log_header(header, 512) > 0
    lines, numbers = plc_trial(spec, blocks, 400)
    assert "".join(lines[:2]) == ffi.string(header).decode()
    capacity = lib.CMMSD_LOG_ROW_CAPACITY if hasattr(lib, "CMMSD_LOG_ROW_CAPACITY") else 512
    row = ffi.new("char[]", capacity)
    accelerometers = ffi.new("cmmsd_real[]", 1)

    def c_row(k, encoder, force, reference, acceleration):
        accelerometers[0] = acceleration
        length = lib.cmmsd_log_row(row, capacity, k, encoder, force, reference,
                                   accelerometers)
        return ffi.buffer(row, length)[:].decode()

    for line, values in zip(lines[2:], numbers):
        assert line == c_row(*values), values
    log = Instance(blocks["FB_TrialLog"])
    for value in AWKWARD:
        log(Sample=7, Encoder=value, Force=-value, ReferencePosition=value,
            Accelerometers=[value])
        assert log.Row == c_row(7, value, -value, value, value), value


def test_every_logged_number_reads_back_within_2_ulp(blocks):
    """The C logger's stated accuracy (17 significant digits, within 2 ulp: the scaling
    by powers of ten rounds), which the PLC's lines share."""
    log = Instance(blocks["FB_TrialLog"])
    for value in AWKWARD:
        log(Sample=0, Encoder=value, Force=value, ReferencePosition=value,
            Accelerometers=[value])
        fields = log.Row.rstrip("\n").split(",")
        for text in fields[1:]:
            read = float(text)
            # (-0.0 is written "0", as by the C logger: equal, its sign not kept)
            assert abs(read - value) <= 2 * math.ulp(value) or read == value \
                or (math.isnan(read) and math.isnan(value)), (text, value)
    log(Sample=2**31 - 1, Encoder=0.0, Force=0.0, ReferencePosition=0.0,
        Accelerometers=[0.0])
    assert float(log.Row.split(",")[0]) == (2**31 - 1) * S.period


def test_a_plc_log_is_learned_as_a_drive_s(tmp_path, spec, blocks, capsys):
    """The PLC's lines written to a file: `cmmsd learn` reads the identity and the rows
    with the export's schema and settings, and learns the axis's masses."""
    lines, _ = plc_trial(spec, blocks)
    log = tmp_path / "plc-trial.csv"
    log.write_text("".join(lines))
    assert log_identity(log)["export"] == spec.identity
    (tmp_path / "cmmsd_log_schema.json").write_text(
        __import__("json").dumps(log_schema_document(2, S.period)))
    (tmp_path / SETTINGS_FILE).write_text(session_settings(S))
    assert main(["learn", str(tmp_path / "session"), str(log), "--settings",
                 str(tmp_path / SETTINGS_FILE)]) in (0, 3)
    parameters = __import__("json").loads((tmp_path / "session" / "parameters.json")
                                          .read_text())
    assert np.all(np.abs(np.array(parameters["masses"]) / np.array(S.chain.masses) - 1)
                  <= 0.02), parameters["masses"]
