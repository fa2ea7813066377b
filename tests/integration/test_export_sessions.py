"""cmmsd export from learning sessions: the refusal state carries over, bad sources and
folders are refused with nothing left behind, and the learning loop closes through
files (the generated logger's CSV, cmmsd learn, cmmsd export, the next trial)."""

from __future__ import annotations

import importlib.util
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from cmmsd import AccelerationFeedback, Chain, plan_move, simulate
from cmmsd.cli import main
from cmmsd.experiments import PaperScenario
from cmmsd.export.sil import find_compiler
from cmmsd.io.export_files import log_schema_document
from cmmsd.io.logs import write_log_csv
from cmmsd.learning import jerk_from_masses

S = PaperScenario()
EXAMPLE = Path(__file__).parents[2] / "examples" / "learn_through_files.py"


def make_log(path: Path, masses: tuple[float, float], seed: int) -> Path:
    chain = Chain(masses, S.chain.stiffnesses, S.chain.dampings)
    controller = AccelerationFeedback.from_bandwidth(masses, S.bandwidth)
    trial = simulate(chain, controller, plan_move(S.distance, S.v_max, S.a_max, 34.0),
                     S.n_samples, period=S.period, friction=S.friction, sensors=S.sensors,
                     actuator=S.drive, rng=np.random.default_rng(seed))
    return write_log_csv(path, trial)


def learn(session: Path, log: Path, schema: Path, *extra: str) -> int:
    return main(["learn", str(session), str(log), "--schema", str(schema), "--masses", "2",
                 "--prior-masses", "100", "10", "--stiffness", "95000", "--damping", "80",
                 "--a-max", "4", *extra])


@pytest.fixture
def schema(tmp_path) -> Path:
    path = tmp_path / "schema.json"
    path.write_text(json.dumps(log_schema_document(2, S.period)))
    return path


@pytest.fixture(scope="module")
def refused_session(tmp_path_factory) -> Path:
    """A session that learned the axis, then a log of a machine 50 % heavier: beyond its
    change budget, so the update is refused and the first controller stays."""
    root = tmp_path_factory.mktemp("refused")
    schema = root / "schema.json"
    schema.write_text(json.dumps(log_schema_document(2, S.period)))
    session = root / "session"
    assert learn(session, make_log(root / "a.csv", (200.0, 40.0), 1), schema) == 0
    assert main(["learn", str(session), str(make_log(root / "b.csv", (300.0, 60.0), 2))]) == 3
    return session


def export(source, out, *extra) -> int:
    """cmmsd export of a session (with the drive's force limit it requires) or a
    scenario."""
    limit = ["--force-limit", "800"] if Path(source).is_dir() and "--force-limit" not in extra \
        else []
    return main(["export", str(source), "--out", str(out), *extra, *limit])


def test_a_refused_session_exports_its_last_stable_controller_and_says_so(tmp_path,
                                                                          refused_session,
                                                                          capsys):
    parameters = json.loads((refused_session / "parameters.json").read_text())
    applied = parameters["controller"]
    assert applied["refused"] and "change budget" in applied["refused"]
    assert parameters["masses"][0] > 270  # what the session believes now: the heavy one
    assert export(refused_session, tmp_path / "c", "--target", "c", "--distance", "0.9",
                  "--v-max", "2") == 0
    assert "last update was refused" in capsys.readouterr().out
    document = json.loads((tmp_path / "c" / "export.json").read_text())
    assert document["acceleration_feedback"]["masses"] == applied["masses"]  # the stable one
    assert document["acceleration_feedback"]["masses"][0] == pytest.approx(200, rel=0.02)
    assert any("refused" in note for note in document["notes"])
    for name in ("cmmsd_controller.h", "README.md"):
        assert "refused" in (tmp_path / "c" / name).read_text()
    assert [c["name"] for c in document["cascades"]] == ["pi-paper", "pi-vff", "pi-vff-aff"]
    assert export(refused_session, tmp_path / "st", "--target", "st", "--distance", "0.9",
                  "--v-max", "2", "--no-cascades") == 0
    assert "refused" in (tmp_path / "st" / "cmmsd_controller.st").read_text()


def test_a_session_with_no_controller_that_passed_is_refused(tmp_path, schema, capsys):
    session = tmp_path / "session"
    log = make_log(tmp_path / "a.csv", (200.0, 40.0), 3)
    assert learn(session, log, schema, "--bandwidth-hz", "1e6") == 3  # unstable: refused
    assert export(session, tmp_path / "out", "--target", "c", "--distance", "0.9",
                  "--v-max", "2") == 2
    error = capsys.readouterr().err
    assert "no learned masses that passed its checks" in error and "refused" in error
    assert not (tmp_path / "out").exists()


def test_bad_sources_are_refused_naming_what_is_wrong(tmp_path, refused_session, capsys):
    cases = [
        (["robot", "--target", "c"], "has no single learned controller"),
        (["emps", "--target", "c"], "has no single learned controller"),
        ([str(tmp_path), "--target", "c"], "without a learning session"),
        ([str(refused_session), "--target", "c"], "--distance, --v-max"),
        ([str(refused_session), "--target", "c", "--distance", "nan", "--v-max", "2"],
         "--distance=nan: must be finite"),
        (["paper-axis", "--target", "c", "--force-limit", "100"], "apply to a session"),
        ([str(refused_session), "--target", "st", "--distance", "0.9", "--v-max", "2",
          "--force-limit", "-5"], "force_limit=-5.0"),
        (["no-such-scenario", "--target", "c"], "neither a .toml file nor a built-in"),
    ]
    for arguments, message in cases:
        out = tmp_path / "out"
        assert main(["export", *arguments, "--out", str(out)]) == 2, arguments
        assert message in capsys.readouterr().err, arguments
        assert not out.exists(), arguments


def test_parameters_that_are_not_finite_are_refused(tmp_path, refused_session, capsys):
    import shutil

    session = tmp_path / "session"
    shutil.copytree(refused_session, session)
    path = session / "parameters.json"
    parameters = json.loads(path.read_text())
    parameters["controller"]["masses"][1] = math.nan
    path.write_text(json.dumps(parameters))  # NaN, as Python's json writes it
    assert export(session, tmp_path / "out", "--target", "c", "--distance", "0.9",
                  "--v-max", "2") == 2
    assert "not the one the session's state applied" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def craft(session: Path, change) -> None:
    """Edit the session's applied controller as an attacker would: in state.json with
    its SHA-256 recomputed, and parameters.json made to match."""
    from cmmsd.sessions.session import _digest

    state_path = session / "state.json"
    (session / "state.prev.json").unlink(missing_ok=True)  # no good state to fall back on
    document = json.loads(state_path.read_text())
    change(document["payload"]["applied"])
    document["sha256"] = _digest(document["payload"])
    state_path.write_text(json.dumps(document))
    path = session / "parameters.json"
    parameters = json.loads(path.read_text())
    parameters["controller"] = document["payload"]["applied"]
    parameters["state_sha256"] = document["sha256"]
    path.write_text(json.dumps(parameters))


def _over_estimated_load(applied) -> None:  # twice the load, gains kept consistent
    applied["masses"][1] *= 2.0


@pytest.mark.parametrize("change, message", [
    # caught by the state's own field checks, or by the export's re-validation
    (lambda a: a["masses"].__setitem__(1, math.nan), "applied.masses[1]=nan"),
    (lambda a: a.__setitem__("derivative_gain", 1e308),
     "controller.derivative_gain=1e+308: must follow from the masses"),
    (lambda a: a["masses"].__setitem__(1, 1e300), "controller.masses[1]=1e+300: must be within"),
    (lambda a: a.__setitem__("bandwidth", 1e9), "controller.bandwidth=1000000000.0: must be in"),
    (lambda a: a.__setitem__("jerk", -3.0), "applied.jerk=-3.0"),
    (lambda a: a.__setitem__("stability", "not checked"), "must say the session checked it"),
    (_over_estimated_load, "gives an unstable loop on the plant of masses"),
])
def test_export_checks_every_value_again_whatever_the_files_say(tmp_path, refused_session,
                                                                  capsys, change, message):
    import shutil

    session = tmp_path / "session"
    shutil.copytree(refused_session, session)
    craft(session, change)
    assert export(session, tmp_path / "out", "--target", "c", "--distance", "0.9",
                  "--v-max", "2", "--drive", "ideal") == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_an_output_folder_with_other_files_is_refused_and_nothing_is_left(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "main.c").write_text("int main(void) { return 0; }\n")
    assert export("paper-axis", out, "--target", "c", "--no-cascades") == 2
    assert "holds other files (main.c)" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["main.c"]
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith((".tmp", ".old"))] == []
    # an earlier export is replaced whole; one with a file added is refused
    fresh = tmp_path / "fresh"
    assert export("paper-axis", fresh, "--target", "c", "--no-cascades") == 0
    assert export("paper-axis", fresh, "--target", "c", "--no-cascades",
                  "--precision", "float") == 0
    assert "#define CMMSD_REAL float" in (fresh / "cmmsd_controller.h").read_text()
    assert export("paper-axis", fresh, "--target", "st", "--no-cascades") == 2
    assert "not 'export st'" in capsys.readouterr().err
    (fresh / "notes.txt").write_text("mine")
    assert export("paper-axis", fresh, "--target", "c", "--no-cascades") == 2
    assert "files added to it (notes.txt)" in capsys.readouterr().err
    assert (fresh / "notes.txt").read_text() == "mine"


def test_a_failure_while_writing_leaves_the_previous_export(tmp_path, monkeypatch):
    from cmmsd.io import export_files

    out = tmp_path / "out"
    assert export("paper-axis", out, "--target", "c", "--no-cascades") == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    real_fsync = os.fsync
    calls = []

    def failing_fsync(fd):
        calls.append(fd)
        if len(calls) == 3:
            raise OSError(28, "No space left on device")
        return real_fsync(fd)

    monkeypatch.setattr(export_files.os, "fsync", failing_fsync)
    assert export("paper-axis", out, "--target", "c", "--no-cascades",
                  "--precision", "float") == 2
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir() if p.name != "out"
            and not p.name.endswith(".lock")] == []


def test_export_json_and_files_are_written_with_the_users_umask(tmp_path, capsys):
    previous = os.umask(0o027)
    try:
        assert export("paper-axis", tmp_path / "out", "--target", "st", "--no-cascades",
                      "--json") == 0
    finally:
        os.umask(previous)
    document = json.loads(capsys.readouterr().out)
    assert document["schema"] == "cmmsd-export/1" and document["target"] == "st"
    assert document["acceleration_feedback"]["masses"] == list(S.initial_masses)
    assert document["move"]["segments"]["rows"][-1][1] == pytest.approx(S.distance)
    for path in (tmp_path / "out").iterdir():
        assert path.stat().st_mode & 0o777 == 0o640, path
    assert (tmp_path / "out").stat().st_mode & 0o777 == 0o750


def _load_example():
    spec = importlib.util.spec_from_file_location("learn_through_files", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.skipif(find_compiler() is None, reason="no C compiler on this machine")
def test_five_iterations_through_files_learn_what_the_reproduction_learns(tmp_path):
    """The loop of examples/learn_through_files.py, its session created with the
    export's cmmsd_session.toml, against cmmsd reproduce's learning with the same learner
    (its estimator study's "pooled, with friction terms"), in memory: with the same noise
    streams, and with the reproduction's own. Every log's estimate stays within 1 % of the
    axis's masses (with the session defaults, a 100 Hz low-pass, m2 drifted to +0.8 to
    +2.3 % in six seeds; with the export's settings at 100 Hz, this seed's loop leaves the
    in-memory learner's masses by 1.4 %)."""
    pytest.importorskip("cffi")
    from cmmsd.experiments.estimators import learners
    from cmmsd.learning import run_jerk_tuning

    example = _load_example()
    iterations = 5
    seed = 2
    parameters = example.learn_through_files(tmp_path, S, iterations=iterations, seed=seed)
    masses = np.array(parameters["masses"])
    jerk = parameters["controller"]["jerk"]
    assert parameters["controller"]["refused"] is None
    assert len(parameters["logs"]) == iterations
    state = json.loads((tmp_path / "session" / "state.json").read_text())["payload"]
    for entry in state["history"]:
        estimate = np.array([entry["parameters"]["m1"], entry["parameters"]["m2"]])
        assert np.all(np.abs(estimate / np.array(S.chain.masses) - 1) <= 0.01), entry["log"]

    def in_memory(streams):
        def trial(m, j):
            move = plan_move(S.distance, S.v_max, S.a_max, j)
            return simulate(S.chain, AccelerationFeedback.from_bandwidth(m, S.bandwidth), move,
                            S.n_samples, period=S.period, friction=S.friction,
                            sensors=S.sensors, actuator=S.drive,
                            rng=np.random.default_rng(next(streams))), move
        records = run_jerk_tuning(trial, learners(S)["pooled, with friction terms"](),
                                  iterations,
                                  stiffnesses=S.chain.stiffnesses, a_max=S.a_max)
        learned = np.array(records[-1].learned_masses)
        return learned, jerk_from_masses(learned, S.chain.stiffnesses, S.a_max)

    same_noise = in_memory(iter(np.random.SeedSequence(seed).spawn(iterations)))
    # the reproduction's estimator study draws its streams so (index 2: that learner;
    # 1: the servo-and-jerk learning)
    reproduction = in_memory(iter(np.random.SeedSequence([0, 2, 1]).spawn(S.n_iterations)))
    for reference_masses, reference_jerk in (same_noise, reproduction):
        assert np.all(np.abs(masses / reference_masses - 1) <= 0.01), (masses, reference_masses)
        assert abs(jerk / reference_jerk - 1) <= 0.01, (jerk, reference_jerk)
    assert np.all(np.abs(masses / np.array(S.chain.masses) - 1) <= 0.01)
    # each iteration's code was exported from the session as it stood
    codes = sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("code-"))
    assert codes == [f"code-{i}" for i in range(iterations + 1)]
    final = json.loads((tmp_path / f"code-{iterations}" / "export.json").read_text())
    assert final["acceleration_feedback"]["masses"] == parameters["controller"]["masses"]


def test_an_export_while_cmmsd_learn_writes_the_session_is_refused(tmp_path, refused_session,
                                                                   capsys):
    import subprocess
    import sys

    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time\nfrom cmmsd.io.locking import exclusive\n"
         f"with exclusive({str(refused_session)!r}, 'session'):\n"
         "    print('locked', flush=True)\n    time.sleep(30)\n"],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        assert export(refused_session, tmp_path / "out", "--target", "c", "--distance",
                      "0.9", "--v-max", "2", "--no-cascades") == 2
        assert "is being written by process" in capsys.readouterr().err
        assert not (tmp_path / "out").exists()
    finally:
        holder.kill()
        holder.wait()


@pytest.mark.skipif(find_compiler() is None, reason="no C compiler on this machine")
def test_a_log_says_which_controller_wrote_it_and_learn_checks_it(tmp_path, capsys):
    """The generated logger's first line names the export and the session state its
    controller came from; cmmsd learn records it and warns when a log was written by
    another controller than the one the session applies (an older export)."""
    pytest.importorskip("cffi")
    from cmmsd.io.logs import log_identity

    example = _load_example()
    parameters = example.learn_through_files(tmp_path, iterations=2)
    session = tmp_path / "session"
    state = json.loads((session / "state.json").read_text())
    identities = [entry.get("identity") for entry in state["payload"]["history"]]
    assert identities[0]["session"] is None  # the scenario's export: no session yet
    assert identities[1]["session"] == identities[1]["applied"] and identities[1]["matches"]
    exported = json.loads((tmp_path / "code-1" / "export.json").read_text())
    assert identities[1]["session"] == exported["provenance"]["session state"].split()[-1]
    assert parameters["state_sha256"] != identities[1]["session"]  # the session moved on
    # a new trial of the old code (code-1), learned now: written by another controller
    stale = tmp_path / "stale.csv"
    example.trial_on_the_machine(tmp_path / "code-1", stale, S,
                                 np.random.SeedSequence(99))
    assert log_identity(stale)["session"] == identities[1]["session"]
    capsys.readouterr()
    assert main(["learn", str(session), str(stale)]) in (0, 3)
    err = capsys.readouterr()
    assert "was written by the controller of export" in err.out + err.err
    last = json.loads((session / "state.json").read_text())["payload"]["history"][-1]
    assert last["identity"]["matches"] is False
