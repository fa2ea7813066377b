import os
import subprocess
import sys
from pathlib import Path

import pytest

from ..shared_data import require_shared_data

EXAMPLES = sorted((Path(__file__).parents[2] / "examples").glob("*.py"))


@pytest.mark.parametrize("script", EXAMPLES, ids=lambda p: p.name)
def test_example_runs(script):
    if script.name == "emps_identification.py":  # it reads the measured EMPS logs
        require_shared_data()
    if script.name == "learn_through_files.py":  # it compiles the exported C code
        from cmmsd.export.sil import find_compiler

        if find_compiler() is None:
            pytest.skip("no C compiler (cc, gcc, clang or $CC) on this machine")
    completed = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                               timeout=300, env={**os.environ, "CMMSD_EXAMPLE_QUICK": "1"})
    assert completed.returncode == 0, completed.stderr
    assert completed.stdout.strip()
    if script.name == "robustness_study.py":
        assert " 0 failed" in completed.stdout  # its workers ran every point


def test_the_shipped_robustness_sweep_is_the_builtin_one():
    import tomllib

    from cmmsd.io.catalog import robustness_sweep
    from cmmsd.io.scenario_files import to_plain

    shipped = tomllib.loads((EXAMPLES[0].parent / "robustness.toml").read_text())
    assert shipped == to_plain(robustness_sweep())
