"""What ``simulate_batch`` costs around its kernel (issue 24, item 4: target at most 1.2x):
the paper's trial (the Section V axis with friction, AF, 2,500 samples), 10^4 trials,
metrics only, one thread, in one run. The peer is the lockstep kernel alone, measured
inside the same calls: the lockstep kernels (``run_lockstep_fused``, which this shape
takes, and ``run_lockstep``) are wrapped with a timer, so
the ratio is the call's wall time over the time spent in the kernel, and everything else
(validation, tables, noise streams, the excursion bound, copies) is the overhead.

Then ``simulate()`` of the reproduction's 2,500-sample trial against its kernel (item 4:
at most 2x; :func:`single_trial`).

Run: python bench/batch_overhead.py [--trials N]
"""

from __future__ import annotations

import argparse
import math
import time

import numba
import numpy as np

from cmmsd import (AccelerationFeedback, Chain, MotorFriction, Sensors, TrialSpec, plan_move,
                   simulate_batch)
from cmmsd.sim import lockstep


def timer(kernel, spent: list[float]):
    """``kernel`` with the time spent in it added to ``spent[0]``."""
    def timed(*a, **k):
        started = time.perf_counter()
        try:
            return kernel(*a, **k)
        finally:
            spent[0] += time.perf_counter() - started
    return timed


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=10_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    numba.set_num_threads(1)
    chain = Chain((200.0, 40.0), (0.95e5,), (80.0,))
    friction = MotorFriction(coulomb=10.0, viscous=5.0, static=12.0)
    move = plan_move(0.9, 2.0, 4.0, 34.0)
    controller = AccelerationFeedback.from_bandwidth(chain.masses, 2 * math.pi * 10)
    specs = [TrialSpec(chain, controller, move, friction) for _ in range(args.trials)]
    n_samples = 2_500
    spent = [0.0]
    kernels = {name: getattr(lockstep, name) for name in ("run_lockstep", "run_lockstep_fused")}

    for name, kernel in kernels.items():  # whichever the batch takes (the fused pass here)
        setattr(lockstep, name, timer(kernel, spent))
    try:
        simulate_batch(specs[:64], n_samples, seeds=np.random.SeedSequence(0),
                       sensors=Sensors.ideal())  # compiled and warm
        best_total, best_kernel = math.inf, math.inf
        for repeat in range(args.repeats):
            spent[0] = 0.0
            started = time.perf_counter()
            batch = simulate_batch(specs, n_samples, seeds=np.random.SeedSequence(repeat),
                                   sensors=Sensors.ideal())
            total = time.perf_counter() - started
            if total < best_total:
                best_total, best_kernel = total, spent[0]
    finally:
        for name, kernel in kernels.items():
            setattr(lockstep, name, kernel)
    assert spent[0] > 0.0, "the batch did not run the lockstep kernel"
    per = 1e9 / (args.trials * n_samples)
    print(f"simulate_batch, {args.trials} trials x {n_samples} samples, 1 thread: "
          f"{best_total:.3f} s ({best_total * per:.1f} ns/trial-sample); the lockstep kernel "
          f"inside it: {best_kernel:.3f} s ({best_kernel * per:.1f} ns); "
          f"ratio {best_total / best_kernel:.2f}x (target <= 1.2x)")
    del batch
    single_trial()
    return 0


def single_trial(calls: int = 200, repeats: int = 5) -> None:
    """``simulate()`` of the reproduction's trial (``PaperScenario``: the Section V axis,
    its friction, sensors with noise and drive, 2,500 samples, every signal kept) against
    its kernel (``kernels.run_trial``, timed inside the same calls; target at most 2x),
    twice: one controller for every call (the loop check cached after the first) and a
    new controller every call (what a learning run does: the check computed each time)."""
    from cmmsd.experiments import PaperScenario
    from cmmsd.sim import kernels, simulate

    s = PaperScenario()
    move = plan_move(s.distance, s.v_max, s.a_max, s.true_jerk)
    spent = [0.0]
    kernel = kernels.run_trial
    timed = timer(kernel, spent)

    def run(controllers) -> tuple[float, float]:
        spent[0] = 0.0
        started = time.perf_counter()
        for i, controller in enumerate(controllers):
            simulate(s.chain, controller, move, s.n_samples, period=s.period,
                     friction=s.friction, sensors=s.sensors, actuator=s.drive,
                     rng=np.random.default_rng(i))
        return (time.perf_counter() - started) / len(controllers), spent[0] / len(controllers)

    same = AccelerationFeedback.from_bandwidth(s.chain.masses, s.bandwidth)
    kernels.run_trial = timed
    try:
        run([same])  # compiled and warm
        best = {"one controller": (math.inf, 0.0), "a new controller each call": (math.inf, 0.0)}
        for repeat in range(repeats):
            fresh = [AccelerationFeedback.from_bandwidth(
                (s.chain.masses[0] * (1.0 + 1e-3 * (repeat * calls + i + 1)),
                 s.chain.masses[1]), s.bandwidth) for i in range(calls)]
            for name, controllers in (("one controller", [same] * calls),
                                      ("a new controller each call", fresh)):
                total, inside = run(controllers)
                if total < best[name][0]:
                    best[name] = (total, inside)
    finally:
        kernels.run_trial = kernel
    for name, (total, inside) in best.items():
        print(f"simulate() of the reproduction's trial ({s.n_samples} samples, noise, every "
              f"signal kept), {name}, best of {repeats} x {calls} calls: {total * 1e6:.0f} us"
              f" a call, its kernel {inside * 1e6:.0f} us: {total / inside:.2f}x "
              "(target <= 2x)")


if __name__ == "__main__":
    raise SystemExit(main())
