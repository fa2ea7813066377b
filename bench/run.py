"""Simulator benchmarks against peers run in the same process: `make bench`.

Every comparison first checks that cmmsd and the peer agree on the same data, then times
both (best of several runs after a warm-up) and prints the ratio. Results are recorded
by hand in BENCHMARKS.md with the machine they ran on.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
from pathlib import Path

import numba
import numpy as np
import scipy.signal

sys.path.insert(0, str(Path(__file__).parent))
from peers import NumpyLoop, control_system  # noqa: E402

from cmmsd import (AccelerationFeedback, Chain, MotorFriction, OpenLoopForce, Sensors,  # noqa: E402
                   TrialSpec, plan_move, simulate, simulate_batch)
from cmmsd.sim.simulate import FRICTION_LEVELS, _tables  # noqa: E402

FRICTION = MotorFriction(coulomb=10.0, viscous=5.0, static=12.0)
SENSORS = Sensors(encoder_resolution=1e-6, accelerometer_noise=0.02, force_noise=0.0)
MOVE = plan_move(0.9, 2.0, 4.0, 34.0)
PERIOD = 1e-3


def chain_of(n: int) -> Chain:
    """The Section V axis with its load split into n-1 masses (same total, same first mode
    order of magnitude; every mode below the Nyquist frequency)."""
    if n == 2:
        return Chain((200.0, 40.0), (0.95e5,), (80.0,))
    load = 40.0 / (n - 1)
    k = 0.95e5 * (n - 1)
    return Chain((200.0,) + (load,) * (n - 1), (k,) * (n - 1), (80.0,) * (n - 1))


def best_time(function, repeats: int) -> float:
    function()  # warm-up (compilation, caches)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def closed_loop(n: int, n_samples: int, repeats: int, peers: bool) -> dict:
    chain = chain_of(n)
    controller = AccelerationFeedback.from_bandwidth(chain.masses, 2 * np.pi * 10)
    rng_seed = 7

    def ours():
        return simulate(chain, controller, MOVE, n_samples, friction=FRICTION, sensors=SENSORS,
                        rng=np.random.default_rng(rng_seed))

    trial = ours()
    result = {"n": n, "n_samples": n_samples,
              "cmmsd_ns_per_step": best_time(ours, repeats) / n_samples * 1e9}
    if not peers:
        return result
    nz = 2 * n
    phi, gamma = _tables(chain.masses, chain.stiffnesses, chain.dampings, FRICTION.viscous,
                         0.0, math.inf, PERIOD, FRICTION_LEVELS, nz)
    loop = NumpyLoop(chain, controller, FRICTION, phi, gamma, PERIOD,
                     SENSORS.encoder_resolution, FRICTION_LEVELS)
    # the velocity the controller compares with the encoder's backward difference is the
    # reference's own backward difference (see cmmsd.sim.kernels)
    aligned_velocity = np.diff(trial.reference_position,
                               prepend=trial.reference_position[0]) / PERIOD
    references = np.column_stack((trial.reference_position, aligned_velocity,
                                  trial.reference_acceleration))
    noise = trial.accelerometers - trial.accelerations[:, 1:]  # the very noise cmmsd drew
    z0 = np.concatenate((np.zeros(n), np.zeros(n)))
    positions = loop.run(z0, 0, references, noise)
    scale = np.abs(trial.positions).max()
    agreement = float(np.abs(positions - trial.positions).max() / scale)
    assert agreement < 1e-9, f"NumPy peer disagrees: {agreement}"
    numpy_time = best_time(lambda: loop.run(z0, 0, references, noise), max(1, repeats // 5))
    result["numpy_ns_per_step"] = numpy_time / n_samples * 1e9
    result["numpy_agreement"] = agreement

    import control

    system = control_system(loop, nz)
    t = trial.time
    inputs = np.vstack((references.T, noise.T))
    x0 = np.concatenate((z0, [0.0, 0.0]))
    response = control.input_output_response(system, t, inputs, x0)
    agreement = float(np.abs(response.outputs.T - trial.positions).max() / scale)
    assert agreement < 1e-9, f"python-control peer disagrees: {agreement}"
    control_time = best_time(lambda: control.input_output_response(system, t, inputs, x0), 1)
    result["control_ns_per_step"] = control_time / n_samples * 1e9
    result["control_agreement"] = agreement
    return result


def open_loop(n_samples: int, repeats: int) -> dict:
    chain = chain_of(2)
    rng = np.random.default_rng(3)
    force = rng.normal(size=n_samples) * 100
    a, b = chain.state_space()
    discrete = scipy.signal.cont2discrete((a, b, np.eye(4), np.zeros((4, 1))), PERIOD)

    def ours():
        return simulate(chain, OpenLoopForce(force), None, n_samples)

    def peer():
        return scipy.signal.dlsim(discrete, force[:, None])

    trial = ours()
    _, _, states = peer()
    scale = np.abs(states).max(axis=0)
    agreement = float(np.max(np.abs(np.hstack((trial.positions, trial.velocities)) - states)
                             / scale))
    assert agreement < 1e-10, agreement
    return {"cmmsd_ns_per_step": best_time(ours, repeats) / n_samples * 1e9,
            "dlsim_ns_per_step": best_time(peer, repeats) / n_samples * 1e9,
            "agreement": agreement}


def batch(n_trials: int, n_samples: int, threads: int, sensors: Sensors = Sensors()) -> dict:
    numba.set_num_threads(threads)
    chain = chain_of(2)
    controller = AccelerationFeedback.from_bandwidth(chain.masses, 2 * np.pi * 10)
    specs = [TrialSpec(chain, controller, MOVE, FRICTION) for _ in range(n_trials)]
    seeds = np.random.SeedSequence(1)
    elapsed = best_time(lambda: simulate_batch(specs, n_samples, seeds=seeds, sensors=sensors), 2)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    return {"threads": threads, "seconds": elapsed,
            "trial_samples_per_second": n_trials * n_samples / elapsed}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="fewer repeats and sizes")
    args = parser.parse_args()
    repeats = 3 if args.quick else 10
    print(f"# machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, numpy {np.__version__}, numba {numba.__version__}")
    print("\n## One closed-loop trial (AF, friction, noise), 10^4 samples")
    print("| N | cmmsd [ns/step] | NumPy loop [ns/step] | ratio | input_output_response "
          "[ns/step] | ratio |")
    print("|---|---|---|---|---|---|")
    for n in (2, 5, 10, 20):
        r = closed_loop(n, 10_000, repeats, peers=True)
        print(f"| {n} | {r['cmmsd_ns_per_step']:.1f} | {r['numpy_ns_per_step']:.0f} | "
              f"{r['numpy_ns_per_step'] / r['cmmsd_ns_per_step']:.0f}x | "
              f"{r['control_ns_per_step']:.0f} | "
              f"{r['control_ns_per_step'] / r['cmmsd_ns_per_step']:.0f}x |", flush=True)
    print("\n## Open loop, linear, N = 2, 10^5 samples")
    r = open_loop(100_000, repeats)
    print(f"cmmsd {r['cmmsd_ns_per_step']:.1f} ns/step, scipy.signal.dlsim "
          f"{r['dlsim_ns_per_step']:.1f} ns/step, ratio "
          f"{r['dlsim_ns_per_step'] / r['cmmsd_ns_per_step']:.1f}x (agreement {r['agreement']:.1e})")
    print("\n## Batch: 1,000 trials x 10^4 samples, N = 2, metrics only")
    results = [batch(1000, 10_000, threads) for threads in (1, 2)]
    for r in results:
        print(f"{r['threads']} core(s): {r['seconds']:.3f} s, "
              f"{r['trial_samples_per_second'] / 1e6:.1f} M trial-samples/s")
    print(f"speed-up on 2 cores: {results[0]['seconds'] / results[1]['seconds']:.2f}x")
    kernel = batch(1000, 10_000, 1, Sensors.ideal())
    print(f"the closed-loop step alone (AF with friction, no noise to draw, no signal kept), "
          f"1 core: {kernel['seconds'] / 1e7 * 1e9:.1f} ns per trial-sample")
    print("\n## Cost against samples (N = 2) and against N (10^4 samples)")
    for n_samples in (1_000, 10_000, 100_000):
        r = closed_loop(2, n_samples, repeats, peers=False)
        print(f"N = 2, {n_samples:>6} samples: {r['cmmsd_ns_per_step']:.1f} ns/step")
    for n in (2, 5, 10, 20):
        r = closed_loop(n, 10_000, repeats, peers=False)
        print(f"N = {n:>2}, 10^4 samples: {r['cmmsd_ns_per_step']:.1f} ns/step")


if __name__ == "__main__":
    main()
