"""What a worker runs: a task of several points, each a learning run, each recorded.

Module-level and importing only the core, so that a process pool or a Dask worker can
unpickle a task by reference. A point that raises, or runs over its time, becomes a row
with its status and error; it never stops the task.
"""

from __future__ import annotations

import math
import os
import platform
import socket
import time
import traceback

import numpy as np

from ..experiments.learning_run import LearningRun, PointTimeout, run_learning_point
from ..io.scenario_files import from_plain
from .spec import replace_point


def versions() -> dict[str, str]:
    import numba
    import scipy

    from .. import __version__

    return {"cmmsd_version": __version__, "numpy_version": np.__version__,
            "scipy_version": scipy.__version__, "numba_version": numba.__version__,
            "python_version": platform.python_version()}


def run_task(base: dict, seed: int, timeout: float, metrics: list[str],
             items: list[tuple[int, int, dict]]) -> list[dict]:
    """Run the points ``(index, replicate, axis values)`` of one task; one row each."""
    run0 = from_plain(LearningRun, base, "sweep", "scenario")
    info = versions()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    rows = []
    for index, replicate, values in items:
        row = {"point": index, "replicate": replicate, "status": "ok", "error": "",
               "worker": worker, **info}
        started = time.perf_counter()
        try:
            run = replace_point(run0, values)
            result = run_learning_point(run, np.random.SeedSequence(seed, spawn_key=(index,)),
                                        timeout=timeout)
        except PointTimeout as error:
            row.update(status="timeout", error=str(error))
            result = {}
        except Exception as error:  # a failing point is recorded, never fatal
            row.update(status="error", error=f"{type(error).__name__}: {error}"[:2000])
            row["traceback"] = traceback.format_exc()[-4000:]
            result = {}
        row["elapsed"] = time.perf_counter() - started
        for name in metrics:
            value = result.get(name, math.nan)
            row[name] = float(value) if value is not None else math.nan
        rows.append(row)
    return rows


def noop_task(items: list) -> list:
    """A task that does no work: what scheduling alone costs (the benchmark)."""
    return [len(items)]
