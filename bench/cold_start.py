"""The first `cmmsd reproduce --quick` on a fresh install, cold and warm (issue 24, item 2:
the cold start stated; target under 30 s).

A fresh install has no numba cache: the package's source is copied to a temporary folder
(numba keeps its cache in ``__pycache__`` beside the source, so the copy starts with
none) and run from there with ``PYTHONPATH``, in a fresh process each time:

1. cold: ``python -m cmmsd reproduce --quick`` compiles the kernels it needs, the
   single-trial ones in a second process started first
   (:class:`cmmsd.sim.warmup.BackgroundCompile`) while it tunes the baselines, the
   others inline as it first calls them;
2. warm: the same command again, the cache now filled;
3. a second fresh copy: ``python -m cmmsd.sim.warmup`` (what ``make demo`` and ``make
   test`` run once per install, in two processes) and then the command, each timed.

Run: python bench/cold_start.py   (about two minutes on a 2-core VM)
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SOURCE = Path(__file__).resolve().parents[1] / "src" / "cmmsd"


def fresh_copy(folder: Path) -> dict[str, str]:
    shutil.copytree(SOURCE, folder / "cmmsd",
                    ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    return {**os.environ, "PYTHONPATH": str(folder), "NUMBA_CACHE_DIR": ""}


def timed(command: list[str], env: dict[str, str], cwd: Path) -> float:
    started = time.perf_counter()
    subprocess.run(command, env=env, cwd=cwd, check=True, capture_output=True)
    return time.perf_counter() - started


def main() -> int:
    python = sys.executable
    with tempfile.TemporaryDirectory(prefix="cmmsd-cold-") as root:
        root = Path(root)
        (root / "a").mkdir()
        env = fresh_copy(root / "a")
        reproduce = [python, "-m", "cmmsd", "reproduce", "--quick", "--out"]
        cold = timed(reproduce + [str(root / "out-cold")], env, root)
        warm = timed(reproduce + [str(root / "out-warm")], env, root)
        (root / "b").mkdir()
        env = fresh_copy(root / "b")
        warm_up = timed([python, "-m", "cmmsd.sim.warmup"], env, root)
        after = timed(reproduce + [str(root / "out-after")], env, root)
    print(f"cmmsd reproduce --quick, cold (a fresh copy, nothing compiled): {cold:.1f} s "
          f"(target < 30 s: {'met' if cold < 30 else 'MISSED'})")
    print(f"cmmsd reproduce --quick, warm (the same copy again): {warm:.1f} s "
          f"(cold / warm {cold / warm:.1f}x)")
    print(f"python -m cmmsd.sim.warmup on another fresh copy: {warm_up:.1f} s, then "
          f"reproduce --quick {after:.1f} s (together {warm_up + after:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
