"""Sweep benchmarks: the scaling of a real sweep over 1 and 2 local workers (and 2 Dask
workers), the fixed cost of a small sweep (forkserver, spawn, Dask), and the per-task
overhead of Dask against the process pool.

Run: python bench/sweep.py   (also from `make bench`)

Before timing, the 2-worker runs are checked to give the same table as the 1-worker run,
bit for bit.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from cmmsd.sweep import parse_sweep, run_sweep, runner
from cmmsd.sweep.worker import noop_task


def sweep_document(points: int) -> dict:
    return {"kind": "sweep", "name": "bench", "seed": 3,
            "sweep": {"axes": [{"key": "axis.sensors.accelerometer_noise",
                                "grid": [0.0, 0.2, points // 2]},
                               {"key": "learner", "values": ["paper", "pooled"]}],
                      "points_per_task": 2, "metrics": ["mass_error", "jerk_error"]},
            "scenario": {"iterations": 3}}


def timed_sweep(points: int, folder: Path, **executor) -> tuple[float, list]:
    sweep = parse_sweep(sweep_document(points))
    started = time.perf_counter()
    run_sweep(sweep, folder, **executor)
    seconds = time.perf_counter() - started
    table = pq.read_table(folder / "results.parquet")
    return seconds, table.column("mass_error").to_pylist()


def overhead_pool(tasks: int) -> float:
    context = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=context) as pool:
        list(pool.map(noop_task, [[0]] * 4))  # workers up
        started = time.perf_counter()
        futures = [pool.submit(noop_task, [i]) for i in range(tasks)]
        for future in concurrent.futures.as_completed(futures):
            future.result()
        return (time.perf_counter() - started) / tasks


def overhead_dask(client, tasks: int) -> float:
    from distributed import wait

    wait([client.submit(noop_task, [i], pure=False) for i in range(4)])  # workers up
    started = time.perf_counter()
    futures = [client.submit(noop_task, [i], pure=False) for i in range(tasks)]
    wait(futures)
    return (time.perf_counter() - started) / tasks


FIRST_SWEEP = """
import sys, time, tempfile
sys.path.insert(0, {bench!r})
from sweep import sweep_document
from cmmsd.sweep import parse_sweep, run_sweep, runner
with tempfile.TemporaryDirectory() as folder:
    started = time.perf_counter()
    run_sweep(parse_sweep(sweep_document(4)), folder + "/out", workers=2)
    print(time.perf_counter() - started)
"""


def fixed_costs(folder: Path, client) -> dict[str, float]:
    """The cost of a 4-point sweep (about 0.1 s of work) with 2 workers: in a new
    process (the forkserver starts and preloads: what each `cmmsd sweep` pays), again
    in the same process (the server is up), with spawned workers (the pool before issue
    24, the peer), and on the running Dask cluster."""
    import subprocess
    import sys

    script = FIRST_SWEEP.format(bench=str(Path(__file__).parent))
    first = min(float(subprocess.run([sys.executable, "-c", script], capture_output=True,
                                     text=True, check=True).stdout.split()[-1])
                for _ in range(3))

    def fresh_pool(name: str) -> float:  # the server up, the workers forked anew
        runner.shutdown_idle_pools()
        return timed_sweep(4, folder / name, workers=2)[0]

    timed_sweep(4, folder / "server-up", workers=2)
    kept = min(timed_sweep(4, folder / f"kept{i}", workers=2)[0] for i in range(3))
    again = min(fresh_pool(f"again{i}") for i in range(3))
    saved = runner.pool_context
    runner.pool_context = lambda: multiprocessing.get_context("spawn")
    try:  # spawned anew for every sweep, as before issue 24
        spawn = min(fresh_pool(f"spawn{i}") for i in range(3))
    finally:
        runner.pool_context = saved
        runner.shutdown_idle_pools()
    dask = min(timed_sweep(4, folder / f"dask{i}", client=client)[0] for i in range(3))
    return {"first": first, "kept": kept, "again": again, "spawn": spawn, "dask": dask}


def main() -> None:
    from distributed import Client, LocalCluster

    print(f"# machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}")
    points = 160
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        # the first run also fills numba's disk cache, so every timed run loads it alike
        run_sweep(parse_sweep(sweep_document(4)), folder / "warm", workers=1)
        # start-up: a sweep of 4 points (about 0.1 s of work) on a fresh pool (the pools
        # an earlier sweep of this process kept are ended first: each row pays its start,
        # as one `cmmsd sweep` does)
        runner.shutdown_idle_pools()
        start_one, _ = timed_sweep(4, folder / "start1", workers=1)
        runner.shutdown_idle_pools()
        start_two, _ = timed_sweep(4, folder / "start2", workers=2)
        runner.shutdown_idle_pools()
        one, reference = timed_sweep(points, folder / "one", workers=1)
        runner.shutdown_idle_pools()
        two, table_two = timed_sweep(points, folder / "two", workers=2)
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address=None) as cluster, Client(cluster) as client:
            dask_two, table_dask = timed_sweep(points, folder / "dask", client=client)
            dask_overhead = overhead_dask(client, 400)
            fixed = fixed_costs(folder, client)
        for name, table in (("2 workers", table_two), ("Dask", table_dask)):
            np.testing.assert_array_equal(np.array(table), np.array(reference), err_msg=name)
    pool_overhead = overhead_pool(400)
    print(f"\n## A sweep of {points} learning runs (3 trials each + 1 measured), 2 per task")
    print("the same table on every executor (checked, bit for bit)")
    print("local pool times include starting its processes (what `cmmsd sweep` pays);")
    print("the Dask cluster was running before the sweep (what a cluster user pays)")
    print(f"local pool, 1 worker: {one:.2f} s ({one / points * 1e3:.0f} ms/point)")
    print(f"local pool, 2 workers: {two:.2f} s, speed-up {one / two:.2f}x")
    print(f"Dask LocalCluster, 2 workers: {dask_two:.2f} s, speed-up {one / dask_two:.2f}x")
    print(f"pool start-up (a sweep of 4 points): 1 worker {start_one:.2f} s, "
          f"2 workers {start_two:.2f} s")
    print(f"local pool without its start-up: 1 worker {one - start_one:.2f} s, 2 workers "
          f"{two - start_two:.2f} s, speed-up {(one - start_one) / (two - start_two):.2f}x")
    print("\n## Fixed cost: a sweep of 4 points (about 0.1 s of work), 2 workers, best of 3")
    print(f"forkserver, new process (server start + preload): {fixed['first']:.2f} s")
    print(f"forkserver, same process again (server up, workers forked anew): "
          f"{fixed['again']:.2f} s")
    print(f"same process again, the workers kept from the sweep before (the default): "
          f"{fixed['kept']:.2f} s")
    print(f"spawned workers (the pool before issue 24): {fixed['spawn']:.2f} s "
          f"({fixed['spawn'] / fixed['kept']:.1f}x the kept workers, "
          f"{fixed['spawn'] / fixed['first']:.1f}x a new process)")
    print(f"Dask LocalCluster, running: {fixed['dask']:.2f} s (the kept workers are "
          f"{fixed['kept'] / fixed['dask']:.2f}x Dask, target <= 2x; forked anew "
          f"{fixed['again'] / fixed['dask']:.2f}x)")
    print("\n## Per-task overhead (tasks that do nothing, 400 of them, workers running)")
    print(f"process pool: {pool_overhead * 1e3:.3f} ms/task; Dask: {dask_overhead * 1e3:.3f} "
          f"ms/task, {dask_overhead / pool_overhead:.1f}x the pool")


if __name__ == "__main__":
    main()
