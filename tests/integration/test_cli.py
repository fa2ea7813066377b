"""`cmmsd reproduce` end to end, in a temporary folder, reading back what it wrote."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

import pytest

FIGURES = ["fig4_reference.png", "fig5_masses.png", "fig6_motor_position.png",
           "fig7_cascade_load.png", "fig8_jerk_and_servo.png", "fig9_planners.png",
           "fig_stability_region.png"]


def cmmsd_command():
    script = shutil.which("cmmsd", path=str(Path(sys.executable).parent))
    return [script] if script else [sys.executable, "-m", "cmmsd.cli"]


@pytest.fixture(scope="module")
def reproduction(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce") / "results"
    completed = subprocess.run(cmmsd_command() + ["reproduce", "--quick", "--out", str(out)],
                               capture_output=True, text=True, timeout=600,
                               env={**os.environ, "COLUMNS": "120"})
    assert completed.returncode == 0, completed.stderr
    return out, completed


def test_writes_figures_results_and_report(reproduction):
    out, completed = reproduction
    for name in FIGURES:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name
    assert "rise-time gain of tuned AF vs pi-paper [%]" in completed.stdout
    # units survive rich's markup (it read "[m/s^3]" and "[kg]" as styles and dropped them)
    assert "jerk initial -> learned [m/s^3]" in completed.stdout
    assert "masses at iteration 3 [kg]" in completed.stdout
    written = [p for p in out.iterdir() if p.suffix == ".png"]
    assert f"and {len(written)} figures" in completed.stdout and len(written) == len(FIGURES)
    report = (out / "report.md").read_text()
    for claim in ("about 3 iterations", "Jerk 65 -> 34", "rise time by 20 %",
                  "Cycle time more than 10 %", "0.2 mm overshoot"):
        assert claim in report
    for baseline in ("against pi-paper", "against pi-vff", "against pi-vff-aff"):
        assert baseline in report
    assert "## A second mode: the three-mass axis" in report
    assert "No trial ran unstable." in report
    # the prior study's trials that ran unstable are stated in the report, per spread,
    # not printed as raw Python warnings besides (make demo printed two)
    assert "UnstableLoopWarning" not in completed.stderr, completed.stderr
    assert "unstable trials (radius >= 1) at" in report or "; no trial unstable" in report
    assert not list(out.glob(".*.tmp"))
    assert "## Planning against vibration, and the physical limit" in report
    assert (out / "fig9_planners.png").read_bytes()[:4] == b"\x89PNG"


def test_results_schema_and_the_papers_learning_claims(reproduction):
    out, _ = reproduction
    results = json.loads((out / "results.json").read_text())
    for key in ("initial_jerk", "final_jerk", "true_masses", "iterations", "rise_time",
                "cycle_time", "overshoot_mm", "rise_time_gain_pct", "cycle_time_gain_pct"):
        assert key in results
    assert set(results["rise_time"]) == {"conventional", "af_initial", "af_tuned"}
    four = {"cascade_bang_bang", "cascade_jerk", "af_initial", "af_tuned"}
    assert set(results["cycle_time"]) == four == set(results["overshoot_mm"])
    assert all(set(it) >= {"masses", "jerk"} for it in results["iterations"])
    assert abs(results["initial_jerk"] - 65.1) < 0.1
    from importlib import metadata

    assert results["software"]["cmmsd"] == metadata.version("cmmsd")
    assert results["software"]["numpy"] == metadata.version("numpy")
    third = results["iterations"][3]
    assert abs(third["jerk"] - 34.0) <= 0.05 * 34.0
    true_load = results["true_masses"][-1]
    assert abs(third["masses"][-1] - true_load) <= 0.05 * true_load
    planners = {p["name"]: p for p in results["planners"]["planners"]}
    assert set(planners) == {"bang-bang", "paper jerk, eq. (6)", "exact jerk rule",
                             "closed-loop-aware jerk", "ZV", "ZVD", "EI"}
    limit = results["planners"]["minimum_time"]
    for name in ("ZV", "ZVD", "closed-loop-aware jerk"):  # these cancel the mode that rings
        assert planners[name]["move_time"] >= limit
    study = results["estimator_study"]
    assert {row["estimator"] for row in study} == {
        "paper filter (per sample, eqs. 3-4)", "pooled, the paper's model",
        "pooled, with friction terms"}
    assert len(results["direct_learning"]["direct_iterations"]) >= 4
    # the report's numbers are the json's numbers
    report = (out / "report.md").read_text()
    assert f"{results['tuned_jerk']:.2f} m/s^3" in report


def test_baselines_margins_drive_and_stability_of_every_trial(reproduction):
    out, _ = reproduction
    results = json.loads((out / "results.json").read_text())
    assert results["drive"]["computation_delay"] and not results["drive"]["ideal"]
    assert 1000 <= results["drive"]["current_loop_bandwidth_hz"] <= 2000
    assert results["drive"]["force_limit"] is not None
    assert set(results["baselines"]) == {"pi-paper", "pi-vff", "pi-vff-aff"}
    keys = {"rise_time", "cycle_time_2mm", "cycle_time_0p2mm", "settle_after_move_end",
            "overshoot_mm", "crossover_hz", "phase_margin_deg", "gain_margin_db",
            "spectral_radius"}
    for name, row in results["baselines"].items():
        assert keys <= set(row), name
        assert row["phase_margin_deg"] >= 45.0 and row["gain_margin_db"] >= 6.0, name
        assert row["spectral_radius"] < 1.0
    assert keys - {"rise_time", "cycle_time_2mm", "cycle_time_0p2mm", "overshoot_mm",
                   "settle_after_move_end"} <= set(results["af"])
    # continuity: the old keys are the velocity-feed-forward baseline
    assert results["rise_time"]["conventional"] == results["baselines"]["pi-vff"]["rise_time"]
    radii = results["trial_spectral_radius"]
    assert len(radii) == len(results["iterations"])
    assert max(r for run in results["trial_spectral_radius_by_run"].values() for r in run) < 1
    assert results["unstable_trials"] == []
    assert max(results["second_mode"]["trial_spectral_radius"]) < 1
    for run in results["runs"].values():
        assert set(run["settling"]) == {"load_2mm", "load_0p2mm", "motor_0p2mm"}
    # "holds" is judged at the paper's number, per baseline, in the report
    report = (out / "report.md").read_text()
    row = next(line for line in report.splitlines()
               if line.startswith("| Tuned AF improves the rise time by 20 %"))
    for name, cell in zip(("pi-paper", "pi-vff", "pi-vff-aff"), row.split(" | ")[2:5]):
        gain = results["baselines"][name]["rise_time_gain_pct"]
        assert cell.startswith("yes" if gain >= 20.0 else "no"), (name, cell, gain)
        assert f"{gain:+.1f} %" in cell


@pytest.mark.slow
def test_the_ideal_drive_still_runs(tmp_path):
    out = tmp_path / "ideal"
    completed = subprocess.run(cmmsd_command() + ["reproduce", "--quick", "--drive", "ideal",
                                                  "--out", str(out)],
                               capture_output=True, text=True, timeout=600)
    assert completed.returncode == 0, completed.stderr
    results = json.loads((out / "results.json").read_text())
    assert results["drive"]["ideal"] and not results["drive"]["computation_delay"]
    assert "the ideal drive of eq. (1)" in (out / "report.md").read_text()


def test_bad_option_is_a_clear_error(tmp_path):
    completed = subprocess.run(cmmsd_command() + ["reproduce", "--seed", "x"],
                               capture_output=True, text=True)
    assert completed.returncode == 2
    assert "--seed" in completed.stderr


def test_af_is_held_to_the_baselines_margin_rule(reproduction):
    """Issue 25, item 4: one rule for every controller, the force-command loop included,
    with the delay margin stated beside the phase margin."""
    import math

    out, _ = reproduction
    results = json.loads((out / "results.json").read_text())
    rows = [*results["baselines"].items(), ("af", results["af"])]
    for name, row in rows:
        loops = row["loops"]
        assert "force" in loops, name
        assert row["phase_margin_deg"] == min(m["phase_margin_deg"] for m in loops.values())
        assert row["gain_margin_db"] == min(m["gain_margin_db"] for m in loops.values())
        assert row["delay_margin_s"] == min(m["delay_margin_s"] for m in loops.values())
        for m in loops.values():
            assert m["delay_margin_s"] == pytest.approx(
                math.radians(m["phase_margin_deg"]) / (2 * math.pi * m["phase_margin_hz"]))
    af = results["af"]
    assert af["phase_margin_deg"] <= af["loops"]["pd"]["phase_margin_deg"]
    report = (out / "report.md").read_text()
    rule = results["margin_rule"]
    short = af["phase_margin_deg"] < rule["phase_margin_deg"] or \
        af["gain_margin_db"] < rule["gain_margin_db"]
    assert "Held to the baselines' rule" in report
    assert ("is not met by AF" in report) == short


def test_the_tuned_gains_are_in_both_outputs(reproduction):
    """Issue 25, item 10: a referee rebuilds each loop from the gains written."""
    out, _ = reproduction
    results = json.loads((out / "results.json").read_text())
    report = (out / "report.md").read_text()
    for name, row in results["baselines"].items():
        gains = row["gains"]
        assert gains["velocity_gain_n_s_per_m"] > 0 and gains["position_gain_per_s"] > 0
        assert f"{name}: k_p {gains['position_gain_per_s']:.6g} 1/s, K_v " \
               f"{gains['velocity_gain_n_s_per_m']:.6g} N s/m" in report
    af = results["af"]["gains"]
    assert len(af["masses_kg"]) == 2 and f"k_1 {af['derivative_gain_n_s_per_m']:.6g}" in report


def test_fig7_statement_is_a_row_per_baseline(reproduction):
    """Issue 25, item 2: the paper's Fig. 7 statement (the jerk-limited cascade settles
    within 2 mm sooner than bang-bang) measured against every baseline."""
    out, _ = reproduction
    results = json.loads((out / "results.json").read_text())
    report = (out / "report.md").read_text()
    row = next(line for line in report.splitlines()
               if line.startswith("| The jerk-limited cascade's cycle is shorter"))
    for name, b in results["baselines"].items():
        bang, jerk = b["bang_bang_cycle_time_2mm"], b["cycle_time_2mm"]
        assert f"{bang:.3f} -> {jerk:.3f} s" in row, name


def test_under_estimated_masses_keep_af_stable_is_a_row(reproduction):
    """Issue 25, item 8: the Section V statement tested on a grid, with its row."""
    out, _ = reproduction
    results = json.loads((out / "results.json").read_text())
    u = results["underestimated_masses_stability"]
    assert u["points"] == 500 and u["stable"] == (u["largest_spectral_radius"] < 1.0)
    assert all(0.1 <= r <= 1.0 for r in u["at_ratios"])
    report = (out / "report.md").read_text()
    row = next(line for line in report.splitlines()
               if line.startswith("| Under-estimated masses keep AF stable"))
    assert f"largest {u['largest_spectral_radius']:.5f}" in row
    # the region is drawn from the whole grid, whose worst point is the row's (item 3)
    radii = np.asarray(u["spectral_radii"])
    assert radii.shape == (len(u["m1_ratios"]), len(u["m2_ratios"])) == (20, 25)
    assert radii.max() == u["largest_spectral_radius"]
    assert (out / "fig_stability_region.png").read_bytes()[:4] == b"\x89PNG"


def test_the_prior_spread_is_varied_and_its_verdict_stated(reproduction):
    """Issue 25, item 7: the convergence claim rests on a hand-chosen prior; the run
    varies it and says at which spreads the claim holds."""
    out, _ = reproduction
    results = json.loads((out / "results.json").read_text())
    report = (out / "report.md").read_text()
    # issue 25, item 4: the paper's filter and the pooled learner, each at every spread
    for learner, start in (("paper filter", "| (added) the convergence claim with the "
                                            "load's prior"),
                           ("pooled, with friction terms", "| (added) the same, learned "
                                                           "by the pooled learner with "
                                                           "friction terms")):
        study = [p for p in results["prior_sensitivity"] if p["learner"] == learner]
        assert [p["load_prior_std_kg"] for p in study] == [30.0, 50.0, 70.0, 100.0, 150.0]
        row = next(line for line in report.splitlines() if line.startswith(start))
        for p in study:
            c = p["converged_iteration_5pct"]
            assert (f"{p['load_prior_std_kg']:g} kg: " + (f"iteration {c}" if c is not None
                                                          else "never")) in row
            assert (p["unstable_trials"] > 0) == (p["max_trial_spectral_radius"] >= 1.0)
            assert f"{p['max_trial_spectral_radius']:.5f}" in row
            if p["unstable_trials"]:  # every unstable trial reported (item 4)
                assert f"{p['load_prior_std_kg']:g} kg ({p['unstable_trials']})" in row
        verdicts = row.split("|")[3:-2]  # one cell per baseline
        holds = all(p["converged_iteration_5pct"] is not None
                    and p["converged_iteration_5pct"] <= 3 for p in study)
        assert all(v.strip().startswith("yes" if holds else "no") for v in verdicts), row


def test_the_timing_claims_are_shown_with_the_tuning_varied(reproduction):
    """Issue 25, item 1: other position gains meet the same margin rule; the report
    shows AF's gains against each and says where the rise-time claim turns."""
    out, _ = reproduction
    results = json.loads((out / "results.json").read_text())
    study = results["tuning_sensitivity"]
    assert study[0]["varied"] == "default" and study[0]["position_gain_per_s"] == 14.0
    assert {r["varied"] for r in study} >= {"position_gain", "velocity_filter",
                                           "integral_ratio", "period"}
    fast = [r for r in study if r["varied"] == "period"]
    assert min(r["period_s"] for r in fast) == 125e-6
    # a faster loop admits a larger K_v by the same rule (issue 25, item 3)
    assert min(r["velocity_gain_n_s_per_m"] for r in fast) > study[0]["velocity_gain_n_s_per_m"]
    gains = [r["velocity_gain_n_s_per_m"] for r in study]
    assert gains[0] == pytest.approx(results["baselines"]["pi-vff"]["gains"]
                                     ["velocity_gain_n_s_per_m"])  # the same rule, same K_v
    report = (out / "report.md").read_text()
    assert "## The timing claims with the baselines' tuning varied" in report
    for row in study:
        assert f"| {1e6 * row['period_s']:g} | {1e6 * row['af_period_s']:g} | " \
               f"{row['position_gain_per_s']:g} | {1e3 * row['velocity_filter_s']:g} | " \
               f"{row['integral_ratio']:g} | {row['velocity_gain_n_s_per_m']:.4g} |" in report
    # one rule for every contender: where the cascade's loop rate changes, AF's does too
    # (issue 25, item 3)
    for row in study:
        assert row["af_period_s"] == (row["period_s"] if row["varied"] in
                                      ("period", "fast drive") else 1e-3)
    for claim in ("The rise-time claim: ", "The 2 mm cycle claim: "):
        line = next(x for x in report.splitlines() if x.startswith(claim))
        assert "holds at" in line or "turns on the tuning" in line
    # pi-paper: the rise-time claim holds at k_p 14 and fails at 30 (the case)
    paper = [r["baselines"]["pi-paper"]["rise_time_gain_pct"] for r in study]
    if paper[0] >= 20.0 and min(paper) < 20.0:
        assert "turns on the tuning against pi-paper" in report


def test_the_three_mass_text_quotes_the_masses_its_figures_use(reproduction):
    """Issue 25, item 6: the masses an iteration ran with (its runs) are quoted as such,
    apart from what it learned; the crossover is shown with the least margin's frequency."""
    out, _ = reproduction
    results = json.loads((out / "results.json").read_text())
    m = results["second_mode"]
    it = results["tuned_iteration"]
    ran = ", ".join(f"{x:.1f}" for x in m["iteration_masses"][it])
    learned = ", ".join(f"{x:.1f}" for x in m["learned_masses"][it])
    report = (out / "report.md").read_text()
    assert f"it ran with {ran} kg (the AF row and its runs use these) and learned {learned}" \
        in report
    assert m["iteration_masses"][it] == m["learned_masses"][it - 1]  # learned, then run
    assert "| least PM at [Hz] |" in report


def test_vibratory_behaviour_and_misestimated_masses_are_rows(reproduction):
    """Issue 25, item 8: "better vibratory behaviour" on both moves, and the 0.2 mm limit
    with every mass 15 % low against pi-vff-aff with its feed-forward low alike."""
    out, _ = reproduction
    results = json.loads((out / "results.json").read_text())
    report = (out / "report.md").read_text().splitlines()
    vib = next(x for x in report if x.startswith("| Tuned AF has the better vibratory"))
    af_bb = results["runs"]["af_tuned_servo"]["settling"]["load_2mm"]["from_start"]
    for name, b in results["baselines"].items():
        assert f"bang-bang {af_bb:.3f} vs {b['bang_bang_cycle_time_2mm']:.3f} s" in vib
    low = results["misestimated_masses"]
    assert low["factor"] == 0.85
    row = next(x for x in report if x.startswith("| (added) the 0.2 mm limit with every mass"))
    ov = low["motor_overshoot_mm"]
    assert f"{ov['af_bang_bang']:.3f} mm bang-bang" in row
    assert ("| yes " in row) == (max(ov["af_bang_bang"], ov["af_jerk"]) <= 0.2)


def test_the_three_mass_variant_s_second_mode_binds_the_tuning(reproduction):
    """Issue 25, item 5: the second mode lies where it binds the cascade (K_v at least
    10 % below the same rule with that mode made rigid), and the report says so from the
    numbers in results.json."""
    out, _ = reproduction
    m = json.loads((out / "results.json").read_text())["second_mode"]
    k_v = m["controllers"]["pi-paper"]["gains"]["velocity_gain_n_s_per_m"]
    k_rigid = m["rigid_second_mode"]["gains"]["velocity_gain_n_s_per_m"]
    assert k_v < 0.9 * k_rigid
    assert 0.8 < m["modes_hz"][1] / m["rigid_second_mode"]["crossover_hz"] < 1.6
    report = (out / "report.md").read_text()
    assert (f"The second mode binds the tuning: the rule gives the baselines K_v = {k_v:,.0f}"
            f" N s/m on this plant against {k_rigid:,.0f} N s/m") in report


def test_the_jerk_sweep_is_a_section_with_its_best_jerk_per_band(reproduction):
    """Issue 25, item 3: settling against the jerk in both bands, for tuned AF and
    pi-vff-aff; the report's "best" per band is the sweep's minimum in results.json."""
    out, _ = reproduction
    sweep = json.loads((out / "results.json").read_text())["jerk_sweep"]
    assert [r["factor_of_eq6"] for r in sweep] == [0.5, 0.75, 1.0, 1.5, 2.0, None]
    report = (out / "report.md").read_text()
    assert "## The jerk swept" in report
    line = next(x for x in report.splitlines() if x.startswith("Best jerk per band: "))
    for name in ("af", "pi-vff-aff"):
        for band, key in (("2 mm", "load_2mm_s"), ("0.2 mm", "load_0p2mm_s")):
            times = [r[name][key] if r[name][key] is not None else float("inf") for r in sweep]
            best = sweep[int(np.argmin(times))]
            label = "bang-bang" if best["factor_of_eq6"] is None else f"x{best['factor_of_eq6']:g}"
            assert f"{name}, {band}: best {label} ({min(times):.3f} s)" in line
