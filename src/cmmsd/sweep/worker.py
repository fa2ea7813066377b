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


VERSION_COLUMNS = ("cmmsd_version", "numpy_version", "scipy_version", "numba_version",
                   "python_version")


def versions() -> dict[str, str]:
    import numba
    import scipy

    from .. import __version__

    return dict(zip(VERSION_COLUMNS, (__version__, np.__version__, scipy.__version__,
                                      numba.__version__, platform.python_version())))


def row(index: int, replicate: int, metrics: list[str], *, status: str = "ok",
        error: str = "", worker: str = "", info: dict | None = None,
        result: dict | None = None) -> dict:
    """One point's row: identity, status and error, versions, and every kept metric (NaN
    where the point gave none)."""
    result = result or {}
    out = {"point": index, "replicate": replicate, "status": status, "error": error,
           "worker": worker, **(info or dict.fromkeys(VERSION_COLUMNS, ""))}
    for name in metrics:
        value = result.get(name)
        out[name] = math.nan if value is None else float(value)
    return out


def run_task(base: dict, seed: int, timeout: float, metrics: list[str],
             items: list[tuple[int, int, dict]]) -> list[dict]:
    """Run the points ``(index, replicate, axis values)`` of one task; one row each."""
    run0 = from_plain(LearningRun, base, "sweep", "scenario")
    info = versions()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    rows = []
    for index, replicate, values in items:
        started = time.perf_counter()
        status, error, trace, result = "ok", "", None, None
        try:
            run = replace_point(run0, values)
            result = run_learning_point(run, np.random.SeedSequence(seed, spawn_key=(index,)),
                                        timeout=timeout)
        except PointTimeout as failure:
            status, error = "timeout", str(failure)
        except Exception as failure:  # a failing point is recorded, never fatal
            status, error = "error", f"{type(failure).__name__}: {failure}"[:2000]
            trace = traceback.format_exc()[-4000:]
        rows.append({**row(index, replicate, metrics, status=status, error=error,
                           worker=worker, info=info, result=result),
                     "elapsed": time.perf_counter() - started, "traceback": trace})
    return rows


def noop_task(items: list) -> list:
    """A task that does no work: what scheduling alone costs (the benchmark)."""
    return [len(items)]
