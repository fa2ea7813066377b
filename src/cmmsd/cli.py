"""The command line: thin; it calls experiments, io and plotting.

Only argparse is imported at start (``cmmsd --help`` answers in well under 0.3 s); each
command imports what it needs. Every command that prints results takes ``--json``: the
same numbers, as JSON on stdout (progress and tables go to stderr or are left out).
Every command that writes an output folder records a manifest there and refuses a folder
holding something else unless ``--force`` (``cmmsd.io.outputs``).
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
from pathlib import Path

from .errors import CmmsdError


def _consoles(args: argparse.Namespace):
    """(results console, progress console): with --json the results are JSON on stdout,
    so every human-readable line goes to stderr."""
    from rich.console import Console

    as_json = getattr(args, "json", False)
    return Console(stderr=as_json, quiet=as_json), Console(stderr=True)


def _print_json(data: dict) -> None:
    """``data`` as JSON on stdout, with ``software`` (the versions that computed it, as
    every results file has) unless it carries them already."""
    from .io.results import json_text, software_versions

    if isinstance(data, dict) and "software" not in data:
        data = {**data, "software": software_versions()}
    sys.stdout.write(json_text(data))
    sys.stdout.flush()


def _label(text: str) -> str:
    """A table label with rich markup escaped: ``[kg]`` is a unit, not a style."""
    from rich.markup import escape

    return escape(text)


def _background_compile():
    """On a fresh install, the single-trial kernels compiled in another process while
    the baselines are tuned (:class:`cmmsd.sim.warmup.BackgroundCompile`); None when the
    cache is there, or with CMMSD_NO_BACKGROUND_COMPILE set."""
    import os

    from .sim.warmup import BackgroundCompile, kernels_cached

    if kernels_cached() or os.environ.get("CMMSD_NO_BACKGROUND_COMPILE"):
        return None
    return BackgroundCompile()


def _reproduce(args: argparse.Namespace) -> int:
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn
    from rich.table import Table

    from .experiments import PaperScenario, run_reproduction
    from .io import render_report, write_results, write_text
    from .io.outputs import output_folder
    from .plotting import save_reproduction_figures

    console, progress_console = _consoles(args)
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
    # checked, locked and proven writable before the minutes of work, not after
    with output_folder(args.out, "reproduce", force=args.force, command=args.command_line) as out, \
            Progress(SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn(),
                     console=progress_console, transient=False) as progress:
        task = progress.add_task("starting", total=None)
        background = getattr(args, "background", None)  # started and ended by main()
        result = run_reproduction(scenario, seed=args.seed,
                                  progress=lambda m: progress.update(task, description=m),
                                  before_trials=background and background.ready)
        progress.update(task, description="figures and report")
        summary = result.summary()
        figures = save_reproduction_figures(result, out.path)
        for figure in figures:
            out.file(figure.name)
        write_results(out.file("results.json"), summary)
        write_text(out.file("report.md"), render_report(summary))
        progress.update(task, description="done")
    if args.json:
        _print_json(summary)
        return 0
    table = Table(title="cmmsd reproduce (Section V)")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    table.add_row("drive", "ideal (eq. 1)" if summary["drive"]["ideal"] else "realistic")
    table.add_row(_label("jerk initial -> learned [m/s^3]"),
                  f"{summary['initial_jerk']:.2f} -> {summary['tuned_jerk']:.2f}")
    table.add_row(_label(f"masses at iteration {summary['tuned_iteration']} [kg]"),
                  ", ".join(f"{m:.1f}" for m in summary["tuned_masses"]))
    for name, row in summary["baselines"].items():
        for key, label in (("rise_time_gain_pct", "rise-time gain of tuned AF"),
                           ("cycle_time_gain_pct", "cycle-time gain (2 mm)"),
                           ("cycle_time_0p2mm_gain_pct", "cycle-time gain (0.2 mm)")):
            value = row[key]
            table.add_row(_label(f"{label} vs {name} [%]"),
                          "n/a" if value is None else f"{value:+.1f}")
    table.add_row(_label("largest trial spectral radius [-]"),
                  f"{summary['max_trial_spectral_radius']:.5f}")
    console.print(table)
    console.print(f"wrote {out.path / 'report.md'}, {out.path / 'results.json'} and "
                  f"{len(figures)} figures", markup=False)
    return 0


def _simulate_workspace(args: argparse.Namespace, study, kind: str) -> int:
    from rich.table import Table

    from .experiments import run_workspace_study
    from .io import render_workspace_report, write_results, write_text
    from .io.outputs import output_folder
    from .plotting import save_workspace_figure

    console, progress_console = _consoles(args)
    with output_folder(args.out, kind, force=args.force, command=args.command_line) as out, \
            progress_console.status("learning the X axis over the workspace"):
        summary = run_workspace_study(study, seed=args.seed)
        save_workspace_figure(summary, out.file("workspace_map.png"))
        write_results(out.file("results.json"), summary)
        write_text(out.file("report.md"), render_workspace_report(summary))
    if args.json:
        _print_json(summary)
        return 0
    table = Table(title="moves never learned: the map's schedule against their own optimum")
    for column in ("move x [m]", "z [m]", "map jerk [m/s^3]", "own jerk [m/s^3]",
                   "error [%]", "trusted"):
        table.add_column(_label(column), justify="right")
    for t in summary["tests"]:
        x0, x1, z0, z1 = t["move"]
        table.add_row(f"{x0:g} -> {x1:g}", f"{z0:g} -> {z1:g}", f"{t['map']['jerk']:.2f}",
                      f"{t['own']['jerk']:.2f}", f"{t['jerk_error_vs_own'] * 100:+.2f}",
                      "yes" if t["map"]["trusted"] else "no")
    console.print(table)
    console.print(f"wrote {out.path / 'report.md'}, {out.path / 'results.json'} and "
                  "workspace_map.png", markup=False)
    return 0


def _simulate(args: argparse.Namespace) -> int:
    from .experiments import run_paper_axis, run_robot_cycle
    from .io import render_simulation_report, write_results, write_text
    from .io.catalog import load_scenario
    from .io.outputs import output_folder
    from .plotting import save_simulation_figures

    name = {"paper": "paper-axis"}.get(args.scenario, args.scenario)
    kind, scenario, file_seed = load_scenario(name, ("simulate-paper", "simulate-robot",
                                                     "workspace"))
    if args.seed is None:
        args.seed = file_seed
    # one folder per kind of scenario, taken from the scenario's content (its kind), never
    # its file name: a robot's path.png must not sit beside the paper's report, and a
    # robot scenario saved as paper-axis.toml is still a robot's
    output_kind = "simulate " + {"simulate-paper": "paper-axis", "simulate-robot": "robot",
                                 "workspace": "workspace"}[kind]
    if kind == "workspace":
        return _simulate_workspace(args, scenario, output_kind)
    console, progress_console = _consoles(args)
    with output_folder(args.out, output_kind, force=args.force, command=args.command_line) as out, \
            progress_console.status(f"simulating the {args.scenario} scenario"):
        run = (run_robot_cycle if kind == "simulate-robot" else run_paper_axis)(
            scenario, seed=args.seed)
        summary = run.summary()
        for figure in save_simulation_figures(run, out.path):
            out.file(figure.name)
        write_results(out.file("results.json"), summary)
        write_text(out.file("report.md"), render_simulation_report(summary))
    if args.json:
        _print_json(summary)
        return 0
    from rich.markdown import Markdown

    console.print(Markdown(render_simulation_report(summary).split("\n## Moves")[0]))
    console.print(f"wrote {out.path / 'report.md'}, {out.path / 'results.json'} and the "
                  "figures", markup=False)
    return 0


def _shaper(args: argparse.Namespace) -> int:
    from rich.table import Table

    from .io.outputs import output_folder
    from .plotting import save_shaper_figure
    from .trajectory import design_shaper, insensitivity

    shaper = design_shaper(args.kind, args.freq, args.damping, args.tolerance)
    width = insensitivity(shaper, args.freq, args.damping)
    with output_folder(args.out, "shaper", force=args.force, command=args.command_line) as out:
        target = save_shaper_figure(shaper, args.freq, args.damping,
                                    out.file(f"shaper_{shaper.name}.png"))
    if args.json:
        _print_json({"shaper": shaper.name, "frequency_hz": args.freq,
                     "damping": args.damping, "tolerance": args.tolerance,
                     "times_s": list(map(float, shaper.times)),
                     "amplitudes": list(map(float, shaper.amplitudes)),
                     "duration_s": float(shaper.duration),
                     "insensitivity_5pct": float(width), "figure": str(target)})
        return 0
    console, _ = _consoles(args)
    table = Table(title=f"{shaper.name} shaper, {args.freq:g} Hz, damping {args.damping:g}")
    for column in ("impulse", "time [s]", "amplitude [-]"):
        table.add_column(_label(column), justify="right")
    for i, (t, a) in enumerate(zip(shaper.times, shaper.amplitudes)):
        table.add_row(str(i + 1), f"{t:.6f}", f"{a:.6f}")
    console.print(table)
    console.print(f"duration {shaper.duration:.6f} s; 5 % insensitivity "
                  f"{width:.3f} of the frequency")
    console.print(f"wrote {target}", markup=False)
    return 0


def _read_and_identify(args: argparse.Namespace):
    """The files of ``args.logs`` read by the one vibration reader, their spectra averaged
    and the modes fitted: (fit, spectrum, records, notes)."""
    return _identify(args, _read_records(args, args.logs))


def _read_records(args: argparse.Namespace, paths):
    """``paths`` read by the one vibration reader with the command's reading options."""
    from .io.logs import LogSchema, builtin_schema
    from .io.vibration import read_vibrations

    schema = None
    if args.schema:
        schema = (LogSchema.from_file(args.schema) if Path(args.schema).suffix == ".json"
                  else builtin_schema(args.schema))
    return read_vibrations(paths, axis=args.axis, period=args.period, column=args.column,
                           input_column=args.input_column, use_input=not args.no_input,
                           schema=schema, scale=args.scale)


def _sweep_input(args: argparse.Namespace, records):
    """The known test input divided out of ``records``' PSD (None: read as is).
    ``--sweep-input auto`` (the default) takes Klipper's ``TEST_RESONANCES`` sweep for
    Klipper's files (they are its records: a raw file, a resonance table or a
    ``calibration_data`` table, all of a sweep) and none for any other record."""
    choice = getattr(args, "sweep_input", "none")
    if choice == "auto":
        choice = "klipper" if records and all(r.motion_driven and r.excitation is None
                                              for r in records) else "none"
    if choice == "none":
        return None
    from .analysis.excitation import SweepInput

    low, high = args.sweep_band
    return SweepInput(accel_per_hz=args.accel_per_hz * 1e-3, hz_per_sec=args.hz_per_sec,
                      min_freq=low, max_freq=high)


def _measured_psd(records, spec):
    """The records' PSD as measured (the sweep's input not divided out), on the bins the
    fit used: what Klipper's measure and scan read."""
    from .analysis.modes import average_spectra, estimate_spectrum

    if records[0].spectrum is not None:
        return average_spectra([r.spectrum for r in records])
    # on the fit's one period, as identify_records reads them (files whose timestamps
    # jitter estimate periods a few 1e-9 apart, and their bins would not average)
    return average_spectra([estimate_spectrum(r.signal, spec.period, None, spec.segment_length,
                                              r.source) for r in records])


def _default_band(args: argparse.Namespace, records, notes: list[str]):
    """The band modes are looked for in, where the user gave none: the sweep's for
    Klipper's files with the sweep divided out (identify_records cuts it), Klipper's own
    analysis band (5-200 Hz) for those read as white, a printer's modes lie there and above
    it its accelerometer's noise and the motors' harmonics would be read as "modes"; the
    record's own default (32 / its length to 0.8 of Nyquist, below the anti-alias
    filter's roll-off) otherwise; never above ``--sensor-bandwidth``, the accelerometer's
    own -3 dB roll-off. Each choice is stated in ``notes``."""
    from .analysis.resonance import default_band
    from .calibration.klipper_rule import MAX_FREQUENCY, MIN_FREQUENCY

    f_min, f_max = args.fmin, args.fmax
    top_default = (default_band(records[0].signal.size, records[0].period)[1]
                   if records[0].period is not None else math.inf)
    swept = _sweep_input(args, records) is not None  # then the sweep's band is used
    if all(r.motion_driven for r in records) and (f_min is None or f_max is None) \
            and not swept:
        f_min = MIN_FREQUENCY if f_min is None else f_min
        f_max = MAX_FREQUENCY if f_max is None else f_max
        notes.append(f"band {f_min:g}-{f_max:g} Hz: Klipper's own analysis band (--fmin, "
                     "--fmax change it)")
    elif f_max is None and records[0].period is not None and records[0].excitation is None \
            and not swept:
        notes.append(f"band up to {top_default:g} Hz: 0.8 of the Nyquist "
                     "frequency, below the anti-alias filter's roll-off (--fmax changes it)")
    bandwidth = getattr(args, "sensor_bandwidth", None)
    if bandwidth is not None:
        if not (math.isfinite(bandwidth) and bandwidth > 0):
            from .analysis.modes import ResonanceError

            raise ResonanceError("--sensor-bandwidth", bandwidth,
                                 "must be the accelerometer's -3 dB bandwidth in Hz, > 0")
        if bandwidth < (f_max if f_max is not None else top_default):
            f_max = bandwidth
            notes.append(f"band up to {bandwidth:g} Hz: the accelerometer's roll-off "
                         "(--sensor-bandwidth); above it the sensor, not the axis, shapes "
                         "the spectrum")
    return f_min, f_max


def _identify(args: argparse.Namespace, records):
    """The records' spectra averaged and the modes fitted: (fit, spectrum, records, notes)."""
    kind = args.model or ("transmissibility" if all(r.motion_driven for r in records)
                          else "accelerance")
    notes = list(dict.fromkeys(note for r in records for note in r.notes))  # parts repeat
    notes.append(f"modal model: {kind}" + ("" if args.model else
                 " (motion-driven Klipper sweep)" if kind == "transmissibility" else
                 " (force-driven or broadband; --model changes it)"))
    f_min, f_max = _default_band(args, records, notes)
    sweep = _sweep_input(args, records)
    if sweep is not None:
        notes.append(sweep.describe() + ("" if getattr(args, "sweep_input", "none") != "auto"
                     else "; by default for Klipper's files, as TEST_RESONANCES drives "
                     "them (--sweep-band as swept, e.g. a raised max_freq; --sweep-input "
                     "none reads the PSD as if the input were white)"))
    elif all(r.motion_driven for r in records):
        notes.append("the sweep's input is taken as white, as --sweep-input none asks "
                     "(its f^2 tilt is left in the spectrum)")
    if records[0].spectrum is None:
        with_input = [r.excitation is not None for r in records]
        if all(with_input):
            notes.append("FRF: " + ("H2 = S_yy / S_yu (unbiased by noise on the measured "
                                    "input)" if getattr(args, "frf_estimator", "h1") == "h2"
                                    else "H1 = S_uy / S_uu (unbiased by noise on the "
                                    "acceleration; --frf-estimator h2 for noise on the input)"))
        if any(with_input) and not all(with_input):
            from .io.vibration import VibrationFormatError

            raise VibrationFormatError("logs", [r.source for r in records],
                                       "some have an input and some not: an FRF and a PSD "
                                       "cannot be averaged (--no-input ignores the inputs)")
    fit, spec = _fit(args, records, kind, f_min, f_max, sweep)
    if sweep is None and all(r.motion_driven for r in records):
        notes.extend(_tilt_check(args, records, fit, kind, f_min, f_max))
    if len(records) > 1:
        notes.append(f"{len(records)} files averaged")
    return fit, spec, records, notes


def _fit(args: argparse.Namespace, records, kind: str, f_min, f_max, sweep):
    """The records' modes: a spectrum table's averaged and fitted, time records through
    :func:`identify_records`; with ``sweep``, its input divided out. (fit, spectrum)."""
    from .analysis.modes import average_spectra, identify_modes
    from .analysis.resonance import identify_records

    if records[0].spectrum is not None:
        spec = average_spectra([r.spectrum for r in records])
        if sweep is not None:
            spec = sweep.divide(spec)
        fit = identify_modes(spec, f_min=f_min, f_max=f_max, n_modes=args.modes, kind=kind)
        return (fit if sweep is None else sweep.checked(fit)), spec
    return identify_records([r.signal for r in records], records[0].period,
                            [r.excitation for r in records], f_min=f_min, f_max=f_max,
                            n_modes=args.modes, kind=kind,
                            estimator=getattr(args, "frf_estimator", "h1"),
                            sources=[r.source for r in records], sweep=sweep)


def _tilt_check(args: argparse.Namespace, records, white, kind: str, f_min, f_max
                ) -> list[str]:
    """Klipper's files read as white: the same records with the sweep's f^2 tilt divided
    out (Klipper's default sweep over the band read), and a note for every mode that
    moves by more than 3 of its standard deviations and 1 % (read as white, the tilt can
    misplace the lowest mode: BENCHMARKS.md). Only a check: the reading stays as it is."""
    from .analysis.excitation import SweepInput
    from .analysis.modes import ResonanceError

    low, high = white.band
    try:
        divided, _ = _fit(args, records, kind, f_min, f_max,
                          SweepInput(min_freq=low, max_freq=high))
    except ResonanceError as error:
        return [f"check: with the sweep's tilt divided out no mode was read ({error}); "
                "read as white, the modes above may be the tilt's"]
    moved = []
    for mode in white.modes:
        near = min(divided.modes, key=lambda m: abs(m.frequency - mode.frequency))
        if abs(near.frequency - mode.frequency) > 3 * max(mode.frequency_std,
                                                          near.frequency_std) \
                + 0.01 * mode.frequency:
            moved.append(f"{mode.frequency:.4g} +- {mode.frequency_std:.2g} Hz reads "
                         f"{near.frequency:.4g} +- {near.frequency_std:.2g} Hz")
    if not moved:
        return []
    return ["check: with the sweep's f^2 tilt divided out (Klipper's test input over "
            f"{low:g}-{high:g} Hz) the modes move: " + "; ".join(moved) + ". Read as white, "
            "the tilt misplaces them; if the file is a TEST_RESONANCES sweep, run again without "
            "--sweep-input none (the default divides the sweep out; --sweep-band as it was "
            "swept)"]


def _loop(args: argparse.Namespace) -> int:
    """``cmmsd loop``: the loops of one axis (options or a session) with their margins,
    Bode, Nyquist and step figures."""
    from rich.table import Table

    from .control.baselines import MarginRule
    from .control.loop_study import study_loops
    from .boundary import ArgumentError
    from .io.atomic import write_text
    from .io.outputs import output_folder
    from .io.results import json_text
    from .model import Actuator, Chain
    from .io.report import gains_text
    from .plotting import save_loop_figures

    source = "the options"
    masses, stiffness, damping, bandwidth = args.masses, args.stiffness, args.damping, \
        None if args.bandwidth_hz is None else 2 * math.pi * args.bandwidth_hz
    estimated = args.estimated_masses
    if args.session is not None:
        from .sessions import open_session

        session = open_session(args.session, read_only=True)
        settings = session.settings
        applied = session.applied or {}
        if not settings.stiffnesses:
            raise ArgumentError("--session", args.session, "must be a session that knows its "
                                "springs (created with --stiffness): a loop needs the plant")
        learned = applied.get("masses") or list(session.estimator.state.mean[:settings.n_masses])
        masses = masses or [float(m) for m in learned]
        estimated = estimated or [float(m) for m in learned]
        stiffness = stiffness or list(settings.stiffnesses)
        damping = damping or list(settings.dampings or [0.0] * len(settings.stiffnesses))
        bandwidth = bandwidth or settings.bandwidth
        source = (f"session {args.session} (its applied masses {', '.join(f'{m:.4g}' for m in learned)}"
                  " kg as the plant and for AF, its springs and bandwidth)")
    if not masses:
        raise ArgumentError("--masses", None, "give the chain's masses [kg] (or --session)")
    bandwidth = 2 * math.pi * 10.0 if bandwidth is None else bandwidth
    n = len(masses)
    stiffness = list(stiffness or [])
    if len(stiffness) != n - 1:
        raise ArgumentError("--stiffness", stiffness, f"must give {n - 1} spring stiffnesses "
                            f"[N/m] for {n} masses")
    damping = list(damping) if damping else [0.0] * (n - 1)
    if len(damping) != n - 1:
        raise ArgumentError("--damping", damping, f"must give {n - 1} damper values [N s/m]")
    chain = Chain(tuple(masses), tuple(stiffness), tuple(damping))
    drive = Actuator.realistic() if args.drive == "realistic" else Actuator()
    study = study_loops(chain, tuple(estimated or masses), bandwidth, args.period, drive,
                        MarginRule(), args.viscous, cascades=not args.no_cascades)
    summary = study.summary()
    summary["source"] = source
    summary["drive_name"] = args.drive
    with output_folder(args.out, "loop", force=args.force, command=args.command_line) as out:
        figures = save_loop_figures(study, out.path)
        for path in figures.values():
            out.file(path.name)
        summary["figures"] = {k: str(v) for k, v in figures.items()}
        summary["state_space"] = str(_write_loop_mat(study, out.file("loops.mat"),
                                                     args.viscous))
        write_text(out.file("loop.json"), json_text(summary))
        write_text(out.file("report.md"), _loop_report(summary))
    if args.json:
        _print_json(summary)
        return 0
    console, _ = _consoles(args)
    plant = summary["plant"]
    console.print(_label(f"plant from {source}: masses {plant['masses_kg']} kg, springs "
                         f"{plant['stiffnesses_n_per_m']} N/m, modes "
                         + ", ".join(f"{f:.4g}" for f in plant["modes_hz"]) + " Hz; "
                         f"sampled every {args.period:g} s on the {args.drive} drive"))
    table = Table(title="Loops (margins: PM, GM at the least over the loop's crossings)")
    for column in ("controller", "loop", "crossover [Hz]", "PM [deg]", "GM [dB]",
                   "modulus margin [-]", "delay margin [ms]", "spectral radius [-]"):
        table.add_column(_label(column), justify="right", overflow="fold")
    for name, c in summary["controllers"].items():
        for loop, m in c["loops"].items():
            table.add_row(name, loop, *_margin_cells(m))
    console.print(table)
    for name, c in summary["controllers"].items():
        if not c["stable"]:
            console.print(f"[red]{name} is UNSTABLE[/red] on this plant and drive: spectral "
                          f"radius {c['loops']['force']['spectral_radius']:.6f} >= 1 (its step "
                          "below is a diverging transient)")
    for name, c in summary["controllers"].items():
        st = c["step"]
        console.print(_label(f"{name}: {gains_text(c['gains'])}; step: rise "
                             f"{_fmt(1e3 * st['rise_time_s'], '.0f')} ms, overshoot "
                             f"{st['overshoot_pct']:.1f} %, 2 % settling "
                             f"{_fmt(1e3 * st['settling_time_s'], '.0f')} ms"))
    for path in [*figures.values(), out.path / "loop.json", out.path / "report.md"]:
        console.print(f"wrote {path}", markup=False)
    return 0


def _write_loop_mat(study, target, viscous: float):
    """Every loop's sampled system and the plant with its drive as MATLAB variables
    (``<controller>_<loop>_A``, ``_B``, ``_C``, ``_D``, ``_Ts``; ``plant_*``: input the
    force command, outputs the encoder and the accelerometers), for
    ``ss(A, B, C, D, Ts)`` in MATLAB or Simulink; written atomically."""
    import numpy as np
    import scipy.io

    from .control.loops import plant_with_drive
    from .io.atomic import atomic_path

    variables = {}

    def put(name, system):
        for part in ("a", "b", "c", "d"):
            variables[f"{name}_{part.upper()}"] = np.asarray(getattr(system, part))
        variables[f"{name}_Ts"] = np.array([[system.period]])

    put("plant", plant_with_drive(study.chain, study.period, study.actuator, viscous))
    for curve in study.curves:
        put(f"{curve.controller}_{curve.loop}".replace("-", "_"), curve.system)
    with atomic_path(target) as temporary:
        scipy.io.savemat(temporary, variables, appendmat=False, do_compression=True,
                         oned_as="column")
    return target


def _fmt(value, spec: str) -> str:
    return "-" if value is None or not math.isfinite(value) else format(value, spec)


def _margin_cells(m: dict) -> list[str]:
    """A loop's margins (``LoopMargins.summary()``) as the cells of the console table and
    the report: crossover, PM, GM, modulus margin, delay margin [ms], spectral radius."""
    delay = m["delay_margin_s"]
    return [_fmt(m["crossover_hz"], ".4g"), _fmt(m["phase_margin_deg"], ".1f"),
            _fmt(m["gain_margin_db"], ".1f"), f"{m['modulus_margin']:.3f}",
            _fmt(None if delay is None else 1e3 * delay, ".2f"), f"{m['spectral_radius']:.5f}"]


def _loop_report(summary: dict) -> str:
    from .io.report import gains_text

    plant = summary["plant"]
    lines = ["# Loops of the axis", "",
             f"Plant from {summary['source']}: masses {plant['masses_kg']} kg, springs "
             f"{plant['stiffnesses_n_per_m']} N/m, dampers {plant['dampings_n_s_per_m']} "
             f"N s/m; modes {', '.join(f'{f:.4g}' for f in plant['modes_hz'])} Hz. Sampled "
             f"every {summary['period_s']:g} s on the {summary['drive_name']} drive. The "
             f"cascades are tuned by the rule: {summary['margin_rule']}.", "",
             "| controller | loop | crossover [Hz] | PM [deg] | GM [dB] | modulus margin [-] "
             "| delay margin [ms] | spectral radius [-] |", "|---|---|---|---|---|---|---|---|"]
    for name, c in summary["controllers"].items():
        for loop, m in c["loops"].items():
            lines.append(f"| {name} | {loop} | " + " | ".join(_margin_cells(m)) + " |")
    lines += [""] + [f"**{name} is UNSTABLE** on this plant and drive: spectral radius "
                     f"{c['loops']['force']['spectral_radius']:.6f} >= 1 (the closed sampled "
                     "loop, linear part)." for name, c in summary["controllers"].items()
                     if not c["stable"]]
    lines += ["", "| controller | gains | step rise [ms] | overshoot [%] | 2 % settling [ms] |",
              "|---|---|---|---|---|"]
    for name, c in summary["controllers"].items():
        st = c["step"]
        lines.append(f"| {name} | {gains_text(c['gains'])} | {_fmt(1e3 * st['rise_time_s'], '.0f')}"
                     f" | {st['overshoot_pct']:.2f} | {_fmt(1e3 * st['settling_time_s'], '.0f')} |")
    lines += ["", "The step is a 1 mm move at 1000 m/s^2 (over within 2 ms), simulated "
              "frictionless and noiseless on the drive: rise 10-90 %, overshoot and 2 % "
              "settling of the motor, as MATLAB's stepinfo.", "",
              "![Bode](bode.png)", "", "![Nyquist](nyquist.png)", "", "![step](step.png)", ""]
    return "\n".join(lines)


def _schema_show(args: argparse.Namespace) -> int:
    """Print a built-in log schema, or the schema of cmmsd's own CSV logs, as JSON."""
    import json

    from .io.bounded import read_text
    from .io.export_files import log_schema_document
    from .io.logs import LogFormatError

    if args.name == "cmmsd-csv":
        document = log_schema_document(args.masses, args.period)
    else:
        path = Path(__file__).parent / "io" / "schemas" / f"{args.name}.json"
        if not path.is_file():
            available = sorted(p.stem for p in path.parent.glob("*.json")) + ["cmmsd-csv"]
            raise LogFormatError("schema", args.name, f"is not a built-in schema {available}")
        document = json.loads(read_text(path, "schema"))
    print(json.dumps(document, indent=2))
    return 0


def _schema_check(args: argparse.Namespace) -> int:
    """Check a schema (a file or a built-in name) and, given logs, read each with it."""
    import numpy as np

    from .io.logs import LogSchema, builtin_schema, read_log

    schema = (LogSchema.from_file(args.schema) if Path(args.schema).suffix == ".json"
              else builtin_schema(args.schema))
    report = {"schema": args.schema, "signals": {
        k: {"column": v.name, "scale": v.scale, "scale_by": v.scale_by}
        for k, v in schema.signals.items()},
        "period_s": schema.period, "time": schema.time, "logs": []}
    units = {"encoder": "m", "force": "N", "reference": "m"}
    for log in args.logs:
        trial = read_log(log, schema)
        signals = {"encoder": trial.encoder, "force": trial.force_measured,
                   "reference": trial.reference_position,
                   **{f"accelerometer_{i + 2}": trial.accelerometers[:, i]
                      for i in range(trial.accelerometers.shape[1])}}
        report["logs"].append({
            "log": str(log), "samples": int(trial.encoder.size), "period_s": trial.period,
            "duration_s": trial.encoder.size * trial.period,
            "signals": {k: {"min": float(np.min(v)), "max": float(np.max(v)),
                            "unit": units.get(k, "m/s^2")}
                        for k, v in signals.items() if v is not None and np.size(v)}})
    if args.json:
        _print_json(report)
        return 0
    console, _ = _consoles(args)
    console.print(_label(f"schema {args.schema}: valid; " + ", ".join(
        f"{k} <- {v['column']}" + (f" x {v['scale']:g}" if v["scale"] != 1 else "")
        + (f" x {v['scale_by']}" if v["scale_by"] else "")
        for k, v in report["signals"].items())
        + (f"; period {schema.period:g} s" if schema.period else "")
        + (f"; time column {schema.time}" if schema.time else "")))
    for entry in report["logs"]:
        console.print(_label(f"{entry['log']}: {entry['samples']} samples every "
                             f"{entry['period_s']:g} s ({entry['duration_s']:.3g} s): " + "; ".join(
                                 f"{k} {v['min']:.4g} .. {v['max']:.4g} {v['unit']}"
                                 for k, v in entry["signals"].items())))
    return 0


def _resonance(args: argparse.Namespace) -> int:
    from rich.table import Table

    from .io.outputs import output_folder
    from .plotting import save_spectrum_figure

    fit, spec, records, notes = _read_and_identify(args)
    stem = Path(records[0].source).stem
    with output_folder(args.out, "resonance", force=args.force, command=args.command_line) as out:
        # PSD and FRF of one log are two figures: the second must not replace the first
        target = save_spectrum_figure(spec, fit.modes, out.file(f"spectrum_{stem}_{spec.kind}.png"),
                                      f_max=fit.band[1])
    if args.json:
        _print_json({"logs": [r.source for r in records], "kind": spec.kind,
                     "model": fit.kind, "band_hz": list(fit.band), "notes": notes,
                     "bin_width_hz": spec.bin_width, "averages": spec.averages,
                     "figure": str(target), "modes": [m.to_dict() for m in fit.modes]})
        return 0
    console, _ = _consoles(args)
    for note in notes:
        console.print(f"note: {note}", markup=False)
    table = Table(title=f"Resonances of {', '.join(Path(r.source).name for r in records)} "
                        f"({'FRF' if spec.kind == 'frf' else 'PSD'}, bins of "
                        f"{spec.bin_width:.3g} Hz)")
    for column in ("frequency [Hz]", "+- [Hz]", "damping ratio [-]", "+- [-]",
                   "half-power damping [-]", "damping note"):
        table.add_column(_label(column), justify="right")
    for mode in fit.modes:
        table.add_row(f"{mode.frequency:.5g}", f"{mode.frequency_std:.2g}",
                      "-" if mode.damping is None else f"{mode.damping:.4f}",
                      "-" if mode.damping_std is None else f"{mode.damping_std:.2g}",
                      "-" if mode.half_power_damping is None else f"{mode.half_power_damping:.4f}",
                      ("resolved" + (" (time domain)" if mode.damping_source.startswith(
                          "time domain") else "")) if mode.damping is not None else
                      f"unresolved (<= {mode.damping_bound:.3g})")
    console.print(table)
    for mode in fit.modes:
        if mode.damping is None:
            console.print(f"{mode.frequency:.5g} Hz: damping unresolved: {mode.damping_reason}",
                          markup=False)
    console.print(f"wrote {target}", markup=False)
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    import numpy as np

    from .calibration import CalibrationError, robustness
    from .io.calibration_files import write_calibration, write_klipper_config
    from .io.outputs import output_folder
    from .plotting import save_calibration_figure, save_pareto_figure, save_robustness_figure

    if args.verify is not None:
        return _verify_shaping(args)
    if not args.logs:
        raise CalibrationError("logs", [], "give at least one file (or --verify BEFORE AFTER "
                               "--shaper FILE to check a shaper)")
    if not (math.isfinite(args.vibration_tolerance) and 0.0 < args.vibration_tolerance < 100.0):
        raise CalibrationError("--vibration-tolerance", args.vibration_tolerance,
                               "must be a percentage in (0, 100)")
    if args.max_smoothing is not None and not (math.isfinite(args.max_smoothing)
                                               and 0.0 < args.max_smoothing < 1000.0):
        raise CalibrationError("--max-smoothing", args.max_smoothing,
                               "must be Klipper's smoothing in mm, in (0, 1000)")
    groups = _axis_groups(args)
    several = len(groups) > 1
    per_axis, results = {}, []
    for axis, group in groups.items():
        result, fit, notes = _calibrate_axis(args, group)
        if several:
            notes.append(f"axis {axis}: one of {len(groups)} axes calibrated together "
                         f"({', '.join(groups)}); klipper.cfg holds them all")
        per_axis[axis] = result
        results.append((axis, group, result, fit, notes))
    with output_folder(args.out, "calibration", force=args.force,
                       command=args.command_line) as out:
        written = {}
        for axis, group, result, fit, notes in results:
            suffix = f"_{axis}" if several else ""
            errors = np.linspace(-0.3, 0.3, 61)
            curves = robustness(result, errors)
            paths = write_calibration(out, result, [r.source for r in group], notes, axis,
                                      suffix=suffix, klipper=not several)
            paths["figure"] = save_calibration_figure(result, out.file(f"calibration{suffix}.png"))
            paths["robustness"] = save_robustness_figure(result, errors, curves,
                                                         out.file(f"robustness{suffix}.png"))
            paths["pareto"] = save_pareto_figure(result, out.file(f"pareto{suffix}.png"))
            written[axis] = paths
        if several:
            klipper_path = write_klipper_config(out, per_axis)
            for paths in written.values():
                paths["klipper"] = klipper_path
    if args.json:
        from .io.calibration_files import calibration_summary

        summaries = {}
        for axis, group, result, fit, notes in results:
            summary = calibration_summary(result, [r.source for r in group], notes)
            summary["files"] = {k: str(v) for k, v in written[axis].items()}
            summaries[axis] = summary
        _print_json({"axes": summaries} if several else next(iter(summaries.values())))
        return 0
    console, _ = _consoles(args)
    for axis, group, result, fit, notes in results:
        if several:
            console.rule(f"axis {axis}")
        _print_calibration(console, result, fit, notes, written[axis])
    return 0


def _verify_shaping(args: argparse.Namespace) -> int:
    """``cmmsd calibrate --verify BEFORE AFTER --shaper FILE`` (cmmsd.calibration.verify)."""
    from .analysis.resonance import spectrum
    from .calibration import CalibrationError
    from .calibration.verify import shaping_power_gain, verify_shaping, after_on_before_grid
    from .io.atomic import write_text
    from .io.export_files import read_shaping
    from .io.outputs import output_folder
    from .io.results import json_text
    from .plotting import save_verification_figure

    if args.logs:
        raise CalibrationError("logs", args.logs, "give no files besides --verify BEFORE AFTER")
    if args.shaper is None:
        raise CalibrationError("--shaper", None, "--verify needs the shaping checked: the "
                               "shaper.toml cmmsd calibrate wrote")
    shaping = read_shaping(args.shaper)
    before_path, after_path = args.verify
    before_records = _read_records(args, [before_path])  # several: the parts between gaps
    after_records = _read_records(args, [after_path])
    after_record = after_records[0]
    fit, before, _, notes = _identify(args, before_records)
    if after_record.spectrum is not None:
        after = after_record.spectrum
    else:
        if after_record.period is None or before.period is None or \
                abs(after_record.period - before.period) > 1e-6 * before.period:
            raise CalibrationError("AFTER", after_path, "must be sampled like BEFORE "
                                   f"({before_path}) for their spectra to be compared")
        from .analysis.modes import average_spectra

        after = average_spectra([spectrum(r.signal, r.period, r.excitation,
                                          before.segment_length) for r in after_records])
    if _sweep_input(args, before_records) is not None and after.kind == "psd":
        after = _sweep_input(args, before_records).divide(after)  # like BEFORE: the ratio is unchanged
    if (after.kind != before.kind):
        raise CalibrationError("AFTER", after_path, f"is a {after.kind} where BEFORE is a "
                               f"{before.kind}: compare like with like")
    result = verify_shaping(before, after, fit, shaping.shaper, shaping.ramp_time,
                            args.verify_tolerance, label=(shaping.shaper.name
                                                          if shaping.shaper is not None
                                                          else f"jerk ramp {shaping.ramp_time:.6g} s")
                            + f" from {args.shaper}")
    gain = shaping_power_gain(before.frequencies, shaping.shaper, shaping.ramp_time)
    summary = {"schema": "cmmsd-shaper-check/1", "before": str(before_path),
               "after": str(after_path), "notes": notes, **result.to_dict(),
               "modes_of_before": [m.to_dict() for m in fit.modes]}
    out_folder = "shaper-check" if args.out == "calibration" else args.out
    lines = ["# Shaper check", "", f"Before (shaping off): {str(before_path)}; after "
             f"(shaping on): {str(after_path)}; shaping: {result.shaping}.", "",
             "Predicted: the before-test's power times |H(f)|^2 of the shaping, in each "
             "mode's half-power band; measured: the after-test's band power over the "
             "before-test's, less the after-test's noise floor (cmmsd.calibration.verify). "
             f"Agreement within {result.tolerance_db:g} dB is 'held'.", "",
             "| mode [Hz] | band [Hz] | measured [dB] | predicted [dB] | verdict |",
             "|---|---|---|---|---|"]
    for m in result.modes:
        lines.append(f"| {m.frequency:.4g} | {m.band[0]:.4g}-{m.band[1]:.4g} | "
                     f"{'<= ' if m.at_floor else ''}{m.measured_db:+.1f} | "
                     f"{m.predicted_db:+.1f} | {m.verdict} |")
    lines += ["", "The prediction " + ("held at every mode." if result.held else
              "did NOT hold: the shaper did not act where it was designed to (the mode "
              "moved, its damping differs, or the after-test was not shaped)."), ""]
    with output_folder(out_folder, "shaper-check", force=args.force,
                       command=args.command_line) as out:
        paths = {"json": out.file("verification.json"), "report": out.file("report.md")}
        write_text(paths["json"], json_text(summary))
        write_text(paths["report"], "\n".join(lines))
        paths["figure"] = save_verification_figure(before, after_on_before_grid(before, after), gain,
                                                   result, out.file("verification.png"))
    if args.json:
        summary["files"] = {k: str(v) for k, v in paths.items()}
        _print_json(summary)
        return 0
    console, _ = _consoles(args)
    for note in notes:
        console.print(f"note: {note}", markup=False)
    for line in lines[2:]:
        console.print(line, markup=False)
    for path in paths.values():
        console.print(f"wrote {path}", markup=False)
    return 0


def _axis_groups(args: argparse.Namespace) -> dict:
    """The files read and grouped by the axis they measured (one group when ``--axis``
    is given or all name one axis): never an average of two axes."""
    from .io.vibration import VibrationFormatError

    records = _read_records(args, args.logs)
    axes = {r.axis for r in records}
    if args.axis or len(axes) == 1:
        return {args.axis or next(iter(axes)): records}
    if None in axes:
        raise VibrationFormatError("logs", [r.source for r in records],
                                   "some files name their axis and some do not: give --axis "
                                   "for one axis, or calibrate them separately")
    return {axis: [r for r in records if r.axis == axis] for axis in sorted(axes)}


def _calibrate_axis(args: argparse.Namespace, records):
    """One axis's records identified and calibrated: (calibration, fit, notes)."""
    from .analysis.modes import average_spectra
    from .calibration import CalibrationSettings, ReferenceMove, calibrate

    fit, spec, records, notes = _identify(args, records)
    klipper_files = all(r.layout.startswith("klipper") for r in records)
    profile = args.profile or ("printer" if klipper_files else "machine")
    objective = args.objective or ("klipper" if profile == "printer" else "machine")
    notes.append(f"profile {profile}" + ("" if args.profile else
                 " (Klipper's files)" if klipper_files else " (not Klipper's files)")
                 + f"; objective {objective}" + ("" if args.objective else
                                                 " (the profile's; --objective changes it)"))
    settings = CalibrationSettings(
        damping_range=None if args.damping_range is None else tuple(args.damping_range),
        tolerance=args.tolerance, ei_definition=args.ei_definition, objective=objective,
        vibration_tolerance=args.vibration_tolerance / 100.0,
        measure=args.measure or ("klipper" if profile == "printer" else "cmmsd"),
        max_smoothing=None if args.max_smoothing is None else args.max_smoothing * 1e-3,
        reference=ReferenceMove(args.distance, args.acceleration))
    summed = [r.klipper_spectrum for r in records]
    klipper_spectrum = None
    if all(s is not None for s in summed):
        klipper_spectrum = average_spectra(summed)
        notes.append("Klipper's measure and scan read the tables' psd_xyz (the sum of the "
                     "three axes, as Klipper does)")
    else:
        notes.append("Klipper's measure and scan read the axis's own spectrum (Klipper "
                     "sums the accelerometer's three axes; cmmsd reads one)")
        if _sweep_input(args, records) is not None:
            klipper_spectrum = _measured_psd(records, spec)
            notes.append("Klipper's measure reads the PSD as measured, the sweep's input "
                         "not divided out (as Klipper does); cmmsd's reads the "
                         "transmissibility")
    return calibrate(spec, fit, settings, klipper_spectrum), fit, notes


def _print_calibration(console, result, fit, notes, paths) -> None:
    from rich.table import Table

    for note in notes:
        console.print(f"note: {note}", markup=False)
    modes = Table(title="Modes")
    for column in ("frequency [Hz]", "+- [Hz]", "damping [-]", "+- [-]"):
        modes.add_column(_label(column), justify="right")
    for m in fit.modes:
        modes.add_row(f"{m.frequency:.4g}", f"{m.frequency_std:.2g}",
                      f"unresolved (<= {m.damping_bound:.3g})" if m.damping is None
                      else f"{m.damping:.4f}", "-" if m.damping_std is None
                      else f"{m.damping_std:.2g}")
    console.print(modes)
    table = Table(title=f"Candidates (vibration at the worst damping of "
                        f"{result.damping_range[0]:.3g}-{result.damping_range[1]:.3g})")
    for column in ("candidate", "frequency [Hz]", "vibration left [%]",
                   "Klipper's vibration [%]", "duration [ms]", "smoothing [um]",
                   "Klipper's smoothing [mm]", "lost vs limit [ms]"):
        table.add_column(_label(column), justify="right")
    for c in sorted(result.candidates, key=lambda c: c.remaining_vibration):
        table.add_row(c.label + (" *" if c is result.recommended else ""), f"{c.frequency:.4g}",
                      f"{100 * c.remaining_vibration:.2f}", f"{100 * c.klipper_vibration:.2f}",
                      f"{1e3 * c.duration:.2f}", f"{1e6 * c.smoothing:.1f}",
                      f"{1e3 * c.klipper_smoothing:.3f}", f"{1e3 * c.time_lost:.2f}")
    console.print(table)
    console.print(f"recommended: {result.reason}", markup=False)
    for path in paths.values():
        console.print(f"wrote {path}", markup=False)


# cmmsd learn's options and the session settings they give (None: not given)
LEARN_OPTIONS = {"schema": "log_schema", "masses": "n_masses", "no_friction": "friction",
                 "prior_masses": "prior_masses", "bandwidth_hz": "bandwidth",
                 "a_max": "a_max", "stiffness": "stiffnesses", "damping": "dampings",
                 "drive": "drive"}


def _given_settings(args: argparse.Namespace) -> dict:
    """The settings the options given on the command line ask for (not the defaults)."""
    import math

    given = {}
    for option, setting in LEARN_OPTIONS.items():
        value = getattr(args, option)
        if value is None:
            continue
        if option == "bandwidth_hz" and not (math.isfinite(value) and value > 0):
            # refused in the unit the user typed, not as the rad/s it is stored in
            from .sessions import SessionError

            raise SessionError("--bandwidth-hz", value, "must be a finite frequency > 0 Hz")
        given[setting] = {"no_friction": lambda v: not v,
                          "bandwidth_hz": lambda v: 2 * math.pi * v,
                          "prior_masses": tuple, "stiffness": tuple,
                          "damping": tuple}.get(option, lambda v: v)(value)
    return given


def _option_of(setting: str) -> str:
    option = {v: k for k, v in LEARN_OPTIONS.items()}.get(setting)
    return f"--{option.replace('_', '-')}" if option else setting


def _requested_settings(args: argparse.Namespace, stored):
    """The settings this call asks for: a --settings file, or the stored settings (or
    the defaults, for a new session) with the options given."""
    import dataclasses

    from .sessions import SessionError, SessionSettings

    given = _given_settings(args)
    if args.settings is not None:
        if given:
            raise SessionError("--settings", args.settings, "cannot be combined with "
                               + ", ".join(_option_of(k) for k in given) + ": the file's "
                               "settings would silently override them; give one or the other")
        from .io.catalog import load_scenario

        settings = load_scenario(args.settings, ("learn",))[1]
        schema = Path(settings.log_schema)
        if schema.suffix == ".json" and not schema.is_absolute():
            # a schema file named in a settings file is where the settings file is (as
            # an export writes cmmsd_session.toml beside cmmsd_log_schema.json)
            settings = dataclasses.replace(
                settings, log_schema=str(Path(args.settings).parent / schema))
        return settings
    if stored is None:
        if "n_masses" in given and "prior_masses" not in given:
            given["prior_masses"] = (100.0,) * given["n_masses"]
        return SessionSettings(**given)
    if "log_schema" in given:
        given["schema_document"] = None  # copied again from the file given
    return dataclasses.replace(stored, **given)


def _differences(args: argparse.Namespace, stored) -> list[tuple[str, object, object]]:
    """(setting, stored, asked) for every setting this call asks differently of an
    existing session; a schema file is compared by its content."""
    from .sessions import read_schema_document

    if args.settings is not None:
        return stored.difference(_requested_settings(args, stored).with_schema_copied())
    current = stored.comparable()
    differences = []
    for setting, value in _given_settings(args).items():
        if setting == "log_schema" and str(value).endswith(".json"):
            value = read_schema_document(value)
        asked = list(value) if isinstance(value, tuple) else value
        if current.get(setting) != asked:
            differences.append((setting, current.get(setting), asked))
    return differences


def _session_plant(parameters: dict, settings, drive):
    """The plant a session's export is verified on (its self-test's vectors): the
    learned masses on the session's springs, ideal sensors, the drive; None where the
    session knows no springs for its N >= 2 masses."""
    from .model import Chain, MotorFriction
    from .sim import Sensors

    masses = (parameters.get("controller") or {}).get("masses") if isinstance(
        parameters, dict) else None
    if not masses or (len(masses) > 1 and not (settings.stiffnesses and settings.dampings)):
        return None
    chain = Chain(tuple(masses), tuple(settings.stiffnesses or ()),
                  tuple(settings.dampings or ()))
    return chain, MotorFriction(), Sensors.ideal(), drive


def _selftest_file(spec, plant, version: str) -> dict[str, str]:
    """``cmmsd_selftest.c`` for a C export (cmmsd.export.selftest), or nothing where
    there is no plant to record the vectors on (said in the notes)."""
    from .export.selftest import SOURCE, generate_selftest, reference_vectors

    if plant is None:
        return {}
    chain, friction, sensors, actuator = plant
    vectors = reference_vectors(spec, chain, friction=friction, sensors=sensors,
                                actuator=actuator)
    return {SOURCE: generate_selftest(spec, vectors, version)}


def _with_friction_feedforward(spec, parameters: dict, settings):
    """``spec`` with the session's learned friction fed forward (``--friction-ff``)."""
    import dataclasses

    from .control.friction_feedforward import FrictionFeedforward
    from .errors import ControlError
    from .export.spec import ExportError

    if not settings.friction:
        raise ExportError("--friction-ff", "given", "needs a session that learns friction "
                          "terms (this one was created with --no-friction)")
    learned = parameters.get("parameters") or {}
    try:
        ff = FrictionFeedforward.from_learned(learned)
    except ControlError as error:
        raise ExportError("--friction-ff", "the session's learned friction", str(error)) \
            from None
    line = (f"b = {ff.viscous!r} N s/m, c = {ff.coulomb!r} N, f_0 = {ff.offset!r} N: the "
            "session's estimate (its checksummed state), fed forward from the move's "
            "velocity in the acceleration feedback (not in the baselines)")
    return dataclasses.replace(spec, friction_feedforward=ff,
                               provenance=spec.provenance + (("friction feed-forward", line),))


def _export(args: argparse.Namespace) -> int:
    """cmmsd export: generated code of the learned controller, from a session folder or
    a scenario file."""
    import dataclasses
    import json
    import math
    import zlib

    from . import __version__
    from .export.c_code import generate_c
    from .export.documents import (SCHEMA_FILE, SETTINGS_FILE, export_document,
                                   session_settings, target_readme)
    from .export.spec import ExportError, export_from_paper_scenario, export_from_session
    from .export.st_code import generate_st
    from .io.export_files import (log_schema_document, read_session_for_export, read_shaping,
                                  write_export)

    source = Path(args.source)
    shaping = None if args.shaper is None else read_shaping(args.shaper)
    move_options = {"--distance": args.distance, "--v-max": args.v_max,
                    "--a-max": args.a_max, "--start": args.start}
    for name, value in move_options.items():
        if value is not None and not math.isfinite(value):
            raise ExportError(name, value, "must be finite")
    if source.is_dir():
        parameters, settings, period, anchor = read_session_for_export(source)
        missing = [name for name in ("--distance", "--v-max") if move_options[name] is None]
        if missing:
            raise ExportError(", ".join(missing), None, "a session holds no move: give the "
                              "move to export (--distance [m] and --v-max [m/s]; --a-max "
                              "defaults to the session's)")
        from .model import Actuator

        drive = Actuator() if args.drive == "ideal" else Actuator.realistic()
        if args.force_limit is None:
            raise ExportError("--force-limit", None, "is required for a session export: the "
                              "drive's force limit [N] (the code clips to it and its "
                              "cascades stop integrating there; a drive that clips outside "
                              "the code winds them up)")
        plant = _session_plant(parameters, settings, drive)
        spec = export_from_session(
            parameters, settings, period, source=f"session {source}",
            distance=args.distance, v_max=args.v_max, a_max=args.a_max,
            start=args.start or 0.0, force_limit=args.force_limit,
            drive=drive, precision=args.precision, cascades=not args.no_cascades,
            version=__version__, shaping=shaping, anchor=anchor, unchecked=args.unchecked)
        if args.friction_ff:
            spec = _with_friction_feedforward(spec, parameters, settings)
    else:
        from .io.catalog import load_scenario

        kind, scenario, _ = load_scenario(source, ("reproduce", "simulate-paper",
                                                   "simulate-robot", "workspace", "learn",
                                                   "sweep"))
        if kind not in ("reproduce", "simulate-paper"):
            raise ExportError("SOURCE", f"{source} (kind {kind})", "has no single learned "
                              "controller to export: give a learning session folder, or a "
                              "scenario of kind reproduce or simulate-paper (the Section V "
                              "axis)")
        refused = [name for name, value in (("--force-limit", args.force_limit),
                                            ("--drive", args.drive)) if value is not None]
        if args.friction_ff:
            raise ExportError("--friction-ff", "given", "applies to a session, which learns "
                              "the friction; a scenario's export is its first guess, with "
                              "nothing learned yet")
        if refused:
            raise ExportError(", ".join(refused), "given", "apply to a session; a scenario "
                              "exports its own drive")

        changes = {field: value for field, value in (
            ("distance", args.distance), ("v_max", args.v_max), ("a_max", args.a_max))
            if value is not None}
        if changes:
            scenario = dataclasses.replace(scenario, **changes)
        if args.start:
            raise ExportError("--start", args.start, "applies to a session; a scenario's "
                              "move starts at 0")
        spec = export_from_paper_scenario(scenario, f"scenario {source}", args.precision,
                                          cascades=not args.no_cascades, shaping=shaping)
        plant = (scenario.chain, scenario.friction, scenario.sensors, scenario.drive)
    from .control import Supervision

    spec = dataclasses.replace(spec, prefix=args.prefix, supervision=Supervision(
        args.start_tolerance, args.hold_samples))
    from .export.parameter_block import af_block, cascade_block

    digest = parameters.get("state_sha256") if source.is_dir() else None
    blocks = {"cmmsd_af_params.bin": af_block(spec, digest)}
    blocks.update({f"cmmsd_cascade_{c.name.replace('-', '_')}_params.bin":
                   cascade_block(spec, c, digest) for c in spec.cascades})
    if args.params_only:
        files = dict(blocks)
    else:
        files = generate_c(spec, __version__) if args.target == "c" else generate_st(
            spec, __version__)
        files.update(blocks)
        if args.target == "c":
            files.update(_selftest_file(spec, plant, __version__))
            if "cmmsd_selftest.c" not in files:
                spec = dataclasses.replace(spec, notes=spec.notes + (
                    "no self-test (cmmsd_selftest.c): the session knows no springs for its "
                    "masses, so there is no plant to record the reference vectors on",))
        files[SCHEMA_FILE] = json.dumps(log_schema_document(spec.n_masses, spec.period),
                                        indent=1) + "\n"
        if not source.is_dir():  # a session starts from a scenario's export
            files[SETTINGS_FILE] = session_settings(scenario)
    document = export_document(spec, args.target, __version__)
    document["parameter_blocks"] = {
        name: {"bytes": len(data), "crc32": f"{zlib.crc32(data[:-4]):08x}",
               "layout": "cmmsd.export.parameter_block, version 2"}
        for name, data in blocks.items()}
    document["params_only"] = bool(args.params_only)
    files["export.json"] = json.dumps(document, indent=1) + "\n"
    if not args.params_only:
        files["README.md"] = target_readme(spec, args.target, __version__,
                                           settings_file=SETTINGS_FILE in files)
    out = write_export(args.out, files, command=args.command_line,
                       kind=f"export {args.target}" + (" params" if args.params_only else ""),
                       force=args.force)
    if args.json:
        _print_json({**document, "folder": str(out), "files": sorted(files)})
        return 0
    console, _ = _consoles(args)
    for note in spec.notes:
        console.print(f"note: {note}", markup=False)
    af = spec.acceleration_feedback
    console.print(f"exported {args.target.upper()} ({spec.precision}) of {spec.source}: "
                  f"acceleration feedback with masses {list(af.masses)} kg, "
                  f"{len(spec.cascades)} cascade baselines, the move "
                  f"{spec.move_description}", markup=False)
    console.print(f"wrote {out}/: {', '.join(sorted(files))}", markup=False)
    return 0


def _learn(args: argparse.Namespace) -> int:
    import contextlib


    from .io.locking import exclusive
    from .sessions import (SessionError, SettingsDifferError, accept_refused_change, describe,
                           has_state, ingest, open_session, reconfigure, write_parameters)

    if not args.logs and not args.reconfigure and not args.accept_change:
        raise SessionError("logs", "none", "give one or more trial logs (or --reconfigure "
                           "to change an existing session's settings, or --accept-change "
                           "to apply the change its last log was refused for)")
    if args.accept_change and (args.logs or args.reconfigure):
        raise SessionError("--accept-change", "with " + ("logs" if args.logs else
                                                         "--reconfigure"),
                           "takes nothing else: it applies the one change the session's "
                           "last log was refused for, so that no call accepts more than one "
                           "(learn the logs first, read the refusal, then run `cmmsd learn "
                           "SESSION --accept-change`)")
    folder = Path(args.session)
    existing = has_state(folder)
    if args.accept_change and not existing:
        raise SessionError("--accept-change", str(folder), "needs an existing session with a "
                           "refused change to accept")
    # an existing session is locked for the whole call; a new one is written (and its
    # folder made) by its first log, so a call that fails before leaves nothing behind
    with exclusive(folder, "session") if existing else contextlib.nullcontext():
        session = open_session(folder, None if existing else _requested_settings(args, None))
        changes = []
        if existing:
            differences = _differences(args, session.settings)
            if differences and not args.reconfigure:
                raise SettingsDifferError(folder, differences)
            if differences:
                from .sessions import RECONFIGURABLE

                fixed = [name for name, _, _ in differences if name not in RECONFIGURABLE]
                if fixed:
                    raise SessionError("--reconfigure", ", ".join(_option_of(n) for n in fixed),
                                       "cannot change on an existing session: they define "
                                       "what its learned state means; start a new session "
                                       "(another folder, or `cmmsd session reset`)")
                changes = reconfigure(session, _requested_settings(args, session.settings))
        elif args.reconfigure:
            raise SessionError("--reconfigure", str(folder), "needs an existing session; "
                               "a new one takes its settings from the options as given")
        results = []
        accepted = accept_refused_change(session) if args.accept_change else None
        for log in args.logs:
            added = ingest(session, log)
            results.append({"log": str(log), "ingested": bool(added),
                            "mismatch": session.history[-1].get("mismatch") if added else None})
        parameters = write_parameters(session)
        _write_learning_report(session)
    applied = session.applied
    refused = applied is not None and applied.get("refused")
    summary = describe(session)
    summary.update({"logs_this_call": results, "reconfigured": [
        {"setting": n, "from": str(a), "to": str(b)} for n, a, b in changes],
        "refused": refused or None, "parameters_file": str(parameters),
        "accepted_change": None if accepted is None else {
            k: accepted[k] for k in ("log", "masses", "anchor", "change", "accepted")},
        "mismatches": [r["mismatch"] for r in results if r["mismatch"]]})
    if args.json:
        _print_json(summary)
        return LEARN_REFUSED if refused else 0
    console, _ = _consoles(args)
    for warning in session.warnings:
        console.print(f"[yellow]warning:[/yellow] {_label(warning)}")
    for name, old, new in changes:
        console.print(f"reconfigured {name}: {old} -> {new}", markup=False)
    if accepted is not None:
        console.print(f"{'accepted' if accepted['accepted'] else 'could not accept'} the "
                      f"change of {accepted['log']}: masses "
                      f"{[round(m, 3) for m in accepted['anchor']]} -> "
                      f"{[round(m, 3) for m in accepted['masses']]} kg "
                      f"({accepted['change']:.1%} from the anchor" + (
                          ", now the new anchor)" if accepted["accepted"] else ")"),
                      markup=False)
    for result in results:
        console.print(f"{'ingested' if result['ingested'] else 'already ingested, skipped'}: "
                      f"{result['log']}", markup=False)
    for mismatch in summary["mismatches"]:
        console.print(f"[red]model mismatch:[/red] {_label(mismatch)}")
    _print_parameters(console, f"Session {args.session} ({len(session.history)} logs)",
                      summary)
    if applied is not None and "derivative_gain" in applied:
        jerk = "none" if applied.get("jerk") is None else f"{applied['jerk']:.3f} m/s^3"
        console.print(f"controller: k1 {applied['derivative_gain']:.6g} N s/m, "
                      f"k2 {applied['proportional_gain']:.6g} N/m; jerk {jerk}; "
                      f"stability: {applied.get('stability')}", markup=False)
    if refused:
        has_previous = "derivative_gain" in applied
        console.print("[red]refused:[/red] " + _label(f"{applied['refused']}; " + (
            "the controller above is the last one that passed" if has_previous else
            "no controller has passed yet: parameters.json holds none")))
    console.print(f"wrote {parameters} and {folder / 'report.md'}", markup=False)
    return LEARN_REFUSED if refused else 0


def _write_learning_report(session) -> None:
    from .io import write_text
    from .sessions import parameter_unit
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
    from .sessions.session import uncertainty_report

    uncertainty = uncertainty_report(session)
    lines += ["", f"Standard deviations: {uncertainty['method']}.", ""]
    lines += [f"- {name}: {session.estimator.state.as_dict()[name]:.4f} +- {std:.2g} "
              f"{parameter_unit(name)} (if residuals were independent: "
              f"{uncertainty['model_std'][name]:.2g})" for name, std in uncertainty["std"].items()]
    for pair in uncertainty["correlated"]:
        lines += [f"- **ill-conditioned**: {pair['note']}"]
    for entry in session.history:
        if entry.get("mismatch"):
            lines += [f"- **model mismatch** at {entry['log']}: {entry['mismatch']}"]
    lines += ["", "Each log against the logs before it: the force the estimate before it "
              "predicts (fit = 100 (1 - |y - y_predicted| / |y - mean y|), as MATLAB's "
              "`compare`), the log's own least squares, the own residual's autocorrelation "
              "at lags 1-20 outside the 99 % band of white noise (`resid`), and the check "
              "made.", "",
              "| log | predicted fit [%] | own fit [%] | prediction residual RMS [N] | "
              "lags outside 99 % | check |", "|---|---|---|---|---|---|"]
    for entry in session.history:
        told = entry.get("prediction")
        cells = (["-"] * 4 if not told else
                 [f"{told['fit_percent']:.2f}", f"{told['own_fit_percent']:.2f}",
                  f"{told['residual_rms_n']:.4g}",
                  f"{told['autocorrelation_lags_outside_99']} of "
                  f"{told['autocorrelation_lags']}"])
        check = entry.get("check") or "not recorded (a log of an older version)"
        lines.append(f"| {entry['log']} | " + " | ".join(cells) + f" | "
                     f"{'**MISMATCH**: ' if entry.get('mismatch') else ''}{check} |")
    lines += ["", "![convergence](convergence.png)", ""]
    save_convergence_figure(session.history, session.folder / "convergence.png")
    write_text(session.folder / "report.md", "\n".join(lines))


def _print_parameters(console, title: str, summary: dict) -> None:
    """The learned parameters with units, the std that is reported and the one that
    independent residuals would give, then what the std rests on and the pairs that
    only their combination determines."""
    from rich.table import Table

    table = Table(title=title)
    table.add_column("parameter")
    table.add_column("unit")
    for column in ("estimate", "std", "std if residuals independent"):
        table.add_column(column, justify="right")
    for row in summary["parameters"]:
        table.add_row(row["name"], row["unit"], f"{row['estimate']:.4f}", f"{row['std']:.2g}",
                      f"{row['model_std']:.2g}")
    console.print(table)
    uncertainty = summary["uncertainty"]
    console.print(f"std: {uncertainty['method']}", markup=False)
    for pair in uncertainty["correlated"]:
        console.print(f"[yellow]ill-conditioned:[/yellow] {_label(pair['note'])}")


def _session_show(args: argparse.Namespace) -> int:
    from rich.table import Table

    from .sessions import SessionError, describe, has_state, open_session

    if not has_state(args.session):
        raise SessionError("session", args.session, "holds no session (no state.json)")
    summary = describe(open_session(args.session, read_only=True))
    if args.json:
        _print_json(summary)
        return 0
    console, _ = _consoles(args)
    settings = Table(title=_label(f"Session {args.session}: settings (fixed at creation), "
                                  "in the units of the options"))
    settings.add_column("setting", overflow="fold")
    settings.add_column("value", justify="right", overflow="fold")
    for key, value in summary["settings"].items():
        label, shown = _setting_display(key, value)
        settings.add_row(_label(label), _label(shown))
    console.print(settings)
    _print_parameters(console, f"learned from {summary['logs']} logs", summary)
    console.print(_label(f"controller: {_controller_text(summary['controller'])}"))
    return 0


# a session's settings as the options that set them: the name, the unit the user typed,
# and how the stored SI value reads in it (the bandwidth is stored in rad/s, typed in Hz)
SETTING_DISPLAY = {
    "bandwidth": ("bandwidth [Hz] (--bandwidth-hz)", lambda v: v / (2 * math.pi)),
    "a_max": ("a_max [m/s^2] (--a-max)", None), "cutoff": ("cutoff [Hz]", None),
    "prior_masses": ("prior_masses [kg] (--prior-masses)", None),
    "prior_std": ("prior_std [kg]", None), "measurement_std": ("measurement_std [N]", None),
    "stiffnesses": ("stiffnesses [N/m] (--stiffness)", None),
    "dampings": ("dampings [N s/m] (--damping)", None),
    "curvature_std": ("curvature_std [kg per grid step^2]", None),
    "change_budget": ("change_budget [%]", lambda v: 100 * v),
    "n_masses": ("masses (--masses)", None),
}


def _setting_display(key: str, value) -> tuple[str, str]:
    label, convert = SETTING_DISPLAY.get(key, (key, None))
    if convert is not None and isinstance(value, (int, float)) and not isinstance(value, bool):
        value = convert(value)
    if isinstance(value, float):
        return label, f"{value:.6g}"
    if isinstance(value, (list, tuple)):
        return label, ", ".join(f"{v:.6g}" if isinstance(v, float) else str(v) for v in value) \
            or "-"
    return label, "-" if value is None else str(value)


def _controller_text(controller: dict | None) -> str:
    """The applied controller as an engineer reads it (not a Python dict)."""
    if not controller:
        return "none applied yet"
    parts = []
    if controller.get("masses"):
        parts.append("masses " + ", ".join(f"{m:.4g}" for m in controller["masses"]) + " kg")
    if "derivative_gain" in controller:
        parts.append(f"k1 = {controller['derivative_gain']:.6g} N s/m, k2 = "
                     f"{controller['proportional_gain']:.6g} N/m")
    if "jerk" in controller:
        parts.append("jerk " + ("none" if controller["jerk"] is None
                                else f"{controller['jerk']:.4g} m/s^3"))
    if controller.get("stability"):
        parts.append(f"stability: {controller['stability']}")
    if controller.get("refused"):
        parts.append(f"REFUSED the newest estimate: {controller['refused']}")
    return "; ".join(parts) or str(controller)


def _session_history(args: argparse.Namespace) -> int:
    from rich.table import Table

    from .sessions import SessionError, has_state, open_session

    if not has_state(args.session):
        raise SessionError("session", args.session, "holds no session (no state.json)")
    session = open_session(args.session, read_only=True)
    logs = [{"log": e["log"], "sha256": e["sha256"], "equations": e.get("equations"),
             "parameters": e["parameters"], "events": e.get("events", []),
             "mismatch": e.get("mismatch"), "check": e.get("check"),
             "prediction": e.get("prediction"),
             "accept_change": bool(e.get("accept_change"))}
            for e in session.history]
    if args.json:
        _print_json({"folder": args.session, "logs": logs, "journal": session.journal})
        return 0
    console, _ = _consoles(args)
    names = list(session.estimator.state.names)
    from .sessions import parameter_unit

    # every cell folds rather than being cut, so the table fits 80 columns without
    # hiding a log's name or a note
    table = Table(title=_label(f"Session {args.session}: logs in the order learned"))
    table.add_column("#", overflow="fold")
    table.add_column("log", overflow="fold")
    for name in names:
        table.add_column(_label(f"{name} [{parameter_unit(name)}]"), justify="right",
                         overflow="fold")
    table.add_column(_label("fit [%]"), justify="right", overflow="fold")
    table.add_column("notes", overflow="fold")
    for i, entry in enumerate(logs, 1):
        notes = (["MISMATCH" + ("" if args.verbose else " (--verbose)")]
                 if entry["mismatch"] else []) + (
            ["change accepted"] if entry["accept_change"] else [])
        told = entry["prediction"]
        table.add_row(str(i), _label(entry["log"]),
                      *[f"{entry['parameters'][n]:.4g}" for n in names],
                      "-" if not told else f"{told['fit_percent']:.1f}",
                      _label("; ".join(notes)))
    console.print(table)
    if args.verbose:
        for i, entry in enumerate(logs, 1):
            for what in ("check", "mismatch"):
                if entry[what]:
                    console.print(f"{i} {entry['log']} {what}: {entry[what]}", markup=False)
    for item in session.journal:
        console.print(f"{item['time']} {item['action']}: {item['detail']}", markup=False)
    return 0


def _session_reset(args: argparse.Namespace) -> int:
    from .sessions import reset_session

    archive = reset_session(args.session)
    print(f"set the session aside in {archive}; the next `cmmsd learn {args.session} ...` "
          "starts a new one with the options it is given")
    return 0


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


class Stopped(KeyboardInterrupt):
    """SIGTERM (as ``timeout``, CI or a scheduler send it), raised where Ctrl-C raises
    KeyboardInterrupt, so both stop a command the same way."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _raise_stopped(signum, frame) -> None:
    raise Stopped(signum)


def _sweep(args: argparse.Namespace) -> int:
    import json

    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                               TimeElapsedColumn, TimeRemainingColumn)
    from rich.table import Table

    from .io import render_sweep_report, write_text
    from .io.catalog import load_scenario
    from .io.outputs import output_folder
    from .plotting import save_sweep_figure
    from .sweep import ResultStore, run_sweep
    from .sweep.summary import columns_of, summarize

    _, sweep, _ = load_scenario(args.spec, ("sweep",))  # every point validated here
    console, progress_console = _consoles(args)
    # a sweep's folder is its own kind: a sweep into a simulate folder is refused; one
    # written before manifests existed is recognised by its parts
    with output_folder(args.out or f"sweep-{sweep.name}", f"sweep {sweep.name}",
                       force=args.force, command=args.command_line, accepts=("points", "results.parquet")) as out:
        try:
            with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                          TimeElapsedColumn(), TextColumn("eta"), TimeRemainingColumn(),
                          console=progress_console) as progress:
                task = progress.add_task(f"sweep {sweep.name}", total=None)

                def report(done: int, total: int) -> None:
                    progress.update(task, completed=done, total=total)

                outcome = run_sweep(sweep, out.path, scheduler=args.scheduler,
                                    workers=args.workers, progress=report)
        except KeyboardInterrupt as stop:
            signum = getattr(stop, "signum", signal.SIGINT)
            kept = len(ResultStore(out.path, sweep).done())
            command = args.command_line
            print(f"cmmsd: sweep stopped by {signal.Signals(signum).name}: {kept} of "
                  f"{len(sweep.points)} points are kept in {out.path}; run `{command}` again "
                  "to resume (finished points are not recomputed)", file=sys.stderr)
            return 128 + signum
        table = ResultStore(out.path, sweep).table()
        axes = list(sweep.axis_values)
        summary = summarize(columns_of(table), axes, list(sweep.spec.metrics), sweep.spec.holds)
        from .io.results import software_versions

        summary["software"] = software_versions()
        write_text(out.file("summary.json"), json.dumps(summary, indent=1) + "\n")
        write_text(out.file("report.md"), render_sweep_report(summary, sweep.name, sweep.digest))
        save_sweep_figure(summary, out.file("sweep.png"))
        out.file("results.parquet")
        out.file("points")
    if args.json:
        _print_json({"sweep": sweep.name, "computed": outcome.computed,
                     "done_before": outcome.skipped, "failed": outcome.failed,
                     "seconds": outcome.seconds, "warnings": list(outcome.warnings),
                     "summary": summary})
        return 0
    shown = Table(title=f"sweep {sweep.name}: {outcome.computed} computed, {outcome.skipped} "
                        f"done before, {outcome.failed} failed, {outcome.seconds:.1f} s")
    metrics = list(sweep.spec.metrics)[:4]
    from .sweep.summary import SIGNED, metric_unit

    def heading(m):
        name = f"mean |{m}|" if m in SIGNED else m
        return f"{name} [{metric_unit(m)}]" if metric_unit(m) else name

    shown.add_column(axes[0] if axes else "all")
    for m in metrics:
        shown.add_column(_label(heading(m)), justify="right")
    for row in (summary["axes"][axes[0]] if axes else []):
        shown.add_row(_label(str(row["value"])), *[
            "-" if not row[m]["n"] else
            f"{row[m]['mean_abs' if m in SIGNED else 'mean']:.4g}" for m in metrics])
    console.print(shown)
    for reason, count in summary.get("failure_reasons", {}).items():
        console.print(_label(f"failed: {count} point(s): {reason}"))
    for warning in outcome.warnings:
        progress_console.print(f"warning: {warning}", markup=False)
    console.print(f"wrote {out.path / 'results.parquet'}, summary.json, report.md and "
                  "sweep.png", markup=False)
    return 0


EXAMPLES = {
    "reproduce": ["cmmsd reproduce", "cmmsd reproduce --quick --out results-quick",
                  "cmmsd reproduce --drive ideal --seed 3 --out ideal --json > ideal.json"],
    "simulate": ["cmmsd simulate --scenario robot --out robot",
                 "cmmsd simulate --scenario paper --out paper",
                 "cmmsd scenario show robot > my.toml && cmmsd simulate --scenario my.toml"],
    "shaper": ["cmmsd shaper --kind zvd --freq 8.5 --damping 0.02",
               "cmmsd shaper --kind ei --freq 40 --tolerance 0.03 --json"],
    "resonance": ["cmmsd resonance arm.dat --period 0.01    # columns: input, acceleration",
                  "cmmsd resonance raw_data_x_*.csv          # Klipper's raw files, averaged",
                  "cmmsd resonance trial.csv --no-input      # cmmsd's export, PSD only"],
    "calibrate": ["cmmsd calibrate raw_data_x_*.csv --out cal-x",
                  "cmmsd calibrate calibration_data_y.csv --axis y --ei-definition klipper",
                  "cmmsd calibrate arm.dat --period 0.01 --distance 0.2 --acceleration 2"],
    "learn": ["cmmsd learn emps-session ../shared/data/emps/DATA_EMPS.mat",
              "cmmsd learn axis2 trial1.csv --schema my-schema.json --masses 2 "
              "--prior-masses 100 10 --stiffness 95000 --damping 80 --a-max 4",
              "cmmsd learn axis2 trial2.csv            # the stored settings are used",
              "cmmsd learn axis2 --reconfigure --bandwidth-hz 8   # recorded in the journal"],
    "export": ["cmmsd export axis2 --target c --out axis2-c --distance 0.9 --v-max 2 "
               "--force-limit 800",
               "cmmsd export axis2 --target st --out axis2-st --distance 0.9 --v-max 2 "
               "--force-limit 800",
               "cmmsd export paper-axis --target c --out paper-c --precision float"],
    "session": ["cmmsd session show axis2", "cmmsd session history axis2 --json",
                "cmmsd session reset axis2"],
    "sweep": ["cmmsd scenario show robustness > robustness.toml",
              "cmmsd sweep robustness.toml --workers 2",
              "cmmsd sweep robustness.toml --scheduler tcp://10.0.0.5:8786"],
    "schema": ["cmmsd schema show cmmsd-csv > my-schema.json",
               "cmmsd schema show emps",
               "cmmsd schema check my-schema.json trace.csv"],
    "loop": ["cmmsd loop --masses 200 40 --stiffness 95000 --bandwidth-hz 10",
             "cmmsd loop --masses 200 40 --stiffness 95000 --damping 80 --drive ideal --json",
             "cmmsd loop --session axis2 --out axis2-loops"],
    "scenario": ["cmmsd scenario list", "cmmsd scenario show paper-axis",
                 "cmmsd scenario check my.toml"],
}


def _command(commands, name: str, summary: str, description: str, epilog: str = ""):
    """A subcommand with a one-line help, a description and examples in its --help."""
    import textwrap

    examples = "examples:\n" + "\n".join(f"  {line}" for line in EXAMPLES.get(name, ()))
    return commands.add_parser(name, help=summary, description=textwrap.fill(description, 79),
                               epilog=(textwrap.fill(epilog, 79) + "\n\n" if epilog else "")
                               + examples,
                               formatter_class=argparse.RawDescriptionHelpFormatter)


VIBRATION_FORMATS = (
    "Files: Klipper's raw accelerometer CSV (#time,accel_x,accel_y,accel_z; mm/s^2 "
    "assumed) and PSD CSV (freq,psd_x,...; (mm/s^2)^2/Hz assumed), cmmsd's CSV export "
    "(t,encoder,force,accelerometer_k: an FRF over the force), a CSV with a time column "
    "(t, time, time_s or timestamp: the period is taken from it), a headerless table "
    "with --period (two columns are read as input, output, as DaISy lays them out), "
    ".mat/.h5 with --schema or --column and --period. Several files are averaged. "
    "--scale overrides the assumed unit.")


def _vibration_options(parser, logs_required: bool = True) -> None:
    parser.add_argument("logs", nargs="+" if logs_required else "*",
                        help="accelerometer records or PSD tables")
    parser.add_argument("--axis", choices=["x", "y", "z", "xyz"], default=None,
                        help="axis of Klipper's files (default: from Klipper's file name, "
                             "resonances_<axis>_, raw_data_<axis>_ or calibration_data_<axis>_,"
                             " or the name's one x/y/z token; refused where it names several)")
    parser.add_argument("--period", type=float, default=None,
                        help="sampling period [s] of a file without a time column")
    parser.add_argument("--column", default=None,
                        help="the acceleration column (name or 0-based index; in .mat/.h5 a "
                             "variable, or VARIABLE:INDEX for a channel of a matrix)")
    parser.add_argument("--input-column", default=None,
                        help="a measured input column (force, torque): gives an FRF")
    parser.add_argument("--no-input", action="store_true",
                        help="ignore a file's input: the PSD of the acceleration alone")
    parser.add_argument("--schema", default=None,
                        help="a cmmsd log schema (built-in name or .json) for .mat/.h5 logs")
    parser.add_argument("--scale", type=float, default=None,
                        help="factor from the file's acceleration unit to m/s^2 (overrides "
                             "the layout's assumption)")
    parser.add_argument("--fmin", type=float, default=None,
                        help="lowest frequency [Hz] (default: the sweep's for Klipper's files, "
                             "5 read as white; else 32 / the record's length)")
    parser.add_argument("--fmax", type=float, default=None,
                        help="highest frequency [Hz] (default: the sweep's for Klipper's "
                             "files, 200 read as white, Klipper's own analysis band; else 0.8 "
                             "of Nyquist, or the top of the input's band for an FRF)")
    parser.add_argument("--frf-estimator", choices=["h1", "h2"], default="h1",
                        help="the FRF of a record with its input: h1 (S_uy / S_uu, default: "
                             "for noise on the acceleration) or h2 (S_yy / S_yu: for noise "
                             "on the measured force, as near resonances)")
    parser.add_argument("--sensor-bandwidth", type=float, default=None,
                        help="the accelerometer's -3 dB bandwidth [Hz]: modes are looked "
                             "for below it (default: not known, not used)")
    parser.add_argument("--modes", type=_integer_at_least(1), default=3,
                        help="modes to fit at most (default 3)")
    parser.add_argument("--sweep-input", choices=["auto", "none", "klipper"], default="auto",
                        help="the test's known input, divided out of the PSD before the fit: "
                             "klipper = TEST_RESONANCES' swept square wave (see --accel-per-hz,"
                             " --hz-per-sec, --sweep-band); none reads the PSD as if the "
                             "input were white; auto (default): klipper for Klipper's files, "
                             "none for others")
    parser.add_argument("--accel-per-hz", type=float, default=75.0,
                        help="the sweep's acceleration per test frequency [mm/s^2/Hz] "
                             "(Klipper's accel_per_hz, default 75)")
    parser.add_argument("--hz-per-sec", type=float, default=1.0,
                        help="the sweep's rate [Hz/s] (Klipper's hz_per_sec, default 1)")
    parser.add_argument("--sweep-band", type=float, nargs=2, default=(5.0, 135.0),
                        metavar=("MIN_HZ", "MAX_HZ"),
                        help="the swept band [Hz] (Klipper's min_freq, max_freq; default 5 "
                             "135); the fit is cut to it")
    parser.add_argument("--model", choices=["accelerance", "transmissibility"], default=None,
                        help="modal terms: accelerance (force-driven; default) or "
                             "transmissibility (motion-driven; default for Klipper's files)")


def _output_options(parser, default: str, what: str) -> None:
    """``--out`` (with its default), ``--force`` and ``--json`` of a command that writes
    a folder."""
    parser.add_argument("--out", default=default, help=f"{what} (default: {default})")
    _force_option(parser)
    _json_option(parser)


def _json_option(parser) -> None:
    parser.add_argument("--json", action="store_true",
                        help="print the results as JSON on stdout (the same numbers; "
                             "progress and messages go to stderr)")


def _force_option(parser) -> None:
    parser.add_argument("--force", action="store_true",
                        help="write into a folder that holds another command's output or "
                             "files not written by cmmsd (the previous output's files, as "
                             "its manifest lists them, are removed first)")


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = argparse.ArgumentParser(prog="cmmsd", description=(
        "Learning acceleration-feedback control of chained mass-spring-damper axes: "
        "simulate, reproduce the paper's Section V, learn from logs of real machines, "
        "design shapers, sweep."), epilog="`cmmsd COMMAND --help` describes a command, "
        "with examples. Units are SI throughout.")
    parser.add_argument("--version", action="version", version=f"cmmsd {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    reproduce = _command(
        commands, "reproduce", "simulate the paper's Section V experiment; write figures, "
                               "results.json and report.md",
        "Simulate the paper's Section V experiment on a realistic drive: the cascade "
        "baselines, acceleration feedback with the initial and the learned masses, the "
        "learning runs, the jerk tuning of eqs. (5)-(6). Writes report.md (read it first), "
        "results.json (docs/results.md) and one PNG per figure into --out.")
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
    _force_option(reproduce)
    _json_option(reproduce)
    reproduce.set_defaults(handler=_reproduce)
    simulate = _command(
        commands, "simulate", "simulate a named scenario; write figures of all axes, "
                              "results.json and report.md",
        "Simulate one scenario: the Section V axis, the 3-axis pick-and-place cycle, or "
        "the workspace study (the X axis learns a map of its masses and schedules moves "
        "it never learned). Each scenario has its own output folder.")
    simulate.add_argument("--scenario", default="robot",
                          help="paper: the Section V axis; robot: the 3-axis pick-and-place "
                               "cycle (default); workspace: the X axis learns a map of its "
                               "masses and schedules moves it never learned; or a scenario "
                               "file (.toml, kind simulate-paper, simulate-robot or workspace)")
    simulate.add_argument("--out", default="simulation", help="output folder")
    simulate.add_argument("--seed", type=_seed, default=None,
                          help="seed of the noise (default: the scenario file's, or 0)")
    _force_option(simulate)
    _json_option(simulate)
    simulate.set_defaults(handler=_simulate)
    shaper = _command(commands, "shaper", "design an input shaper: print its impulses and "
                                          "write its sensitivity plot",
                      "Design an input shaper for one mode and print its impulses (time "
                      "[s], amplitude); write the residual-vibration sensitivity plot.")
    shaper.add_argument("--kind", required=True,
                        choices=["zv", "zvd", "zvdd", "mzv", "ei", "2hump_ei", "3hump_ei"])
    shaper.add_argument("--freq", type=float, required=True, help="mode frequency [Hz]")
    shaper.add_argument("--damping", type=float, default=0.0, help="damping ratio [0, 1)")
    shaper.add_argument("--tolerance", type=float, default=0.05,
                        help="vibration tolerance of the EI shapers (default 0.05)")
    _output_options(shaper, "shapers", "folder of the sensitivity plots")
    shaper.set_defaults(handler=_shaper)
    schema = _command(commands, "schema", "print or check a log schema (how cmmsd reads "
                      "your machine's logs)",
                      "Print a built-in log schema (emps; cmmsd-csv: the schema of cmmsd's "
                      "own CSV logs) as JSON to start your own from, or check a schema file "
                      "and read logs with it: each log's samples, period and the range of "
                      "every signal in SI units. See docs/log-schema.md.")
    schema_commands = schema.add_subparsers(dest="action", required=True, metavar="ACTION")
    show = schema_commands.add_parser("show", help="print a built-in schema as JSON",
                                      description="print a built-in schema as JSON")
    show.add_argument("name", nargs="?", default="cmmsd-csv",
                      help="emps or cmmsd-csv (default)")
    show.add_argument("--masses", type=_integer_at_least(1), default=2,
                      help="masses of the chain, for cmmsd-csv's accelerometers (default 2)")
    show.add_argument("--period", type=float, default=1e-3,
                      help="sampling period [s] for cmmsd-csv (default 0.001)")
    show.set_defaults(handler=_schema_show)
    check = schema_commands.add_parser("check", help="check a schema and read logs with it",
                                       description="check a schema and read logs with it")
    check.add_argument("schema", help="a schema file (.json) or a built-in name")
    check.add_argument("logs", nargs="*", help="logs to read with it (.csv, .mat, .h5)")
    _json_option(check)
    check.set_defaults(handler=_schema_check)
    loop = _command(commands, "loop", "the loops of an axis: margins at every loop, Bode, "
                    "Nyquist and step figures",
                    "Analyse one axis's loops from options or a session: its modes, "
                    "acceleration feedback placed with the masses and bandwidth, the three "
                    "cascades tuned by the margin rule, each loop's crossover, phase, gain, "
                    "modulus and delay margins and the closed loop's spectral radius, and "
                    "Bode, Nyquist and step-response figures (the simulated loop).")
    loop.add_argument("--masses", type=float, nargs="+", default=None,
                      help="the chain's masses [kg], motor first")
    loop.add_argument("--stiffness", type=float, nargs="+", default=None,
                      help="the springs between them [N/m]")
    loop.add_argument("--damping", type=float, nargs="+", default=None,
                      help="the dampers beside the springs [N s/m] (default 0: undamped)")
    loop.add_argument("--estimated-masses", type=float, nargs="+", default=None,
                      help="the masses AF is placed with [kg] (default: --masses)")
    loop.add_argument("--bandwidth-hz", type=float, default=None,
                      help="AF's PD bandwidth [Hz] (default 10, or the session's)")
    loop.add_argument("--period", type=float, default=1e-3, help="sampling period [s]")
    loop.add_argument("--drive", choices=["realistic", "ideal"], default="realistic",
                      help="realistic: one sample of delay and a 1500 Hz current loop "
                           "(default); ideal: eq. (1) alone")
    loop.add_argument("--viscous", type=float, default=0.0,
                      help="the motor's viscous friction [N s/m] (default 0)")
    loop.add_argument("--session", default=None,
                      help="take the plant and AF's masses from a learning session")
    loop.add_argument("--no-cascades", action="store_true",
                      help="AF only (no cascade tuned)")
    _output_options(loop, "loop", "folder of loop.json, report.md and the figures")
    loop.set_defaults(handler=_loop)
    resonance = _command(
        commands, "resonance", "identify resonances (frequency, damping) in "
        "accelerometer records", "Identify the resonances of measured accelerations: "
        "their spectrum (a Welch PSD, or the H1 frequency response with a measured input), "
        "several modes fitted jointly, each frequency with its standard deviation and each "
        "damping only where the record resolves it. Files are read as "
        "cmmsd calibrate reads them.", VIBRATION_FORMATS)
    _vibration_options(resonance)
    _output_options(resonance, "resonances", "folder of the spectrum plots")
    resonance.set_defaults(handler=_resonance)
    calibrate_parser = _command(
        commands, "calibrate", "from a measured spectrum to a recommended shaper or jerk",
        "Read accelerometer records (or Klipper's PSD tables), fit their modes, tune every "
        "shaper family and the jerk-limited move to the measured spectrum at the worst "
        "damping of a range, state each one's remaining vibration, duration, smoothing and "
        "time lost against the physical limit on a reference move, and recommend one. "
        "Writes calibration.json, report.md, calibration.png, robustness.png, klipper.cfg "
        "and shaper.toml.", VIBRATION_FORMATS)
    _vibration_options(calibrate_parser, logs_required=False)
    calibrate_parser.add_argument("--verify", nargs=2, default=None, metavar=("BEFORE", "AFTER"),
                                  help="check a shaper instead of calibrating: a test with "
                                       "the shaping off and one with it on (read like the "
                                       "files above), the shaping from --shaper; says per "
                                       "mode how much vibration it removed against the "
                                       "prediction (writes verification.json, report.md, "
                                       "verification.png; default folder shaper-check)")
    calibrate_parser.add_argument("--shaper", default=None,
                                  help="with --verify: the shaping checked (a shaper.toml of "
                                       "cmmsd calibrate)")
    calibrate_parser.add_argument("--verify-tolerance", type=float, default=3.0,
                                  help="with --verify: measured and predicted agree within "
                                       "this many dB (default 3)")
    calibrate_parser.add_argument("--damping-range", type=float, nargs=2, default=None,
                                  metavar=("LOW", "HIGH"),
                                  help="damping ratios to take the vibration at its worst "
                                       "over (default: from the identified modes; an "
                                       "unresolved one takes Klipper's test dampings "
                                       "0.075-0.15)")
    calibrate_parser.add_argument("--tolerance", type=float, default=0.05,
                                  help="vibration tolerance of the EI shapers (default 0.05)")
    calibrate_parser.add_argument("--ei-definition", choices=["cmmsd", "klipper"],
                                  default="cmmsd",
                                  help="cmmsd: EI humps re-solved to the tolerance with "
                                       "damping; klipper: Klipper's (humps lower)")
    calibrate_parser.add_argument("--profile", choices=["printer", "machine"], default=None,
                                  help="printer: Klipper's objective and units beside SI; "
                                       "machine: time lost against the limit (default: "
                                       "printer for Klipper's files, else machine)")
    calibrate_parser.add_argument("--objective", choices=["machine", "smoothing", "klipper"],
                                  default=None,
                                  help="machine: the shortest move within the vibration "
                                       "tolerance; smoothing: the least smoothing within it; "
                                       "klipper: Klipper's own selection (default: the "
                                       "profile's)")
    calibrate_parser.add_argument("--vibration-tolerance", type=float, default=5.0,
                                  help="remaining vibration allowed [%%] for the machine and "
                                       "smoothing objectives (default 5)")
    calibrate_parser.add_argument("--measure", choices=["cmmsd", "klipper"], default=None,
                                  help="the vibration measure of that tolerance (default: "
                                       "the printer profile Klipper's, the machine profile "
                                       "cmmsd's; both are reported)")
    calibrate_parser.add_argument("--max-smoothing", type=float, default=None,
                                  help="Klipper's max_smoothing [mm] for its scan")
    calibrate_parser.add_argument("--distance", type=float, default=0.05,
                                  help="reference move distance [m] (default 0.05)")
    calibrate_parser.add_argument("--acceleration", type=float, default=5.0,
                                  help="reference move acceleration [m/s^2] (default 5)")
    _output_options(calibrate_parser, "calibration", "output folder")
    calibrate_parser.set_defaults(handler=_calibrate)
    export = _command(
        commands, "export", "the learned controller as C99 or Structured Text code for a "
                            "drive or PLC",
        "Generate the code of the learned controller from a learning session folder (its "
        "parameters.json) or a scenario file: acceleration feedback (eq. 2) with the "
        "learned masses, the cascade baselines, the planned move evaluated from the sample "
        "index, and a trial logger whose CSV cmmsd learn reads (cmmsd_log_schema.json). C "
        "(cmmsd_controller.h/.c, C99, no allocation) or IEC 61131-3 Structured Text "
        "(cmmsd_controller.st). The folder is written whole or not at all.",
        "A session whose last update was refused exports the last controller that passed "
        "its checks, and says so.")
    export.add_argument("source", help="a learning session folder, or a scenario file / "
                                       "built-in name (kind reproduce or simulate-paper)")
    export.add_argument("--target", choices=["c", "st"], required=True,
                        help="c: C99; st: IEC 61131-3 Structured Text")
    export.add_argument("--out", required=True, help="the folder to write (new, or an "
                                                     "earlier export)")
    export.add_argument("--force", action="store_true",
                        help="replace an earlier export of another kind, or one with files "
                             "added (those are kept beside the new export); a folder no "
                             "cmmsd export wrote is never taken over")
    export.add_argument("--precision", choices=["double", "float"], default="double",
                        help="the code's real type (C: the default of CMMSD_REAL)")
    export.add_argument("--distance", type=float, default=None,
                        help="the move's distance [m] (a session: required)")
    export.add_argument("--v-max", type=float, default=None,
                        help="the move's velocity limit [m/s] (a session: required)")
    export.add_argument("--a-max", type=float, default=None,
                        help="the move's acceleration [m/s^2] (default: the session's or "
                             "the scenario's)")
    export.add_argument("--start", type=float, default=None,
                        help="where the move starts [m] (a session; default 0)")
    export.add_argument("--force-limit", type=float, default=None,
                        help="the drive's force limit [N]: the code clips to it and the "
                             "cascades stop integrating there (a session: required)")
    export.add_argument("--start-tolerance", type=float, default=1e-4,
                        help="the start check: the controller refuses a move (0 N, status "
                             "START_REFUSED) unless the encoder reads within this [m] of "
                             "its start (default 1e-4; inf: no check)")
    export.add_argument("--hold-samples", type=int, default=5,
                        help="non-finite samples over which the last valid command is held "
                             "before 0 N and a latched fault (default 5)")
    export.add_argument("--params-only", action="store_true",
                        help="write only the run-time parameter blocks (and export.json): "
                             "the code on the drive loads them without being rebuilt")
    export.add_argument("--prefix", default="cmmsd_",
                        help="what every exported symbol begins with (default cmmsd_; e.g. "
                             "axis_x_ to link several axes into one program)")
    export.add_argument("--drive", choices=["realistic", "ideal"], default=None,
                        help="the drive the session's cascade baselines are tuned for "
                             "(default realistic: one sample of delay, a 1.5 kHz current "
                             "loop)")
    export.add_argument("--shaper", default=None,
                        help="shape the move as cmmsd calibrate recommends (its shaper.toml): "
                             "a shaper on the bang-bang move, or its jerk ramp")
    export.add_argument("--no-cascades", action="store_true",
                        help="export acceleration feedback only (no baseline tuning)")
    export.add_argument("--friction-ff", action="store_true",
                        help="feed the session's learned friction (viscous, Coulomb, offset) "
                             "forward from the move's velocity in the acceleration feedback "
                             "(a session with friction terms)")
    export.add_argument("--unchecked", action="store_true",
                        help="export a session's controller whose stability the session "
                             "could not check (no stiffnesses and dampings; stated in the "
                             "code); without it such a session is refused")
    _json_option(export)
    export.set_defaults(handler=_export)
    learn = _command(
        commands, "learn", "ingest trial logs into a persistent learning session; write "
                           "the learned parameters",
        "Ingest trial logs into a learning session folder: the masses (and friction) are "
        "learned across logs and parameters.json gets the controller to apply. The first "
        "call creates the session with the options given, and fixes them: later calls use "
        "the stored settings, refuse options that differ (showing the difference) unless "
        "--reconfigure, and never count a log twice. No folder is made by a call whose "
        "first log fails.",
        "exit status: 0 learned and the controller written; 2 an error (nothing of the "
        "failing log recorded); 3 the logs were learned but the new controller was refused "
        "(unstable, or beyond the change budget): parameters.json keeps the last one that "
        "passed")
    learn.add_argument("session", help="session folder (created by the first log learned)")
    learn.add_argument("logs", nargs="*", help="trial logs (.mat, .csv, .h5)")
    learn.add_argument("--schema", default=None,
                       help="built-in log schema name or a schema .json, copied into the "
                            "session (new session default: emps)")
    learn.add_argument("--masses", type=_positive_int, default=None,
                       help="masses of the chain (new session default 1)")
    learn.add_argument("--no-friction", action="store_const", const=True, default=None,
                       help="the paper's model: no friction terms")
    learn.add_argument("--prior-masses", type=float, nargs="+", default=None,
                       help="prior masses [kg] (new session default 100 each)")
    learn.add_argument("--bandwidth-hz", type=float, default=None,
                       help="acceleration-feedback bandwidth [Hz] of the controller written "
                            "(new session default 10)")
    learn.add_argument("--a-max", type=float, default=None,
                       help="planner acceleration [m/s^2], for the eq. (6) jerk")
    learn.add_argument("--stiffness", type=float, nargs="+", default=None,
                       help="known spring stiffnesses [N/m] (N-1 values)")
    learn.add_argument("--damping", type=float, nargs="+", default=None,
                       help="known dampers [N s/m], for the stability check")
    learn.add_argument("--accept-change", action="store_true",
                       help="the machine really changed: apply the one change the "
                            "session's last log was refused for (beyond the change budget "
                            "from its anchor); given alone, without logs (recorded; it "
                            "becomes the new anchor and must still be stable on the masses "
                            "last applied)")
    learn.add_argument("--reconfigure", action="store_true",
                       help="change the stored settings to the options given (only how logs "
                            "are read and the controller written: --schema, --bandwidth-hz, "
                            "--a-max, --stiffness, --damping); recorded in the journal")
    learn.add_argument("--drive", choices=["realistic", "ideal"], default=None,
                       help="the drive each new controller's stability is checked on: "
                            "realistic (default for a new session: one sample of delay, a "
                            "1500 Hz current loop) or ideal (eq. (1) alone); --reconfigure "
                            "changes it (recorded)")
    learn.add_argument("--settings", default=None,
                       help="session settings from a scenario file (.toml, kind learn) or "
                            "built-in name, instead of the options above (not with them)")
    _json_option(learn)
    learn.set_defaults(handler=_learn)
    session = _command(commands, "session", "inspect a learning session, or set it aside",
                       "Inspect a learning session (its stored settings, estimate, "
                       "controller, the logs it learned and its journal), or reset it: the "
                       "state is moved aside into reset-TIME/ so the next `cmmsd learn` "
                       "starts anew there.")
    session_commands = session.add_subparsers(dest="action", required=True, metavar="ACTION")
    for action, summary, handler in (
            ("show", "settings, estimate and controller", _session_show),
            ("history", "the logs learned, in order, and the journal", _session_history),
            ("reset", "move the state aside into reset-TIME/; nothing is deleted",
             _session_reset)):
        sub = session_commands.add_parser(action, help=summary, description=summary)
        sub.add_argument("session", help="session folder")
        if action != "reset":
            _json_option(sub)
        if action == "history":
            sub.add_argument("--verbose", action="store_true",
                             help="each log's check and mismatch in full, below the table")
        sub.set_defaults(handler=handler)
    sweep = _command(commands, "sweep", "run a sweep of learning runs (a sweep file), "
                                        "locally or on a Dask cluster; resumable",
                     "Run every point of a sweep file on local processes or a Dask cluster. "
                     "Each finished task is written at once: Ctrl-C or SIGTERM stops within "
                     "2 s (exit 130 or 143), keeps what finished, and the same command "
                     "resumes.")
    sweep.add_argument("spec", help="sweep file (.toml, kind sweep) or built-in name")
    sweep.add_argument("--out", default=None, help="results folder (default: sweep-NAME)")
    sweep.add_argument("--scheduler", default=None,
                       help="Dask scheduler address (tcp://host:port); default: local processes")
    sweep.add_argument("--workers", type=_positive_int, default=None,
                       help="local worker processes (default: the CPUs)")
    _force_option(sweep)
    _json_option(sweep)
    sweep.set_defaults(handler=_sweep)
    scenario = _command(commands, "scenario", "the built-in scenarios as TOML files",
                        "List, print and check scenario files: every command's inputs as "
                        "TOML, validated before any work.")
    scenario_commands = scenario.add_subparsers(dest="action", required=True, metavar="ACTION")
    scenario_commands.add_parser("list", help="the built-in scenarios").set_defaults(
        handler=_scenario_list)
    show = scenario_commands.add_parser("show", help="print a built-in scenario as TOML")
    show.add_argument("name")
    show.set_defaults(handler=_scenario_show)
    check = scenario_commands.add_parser("check", help="parse and validate a scenario file")
    check.add_argument("file")
    check.set_defaults(handler=_scenario_check)
    return parser


LEARN_REFUSED = 3  # cmmsd learn: the logs were learned, but the new controller was refused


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


# the commands whose first run on a fresh install compiles the kernels
SIMULATING_COMMANDS = ("reproduce", "simulate", "sweep", "learn", "export", "calibrate",
                       "loop")


def main(argv: list[str] | None = None) -> int:
    """Every failure the user can cause ends here as one line ``cmmsd: error: ...`` and
    exit status 2: the project's typed errors, and the operating system's (a folder
    that is a file, a read-only or full disk, a permission); Ctrl-C exits with 130 and
    SIGTERM with 143, without a traceback."""
    args = build_parser().parse_args(argv)
    import shlex

    args.command_line = shlex.join(["cmmsd", *(sys.argv[1:] if argv is None else argv)])
    previous = None
    if hasattr(signal, "SIGTERM"):
        try:
            previous = signal.signal(signal.SIGTERM, _raise_stopped)
        except ValueError:  # not the main thread (main() called from a thread)
            previous = None
    if args.command in SIMULATING_COMMANDS:
        from .sim.warmup import NOTICE, kernels_cached

        if not kernels_cached():  # say why the first run of an install waits
            print(NOTICE + " (python -m cmmsd.sim.warmup does it ahead)", file=sys.stderr,
                  flush=True)
    # started first, so that its compiling overlaps all of this process's work (the
    # imports, the folder's checks, the tuning)
    args.background = _background_compile() if args.command == "reproduce" else None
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
    except KeyboardInterrupt as stop:
        signum = getattr(stop, "signum", signal.SIGINT)
        print(f"cmmsd: stopped by {signal.Signals(signum).name}; files written so far are "
              "complete (every write is atomic), and the output folder is marked incomplete:"
              f" run `{shlex.join(['cmmsd', *(argv if argv is not None else sys.argv[1:])])}` "
              "again to write it anew (no --force needed)", file=sys.stderr)
        return 128 + signum
    finally:
        if args.background is not None:  # ended (or waited for) on every way out
            args.background.stop()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    raise SystemExit(main())
