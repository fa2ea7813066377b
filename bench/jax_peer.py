"""The lockstep batch against JAX on one core (issue 24's done-when: a peer row, the
results compared to 1e-9).

The case: the Section V axis (200 / 40 kg, 0.95e5 N/m, 80 N s/m), no friction, a drive
with a 990 N force limit (about a quarter of the trials reach it) and no delay, ideal
sensors, 1,000 acceleration-feedback trials of 10^4 samples whose controllers are placed
(10 Hz) from masses drawn +-20 % around the truth with a fixed seed, so that every trial
differs; metrics only.

The peer is written here from the paper's loop, not from cmmsd's kernels: the plant
discretised by ``jax.scipy.linalg.expm`` (zero-order hold, eq. 1), the reference
evaluated from the move's jerk table, eq. (2) with the backward-difference velocities,
the force limit, and the same streaming metrics (last sample out of each band with
the deviations around it, overshoots, squared tracking error, largest force), one
``jax.lax.scan`` over the samples, vectorised over the trials, float64. What it leaves
out, because this case never reaches it: friction events, noise, quantisation, the
supervision's start check and non-finite handling, divergence. The rise and cycle times
are interpolated from the scan's final state as cmmsd does (``kernels.settle``).

Both run in this process on one core: the process is pinned to one CPU before JAX
is imported, XLA's CPU client is asked for one thread, and numba gets one thread.
Each is timed best of 5 after its compile (whose time is printed too); the metrics are
compared, every trial, to 1e-9 relative (1e-9 absolute below 1).

Run: python bench/jax_peer.py   (prints a message and exits 0 where JAX is not
installed: pip install -e '.[peers]', which make bench does)
"""

from __future__ import annotations

import os
import sys
import time

os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                           + " --xla_cpu_multi_thread_eigen=false"
                           + " intra_op_parallelism_threads=1").strip()

import numba  # noqa: E402
import numpy as np  # noqa: E402

from cmmsd import (AccelerationFeedback, Actuator, Chain, MotorFriction, Sensors,  # noqa: E402
                   TrialSpec, plan_move, simulate_batch)
from cmmsd.analysis import CYCLE_TOLERANCE, RISE_TOLERANCE  # noqa: E402

N_TRIALS, N_SAMPLES, PERIOD = 1000, 10_000, 1e-3
FORCE_LIMIT = 990.0
TOLERANCE = 1e-9
COMPARED = ("rise_time", "cycle_time", "motor_overshoot", "load_overshoot",
            "rms_tracking_error", "max_force", "final_motor_error", "final_load_error")


def settle(last_out, deviation_out, deviation_after, tolerance):
    """The settling time from a band's streaming state (as cmmsd's kernels.settle)."""
    fraction = np.where(deviation_out != deviation_after,
                        (deviation_out - tolerance)
                        / np.where(deviation_out != deviation_after,
                                   deviation_out - deviation_after, 1.0), 1.0)
    time_ = (last_out + fraction) * PERIOD
    time_ = np.where(last_out == N_SAMPLES - 1, np.inf, time_)
    return np.where(last_out < 0, 0.0, time_)


def jax_peer(jax, jnp, chain: Chain, move):
    """The jitted peer: ``run(gains (T, 4))`` (k1, k2, m1, m2 of each trial) returns the
    scan's final state, from which :func:`peer_metrics` reads the metrics."""
    (m1, m2), (k,), (c,) = chain.masses, chain.stiffnesses, chain.dampings
    a = jnp.array([[0.0, 0.0, 1.0, 0.0],
                   [0.0, 0.0, 0.0, 1.0],
                   [-k / m1, k / m1, -c / m1, c / m1],
                   [k / m2, -k / m2, c / m2, -c / m2]])
    augmented = jnp.zeros((5, 5)).at[:4, :4].set(a).at[2, 4].set(1.0 / m1)
    step = jax.scipy.linalg.expm(augmented * PERIOD)
    phi, gamma = step[:4, :4], step[:4, 4]
    load_row = a[3]  # the load's acceleration, the accelerometer of eq. (2)
    segments = jnp.asarray(move.segments())
    times = jnp.arange(N_SAMPLES) * PERIOD
    index = jnp.clip(jnp.searchsorted(segments[:, 0], times, side="right") - 1, 0, None)
    row = segments[index]
    tau = times - row[:, 0]
    x_ref = row[:, 1] + row[:, 2] * tau + row[:, 3] * tau ** 2 / 2.0 + row[:, 4] * tau ** 3 / 6.0
    a_ref = row[:, 3] + row[:, 4] * tau
    start, target = float(move.segments()[0, 1]), float(move.target)
    sign = 1.0 if target >= start else -1.0

    def sample(gains, carry, inputs):
        (z, previous_encoder, previous_reference, last_motor, out_motor, after_motor,
         last_load, out_load, after_load, over_motor, over_load, squared, largest) = carry
        k_, xr, ar = inputs
        k1, k2, e1, e2 = gains[:, 0], gains[:, 1], gains[:, 2], gains[:, 3]
        encoder = z[:, 0]
        velocity = (encoder - previous_encoder) / PERIOD
        reference_velocity = (xr - previous_reference) / PERIOD
        force = e1 * ar + k1 * (reference_velocity - velocity) + k2 * (xr - encoder) \
            + e2 * (z @ load_row)
        force = jnp.clip(force, -FORCE_LIMIT, FORCE_LIMIT)
        bands = []
        for x, last, out, after, tolerance in ((z[:, 0], last_motor, out_motor, after_motor,
                                                RISE_TOLERANCE),
                                               (z[:, 1], last_load, out_load, after_load,
                                                CYCLE_TOLERANCE)):
            deviation = jnp.abs(x - target)
            outside = deviation > tolerance
            just_in = ~outside & (k_ == last + 1)
            bands.append((jnp.where(outside, k_, last), jnp.where(outside, deviation, out),
                          jnp.where(just_in, deviation, after)))
        z_next = z @ phi.T + force[:, None] * gamma[None, :]
        carry = (z_next, encoder, jnp.full_like(previous_reference, xr),
                 *bands[0], *bands[1],
                 jnp.maximum(over_motor, sign * (z[:, 0] - target)),
                 jnp.maximum(over_load, sign * (z[:, 1] - target)),
                 squared + (xr - z[:, 0]) ** 2, jnp.maximum(largest, jnp.abs(force)))
        return carry, None

    def run(gains):
        n = gains.shape[0]
        zeros = jnp.zeros(n)
        never = jnp.full(n, -1, dtype=jnp.int64)
        z0 = jnp.zeros((n, 4)).at[:, 0].set(start).at[:, 1].set(start)
        carry = (z0, jnp.full(n, start), jnp.full(n, start), never, zeros, zeros, never,
                 zeros, zeros, jnp.full(n, -jnp.inf), jnp.full(n, -jnp.inf), zeros, zeros)
        carry, _ = jax.lax.scan(lambda c, x: sample(gains, c, x), carry, (jnp.arange(N_SAMPLES), x_ref, a_ref))
        return carry

    return jax.jit(run), target


def peer_metrics(carry, target) -> dict[str, np.ndarray]:
    (z, _, _, last_motor, out_motor, after_motor, last_load, out_load, after_load,
     over_motor, over_load, squared, largest) = (np.asarray(x) for x in carry)
    return {"rise_time": settle(last_motor, out_motor, after_motor, RISE_TOLERANCE),
            "cycle_time": settle(last_load, out_load, after_load, CYCLE_TOLERANCE),
            "motor_overshoot": over_motor, "load_overshoot": over_load,
            "rms_tracking_error": np.sqrt(squared / N_SAMPLES), "max_force": largest,
            "final_motor_error": z[:, 0] - target, "final_load_error": z[:, 1] - target}


def main() -> int:
    try:
        import jax
        import jax.numpy as jnp
    except ImportError:
        print("jax peer: skipped, JAX is not installed (pip install -e '.[peers]')")
        return 0
    jax.config.update("jax_enable_x64", True)
    numba.set_num_threads(1)
    chain = Chain((200.0, 40.0), (0.95e5,), (80.0,))
    move = plan_move(0.9, 2.0, 4.0, 34.0)
    drive = Actuator(force_limit=FORCE_LIMIT)
    estimates = np.asarray(chain.masses) * np.random.default_rng(7).uniform(
        0.8, 1.2, size=(N_TRIALS, 2))
    controllers = [AccelerationFeedback.from_bandwidth(tuple(m), 2 * np.pi * 10)
                   for m in estimates]
    gains = np.array([(c.derivative_gain, c.proportional_gain, *c.masses) for c in controllers])
    specs = [TrialSpec(chain, c, move, MotorFriction()) for c in controllers]

    def cmmsd_run():
        return simulate_batch(specs, N_SAMPLES, seeds=np.random.SeedSequence(1),
                              sensors=Sensors.ideal(), actuator=drive)

    start = time.perf_counter()
    ours = cmmsd_run().metrics
    cmmsd_first = time.perf_counter() - start
    run, target = jax_peer(jax, jnp, chain, move)
    start = time.perf_counter()
    theirs = peer_metrics(jax.block_until_ready(run(jnp.asarray(gains))), target)
    jax_first = time.perf_counter() - start
    worst = 0.0
    for name in COMPARED:
        a, b = np.asarray(ours[name]), theirs[name]
        finite = np.isfinite(a) & np.isfinite(b)
        if not np.array_equal(np.isfinite(a), np.isfinite(b)):
            print(f"jax peer: {name} differs in which trials are finite")
            return 1
        error = np.abs(a[finite] - b[finite]) / np.maximum(1.0, np.abs(a[finite]))
        worst = max(worst, float(error.max(initial=0.0)))
        if worst > TOLERANCE:
            print(f"jax peer: {name} differs by {worst:.3g} (relative; allowed {TOLERANCE:g})")
            return 1
    best = {"cmmsd": np.inf, "jax": np.inf}
    for _ in range(5):
        start = time.perf_counter()
        cmmsd_run()
        best["cmmsd"] = min(best["cmmsd"], time.perf_counter() - start)
        start = time.perf_counter()
        jax.block_until_ready(run(jnp.asarray(gains)))
        best["jax"] = min(best["jax"], time.perf_counter() - start)
    saturating = int(np.sum(np.asarray(ours["max_force"]) >= FORCE_LIMIT))
    per = {name: t / (N_TRIALS * N_SAMPLES) * 1e9 for name, t in best.items()}
    print(f"JAX {jax.__version__} peer, {N_TRIALS} x {N_SAMPLES}, no friction, "
          f"{FORCE_LIMIT:g} N limit, one core, float64, best of 5: simulate_batch "
          f"{per['cmmsd']:.2f} ns a trial-sample, JAX {per['jax']:.2f} ns "
          f"(cmmsd / JAX {per['cmmsd'] / per['jax']:.2f}x); first call (compiling or "
          f"loading the cache) cmmsd {cmmsd_first:.1f} s, JAX {jax_first:.1f} s; the "
          f"{len(COMPARED)} metrics of every trial agree to {worst:.1e} (allowed "
          f"{TOLERANCE:g}; {saturating} of the {N_TRIALS} trials reach the force limit)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
