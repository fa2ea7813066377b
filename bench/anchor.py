"""The simulator's closed-loop step against the hand-written C anchor of the same hot
path (issue 15): ``../shared/bench/c_anchor.c`` compiled here with the system compiler,
from where it is (never copied), and ``../shared/bench/c_anchor_ratio.py`` run with it:
cmmsd's batch on one thread and the C anchor in the same run, the ratio printed last.

Run: python bench/anchor.py   (prints a message and exits 0 without a compiler or
without ../shared/bench)
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

from cmmsd.export.sil import find_compiler

SHARED_BENCH = Path(os.environ.get("CMMSD_SHARED_BENCH",
                                   Path(__file__).resolve().parents[2] / "shared" / "bench"))


def main() -> int:
    source, driver = SHARED_BENCH / "c_anchor.c", SHARED_BENCH / "c_anchor_ratio.py"
    if not source.is_file() or not driver.is_file():
        print(f"anchor: skipped, {SHARED_BENCH} holds no c_anchor.c / c_anchor_ratio.py "
              "(the ../shared folder beside the checkout, or CMMSD_SHARED_BENCH)")
        return 0
    compiler = find_compiler()
    if compiler is None:
        print("anchor: skipped, no C compiler (cc, gcc, clang or $CC)")
        return 0
    with tempfile.TemporaryDirectory(prefix="cmmsd-anchor-") as folder:
        executable = Path(folder) / "c_anchor"
        # the build line of ../shared/bench/README.md
        subprocess.run([compiler, "-O3", "-march=native", "-o", str(executable), str(source),
                        "-lm"], check=True)
        return subprocess.run([sys.executable, str(driver), str(executable)]).returncode


if __name__ == "__main__":
    sys.exit(main())
