"""Sweeps end to end: the same table on a Dask cluster as on the local pool, a killed
sweep resumed without recomputing or duplicating a point, failing and timed-out points
recorded while the others complete, and the CLI."""

import json
import os
import signal
import subprocess
import time

import numpy as np
import pyarrow.parquet as pq
import pytest

from cmmsd.sweep import ResultStore, parse_sweep, run_sweep
from cmmsd.sweep.runner import shutdown_idle_pools

from .test_cli import cmmsd_command

COMPARED = ["point", "replicate", "status", "learner", "axis.sensors.accelerometer_noise",
            "mass_error", "jerk_error", "cycle_time", "iterations_to_2pct", "learned_m1",
            "learned_m2"]


def small_sweep(**sweep):
    return {"kind": "sweep", "name": "small", "seed": 11,
            "sweep": {"axes": [{"key": "axis.sensors.accelerometer_noise",
                                "values": [0.0, 0.05]},
                               {"key": "learner", "values": ["paper", "pooled"]}],
                      "replicates": 2, "points_per_task": 2,
                      "metrics": ["mass_error", "jerk_error", "cycle_time",
                                  "iterations_to_2pct", "learned_m1", "learned_m2"], **sweep},
            "scenario": {"iterations": 2}}


def table(folder):
    return pq.read_table(folder / "results.parquet")


def assert_same(a, b):
    for name in COMPARED:
        x, y = a.column(name).to_pylist(), b.column(name).to_pylist()
        if isinstance(x[0], float):
            np.testing.assert_array_equal(np.array(x), np.array(y), err_msg=name)  # bit for bit
        else:
            assert x == y, name


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "out"
    outcome = run_sweep(parse_sweep(small_sweep()), out, workers=2)
    return out, outcome


def test_a_local_sweep_runs_every_point_once(local_run):
    out, outcome = local_run
    assert outcome.computed == 8 and outcome.skipped == 0 and outcome.failed == 0
    t = table(out)
    assert t.column("point").to_pylist() == list(range(8))
    assert set(t.column("status").to_pylist()) == {"ok"}
    assert t.column("cmmsd_version").to_pylist()[0]
    # a rerun of the same sweep finds everything done and computes nothing
    again = run_sweep(parse_sweep(small_sweep()), out, workers=2)
    assert again.computed == 0 and again.skipped == 8
    assert_same(table(out), t)


def test_dask_gives_the_same_table_bit_for_bit(local_run, tmp_path):
    from distributed import LocalCluster

    out, _ = local_run
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        outcome = run_sweep(parse_sweep(small_sweep()), tmp_path / "dask",
                            scheduler=cluster.scheduler_address)
    assert outcome.computed == 8
    assert_same(table(tmp_path / "dask"), table(out))


def test_failing_and_timed_out_points_are_recorded_and_the_rest_complete(tmp_path):
    # the paper's filter, started from twice the true masses, learns a negative load mass
    # on this axis (a LearningError): a point that fails while the others run
    data = small_sweep()
    data["sweep"]["axes"] = [{"key": "initial_mass_error", "values": [0.0, 1.0]},
                             {"key": "learner", "values": ["paper", "pooled"]}]
    data["sweep"]["replicates"] = 1
    outcome = run_sweep(parse_sweep(data), tmp_path / "fail", workers=2)
    t = table(tmp_path / "fail").to_pylist()
    failed = [r for r in t if r["status"] != "ok"]
    assert outcome.computed == 4 and outcome.failed == len(failed) == 1
    assert failed[0]["learner"] == "paper" and failed[0]["initial_mass_error"] == 1.0
    assert "LearningError" in failed[0]["error"] and "must stay > 0 kg" in failed[0]["error"]
    assert np.isnan(failed[0]["mass_error"])
    assert all(np.isfinite(r["mass_error"]) for r in t if r["status"] == "ok")

    timed = small_sweep(timeout=1e-6)
    outcome = run_sweep(parse_sweep(timed), tmp_path / "timeout", workers=1)
    statuses = table(tmp_path / "timeout").column("status").to_pylist()
    assert statuses == ["timeout"] * 8 and outcome.failed == 8


@pytest.mark.slow  # a sweep killed and resumed twice: 10 s
def test_a_killed_sweep_resumes_without_recomputing_or_duplicating(tmp_path):
    data = small_sweep(points_per_task=1)
    data["sweep"]["replicates"] = 6  # 24 points, one per task
    spec = tmp_path / "spec.toml"
    import tomli_w

    spec.write_text(tomli_w.dumps(data))
    out = tmp_path / "out"
    command = cmmsd_command() + ["sweep", str(spec), "--out", str(out), "--workers", "1"]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               start_new_session=True)
    parts = out / "points"
    deadline = time.time() + 120
    while time.time() < deadline and len(list(parts.glob("part-*.parquet"))) < 3:
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGKILL)  # the sweep and its worker, mid-run
    process.wait()
    done_before = len(list(parts.glob("part-*.parquet")))
    assert 3 <= done_before < 24
    sweep = parse_sweep(data)
    # what the kill left is readable: whole parts only
    assert len(ResultStore(out, sweep).table()) == done_before
    completed = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert completed.returncode == 0, completed.stderr
    assert f"{24 - done_before} computed, {done_before} done before" in \
        " ".join(completed.stdout.split())
    rows = sum(pq.read_metadata(p).num_rows for p in parts.glob("part-*.parquet"))
    assert rows == 24  # nothing computed twice
    assert table(out).column("point").to_pylist() == list(range(24))


def test_cli_sweep_writes_the_table_summary_report_and_figure(tmp_path):
    import tomli_w

    spec = tmp_path / "small.toml"
    spec.write_text(tomli_w.dumps(small_sweep()))
    out = tmp_path / "out"
    completed = subprocess.run(cmmsd_command() + ["sweep", str(spec), "--out", str(out),
                                                  "--workers", "2", "--json"],
                               capture_output=True, text=True, timeout=300)
    assert completed.returncode == 0, completed.stderr
    printed = json.loads(completed.stdout)  # --json: the outcome and summary on stdout
    assert printed["computed"] == 8 and printed["summary"]["points"] == 8
    summary = json.loads((out / "summary.json").read_text())
    assert summary["points"] == 8 and summary["ok"] == 8
    assert [r["value"] for r in summary["axes"]["learner"]] == ["paper", "pooled"]
    pooled = summary["axes"]["learner"][1]["mass_error"]
    paper = summary["axes"]["learner"][0]["mass_error"]
    assert pooled["mean"] < paper["mean"]  # the measured ordering of the estimator study
    assert "| learner |" in (out / "report.md").read_text()
    assert (out / "sweep.png").stat().st_size > 10_000
    assert len(table(out)) == 8


def test_cli_refuses_a_bad_sweep_before_any_work(tmp_path):
    spec = tmp_path / "bad.toml"
    spec.write_text('kind = "sweep"\n[[sweep.axes]]\nkey = "axis.sensors.noise"\n'
                    'values = [1.0]\n')
    completed = subprocess.run(cmmsd_command() + ["sweep", str(spec), "--out",
                                                  str(tmp_path / "out")],
                               capture_output=True, text=True, timeout=120)
    assert completed.returncode == 2
    assert "bad.toml: scenario.axis.sensors.noise" in completed.stderr
    assert not (tmp_path / "out").exists()


def test_scenario_show_gives_a_file_the_commands_run(tmp_path):
    shown = subprocess.run(cmmsd_command() + ["scenario", "show", "paper-axis"],
                           capture_output=True, text=True, timeout=120)
    assert shown.returncode == 0
    path = tmp_path / "axis.toml"
    path.write_text(shown.stdout.replace("distance = 0.9", "distance = 0.5"))
    completed = subprocess.run(cmmsd_command() + ["simulate", "--scenario", str(path),
                                                  "--out", str(tmp_path / "sim")],
                               capture_output=True, text=True, timeout=300)
    assert completed.returncode == 0, completed.stderr
    summary = json.loads((tmp_path / "sim" / "results.json").read_text())
    assert summary["scenario"] == "paper"
    assert summary["cycle_planned"] < 1.0  # the 500 mm move of the file, not 900 mm


def _child_pids(pid: int | str = "self") -> list[int]:
    """This process's descendants: the pool's workers are the forkserver's children."""
    pids = []
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as handle:
                pids += [int(p) for p in handle.read().split()]
    except FileNotFoundError:  # ended meanwhile
        return []
    return pids + [q for p in pids for q in _child_pids(p)]


@pytest.mark.skipif(not os.path.exists("/proc/self/task"), reason="needs Linux /proc")
def test_a_local_worker_that_dies_is_replaced_and_nothing_is_lost(tmp_path):
    import threading

    data = small_sweep(points_per_task=1)
    data["sweep"]["replicates"] = 5  # 20 points, one per task
    data["scenario"]["iterations"] = 5  # slow enough that the kill lands mid-sweep
    sweep = parse_sweep(data)
    out = tmp_path / "out"
    result = {}
    shutdown_idle_pools()  # workers kept by earlier sweeps of this process: this one's own
    before = set(_child_pids())
    runner = threading.Thread(target=lambda: result.setdefault(
        "outcome", run_sweep(sweep, out, workers=1)))
    runner.start()
    deadline = time.time() + 120
    while time.time() < deadline and len(list((out / "points").glob("part-*.parquet"))) < 2:
        time.sleep(0.05)
    def command(pid: int) -> bytes:
        with open(f"/proc/{pid}/cmdline", "rb") as handle:
            return handle.read()

    def is_worker(pid: int) -> bool:  # not multiprocessing's resource tracker or server
        if b"resource_tracker" in command(pid):
            return False
        if b"forkserver" in command(pid):  # the server's children are the workers
            with open(f"/proc/{pid}/stat") as handle:
                parent = int(handle.read().rsplit(")", 1)[1].split()[1])
            return b"forkserver" in command(parent)
        return True

    workers = [p for p in _child_pids() if p not in before and is_worker(p)]
    assert workers, "the pool's worker process was not found"
    done_at_kill = len(list((out / "points").glob("part-*.parquet")))
    assert runner.is_alive() and done_at_kill < 20  # the kill lands mid-sweep
    for pid in workers:
        os.kill(pid, signal.SIGKILL)  # the worker dies mid-sweep
    runner.join(timeout=300)
    outcome = result["outcome"]
    t = table(out)
    assert t.column("point").to_pylist() == list(range(20))
    assert set(t.column("status").to_pylist()) == {"ok"}  # the lost tasks were rerun
    assert outcome.computed == 20
    rows = sum(pq.read_metadata(p).num_rows for p in (out / "points").glob("part-*.parquet"))
    assert rows == 20


def test_a_second_local_sweep_reuses_the_workers_and_a_dead_idle_one_is_replaced(tmp_path):
    """The workers a local sweep started are kept for the next sweep of the process (its
    fixed cost is then Dask's, bench/sweep.py), with the same table; a kept pool whose
    worker died while idle is not reused: the next sweep starts its own and completes."""
    from cmmsd.sweep import runner

    runner.shutdown_idle_pools()
    sweep = parse_sweep(small_sweep(points_per_task=1))
    run_sweep(sweep, tmp_path / "first", workers=2)
    key = (2, runner.pool_context().get_start_method())
    kept = runner._IDLE_POOLS[key]
    run_sweep(sweep, tmp_path / "second", workers=2)
    assert runner._IDLE_POOLS[key] is kept  # taken, used and kept again
    assert_same(table(tmp_path / "second"), table(tmp_path / "first"))
    for process in list(kept._processes.values()):
        os.kill(process.pid, signal.SIGKILL)
    deadline = time.time() + 30
    while not kept._broken and time.time() < deadline:
        time.sleep(0.05)
    assert kept._broken
    outcome = run_sweep(sweep, tmp_path / "third", workers=2)
    assert outcome.failed == 0 and runner._IDLE_POOLS[key] is not kept
    assert_same(table(tmp_path / "third"), table(tmp_path / "first"))
    runner.shutdown_idle_pools()
    assert runner._IDLE_POOLS == {}
