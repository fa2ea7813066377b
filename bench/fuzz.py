"""`make fuzz`: the long reliability run, and the mutation check.

1. The API surface (tests/reliability/api_surface.py): every public callable's valid
   call with one argument at a time replaced by hostile values (hypothesis,
   derandomised), at least 5,000 cases.
2. The constructors' corpus, malformed logs, damaged scenario files
   (tests/reliability/fuzzing.py).
3. The command line: every command's every argument given hostile values (over 500
   cases, one child process, an alarm per case).
4. The mutation check (bench/mutation.py): each planted bug must make a test fail.

It prints the counts of every outcome (typed error, accepted and sane, bare exception,
hang, silent garbage) and the mutation table, and exits 1 if any case is bare, a hang or
garbage, or any planted bug survives. ``--quick`` skips the mutation check."""

import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from reliability.api_surface import cases_for, examples, sane_for  # noqa: E402
from reliability.fuzzing import (classify, cli_corpus, cli_outcomes, report,  # noqa: E402
                                 run_corpora)

API_EXAMPLES_PER_CALLABLE = 70


def api_surface_counts() -> Counter:
    from hypothesis import HealthCheck, given, settings

    counts: Counter = Counter()
    bad = []
    for example in examples():
        @settings(max_examples=API_EXAMPLES_PER_CALLABLE, derandomize=True, deadline=None,
                  database=None, suppress_health_check=list(HealthCheck))
        @given(cases_for(example))
        def one(call):
            outcome = classify(call, sane_for(example))
            counts[outcome] += 1
            if outcome in ("bare", "garbage", "hang"):
                bad.append((example[0], outcome, {k: repr(v)[:40]
                                                  for k, v in call.keywords.items()}))
        one()
    for item in bad[:20]:
        print("  ", *item)
    return counts


def main() -> int:
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as folder:
        counts = {"api surface": api_surface_counts()}
        counts.update(run_corpora(api_examples=100, logs=600, tomls=600, cli=False,
                                  folder=Path(folder)))
        cli = cli_outcomes(cli_corpus(), Path(folder) / "cli")
        for argv, code, err in cli.details[:20]:
            print("  cli", code, " ".join(argv)[:120], err[-160:].replace("\n", " | "))
        counts["cli"] = cli
    print(report(counts, time.perf_counter() - start))
    bad = sum(c["bare"] + c["hang"] + c["garbage"] for c in counts.values())
    survived = 0
    if "--quick" not in sys.argv:
        import mutation

        sys.argv = sys.argv[:1]  # every mutant
        survived = mutation.main()
    return 1 if bad or survived else 0


if __name__ == "__main__":
    raise SystemExit(main())
