"""Log reading: formats, schemas, and every bad log named by file and column."""

import numpy as np
import pytest
import scipy.io

from cmmsd import AccelerationFeedback, Chain, Sensors, plan_move, simulate
from cmmsd.io import LogFormatError, LogSchema, SignalSpec, read_log, write_log_csv
from cmmsd.io.logs import CANONICAL_CSV

SCHEMA = LogSchema({"encoder": SignalSpec("x"), "force": SignalSpec("u", scale=2.0),
                    "accelerometer_2": SignalSpec("a2")}, time="t")


def write_csv(path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(map(str, r)) for r in rows))
    return path


def test_simulated_trial_round_trips_through_csv(tmp_path):
    chain = Chain((200.0, 40.0), (0.95e5,), (80.0,))
    trial = simulate(chain, AccelerationFeedback.from_bandwidth(chain.masses, 60.0),
                     plan_move(0.2, 1.0, 4.0, 50.0), 500, sensors=Sensors(),
                     rng=np.random.default_rng(0))
    path = write_log_csv(tmp_path / "trial.csv", trial)
    schema = LogSchema({**CANONICAL_CSV.signals, "accelerometer_2": SignalSpec("accelerometer_2")},
                       time="t")
    back = read_log(path, schema)
    np.testing.assert_array_equal(back.encoder, trial.encoder)
    np.testing.assert_array_equal(back.force_measured, trial.force_measured)
    np.testing.assert_array_equal(back.accelerometers, trial.accelerometers)
    assert back.period == pytest.approx(1e-3)


def test_mat_v5_and_hdf5_read_the_same(tmp_path):
    import h5py

    t = np.arange(100) * 1e-3
    data = {"t": t, "x": np.sin(t), "u": np.cos(t), "a2": t * 0}
    scipy.io.savemat(tmp_path / "log.mat", {k: v[:, None] for k, v in data.items()})
    with h5py.File(tmp_path / "log.h5", "w") as handle:
        for k, v in data.items():
            handle[k] = v
    a = read_log(tmp_path / "log.mat", SCHEMA)
    b = read_log(tmp_path / "log.h5", SCHEMA)
    np.testing.assert_array_equal(a.encoder, b.encoder)
    np.testing.assert_allclose(a.force_measured, 2 * np.cos(t))


@pytest.mark.parametrize("header, rows, match", [
    (["t", "x", "a2"], [[0, 1, 0], [0.001, 1, 0]], r"log.csv: column=.u.: is missing"),
    (["t", "x", "u", "a2"], [[0, 1, 1, 0], [0.001, "nan", 1, 0]],
     r"log.csv: column x=.NaN or inf at row 1"),
    (["t", "x", "u", "a2"], [[0, 1, 1, 0], [0.001, 1, 1, 0], [0.0035, 1, 1, 0]],
     r"log.csv: column t=.*sampling must be uniform"),
    (["t", "x", "u", "a2"], [[0, 1, 1, 0], [0.001, 1, "abc", 0]], r"non-numeric cell"),
])
def test_bad_csv_logs_are_named(tmp_path, header, rows, match):
    path = write_csv(tmp_path / "log.csv", header, rows)
    with pytest.raises(LogFormatError, match=match):
        read_log(path, SCHEMA)


def test_empty_missing_and_foreign_files(tmp_path):
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(LogFormatError, match=r"empty.csv.*is empty"):
        read_log(tmp_path / "empty.csv", SCHEMA)
    with pytest.raises(LogFormatError, match=r"does not exist"):
        read_log(tmp_path / "nothing.mat", SCHEMA)
    (tmp_path / "fake.mat").write_text("this is not a MAT file")
    with pytest.raises(LogFormatError, match=r"fake.mat.*is not a MAT file"):
        read_log(tmp_path / "fake.mat", SCHEMA)
    (tmp_path / "log.xlsx").write_bytes(b"PK")
    with pytest.raises(LogFormatError, match=r"must be .csv, .mat or .h5"):
        read_log(tmp_path / "log.xlsx", SCHEMA)


def test_schema_refuses_unknown_signals():
    with pytest.raises(LogFormatError, match=r"schema.signals.speed"):
        LogSchema({"encoder": SignalSpec("x"), "force": SignalSpec("u"), "speed": SignalSpec("v")},
                  period=1e-3)
    with pytest.raises(LogFormatError, match=r"must map the canonical signal 'force'"):
        LogSchema({"encoder": SignalSpec("x")}, period=1e-3)


@pytest.fixture(scope="module")
def move_log(tmp_path_factory):
    """A simulated 900 mm move of the Section V axis, exported in the canonical CSV."""
    chain = Chain((200.0, 40.0), (0.95e5,), (80.0,))
    move = plan_move(0.9, 2.0, 4.0, 34.0)
    trial = simulate(chain, AccelerationFeedback.from_bandwidth(chain.masses, 62.8), move, 2000,
                     sensors=Sensors(), rng=np.random.default_rng(1))
    path = write_log_csv(tmp_path_factory.mktemp("units") / "move.csv", trial)
    return path


UNITS = LogSchema({**CANONICAL_CSV.signals, "accelerometer_2": SignalSpec("accelerometer_2")},
                  time="t")


def with_scale(signal, scale):
    spec = UNITS.signals[signal]
    return LogSchema({**UNITS.signals, signal: SignalSpec(spec.name, scale=scale)}, time="t")


def test_consistent_units_are_accepted(move_log):
    read_log(move_log, UNITS)


@pytest.mark.parametrize("signal, scale, match", [
    ("encoder", 1e3, r"column encoder.*speed.*mm or encoder counts"),
    ("reference", 1e3, r"column reference.*times the encoder's excursion"),
    ("accelerometer_2", 1 / 9.81, r"column accelerometer_2.*0\.10\d* times.*g, not m/s\^2"),
    ("accelerometer_2", -1.0, r"column accelerometer_2.*wrong units or sign \(sign\)"),
    ("force", -1.0, r"column force.*opposes the encoder's acceleration"),
])
def test_wrong_units_are_detected_and_named(move_log, signal, scale, match):
    with pytest.raises(LogFormatError, match=match) as error:
        read_log(move_log, with_scale(signal, scale))
    assert "move.csv" in str(error.value)


def test_unit_checks_can_be_turned_off(move_log):
    schema = LogSchema(with_scale("force", -1.0).signals, time="t", unit_checks=False)
    read_log(move_log, schema)
