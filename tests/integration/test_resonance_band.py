"""The band modes are looked for in (issue 23, item 5): Klipper's own analysis band
(5-200 Hz) for Klipper's files, so that a motor harmonic above it is not read as a mode;
never above the accelerometer's roll-off when --sensor-bandwidth gives it; each choice
stated in the notes."""

import json

import numpy as np

from cmmsd.cli import main

from ..reference.test_mode_identification import modal_record
from ..unit.test_vibration_reader import write_klipper_raw

RATE = 3200.0


# these records are white-driven (not sweeps): read as white, as a user would say
WHITE = ("--sweep-input", "none")


def printer_with_a_harmonic(path):
    """A printer-like axis (43 Hz) plus a narrow 320 Hz line (a stepper harmonic),
    white-driven."""
    n = int(12 * RATE)
    y, _ = modal_record([43.0, 320.0], [0.06, 0.004], [0.6, 0.3], 1 / RATE, n, 0,
                        noise=0.05, kind="transmissibility")
    return write_klipper_raw(path, np.arange(n) / RATE, y * 1e3)


def resonance(capsys, *args):
    assert main(["resonance", *map(str, args), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_klipper_files_are_read_in_klippers_band(tmp_path, capsys):
    path = printer_with_a_harmonic(tmp_path / "raw_data_x_0.csv")
    default = resonance(capsys, path, "--out", tmp_path / "a", *WHITE)
    assert default["band_hz"] == [5.0, 200.0]
    assert any("Klipper's own analysis band" in note for note in default["notes"])
    assert [round(m["frequency_hz"]) for m in default["modes"]] == [43]
    wide = resonance(capsys, path, "--out", tmp_path / "b", "--fmax", "400", *WHITE)
    assert sorted(round(m["frequency_hz"]) for m in wide["modes"]) == [43, 320]


def test_the_sensor_bandwidth_caps_the_band(tmp_path, capsys):
    path = printer_with_a_harmonic(tmp_path / "raw_data_x_0.csv")
    capped = resonance(capsys, path, "--out", tmp_path / "a", "--fmax", "400",
                       "--sensor-bandwidth", "250", *WHITE)
    assert capped["band_hz"][1] == 250.0
    assert any("the accelerometer's roll-off" in note for note in capped["notes"])
    assert [round(m["frequency_hz"]) for m in capped["modes"]] == [43]
    assert main(["resonance", str(path), "--out", str(tmp_path / "c"),
                 "--sensor-bandwidth", "-1"]) == 2
    assert "--sensor-bandwidth=-1" in capsys.readouterr().err


def test_a_plain_record_states_its_anti_alias_band(tmp_path, capsys):
    n = 20_000
    y, _ = modal_record([40.0], [0.03], [1.0], 1e-3, n, 0, noise=0.05)
    path = tmp_path / "acc.csv"
    np.savetxt(path, np.column_stack([np.arange(n) * 1e-3, y]), delimiter=",",
               header="t,accelerometer_2", comments="")
    result = resonance(capsys, path, "--out", tmp_path / "a")
    assert any("0.8 of the Nyquist frequency" in note for note in result["notes"])
    assert abs(result["band_hz"][1] - 400.0) < 1e-9


def test_a_white_reading_that_the_sweep_tilt_moves_says_so(tmp_path, capsys):
    """The simulated table of bench/calibration_objectives.py's seed 4 (modes at 30.5,
    86.5 and 146.9 Hz, a sweep's f^2 tilt): read as white (--sweep-input none), its
    first mode reads 15.3 Hz; the note says that with the tilt divided out it reads
    30.5 Hz, and what to run. By default (the sweep divided out, stated as swept to
    200 Hz) it reads 30.5 Hz with no check note."""
    from ..properties.test_calibration_objectives import write_klipper_table

    path = write_klipper_table(tmp_path, 4)
    white = resonance(capsys, path, "--out", tmp_path / "a", *WHITE)
    check = [note for note in white["notes"] if note.startswith("check:")]
    assert len(check) == 1 and "reads 30.5" in check[0] \
        and "without --sweep-input none" in check[0]
    assert abs(min(m["frequency_hz"] for m in white["modes"]) - 15.3) < 0.5
    for out, options in (("b", ()), ("c", ("--sweep-input", "klipper"))):
        divided = resonance(capsys, path, "--out", tmp_path / out, "--sweep-band", "5",
                            "200", *options)
        assert not any(note.startswith("check:") for note in divided["notes"])
        assert any("by default for Klipper's files" in note for note in divided["notes"]) \
            == (not options)
        assert abs(min(m["frequency_hz"] for m in divided["modes"]) - 30.5) < 0.5
