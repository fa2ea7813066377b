"""The command line: thin; it calls experiments, io and plotting."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import CmmsdError


def _reproduce(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn
    from rich.table import Table

    from .experiments import PaperScenario, run_reproduction
    from .io import render_report, write_results, write_text
    from .plotting import save_reproduction_figures
    from .io.report import FIGURES as FIGURE_NAMES

    console = Console(stderr=True)
    if args.scenario is not None:
        from .io.catalog import load_scenario

        _, scenario, file_seed = load_scenario(args.scenario, ("reproduce",))
        if args.seed is None:
            args.seed = file_seed
    else:
        scenario = PaperScenario(n_iterations=4) if args.quick else PaperScenario()
    if args.seed is None:
        args.seed = 0
    if args.drive is not None:  # otherwise the scenario's own (realistic by default)
        import dataclasses

        from .model import Actuator

        scenario = dataclasses.replace(scenario, drive=Actuator() if args.drive == "ideal"
                                       else Actuator.realistic())
    out = Path(args.out)
    writable_folder(out)  # before the minutes of work, not after
    with Progress(SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn(),
                  console=console, transient=False) as progress:
        task = progress.add_task("starting", total=None)
        result = run_reproduction(scenario, seed=args.seed,
                                  progress=lambda m: progress.update(task, description=m))
        progress.update(task, description="figures and report")
        summary = result.summary()
        save_reproduction_figures(result, out)
        write_results(out / "results.json", summary)
        write_text(out / "report.md", render_report(summary))
        progress.update(task, description="done")

    table = Table(title="cmmsd reproduce (Section V)")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    table.add_row("drive", "ideal (eq. 1)" if summary["drive"]["ideal"] else "realistic")
    table.add_row("jerk initial -> learned \\[m/s^3]",
                  f"{summary['initial_jerk']:.2f} -> {summary['tuned_jerk']:.2f}")
    table.add_row(f"masses at iteration {summary['tuned_iteration']} \\[kg]",
                  ", ".join(f"{m:.1f}" for m in summary["tuned_masses"]))
    for name, row in summary["baselines"].items():
        for key, label in (("rise_time_gain_pct", "rise-time gain of tuned AF"),
                           ("cycle_time_gain_pct", "cycle-time gain (2 mm)"),
                           ("cycle_time_0p2mm_gain_pct", "cycle-time gain (0.2 mm)")):
            value = row[key]
            table.add_row(f"{label} vs {name} \\[%]", "n/a" if value is None else f"{value:+.1f}")
    table.add_row("largest trial spectral radius", f"{summary['max_trial_spectral_radius']:.5f}")
    Console().print(table)
    Console().print(f"wrote {out / 'report.md'}, {out / 'results.json'} and "
                    f"{len(FIGURE_NAMES)} figures")
    return 0




def _simulate_workspace(args: argparse.Namespace, study) -> int:
    from rich.console import Console
    from rich.table import Table

    from .experiments import run_workspace_study
    from .io import render_workspace_report, write_results, write_text
    from .plotting import save_workspace_figure

    out = writable_folder(Path(args.out))
    with Console(stderr=True).status("learning the X axis over the workspace"):
        summary = run_workspace_study(study, seed=args.seed)
        save_workspace_figure(summary, out / "workspace_map.png")
        write_results(out / "results.json", summary)
        report = render_workspace_report(summary)
        write_text(out / "report.md", report)
    table = Table(title="moves never learned: the map's schedule against their own optimum")
    for column in ("move x \\[m]", "z \\[m]", "map jerk", "own jerk", "error", "trusted"):
        table.add_column(column, justify="right")
    for t in summary["tests"]:
        x0, x1, z0, z1 = t["move"]
        table.add_row(f"{x0:g} -> {x1:g}", f"{z0:g} -> {z1:g}", f"{t['map']['jerk']:.2f}",
                      f"{t['own']['jerk']:.2f}", f"{t['jerk_error_vs_own'] * 100:+.2f} %",
                      "yes" if t["map"]["trusted"] else "no")
    Console().print(table)
    Console().print(f"wrote {out / 'report.md'}, {out / 'results.json'} and workspace_map.png")
    return 0


def _simulate(args: argparse.Namespace) -> int:
    from rich.console import Console

    from .experiments import run_paper_axis, run_robot_cycle
    from .io import render_simulation_report, write_results, write_text
    from .plotting import save_simulation_figures

    from .io.catalog import load_scenario

    name = {"paper": "paper-axis"}.get(args.scenario, args.scenario)
    kind, scenario, file_seed = load_scenario(name, ("simulate-paper", "simulate-robot",
                                                     "workspace"))
    if args.seed is None:
        args.seed = file_seed
    if kind == "workspace":
        return _simulate_workspace(args, scenario)
    console = Console(stderr=True)
    out = writable_folder(Path(args.out))
    with console.status(f"simulating the {args.scenario} scenario"):
        run = (run_robot_cycle if kind == "simulate-robot" else run_paper_axis)(
            scenario, seed=args.seed)
        summary = run.summary()
        save_simulation_figures(run, out)
        write_results(out / "results.json", summary)
        write_text(out / "report.md", render_simulation_report(summary))
    from rich.markdown import Markdown

    Console().print(Markdown(render_simulation_report(summary).split("\n## Moves")[0]))
    Console().print(f"wrote {out / 'report.md'}, {out / 'results.json'} and the figures")
    return 0


def _shaper(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from .plotting import save_shaper_figure
    from .trajectory import design_shaper, insensitivity

    shaper = design_shaper(args.kind, args.freq, args.damping, args.tolerance)
    table = Table(title=f"{shaper.name} shaper, {args.freq:g} Hz, damping {args.damping:g}")
    table.add_column("impulse", justify="right")
    table.add_column("time \\[s]", justify="right")  # escaped: rich markup
    table.add_column("amplitude", justify="right")
    for i, (t, a) in enumerate(zip(shaper.times, shaper.amplitudes)):
        table.add_row(str(i + 1), f"{t:.6f}", f"{a:.6f}")
    console = Console()
    console.print(table)
    console.print(f"duration {shaper.duration:.6f} s; 5 % insensitivity "
                  f"{insensitivity(shaper, args.freq, args.damping):.3f} of the frequency")
    out = Path(args.out)
    save_shaper_figure(shaper, args.freq, args.damping, out / f"shaper_{shaper.name}.png")
    console.print(f"wrote {out / f'shaper_{shaper.name}.png'}")
    return 0


def _resonance(args: argparse.Namespace) -> int:
    import numpy as np
    from rich.console import Console
    from rich.table import Table

    from .analysis import identify_resonances
    from .analysis.resonance import ResonanceError
    from .plotting import save_spectrum_figure

    path = Path(args.log)
    from .io.logs import check_log_file

    check_log_file(path)  # a device or FIFO would be read forever
    try:
        data = np.loadtxt(path, delimiter="," if path.suffix.lower() == ".csv" else None,
                          ndmin=2)
    except (OSError, ValueError) as error:
        raise ResonanceError("log", str(path), f"could not be read as a numeric text table "
                             f"({error})") from None
    for name in ("column", "input_column"):
        index = getattr(args, name)
        if index is not None and not 0 <= index < data.shape[1]:
            raise ResonanceError(f"--{name.replace('_', '-')}", index,
                                 f"must be a column of {path} (0 .. {data.shape[1] - 1})")
    signal = data[:, args.column]
    excitation = None if args.input_column is None else data[:, args.input_column]
    modes, spec = identify_resonances(signal, args.period, excitation, f_min=args.fmin,
                                      f_max=args.fmax, n_modes=args.modes)
    table = Table(title=f"Resonances of {path.name} ({'FRF' if spec.kind == 'frf' else 'PSD'})")
    for column in ("frequency \\[Hz]", "+-", "damping", "+-", "half-power damping", "resolved"):
        table.add_column(column, justify="right")
    for mode in modes:
        table.add_row(f"{mode.frequency:.5g}", f"{mode.frequency_std:.2g}", f"{mode.damping:.4f}",
                      f"{mode.damping_std:.2g}",
                      "-" if mode.half_power_damping is None else f"{mode.half_power_damping:.4f}",
                      "yes" if mode.resolved else "no")
    console = Console()
    console.print(table)
    out = Path(args.out)
    target = out / f"spectrum_{path.stem}.png"
    save_spectrum_figure(spec, modes, target, f_max=args.fmax)
    console.print(f"wrote {target}")
    return 0


def _learn(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from .io.locking import exclusive
    from .sessions import SessionSettings, ingest, open_session, write_parameters

    import math

    if args.settings is not None:
        from .io.catalog import load_scenario

        _, settings, _ = load_scenario(args.settings, ("learn",))
    else:
        settings = SessionSettings(
            log_schema=args.schema, n_masses=args.masses, friction=not args.no_friction,
            prior_masses=tuple(args.prior_masses) if args.prior_masses
            else (100.0,) * args.masses,
            bandwidth=2 * math.pi * args.bandwidth_hz, a_max=args.a_max,
            stiffnesses=tuple(args.stiffness or ()), dampings=tuple(args.damping or ()))
    console = Console()
    with exclusive(Path(args.session), "session"):  # one writer: a second is refused
        session = open_session(args.session, settings)
        for warning in session.warnings:
            console.print(f"[yellow]warning:[/yellow] {warning}")
        for log in args.logs:
            added = ingest(session, log, accept_change=args.accept_change)
            console.print(f"{'ingested' if added else 'already ingested, skipped'}: {log}")
        parameters = write_parameters(session)
        _write_learning_report(session)
    table = Table(title=f"Session {args.session} ({len(session.history)} logs)")
    table.add_column("parameter")
    table.add_column("estimate", justify="right")
    table.add_column("std", justify="right")
    state = session.estimator.state
    for name, value, std in zip(state.names, state.mean, state.std):
        table.add_row(name, f"{value:.4f}", f"{std:.2g}")
    console.print(table)
    applied = session.applied
    if applied is not None and "derivative_gain" in applied:
        jerk = "none" if applied.get("jerk") is None else f"{applied['jerk']:.3f} m/s^3"
        console.print(f"controller: k1 {applied['derivative_gain']:.6g} N s/m, "
                      f"k2 {applied['proportional_gain']:.6g} N/m; jerk {jerk}; "
                      f"stability: {applied.get('stability')}")
    refused = applied is not None and applied.get("refused")
    if refused:
        has_previous = "derivative_gain" in applied
        console.print(f"[red]refused:[/red] {applied['refused']}; " + (
            "the controller above is the last one that passed" if has_previous else
            "no controller has passed yet: parameters.json holds none"), markup=True)
    console.print(f"wrote {parameters} and {Path(args.session) / 'report.md'}")
    return LEARN_REFUSED if refused else 0


def _write_learning_report(session) -> None:
    from .io import write_text
    from .plotting import save_convergence_figure

    lines = [f"# Learning session {session.folder.name}", "",
             f"{len(session.history)} logs; schema {session.settings.log_schema}; friction terms "
             f"{'on' if session.settings.friction else 'off'}.", "",
             "| log | " + " | ".join(session.estimator.state.names) + " |",
             "|---|" + "---|" * len(session.estimator.state.names)]
    for entry in session.history:
        lines.append(f"| {entry['log']} | " + " | ".join(
            f"{entry['parameters'][n]:.4f}" for n in session.estimator.state.names) + " |")
    applied = session.applied
    if applied is not None and "derivative_gain" in applied:
        lines += ["", f"Controller applied: masses {', '.join(f'{m:.3f}' for m in applied['masses'])}"
                  f" kg, k1 = {applied['derivative_gain']:.6g} N s/m, k2 = "
                  f"{applied['proportional_gain']:.6g} N/m, jerk "
                  f"{'none' if applied['jerk'] is None else format(applied['jerk'], '.3f')}; "
                  f"stability: {applied['stability']}."]
    if applied is not None and applied.get("refused"):
        lines += ["", f"**Refused** the newest estimate: {applied['refused']}."]
    for entry in session.history:
        for event in entry.get("events", []):
            lines += [f"- {entry['log']}: {event}"]
    lines += ["", "![convergence](convergence.png)", ""]
    save_convergence_figure(session.history, session.folder / "convergence.png")
    write_text(session.folder / "report.md", "\n".join(lines))


def _scenario_list(args: argparse.Namespace) -> int:
    from .io.catalog import builtin_scenarios

    for name, data in builtin_scenarios().items():
        print(f"{name:12s} kind {data['kind']}")
    return 0


def _scenario_show(args: argparse.Namespace) -> int:
    from .io.catalog import show

    sys.stdout.write(show(args.name))
    return 0


def _scenario_check(args: argparse.Namespace) -> int:
    from .io.catalog import kind_types, load_scenario

    kind, obj, seed = load_scenario(args.file, tuple(kind_types()))
    count = f", {len(obj.points)} points" if kind == "sweep" else ""
    print(f"{args.file}: kind {kind}, seed {seed}{count}: valid")
    return 0


def _sweep(args: argparse.Namespace) -> int:
    import json

    from rich.console import Console
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                               TimeElapsedColumn, TimeRemainingColumn)
    from rich.table import Table

    from .io import render_sweep_report, write_text
    from .io.catalog import load_scenario
    from .plotting import save_sweep_figure
    from .sweep import ResultStore, run_sweep
    from .sweep.summary import columns_of, summarize

    _, sweep, _ = load_scenario(args.spec, ("sweep",))  # every point validated here
    out = Path(args.out or f"sweep-{sweep.name}")
    if out.exists() and not out.is_dir():  # before any worker starts
        raise OSError(17, "File exists", str(out))
    console = Console(stderr=True)
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), TextColumn("eta"), TimeRemainingColumn(),
                  console=console) as progress:
        task = progress.add_task(f"sweep {sweep.name}", total=None)

        def report(done: int, total: int) -> None:
            progress.update(task, completed=done, total=total)

        outcome = run_sweep(sweep, out, scheduler=args.scheduler, workers=args.workers,
                            progress=report)
    table = ResultStore(out, sweep).table()
    axes = list(sweep.axis_values)
    summary = summarize(columns_of(table), axes, list(sweep.spec.metrics), sweep.spec.holds)
    write_text(out / "summary.json", json.dumps(summary, indent=1) + "\n")
    write_text(out / "report.md", render_sweep_report(summary, sweep.name, sweep.digest))
    save_sweep_figure(summary, out / "sweep.png")
    shown = Table(title=f"sweep {sweep.name}: {outcome.computed} computed, {outcome.skipped} "
                        f"done before, {outcome.failed} failed, {outcome.seconds:.1f} s")
    metrics = list(sweep.spec.metrics)[:4]
    shown.add_column(axes[0] if axes else "all")
    for m in metrics:
        shown.add_column(m, justify="right")
    for row in (summary["axes"][axes[0]] if axes else []):
        shown.add_row(str(row["value"]), *["-" if not row[m]["n"] else f"{row[m]['mean']:.4g}"
                                           for m in metrics])
    Console().print(shown)
    for warning in outcome.warnings:
        Console(stderr=True).print(f"warning: {warning}", markup=False)
    Console().print(f"wrote {out / 'results.parquet'}, summary.json, report.md and sweep.png")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cmmsd", description=(
        "Learning acceleration-feedback control of chained mass-spring-damper axes."))
    commands = parser.add_subparsers(dest="command", required=True)
    reproduce = commands.add_parser(
        "reproduce", help="simulate the paper's Section V experiment; write figures, "
                          "results.json and report.md")
    reproduce.add_argument("--out", default="results", help="output folder (default: results)")
    reproduce.add_argument("--seed", type=_seed, default=None,
                           help="seed of the noise (default: the scenario file's, or 0)")
    reproduce.add_argument("--scenario", default=None,
                           help="a scenario file (.toml, kind reproduce) or built-in name")
    reproduce.add_argument("--drive", choices=("realistic", "ideal"), default=None,
                           help="realistic (the default scenario's): one sample of "
                                "computation delay, a 1.5 kHz current loop, a 2.5 kN force "
                                "limit; ideal: the drive of eq. (1), for comparison "
                                "(default: the scenario's own drive)")
    reproduce.add_argument("--quick", action="store_true",
                           help="fewer learning iterations (for tests)")
    reproduce.set_defaults(handler=_reproduce)
    simulate = commands.add_parser(
        "simulate", help="simulate a named scenario; write figures of all axes, "
                         "results.json and report.md")
    simulate.add_argument("--scenario", default="robot",
                          help="paper: the Section V axis; robot: the 3-axis pick-and-place "
                               "cycle (default); workspace: the X axis learns a map of its "
                               "masses and schedules moves it never learned; or a scenario "
                               "file (.toml, kind simulate-paper, simulate-robot or workspace)")
    simulate.add_argument("--out", default="simulation", help="output folder")
    simulate.add_argument("--seed", type=_seed, default=None,
                          help="seed of the noise (default: the scenario file's, or 0)")
    simulate.set_defaults(handler=_simulate)
    shaper = commands.add_parser("shaper", help="design an input shaper: print its impulses "
                                                "and write its sensitivity plot")
    shaper.add_argument("--kind", required=True,
                        choices=["zv", "zvd", "zvdd", "mzv", "ei", "2hump_ei", "3hump_ei"])
    shaper.add_argument("--freq", type=float, required=True, help="mode frequency [Hz]")
    shaper.add_argument("--damping", type=float, default=0.0, help="damping ratio [0, 1)")
    shaper.add_argument("--tolerance", type=float, default=0.05,
                        help="vibration tolerance of the EI shapers (default 0.05)")
    shaper.add_argument("--out", default=".", help="folder of the sensitivity plot")
    shaper.set_defaults(handler=_shaper)
    resonance = commands.add_parser(
        "resonance", help="identify resonances (frequency, damping) in an accelerometer log")
    resonance.add_argument("log", help="numeric text table (whitespace or .csv), one column "
                                       "per signal")
    resonance.add_argument("--period", type=float, required=True, help="sampling period [s]")
    resonance.add_argument("--column", type=int, default=0, help="acceleration column (0-based)")
    resonance.add_argument("--input-column", type=int, default=None,
                           help="excitation column, when the input is known")
    resonance.add_argument("--fmin", type=float, default=1.0, help="lowest frequency [Hz]")
    resonance.add_argument("--fmax", type=float, default=None, help="highest frequency [Hz]")
    resonance.add_argument("--modes", type=int, default=3, help="modes to report at most")
    resonance.add_argument("--out", default=".", help="folder of the spectrum plot")
    resonance.set_defaults(handler=_resonance)
    learn = commands.add_parser("learn", help="ingest trial logs into a persistent learning "
                                              "session; write the learned parameters",
                                epilog="exit status: 0 learned and the controller written; 2 "
                                       "an error (nothing of the failing log recorded); 3 the "
                                       "logs were learned but the new controller was refused "
                                       "(unstable, or beyond the change budget): "
                                       "parameters.json keeps the last one that passed")
    learn.add_argument("session", help="session folder (created on first use)")
    learn.add_argument("logs", nargs="+", help="trial logs (.mat, .csv, .h5)")
    learn.add_argument("--schema", default="emps",
                       help="built-in log schema name or a schema .json (default: emps)")
    learn.add_argument("--masses", type=int, default=1, help="masses of the chain (default 1)")
    learn.add_argument("--no-friction", action="store_true",
                       help="the paper's model: no friction terms")
    learn.add_argument("--prior-masses", type=float, nargs="+", default=None,
                       help="prior masses [kg] (default 100 each)")
    learn.add_argument("--bandwidth-hz", type=float, default=10.0,
                       help="acceleration-feedback bandwidth [Hz] of the controller written "
                            "(default 10)")
    learn.add_argument("--a-max", type=float, default=None,
                       help="planner acceleration [m/s^2], for the eq. (6) jerk")
    learn.add_argument("--stiffness", type=float, nargs="+", default=None,
                       help="known spring stiffnesses [N/m] (N-1 values)")
    learn.add_argument("--damping", type=float, nargs="+", default=None,
                       help="known dampers [N s/m], for the stability check")
    learn.add_argument("--accept-change", action="store_true",
                       help="the machine really changed: let the masses move beyond the "
                            "session's change budget from its anchor (recorded; the new "
                            "estimate becomes the anchor)")
    learn.add_argument("--settings", default=None,
                       help="session settings from a scenario file (.toml, kind learn) or "
                            "built-in name, instead of the options above")
    sweep = commands.add_parser("sweep", help="run a sweep of learning runs (a sweep file), "
                                              "locally or on a Dask cluster; resumable")
    sweep.add_argument("spec", help="sweep file (.toml, kind sweep) or built-in name")
    sweep.add_argument("--out", default=None, help="results folder (default: sweep-NAME)")
    sweep.add_argument("--scheduler", default=None,
                       help="Dask scheduler address (tcp://host:port); default: local processes")
    sweep.add_argument("--workers", type=_positive_int, default=None,
                       help="local worker processes (default: the CPUs)")
    sweep.set_defaults(handler=_sweep)
    scenario = commands.add_parser("scenario", help="the built-in scenarios as TOML files")
    scenario_commands = scenario.add_subparsers(dest="action", required=True)
    scenario_commands.add_parser("list", help="the built-in scenarios").set_defaults(
        handler=_scenario_list)
    show = scenario_commands.add_parser("show", help="print a built-in scenario as TOML")
    show.add_argument("name")
    show.set_defaults(handler=_scenario_show)
    check = scenario_commands.add_parser("check", help="parse and validate a scenario file")
    check.add_argument("file")
    check.set_defaults(handler=_scenario_check)
    learn.set_defaults(handler=_learn)
    return parser


LEARN_REFUSED = 3  # cmmsd learn: the logs were learned, but the new controller was refused


def writable_folder(folder: Path) -> Path:
    """Create the output folder and prove it writable before any long computation."""
    import tempfile

    folder.mkdir(parents=True, exist_ok=True)  # OSError: reported in one line by main()
    with tempfile.NamedTemporaryFile(dir=folder, prefix=".cmmsd-probe-"):
        pass
    return folder


def _integer_at_least(low: int):
    """An argparse type: an integer >= ``low``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{value} must be >= {low}")
        return value
    return parse


_seed = _integer_at_least(0)  # numpy's SeedSequence takes integers >= 0
_positive_int = _integer_at_least(1)


def main(argv: list[str] | None = None) -> int:
    """Every failure the user can cause ends here as one line ``cmmsd: error: ...`` and
    exit status 2: the project's typed errors, and the operating system's (a folder
    that is a file, a read-only or full disk, a permission); Ctrl-C exits with 130."""
    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except CmmsdError as error:
        print(f"cmmsd: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        where = f"{error.filename}: " if getattr(error, "filename", None) else ""
        reason = error.strerror or str(error)
        hint = {28: " (the disk is full; what was written before is intact)",
                30: " (the file system is read-only)", 13: " (permission denied)",
                17: " (a file of that name is in the way)",
                20: " (a path component is a file, not a folder)"}.get(error.errno, "")
        print(f"cmmsd: error: {where}{reason}{hint}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("cmmsd: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
