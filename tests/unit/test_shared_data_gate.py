"""A user's fresh clone has no ../shared: its data tests skip, naming the folder; CI always
has it, so there its absence fails the run (issue 12)."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _run_emps_tests(ci: bool) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    env["CMMSD_SHARED_DATA"] = str(ROOT / "no-such-shared" / "data")
    if ci:
        env["CI"] = "true"
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider",
                           "tests/reference/test_emps.py"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)


def test_without_the_data_the_tests_skip_and_name_the_folder():
    completed = _run_emps_tests(ci=False)
    assert completed.returncode == 0, completed.stdout
    assert "3 skipped" in completed.stdout
    assert "no-such-shared/data is absent" in completed.stdout


def test_under_ci_the_absent_data_is_a_failure():
    completed = _run_emps_tests(ci=True)
    assert completed.returncode == 1, completed.stdout
    assert "CI must have it" in completed.stdout
