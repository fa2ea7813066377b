"""docs/log-schema.md's worked example, as written: its schema (read from the page's JSON
block) reads a simulated trial written in the drive-trace layout it describes (counts,
amperes, g) back to the trial's SI values, and a session learns the trial's masses from
such traces (issue 26, item 6)."""

import json
import re
from pathlib import Path

import numpy as np
import pytest

from cmmsd.cli import main

PAGE = Path(__file__).resolve().parents[2] / "docs" / "log-schema.md"
COUNT, KT, G = 1e-6, 120.0, 9.80665  # the page's units: m per count, N per A, m/s^2 per g


def documented_schema() -> dict:
    blocks = re.findall(r"```json\n(.*?)```", PAGE.read_text(), re.S)
    return next(json.loads(b) for b in blocks if "pos_counts" in b)


def drive_trace(path: Path, seed: int):
    """A trial of the Section V axis written as the page's drive trace."""
    from cmmsd import AccelerationFeedback, Chain, plan_move, simulate
    from cmmsd.experiments import PaperScenario

    s = PaperScenario()
    trial = simulate(Chain((200.0, 40.0), s.chain.stiffnesses, s.chain.dampings),
                     AccelerationFeedback.from_bandwidth(s.chain.masses, s.bandwidth),
                     plan_move(s.distance, s.v_max, s.a_max, s.true_jerk), s.n_samples,
                     friction=s.friction, sensors=s.sensors, rng=np.random.default_rng(seed))
    columns = np.column_stack([np.arange(trial.encoder.size) * trial.period,
                               np.round(trial.encoder / COUNT),
                               np.round(trial.reference_position / COUNT),
                               trial.force_measured / KT, trial.accelerometers[:, 0] / G])
    np.savetxt(path, columns, delimiter=",", comments="", fmt="%.9g",
               header="time_s,pos_counts,pos_cmd_counts,iq_a,accel_load_g")
    return trial


def test_the_page_s_schema_reads_the_trace_back_in_si(tmp_path, capsys):
    schema = tmp_path / "drive-schema.json"
    schema.write_text(json.dumps(documented_schema()))
    trial = drive_trace(tmp_path / "trace1.csv", 1)
    assert main(["schema", "check", str(schema), str(tmp_path / "trace1.csv"), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    log, = report["logs"]
    assert log["samples"] == trial.encoder.size and log["period_s"] == pytest.approx(1e-3)
    encoder = log["signals"]["encoder"]
    assert encoder["max"] == pytest.approx(trial.encoder.max(), abs=COUNT)
    force = log["signals"]["force"]
    assert force["min"] == pytest.approx(trial.force_measured.min(), rel=1e-6)
    assert log["signals"]["accelerometer_2"]["max"] == pytest.approx(
        trial.accelerometers[:, 0].max(), rel=1e-6)


def test_a_session_learns_the_masses_from_the_page_s_traces(tmp_path, capsys):
    schema = tmp_path / "drive-schema.json"
    schema.write_text(json.dumps(documented_schema()))
    logs = [tmp_path / f"trace{k}.csv" for k in (1, 2)]
    for k, log in enumerate(logs, 1):
        drive_trace(log, k)
    assert main(["learn", str(tmp_path / "axis"), str(logs[0]), "--schema", str(schema),
                 "--masses", "2", "--prior-masses", "150", "30", "--stiffness", "95000",
                 "--damping", "80", "--json"]) in (0, 3)
    assert main(["learn", str(tmp_path / "axis"), str(logs[1]), "--json"]) in (0, 3)
    capsys.readouterr()
    parameters = json.loads((tmp_path / "axis" / "parameters.json").read_text())
    np.testing.assert_allclose([parameters["parameters"]["m1"], parameters["parameters"]["m2"]],
                               [200.0, 40.0], rtol=0.03)
