"""The robustness study: the Section V axis over accelerometer noise, friction, stiffness
error and initial-mass error, for the paper's filter and the project's default learner
(examples/robustness.toml, 432 learning runs, about 45 s on 2 cores). Its results are in
docs/robustness/.

Run: python examples/robustness_study.py [OUT]   (the same as: cmmsd sweep
examples/robustness.toml --out OUT). With CMMSD_EXAMPLE_QUICK=1 (the tests) it runs a
corner of the study.
"""

import os
import sys
import tempfile
from pathlib import Path

from cmmsd.io.catalog import robustness_sweep
from cmmsd.sweep import ResultStore, load_sweep, parse_sweep, run_sweep
from cmmsd.sweep.summary import columns_of, summarize


def main() -> None:
    # a script that runs a sweep on local processes guards its top level: they are
    # started with 'spawn', which imports this file again in every worker
    quick = os.environ.get("CMMSD_EXAMPLE_QUICK") == "1"
    sweep = (parse_sweep(robustness_sweep(quick=True), "robustness (quick)") if quick
             else load_sweep(Path(__file__).with_name("robustness.toml")))
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp()) / "robustness"
    outcome = run_sweep(sweep, out)
    summary = summarize(columns_of(ResultStore(out, sweep).table()), list(sweep.axis_values),
                        list(sweep.spec.metrics), sweep.spec.holds)
    print(f"{outcome.computed} points computed, {outcome.failed} failed, in {outcome.seconds:.1f} s")
    print("share of points with the learned jerk within 2 % of the true eq. (6) jerk:")
    for axis, cells in summary["grouped"].items():
        for cell in cells:
            share = "-" if cell["holds"] is None else f"{100 * cell['holds']:.0f} %"
            print(f"  {axis} = {cell['value']!s:6s} {cell['group']:7s} {share}")
    print(f"results in {out}")


if __name__ == "__main__":
    main()
