"""Running a sweep: locally on a process pool, or on a Dask cluster; resumable.

The points not yet in the results folder are grouped into tasks (``points_per_task``,
or about 4 tasks per worker) and submitted; each task's rows are written as soon as it
comes back, so a sweep killed at any moment keeps every finished task, and rerunning it
skips them. One sweep writes to a folder at a time (an OS lock; a second is refused,
naming the first). Local runs use a process pool whose workers fork from a forkserver
that has imported the sweep's code and loaded its kernels once (:func:`pool_context`;
"spawn" where there is no forkserver; never plain fork: numba's threads and fork do not
mix), kept after the sweep for the next one in the same process (ended at exit, or by
:func:`shutdown_idle_pools`); a pool whose worker died is restarted and the unfinished
tasks are resubmitted. On Dask (``scheduler="tcp://host:port"``), tasks are submitted with
``pure=False``: Dask would otherwise take two identical calls for one and run it once,
and each task carries everything it needs (the base point as plain data, the seed, the
points' indices), so the same seeds give the same bits on either executor.
"""

from __future__ import annotations

import atexit
import concurrent.futures
import contextlib
import math
import multiprocessing
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ..io.locking import exclusive
from ..io.scenario_files import to_plain
from .spec import Sweep, SweepSpecError, chunks, task_size
from .store import ResultStore
from .worker import row, run_task


@dataclass(frozen=True)
class SweepOutcome:
    """What a run of a sweep did: points computed now, skipped (done before), failed
    (error or timeout, among the computed), and the results folder."""

    computed: int
    skipped: int
    failed: int
    folder: Path
    seconds: float
    warnings: tuple[str, ...] = ()  # parts found damaged or foreign and set aside


def connect(scheduler: str, timeout: float = 10.0):
    """A ``dask.distributed.Client`` to ``scheduler``, or a clear error before any work."""
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - dask[distributed] is a dependency
        raise SweepSpecError("scheduler", scheduler, "needs dask.distributed") from None
    # probe the address first: a Client whose construction fails still closes itself
    # from its finaliser, which waits 20 s and prints a traceback
    host, port = _scheduler_address(scheduler)
    import socket

    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as error:
        raise SweepSpecError("scheduler", scheduler,
                             f"cannot be reached ({type(error).__name__}: {error})") from None
    try:
        return Client(scheduler, timeout=f"{timeout}s", set_as_default=False)
    except (OSError, TimeoutError, ValueError) as error:
        raise SweepSpecError("scheduler", scheduler,
                             f"cannot be reached ({type(error).__name__}: {error})") from None


def _scheduler_address(scheduler: str) -> tuple[str, int]:
    """``tcp://host:port`` or ``host:port``, checked before anything connects."""
    text = scheduler[len("tcp://"):] if scheduler.startswith("tcp://") else scheduler
    host, _, port = text.rpartition(":")
    if "://" in text or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise SweepSpecError("scheduler", scheduler,
                             "must be a Dask scheduler address tcp://HOST:PORT (or HOST:PORT)")
    return host.strip("[]"), int(port)


def run_sweep(sweep: Sweep, out: str | os.PathLike[str], *, scheduler: str | None = None,
              client=None, workers: int | None = None,
              progress: Callable[[int, int], None] | None = None,
              connect_timeout: float = 10.0) -> SweepOutcome:
    """Run the points of ``sweep`` not yet in ``out``; write each task's rows as it ends.

    Args:
        scheduler: a Dask scheduler address; None runs on a local process pool.
        client: an existing ``distributed.Client`` (instead of ``scheduler``).
        workers: local processes (default: the CPUs).
        progress: called with (points finished in this run, points to run).
        connect_timeout: how long to try reaching the scheduler [s].
    """
    started = time.perf_counter()
    own_client = scheduler is not None and client is None
    if own_client:
        client = connect(scheduler, connect_timeout)  # before any work: an unreachable scheduler fails here
    try:
        with exclusive(out, "sweep folder"):  # a second sweep on the folder is refused
            return _run(sweep, out, client, workers, progress, started)
    finally:
        if own_client:
            client.close()


def _run(sweep, out, client, workers, progress, started) -> SweepOutcome:
    store = ResultStore(out, sweep)
    store.tidy()  # the caller holds the folder's lock
    done = store.done()
    todo = [p for p in sweep.points if p.index not in done]
    base = to_plain(sweep.base)
    spec = sweep.spec
    if client is not None:
        slots = sum(client.nthreads().values()) or 1
    else:
        slots = workers or os.cpu_count() or 1
    tasks = [[(p.index, p.replicate, p.values) for p in chunk]
             for chunk in chunks(todo, task_size(spec, len(todo), slots))]
    arguments = (base, sweep.seed, spec.timeout, list(spec.metrics))
    finished = failed = 0
    if progress:
        progress(0, len(todo))

    def record(rows: list[dict]) -> None:
        nonlocal finished, failed
        store.append(rows)
        finished += len(rows)
        failed += sum(row["status"] != "ok" for row in rows)
        if progress:
            progress(finished, len(todo))

    if tasks and client is not None:
        from distributed import as_completed

        futures = [client.submit(run_task, *arguments, task, pure=False) for task in tasks]
        try:
            for future in as_completed(futures, loop=client.loop):
                record(future.result())
        except BaseException:  # stopped: the cluster must not go on computing for nobody
            client.cancel(futures)
            raise
    elif tasks:
        _run_local(tasks, arguments, workers, record)
    if todo or not (store.folder / "results.parquet").exists():
        store.consolidate()
    return SweepOutcome(computed=finished, skipped=len(sweep.points) - len(todo),
                        failed=failed, folder=store.folder,
                        seconds=time.perf_counter() - started, warnings=tuple(store.warnings))


# one thread per worker for the BLAS and OpenMP pools: each worker process is one
# point at a time, and a BLAS pool per process would put 2 x cores threads on the cores
# (measured: 2 workers 4x slower than 1 with them; Dask's nanny sets the same)
SINGLE_THREADED = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
                   "NUMBA_NUM_THREADS": "1"}


@contextlib.contextmanager
def _environment(values: dict[str, str]):
    """Set environment variables for the processes started inside, then restore them."""
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def _run_local(tasks, arguments, workers, record, restarts: int = 2) -> None:
    with _environment(SINGLE_THREADED):  # the spawned workers inherit it
        _run_pool(tasks, arguments, workers, record, restarts)


def _ignore_interrupts(parent: int | None = None) -> None:
    """Worker initializer: Ctrl-C reaches the whole process group, but only the parent
    acts on it (it terminates the workers); a worker would print a traceback. And a
    worker dies with its parent, however the parent ends (``kill -9`` included): Linux's
    parent-death signal, checked against the parent's pid for a parent already gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent(parent)


PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent(parent: int | None) -> bool:
    """Ask the kernel to send SIGTERM to this process when its parent ends (Linux);
    exit at once if the parent ``parent`` has already ended. Whether it was set up."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) != 0:
            return False
    except (OSError, AttributeError):
        return False
    if parent is not None and not _alive(parent):  # it died before the call
        os._exit(1)
    return True


def _alive(pid: int) -> bool:
    """Whether process ``pid`` exists. A forkserver's worker is the server's child, not
    the sweep's: its parent's pid says nothing about the sweep, so the sweep's own pid
    is asked (the server ends with the sweep, and the kernel's parent-death signal then
    ends the worker)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, another user's (a reused pid)
        return True
    return True


# what the forkserver imports once, so each worker forks from a process that already
# holds the sweep's code and its loaded kernels (issue 24, item 3)
FORKSERVER_PRELOAD = ["cmmsd.sweep.preload"]


def pool_context():
    """The local pool's start method: a forkserver that preloads the sweep's code and
    kernels where the platform has one (each worker then starts in milliseconds, and
    the server once per process, not per sweep), else spawn. Never fork: numba's
    threads and fork do not mix, and the server forks before any kernel ran threads."""
    if "forkserver" in multiprocessing.get_all_start_methods():
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload(FORKSERVER_PRELOAD)
        return context
    return multiprocessing.get_context("spawn")


def _stop_workers(pool: concurrent.futures.ProcessPoolExecutor) -> None:
    """Terminate the pool's processes now, instead of letting the running tasks finish
    (which ``shutdown`` waits for: 13-21 s on a default sweep). The executor has no
    public way to do this before Python 3.14 (``terminate_workers``), hence its
    ``_processes``; the finished tasks' rows are already written."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    for process in processes:
        with contextlib.suppress(OSError, ValueError, AttributeError):
            process.terminate()
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        with contextlib.suppress(OSError, ValueError, AttributeError, AssertionError):
            process.join(timeout=1.0)
            if process.is_alive():
                process.kill()


# idle pools kept for the next local sweep of this process, by number of workers and start
# method (a sweep takes its pool out while it runs, so two sweeps at once never share one;
# issue 24, item 3: the workers' start is paid once per process, not once per sweep)
_IDLE_POOLS: dict[tuple[int, str], concurrent.futures.ProcessPoolExecutor] = {}
_IDLE_LOCK = threading.Lock()


def _take_pool(size: int, context) -> concurrent.futures.ProcessPoolExecutor:
    """An idle pool of ``size`` workers kept from an earlier sweep of this process, or a
    new one (a kept pool whose worker died while it was idle is not reused)."""
    with _IDLE_LOCK:
        pool = _IDLE_POOLS.pop((size, context.get_start_method()), None)
    if pool is not None and not getattr(pool, "_broken", False):
        return pool
    if pool is not None:
        pool.shutdown(wait=False, cancel_futures=True)
    return concurrent.futures.ProcessPoolExecutor(max_workers=size, mp_context=context,
                                                  initializer=_ignore_interrupts,
                                                  initargs=(os.getpid(),))


def _keep_pool(size: int, context, pool: concurrent.futures.ProcessPoolExecutor) -> None:
    """Keep a pool whose sweep ended well for the next sweep (one per size and start
    method: a second is shut down)."""
    key = (size, context.get_start_method())
    with _IDLE_LOCK:
        if key not in _IDLE_POOLS:
            _IDLE_POOLS[key] = pool
            return
    pool.shutdown(wait=True)


def shutdown_idle_pools() -> None:
    """End the workers kept for later sweeps (also done when the interpreter exits)."""
    with _IDLE_LOCK:
        pools = list(_IDLE_POOLS.values())
        _IDLE_POOLS.clear()
    for pool in pools:
        pool.shutdown(wait=True)


atexit.register(shutdown_idle_pools)


def _run_pool(tasks, arguments, workers, record, restarts: int) -> None:
    workers = workers or os.cpu_count() or 1
    pending = list(tasks)
    context = pool_context()
    for attempt in range(restarts + 1):
        size = min(workers, len(pending))
        pool = _take_pool(size, context)
        try:
            futures = {pool.submit(run_task, *arguments, task): task for task in pending}
            lost, finished = [], 0
            for future in concurrent.futures.as_completed(futures):
                try:
                    record(future.result())
                    finished += 1
                except concurrent.futures.process.BrokenProcessPool:
                    lost.append(futures[future])
        except BaseException:  # Ctrl-C, SIGTERM (see cmmsd.cli), an error in record
            _stop_workers(pool)
            raise
        if not lost:
            _keep_pool(size, context, pool)
            return
        pool.shutdown(wait=True)
        if finished == 0 and attempt == 0:
            raise SweepSpecError(
                "workers", f"{len(lost)} tasks", "died before any task finished: a script "
                "that runs a sweep on local processes must guard its top level with "
                "`if __name__ == \"__main__\":` (they are started with 'spawn'); what "
                "finished before is kept")
        pending = lost
    # the pool kept dying: record the points it could not run, so the sweep ends
    for task in pending:
        record([{**row(index, replicate, arguments[3], status="error",
                       error="the worker process died running this point's task"),
                 "elapsed": math.nan} for index, replicate, _ in task])
