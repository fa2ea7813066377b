"""Imported once by the local pool's forkserver (:func:`cmmsd.sweep.runner.pool_context`):
the sweep's worker code, and the kernels a learning point calls (one trial at a time,
the learning filters) loaded from numba's cache (compiled, if the cache is cold), so
each worker forked from the server starts with them in memory instead of importing and
loading them itself.

Nothing here may leave a thread running when the server forks: only kernels that run
on the calling thread are exercised (not the parallel batch kernels, whose thread pool
a forked child would inherit half-made), and a failure leaves the workers to load what
they need themselves, as under spawn."""

from __future__ import annotations

import contextlib

from . import worker

PRELOADED = worker.__name__

with contextlib.suppress(Exception):  # a preload must never take the server down
    from ..sim import warmup

    warmup._single_trials()
    warmup._learning()
