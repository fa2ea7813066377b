"""What each calibration objective recommends on printer-like spectra, scored by
Klipper's own criterion (issue 23): not a speed benchmark, a decision benchmark.

Each seed is a simulated Klipper resonance table (the generator of
``tests/reference/test_klipper_rule.py``, written by
``tests/properties/test_calibration_objectives.py``: one to three modes at 20-150 Hz,
damping 0.02-0.15, Welch scatter, a floor),
written as ``resonances_x_*.csv`` with ``psd_xyz`` and read back through ``cmmsd calibrate
--json`` end to end (the sweep's input divided out by default, stated as swept to
200 Hz), once per objective and measure. Klipper's own choice (its scan, score
and family rule as of 2025-08) is the peer, computed in the same run by
``cmmsd.calibration.klipper_rule``. "No worse than Klipper" is the issue's criterion:
remaining vibration by Klipper's measure within +1 point of Klipper's choice and
Klipper's smoothing at most 1.3x. Printed per seed and as counts; also the median ratio
of the recommendation's smoothing to Klipper's choice's and how often each objective
recommends the jerk ramp.

Run: python bench/calibration_objectives.py [--seeds N]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.properties.test_calibration_objectives import (  # noqa: E402
    SWEPT, calibrate_json, write_klipper_table)

CONTENDERS = (("machine", "cmmsd"), ("machine", "klipper"), ("smoothing", "klipper"),
              ("klipper", "klipper"))


def main_() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=12)
    args = parser.parse_args()
    no_worse = {c: 0 for c in CONTENDERS}
    jerk = {c: 0 for c in CONTENDERS}
    ratios = {c: [] for c in CONTENDERS}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for seed in range(args.seeds):
            path = write_klipper_table(folder, seed)
            row = [f"seed {seed:2d}"]
            for objective, measure in CONTENDERS:
                out = folder / f"out-{seed}-{objective}-{measure}"
                summary = calibrate_json(path, out, *SWEPT, "--objective", objective,
                                         "--measure", measure)
                klipper = summary["klipper_own_choice"]
                chosen = summary["recommended"]
                ok = (chosen["klipper_remaining_vibration"]
                      <= klipper["klipper_remaining_vibration"] + 0.01
                      and chosen["klipper_smoothing_m"] <= 1.3 * klipper["klipper_smoothing_m"])
                no_worse[(objective, measure)] += ok
                jerk[(objective, measure)] += chosen["name"] == "jerk"
                ratios[(objective, measure)].append(chosen["klipper_smoothing_m"]
                                                    / klipper["klipper_smoothing_m"])
                row.append(f"{objective}/{measure}: {chosen['label']} "
                           f"{100 * chosen['klipper_remaining_vibration']:.1f} % "
                           f"{1e3 * chosen['klipper_smoothing_m']:.3f} mm"
                           + ("" if ok else " (worse)"))
            row.append(f"| Klipper's: {klipper['label']} "
                       f"{100 * klipper['klipper_remaining_vibration']:.1f} % "
                       f"{1e3 * klipper['klipper_smoothing_m']:.3f} mm")
            print("; ".join(row), flush=True)
    for contender in CONTENDERS:
        print(f"objective {contender[0]}, measure {contender[1]}: no worse than Klipper's "
              f"choice by Klipper's criterion on {no_worse[contender]}/{args.seeds}; "
              f"jerk ramp recommended on {jerk[contender]}/{args.seeds}; smoothing / "
              f"Klipper's choice's: median {statistics.median(ratios[contender]):.2f}, "
              f"max {max(ratios[contender]):.2f}")


if __name__ == "__main__":
    main_()
