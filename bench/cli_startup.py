"""How long `cmmsd --help` takes, against the bare interpreter and against importing the
numerical core (what the CLI did before its imports were made lazy), and what `from
cmmsd import simulate` costs against the eager imports it had and against `import numpy,
numba` (the floor of a compiled simulator; issue 24's target 1.5x): `make bench`.

Each command runs in a fresh process (what a user's shell does), best of 10 after a
warm-up. Issue 12's target: `cmmsd --help` under 0.3 s.
"""

from __future__ import annotations

import subprocess
import sys
import time


def best(command: list[str], runs: int = 10) -> float:
    subprocess.run(command, capture_output=True, check=True)  # warm the file cache
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        subprocess.run(command, capture_output=True, check=True)
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    python = sys.executable
    bare = best([python, "-c", "pass"])
    help_ = best([python, "-m", "cmmsd", "--help"])
    core = best([python, "-c", "import cmmsd.sim, cmmsd.control, cmmsd.learning, rich"])
    print(f"python -c pass          {bare * 1e3:7.1f} ms")
    print(f"cmmsd --help            {help_ * 1e3:7.1f} ms  ({help_ / bare:.1f}x the bare "
          f"interpreter; target < 300 ms: {'met' if help_ < 0.3 else 'MISSED'})")
    print(f"import the core + rich  {core * 1e3:7.1f} ms  (what --help cost when the CLI "
          f"imported eagerly: {core / help_:.1f}x)")
    # issue 24, item 1: the import a script pays for one simulation, against the eager
    # package it was (everything the package holds, scipy.signal and scipy.optimize
    # among them, which simulate() does not call)
    simulate_ = best([python, "-c", "from cmmsd import simulate"])
    eager = best([python, "-c", "from cmmsd import simulate; import cmmsd.analysis.modes, "
                  "scipy.optimize, scipy.interpolate"])
    print(f"from cmmsd import simulate {simulate_ * 1e3:7.1f} ms  ({simulate_ / bare:.1f}x the "
          f"bare interpreter; {simulate_ / eager:.2f}x what the eager imports cost, "
          f"{eager * 1e3:.1f} ms)")
    # the floor of any numba-compiled simulator: numpy and numba themselves (target 1.5x)
    floor = best([python, "-c", "import numpy, numba"])
    print(f"import numpy, numba        {floor * 1e3:7.1f} ms  (from cmmsd import simulate is "
          f"{simulate_ / floor:.2f}x it; target <= 1.5x: "
          f"{'met' if simulate_ <= 1.5 * floor else 'MISSED'})")


if __name__ == "__main__":
    main()
