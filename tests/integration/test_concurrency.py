"""Two writers on one session or one sweep folder: the second is refused with a clear
error naming the first, and nothing reported as done is lost (20 trials of each)."""

import json
import multiprocessing
import subprocess
import sys
import textwrap

import pytest

from cmmsd.io.locking import FolderLockedError, exclusive
from cmmsd.sessions import SessionError, SessionSettings, ingest, open_session

from .test_cli import cmmsd_command
from .test_sessions import section_v_log, two_mass_schema

TRIALS = 20
SWEEP_TRIALS = 10  # each spawns two sweeps with their workers: about 9 s a trial


def settings(schema):
    return SessionSettings(log_schema=schema, n_masses=2, prior_masses=(100.0, 10.0),
                           prior_std=100.0, measurement_std=5.0)


def _writer(args):
    """One process: open the session and ingest its log, as ``cmmsd learn`` does (the
    folder's lock held for the whole call), once both writers are at the barrier."""
    folder, schema, log, barrier = args
    barrier.wait(timeout=60)
    try:
        with exclusive(folder, "session"):
            session = open_session(folder, settings(schema))
            return ("ingested", log) if ingest(session, log) else ("skipped", log)
    except FolderLockedError as error:
        return ("locked", str(error))
    except SessionError as error:
        return ("changed", str(error))


def _api_writer(args):
    """The same without the command's lock: the save's own check must catch the race."""
    folder, schema, log, barrier = args
    session = open_session(folder, settings(schema))
    barrier.wait(timeout=60)
    try:
        return ("ingested", log) if ingest(session, log) else ("skipped", log)
    except (FolderLockedError, SessionError) as error:
        return ("refused", str(error))


@pytest.mark.parametrize("writer", [_writer, _api_writer])
def test_two_writers_on_one_session_lose_nothing(tmp_path, writer):
    schema = two_mass_schema(tmp_path, unit_checks=False)
    logs = [str(section_v_log(tmp_path, f"log{i}.csv", i)) for i in range(2 * TRIALS)]
    folder = str(tmp_path / "session")
    open_session(folder, settings(schema))  # created before the race: its settings fixed
    context = multiprocessing.get_context("spawn")
    reported, refusals = [], []
    with context.Manager() as manager, context.Pool(2) as pool:
        for trial in range(TRIALS):
            barrier = manager.Barrier(2)
            outcomes = pool.map(writer, [(folder, schema, logs[2 * trial + k], barrier)
                                         for k in range(2)])
            reported += [log for what, log in outcomes if what == "ingested"]
            refusals += [text for what, text in outcomes if what != "ingested"]
    history = {entry["log"] for entry in open_session(folder).history}
    assert {log.rsplit("/", 1)[-1] for log in reported} <= history  # nothing reported lost
    assert len(history) == len(reported)
    assert reported, "no writer ever got through"
    for text in refusals:  # every refusal says why, and what to do
        assert ("is being written by process" in text) or ("changed by another writer" in text) \
            or ("created by another writer meanwhile (process" in text)
    if writer is _api_writer:  # both loaded the same state: exactly one save may win
        assert len(refusals) == TRIALS and len(reported) == TRIALS


def test_a_second_learn_command_is_refused_naming_the_first(tmp_path):
    schema = two_mass_schema(tmp_path, unit_checks=False)
    log = section_v_log(tmp_path, "log.csv", 0)
    folder = tmp_path / "session"
    holder = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(f"""
            import sys, time
            from cmmsd.io.locking import exclusive
            with exclusive({str(folder)!r}, "session"):
                print("holding", flush=True)
                sys.stdin.readline()
        """)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "holding"
        completed = subprocess.run(cmmsd_command() + ["learn", str(folder), str(log),
                                                      "--schema", schema, "--masses", "2",
                                                      "--prior-masses", "100", "10"],
                                   capture_output=True, text=True, timeout=300)
    finally:
        holder.communicate("\n", timeout=30)
    assert completed.returncode == 2
    assert f"is being written by process {holder.pid}" in completed.stderr
    assert "Traceback" not in completed.stderr
    assert not (folder / "state.json").exists()  # the refused call wrote nothing


SWEEP = """
import json, sys
from cmmsd.io.locking import FolderLockedError
from cmmsd.sweep import parse_sweep, run_sweep

def main():
    try:
        outcome = run_sweep(parse_sweep(json.loads(sys.argv[1])), sys.argv[2], workers=1)
        print(json.dumps({"computed": outcome.computed, "failed": outcome.failed}))
    except FolderLockedError as error:
        print(json.dumps({"locked": str(error)}))

if __name__ == "__main__":
    main()
"""


@pytest.mark.slow
def test_two_sweeps_on_one_folder_lose_no_row(tmp_path):
    import pyarrow.parquet as pq

    from cmmsd.io.catalog import robustness_sweep

    document = robustness_sweep(quick=True)
    document["sweep"]["axes"] = document["sweep"]["axes"][:1]
    document["sweep"]["axes"][0]["values"] = [0.0, 0.1, 0.2]
    document["sweep"]["replicates"] = 1
    document["scenario"]["iterations"] = 1
    script = tmp_path / "sweep_writer.py"
    script.write_text(SWEEP)
    for trial in range(SWEEP_TRIALS):
        out = tmp_path / f"sweep{trial}"
        writers = [subprocess.Popen([sys.executable, str(script), json.dumps(document),
                                     str(out)], stdout=subprocess.PIPE, text=True)
                   for _ in range(2)]
        outcomes = [json.loads(w.communicate(timeout=300)[0].strip().splitlines()[-1])
                    for w in writers]
        ran = [o for o in outcomes if "computed" in o]
        assert ran, outcomes
        for o in outcomes:
            if "locked" in o:
                assert "is being written by process" in o["locked"]
        rows = pq.read_table(out / "results.parquet").to_pylist()
        assert sorted(r["point"] for r in rows) == [0, 1, 2]
        assert all(r["status"] == "ok" for r in rows)
        parts = sum(pq.read_metadata(p).num_rows for p in (out / "points").glob("part-*"))
        assert parts == sum(o["computed"] for o in ran) == 3


def test_the_loser_of_a_race_to_create_a_session_is_told_who_created_it(tmp_path):
    """Issue 27, item 6: the winner may finish before the loser saves, so the lock no
    longer names it; the state's journal does."""
    import os

    schema = two_mass_schema(tmp_path, unit_checks=False)
    folder = tmp_path / "session"
    first = open_session(folder, settings(schema))
    second = open_session(folder, settings(schema))  # both saw no state
    ingest(first, section_v_log(tmp_path, "a.csv", 1))
    with pytest.raises(SessionError, match=rf"created by another writer meanwhile "
                                           rf"\(process {os.getpid()} "):
        ingest(second, section_v_log(tmp_path, "b.csv", 2))
    assert [e["log"] for e in open_session(folder).history] == ["a.csv"]
