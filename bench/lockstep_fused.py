"""The fused lockstep pass against the pass-per-phase lockstep kernel and the C anchor
(issue 24, item 5: at most 0.4x the anchor at 1,000 x 10^4).

The paper's trial as ``../shared/bench/c_anchor_ratio.py`` sets it up (Section V axis,
Coulomb and static friction, AF, ideal sensors, metrics only, one thread), 1,000 trials
x 10^4 samples through ``simulate_batch``: the fused pass
(``lockstep.run_lockstep_fused``, the default for this shape) and the pass-per-phase
kernel (``lockstep.run_lockstep``, ``simulate.LOCKSTEP_FUSED = False``) alternated in
one process, best of 5 each, their metrics compared bit for bit; then
``bench/anchor.py`` (the C anchor compiled and run beside the default path) in the
same run, and each kernel's ratio to the anchor's figure.

Run: python bench/lockstep_fused.py
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

import numba
import numpy as np

from cmmsd import AccelerationFeedback, Chain, MotorFriction, Sensors, TrialSpec, plan_move
from cmmsd import simulate_batch

N_TRIALS, N_SAMPLES = 1000, 10_000


def main() -> int:
    simulate_module = sys.modules["cmmsd.sim.simulate"]  # the module, not the function
    numba.set_num_threads(1)
    chain = Chain((200.0, 40.0), (0.95e5,), (80.0,))
    friction = MotorFriction(coulomb=10.0, viscous=5.0, static=12.0)
    move = plan_move(0.9, 2.0, 4.0, 34.0)
    controller = AccelerationFeedback.from_bandwidth(chain.masses, 2 * np.pi * 10)
    specs = [TrialSpec(chain, controller, move, friction) for _ in range(N_TRIALS)]
    best = {True: float("inf"), False: float("inf")}
    metrics = {}
    for fused in (True, False):  # compile, fill the caches
        simulate_module.LOCKSTEP_FUSED = fused
        metrics[fused] = simulate_batch(specs, N_SAMPLES, seeds=np.random.SeedSequence(1),
                                        sensors=Sensors.ideal()).metrics
    for name, values in metrics[True].items():
        assert np.array_equal(values, metrics[False][name], equal_nan=True), name
    for _ in range(5):
        for fused in (False, True):
            simulate_module.LOCKSTEP_FUSED = fused
            start = time.perf_counter()
            simulate_batch(specs, N_SAMPLES, seeds=np.random.SeedSequence(1),
                           sensors=Sensors.ideal())
            elapsed = (time.perf_counter() - start) / (N_TRIALS * N_SAMPLES) * 1e9
            best[fused] = min(best[fused], elapsed)
    simulate_module.LOCKSTEP_FUSED = True
    print(f"lockstep batch, {N_TRIALS} x {N_SAMPLES}, one thread, best of 5: fused pass "
          f"{best[True]:.2f} ns a trial-sample, pass per phase {best[False]:.2f} ns "
          f"(fused / per phase {best[True] / best[False]:.2f}x; metrics bit for bit equal)",
          flush=True)
    anchor = subprocess.run([sys.executable, str(Path(__file__).with_name("anchor.py"))],
                            capture_output=True, text=True)
    print(anchor.stdout.strip())
    found = re.search(r"hand-written C -O3 ([0-9.]+) ns", anchor.stdout)
    if found is None:
        return anchor.returncode
    c_ns = float(found.group(1))
    print(f"against the C anchor ({c_ns:.1f} ns in the same run): fused "
          f"{best[True] / c_ns:.2f}x, pass per phase {best[False] / c_ns:.2f}x (target <= 0.4x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
