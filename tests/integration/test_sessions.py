"""Learning sessions: resumable, atomic, corruption detected, nothing learned lost."""

import json
import os
import subprocess

import pytest

from cmmsd.sessions import session as sessions
from cmmsd.sessions import SessionError, SessionSettings, ingest, open_session

from ..shared_data import data_file, needs_shared_data, require_shared_data
from .test_cli import cmmsd_command

EMPS = data_file("emps", "DATA_EMPS.mat")
PULSES = data_file("emps", "DATA_EMPS_PULSES.mat")


@pytest.fixture
def session_with_one_log(tmp_path):
    require_shared_data(EMPS, PULSES)
    session = open_session(tmp_path / "s", SessionSettings())
    ingest(session, EMPS)
    return tmp_path / "s", session.estimator.state.as_dict()


def test_resume_skips_logs_already_learned(session_with_one_log):
    folder, learned = session_with_one_log
    session = open_session(folder)
    assert not ingest(session, EMPS)  # the same bytes: not counted twice
    assert session.estimator.state.as_dict() == learned
    assert ingest(session, PULSES)
    assert len(open_session(folder).history) == 2


def test_interrupted_write_of_the_new_state_keeps_the_old(session_with_one_log, monkeypatch):
    folder, learned = session_with_one_log
    session = open_session(folder)

    def crash(*args, **kwargs):
        raise KeyboardInterrupt("power lost while writing")

    monkeypatch.setattr(sessions.json, "dumps", crash)
    with pytest.raises(KeyboardInterrupt):
        ingest(session, PULSES)
    monkeypatch.undo()
    reopened = open_session(folder)
    assert reopened.estimator.state.as_dict() == learned
    assert [p.name for p in folder.iterdir() if p.name.endswith(".tmp")] == []


@pytest.mark.parametrize("crash_at", [1, 2])
def test_crash_between_the_renames_loses_nothing(session_with_one_log, monkeypatch, crash_at):
    folder, learned = session_with_one_log
    session = open_session(folder)
    real_replace = os.replace
    calls = {"n": 0}

    def replace(src, dst):
        calls["n"] += 1
        # rename 1: the temporary file to .state.next.json (atomic_path); 2: current to
        # prev; 3: next to current
        if calls["n"] == crash_at + 1:
            raise KeyboardInterrupt("crash between renames")
        return real_replace(src, dst)

    monkeypatch.setattr(sessions.os, "replace", replace)
    with pytest.raises(KeyboardInterrupt):
        ingest(session, PULSES)
    monkeypatch.undo()
    reopened = open_session(folder)
    parameters = reopened.estimator.state.as_dict()
    # either the new state (both logs) or the old one (one log), never less
    recovered = len(reopened.history)
    assert recovered in (1, 2)
    if recovered == 1:
        assert parameters == learned
    # the pulse log is learned again only if the recovered state does not hold it yet
    assert ingest(reopened, PULSES) == (recovered == 1)
    assert len(open_session(folder).history) == 2


def test_flipped_byte_is_detected_and_the_previous_state_used(session_with_one_log):
    folder, learned = session_with_one_log
    session = open_session(folder)
    ingest(session, PULSES)
    state = folder / "state.json"
    data = bytearray(state.read_bytes())
    position = data.index(b'"mean"') + 12
    data[position] = ord("7") if data[position] != ord("7") else ord("3")
    state.write_bytes(bytes(data))
    reopened = open_session(folder)
    assert any("corrupted" in w for w in reopened.warnings)
    assert (folder / "state.corrupt-1.json").exists()
    assert reopened.estimator.state.as_dict() == learned  # the last good state
    assert len(reopened.history) == 1


def test_corrupt_state_without_a_previous_one_is_a_clear_error(tmp_path):
    folder = tmp_path / "s"
    sessions.save(open_session(folder, SessionSettings()))
    (folder / "state.json").write_text("{not json")
    with pytest.raises(SessionError, match=r"state.json=.*is not a session state"):
        open_session(folder)


def test_other_schema_version_is_refused_untouched(session_with_one_log):
    folder, _ = session_with_one_log
    state = folder / "state.json"
    document = json.loads(state.read_text())
    document["payload"]["schema_version"] = 0
    document["sha256"] = sessions._digest(document["payload"])
    state.write_text(json.dumps(document))
    before = state.read_bytes()
    with pytest.raises(SessionError, match=r"schema_version 0.*must be 1"):
        open_session(folder)
    assert state.read_bytes() == before


@needs_shared_data
def test_cli_learn_on_the_emps_logs(tmp_path):
    folder = tmp_path / "emps"
    for _ in range(2):  # the second run skips the log
        completed = subprocess.run(cmmsd_command() + ["learn", str(folder), str(EMPS)],
                                   capture_output=True, text=True, timeout=300)
        assert completed.returncode == 0, completed.stderr
    assert "already ingested, skipped" in completed.stdout
    parameters = json.loads((folder / "parameters.json").read_text())
    published = {"m1": 95.1089, "viscous": 203.5034, "coulomb": 20.3935, "offset": -3.1648}
    for name, value in published.items():
        assert parameters["parameters"][name] == pytest.approx(value, rel=0.02)
    assert (folder / "convergence.png").read_bytes()[:4] == b"\x89PNG"
    assert "DATA_EMPS.mat" in (folder / "report.md").read_text()


def test_cli_learn_refuses_a_bad_log(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x\n0,1\n")
    completed = subprocess.run(cmmsd_command() + ["learn", str(tmp_path / "s"), str(bad)],
                               capture_output=True, text=True, timeout=300)
    assert completed.returncode == 2
    assert "bad.csv" in completed.stderr


def two_mass_schema(folder, unit_checks=True, positions=()):
    signals = {"encoder": "encoder", "force": "force", "reference": "reference",
               "accelerometer_2": "accelerometer_2",
               **{f"position_{p}": f"position_{p}" for p in positions}}
    path = folder / "schema.json"
    path.write_text(json.dumps({"time": "t", "signals": signals, "unit_checks": unit_checks}))
    return str(path)


def section_v_log(folder, name, seed, load=40.0):
    """A trial of the Section V axis (its load ``load`` kg) under AF with the masses
    (200, 40) kg, exported as CSV."""
    import numpy as np

    from cmmsd import AccelerationFeedback, Chain, plan_move, simulate
    from cmmsd.experiments import PaperScenario
    from cmmsd.io import write_log_csv

    s = PaperScenario()
    move = plan_move(s.distance, s.v_max, s.a_max, s.true_jerk)
    chain = Chain((200.0, load), s.chain.stiffnesses, s.chain.dampings)
    trial = simulate(chain, AccelerationFeedback.from_bandwidth(s.chain.masses, s.bandwidth),
                     move, s.n_samples, friction=s.friction, sensors=s.sensors,
                     rng=np.random.default_rng(seed))
    return write_log_csv(folder / name, trial)


def section_v_settings(folder) -> SessionSettings:
    """A two-mass session of the Section V axis, with its springs: it checks stability."""
    from cmmsd.experiments import PaperScenario

    s = PaperScenario()
    return SessionSettings(log_schema=two_mass_schema(folder, unit_checks=False),
                           n_masses=2, prior_masses=(100.0, 10.0), prior_std=100.0,
                           measurement_std=5.0, bandwidth=s.bandwidth, a_max=s.a_max,
                           stiffnesses=s.chain.stiffnesses, dampings=s.chain.dampings)


def test_a_session_writes_the_controller_and_jerk_and_refuses_an_unstable_one(tmp_path):
    import numpy as np

    from cmmsd.experiments import PaperScenario
    from cmmsd.learning import StabilityGuard

    s = PaperScenario()
    session = open_session(tmp_path / "s", section_v_settings(tmp_path))
    ingest(session, section_v_log(tmp_path, "good.csv", 1))
    applied = session.applied
    assert applied["refused"] is None and "spectral radius < 1" in applied["stability"]
    assert "within 3 standard deviations" in applied["stability"]
    np.testing.assert_allclose(applied["masses"], s.chain.masses, rtol=0.02)
    assert applied["jerk"] == pytest.approx(s.true_jerk, rel=0.02)
    assert applied["proportional_gain"] == pytest.approx(s.bandwidth**2 * applied["masses"][0])
    # the axis now carries a 110 kg load: the pooled estimate of the load mass rises
    # beyond the change budget from the anchor (the first trusted estimate), and AF with
    # it would be unstable on the axis as it was: that controller is refused and the
    # last one kept (it stays stable on both: an underestimated load mass is the safe
    # side)
    for k in range(4):
        ingest(session, section_v_log(tmp_path, f"heavy{k}.csv", 10 + k, load=110.0))
    learned = session.estimator.state.mean[:2]
    guard = StabilityGuard(s.chain.stiffnesses, s.chain.dampings, s.bandwidth, s.period)
    assert guard.spectral_radius(learned, s.chain.masses) > 1.0
    reopened = open_session(tmp_path / "s")
    assert "beyond the change budget of 25%" in reopened.applied["refused"]
    assert "--accept-change" in reopened.applied["refused"]
    assert reopened.applied["masses"] == pytest.approx(applied["masses"])  # the good one kept
    assert guard.spectral_radius(applied["masses"], (200.0, 110.0)) < 1.0
    # accepting the change does not accept instability: the candidate is still checked
    # on the masses last applied, and AF with the heavy estimate is unstable there
    outcome = sessions.accept_refused_change(reopened)
    assert not outcome["accepted"] and "unstable" in reopened.applied["refused"]
    assert sessions.pending_change(reopened) is not None  # still refused, still named
    sessions.write_parameters(reopened)
    written = json.loads((tmp_path / "s" / "parameters.json").read_text())
    assert "unstable" in written["controller"]["refused"]


def test_a_map_session_learns_where_each_log_was_taken(tmp_path):
    import numpy as np

    from cmmsd.experiments.workspace import WorkspaceStudy, run_x_move, true_chain
    from cmmsd.io import write_log_csv

    study = WorkspaceStudy()
    settings = SessionSettings(log_schema=two_mass_schema(tmp_path, positions=("z",)),
                               n_masses=2, prior_masses=(100.0, 10.0), prior_std=100.0,
                               measurement_std=5.0, map_coordinates=("x", "z"),
                               map_grid=(study.grid_x, study.grid_z), own_coordinate="x",
                               cutoff=25.0)
    session = open_session(tmp_path / "map", settings)
    for k, move in enumerate(study.training):
        start = np.array([move[0], move[2]])
        masses = true_chain(study, start).masses
        trial, _, _ = run_x_move(study, move, masses, 35.0, np.random.default_rng(k))
        assert ingest(session, write_log_csv(tmp_path / f"move{k}.csv", trial))
    reopened = open_session(tmp_path / "map")  # the map survives the round trip
    estimate = reopened.learner.masses_at(np.array([[0.5, 0.4]]))
    # one pass over the three moves (the study makes three, re-planned): 2 %
    np.testing.assert_allclose(estimate.mean[0], true_chain(study, (0.5, 0.4)).masses,
                               rtol=0.02)
    sessions.write_parameters(reopened)
    written = json.loads((tmp_path / "map" / "parameters.json").read_text())
    assert written["map"]["coordinates"] == ["x", "z"]
    assert np.asarray(written["map"]["node_masses"]).shape == (3, 3, 2)
    # a log without the other axis's position cannot be placed on the map
    plain = section_v_log(tmp_path, "no_position.csv", 5)
    from cmmsd.io import LogFormatError

    with pytest.raises(LogFormatError, match=r"no_position.csv: column='position_z'.*missing"):
        ingest(reopened, plain)


@needs_shared_data
def test_sessions_learn_robustly_and_older_sessions_keep_how_they_learned(tmp_path):
    session = open_session(tmp_path / "new", SessionSettings())
    assert session.settings.estimator == "robust" and session.learner is not None
    ingest(session, EMPS)
    learned = session.estimator.state.as_dict()
    published = {"m1": 95.1089, "viscous": 203.5034, "coulomb": 20.3935, "offset": -3.1648}
    for name, value in published.items():
        assert learned[name] == pytest.approx(value, rel=0.02)  # measured: within 1.2 %
    assert "events" in open_session(tmp_path / "new").history[0]
    # a state written before the setting existed has no "estimator": it stays IDIM-LS
    data = SessionSettings().to_dict()
    del data["estimator"]
    assert SessionSettings.from_dict(data).estimator == "idim"
    with pytest.raises(SessionError, match="settings.estimator"):
        SessionSettings(estimator="magic")


def _scaled_force(path, factor):
    """The log at ``path`` with its force column times ``factor`` (a wrong scale in the
    drive's trace: the review's x1.6)."""
    lines = path.read_text().splitlines()
    header = next(i for i, line in enumerate(lines) if line.startswith("t,"))
    column = lines[header].split(",").index("force")
    out = lines[:header + 1]
    for line in lines[header + 1:]:
        cells = line.split(",")
        cells[column] = repr(float(cells[column]) * factor)
        out.append(",".join(cells))
    path.write_text("\n".join(out) + "\n")
    return path


def test_a_one_way_log_with_its_force_scaled_is_flagged_as_a_mismatch(tmp_path, capsys):
    """Jerk-tuned one-way logs do not determine Coulomb friction and the offset apart, so
    they have no full own fit. Each is still checked on the combinations it determines
    against the logs before it: good logs pass, a log with its force x1.6 (m1 200 -> 320
    kg) is a mismatch, and every log's prediction fit is in the history and report."""
    from cmmsd.cli import main

    session = open_session(tmp_path / "s", section_v_settings(tmp_path))
    for k in range(2):
        ingest(session, section_v_log(tmp_path, f"good{k}.csv", k + 1))
    first, second = session.history
    assert first["check"].startswith("not checked: the first log")
    assert second["own_fit"] is None and second["partial_fit"]["rank"] == 4
    assert "mismatch" not in second and "chi-square" in second["check"]
    assert "information-based" in second["check"]
    assert second["prediction"]["fit_percent"] > 99.0
    ingest(session, _scaled_force(section_v_log(tmp_path, "scaled.csv", 9), 1.6))
    scaled = session.history[-1]
    assert scaled["own_fit"] is None and "disagrees" in scaled["mismatch"]
    assert scaled["consistency"]["probability"] < 1e-6
    assert scaled["prediction"]["fit_percent"] < 80.0  # the estimate before it: 62.5 %
    assert sessions.uncertainty_report(session)["mismatches"] == ["scaled.csv"]
    # the CLI shows it: the history's table and its details, the report's per-log table
    capsys.readouterr()
    assert main(["session", "history", str(tmp_path / "s"), "--verbose"]) == 0
    shown = capsys.readouterr().out
    assert "3 scaled.csv mismatch: this log's estimate" in shown and "fit [%]" in shown
    # the report is written by `cmmsd learn`: one more good log (refused or not, exit 0 or
    # 3, the report is rewritten)
    assert main(["learn", str(tmp_path / "s"), str(section_v_log(tmp_path, "good2.csv", 3))]
                ) in (0, 3)
    report = (tmp_path / "s" / "report.md").read_text()
    assert "| scaled.csv |" in report and "**MISMATCH**" in report
    assert "predicted fit [%]" in report
