"""Sweep benchmarks: the scaling of a real sweep over 1 and 2 local workers (and 2 Dask
workers), and the per-task overhead of Dask against the process pool.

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

from cmmsd.sweep import parse_sweep, run_sweep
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


def main() -> None:
    from distributed import Client, LocalCluster

    print(f"# machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}")
    points = 160
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        # the first run also fills numba's disk cache, so every timed run loads it alike
        run_sweep(parse_sweep(sweep_document(4)), folder / "warm", workers=1)
        # start-up: a sweep of 4 points (about 0.1 s of work) on a fresh pool
        start_one, _ = timed_sweep(4, folder / "start1", workers=1)
        start_two, _ = timed_sweep(4, folder / "start2", workers=2)
        one, reference = timed_sweep(points, folder / "one", workers=1)
        two, table_two = timed_sweep(points, folder / "two", workers=2)
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address=None) as cluster, Client(cluster) as client:
            dask_two, table_dask = timed_sweep(points, folder / "dask", client=client)
            dask_overhead = overhead_dask(client, 400)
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
    print("\n## Per-task overhead (tasks that do nothing, 400 of them, workers running)")
    print(f"process pool: {pool_overhead * 1e3:.3f} ms/task; Dask: {dask_overhead * 1e3:.3f} "
          f"ms/task, {dask_overhead / pool_overhead:.1f}x the pool")


if __name__ == "__main__":
    main()
