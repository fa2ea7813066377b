"""A slow drift cannot walk a session into a controller that is unstable on the real
axis: each step passes the guard's look at its own spread and at the last applied
masses, but the anchor (the first trusted estimate) does not drift, and the total change
from it is held to the change budget. The two scenarios of the reliability audit."""

import json

import numpy as np
import pytest

from cmmsd.learning import StabilityGuard
from cmmsd.sessions import SessionSettings, ingest, open_session, write_parameters

from ..shared_data import data_file, needs_shared_data
from .test_sessions import section_v_log, two_mass_schema


def _controllers_after_each_log(session, logs):
    written = []
    for log in logs:
        ingest(session, log)
        path = write_parameters(session)
        written.append(json.loads(path.read_text())["controller"])
    return written


def drifting_accelerometer_logs(folder, count):
    """Section V trials whose accelerometer reads 0.88^k of the truth in log k."""
    logs = []
    for k in range(count):
        path = section_v_log(folder, f"log{k}.csv", 100 + k)
        table = np.genfromtxt(path, delimiter=",", names=True)
        table["accelerometer_2"] *= 0.88 ** k
        np.savetxt(path, table, delimiter=",", header=",".join(table.dtype.names), comments="")
        logs.append(path)
    return logs


def test_an_accelerometer_gain_drifting_12_percent_per_log_stops_at_the_budget(tmp_path):
    from cmmsd.experiments import PaperScenario

    s = PaperScenario()
    schema = two_mass_schema(tmp_path, unit_checks=False)
    logs = drifting_accelerometer_logs(tmp_path, 8)
    settings = SessionSettings(log_schema=schema, n_masses=2, prior_masses=(100.0, 10.0),
                               prior_std=100.0, measurement_std=5.0, bandwidth=s.bandwidth,
                               a_max=s.a_max, stiffnesses=s.chain.stiffnesses,
                               dampings=s.chain.dampings)
    session = open_session(tmp_path / "s", settings)
    written = _controllers_after_each_log(session, logs)
    true_axis = StabilityGuard(s.chain.stiffnesses, s.chain.dampings, s.bandwidth, s.period)
    # unguarded, the drifted estimate of the load mass is unstable on the real axis
    assert true_axis.spectral_radius(session.estimator.state.mean[:2], s.chain.masses) > 1.0
    for controller in written:  # every parameters.json is stable on the real axis
        assert true_axis.spectral_radius(controller["masses"], s.chain.masses) < 1.0
    reasons = [c["refused"] for c in written if c.get("refused")]
    assert reasons and all("beyond the change budget" in r for r in reasons)
    assert "the anchor" in written[-1]["stability"]


@needs_shared_data
def test_a_force_gain_creeping_2_5x_per_log_on_emps_stops_at_the_budget(tmp_path):
    import scipy.io

    source = scipy.io.loadmat(data_file("emps", "DATA_EMPS.mat"))
    data = {k: v for k, v in source.items() if not k.startswith("__")}
    logs = []
    for k in range(5):  # the current sensor's gain is 2.5^k of the truth in log k
        drifted = dict(data, vir=data["vir"] * 2.5 ** k,
                       qm=data["qm"] + 1e-9 * k)  # distinct bytes: a new log each time
        path = tmp_path / f"emps{k}.mat"
        scipy.io.savemat(path, drifted)
        logs.append(path)
    session = open_session(tmp_path / "s", SessionSettings())
    written = _controllers_after_each_log(session, logs)
    true_mass = written[0]["masses"]  # the first log is the machine as it is
    rigid = StabilityGuard((), (), SessionSettings().bandwidth, 1e-3)
    assert rigid.spectral_radius(session.estimator.state.mean[:1], true_mass) > 1.0
    for controller in written:
        assert rigid.spectral_radius(controller["masses"], true_mass) < 1.0
    reasons = [c["refused"] for c in written if c.get("refused")]
    assert reasons and all("beyond the change budget" in r for r in reasons)


def test_the_guard_checks_a_number_of_plants_polynomial_in_n():
    # its time is in bench/guard.py (about 0.1 s at N = 20; the full grid, 7^N plants,
    # took 215 s at N = 7)
    n = 20
    guard = StabilityGuard((1e5,) * (n - 1), (50.0,) * (n - 1), 2 * np.pi * 10, 1e-3)
    masses = np.full(n, 20.0)
    masses[0] = 200.0
    assert guard.refusal(masses, np.full(n, 0.5)) is None
    # the rule: each mass's line (7 points) and 64 corners, not 7^20 plants
    assert len(guard.box_plants(masses, np.full(n, 0.5))) == 7 * n + 64
    # and it still finds an unstable plant inside the box: a load three deviations light
    two = StabilityGuard((0.95e5,), (80.0,), 2 * np.pi * 10, 1e-3)
    assert "unstable" in two.refusal((200.0, 40.0), (0.0, 10.0))


@pytest.mark.parametrize("n", [2, 3])
def test_small_chains_keep_the_full_grid(n):
    guard = StabilityGuard((1e5,) * (n - 1), (50.0,) * (n - 1), 2 * np.pi * 10, 1e-3)
    assert len(guard.box_plants(np.full(n, 50.0), np.ones(n))) == 7 ** n


def _true_axis():
    from cmmsd.experiments import PaperScenario

    s = PaperScenario()
    return s, StabilityGuard(s.chain.stiffnesses, s.chain.dampings, s.bandwidth, s.period)


def _learn_options(schema, s, stiffness=True):
    options = ["--schema", schema, "--masses", "2", "--prior-masses", "100", "10",
               "--bandwidth-hz", repr(s.bandwidth / (2 * np.pi)), "--a-max", repr(s.a_max)]
    if stiffness:
        options += ["--stiffness", repr(s.chain.stiffnesses[0]),
                    "--damping", repr(s.chain.dampings[0])]
    return options


def test_one_call_cannot_accept_a_walk_and_one_accept_applies_one_named_change(tmp_path,
                                                                               capsys):
    """Issue 27 A: `learn S log0..log4 --accept-change` once ended at a radius of 3.48 on
    the true axis. Now --accept-change takes no logs, and applies exactly the change the
    last log was refused for, shown with its size."""
    from cmmsd.cli import main
    from cmmsd.sessions import NoChangeToAcceptError, accept_refused_change

    s, true_axis = _true_axis()
    schema = two_mass_schema(tmp_path, unit_checks=False)
    logs = [str(p) for p in drifting_accelerometer_logs(tmp_path, 5)]
    folder = tmp_path / "s"
    options = _learn_options(schema, s)
    assert main(["learn", str(folder), *logs, *options, "--accept-change"]) == 2
    assert "--accept-change=" in capsys.readouterr().err and not folder.exists()
    written, accepts = [], []
    for log in logs:  # one call per log; an operator who accepts every refused change
        code = main(["learn", str(folder), log, *options])
        printed = capsys.readouterr().out.replace("\n", "")
        written.append(json.loads((folder / "parameters.json").read_text())["controller"])
        if code == 3 and "change budget" in written[-1]["refused"]:
            assert "--accept-change" in printed
            assert f"cmmsd learn {folder} --accept-change" in written[-1]["refused"]
            code = main(["learn", str(folder), "--accept-change", "--json"])
            accepts.append(json.loads(capsys.readouterr().out)["accepted_change"])
            written.append(json.loads((folder / "parameters.json").read_text())["controller"])
            assert (code == 0) == accepts[-1]["accepted"]
        assert code in (0, 3)
    # each accept named one log's candidate and its size beyond the budget
    assert accepts and all(a["change"] > 0.25 and a["log"].startswith("log") for a in accepts)
    assert [a["accepted"] for a in accepts][:2] == [True, False]  # the walk stops
    # accepted changes are checked on the machine as commissioned, which none moves
    assert "as commissioned" in written[-1]["refused"] or "unstable" in written[-1]["refused"]
    for controller in written:
        assert true_axis.spectral_radius(controller["masses"], s.chain.masses) < 1.0
    from cmmsd.sessions import open_session as reopen

    session = reopen(folder)
    session.history[-1]["accept_change"] = True  # as if it had been accepted
    with pytest.raises(NoChangeToAcceptError):  # nothing left that a second call takes
        accept_refused_change(session)
    assert main(["learn", str(folder), logs[0], "--accept-change"]) == 2


def test_a_session_without_stiffness_keeps_the_budget_and_its_export_needs_unchecked(
        tmp_path, capsys):
    """Issue 27 B: without --stiffness/--damping the session had no anchor and so no
    budget; drifting -12 % per log it wrote controllers of radius 1.00025 and 1.00061 on
    the true axis, which export turned into C."""
    from cmmsd.cli import main

    s, true_axis = _true_axis()
    schema = two_mass_schema(tmp_path, unit_checks=False)
    folder = tmp_path / "s"
    written = []
    for log in drifting_accelerometer_logs(tmp_path, 8):
        main(["learn", str(folder), str(log), *_learn_options(schema, s, stiffness=False)])
        written.append(json.loads((folder / "parameters.json").read_text())["controller"])
    learned = json.loads((folder / "parameters.json").read_text())["masses"]
    assert true_axis.spectral_radius(learned, s.chain.masses) > 1.0  # unguarded: unstable
    for controller in written:
        assert true_axis.spectral_radius(controller["masses"], s.chain.masses) < 1.0
        assert controller["stability"].startswith("not checked")
    assert any("beyond the change budget" in (c.get("refused") or "") for c in written)
    capsys.readouterr()
    move = ["--target", "c", "--distance", "0.9", "--v-max", "2", "--force-limit", "800"]
    assert main(["export", str(folder), "--out", str(tmp_path / "c"), *move]) == 2
    assert "cannot check the stability" in capsys.readouterr().err
    assert main(["export", str(folder), "--out", str(tmp_path / "c"), *move, "--unchecked"]) \
        == 0
    assert "NOT CHECKED" in (tmp_path / "c" / "cmmsd_controller.h").read_text()
