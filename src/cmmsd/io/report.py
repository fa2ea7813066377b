"""report.md: what a person reads first after ``cmmsd reproduce``.

Every number comes from the same summary dict that is written to results.json.
"""

from __future__ import annotations

import math


def _planner_section(p: dict) -> list[str]:
    rows = {r["name"]: r for r in p["planners"]}
    lines = [
        "",
        "## Planning against vibration, and the physical limit",
        "",
        f"Every planner plans the 900 mm move from the learned masses "
        f"({', '.join(f'{m:.1f}' for m in p['learned_masses'])} kg). Eq. (6) uses the free "
        f"two-mass mode ({p['free_mode_hz']:.2f} Hz); under acceleration feedback the motor is "
        f"held to its reference and the load rings against it at {p['closed_loop_mode_hz']:.2f} Hz "
        "(the least damped pole of the sampled closed loop), which the closed-loop-aware jerk "
        "and the shapers (designed undamped) use. The physical limit is the shortest move with "
        f"|a| <= a_max that leaves that mode at rest: {p['minimum_time']:.4f} s (three-switch "
        "bang-bang). Residual vibration: the largest load deviation from the target after the "
        "reference has ended; the last column runs the same plan on an axis whose masses are "
        "20 % above the learned ones.",
        "",
        "| planner | move [s] | cycle, 2 mm [s] | cycle, 0.2 mm [s] | residual vibration [mm] "
        "| move / limit | residual, masses +20 % [mm] |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in p["planners"]:
        lines.append(f"| {r['name']} | {r['move_time']:.4f} | {_s(r['cycle_time'])} | "
                     f"{_s(r['fine_cycle_time'])} | {r['residual_vibration_mm']:.3f} | "
                     f"{r['limit_ratio']:.3f} | {r['residual_vibration_mass_error_mm']:.3f} |")
    paper = rows["paper jerk, eq. (6)"]
    shapers = [rows[k] for k in ("ZV", "ZVD", "EI") if rows[k]["cycle_time"] is not None]
    better = [r for r in shapers if paper["cycle_time"] is not None
              and r["cycle_time"] < paper["cycle_time"]
              and r["residual_vibration_mm"] <= paper["residual_vibration_mm"]]
    if better:
        best = min(better, key=lambda r: r["cycle_time"])
        verdict = (f"The {best['name']} shaper's cycle time ({best['cycle_time']:.4f} s) is shorter "
                   f"than the paper's jerk rule's ({paper['cycle_time']:.4f} s) at no more residual "
                   f"vibration ({best['residual_vibration_mm']:.3f} mm against "
                   f"{paper['residual_vibration_mm']:.3f} mm).")
    else:
        fastest = min(shapers, key=lambda r: r["cycle_time"]) if shapers else None
        quietest = min(shapers, key=lambda r: r["residual_vibration_mm"]) if shapers else None
        verdict = ("No shaper is both faster than the paper's jerk rule and at no more residual "
                   "vibration" + (
                       f": the fastest, {fastest['name']}, settles in {fastest['cycle_time']:.4f} s "
                       f"against {paper['cycle_time']:.4f} s with {fastest['residual_vibration_mm']:.3f} "
                       f"mm of vibration against {paper['residual_vibration_mm']:.3f} mm; the "
                       f"quietest, {quietest['name']}, leaves {quietest['residual_vibration_mm']:.3f} "
                       "mm. What remains after the move is set by friction and noise at this "
                       "level, not by the planner alone." if fastest else "."))
    lines += ["", verdict, "", "![planners](fig9_planners.png)"]
    return lines


FIGURES = (
    ("fig4_reference.png", "Fig. 4: reference moves (position, acceleration)"),
    ("fig5_masses.png", "Fig. 5: stop-stage modal masses per iteration"),
    ("fig6_motor_position.png", "Fig. 6: motor position at the stop"),
    ("fig7_cascade_load.png", "Fig. 7: load position, cascade with and without jerk"),
    ("fig8_jerk_and_servo.png", "Fig. 8: load position, AF after jerk and servo learning"),
    ("fig9_planners.png", "Planners against the frequency error of the mode that rings"),
    ("fig_stability_region.png", "AF's spectral radius over under-estimated masses "
     "(Section V's statement, on the grid of its row)"),
)


def _s(x: float | None, digits: int = 4) -> str:
    return "not settled" if x is None else f"{x:.{digits}f} s"


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{x:+.1f} %"


# The paper's own numbers: a claim holds when the run reaches them, not nearly.
PAPER_THRESHOLDS = {
    "convergence_iterations": 3,      # "the masses converge in about 3 iterations"
    "initial_jerk": 65.0,             # m/s^3
    "learned_jerk": 34.0,             # m/s^3
    "rise_time_gain_pct": 20.0,       # "improves the rise time by 20 %"
    "overshoot_limit_mm": 0.2,        # the industrial limit the paper cites
    "cycle_time_gain_pct": 10.0,      # "more than 10 % shorter"
}
CONVERGENCE_BAND = 0.05  # "converged": every mass within 5 % of the truth
JERK_BAND_PCT = 5.0      # the learned jerk within 5 % of 34


def _verdict(holds: bool | None, value: str) -> str:
    if holds is None:
        return f"n/a ({value})"
    return f"{'yes' if holds else 'no'} ({value})"


def _tuning_section(s: dict) -> list[str]:
    """The timing claims with the baselines' position gain varied (issue 25, item 1)."""
    study = s.get("tuning_sensitivity") or []
    if not study:
        return []
    t = PAPER_THRESHOLDS
    names = list(s["baselines"])
    lines = ["", "## The timing claims with the baselines' tuning varied", "",
             "The margin rule fixes the position gain, the velocity filter and the PI's "
             "integral ratio, and retunes K_v; other choices meet the same rule. Each row "
             "varies one choice, retunes K_v by the rule and runs the baselines again (new "
             "noise; the first row is the scenario's rule), against the same tuned AF. "
             "The last rows close the loops at a drive's rate (250 and 125 us; drives close "
             "the speed loop at 62.5-250 us), the cascade's and AF's alike: one rule for "
             "every contender, AF with its tuned masses (and learned jerk) at that rate "
             "(the AF column says at which). Cells: AF's gain in rise time / 2 mm cycle / "
             "0.2 mm cycle; the claims need "
             f">= {t['rise_time_gain_pct']:g} % / > {t['cycle_time_gain_pct']:g} % / > "
             f"{t['cycle_time_gain_pct']:g} %.", "",
             "| choice varied | loop period [us] | AF's period [us] | k_p [1/s] | velocity "
             "filter [ms] | T_i ratio | K_v [N s/m] | " + " | ".join(names) + " |",
             "|---|---|---|---|---|---|---|" + "---|" * len(names)]
    for row in study:
        cells = []
        for n in names:
            g = row["baselines"][n]
            cells.append(" / ".join(_pct(g[k]) for k in ("rise_time_gain_pct",
                                                          "cycle_time_gain_pct",
                                                          "cycle_time_0p2mm_gain_pct")))
        choice = {"default": "none (the scenario's rule)", "position_gain": "k_p",
                  "velocity_filter": "velocity filter", "integral_ratio": "T_i ratio",
                  "period": "the loop period (AF and cascade)",
                  "fast drive": "loop period and velocity filter"}.get(row["varied"],
                                                                       row["varied"])
        af_period = row.get("af_period_s") or s.get("period_s") or row["period_s"]
        lines.append(f"| {choice} | {1e6 * row['period_s']:g} | {1e6 * af_period:g} | "
                     f"{row['position_gain_per_s']:g} | "
                     f"{1e3 * row['velocity_filter_s']:g} | {row['integral_ratio']:g} | "
                     f"{row['velocity_gain_n_s_per_m']:.4g} | " + " | ".join(cells) + " |")
    def verdicts(key: str, threshold: float, strict: bool) -> str:
        groups = {"holds at every tuning": [], "holds at none": [], "turns on the tuning": []}
        for n in names:
            values = [r["baselines"][n][key] for r in study]
            passed = [v is not None and (v > threshold if strict else v >= threshold)
                      for v in values]
            groups["holds at every tuning" if all(passed) else "holds at none"
                   if not any(passed) else "turns on the tuning"].append(n)
        return "; ".join(f"{k} against {', '.join(v)}" for k, v in groups.items() if v)

    lines += ["", "The rise-time claim: " + verdicts("rise_time_gain_pct",
                                                    t["rise_time_gain_pct"], False) + ".",
              "The 2 mm cycle claim: " + verdicts("cycle_time_gain_pct",
                                                  t["cycle_time_gain_pct"], True) + ".",
              "The 0.2 mm cycle (added): " + verdicts("cycle_time_0p2mm_gain_pct",
                                                      t["cycle_time_gain_pct"], True) + "."]
    return lines


def _claims_section(s: dict) -> list[str]:
    """The paper's claims, one column per baseline, judged at the paper's numbers."""
    t = PAPER_THRESHOLDS
    names = list(s["baselines"])
    b = s["baselines"]
    true, tuned, it = s["true_masses"], s["tuned_masses"], s["tuned_iteration"]
    c5 = s["converged_iteration_5pct"]
    rows = []

    def same(holds, value, why):
        rows.append((claim_text, threshold, [_verdict(holds, value)] * len(names), why))

    claim_text, threshold = ("Masses converge in about 3 iterations (Fig. 5)",
                             f"every mass within {CONVERGENCE_BAND:.0%} [C] by iteration "
                             f"{t['convergence_iterations']} [P: 'about 3']")
    load_err = abs(tuned[-1] - true[-1]) / true[-1] * 100.0
    same(c5 is not None and c5 <= t["convergence_iterations"],
         f"iteration {c5}" if c5 is not None else "never",
         f"at iteration {it}: ({', '.join(f'{m:.1f}' for m in tuned)}) kg against "
         f"({', '.join(f'{m:.0f}' for m in true)}) kg (load {load_err:.1f} % off); no "
         "baseline enters this claim")
    claim_text, threshold = ("Jerk 65 -> 34 m/s^3 (Fig. 8)",
                             f"{t['initial_jerk']:g} -> {t['learned_jerk']:g} m/s^3 [P] "
                             f"(within {JERK_BAND_PCT:g} % [C])")
    jerk_err = abs(s["tuned_jerk"] - t["learned_jerk"]) / t["learned_jerk"] * 100.0
    same(jerk_err <= JERK_BAND_PCT and abs(s["initial_jerk"] - t["initial_jerk"]) <= 0.5,
         f"{s['initial_jerk']:.2f} -> {s['tuned_jerk']:.2f} m/s^3",
         "partly true by construction: the true masses (200, 40 kg) were chosen so that "
         f"eq. (6) gives 34 ({s['true_jerk']:.2f}), and the first guess so that it gives 65; "
         f"what the run shows is that the learning reaches eq. (6) of the true masses "
         f"within {jerk_err:.1f} % of 34")

    def per_baseline(key: str, compare) -> list[str]:
        return [compare(b[n].get(key)) for n in names]

    claim_text = "AF with the initial masses is faster than the conventional control but " \
                 "overshoots more (Fig. 6)"
    threshold = ("rise time below the baseline's and motor overshoot above it [P: the "
                 "paper's words] (bang-bang [C])")
    af_ov = s["af_initial_bang_bang_overshoot_mm"]
    for variant, key, rise_key in (
            ("PD gains scaled by the estimated m1 (the default)", "af_initial_rise_time_gain_pct",
             "af_initial"),
            (f"PD gains fixed, placed with m1 = {s['af_fixed_gains']['gain_mass']:g} kg",
             "af_fixed_initial_rise_time_gain_pct", "af_fixed_initial")):
        cells = []
        overshoot = af_ov if rise_key == "af_initial" else \
            s["runs"]["af_fixed_initial"]["motor_overshoot_mm"]
        for n in names:
            gain = b[n][key]
            faster = gain is not None and gain > 0.0
            more = overshoot > b[n]["overshoot_mm"]
            cells.append(_verdict(faster and more, f"{_pct(gain)} faster, overshoot "
                                  f"{overshoot:.3f} vs {b[n]['overshoot_mm']:.3f} mm"))
        rows.append((f"{claim_text}: {variant}", threshold, cells,
                     "the gain and overshoot are measured against each baseline; the PD "
                     "design choice moves the verdict"))
    claim_text = "Tuned AF improves the rise time by 20 % (Fig. 6)"
    threshold = f">= {t['rise_time_gain_pct']:g} % [P]; rise into 0.2 mm [C]"
    cells = per_baseline("rise_time_gain_pct", lambda g: _verdict(
        None if g is None else g >= t["rise_time_gain_pct"], _pct(g)))
    late = {n: (b[n]["rise_time"] - s["runs"][f"{n}_bang_bang"]["move_duration"])
            if b[n]["rise_time"] is not None else None for n in names}
    why = ("rise time: the motor stays within 0.2 mm of the target from then on, bang-bang "
           "move (" + f"{s['runs']['af_tuned_servo']['move_duration']:.3f} s" + "); the "
           "baselines' motors are there " + ", ".join(
               f"{n} {'never' if late[n] is None else f'{late[n] * 1e3:+.0f} ms'}"
               for n in names) + " after the move ends, tuned AF "
           f"{(s['rise_time']['af_tuned'] - s['runs']['af_tuned_servo']['move_duration']) * 1e3:+.0f} ms"
           + _feedforward_spread(b, "rise_time_gain_pct"))
    rows.append((claim_text, threshold, cells, why))
    claim_text = "Tuned AF meets the industrial 0.2 mm overshoot limit"
    threshold = f"motor overshoot <= {t['overshoot_limit_mm']:g} mm [P]"
    ov = s["overshoot_mm"]["af_tuned"]
    ov_bb = s["af_tuned_bang_bang_overshoot_mm"]
    same(ov <= t["overshoot_limit_mm"] and ov_bb <= t["overshoot_limit_mm"],
         f"{ov:.3f} mm jerk-tuned, {ov_bb:.3f} mm bang-bang", "no baseline enters this claim")
    low = s.get("misestimated_masses")
    if low is not None:
        ov_low = low["motor_overshoot_mm"]
        claim_text = (f"(added) the 0.2 mm limit with every mass {100 * (1 - low['factor']):.0f} "
                      "% under-estimated")
        worst = max(ov_low["af_bang_bang"], ov_low["af_jerk"])
        same(worst <= t["overshoot_limit_mm"],
             f"{ov_low['af_jerk']:.3f} mm eq. (6) move, {ov_low['af_bang_bang']:.3f} mm bang-bang",
             "AF placed with the low masses (its jerk from eq. (6) of them); pi-vff-aff with "
             "its feed-forward mass low by the same factor keeps "
             f"{ov_low['pi-vff-aff_jerk']:.3f} mm (eq. (6)) and "
             f"{ov_low['pi-vff-aff_bang_bang']:.3f} mm (bang-bang)")
    runs = s["runs"]
    claim_text = "Tuned AF has the better vibratory behaviour (Section V)"
    threshold = ("load within 2 mm sooner than the baseline, bang-bang and eq. (6) moves [C: "
                 "the paper states no measure]")

    def vibration(n: str) -> str:
        af_bb = runs["af_tuned_servo"]["settling"]["load_2mm"]["from_start"]
        af_j = runs["af_tuned"]["settling"]["load_2mm"]["from_start"]
        b_bb, b_j = b[n].get("bang_bang_cycle_time_2mm"), b[n].get("cycle_time_2mm")
        if None in (af_bb, af_j, b_bb, b_j):
            return _verdict(None, "never settled")
        return _verdict(af_bb < b_bb and af_j < b_j,
                        f"bang-bang {af_bb:.3f} vs {b_bb:.3f} s, eq. (6) {af_j:.3f} vs {b_j:.3f} s")

    rows.append((claim_text, threshold, [vibration(n) for n in names],
                 "the load's settling into 2 mm from the move's start: tuned AF after the "
                 "servo learning on the bang-bang move and after the jerk learning on its "
                 "own eq. (6) move, against each baseline on the same moves"))
    claim_text = ("Cycle time more than 10 % shorter than the industrial jerk-limited "
                  "cascade (Fig. 8)")
    threshold = f"> {t['cycle_time_gain_pct']:g} % [P], load within 2 mm [P: the paper's band]"
    cells = per_baseline("cycle_time_gain_pct", lambda g: _verdict(
        None if g is None else g > t["cycle_time_gain_pct"], _pct(g)))
    ends = ", ".join(f"{n} {b[n]['settle_after_move_end']['load_2mm'] * 1e3:+.0f} ms"
                     if b[n]['settle_after_move_end']['load_2mm'] is not None else f"{n} never"
                     for n in names)
    rows.append((claim_text, threshold, cells,
                 "cascades with eq. (6) of the true masses, AF with its learned jerk; loads "
                 f"within 2 mm, from the move's end: {ends}, tuned AF "
                 f"{s['runs']['af_tuned']['settling']['load_2mm']['after_move_end'] * 1e3:+.0f} "
                 "ms. A negative time is inside the band before the move ends: the 2 mm band "
                 "cannot tell servos with feed-forward apart"))
    study = s.get("prior_sensitivity") or []
    for learner in dict.fromkeys(p.get("learner", "paper filter") for p in study):
        prior = [p for p in study if p.get("learner", "paper filter") == learner]
        claim_text = ("(added) the convergence claim with the load's prior spread varied "
                      "(the scenario's is hand-chosen)" if learner == "paper filter" else
                      "(added) the same, learned by the "
                      + learner.replace("pooled, with", "pooled learner with")
                      + " (the same priors)")
        threshold = (f"every mass within {CONVERGENCE_BAND:.0%} [C] by iteration "
                     f"{t['convergence_iterations']} [P], at every spread [C]")
        holds = all(p["converged_iteration_5pct"] is not None
                    and p["converged_iteration_5pct"] <= t["convergence_iterations"]
                    for p in prior)
        unstable = [p for p in prior if p["unstable_trials"]]
        same(holds, ", ".join(
            f"{p['load_prior_std_kg']:g} kg: "
            + (f"iteration {p['converged_iteration_5pct']}"
               if p["converged_iteration_5pct"] is not None else "never")
            for p in prior),
            "the same combined learning with the load's sqrt(P0) set to each spread; the "
            "largest trial spectral radius per spread: " + ", ".join(
                f"{p['load_prior_std_kg']:g} kg {p['max_trial_spectral_radius']:.5f}"
                for p in prior)
            + ("; unstable trials (radius >= 1) at " + ", ".join(
                f"{p['load_prior_std_kg']:g} kg ({p['unstable_trials']})" for p in unstable)
               if unstable else "; no trial unstable"))
    u = s.get("underestimated_masses_stability")
    if u is not None:
        claim_text = "Under-estimated masses keep AF stable (Section V)"
        threshold = (f"spectral radius < 1 for every estimate m_hat = ratio x m [P], ratios "
                     f"{u['ratio_range'][0]:g}-{u['ratio_range'][1]:g} [C]")
        same(u["stable"], f"largest {u['largest_spectral_radius']:.5f}",
             f"AF placed with each estimate of a {u['grid'][0]} x {u['grid'][1]} grid "
             f"({u['points']} points) on the true plant and the drive; the largest radius at "
             f"ratios ({', '.join(f'{r:.3f}' for r in u['at_ratios'])}); no baseline enters "
             "this claim")
    claim_text = ("The jerk-limited cascade's cycle is shorter than the bang-bang one's "
                  "despite the slower move (Fig. 7)")
    threshold = "load within 2 mm [P] sooner with eq. (6)'s jerk than bang-bang [P: Fig. 7's words]"

    def fig7(n: str) -> str:
        bang, jerk = b[n].get("bang_bang_cycle_time_2mm"), b[n].get("cycle_time_2mm")
        if bang is None or jerk is None:
            return _verdict(None, "never settled")
        return _verdict(jerk < bang, f"{bang:.3f} -> {jerk:.3f} s")

    rows.append((claim_text, threshold, [fig7(n) for n in names],
                 "the paper's own statement about its cascade, measured per baseline: a "
                 "baseline for which it fails does not behave as the paper's cascade, and "
                 "the timing claims against it are weighed accordingly"))
    claim_text = "(added) the same cycle time in a 0.2 mm load band"
    threshold = f"> {t['cycle_time_gain_pct']:g} % [P], load within 0.2 mm [C]"
    cells = per_baseline("cycle_time_0p2mm_gain_pct", lambda g: _verdict(
        None if g is None else g > t["cycle_time_gain_pct"], _pct(g)))
    rows.append((claim_text, threshold, cells,
                 "not a claim of the paper: the band that separates servos; same runs"))

    drive = s["drive"]
    drive_text = ("the ideal drive of eq. (1) (no delay, no current loop, no force limit)"
                  if drive["ideal"] else
                  f"a drive with {'one sample of computation delay, ' if drive['computation_delay'] else ''}"
                  + (f"a {drive['current_loop_bandwidth_hz']:.0f} Hz current loop, "
                     if drive["current_loop_bandwidth_hz"] else "")
                  + (f"a {drive['force_limit']:.0f} N force limit"
                     if drive["force_limit"] is not None else "no force limit"))
    lines = ["## The paper's claims, measured against each baseline", "",
             f"Every controller runs on {drive_text}. The baselines share one feedback, "
             f"tuned by the stated rule ({s['margin_rule']['description']}), and differ in "
             "feed-forward only: " + "; ".join(
                 f"`{n}`: {b[n]['description']}" for n in names) + ". A claim holds when the "
             "run reaches the paper's number.", "",
             "The threshold column marks what is the paper's ([P]: its number or words) and "
             "what is cmmsd's choice ([C]: a band or a measure the paper does not state).", "",
             "| claim (paper) | threshold ([P] paper, [C] cmmsd) | "
             + " | ".join(f"against {n}" for n in names)
             + " | what the runs show |",
             "|---|---|" + "---|" * len(names) + "---|"]
    lines += [f"| {c} | {th} | " + " | ".join(cells) + f" | {why} |"
              for c, th, cells, why in rows]
    lines += ["", "## The controllers' loops, measured on the drive", "",
              "Sampled loops with the drive's delay and current loop, the motor's viscous "
              "friction, the velocity filter (cmmsd.control.loops). Cascade: crossover of "
              "the velocity loop; AF: its PD loop (broken at the PD's output with the "
              "acceleration feedback closed). One rule for every controller: the margins "
              "are the least over every loop it has, the loop at the force command "
              "included (the loop named is where the least phase margin is); the delay "
              "margin is the extra delay that uses that phase margin up. Modulus margin "
              "and spectral radius: the loop at the force command, the whole closed loop.",
              "",
              "| controller | crossover [Hz] | phase margin [deg] (loop) | gain margin [dB] | "
              "delay margin [ms] | modulus margin [-] | spectral radius [-] |",
              "|---|---|---|---|---|---|---|"]
    table = [(n, b[n]) for n in names]
    if s.get("af"):
        table.append((f"AF, iteration {it} masses", s["af"]))
    if s.get("af_fixed_gains"):
        table.append(("AF, initial masses, fixed gains", s["af_fixed_gains"]))
    for n, row in table:
        delay = row.get("delay_margin_s")
        lines.append(f"| {n} | {_num(row['crossover_hz'], 1)} | {_num(row['phase_margin_deg'], 1)} "
                     f"({row.get('phase_margin_loop', '-')}) "
                     f"| {_num(row['gain_margin_db'], 1)} | "
                     f"{'-' if delay is None else f'{1e3 * delay:.1f}'} | "
                     f"{row['modulus_margin']:.3f} | {row['spectral_radius']:.5f} |")
    lines += ["", "Tuned gains: " + "; ".join(f"{n}: {gains_text(row['gains'])}"
                                              for n, row in table if row.get("gains")) + "."]
    rule = s["margin_rule"]
    short = [n for n, row in table
             if row["phase_margin_deg"] is None or row["gain_margin_db"] is None
             or row["phase_margin_deg"] < rule["phase_margin_deg"] - 1e-6
             or row["gain_margin_db"] < rule["gain_margin_db"] - 1e-6]
    lines += ["", f"Held to the baselines' rule ({rule['phase_margin_deg']:g} deg and "
              f"{rule['gain_margin_db']:g} dB at every loop): "
              + ("every controller meets it." if not short else
                 "it is not met by " + ", ".join(short) + " (their gains are placed by "
                 "the AF bandwidth, not by this rule; the comparisons above are at those "
                 "gains).")]
    radii = s["trial_spectral_radius_by_run"]
    worst = s["max_trial_spectral_radius"]
    lines += ["", "## Stability through the learning", "",
              "The spectral radius of every learning trial's sampled loop (AF with the "
              "masses that trial ran, on the true plant and the drive): " + "; ".join(
                  f"{k}: {', '.join(f'{r:.5f}' for r in v)}" for k, v in radii.items())
              + f". Largest: {worst:.5f}. "
              + ("No trial ran unstable." if not s["unstable_trials"] else
                 "UNSTABLE trials: " + ", ".join(
                     f"{u['learning']} iteration {u['iteration']} ({u['spectral_radius']:.5f})"
                     for u in s["unstable_trials"]))
              + f" Prior spread of the masses: {s['settings']['estimator']['prior_std']} kg "
              "(the load's 3x its first guess, so that the first update approaches it from "
              "below); stability guard "
              + ("on" if s["settings"]["stability_guard"] else "off") + "."]
    lines += ["", "## Settling, by band, from the move's start and after its end", "",
              "Eq. (6) moves of the true masses for the baselines, the learned move for AF.", "",
              "| run | move [s] | load 2 mm [s] | load 0.2 mm [s] | motor 0.2 mm [s] | "
              "after the move's end: load 2 mm / load 0.2 mm / motor 0.2 mm [ms] |",
              "|---|---|---|---|---|---|"]
    for label in [f"{n}_jerk" for n in names] + ["af_tuned"]:
        r = s["runs"][label]
        st = r["settling"]
        after = " / ".join("never" if st[k]["after_move_end"] is None
                           else f"{st[k]['after_move_end'] * 1e3:+.0f}"
                           for k in ("load_2mm", "load_0p2mm", "motor_0p2mm"))
        lines.append(f"| {label} | {r['move_duration']:.4f} | {_s(st['load_2mm']['from_start'])} "
                     f"| {_s(st['load_0p2mm']['from_start'])} | "
                     f"{_s(st['motor_0p2mm']['from_start'])} | {after} |")
    return lines


def _feedforward_spread(baselines: dict, key: str) -> str:
    """The baselines share their feedback: the spread of AF's gain over them is what
    their feed-forward is worth, measured."""
    gains = {n: row[key] for n, row in baselines.items() if row[key] is not None}
    if len(gains) < 2:
        return ""
    most, least = max(gains, key=gains.get), min(gains, key=gains.get)
    return (f"; the baselines share one feedback, so the spread of the gain from {most} "
            f"({gains[most]:+.1f} %) to {least} ({gains[least]:+.1f} %) is what their "
            "feed-forward is worth")


def _num(x: float | None, digits: int) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _binding_text(m: dict) -> str:
    """Whether the second mode binds the baselines' tuning: the rule's K_v on this plant
    against the same rule with the mode made rigid."""
    rigid = m.get("rigid_second_mode")
    if not rigid:
        return ""
    k_v = next(iter(m["controllers"].values()))["gains"]["velocity_gain_n_s_per_m"]
    k_rigid = rigid["gains"]["velocity_gain_n_s_per_m"]
    change = 100.0 * (k_v - k_rigid) / k_rigid
    verdict = ("binds the tuning" if abs(change) >= 10.0 else
               "does not bind the tuning (within 10 %)")
    return (f" The second mode {verdict}: the rule gives the baselines K_v = {k_v:,.0f} N s/m "
            f"on this plant against {k_rigid:,.0f} N s/m with it made rigid (masses "
            f"{', '.join(f'{x:g}' for x in rigid['masses'])} kg), {change:+.1f} %; their "
            f"velocity crossover there is {rigid['crossover_hz']:.1f} Hz. AF's margins at the "
            "force command are in the table: the rule is stated for the baselines, and "
            "what AF gets that it would refuse is shown, not tuned away.")


def _jerk_sweep_section(s: dict) -> list[str]:
    """The jerk swept around eq. (6)'s (issue 25, item 3): the load's entry into both
    bands from the move's start, for tuned AF and pi-vff-aff, and which jerk is best."""
    sweep = s.get("jerk_sweep") or []
    if not sweep:
        return []

    def shown(x):
        return "never" if x is None or not math.isfinite(x) else f"{x:.3f}"

    lines = ["", "## The jerk swept", "",
             "The move's jerk varied around eq. (6)'s of the true masses (bang-bang last), "
             "the same distance, speed and acceleration; the load's entry into each band "
             "from the move's start [s], tuned AF (its learned masses) and pi-vff-aff.", "",
             "| jerk [m/s^3] (x eq. (6)) | AF, 2 mm | AF, 0.2 mm | pi-vff-aff, 2 mm | "
             "pi-vff-aff, 0.2 mm |", "|---|---|---|---|---|"]
    for row in sweep:
        jerk = "bang-bang" if row["jerk_m_s3"] is None else (
            f"{row['jerk_m_s3']:.1f} (x{row['factor_of_eq6']:g})")
        lines.append(f"| {jerk} | {shown(row['af']['load_2mm_s'])} | "
                     f"{shown(row['af']['load_0p2mm_s'])} | "
                     f"{shown(row['pi-vff-aff']['load_2mm_s'])} | "
                     f"{shown(row['pi-vff-aff']['load_0p2mm_s'])} |")
    verdicts = []
    for name in ("af", "pi-vff-aff"):
        for band, key in (("2 mm", "load_2mm_s"), ("0.2 mm", "load_0p2mm_s")):
            times = [(r[name][key] if r[name][key] is not None else math.inf, r)
                     for r in sweep]
            best_time, best = min(times, key=lambda x: x[0])
            eq6 = next((t for t, r in times if r["factor_of_eq6"] == 1.0), math.inf)
            label = ("bang-bang" if best["factor_of_eq6"] is None
                     else f"x{best['factor_of_eq6']:g}")
            verdicts.append(f"{name}, {band}: best {label} ({shown(best_time)} s); eq. (6)'s "
                            f"{shown(eq6)} s" + ("" if best["factor_of_eq6"] == 1.0 else
                                                 f", {1e3 * (eq6 - best_time):+.0f} ms"))
    lines += ["", "Best jerk per band: " + "; ".join(verdicts) + "."]
    return lines


def gains_text(g: dict) -> str:
    """A controller's gains (``cmmsd.experiments.paper`` / ``cmmsd.control.loop_study``
    form) as an engineer reads them, SI with ms for times."""
    if "masses_kg" in g:
        return (f"masses {', '.join(f'{m:.4g}' for m in g['masses_kg'])} kg, k_1 "
                f"{g['derivative_gain_n_s_per_m']:.6g} N s/m, k_2 "
                f"{g['proportional_gain_n_per_m']:.6g} N/m")
    return (f"k_p {g['position_gain_per_s']:.6g} 1/s, K_v {g['velocity_gain_n_s_per_m']:.6g}"
            f" N s/m, T_i {1e3 * g['integral_time_s']:.4g} ms, velocity filter "
            f"{1e3 * g['velocity_filter_s']:.4g} ms, velocity feed-forward "
            f"{'on' if g['velocity_feedforward'] else 'off'}, m_ff "
            f"{g['acceleration_feedforward_kg']:.4g} kg")


def _second_mode_section(m: dict, tuned_iteration: int) -> list[str]:
    lines = ["", "## A second mode: the three-mass axis", "",
             f"Masses {m['masses']} kg, stiffnesses {m['stiffnesses']} N/m, dampings "
             f"{m['dampings']} N s/m: modes at {', '.join(f'{f:.1f}' for f in m['modes_hz'])} Hz. "
             "The same margin rule tunes the baselines on this plant (its rigid-body mass); "
             "AF learns its three masses from half the truth by the same learning; "
             f"iteration {tuned_iteration} is reported: it ran with "
             + ", ".join(f"{x:.1f}" for x in (m.get("iteration_masses")
                                               or m["learned_masses"])[tuned_iteration])
             + " kg (the AF row and its runs use these) and learned "
             f"{', '.join(f'{x:.1f}' for x in m['learned_masses'][tuned_iteration])} kg from "
             "it; largest trial spectral radius "
             f"{max(m['trial_spectral_radius']):.5f}. The crossover is the highest |L| = 1 "
             "crossing, which on this plant can be a resonance peak's; the frequency of "
             "the least phase margin beside it is where the loop's bandwidth ends."
             + _binding_text(m), "",
             "| controller | crossover [Hz] (highest) | least PM at [Hz] | PM [deg] | GM [dB] "
             "| modulus margin | rise, bang-bang [s] | load 2 mm, eq. (6) move [s] | load "
             "0.2 mm, eq. (6) move [s] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for n, c in m["controllers"].items():
        bb, jm = m["bang_bang"][n], m["jerk"][n]
        lines.append(f"| {n} | {_num(c['crossover_hz'], 1)} | "
                     f"{_num(c.get('phase_margin_hz'), 1)} | {_num(c['phase_margin_deg'], 1)} | "
                     f"{_num(c['gain_margin_db'], 1)} | {c['modulus_margin']:.3f} | "
                     f"{_s(bb['rise_time'])} | {_s(jm['settling']['load_2mm']['from_start'])} | "
                     f"{_s(jm['settling']['load_0p2mm']['from_start'])} |")
    af = m["jerk"]["af"]["settling"]["load_0p2mm"]["from_start"]
    best = min(((n, m["jerk"][n]["settling"]["load_0p2mm"]["from_start"])
                for n in m["controllers"] if n != "af"
                and m["jerk"][n]["settling"]["load_0p2mm"]["from_start"] is not None),
               key=lambda x: x[1], default=None)
    if best is not None and af is not None:
        lines += ["", f"In the 0.2 mm band, AF settles {100 * (best[1] - af) / best[1]:+.1f} % "
                      f"faster than the best baseline ({best[0]})."]
    return lines


def render_report(summary: dict) -> str:
    s = summary
    true = s["true_masses"]
    it = s["tuned_iteration"]
    rise = s["rise_time"]
    lines = [
        "# cmmsd reproduce: the paper's Section V, simulated",
        "",
        f"Seed {s['seed']}. Axis: true masses {true} kg, K = {s['stiffness']:.3g} N/m, "
        f"damping {s['settings']['damping']} N s/m; move {s['settings']['distance'] * 1e3:.0f} mm, "
        f"v_max {s['settings']['v_max']} m/s, a_max {s['settings']['a_max']} m/s^2; friction "
        f"Fc {s['settings']['friction']['coulomb']} N, Fv {s['settings']['friction']['viscous']} "
        f"N s/m, Fs {s['settings']['friction']['static']} N; encoder "
        f"{s['settings']['sensors']['encoder_resolution'] * 1e6:g} um, accelerometer noise "
        f"{s['settings']['sensors']['accelerometer_noise']} m/s^2, force noise "
        f"{s['settings']['sensors']['force_noise']} N; sampling {s['settings']['period'] * 1e3:g} ms.",
        "",
    ]
    lines += _claims_section(s)
    lines += _tuning_section(s)
    lines += _jerk_sweep_section(s)
    lines += [
        "",
        "## Runs",
        "",
        "| run | jerk [m/s^3] | move [s] | rise time (motor, 0.2 mm) | "
        "cycle time (load, 2 mm) | motor overshoot [mm] | load overshoot [mm] |",
        "|---|---|---|---|---|---|---|",
    ]
    labels = {f"{n}_{kind}": f"{n}, {text}" for n in s["baselines"]
              for kind, text in (("bang_bang", "bang-bang"),
                                 ("jerk", "eq. (6) jerk (true masses)"))}
    labels.update({
              "af_initial": "AF, initial masses, bang-bang",
              "af_fixed_initial": "AF, initial masses, fixed PD gains, bang-bang",
              "af_tuned_servo": f"AF, iteration {it} of servo learning, bang-bang",
              "af_initial_jerk": "AF, initial masses and jerk",
              "af_tuned": f"AF, iteration {it} of servo and jerk learning"})
    for key, label in labels.items():
        r = s["runs"][key]
        jerk = "bang-bang" if r["jerk"] is None else f"{r['jerk']:.2f}"
        lines.append(f"| {label} | {jerk} | {r['move_duration']:.4f} | {_s(r['rise_time'])} | "
                     f"{_s(r['cycle_time'])} | {r['motor_overshoot_mm']:.3f} | "
                     f"{r['load_overshoot_mm']:.3f} |")
    lines += [
        "",
        "## How the rise-time claim depends on the cascade's tuning",
        "",
        "The symmetric optimum (k_p = 14 1/s, velocity feed-forward, no filter) with a "
        "larger small time constant T_sigma, on the same drive; bang-bang move; AF gain "
        f"against the tuned AF of the servo learning ({_s(rise['af_tuned'])}). The design "
        "crossover is the rule's 1 / (2 T_sigma) on a rigid mass; the measured one is the "
        "sampled velocity loop's on the flexible plant with the drive. Tunings whose loop is "
        "unstable on the drive are left out.",
        "",
        "| T_sigma [ms] | design crossover [Hz] | measured crossover [Hz] | PM [deg] | GM [dB] "
        "| cascade rise time | cascade motor overshoot [mm] | AF rise-time gain |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in s["baseline_sensitivity"]:
        lines.append(f"| {row['small_time_constant'] * 1e3:.1f} | {row['velocity_crossover_hz']:.1f} | "
                     f"{_num(row['measured_velocity_crossover_hz'], 1)} | "
                     f"{_num(row['phase_margin_deg'], 1)} | {_num(row['gain_margin_db'], 1)} | "
                     f"{_s(row['rise_time'])} | {row['motor_overshoot_mm']:.3f} | "
                     f"{_pct(row['af_rise_time_gain_pct'])} |")
    if s.get("second_mode"):
        lines += _second_mode_section(s["second_mode"], it)
    if s.get("planners"):
        lines += _planner_section(s["planners"])
    if s.get("estimator_study"):
        lines += ["", "## Estimators measured against each other", "",
                  "The Section V axis with its noise and friction; the largest error over the "
                  "masses after each update. The pooled estimator puts every sample of a trial "
                  "into one update (information-form Kalman filter over trials); its friction "
                  "terms are viscous, Coulomb and offset on the motor.", "",
                  "| estimator | learning | updates to 2 % on every mass | final error | "
                  "final masses [kg] |", "|---|---|---|---|---|"]
        for row in s["estimator_study"]:
            reached = "not within the run" if row["updates_to_tolerance"] is None \
                else str(row["updates_to_tolerance"])
            lines.append(f"| {row['estimator']} | {row['learning']} | {reached} | "
                         f"{100 * row['final_error']:.1f} % | "
                         f"{', '.join(f'{m:.1f}' for m in row['final_masses'])} |")
        lines += ["", "The paper's regression has no friction term: dry and viscous friction "
                  "bias it, most once the tuned moves excite the load only a little relative "
                  "to the motor. Pooling a whole trial with friction terms (and leaving out the "
                  "samples where the motor rests, whose static friction is unknown) removes "
                  "the bias."]
    if s.get("direct_learning"):
        d = s["direct_learning"]
        lines += ["", "## Indirect against direct learning", "",
                  "Indirect: acceleration feedback with the learned masses. Direct: the "
                  "industrial cascade with an inverse-model ILC of a feed-forward force (its "
                  "model: the rigid-body mass the cascade was tuned on; Q filter 15 Hz, gain "
                  "0.7). Both run the eq. (6) move of the true masses.", "",
                  "| run | RMS motor tracking error [um] | load within 2 mm [s] | "
                  "residual vibration [mm] |", "|---|---|---|---|"]
        for k, row in enumerate(d["direct_iterations"]):
            lines.append(f"| cascade + ILC, iteration {k} | {row['rms_tracking_error_um']:.1f} | "
                         f"{_s(row['cycle_time'])} | {row['residual_vibration_mm']:.3f} |")
        row = d["indirect"]
        lines.append(f"| AF, learned masses | {row['rms_tracking_error_um']:.1f} | "
                     f"{_s(row['cycle_time'])} | {row['residual_vibration_mm']:.3f} |")
        lines += ["", f"On a {d['other_distance'] * 1e3:.0f} mm move neither learned:", "",
                  "| run | RMS motor tracking error [um] | load within 2 mm [s] | "
                  "residual vibration [mm] |", "|---|---|---|---|"]
        for key, label in (("cascade_on_other_move", "cascade, no feed-forward"),
                           ("direct_on_other_move", "cascade + the ILC's learned feed-forward"),
                           ("indirect_on_other_move", "AF, learned masses")):
            row = d[key]
            lines.append(f"| {label} | {row['rms_tracking_error_um']:.1f} | {_s(row['cycle_time'])} "
                         f"| {row['residual_vibration_mm']:.3f} |")
    if s.get("shaper_iterations"):
        lines += ["", "## Learning a shaper instead of the jerk (steps 1-4)", "",
                  "Step 3 designs a ZV shaper for the mode that rings under acceleration "
                  "feedback with the learned masses; the bang-bang move is shaped with it.", "",
                  "| iteration | masses used [kg] | ZV length [s] | load within 2 mm [s] | "
                  "learned after the trial [kg] |", "|---|---|---|---|---|"]
        for k, r in enumerate(s["shaper_iterations"]):
            lines.append(f"| {k} | {', '.join(f'{m:.2f}' for m in r['masses'])} | "
                         f"{r['shaper_duration']:.4f} | {_s(r['cycle_time'])} | "
                         f"{', '.join(f'{m:.2f}' for m in r['learned_masses'])} |")
    lines += [
        "",
        "## Learning iterations (servo and jerk)",
        "",
        "| iteration | masses used [kg] | jerk [m/s^3] | learned after the trial [kg] |",
        "|---|---|---|---|",
    ]
    for k, record in enumerate(s["iterations"]):
        jerk = "bang-bang" if record["jerk"] is None else f"{record['jerk']:.2f}"
        lines.append(f"| {k} | {', '.join(f'{m:.2f}' for m in record['masses'])} | {jerk} | "
                     f"{', '.join(f'{m:.2f}' for m in record['learned_masses'])} |")
    lines += ["", "## Figures", ""]
    lines += [f"- {caption}: ![{name}]({name})" for name, caption in FIGURES]
    lines += ["", "All numbers above are also in `results.json` (schema in docs/results.md).", ""]
    return "\n".join(lines)


def render_simulation_report(summary: dict) -> str:
    """report.md of ``cmmsd simulate``: per move, when each axis's load settles."""
    names = list(summary["axes"])
    lines = [f"# cmmsd simulate --scenario {summary['scenario']}", "",
             f"Seed {summary['seed']}; sampling {summary['settings']['period'] * 1e3:g} ms; "
             f"the cycle's last move ends at {summary['cycle_planned']:.3f} s.", "",
             "## Axes", "",
             "| axis | masses at the start [kg] | jerk, eq. (6) [m/s^3] | RMS tracking error "
             "[um] | peak force [N] |", "|---|---|---|---|---|"]
    for name in names:
        a = summary["axes"][name]
        jerk = "bang-bang" if a["jerk"] is None else f"{a['jerk']:.2f}"
        lines.append(f"| {name} | {', '.join(f'{m:.2f}' for m in a['masses_at_start'])} | "
                     f"{jerk} | {a['rms_tracking_error'] * 1e6:.1f} | {a['max_force']:.0f} |")
    tolerance = summary["settings"]["cycle_tolerance"] * 1e3
    lines += ["", "## Moves", "",
              f"Settling: the load stays within {tolerance:g} mm of the move's target, counted "
              "from the move's start.", "",
              "| move | start [s] | planned [s] | " + " | ".join(f"{n} settles [s]" for n in names)
              + " | all settled [s] |",
              "|---|---|---|" + "---|" * len(names) + "---|"]
    for i, move in enumerate(summary["moves"]):
        cells = ["-" if move["settle_time"][n] is None else f"{move['settle_time'][n]:.3f}"
                 for n in names]
        after = "not within the move" if move["settled_after"] is None \
            else f"{move['settled_after']:.3f}"
        lines.append(f"| {i + 1} | {move['start']:.3f} | {move['planned_duration']:.3f} | "
                     + " | ".join(cells) + f" | {after} |")
    lines += ["", "![errors of every axis](axes.png)"]
    if len(names) >= 2:
        lines += ["", "![path](path.png)"]
    lines += ["", "All numbers are also in `results.json`.", ""]
    return "\n".join(lines)


def render_workspace_report(summary: dict) -> str:
    """report.md of ``cmmsd simulate --scenario workspace``: the learned map of the X
    axis's masses, and moves it never learned against their own learned optimum."""
    s = summary
    lines = ["# cmmsd simulate --scenario workspace", "",
             f"Seed {s['seed']}. The robot's X axis learns a map of its modal masses over "
             "(x, z) from the training moves below, every sample tagged with where it was "
             "taken (the X load mass grows as the Z column extends). The map then schedules "
             "the acceleration-feedback masses and the eq. (6) jerk of test moves it never "
             "learned; each is compared with the same move's own learned optimum (the pooled "
             "learner run on that move alone) and with the truth. The stiffness is known "
             "(the paper's premise); only the masses are learned.", "",
             "## Training (the jerk re-planned from the map after every trial)", "",
             "| trial | move x [m] | z [m] | jerk [m/s^3] | learned at the move's centre [kg] "
             "| true [kg] | load settles [s] |", "|---|---|---|---|---|---|---|"]
    for i, t in enumerate(s["training"]):
        x0, x1, z0, z1 = t["move"]
        settle = "-" if t["settle_time"] is None else f"{t['settle_time']:.3f}"
        lines.append(f"| {i + 1} | {x0:g} -> {x1:g} | {z0:g} -> {z1:g} | {t['jerk']:.2f} | "
                     + ", ".join(f"{m:.2f}" for m in t["learned_at_centre"]) + " | "
                     + ", ".join(f"{m:.2f}" for m in t["true_at_centre"]) + f" | {settle} |")
    lines += ["", "## Moves never learned", "",
              "| move x [m] | z [m] | map masses +- std [kg] | map jerk (+-2 std) [m/s^3] "
              "| own learned jerk | true jerk | jerk vs own | settles, map / own [s] "
              "| trusted |", "|---|---|---|---|---|---|---|---|---|"]
    worst = 0.0
    for t in s["tests"]:
        x0, x1, z0, z1 = t["move"]
        m = t["map"]
        masses = ", ".join(f"{a:.2f} +- {b:.2f}" for a, b in zip(m["masses"], m["std"]))
        settle = " / ".join("-" if v is None else f"{v:.4f}"
                            for v in (m["settle_time"], t["own"]["settle_time"]))
        worst = max(worst, abs(t["jerk_error_vs_own"]))
        lines.append(f"| {x0:g} -> {x1:g} | {z0:g} -> {z1:g} | {masses} | {m['jerk']:.2f} "
                     f"({m['jerk_interval'][0]:.2f} .. {m['jerk_interval'][1]:.2f}) | "
                     f"{t['own']['jerk']:.2f} | {t['true']['jerk']:.2f} | "
                     f"{t['jerk_error_vs_own'] * 100:+.2f} % | {settle} | "
                     f"{'yes' if m['trusted'] else 'no'} |")
    lines += ["", f"Largest jerk error of a scheduled move against its own learned optimum: "
                  f"{worst * 100:.2f} %.", "",
              "Friction learned with the map: " + ", ".join(
                  f"{k} {v:.3g}" for k, v in s["friction"].items()) + ".", ""]
    if s["events"]:
        lines += ["What the learner reported:", ""] + [f"- {e}" for e in s["events"]] + [""]
    lines += ["![the learned map](workspace_map.png)", "",
              "All numbers are also in `results.json`.", ""]
    return "\n".join(lines)


def _cell(stats: dict, scale: float = 1.0) -> str:
    if not stats["n"]:
        return "-"
    return f"{stats['mean'] * scale:.4g} ± {stats['std'] * scale:.2g} (n={stats['n']})"


def render_sweep_report(summary: dict, name: str, digest: str) -> str:
    """report.md of ``cmmsd sweep``: the points, what failed, and per axis value the
    mean ± standard deviation of every metric over the points that ran."""
    s = summary
    lines = [f"# cmmsd sweep {name}", "",
             f"Sweep digest {digest}: {s['points']} points, {s['ok']} ran, {s['errors']} "
             f"raised, {s['timeouts']} timed out. Each cell is the mean ± standard deviation "
             "over the points that ran, marginal over the other axes; `results.parquet` "
             "holds every point.", ""]
    metrics = s["metrics"]
    if s.get("grouped"):
        group = s["group"]
        criterion = " and ".join(f"|{m}| <= {b:g}" for m, b in s["holds"].items()) or \
            "the point ran"
        lines += [f"## Where each {group} holds", "",
                  f"A point holds when it ran and {criterion}. Each cell: the share of "
                  f"points that hold, then the mean ± std of {metrics[0]} over those that "
                  "ran; marginal over the other axes.", ""]
        for axis, cells in s["grouped"].items():
            names = []
            for c in cells:
                if c["group"] not in names:
                    names.append(c["group"])
            lines += [f"| {axis} | " + " | ".join(f"{group} = {n}" for n in names) + " |",
                      "|---|" + "---|" * len(names)]
            values = []
            for c in cells:
                if c["value"] not in values:
                    values.append(c["value"])
            for value in values:
                row = []
                for n in names:
                    c = next(c for c in cells if c["value"] == value and c["group"] == n)
                    share = "-" if c["holds"] is None else f"{c['holds'] * 100:.0f} %"
                    row.append(f"{share}; {_cell(c[metrics[0]])}")
                lines.append(f"| {value} | " + " | ".join(row) + " |")
            lines.append("")
    for axis, rows in s["axes"].items():
        lines += [f"## {axis}", "", f"| {axis} | " + " | ".join(metrics) + " |",
                  "|---|" + "---|" * len(metrics)]
        for row in rows:
            lines.append(f"| {row['value']} | " + " | ".join(_cell(row[m]) for m in metrics)
                         + " |")
        lines.append("")
    if s["pairs"]:
        first, second = s["pairs"]["axes"]
        metric = metrics[0]
        lines += [f"## {metric} by {first} and {second}", "",
                  f"| {first} | {second} | {metric} |", "|---|---|---|"]
        for cell in s["pairs"]["cells"]:
            lines.append(f"| {cell[first]} | {cell[second]} | {_cell(cell[metric])} |")
        lines.append("")
    if s["failures"]:
        lines += ["## Points that failed", "", "| point | status | error |", "|---|---|---|"]
        for f in s["failures"]:
            lines.append(f"| {f['point']} | {f['status']} | {f['error'][:200]} |")
        lines.append("")
    lines += ["![metrics against the axes](sweep.png)", ""]
    return "\n".join(lines)
