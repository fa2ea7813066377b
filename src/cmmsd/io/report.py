"""report.md: what a person reads first after ``cmmsd reproduce``.

Every number comes from the same summary dict that is written to results.json.
"""

from __future__ import annotations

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
)


def _s(x: float | None, digits: int = 4) -> str:
    return "not settled" if x is None else f"{x:.{digits}f} s"


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{x:+.1f} %"


def render_report(summary: dict) -> str:
    s = summary
    rise, cycle, ov = s["rise_time"], s["cycle_time"], s["overshoot_mm"]
    true = s["true_masses"]
    tuned = s["tuned_masses"]
    it = s["tuned_iteration"]
    moves = s["move_duration"]
    c5, c2 = s["converged_iteration_5pct"], s["converged_iteration_2pct"]
    load_err = abs(tuned[-1] - true[-1]) / true[-1] * 100.0
    jerk_err = abs(s["tuned_jerk"] - 34.0) / 34.0 * 100.0

    rows = []

    def claim(text: str, measured: str, definition: str, holds: bool, why: str) -> None:
        rows.append((text, measured, definition, "yes" if holds else "no", "" if holds else why))

    claim("Masses converge in about 3 iterations (Fig. 5)",
          f"within 5 % of the truth at iteration {c5}, within 2 % at "
          f"{'none of the runs' if c2 is None else 'iteration ' + str(c2)}; at iteration {it}: "
          f"({', '.join(f'{m:.1f}' for m in tuned)}) kg vs true "
          f"({', '.join(f'{m:.0f}' for m in true)}) kg, load mass off by {load_err:.1f} %",
          "iteration k = trial run with the masses of k learning updates; "
          "stop-stage mean of the per-sample estimates",
          c5 is not None and c5 <= 3,
          "the regression u = sum m_i a_i has no friction term (as in the paper): Coulomb "
          "and viscous friction bias the stop-stage estimate")
    claim("Jerk 65 -> 34 m/s^3 (Fig. 8)",
          f"{s['initial_jerk']:.2f} -> {s['tuned_jerk']:.2f} m/s^3 at iteration {it} "
          f"({jerk_err:.1f} % from 34; eq. (6) with the true masses: {s['true_jerk']:.2f})",
          "eq. (6), J = A / T_m, with the two-mass frequency of the learned masses",
          jerk_err <= 5.0 and abs(s["initial_jerk"] - 65.0) <= 0.5,
          "the learned masses are biased by friction (see the first row)")
    claim("AF with the initial masses is faster than the conventional control but "
          "overshoots more (Fig. 6)",
          f"rise {_s(rise['af_initial'])} vs {_s(rise['conventional'])}; motor overshoot "
          f"{s['af_initial_bang_bang_overshoot_mm']:.3f} mm vs "
          f"{ov['cascade_bang_bang']:.3f} mm",
          "bang-bang move; rise time: the motor stays within 0.2 mm of its final reference "
          "from then on",
          rise["af_initial"] is not None and rise["conventional"] is not None
          and rise["af_initial"] < rise["conventional"]
          and s["af_initial_bang_bang_overshoot_mm"] > ov["cascade_bang_bang"],
          "with m1 underestimated by half, the PD gains (scaled by the estimated m1) are "
          "half as stiff and the load's reaction is not compensated, so the motor is "
          "slower to settle, not faster; the paper's conventional loop was softer than "
          "the symmetric-optimum cascade used here")
    gain_r = s["rise_time_gain_pct"]
    softer = [row["velocity_crossover_hz"] for row in s["baseline_sensitivity"]
              if row["af_rise_time_gain_pct"] is not None and row["af_rise_time_gain_pct"] >= 20.0]
    holds_below = max(softer) if softer else None
    cascade_late = (rise["conventional"] - moves["cascade_bang_bang"]
                    if rise["conventional"] is not None else None)
    claim("Tuned AF improves the rise time by 20 % (Fig. 6)",
          f"{_pct(gain_r)} ({_s(rise['conventional'])} -> {_s(rise['af_tuned'])})",
          "same bang-bang move for both; gain = (conventional - tuned) / conventional",
          gain_r is not None and gain_r >= 18.0,
          "the baseline here is an industrial cascade tuned by the symmetric optimum with "
          "velocity feed-forward: its motor is already within 0.2 mm "
          + (f"{abs(cascade_late) * 1e3:.1f} ms {'after' if cascade_late >= 0 else 'before'} "
             f"the end of the {moves['cascade_bang_bang']:.3f} s move"
             if cascade_late is not None else "never")
          + ", so no servo can gain 20 % on a rise time bounded below by the move itself; "
          + (f"against the same rule with a velocity-loop crossover of {holds_below:.1f} Hz or "
             "less the gain is 20 % or more (table below), which the paper's cascade "
             "(kv = 2 A rd/s) presumably was"
             if holds_below is not None else
             "no softer cascade of the sensitivity table below loses 20 % either"))
    claim("Tuned AF meets the industrial 0.2 mm overshoot limit",
          f"motor overshoot {ov['af_tuned']:.3f} mm (jerk-tuned), "
          f"{s['af_tuned_bang_bang_overshoot_mm']:.3f} mm (bang-bang)",
          "largest motor excursion beyond the target",
          ov["af_tuned"] <= 0.2 and s["af_tuned_bang_bang_overshoot_mm"] <= 0.2,
          "the friction-biased masses leave a residual coupling to the load")
    gain_c = s["cycle_time_gain_pct"]
    claim("Cycle time more than 10 % shorter than the industrial jerk-limited cascade (Fig. 8)",
          f"{_pct(gain_c)} ({_s(cycle['cascade_jerk'])} -> {_s(cycle['af_tuned'])})",
          "cycle time: the load stays within 2 mm of the target from then on; the cascade "
          "uses eq. (6) with the true masses, the AF its learned jerk",
          gain_c is not None and gain_c >= 10.0,
          f"both moves last about as long ({moves['cascade_jerk']:.3f} s and "
          f"{moves['af_tuned']:.3f} s) and both loads enter the 2 mm band before the move "
          "ends: the cycle time is set by the move, which both share, not by the servo")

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
        "## The paper's claims, measured",
        "",
        "| claim (paper) | measured here | definition | holds | why not |",
        "|---|---|---|---|---|",
    ]
    lines += [f"| {a} | {b} | {c} | {d} | {e} |" for a, b, c, d, e in rows]
    lines += [
        "",
        "## Runs",
        "",
        "| run | jerk [m/s^3] | move [s] | rise time (motor, 0.2 mm) | "
        "cycle time (load, 2 mm) | motor overshoot [mm] | load overshoot [mm] |",
        "|---|---|---|---|---|---|---|",
    ]
    labels = {"cascade_bang_bang": "cascade, bang-bang",
              "cascade_jerk": "cascade, eq. (6) jerk (true masses)",
              "af_initial": "AF, initial masses, bang-bang",
              "af_tuned_servo": f"AF, iteration {it} of servo learning, bang-bang",
              "af_initial_jerk": "AF, initial masses and jerk",
              "af_tuned": f"AF, iteration {it} of servo and jerk learning"}
    for key, label in labels.items():
        r = s["runs"][key]
        jerk = "bang-bang" if r["jerk"] is None else f"{r['jerk']:.2f}"
        lines.append(f"| {label} | {jerk} | {r['move_duration']:.4f} | {_s(r['rise_time'])} | "
                     f"{_s(r['cycle_time'])} | {r['motor_overshoot_mm']:.3f} | "
                     f"{r['load_overshoot_mm']:.3f} |")
    lines += [
        "",
        "## How the rise-time claim depends on the baseline",
        "",
        "The same cascade rule (symmetric optimum, k_p = 14 1/s, velocity feed-forward) with a "
        "larger small time constant T_sigma, as a velocity filter or a slower current loop "
        "gives; bang-bang move; AF gain against the tuned AF of the servo learning "
        f"({_s(rise['af_tuned'])}).",
        "",
        "| T_sigma [ms] | velocity crossover [Hz] | cascade rise time | cascade motor overshoot [mm] "
        "| AF rise-time gain |",
        "|---|---|---|---|---|",
    ]
    for row in s["baseline_sensitivity"]:
        lines.append(f"| {row['small_time_constant'] * 1e3:.1f} | {row['velocity_crossover_hz']:.1f} | "
                     f"{_s(row['rise_time'])} | {row['motor_overshoot_mm']:.3f} | "
                     f"{_pct(row['af_rise_time_gain_pct'])} |")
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
