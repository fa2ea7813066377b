"""`make fuzz`: the long reliability run. Hostile arguments to every constructor a user
calls with numbers (hypothesis, derandomised), a generated corpus of malformed logs
(truncations, bit flips, garbage, trailing bytes, bombs, special files), damaged scenario
files (truncations, flips, hostile values, deep nesting, non-UTF-8) and hostile command
lines; it prints the counts of each outcome (tests/reliability/fuzzing.py defines them).
The test suite runs a bounded corner of the same corpora and asserts no bare exception,
hang or silent garbage."""

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from reliability.fuzzing import report, run_corpora  # noqa: E402


def main() -> int:
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as folder:
        counts = run_corpora(api_examples=400, logs=600, tomls=600, cli=True, folder=Path(folder))
    print(report(counts, time.perf_counter() - start))
    bad = sum(c["bare"] + c["hang"] + c["garbage"] for c in counts.values())
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
