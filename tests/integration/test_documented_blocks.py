"""Every command block of README.md and docs/*.md runs as written (issue 26, item 3): each
document's blocks in order, in one folder, as a user reading it top to bottom would, with
the files a user would have beside them (a log, Klipper's raw files, a drive trace, the
measured data at ../shared/data). Every `cmmsd` line must exit 0; Python blocks are run.

What the folder is given, and the lines not run, are stated here:

- `LOG.csv`: a force-driven accelerometer log in cmmsd's CSV layout (modes at 8.2 and
  37 Hz); `raw_data_x_{0,1,2}.csv`: Klipper raw records of a printer-like axis under
  Klipper's default sweep;
  `axis2/`: a session learned from a Section V log (the README's "your session");
  `../shared` and `examples/` linked to the real ones.
- docs/export.md: steps 2-3 happen on the drive. Here the exported code is compiled and
  run on the simulated axis (`examples/learn_through_files.py`'s `trial_on_the_machine`),
  and its logger writes `trial-1.csv`. The cross-compile line is not run (its `...`
  stands for the user's start-up code; the code runs on an emulated Cortex-M in
  tests/integration/test_target_selftest.py).
- docs/log-schema.md: the page's schema and two traces in its layout
  (tests/integration/test_log_schema_docs.py writes them).
- Not run: `--scheduler tcp://host:8786` (a Dask cluster this suite does not have; the
  Dask path is tested on a local cluster in tests/integration/test_sweeps.py), and
  `make demo` / `make test` (what CI runs).

Slow (about a minute): `make test-slow` and CI run it."""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ..shared_data import SHARED_DATA, missing_reason

ROOT = Path(__file__).resolve().parents[2]
DOCUMENTS = ["README.md", "docs/export.md", "docs/log-schema.md"]
NOT_RUN = {"tcp://host": "a Dask cluster", "arm-none-eabi-gcc": "the target's cross-compile",
           "make demo": "what CI runs", "make test": "what CI runs"}

pytestmark = pytest.mark.slow


def blocks(document: str) -> list[tuple[str, str]]:
    """The document's command and Python blocks, in order: (language, text)."""
    found = re.findall(r"```([a-z]*)\n(.*?)```", (ROOT / document).read_text(), re.S)
    return [(language, text) for language, text in found
            if language == "python" or re.search(r"^\s*(cmmsd|make) ", text, re.M)]


def commands(text: str) -> list[str]:
    """The shell lines of a block: continuations joined, comments and blank lines left."""
    lines = [raw.strip() for raw in text.replace("\\\n", " ").splitlines()]
    return [line for line in lines if line and not line.startswith("#")]


def test_the_documents_have_blocks_that_run():
    assert DOCUMENTS == ["README.md", *sorted(
        f"docs/{p.name}" for p in (ROOT / "docs").glob("*.md") if blocks(f"docs/{p.name}"))]
    assert sum(len(blocks(d)) for d in DOCUMENTS) >= 9


def _prepare(work: Path, document: str) -> None:
    from .test_sessions import section_v_log

    (work.parent / "shared").symlink_to(SHARED_DATA.parent)
    (work / "examples").symlink_to(ROOT / "examples")
    if document == "README.md":
        from ..reference.test_mode_identification import modal_record
        from ..unit.test_vibration_reader import write_klipper_raw

        period, n = 1e-3, 60_000
        y, u = modal_record([8.2, 37.0], [0.03, 0.05], [0.02, 0.01], period, n, seed=1)
        t = np.arange(n) * period
        np.savetxt(work / "LOG.csv", np.column_stack([t, 0 * t, 100 * u, 0 * t, y]),
                   delimiter=",", header="t,encoder,force,reference,accelerometer_2",
                   comments="", fmt="%.9g")
        from cmmsd.analysis.excitation import SweepInput

        from ..reference.test_sweep_input import toolhead_acceleration

        rate = 3200.0
        for seed in range(3):  # Klipper's default sweep (5-135 Hz at 1 Hz/s: 130 s)
            y = toolhead_acceleration([(43.0, 0.06, 0.6), (64.0, 0.09, 0.4)], SweepInput(),
                                      noise=0.05, seed=seed, rate=rate)
            write_klipper_raw(work / f"raw_data_x_{seed}.csv", np.arange(y.size) / rate,
                              y * 1e3, y=np.random.default_rng(seed).normal(size=y.size) * 50.0)
        from cmmsd.sessions import ingest, open_session, write_parameters

        from .test_sessions import section_v_settings

        session = open_session(work / "axis2", section_v_settings(work))
        ingest(session, section_v_log(work, "axis2-trial.csv", 0))
        write_parameters(session)
    elif document == "docs/log-schema.md":
        import json

        from .test_log_schema_docs import documented_schema, drive_trace

        (work / "drive-schema.json").write_text(json.dumps(documented_schema()))
        for i in (1, 2):
            drive_trace(work / f"trace{i}.csv", i)


def _after(work: Path, line: str) -> None:
    """What happens between a document's lines outside cmmsd: the drive's trial."""
    if line.startswith("cmmsd export paper-axis --target c --out axis-c"):
        from cmmsd.experiments import PaperScenario

        spec = importlib.util.spec_from_file_location(
            "learn_through_files", ROOT / "examples" / "learn_through_files.py")
        example = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(example)
        example.trial_on_the_machine(work / "axis-c", work / "trial-1.csv", PaperScenario(),
                                     np.random.SeedSequence(1))


@pytest.mark.shared_data
@pytest.mark.parametrize("document", DOCUMENTS)
def test_every_block_runs_as_written(tmp_path, document):
    if document == "docs/export.md":
        pytest.importorskip("cffi")
        if shutil.which("cc") is None and shutil.which("gcc") is None:
            pytest.skip("no C compiler: the drive's trial is the compiled export")
    reason = missing_reason()
    if reason is not None:
        pytest.skip(reason)
    work = tmp_path / "work"
    work.mkdir()
    _prepare(work, document)
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}"
                                 f"{os.environ.get('PATH', '')}", "COLUMNS": "100"}
    ran = 0
    for language, text in blocks(document):
        if language == "python":
            completed = subprocess.run([sys.executable, "-c", text], cwd=work, env=env,
                                       capture_output=True, text=True, timeout=600)
            assert completed.returncode == 0, f"{document}: python block:\n{completed.stderr}"
            ran += 1
            continue
        for line in commands(text):
            if any(marker in line for marker in NOT_RUN):
                continue
            completed = subprocess.run(["bash", "-c", line], cwd=work, env=env,
                                       capture_output=True, text=True, timeout=600)
            assert completed.returncode == 0, (f"{document}: `{line}` exited "
                                               f"{completed.returncode}:\n{completed.stderr}")
            _after(work, line)
            ran += 1
    assert ran >= 4
