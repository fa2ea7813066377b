"""Figures of the reproduction; the only module that imports matplotlib.

Each ``plot_*`` function draws on an axes it is given (or a new one) and returns it;
``save_reproduction_figures`` writes the paper's Figs. 4-8 as PNG files.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; no display is needed or assumed
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..analysis import CYCLE_TOLERANCE, RISE_TOLERANCE  # noqa: E402
from ..experiments import Reproduction, Run  # noqa: E402
from ..io.atomic import atomic_path  # noqa: E402
from ..learning import IterationRecord  # noqa: E402
from ..trajectory import Move  # noqa: E402


def _axes(ax):
    if ax is None:
        _, ax = plt.subplots(figsize=(7, 4))
    return ax


def _jerk_label(jerk: float) -> str:
    return "bang-bang" if math.isinf(jerk) else f"J = {jerk:.1f} m/s$^3$"


def plot_reference(moves: list[Move], ax=None):
    """Fig. 4: position (bold) and acceleration (dotted) of each move."""
    ax = _axes(ax)
    other = ax.twinx()
    for move, colour in zip(moves, ("C0", "C1", "C2", "C3")):
        t = np.linspace(0.0, move.duration, 2001)
        p, _, a, _ = move.at(t)
        ax.plot(t, p * 1e3, color=colour, lw=2, label=f"position, {_jerk_label(move.j_max)}")
        other.plot(t, a, color=colour, ls=":", label=f"acceleration, {_jerk_label(move.j_max)}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position [mm]")
    other.set_ylabel("acceleration [m/s$^2$]")
    # one legend for both axes, below the plot: inside, it covers the moves' ends
    handles = ax.get_legend_handles_labels()[0] + other.get_legend_handles_labels()[0]
    ax.legend(handles, [h.get_label() for h in handles], loc="upper center",
              bbox_to_anchor=(0.5, -0.16), ncol=2, fontsize=8, frameon=False)
    ax.set_title("Reference trajectory (Fig. 4)")
    return ax


def plot_masses(records: list[IterationRecord], true_masses: tuple[float, ...], ax=None,
                title: str = "Stop-stage modal masses per iteration (Fig. 5)"):
    """Fig. 5: the stop-stage estimate of every mass per iteration, with the truth."""
    ax = _axes(ax)
    iterations = [0] + [r.iteration + 1 for r in records]
    values = np.array([records[0].masses] + [r.learned_masses for r in records])
    for i, marker in zip(range(values.shape[1]), ("o", "s", "^", "v", "D")):
        line, = ax.plot(iterations, values[:, i], marker=marker, label=f"$m_{i + 1}$ estimate")
        ax.axhline(true_masses[i], color=line.get_color(), ls="--", lw=1,
                   label=f"$m_{i + 1}$ true")
    ax.set_xlabel("learning updates [-]")
    ax.set_ylabel("mass [kg]")
    ax.legend(fontsize=8)
    ax.set_title(title)
    return ax


def _plot_positions(runs: list[tuple[Run, str, str]], mass: int, tolerance: float, ax,
                    window: float = 0.35, frame_runs: int | None = None):
    """``frame_runs``: the first that many runs set the frame (default all); the others
    are drawn into it and may enter it from outside (a slower baseline's approach)."""
    for run, label, style in runs:
        t = run.trial.time
        y = (run.trial.positions[:, mass] - run.move.target) * 1e3
        if isinstance(style, str):
            ax.plot(t, y, style, label=label)
        else:  # a dash pattern
            ax.plot(t, y, ls=style, lw=1, label=label)
    runs = runs[:frame_runs] if frame_runs else runs  # those that set the frame
    end = max(run.move.duration for run, _, _ in runs)
    ax.axhspan(-tolerance * 1e3, tolerance * 1e3, color="0.85", zorder=0,
               label=f"$\\pm${tolerance * 1e3:g} mm")
    ax.set_xlim(end - window, end + 2 * window)
    # scaled to the stop, not the approach (issue 25, item 9): at least 6 bands each way,
    # and everything after each move's end (overshoot, ringing, settling) in view with a
    # 30 % margin; the approach, hundreds of millimetres below, enters from off the frame
    after_end = [np.abs(run.trial.positions[(run.trial.time >= run.move.duration)
                                            & (run.trial.time <= end + 2 * window), mass]
                        - run.move.target) for run, _, _ in runs]
    peak = max(float(np.max(v)) if v.size else 0.0 for v in after_end)
    limit = max(6 * tolerance, 1.3 * peak,
                1.3 * max(run_overshoot(run, mass) for run, _, _ in runs)) * 1e3
    ax.set_ylim(-limit, limit)
    ax.annotate("the approach enters from below the frame", (0.01, 0.02),
                xycoords="axes fraction", fontsize=7, color="0.4")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position - target [mm]")
    ax.legend(fontsize=8)
    return ax


def run_overshoot(run: Run, mass: int) -> float:
    return run.motor_overshoot if mass == 0 else run.load_overshoot


def plot_motor_position(conventional: Run, initial: Run, tuned: Run, tuned_iteration: int,
                        ax=None, others: dict | None = None):
    """Fig. 6: motor position at the stop: conventional, AF initial, AF tuned; with
    ``others`` (name -> bang-bang Run), every other baseline too (issue 25, item 6)."""
    ax = _axes(ax)
    runs = [(conventional, "conventional (pi-vff baseline)", ":"),
            (initial, "AF, initial parameters", "--"),
            (tuned, f"AF tuned after {tuned_iteration} iterations", "-")]
    # the other baselines are drawn into the frame the paper's three curves set (a slower
    # baseline's approach enters it from below, as the approach does)
    runs += [(run, f"{name} baseline", (0, (3, 1, 1, 1))) for name, run in (others or {}).items()]
    _plot_positions(runs, 0, RISE_TOLERANCE, ax, frame_runs=3)
    ax.set_title("Motor position (Fig. 6)")
    return ax


def plot_cascade_load(bang_bang: Run, jerk: Run, ax=None):
    """Fig. 7: load position under the cascade, without and with the eq. (6) jerk."""
    ax = _axes(ax)
    _plot_positions([(bang_bang, "pi-vff baseline, bang-bang", ":"),
                     (jerk, f"pi-vff baseline, {_jerk_label(jerk.move.j_max)}", "-")],
                    -1, CYCLE_TOLERANCE, ax)
    ax.set_title("Load position, cascaded loops (Fig. 7)")
    return ax


def plot_cascade_load_per_baseline(baselines: dict, axes) -> None:
    """Fig. 7 for every baseline, one panel each (the paper's statement, the jerk-limited
    cascade settling sooner than the bang-bang one, is a row per baseline): the load
    under the bang-bang move and under eq. (6)'s jerk, with the 2 mm band, and in the
    title each move's entry into the band from the move's start."""
    for ax, (name, (_, bang, jerk)) in zip(axes, baselines.items()):
        _plot_positions([(bang, f"{name}, bang-bang", ":"),
                         (jerk, f"{name}, {_jerk_label(jerk.move.j_max)}", "-")],
                        -1, CYCLE_TOLERANCE, ax)
        times = [r.settling["load_2mm"]["from_start"] for r in (bang, jerk)]
        shown = " -> ".join("never" if not math.isfinite(t) else f"{t:.3f} s" for t in times)
        sooner = math.isfinite(times[1]) and times[1] < times[0]
        ax.set_title(f"{name}: load within 2 mm at {shown}\n(Fig. 7's statement "
                     f"{'holds' if sooner else 'fails'})", fontsize=9)


def plot_jerk_and_servo(initial: Run, tuned: Run, ax=None):
    """Fig. 8: load position under AF, initial guess against learned jerk and servo."""
    ax = _axes(ax)
    _plot_positions([(initial, f"AF, initial guess ({_jerk_label(initial.move.j_max)})", ":"),
                     (tuned, f"AF, learned jerk and servo ({_jerk_label(tuned.move.j_max)})",
                      "-")], -1, CYCLE_TOLERANCE, ax)
    ax.set_title("Load position, acceleration feedback (Fig. 8)")
    return ax


def _save(fig, target: Path) -> Path:
    with atomic_path(target) as temporary:
        fig.savefig(temporary, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    return target


def save_reproduction_figures(result: Reproduction, folder: str | os.PathLike[str]) -> list[Path]:
    folder = Path(folder)
    s = result.scenario
    written = []
    fig, ax = plt.subplots(figsize=(7, 4))
    plot_reference([result.cascade_bang_bang.move, result.af_tuned.move], ax)
    written.append(_save(fig, folder / "fig4_reference.png"))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    plot_masses(list(result.servo_learning), s.chain.masses, axes[0],
                "Servo learning, bang-bang (Fig. 5)")
    plot_masses(list(result.combined_learning), s.chain.masses, axes[1],
                "Servo and jerk learning")
    written.append(_save(fig, folder / "fig5_masses.png"))
    fig, ax = plt.subplots(figsize=(7, 4))
    plot_motor_position(result.cascade_bang_bang, result.af_initial, result.af_tuned_servo,
                        s.tuned_iteration, ax,
                        others={n: bang for n, (_, bang, _) in result.baselines.items()
                                if n != "pi-vff"})
    written.append(_save(fig, folder / "fig6_motor_position.png"))
    if result.baselines:  # every baseline, one panel each (issue 25, item 6)
        fig, axes = plt.subplots(1, len(result.baselines), figsize=(5 * len(result.baselines),
                                                                  4), sharey=True,
                                 layout="constrained", squeeze=False)
        plot_cascade_load_per_baseline(result.baselines, axes[0])
        fig.suptitle("Load position, cascaded loops (Fig. 7), per baseline", fontsize=10)
    else:
        fig, ax = plt.subplots(figsize=(7, 4))
        plot_cascade_load(result.cascade_bang_bang, result.cascade_jerk, ax)
    written.append(_save(fig, folder / "fig7_cascade_load.png"))
    fig, ax = plt.subplots(figsize=(7, 4))
    plot_jerk_and_servo(result.af_initial_jerk, result.af_tuned, ax)
    written.append(_save(fig, folder / "fig8_jerk_and_servo.png"))
    if result.underestimate is not None and "spectral_radii" in result.underestimate:
        written.append(save_stability_region_figure(result.underestimate,
                                                    folder / "fig_stability_region.png"))
    if result.planners is not None:
        fig, ax = plt.subplots(figsize=(8, 4.5), layout="constrained")
        plot_planner_sensitivity(result.planners, result.scenario.a_max, ax)
        written.append(_save(fig, folder / "fig9_planners.png"))
    return written


def save_stability_region_figure(check: dict, target) -> Path:
    """Section V's "under-estimated masses keep AF stable", drawn: the spectral radius of
    AF placed with m_hat = ratio x m on the true plant and the drive, over the grid of
    ratios, with the contour where it reaches 1 (none where every point is stable) and
    the worst point marked."""
    a = np.asarray(check["m1_ratios"])
    b = np.asarray(check["m2_ratios"])
    radii = np.asarray(check["spectral_radii"])
    fig, ax = plt.subplots(figsize=(6.5, 5), layout="constrained")
    mesh = ax.pcolormesh(b, a, radii, shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label="spectral radius of the sampled loop [-]")
    if radii.min() < 1.0 < radii.max():
        ax.contour(b, a, radii, levels=[1.0], colors="r", linewidths=1.5)
    at = check["at_ratios"]
    ax.plot(at[1], at[0], "r+", ms=12, mew=2,
            label=f"largest {check['largest_spectral_radius']:.5f}")
    ax.set_xlabel(r"$\hat m_2 / m_2$ [-]")
    ax.set_ylabel(r"$\hat m_1 / m_1$ [-]")
    verdict = "stable everywhere" if check["stable"] else "UNSTABLE inside the red contour"
    ax.set_title(f"AF with under-estimated masses on the true plant and drive: {verdict}",
                 fontsize=9)
    ax.legend(fontsize=8, loc="lower right")
    return _save(fig, Path(target))


def plot_planner_sensitivity(comparison, a_max: float, ax=None):
    """Residual vibration of the load mode against the error of its frequency, for each
    planner (undamped, relative to one acceleration step)."""
    from ..experiments.planners import vibration_against_frequency

    ax = _axes(ax)
    ratios = np.linspace(0.6, 1.4, 321)
    curves: list[tuple[list[str], np.ndarray]] = []
    for row in comparison.rows:
        v = 100 * vibration_against_frequency(row.reference, ratios,
                                              comparison.closed_loop_mode, a_max)
        for names, other in curves:  # identical planners: one curve, both labels
            if np.allclose(v, other, rtol=1e-9, atol=1e-12):
                names.append(row.name)
                break
        else:
            curves.append(([row.name], v))
    for names, v in curves:
        ax.plot(ratios, v, label=" = ".join(names),
                lw=1.5 if any(n in ("ZVD", "EI") for n in names) else 1)
    top = max(float(np.max(v)) for _, v in curves)
    ax.set_yscale("log")
    ax.set_ylim(1e-2, 2.0 * top)  # every lobe shown
    ax.set_xlabel("true / designed frequency of the mode that rings [-]")
    ax.set_ylabel("residual vibration [% of an unshaped acceleration step's]")
    ax.legend(fontsize=7, ncol=2)
    ax.set_title("Planners against frequency error")
    return ax


def plot_axis_errors(run, ax=None):
    """Motor and load position minus the reference of one axis over the whole run [mm]."""
    ax = _axes(ax)
    trial = run.trial
    ax.plot(trial.time, (trial.positions[:, 0] - trial.reference_position) * 1e3, lw=1,
            label="motor - reference")
    ax.plot(trial.time, (trial.positions[:, -1] - trial.reference_position) * 1e3, lw=1,
            label="load - reference")
    ax.axhspan(-CYCLE_TOLERANCE * 1e3, CYCLE_TOLERANCE * 1e3, color="0.9", zorder=0,
               label=f"$\\pm${CYCLE_TOLERANCE * 1e3:g} mm")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"{run.axis} error [mm]")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(f"{run.axis} axis (J = {run.jerk:.1f} m/s$^3$)")
    return ax


def save_simulation_figures(run, folder: str | os.PathLike[str]) -> list[Path]:
    """``axes.png`` (errors of every axis) and, for several axes, ``path.png``."""
    folder = Path(folder)
    names = list(run.axes)
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 2.8 * len(names)), squeeze=False,
                             layout="constrained")
    for ax, name in zip(axes[:, 0], names):
        plot_axis_errors(run.axes[name], ax)
    written = [_save(fig, folder / "axes.png")]
    if len(names) >= 2:
        fig, (top, side) = plt.subplots(1, 2, figsize=(10, 4), layout="constrained")
        x, y = (run.axes[n].trial.positions[:, -1] * 1e3 for n in names[:2])
        top.plot(x, y, lw=1)
        top.set_xlabel(f"{names[0]} load [mm]")
        top.set_ylabel(f"{names[1]} load [mm]")
        top.set_title("End-effector path, top view")
        top.set_aspect("equal", adjustable="datalim")  # a top view: millimetres alike
        for name in names:
            trial = run.axes[name].trial
            side.plot(trial.time, trial.positions[:, -1] * 1e3, label=name)
        side.set_xlabel("time [s]")
        side.set_ylabel("load position [mm]")
        side.legend(fontsize=8)
        side.set_title("Load positions of every axis")
        written.append(_save(fig, folder / "path.png"))
    return written


def plot_shaper_sensitivity(shapers, frequency: float, damping: float = 0.0, ax=None):
    """Residual vibration [%] against the ratio of the true to the design frequency."""
    from ..trajectory import residual_vibration

    ax = _axes(ax)
    ratio = np.linspace(0.3, 1.7, 1401)
    for shaper in shapers:
        label = getattr(shaper, "name", "jerk ramp")
        ax.plot(ratio, 100 * residual_vibration(shaper, ratio * frequency, damping), label=label)
    ax.axhline(5.0, color="0.6", ls=":", lw=1, label="5 %")
    ax.set_xlabel("true frequency / design frequency [-]")
    ax.set_ylabel("residual vibration [% of the unshaped]")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=8)
    ax.set_title(f"Sensitivity at {frequency:g} Hz, damping {damping:g}")
    return ax


def save_shaper_figure(shaper, frequency: float, damping: float,
                       target: str | os.PathLike[str]) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4), layout="constrained")
    plot_shaper_sensitivity([shaper], frequency, damping, ax)
    return _save(fig, Path(target))


def plot_spectrum(spec, modes, ax=None, unit: str = "Hz", signal_unit: str = "m/s$^2$",
                  input_unit: str = "N"):
    """The spectrum a resonance identification read, with its modes marked. The signal
    is taken in ``signal_unit`` (an accelerometer: m/s^2) and the excitation in
    ``input_unit`` (a force: N), which the axis labels state."""
    ax = _axes(ax)
    ax.semilogy(spec.frequencies, spec.power, lw=1)
    for mode in modes:
        ax.axvline(mode.frequency, color="C3", ls="--", lw=1)
        damping = ("$\\zeta$ unresolved" if mode.damping is None
                   else f"$\\zeta$ = {mode.damping:.3g}")
        ax.annotate(f"{mode.frequency:.4g} {unit}\n{damping}",
                    (mode.frequency, spec.power.max()), fontsize=8, va="top")
    ax.set_xlabel(f"frequency [{unit}]")
    ax.set_ylabel(f"|H|$^2$ [({signal_unit}/{input_unit})$^2$]" if spec.kind == "frf"
                  else f"PSD [({signal_unit})$^2$/{unit}]")
    ax.set_title("Frequency response (H1)" if spec.kind == "frf" else "Power spectral density")
    return ax


def save_spectrum_figure(spec, modes, target, unit: str = "Hz", f_max: float | None = None,
                         signal_unit: str = "m/s$^2$", input_unit: str = "N"):
    fig, ax = plt.subplots(figsize=(8, 4), layout="constrained")
    plot_spectrum(spec, modes, ax, unit, signal_unit, input_unit)
    if f_max is not None:
        ax.set_xlim(0, f_max)
    return _save(fig, Path(target))


def save_convergence_figure(history: list[dict], target) -> Path:
    """Every parameter of a learning session after each ingested log, with its reported
    standard deviation as error bars (where the log recorded it) and its unit."""
    from matplotlib.ticker import MaxNLocator

    from ..sessions import parameter_unit

    names = list(history[0]["parameters"]) if history else []
    fig, axes = plt.subplots(len(names) or 1, 1, figsize=(7, 1.8 * max(len(names), 1)),
                             squeeze=False, layout="constrained", sharex=True)
    logs = np.arange(1, len(history) + 1)
    for ax, name in zip(axes[:, 0], names):
        values = [h["parameters"][name] for h in history]
        std = [h.get("std", {}).get(name, np.nan) for h in history]
        ax.errorbar(logs, values, yerr=np.nan_to_num(std), fmt="o-", capsize=3)
        for i, h in enumerate(history):
            if h.get("mismatch"):
                ax.plot(logs[i], values[i], "rx", ms=10, label="model mismatch")
        unit = parameter_unit(name)
        ax.set_ylabel(f"{name} [{unit}]" if unit else name)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    axes[-1, 0].set_xlabel("logs ingested [-]")
    axes[0, 0].set_title("Learned parameters after each log (bars: +-1 reported std; red x: "
                         "model mismatch)",
                         fontsize=9)
    return _save(fig, Path(target))


def save_workspace_figure(summary: dict, target) -> Path:
    """The learned load-side mass of the X axis against z at several x, with its
    +-2 std band and the truth, the training moves' z and the test moves marked."""
    m = summary["map"]
    points = np.asarray(m["points"])
    mean, std, true = (np.asarray(m[k]) for k in ("mean", "std", "true"))
    n_masses = mean.shape[1]
    fig, axes = plt.subplots(1, n_masses, figsize=(5 * n_masses, 3.6), squeeze=False,
                             layout="constrained")
    xs = np.unique(points[:, 0])
    for i, ax in enumerate(axes[0]):
        for x, color in zip(xs[::5], ("C0", "C1", "C2")):
            on = np.isclose(points[:, 0], x)
            z = points[on, 1]
            ax.plot(z, mean[on, i], color=color, label=f"learned, x = {x:g} m")
            ax.fill_between(z, mean[on, i] - 2 * std[on, i], mean[on, i] + 2 * std[on, i],
                            color=color, alpha=0.2)
            ax.plot(z, true[on, i], "k--", lw=0.8)
        for t in summary["training"]:
            ax.axvspan(min(t["move"][2:]) - 0.003, max(t["move"][2:]) + 0.003, color="0.9",
                       zorder=0)
        for t in summary["tests"]:
            ax.errorbar(t["move"][3], t["map"]["masses"][i], 2 * t["map"]["std"][i], fmt="kx")
        ax.set_xlabel("z [m]")
        ax.set_ylabel(f"m{i + 1} [kg]")
        _axes(ax)
    axes[0, 0].legend(fontsize=7, title="dashed: true; grey: trained z; x: test moves",
                      title_fontsize=7)
    return _save(fig, Path(target))


def _sweep_point(stats: dict, metric: str, points: int | None = None):
    """(value, error bar, y label) of one cell of a sweep figure.

    A censored metric (``iterations_to_2pct``: NaN when a run never reached 2 %) is
    shown as the share of runs that reached it, not as the mean of those that did (which
    flatters a method that often does not). Others: the mean with the standard error of
    the mean: every other axis and the replicates are pooled in a cell, so their
    spread (one axis's can swamp the rest) is not what the bar shows. ``points``: every
    run of the cell, failed ones included (a run that raised never got there either)."""
    from ..sweep.summary import CENSORED, SIGNED, metric_unit

    if metric in CENSORED:
        total = points if points else stats["n"] + stats.get("missing", 0)
        share = 100.0 * stats["n"] / total if total else np.nan
        return share, 0.0, f"runs reaching it [%]\n({metric.replace('_', ' ')})"
    if not stats["n"]:
        return np.nan, 0.0, metric
    unit = metric_unit(metric)
    if metric in SIGNED and "mean_abs" in stats:  # signed errors cancel in a pooled mean
        error = stats["std_abs"] / math.sqrt(stats["n"]) if stats["n"] > 1 else 0.0
        return stats["mean_abs"], error, f"mean |{metric}| [{unit}]"
    error = stats["std"] / math.sqrt(stats["n"]) if stats["n"] > 1 else 0.0
    return stats["mean"], error, f"{metric} [{unit}]" if unit else metric


def save_sweep_figure(summary: dict, target) -> Path:
    """With a string-valued axis (the method): each of the first metrics against every
    other axis, one line per method. Otherwise each metric against the first axis, one
    line per value of the second. Each point: the mean over the other axes and the
    replicates with its standard error (a censored metric: the share of runs that got
    there); see :func:`_sweep_point`."""
    if summary.get("grouped"):
        return _save_grouped_sweep_figure(summary, target)
    metrics = summary["metrics"][:6]
    axes_names = list(summary["axes"])
    fig, axes = plt.subplots(1, len(metrics), figsize=(3.6 * len(metrics), 3.2),
                             squeeze=False, layout="constrained")
    if not axes_names:
        return _save(fig, Path(target))
    first = axes_names[0]
    if summary["pairs"]:
        second = summary["pairs"]["axes"][1]
        groups: dict = {}
        for cell in summary["pairs"]["cells"]:
            groups.setdefault(cell[second], []).append(cell)
    else:
        second = None
        groups = {None: [{first: r["value"], **{m: r[m] for m in metrics}}
                         for r in summary["axes"][first]]}
    for ax, metric in zip(axes[0], metrics):
        label_y = metric
        for label, cells in groups.items():
            points = [(c[first], *_sweep_point(c[metric], metric)) for c in cells]
            points = [p for p in points if np.isfinite(p[1])]
            if not points:
                continue
            xs, mean, error, label_y = ([p[0] for p in points], [p[1] for p in points],
                                        [p[2] for p in points], points[0][3])
            numeric = all(isinstance(x, float) for x in xs)
            position = np.asarray(xs, dtype=float) if numeric else np.arange(len(xs))
            ax.errorbar(position, mean, error, marker="o", capsize=2,
                        label=None if second is None else f"{second.split('.')[-1]} = {label}")
            if not numeric:
                ax.set_xticks(position, xs)
        ax.set_xlabel(_axis_label(first))
        ax.set_ylabel(label_y, fontsize=8)
        _axes(ax)
    if second is not None:
        axes[0, 0].legend(fontsize=7)
    fig.suptitle("mean over the other axes and replicates, bars: standard error of the mean",
                 fontsize=8)
    return _save(fig, Path(target))


def _axis_label(key: str) -> str:
    """A sweep axis's label with its unit where the key names one."""
    name = key.split(".")[-1]
    unit = {"accelerometer_noise": "m/s^2", "encoder_resolution": "m", "force_noise": "N",
            "stiffness_error": "-", "initial_mass_error": "-", "friction_scale": "-",
            "iterations": "-", "a_max": "m/s^2", "v_max": "m/s", "distance": "m"}.get(name)
    return f"{name} [{unit}]" if unit else name


def _save_grouped_sweep_figure(summary: dict, target) -> Path:
    metrics = summary["metrics"][:3]
    grouped = summary["grouped"]
    fig, axes = plt.subplots(len(metrics), len(grouped),
                             figsize=(3.3 * len(grouped), 2.6 * len(metrics)),
                             squeeze=False, layout="constrained")
    for column, (axis, cells) in enumerate(grouped.items()):
        groups: dict = {}
        for cell in cells:
            groups.setdefault(cell["group"], []).append(cell)
        for row, metric in enumerate(metrics):
            ax = axes[row, column]
            label_y = metric
            for name, items in groups.items():
                points = [(c["value"], *_sweep_point(c[metric], metric, c.get("points")))
                          for c in items]
                points = [p for p in points if np.isfinite(p[1])]
                if not points:
                    continue
                xs = [p[0] for p in points]
                label_y = points[0][3]
                numeric = all(isinstance(x, float) for x in xs)
                position = np.asarray(xs, dtype=float) if numeric else np.arange(len(xs))
                ax.errorbar(position, [p[1] for p in points], [p[2] for p in points],
                            marker="o", capsize=2, label=str(name))
            if row == len(metrics) - 1:
                ax.set_xlabel(_axis_label(axis))
            if column == 0:
                ax.set_ylabel(label_y, fontsize=8)
            _axes(ax)
    axes[0, 0].legend(fontsize=7, title=summary["group"], title_fontsize=7)
    fig.suptitle("each panel: mean over the other axes and replicates, bars: standard error "
                 "of the mean; a censored metric: the share of runs that got there", fontsize=8)
    return _save(fig, Path(target))


def save_calibration_figure(calibration, target) -> Path:
    """Klipper's kind of figure: the measured spectrum, the fitted model, and each
    candidate's vibration reduction (V at the worst damping of the range) against
    frequency on a second axis; the recommendation drawn bold."""
    from ..calibration.recommend import JerkRamp
    from ..trajectory.shapers import residual_vibration

    spec, fit = calibration.spectrum, calibration.fit
    fig, ax = plt.subplots(figsize=(10, 5), layout="constrained")
    f = spec.frequencies
    # the view: the band, up to 2.5 times the highest mode (where the shapers differ)
    top = min(fit.band[1], 2.5 * max(m.frequency for m in fit.modes))
    band = (f >= fit.band[0]) & (f <= top) & (f > 0)
    ax.plot(f[band], spec.power[band], color="k", lw=1.2, label="measured")
    ax.plot(f[band], fit.model_power[band], color="0.5", lw=1, ls="--", label="modal fit")
    ax.fill_between(f[band], 0, calibration.weights[band], color="C7", alpha=0.25,
                    label="counted as ringing")
    for mode in fit.modes:
        ax.axvline(mode.frequency, color="0.6", lw=0.8, ls=":")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("PSD [(m/s$^2$)$^2$/Hz]" if spec.kind == "psd" else "|H|$^2$")
    ax.set_ylim(bottom=0)
    twin = ax.twinx()
    low, high = calibration.damping_range
    dampings = np.linspace(low, high, 7)
    grid = np.linspace(max(f[band][0], 1e-9), f[band][-1], 600)
    for i, c in enumerate(calibration.candidates):
        design = c.shaper if c.shaper is not None else JerkRamp(c.duration)
        v = residual_vibration(design, grid[:, None], dampings[None, :]).max(axis=1)
        bold = c is calibration.recommended
        twin.plot(grid, v, lw=2.2 if bold else 0.9, color=f"C{i % 10}",
                  ls="--" if c.tuned_by == "klipper" else "-",
                  label=f"{c.label} {c.frequency:.3g} Hz: {100 * c.remaining_vibration:.1f} %")
    twin.set_ylabel("vibration left per acceleration step [-]")
    twin.set_ylim(0, 1.05)
    handles = ax.get_legend_handles_labels()
    more = twin.get_legend_handles_labels()
    fig.legend(handles[0] + more[0], handles[1] + more[1], loc="outside lower center",
               ncols=4, fontsize=8)
    rec = calibration.recommended
    ax.set_title(f"Recommended: {rec.name} at {rec.frequency:.4g} Hz "
                 f"({100 * rec.remaining_vibration:.2f} % left at damping {low:.3g}-{high:.3g})")
    return _save(fig, Path(target))


def save_robustness_figure(calibration, errors, curves, target) -> Path:
    """Each candidate's remaining vibration when the axis's frequencies are off by the
    errors (the mode drifts, or was mis-identified), the recommendation bold."""
    fig, ax = plt.subplots(figsize=(8, 4.5), layout="constrained")
    for i, c in enumerate(calibration.candidates):
        bold = c is calibration.recommended
        ax.plot(100 * np.asarray(errors), 100 * curves[c.label], lw=2.2 if bold else 1,
                color=f"C{i % 10}", ls="--" if c.tuned_by == "klipper" else "-",
                label=c.label)
    ax.set_xlabel("frequency error of the axis against the design [%]")
    ax.set_ylabel("remaining vibration [%]")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncols=2)
    ax.set_title("Robustness: vibration left when the modes move")
    return _save(fig, Path(target))


def save_pareto_figure(calibration, target) -> Path:
    """The trade-off the objective decided on: each candidate's remaining vibration
    against its smoothing (in the objective's measures), the Pareto front joined, the
    tolerance drawn, the choice and the runner-up marked."""
    settings = calibration.settings
    klipper = settings.objective == "klipper"
    measure = "klipper" if klipper else settings.measure

    def smoothing(c):  # the decision's own measure (calibration.recommend.choose)
        return c.smoothing_by(measure)

    fig, ax = plt.subplots(figsize=(8, 5), layout="constrained")
    on_front = set(calibration.pareto)
    for c in calibration.candidates:
        x, y = 1e3 * smoothing(c), 100 * c.vibration(measure)
        marker = "s" if c.tuned_by == "klipper" else ("^" if c.shaper is None else "o")
        ax.scatter([x], [y], marker=marker, s=36, color="C0" if c.label in on_front else "0.6",
                   zorder=3)
        ax.annotate(c.label, (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7)
    front = sorted((c for c in calibration.candidates if c.label in on_front),
                   key=smoothing)
    ax.plot([1e3 * smoothing(c) for c in front], [100 * c.vibration(measure) for c in front],
            color="C0", lw=1, label="Pareto front")
    rec = calibration.recommended
    ax.scatter([1e3 * smoothing(rec)], [100 * rec.vibration(measure)], s=160,
               facecolors="none", edgecolors="C3", lw=2, zorder=4,
               label=f"chosen: {rec.label}")
    if calibration.runner_up is not None:
        r = calibration.runner_up
        ax.scatter([1e3 * smoothing(r)], [100 * r.vibration(measure)], s=160,
                   facecolors="none", edgecolors="C1", lw=1.5, ls="--", zorder=4,
                   label=f"runner-up: {r.label}")
    if not klipper:
        ax.axhline(100 * settings.vibration_tolerance, color="C3", lw=0.8, ls=":",
                   label=f"tolerance {100 * settings.vibration_tolerance:g} %")
    ax.set_xscale("log")
    ax.set_xlabel("smoothing [mm] " + ("(Klipper's, at 5000 mm/s$^2$)" if measure == "klipper" else
                                       f"(a Var(t)/2 at {settings.reference.acceleration:g} "
                                       "m/s$^2$)"))
    ax.set_ylabel(f"remaining vibration [%] ({measure}'s measure)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"Objective {settings.objective}: vibration against smoothing "
                 "(circles cmmsd-tuned, squares Klipper-tuned, triangle the jerk ramp)",
                 fontsize=9)
    return _save(fig, Path(target))


def save_verification_figure(before, after_power, gain, verification, target) -> Path:
    """The check after tuning: the before-test, the after-test and the after-test the
    shaper predicts (the before-test times ``|H(f)|^2``), each mode's band shaded and
    its measured against predicted reduction written on it."""
    f = before.frequencies
    fig, ax = plt.subplots(figsize=(8, 5), layout="constrained")
    ax.semilogy(f[1:], before.power[1:], color="0.5", lw=1, label="before (shaping off)")
    ax.semilogy(f[1:], after_power[1:], color="C0", lw=1.2, label="after (shaping on)")
    ax.semilogy(f[1:], (before.power * gain)[1:], color="C3", lw=1, ls="--",
                label=f"predicted after ({verification.shaping})")
    for mode in verification.modes:
        ax.axvspan(*mode.band, color="C1" if mode.verdict == "worse than predicted" else "C2",
                   alpha=0.15)
        ax.annotate(f"{mode.frequency:.4g} Hz: {mode.measured_db:+.1f} dB "
                    f"(predicted {mode.predicted_db:+.1f}), {mode.verdict}",
                    (mode.frequency, float(np.max(before.power))), fontsize=7, rotation=90,
                    va="top", ha="right")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("PSD [(m/s$^2$)$^2$/Hz]" if before.kind == "psd" else "|H|$^2$")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title("Shaping checked: before and after against the prediction "
                 f"(tolerance {verification.tolerance_db:g} dB)", fontsize=9)
    return _save(fig, Path(target))


LOOP_STYLES = {"force": "-", "pd": "--", "velocity": "--", "position": ":"}


def save_loop_figures(study, folder) -> dict[str, Path]:
    """Bode and Nyquist plots of every loop of every controller of a
    :class:`cmmsd.control.loop_study.LoopStudy`, and the closed loops' simulated steps:
    ``bode.png``, ``nyquist.png``, ``step.png`` in ``folder``. Each loop's crossover and
    phase margin are marked, and -1 on the Nyquist plot."""
    folder = Path(folder)
    names = list(study.controllers)
    colours = {n: f"C{i}" for i, n in enumerate(names)}
    # controllers that share a feedback (the cascades differ in feed-forward only) have
    # the same loops: drawn once, labelled with every name
    curves, owners = [], {}
    for c in study.curves:
        twin = next((k for k, d in enumerate(curves) if d.loop == c.loop
                     and np.array_equal(d.response, c.response)), None)
        if twin is None:
            owners[len(curves)] = [c.controller]
            curves.append(c)
        else:
            owners[twin].append(c.controller)
    fig, (mag, phase) = plt.subplots(2, 1, figsize=(9, 7), sharex=True, layout="constrained")
    for k, c in enumerate(curves):
        label = f"{', '.join(owners[k])} {c.loop} (PM {c.margins.phase_margin_deg:.1f} deg, " \
                f"GM {c.margins.gain_margin_db:.1f} dB)"
        style = dict(color=colours[c.controller], ls=LOOP_STYLES.get(c.loop, "-"), lw=1)
        mag.semilogx(c.frequencies_hz, 20 * np.log10(np.abs(c.response)), label=label, **style)
        phase.semilogx(c.frequencies_hz, np.degrees(np.unwrap(np.angle(c.response))), **style)
        if math.isfinite(c.margins.crossover_hz):
            mag.plot(c.margins.crossover_hz, 0.0, "o", color=colours[c.controller], ms=3)
    mag.axhline(0.0, color="0.3", lw=0.7)
    for level in (-180.0, 180.0, -540.0):
        phase.axhline(level, color="0.6", lw=0.5, ls=":")
    mag.set_ylabel("|L| [dB]")
    mag.set_ylim(-60, 60)
    phase.set_ylabel("phase of L [deg]")
    phase.set_xlabel("frequency [Hz]")
    mag.legend(fontsize=6, ncol=2)
    mag.set_title("Open loops L, each broken where the engineer breaks it (force command, "
                  "PD, velocity, position)", fontsize=9)
    for ax in (mag, phase):
        ax.grid(alpha=0.3, which="both")
    paths = {"bode": _save(fig, folder / "bode.png")}

    fig, ax = plt.subplots(figsize=(7, 7), layout="constrained")
    for k, c in enumerate(curves):
        ax.plot(c.response.real, c.response.imag, color=colours[c.controller],
                ls=LOOP_STYLES.get(c.loop, "-"), lw=1,
                label=f"{', '.join(owners[k])} {c.loop} (modulus margin "
                      f"{c.margins.modulus_margin:.2f})")
    theta = np.linspace(0, 2 * np.pi, 200)
    ax.plot(np.cos(theta), np.sin(theta), color="0.7", lw=0.5)
    ax.plot([-1], [0], "r+", ms=12, mew=2)
    ax.set_xlim(-3, 1.5)
    ax.set_ylim(-2.5, 2.5)
    ax.set_aspect("equal")
    ax.set_xlabel("Re L")
    ax.set_ylabel("Im L")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6)
    ax.set_title("Nyquist (positive frequencies; -1 marked)", fontsize=9)
    paths["nyquist"] = _save(fig, folder / "nyquist.png")

    fig, ax = plt.subplots(figsize=(9, 5), layout="constrained")
    for s in study.steps:
        ax.plot(s.time, 1e3 * s.motor, color=colours[s.controller], lw=1.2,
                label=f"{s.controller} motor (rise {1e3 * s.rise_time:.0f} ms, overshoot "
                      f"{s.overshoot_pct:.1f} %, 2 % settling {1e3 * s.settling_time:.0f} ms)")
        ax.plot(s.time, 1e3 * s.load, color=colours[s.controller], lw=0.8, ls="--",
                label=f"{s.controller} load")
    ax.axhline(1e3 * study.steps[0].distance, color="0.3", lw=0.7)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position [mm]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f"A {1e3 * study.steps[0].distance:g} mm step (a move over within 2 ms), "
                 "simulated: frictionless, noiseless, on the drive", fontsize=9)
    paths["step"] = _save(fig, folder / "step.png")
    return paths
