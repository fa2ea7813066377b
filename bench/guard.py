"""The stability guard's cost against the number of masses N: the bounded plant set
(each mass's line through the candidate and the box's corners, at most 64) against the
full grid of 7^N plants it replaced, run in the same process (the full grid only where
it finishes in seconds)."""

import itertools
import time

import numpy as np

from cmmsd.learning import StabilityGuard


def chain_guard(n: int) -> tuple[StabilityGuard, np.ndarray, np.ndarray]:
    guard = StabilityGuard((1e5,) * (n - 1), (50.0,) * (n - 1), 2 * np.pi * 10, 1e-3)
    masses = np.full(n, 20.0)
    masses[0] = 200.0
    return guard, masses, np.full(n, 0.5)


def full_grid_seconds(guard, masses, std) -> float:
    offsets = np.linspace(-guard.spread, guard.spread, guard.points_per_mass)
    start = time.perf_counter()
    for steps in itertools.product(offsets, repeat=masses.size):
        guard.spectral_radius(masses, np.maximum(masses + np.array(steps) * std, 1e-3))
    return time.perf_counter() - start


def main() -> None:
    print("| N | plants checked | guard [s] | full grid 7^N [s] | ratio |")
    print("|---|---|---|---|---|")
    for n in (2, 3, 4, 5, 7, 10, 20):
        guard, masses, std = chain_guard(n)
        start = time.perf_counter()
        guard.refusal(masses, std)
        seconds = time.perf_counter() - start
        plants = 1 + len(guard.box_plants(masses, std))
        if n <= 5:
            full = full_grid_seconds(guard, masses, std)
            print(f"| {n} | {plants} | {seconds:.3f} | {full:.3f} | {full / seconds:.0f}x |")
        else:
            print(f"| {n} | {plants} | {seconds:.3f} | (7^{n} plants: not run) | |")


if __name__ == "__main__":
    main()
