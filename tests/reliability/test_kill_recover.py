"""`cmmsd learn` killed with SIGKILL at random moments: the session reopens to a state
that is the old or the new one, never half of one; parameters.json belongs to the state
it is read with after the next open; no temporary file is left; the logs reported as
ingested before the kill are all there."""

import json
import signal
import subprocess
import time

import numpy as np
import pytest

from cmmsd.sessions import open_session

from ..integration.test_cli import cmmsd_command
from ..integration.test_sessions import section_v_log, two_mass_schema


@pytest.mark.slow  # 20 s of kills at random moments: in make test-slow
def test_kills_at_random_moments_lose_nothing_and_leave_nothing(tmp_path):
    schema = two_mass_schema(tmp_path, unit_checks=False)
    logs = [str(section_v_log(tmp_path, f"log{i}.csv", i)) for i in range(6)]
    folder = tmp_path / "session"
    rng = np.random.default_rng(7)
    base = cmmsd_command() + ["learn", str(folder), "--schema", schema, "--masses", "2",
                              "--prior-masses", "100", "10"]
    reported = set()
    for kill in range(6):
        process = subprocess.Popen(base[:3] + logs + base[3:], stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, text=True)
        time.sleep(float(rng.uniform(1.0, 4.0)))  # start-up is about 1.5 s; logs follow
        process.send_signal(signal.SIGKILL)
        out, _ = process.communicate(timeout=60)
        reported |= {line.split(": ", 1)[1] for line in out.splitlines()
                     if line.startswith("ingested: ")}
        if not folder.exists():
            continue
        session = open_session(folder)  # recovers, tidies, rewrites a stale parameters.json
        history = {entry["log"] for entry in session.history}
        assert {log.rsplit("/", 1)[-1] for log in reported} <= history
        assert not list(folder.glob(".*.tmp"))
        if (folder / "parameters.json").exists():
            written = json.loads((folder / "parameters.json").read_text())
            assert written["state_sha256"] == session.seen
    # a last, uninterrupted run finishes the job
    completed = subprocess.run(base[:3] + logs + base[3:], capture_output=True, text=True,
                               timeout=300)
    assert completed.returncode in (0, 3), completed.stderr
    assert {e["log"] for e in open_session(folder).history} == {f"log{i}.csv" for i in range(6)}
