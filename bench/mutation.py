"""`make fuzz`'s mutation check: plant, one at a time, the bugs that an audit found the
reliability tests blind to (and the ones this project's guarantees exist to prevent), run
the tests that should catch each, and report which test caught it. Every planted bug
must be caught: a test that passes on broken code is a defect.

The bugs are planted in place in ``src/`` (as mutmut does), each restored before the
next, also on an error or an interrupt: the numba kernels' cache stays valid, since no
kernel file is touched. Run from the repository's root: ``python bench/mutation.py``.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "src" / "cmmsd"


@dataclass(frozen=True)
class Mutant:
    name: str
    file: str  # under src/cmmsd
    old: str  # must occur exactly once
    new: str
    tests: tuple[str, ...]  # pytest node ids or files expected to catch it


MUTANTS = (
    Mutant("the stability guard never refuses", "learning/stability.py",
           "        failing = np.flatnonzero(~(radii < limit))",
           "        failing = np.flatnonzero(radii != radii)",
           ("tests/integration/test_sessions.py", "tests/integration/test_drift.py")),
    Mutant("a prior mass <= 0 is accepted", "sessions/session.py",
           "            if m <= 0:\n                raise SessionError(f\"settings.prior_masses[{i}]\"",
           "            if m < -1e300:\n                raise SessionError(f\"settings.prior_masses[{i}]\"",
           ("tests/reliability/test_fuzz.py", "tests/reliability/test_mutation_targets.py")),
    Mutant("NaN in a log is accepted", "io/logs.py",
           "        bad = np.flatnonzero(~np.isfinite(values))",
           "        bad = np.flatnonzero(np.zeros(values.shape, dtype=bool))",
           ("tests/unit/test_logs.py", "tests/reliability/test_hostile_logs.py",
            "tests/reliability/test_mutation_targets.py")),
    Mutant("a log variable's size is not checked", "io/logs.py",
           "    if count > MAX_ELEMENTS:", "    if count > 10 * MAX_ELEMENTS ** 2:",
           ("tests/reliability/test_bounded_inputs.py",)),
    Mutant("the guard accepts a NaN bandwidth", "learning/stability.py",
           '        positive("bandwidth", self.bandwidth, LearningError)',
           "        pass",
           ("tests/reliability/test_mutation_targets.py", "tests/reliability/test_fuzz.py")),
    Mutant("accepted changes forget the machine as commissioned", "sessions/session.py",
           '    return list(anchor.get("commissioned") or anchor["masses"])',
           '    return list(anchor["masses"])',
           ("tests/integration/test_drift.py",)),
    Mutant("the anchor is set only where stability can be checked", "sessions/session.py",
           "    if anchor is None or accept_change:\n        log = session.history[-1][\"log\"]",
           "    if (anchor is None or accept_change) and candidate[\"stability\"].startswith("
           "\"checked\"):\n        log = session.history[-1][\"log\"]",
           ("tests/integration/test_drift.py",)),
    Mutant("comments of generated code keep the user's characters", "export/comments.py",
           '    return "".join(c if c in COMMENT_CHARACTERS else REPLACEMENT for c in str(text))',
           '    return str(text).replace("*/", "* /").replace("(*", "( *").replace("*)", "* )")',
           ("tests/integration/test_export_hostile_names.py",)),
    Mutant("export trusts the session's gains", "export/spec.py",
           "        if not math.isclose(have, want, rel_tol=1e-12, abs_tol=0.0):",
           "        if False:",
           ("tests/integration/test_export_sessions.py",)),
    Mutant("export does not re-check stability", "export/spec.py",
           "    if not radii[worst] < EXPORT_SPECTRAL_RADIUS:",
           "    if radii[worst] != radii[worst]:",
           ("tests/integration/test_export_sessions.py",)),
    Mutant("a FIFO or device is opened as a file", "io/bounded.py",
           "    if not stat.S_ISREG(status.st_mode):\n        what =",
           "    if False:\n        what =",
           ("tests/reliability/test_bounded_inputs.py",)),
    Mutant("an unstable loop is not flagged", "sim/loop_stability.py",
           "    if not chain.is_linear:\n        return None",
           "    if True:\n        return None",
           ("tests/reliability/test_divergence.py",)),
    Mutant("the API boundary checks nothing", "boundary.py",
           "                if check is not None:\n                    problem = check(value)",
           "                if False:\n                    problem = check(value)",
           ("tests/reliability/test_api_fuzz.py",)),
    Mutant("a crafted manifest's files are trusted", "io/confined.py",
           "    if not isinstance(files, list):\n        raise ConfinementError",
           "    if False:\n        raise ConfinementError",
           ("tests/reliability/test_confinement.py",)),
    Mutant("a symlinked points/ is followed", "io/confined.py",
           "    if stat.S_ISLNK(mode) or not stat.S_ISDIR(mode):",
           "    if not stat.S_ISDIR(os.stat(path).st_mode):",
           ("tests/reliability/test_confinement.py",)),
    Mutant("a state field is not checked", "sessions/session.py",
           "    for i, entry in enumerate(payload[\"history\"]):\n        where = f\"history[{i}]\"",
           "    for i, entry in enumerate(payload[\"history\"][:0]):\n        where = f\"history[{i}]\"",
           ("tests/reliability/test_confinement.py",)),
    Mutant("--accept-change takes logs (a walk in one call)", "cli.py",
           "    if args.accept_change and (args.logs or args.reconfigure):",
           "    if False:",
           ("tests/integration/test_drift.py",)),
    Mutant("the simulator's cascade winds up", "sim/kernels.py",
           "        if cascade and (integral_after - integral_before) * candidate > 0.0:",
           "        if False:",
           ("tests/integration/test_export_supervision.py",)),
    Mutant("the exported code passes a NaN command through", "export/c_code.py",
           "    if (!isfinite(candidate)) {{",
           "    if (0) {{",
           ("tests/integration/test_export_supervision.py",)),
    Mutant("the exported move counter runs on past the move", "export/c_code.py",
           "    if (clock->k < CMMSD_MOVE_SAMPLES) {{",
           "    if (1) {{",
           ("tests/integration/test_export_supervision.py",)),
    Mutant("the ST cascade winds up", "export/st_code.py",
           "        IntegralNext := Integral;  (* conditional integration *)",
           "        IntegralNext := IntegralNext;",
           ("tests/integration/test_export_st_interpreted.py",)),
    Mutant("the parameter block loader skips the CRC", "export/c_code.py",
           "    if (cmmsd_crc32(block, size - 4UL) != cmmsd_u32(block + size - 4UL)) {{",
           "    if (0) {{",
           ("tests/integration/test_parameter_blocks.py",)),
    Mutant("the start check is skipped", "sim/kernels.py",
           "    return not abs(encoder - start) <= tolerance",
           "    return False",
           ("tests/integration/test_export_supervision.py",)),
    Mutant("a parameter change is taken while the reference moves", "export/c_code.py",
           "    return while_moving != 0 || (reference->position == previous_reference",
           "    return 1 || (reference->position == previous_reference",
           ("tests/integration/test_parameter_change.py",)),
    Mutant("the cascade's change of gains is not bumpless", "export/st_code.py",
           '"    Integral := Integral * (Ki / ReqKi);  (* bumpless: its force kept *)",',
           '"    Integral := Integral;",',
           ("tests/integration/test_parameter_change.py",)),
    Mutant("the exported friction feed-forward drops its offset", "export/c_code.py",
           "                                         : (cmmsd_real)0)\n        + params->offset_feedforward;",
           "                                         : (cmmsd_real)0);",
           ("tests/integration/test_friction_feedforward.py",)),
    Mutant("a file's axis is any x/y/z token of its name", "io/vibration.py",
           "    klipper = KLIPPER_NAME.findall(stem)",
           "    klipper = re.findall(r\"(?:^|[_\\-.])(x|y|z)(?=[_\\-.]|$)\", stem)[:1]",
           ("tests/unit/test_vibration_reader.py",)),
    Mutant("SHAPER_CALIBRATE's table is read as a raw PSD", "io/vibration.py",
           "        if any(SHAPER_COLUMN.fullmatch(h) for h in header[5:]):",
           "        if False:",
           ("tests/unit/test_vibration_reader.py",)),
    Mutant("klipper.cfg takes the Klipper shaper with the least vibration", "io/calibration_files.py",
           "    chosen, _, _, _ = choose((c for c in calibration.candidates if c.name in KLIPPER_FAMILIES),\n",
           "    chosen = min((c for c in calibration.candidates if c.name in KLIPPER_FAMILIES),\n"
           "                 key=lambda c: c.remaining_vibration)\n"
           "    _ = choose((c for c in calibration.candidates if c.name in KLIPPER_FAMILIES),\n",
           ("tests/unit/test_klipper_snippet.py",)),
    Mutant("the recommendation minimises vibration alone, whatever it costs",
           "calibration/recommend.py",
           "    ranked = sorted(feasible, key=key)\n",
           "    ranked = sorted(feasible, key=lambda c: c.vibration(measure))\n",
           ("tests/properties/test_objectives.py",)),
    Mutant("the jerk ramp may win against an impulse shaper of a third of its smoothing",
           "calibration/recommend.py",
           "    feasible = [c for c in front if c.vibration(measure) <= tolerance and c not in excluded]",
           "    feasible = [c for c in front if c.vibration(measure) <= tolerance]",
           ("tests/properties/test_objectives.py",)),
    Mutant("Klipper's scan ignores vibrations under max/10, not max/20",
           "calibration/klipper_rule.py",
           "VIBRATION_REDUCTION = 20.0", "VIBRATION_REDUCTION = 10.0",
           ("tests/reference/test_klipper_rule.py",)),
    Mutant("Klipper's family rule switches at a 10 % lower score, not 20 %",
           "calibration/klipper_rule.py",
           "        if (held is None or fit.score * 1.2 < held.score",
           "        if (held is None or fit.score * 1.1 < held.score",
           ("tests/reference/test_klipper_rule.py",)),
    Mutant("an unresolved damping designs from 0 to its bound", "calibration/recommend.py",
           "            lows.append(DEFAULT_DAMPING_RANGE[0])\n"
           "            highs.append(DEFAULT_DAMPING_RANGE[1])",
           "            lows.append(0.0)\n            highs.append(mode.damping_bound)",
           ("tests/unit/test_klipper_snippet.py",)),
    Mutant("the sweep's input taken as the square wave's level, not its fundamental's",
           "analysis/excitation.py",
           "SQUARE_WAVE_FUNDAMENTAL = 4.0 / math.pi", "SQUARE_WAVE_FUNDAMENTAL = 1.0",
           ("tests/reference/test_sweep_input.py",)),
    Mutant("Klipper's files read as white-driven by default (auto taken as none)", "cli.py",
           '        choice = "klipper" if records and all(r.motion_driven and r.excitation is None',
           '        choice = "none" if records and all(r.motion_driven and r.excitation is None',
           ("tests/reference/test_sweep_input.py", "tests/integration/test_resonance_band.py")),
    Mutant("a one-way log's combinations mapped by 1/scale (no check where it binds)",
           "learning/uncertainty.py",
           "    return PartialFit(directions=basis * scale[:, None], fit=fit)",
           "    return PartialFit(directions=basis / scale[:, None], fit=fit)",
           ("tests/integration/test_sessions.py::"
            "test_a_one_way_log_with_its_force_scaled_is_flagged_as_a_mismatch",)),
    Mutant("an unresolved damping's bound ignores the half-power width",
           "analysis/modes.py", "half_power or 0.0), MAX_DAMPING_BOUND))",
           "0.0), MAX_DAMPING_BOUND))", ("tests/unit/test_damping_bounds.py",)),
    Mutant("a time column's gap read as jitter (the parts not split)", "io/vibration.py",
           "GAP_STEPS = 1.75", "GAP_STEPS = 1e9", ("tests/unit/test_vibration_reader.py",)),
    Mutant("a lock taken on a file its holder had removed (no inode check)", "io/locking.py",
           "            if there is not None and (there.st_dev, there.st_ino) == (mine.st_dev, "
           "mine.st_ino):", "            if True:",
           ("tests/reliability/test_lock_files.py",)),
    Mutant("the lock file left behind on release", "io/locking.py",
           "            os.unlink(path)\n    except FileNotFoundError:",
           "            pass\n    except FileNotFoundError:",
           ("tests/reliability/test_lock_files.py",)),
    Mutant("a PSD peak counted as a mode without the noise-floor test", "analysis/modes.py",
           "                is not None and standing[0] < standing[1]:",
           "                is not None and False:", ("tests/reference/test_noise_floor.py",
                                  "tests/integration/test_resonance_defaults.py")),
    Mutant("a mode the fit cannot place within 10 % reported", "analysis/modes.py",
           "        if m.frequency_std > MAX_RELATIVE_FREQUENCY_STD * m.frequency:",
           "        if False:", ("tests/reference/test_sweep_input.py",)),
    Mutant("a table's zero bins fitted as data", "analysis/modes.py",
           "    held = f[(f > 0) & (p > 0)] if np.any((f > 0) & (p > 0)) else f[f > 0]",
           "    held = f[f > 0]", ("tests/integration/test_calibrate.py::"
                                   "test_klipper_psd_tables_are_averaged_and_calibrated",)),
    Mutant("the prior study's unstable trials left out of the report", "io/report.py",
           '        unstable = [p for p in prior if p["unstable_trials"]]',
           "        unstable = []", ("tests/integration/test_cli.py::"
                                     "test_the_prior_spread_is_varied_and_its_verdict_stated",)),
    Mutant("Klipper's files read up to 0.8 of Nyquist (harmonics become modes)", "cli.py",
           "        f_max = MAX_FREQUENCY if f_max is None else f_max",
           "        f_max = f_max", ("tests/integration/test_resonance_band.py",)),
    Mutant("the Welch lag window left in the impulse response", "analysis/realization.py",
           "    return (h[:usable] / lag[:usable])[::step], step",
           "    return h[:usable][::step], step", ("tests/reference/test_realization.py",)),
    Mutant("ERA's damping taken from a response cut before it decays",
           "analysis/realization.py", "        if constants < MIN_TIME_CONSTANTS:",
           "        if constants < 0.0:", ("tests/reference/test_realization.py",)),
    Mutant("an FRF peak counted as a mode without its floor test", "analysis/modes.py",
           '    if spectrum.averages is None or (spectrum.kind == "frf" and spectrum.coherence '
           'is None):', '    if spectrum.averages is None or spectrum.kind == "frf":',
           ("tests/reference/test_noise_floor.py",)),
    Mutant("H2 computed as H1", "analysis/modes.py",
           '        h2 = (np.abs(pxy / pxx) if estimator == "h1" else pyy / np.abs(pxy)) ** 2',
           "        h2 = np.abs(pxy / pxx) ** 2", ("tests/reference/test_frf_estimators.py",)),
    Mutant("a white-read Klipper file not checked against its tilt", "cli.py",
           "        notes.extend(_tilt_check(args, records, fit, kind, f_min, f_max))",
           "        pass", ("tests/integration/test_resonance_band.py",)),
    Mutant("a batch's loop radius memoised without its controller", "sim/simulate.py",
           "        key = (id(spec.chain), id(spec.controller), spec.friction.viscous)",
           "        key = (id(spec.chain), spec.friction.viscous)",
           ("tests/unit/test_batch.py",)),
    Mutant("the output manifest written only at the end", "io/outputs.py",
           "        out = OutputFolder(folder, kind, record=record)",
           "        out = OutputFolder(folder, kind, record=None)\n"
           "        (folder / MANIFEST).unlink()",
           ("tests/integration/test_resume_outputs.py",)),
    Mutant("the export's session settings keep the 100 Hz low-pass", "export/documents.py",
           "SESSION_CUTOFF = 25.0", "SESSION_CUTOFF = 100.0",
           ("tests/integration/test_export_sessions.py::"
            "test_five_iterations_through_files_learn_what_the_reproduction_learns",)),
)


class Planted:
    """One mutant in place, restored on exit whatever happens."""

    def __init__(self, mutant: Mutant) -> None:
        self.path = SOURCE / mutant.file
        self.original = self.path.read_text(encoding="utf-8")
        count = self.original.count(mutant.old)
        if count != 1:
            raise SystemExit(f"mutant {mutant.name!r}: its text occurs {count} times in "
                             f"{mutant.file} (the source changed: update bench/mutation.py)")
        self.mutated = self.original.replace(mutant.old, mutant.new)

    def __enter__(self):
        self.path.write_text(self.mutated, encoding="utf-8")
        return self

    def __exit__(self, *exc) -> None:
        self.path.write_text(self.original, encoding="utf-8")


def run(mutant: Mutant, timeout: float = 900.0) -> tuple[bool, list[str], float]:
    """Whether the tests caught ``mutant``, the tests that failed, the seconds taken."""
    started = time.perf_counter()
    with Planted(mutant):
        try:
            completed = subprocess.run(
                [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider",
                 "--tb=no", *mutant.tests], cwd=ROOT, capture_output=True, text=True,
                timeout=timeout, env={**os.environ, "CMMSD_MUTANT": mutant.name})
            output = completed.stdout + completed.stderr
            caught = completed.returncode != 0
        except subprocess.TimeoutExpired:
            output, caught = "timed out: counted as caught by a hang", True
    failed = re.findall(r"^(?:FAILED|ERROR) (\S+)", output, re.M)
    return caught, failed, time.perf_counter() - started


def main() -> int:
    """Every mutant (or those whose names contain an argument), one at a time."""
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # restores through __exit__
    rows = ["| planted bug | file | caught | by |", "|---|---|---|---|"]
    survived = 0
    chosen = [m for m in MUTANTS if not sys.argv[1:] or any(w in m.name for w in sys.argv[1:])]
    for mutant in chosen:
        caught, failed, seconds = run(mutant)
        survived += not caught
        by = ", ".join(failed[:2]) or ("(collection or import error)" if caught else "-")
        rows.append(f"| {mutant.name} | {mutant.file} | {'yes' if caught else '**NO**'} | "
                    f"{by} ({seconds:.0f} s) |")
        print(rows[-1], flush=True)
    print("\n".join(rows))
    print(f"\n{len(chosen) - survived} of {len(chosen)} planted bugs caught")
    return 1 if survived else 0


if __name__ == "__main__":
    raise SystemExit(main())
