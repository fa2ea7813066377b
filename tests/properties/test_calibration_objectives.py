"""`cmmsd calibrate` end to end on simulated printer tables (issue 23, build item 7): for
every objective the recommendation lies on the Pareto front of (vibration, smoothing)
by the stated measure and meets the tolerance when a front candidate does; with
``--objective klipper`` it is the choice Klipper's published rule makes on the table's
``psd_xyz`` (read here from the file, not from cmmsd's reader); and ``klipper.cfg``
carries exactly what the report recommends."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cmmsd.calibration import klipper_rule
from cmmsd.cli import main
from tests.reference.test_klipper_rule import simulated_printer_psd


# the tables' test, stated as a user states it: swept to 200 Hz (max_freq: 200, above
# Klipper's default 135, so that modes up to 150 Hz are excited; the tables' f^2 tilt runs
# on above it)
SWEPT = ("--sweep-band", "5", "200")


def write_klipper_table(folder: Path, seed: int) -> Path:
    """A Klipper resonance table of :func:`simulated_printer_psd` on x, quiet y and z,
    ``psd_xyz`` their sum (as Klipper writes it); read it with ``SWEPT``."""
    f, psd, _, _ = simulated_printer_psd(seed)
    rng = np.random.default_rng(1000 + seed)
    quiet = [1e-3 * (1 + 0.2 * rng.standard_normal(f.size)) ** 2 for _ in range(2)]
    path = folder / f"resonances_x_seed{seed}.csv"
    rows = np.column_stack([f, psd, quiet[0], quiet[1], psd + quiet[0] + quiet[1]])
    np.savetxt(path, rows[1:], delimiter=",", fmt="%.6e",
               header="freq,psd_x,psd_y,psd_z,psd_xyz", comments="")
    return path


def calibrate_json(path: Path, out: Path, *options: str) -> dict:
    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        assert main(["calibrate", str(path), "--out", str(out), "--json", *options]) == 0
    return json.loads(buffer.getvalue())


def _dominated(c, others, measure):
    v = "remaining_vibration" if measure == "cmmsd" else "klipper_remaining_vibration"
    s = "smoothing_m" if measure == "cmmsd" else "klipper_smoothing_m"
    return any(o[v] <= c[v] and o[s] <= c[s] and (o[v] < c[v] or o[s] < c[s])
               for o in others if o["label"] != c["label"])


@settings(max_examples=4, deadline=None)
@given(st.integers(0, 10_000), st.sampled_from(("machine", "smoothing")),
       st.sampled_from(("cmmsd", "klipper")))
def test_the_recommendation_is_on_the_front_and_meets_the_tolerance(tmp_path_factory, seed,
                                                                   objective, measure):
    folder = tmp_path_factory.mktemp("printer")
    summary = calibrate_json(write_klipper_table(folder, seed), folder / "out", *SWEPT,
                             "--objective", objective, "--measure", measure)
    chosen, candidates = summary["recommended"], summary["candidates"]
    assert not _dominated(chosen, candidates, measure)
    assert chosen["label"] in summary["pareto_front"]
    v = "remaining_vibration" if measure == "cmmsd" else "klipper_remaining_vibration"
    front = [c for c in candidates if not _dominated(c, candidates, measure)]
    if any(c[v] <= 0.05 for c in front if c["name"] != "jerk"):
        assert chosen[v] <= 0.05


@settings(max_examples=3, deadline=None)
@given(st.integers(0, 10_000))
def test_objective_klipper_is_klipper_s_choice_and_the_cfg_carries_it(tmp_path_factory, seed):
    folder = tmp_path_factory.mktemp("printer")
    path = write_klipper_table(folder, seed)
    summary = calibrate_json(path, folder / "out", *SWEPT, "--objective", "klipper")
    table = np.loadtxt(path, delimiter=",", skiprows=1)
    _, held = klipper_rule.klipper_calibration(table[:, 0], table[:, 4] * 1e-6)
    chosen = summary["recommended"]
    assert (chosen["name"], chosen["tuned_by"]) == (held.name, "klipper")
    assert chosen["frequency_hz"] == held.frequency
    cfg = (folder / "out" / "klipper.cfg").read_text()
    assert f"shaper_type_x: {held.name}\n" in cfg
    assert f"shaper_freq_x: {held.frequency:.1f}\n" in cfg
    assert "NOT the recommendation" not in cfg
