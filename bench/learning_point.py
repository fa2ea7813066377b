"""What a learning point costs against its own trials (issue 15, item 1).

One default ``LearningRun`` point (the robustness sweep's), timed whole. Timed within
it, in the same run: the compiled kernel of its trials (``kernels.run_trial``), the
``simulate()`` calls around them, and the stability check
(``StabilityGuard.refusal``). Prints each share and the ratio of the point to its
trials' kernel time. The target is at most 3x (issue 24, item 7; it was 2x).

Run: python bench/learning_point.py [REPEATS]
"""

from __future__ import annotations

import sys
import time

import numpy as np

import cmmsd.experiments.learning_run as learning_run
from cmmsd.experiments.learning_run import LearningRun, run_learning_point
from cmmsd.learning.stability import StabilityGuard
from cmmsd.sim import kernels


class Timer:
    """Wrap a function and add up the time spent in it."""

    def __init__(self, owner, name: str) -> None:
        self.owner, self.name, self.spent = owner, name, 0.0
        self.original = getattr(owner, name)

        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return self.original(*args, **kwargs)
            finally:
                self.spent += time.perf_counter() - start
        setattr(owner, name, timed)

    def restore(self) -> None:
        setattr(self.owner, self.name, self.original)


def main() -> int:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    run = LearningRun()
    run_learning_point(run, np.random.SeedSequence(0))  # compile and warm the caches
    best = None
    for rep in range(3):
        timers = {"kernel": Timer(kernels, "run_trial"),
                  "simulate": Timer(learning_run, "simulate"),
                  "guard": Timer(StabilityGuard, "refusal")}
        start = time.perf_counter()
        for i in range(repeats):  # seeds never used before: no cache of an earlier
            # repeat answers (the simulator's spectral radius is cached per controller)
            run_learning_point(run, np.random.SeedSequence(1 + rep * repeats + i))
        total = (time.perf_counter() - start) / repeats
        shares = {name: t.spent / repeats for name, t in timers.items()}
        for t in timers.values():
            t.restore()
        if best is None or total < best[0]:
            best = (total, shares)
    total, shares = best
    print(f"learning point (LearningRun(), {run.iterations} learning trials + 1 measured, "
          f"pooled learner, stability-checked): {total * 1e3:.2f} ms")
    print(f"  its trials' kernel {shares['kernel'] * 1e3:.2f} ms, the simulate() calls "
          f"{shares['simulate'] * 1e3:.2f} ms, the stability check {shares['guard'] * 1e3:.2f}"
          f" ms, the rest (the learner's updates, planning) "
          f"{(total - shares['simulate'] - shares['guard']) * 1e3:.2f} ms")
    print(f"ratio point / trials' kernel: {total / shares['kernel']:.1f}x (target <= 3x, issue 24); "
          f"point / simulate() calls: {total / shares['simulate']:.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
