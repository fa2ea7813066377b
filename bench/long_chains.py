"""Cost per step against the chain's length (issue 15, item 3): the dense exact step and
the modal step (cmmsd.sim.modal) in the same run, on one thread, metrics only.

Each row: ``simulate_batch`` of 100 trials x 10^4 samples, one trial at a time
(``lockstep=False``), ``step="dense"`` and ``step="modal"``, per trial-sample; the best
and the worst of 5 repeats (the run-to-run spread). The chains split the Section V load
over N - 1 masses. Printed last: N = 20 against N = 2 as ``simulate_batch`` chooses by
``step="auto"`` with lockstep off (dense at N = 2, modes at N = 20), and then as
``simulate_batch``'s defaults choose (lockstep on: the lockstep batch at N = 2, modes at
N = 20, in lockstep in modes: cmmsd.sim.lockstep_modal), the issue's target being 4x,
with the lockstep modal kernel against one modal trial at a time. Then ``simulate()``
of one trial, every signal kept, in modes (``step="modal"``) against its default (dense).

Run: python bench/long_chains.py [--quick]
"""

from __future__ import annotations

import argparse
import time

import numba
import numpy as np

from cmmsd import (AccelerationFeedback, Chain, MotorFriction, Sensors, TrialSpec, simulate,
                   simulate_batch)

from run import MOVE, chain_of  # bench/run.py's move and chains: the same axis

N_SAMPLES = 10_000


def heavy_chain(n: int) -> Chain:
    """A 200 kg motor and n - 1 masses of 40 kg: with stiction it sticks and slips inside
    most samples (each a friction event's halving search)."""
    return Chain((200.0,) + (40.0,) * (n - 1), (0.95e5,) * (n - 1), (80.0,) * (n - 1))


def per_trial_sample(n: int, friction: MotorFriction, step: str, n_trials: int,
                     repeats: int, chain: Chain | None = None,
                     lockstep: bool = False) -> tuple[float, float]:
    chain = chain or chain_of(n)
    controller = AccelerationFeedback.from_bandwidth(chain.masses, 2 * np.pi * 10)
    specs = [TrialSpec(chain, controller, MOVE, friction) for _ in range(n_trials)]
    sensors = Sensors(encoder_resolution=1e-6, accelerometer_noise=0.0, force_noise=0.0)

    def run():
        return simulate_batch(specs, N_SAMPLES, seeds=np.random.SeedSequence(1), step=step,
                              lockstep=lockstep, sensors=sensors)

    run()  # compile, fill the caches
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = run()
        times.append(time.perf_counter() - start)
    # auto steps in modes from 16 states (modal.MODAL_FROM), lockstep on or off
    expected_modes = step == "modal" or (step == "auto" and 2 * n >= 16)
    assert bool(result.in_modes.all()) == expected_modes, (n, step)
    scale = 1e9 / (n_trials * N_SAMPLES)
    return min(times) * scale, max(times) * scale


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="fewer trials and repeats")
    args = parser.parse_args()
    n_trials, repeats = (30, 3) if args.quick else (100, 5)
    numba.set_num_threads(1)
    print("## Metrics-only step against N, one thread, per trial-sample "
          f"(best / worst of {repeats}); lockstep off")
    print("| N | friction | dense [ns] | modal [ns] | dense / modal |")
    print("|---|---|---|---|---|")
    best = {}
    for label, friction in (("none", MotorFriction()),
                            ("Coulomb 10 N, viscous 5, static 12 N",
                             MotorFriction(coulomb=10.0, viscous=5.0, static=12.0))):
        for n in (2, 5, 10, 20):
            dense = per_trial_sample(n, friction, "dense", n_trials, repeats)
            in_modes = per_trial_sample(n, friction, "modal", n_trials, repeats)
            best[(label, n)] = (dense[0], in_modes[0])
            print(f"| {n} | {label} | {dense[0]:.1f} / {dense[1]:.1f} | "
                  f"{in_modes[0]:.1f} / {in_modes[1]:.1f} | {dense[0] / in_modes[0]:.2f}x |",
                  flush=True)
    chatter = MotorFriction(coulomb=30.0, viscous=5.0, static=40.0)
    print("\n## Chattering stick-slip (200 kg motor, 40 kg masses; Coulomb 30 N, static 40 N):"
          " friction events in most samples")
    print("| N | dense [ns] | modal [ns] | dense / modal |")
    print("|---|---|---|---|")
    for n in (10, 20):
        dense = per_trial_sample(n, chatter, "dense", max(n_trials // 5, 6), repeats,
                                 heavy_chain(n))
        in_modes = per_trial_sample(n, chatter, "modal", max(n_trials // 5, 6), repeats,
                                    heavy_chain(n))
        print(f"| {n} | {dense[0]:.0f} / {dense[1]:.0f} | {in_modes[0]:.0f} / {in_modes[1]:.0f}"
              f" | {dense[0] / in_modes[0]:.1f}x |", flush=True)
    for label, _ in (("none", None), ("Coulomb 10 N, viscous 5, static 12 N", None)):
        default_2, default_20 = best[(label, 2)][0], best[(label, 20)][1]
        print(f"friction {label}, lockstep off: N = 20 / N = 2 with step='auto' (dense at 2, "
              f"modes at 20): {default_20:.1f} / {default_2:.1f} ns = "
              f"{default_20 / default_2:.2f}x (target <= 4x); dense at both: "
              f"{best[(label, 20)][0] / default_2:.2f}x")
    # issue 24, item 5: what a user gets without choosing anything (lockstep on, auto):
    # the lockstep batch at N = 2, the modal step at N = 20
    for label, friction in (("none", MotorFriction()),
                            ("Coulomb 10 N, viscous 5, static 12 N",
                             MotorFriction(coulomb=10.0, viscous=5.0, static=12.0))):
        two = per_trial_sample(2, friction, "auto", n_trials, repeats, lockstep=True)
        twenty = per_trial_sample(20, friction, "auto", n_trials, repeats, lockstep=True)
        one_by_one = per_trial_sample(20, friction, "modal", n_trials, repeats)
        print(f"friction {label}, simulate_batch's defaults (lockstep on, step='auto'): "
              f"N = 20 / N = 2 = {twenty[0]:.1f} / {two[0]:.1f} ns = {twenty[0] / two[0]:.2f}x "
              f"(worst / best {twenty[1] / two[0]:.2f}x; target <= 4x); N = 20 in lockstep "
              f"in modes against one modal trial at a time: {twenty[0]:.1f} / "
              f"{one_by_one[0]:.1f} ns = {twenty[0] / one_by_one[0]:.2f}x", flush=True)
    single_trials(repeats)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)


def single_trials(repeats: int) -> None:
    """``simulate()`` of one 10^4-sample trial, every signal kept: ``step="modal"`` (the
    modes, every signal rebuilt from them) against the default (the dense step), on the
    split Section V axis and on the heavy chain with stiction (friction events in most
    samples), and the decomposition's one-off cost (a chain not seen before)."""
    print("\n## simulate(), one trial of 10^4 samples, every signal kept (best of "
          f"{repeats}); step='modal' against the default (dense)")
    print("| N | chain, friction | modal [ns/sample] | dense [ns/sample] | dense / modal "
          "| decomposition of a new chain [ms] |")
    print("|---|---|---|---|---|---|")
    cases = (("Section V split, none", chain_of, MotorFriction()),
             ("Section V split, Coulomb 10 N, viscous 5, static 12 N", chain_of,
              MotorFriction(coulomb=10.0, viscous=5.0, static=12.0)),
             ("heavy, chattering: Coulomb 30 N, viscous 5, static 40 N", heavy_chain,
              MotorFriction(coulomb=30.0, viscous=5.0, static=40.0)))
    for n in (8, 20):
        for label, make, friction in cases:
            chain = make(n)
            controller = AccelerationFeedback.from_bandwidth(chain.masses, 2 * np.pi * 10)
            for step in ("modal", "auto"):  # compiled, the decomposition cached
                simulate(chain, controller, MOVE, N_SAMPLES, friction=friction, step=step)
            best = {"modal": float("inf"), "auto": float("inf")}
            for step in ("modal", "auto") * repeats:
                start = time.perf_counter()
                trial = simulate(chain, controller, MOVE, N_SAMPLES, friction=friction,
                                 step=step)
                best[step] = min(best[step], time.perf_counter() - start)
                assert trial.in_modes == (step == "modal")
            new = Chain(tuple(m * 1.0001 for m in chain.masses), chain.stiffnesses,
                        chain.dampings)  # not in the cache: the decomposition is paid
            start = time.perf_counter()
            simulate(new, controller, MOVE, 1, friction=friction, step="modal")
            decomposition = time.perf_counter() - start
            scale = 1e9 / N_SAMPLES
            print(f"| {n} | {label} | {best['modal'] * scale:.0f} | "
                  f"{best['auto'] * scale:.0f} | {best['auto'] / best['modal']:.2f}x | "
                  f"{decomposition * 1e3:.1f} |", flush=True)


if __name__ == "__main__":
    main()
