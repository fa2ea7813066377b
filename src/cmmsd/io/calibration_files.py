"""What ``cmmsd calibrate`` writes: ``calibration.json``, ``report.md``, Klipper's
``[input_shaper]`` section (``klipper.cfg``) and a cmmsd shaper fragment
(``shaper.toml``), each atomically.

``calibration.json`` (schema version 2)::

    {"schema": "cmmsd-calibration/2", "software": {...}, "sources": [files],
     "notes": [what was assumed], "spectrum": {"kind", "bins", "bin_width_hz",
     "averages", "band_hz": [low, high], "model": "accelerance" | "transmissibility"},
     "modes": [Mode.to_dict()], "damping_range": [low, high], "damping_range_source",
     "design_damping", "settings": {"objective", "vibration_tolerance", "measure",
     "max_smoothing_m", "tolerance", "ei_definition",
     "reference_move": {"distance_m", "acceleration_m_s2"}},
     "objective": {"name", "rule", "vibration_measure", "smoothing_measure"},
     "physical_limit_s", "unshaped_move_time_s", "exact_jerk": {...} | null,
     "candidates": [Candidate.to_dict()], "pareto_front": [labels],
     "recommended": Candidate.to_dict(), "runner_up": Candidate.to_dict() | null,
     "runner_up_reason", "reason", "klipper_own_choice": Candidate.to_dict(),
     "klipper": {"shaper_type", "shaper_freq", "damping_ratio", ...} | null}

Every candidate carries both measures: cmmsd's remaining vibration (the power-weighted
RMS at the worst damping of the range) and smoothing (a Var(t) / 2 at the reference
acceleration), and Klipper's (``klipper_*``: its thresholded ratio at its test dampings,
its smoothing at 5,000 mm/s^2 with a 5 mm/s corner velocity). Fractions are fractions
(0.05 is 5 %), times in s, frequencies in Hz, SI throughout.
"""

from __future__ import annotations

import math

from pathlib import Path

from ..calibration import KLIPPER_FAMILIES, Calibration
from ..calibration.recommend import choose
from .atomic import write_text
from .results import json_text, software_versions

SCHEMA = "cmmsd-calibration/2"


# Klipper's SHAPER_CALIBRATE advises max_accel for at most this smoothing [m]
KLIPPER_MAX_SMOOTHING = 1.2e-4
# Klipper refuses a damping ratio above this for its shapers
KLIPPER_MAX_DAMPING = 0.2

OBJECTIVE_RULES = {
    "machine": "the shortest reference move among the candidates on the Pareto front of "
               "(vibration, smoothing) that meet the vibration tolerance",
    "smoothing": "the least smoothing at the reference acceleration among the candidates "
                 "on the Pareto front of (vibration, smoothing) that meet the tolerance",
    "klipper": "Klipper's own selection (its scan, score and family rule, as of 2025-08)",
}


def klipper_choice(calibration: Calibration):
    """The candidate Klipper can run: the recommendation if it is one of Klipper's
    families, else the one the recommendation's own objective picks among the candidates
    Klipper can express (:func:`cmmsd.calibration.recommend.choose`), not the one with
    the least vibration whatever it costs."""
    rec = calibration.recommended
    if rec.name in KLIPPER_FAMILIES:
        return rec
    settings = calibration.settings
    chosen, _, _, _ = choose((c for c in calibration.candidates if c.name in KLIPPER_FAMILIES),
                             settings.objective, settings.vibration_tolerance,
                             settings.measure)
    return chosen


def max_acceleration(candidate, smoothing: float = KLIPPER_MAX_SMOOTHING) -> float:
    """The largest acceleration [m/s^2] at which ``candidate`` smooths the path by at most
    ``smoothing`` [m], by Klipper's measure (its max_accel rule: the corner velocity
    included); the candidate's figure is for Klipper's 0.12 mm."""
    if smoothing == KLIPPER_MAX_SMOOTHING:
        return candidate.klipper_max_acceleration
    from ..calibration import klipper_rule

    return klipper_rule.klipper_max_acceleration(candidate.shaper, smoothing)


def klipper_damping(candidate) -> float:
    """The damping ratio written for Klipper: the candidate's, at most 0.2."""
    return min(candidate.design_damping, KLIPPER_MAX_DAMPING)


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _cost(candidate, calibration: Calibration) -> str:
    return (f"{candidate.label} at {candidate.frequency:.1f} Hz: "
            f"{100 * candidate.remaining_vibration:.2f} % remaining vibration (cmmsd's "
            f"measure), {100 * candidate.klipper_vibration:.2f} % (Klipper's), "
            f"{1e3 * candidate.smoothing:.3g} mm smoothing at "
            f"{calibration.settings.reference.acceleration:g} m/s^2 "
            f"({1e3 * candidate.klipper_smoothing:.3g} mm by Klipper's), "
            f"{1e3 * candidate.time_lost:.3g} ms lost on the reference move")


def calibration_summary(calibration: Calibration, sources: list[str], notes: list[str]) -> dict:
    spec, fit, settings = calibration.spectrum, calibration.fit, calibration.settings
    klipper = klipper_choice(calibration)
    measure = "klipper" if settings.objective == "klipper" else settings.measure
    return {
        "schema": SCHEMA, "software": software_versions(), "sources": sources,
        "notes": notes,
        "spectrum": {"kind": spec.kind, "bins": int(spec.frequencies.size),
                     "bin_width_hz": spec.bin_width, "averages": spec.averages,
                     "band_hz": list(fit.band), "model": fit.kind,
                     "log_residual_std": fit.residual_std},
        "modes": [m.to_dict() for m in fit.modes],
        "damping_range": list(calibration.damping_range),
        "damping_range_source": calibration.damping_range_source,
        "design_damping": calibration.design_damping,
        "settings": {"objective": settings.objective,
                     "vibration_tolerance": settings.vibration_tolerance,
                     "measure": settings.measure, "max_smoothing_m": settings.max_smoothing,
                     "tolerance": settings.tolerance, "ei_definition": settings.ei_definition,
                     "reference_move": {"distance_m": settings.reference.distance,
                                        "acceleration_m_s2": settings.reference.acceleration}},
        "objective": {"name": settings.objective, "rule": OBJECTIVE_RULES[settings.objective],
                      "vibration_measure": measure,
                      "smoothing_measure": "klipper" if settings.objective == "klipper"
                      else "cmmsd (a Var(t) / 2 at the reference acceleration)"},
        "physical_limit_s": calibration.physical_limit,
        "unshaped_move_time_s": calibration.unshaped_move_time,
        "exact_jerk": calibration.exact_jerk,
        "candidates": [c.to_dict() for c in calibration.candidates],
        "pareto_front": list(calibration.pareto),
        "recommended": calibration.recommended.to_dict(),
        "runner_up": None if calibration.runner_up is None else calibration.runner_up.to_dict(),
        "runner_up_reason": calibration.runner_up_reason,
        "reason": calibration.reason,
        "klipper_own_choice": calibration.klipper_recommended.to_dict()
        if calibration.klipper_recommended is not None else None,
        "klipper": None if klipper is None else {
            "shaper_type": klipper.name, "shaper_freq": round(klipper.frequency, 1),
            "damping_ratio": round(klipper_damping(klipper), 4),
            "damping_ratio_clamped": klipper.design_damping > KLIPPER_MAX_DAMPING,
            "tuned_by": klipper.tuned_by,
            "is_the_recommendation": klipper is calibration.recommended,
            "rule": "the recommendation if Klipper has its family, else the recommendation's "
                    "objective among the candidates Klipper can express",
            "max_accel_mm_s2": _finite(1e3 * max_acceleration(klipper)),
            "max_accel_smoothing_mm": 1e3 * KLIPPER_MAX_SMOOTHING,
            "max_accel_rule": "Klipper's: its smoothing (5 mm/s corner velocity) at most "
                              "0.12 mm"},
    }


def klipper_section(calibration: Calibration, axis: str | None) -> str:
    """Klipper's ``[input_shaper]`` section for the axis (x when not known)."""
    return klipper_config({axis: calibration})


def klipper_config(per_axis: dict) -> str:
    """One ``[input_shaper]`` section for the axes calibrated (``{axis: Calibration}``,
    axis None read as x): each x or y axis under its own keys, a z axis named and left
    out (Klipper shapes x and y only), and with two axes the printer's ``max_accel``
    advice, the smaller of theirs (one ``max_accel`` serves every axis)."""
    lines = ["# written by cmmsd calibrate", "[input_shaper]"]
    advice = []
    for axis, calibration in per_axis.items():
        if axis == "z":  # Klipper shapes the x and y axes only: no key may claim another axis
            lines += ["# the files measured the z axis, which Klipper's [input_shaper] does "
                      "not shape:", "# nothing to load here (the recommendation is in "
                      "calibration.json and shaper.toml)"]
            continue
        axis = axis if axis in ("x", "y") else "x"
        choice = klipper_choice(calibration)
        if choice is None:
            lines.append(f"# {axis}: no Klipper shaper family was tried")
            continue
        lines += klipper_lines(calibration, choice, axis)
        accel = max_acceleration(choice)
        if math.isfinite(accel):
            advice.append((accel, axis))
    if len(advice) > 1:
        accel, axis = min(advice)
        lines.append(f"# [printer] max_accel advice for the printer: at most {1e3 * accel:.0f} "
                     f"mm/s^2, the {axis} axis's (the smaller; one max_accel serves both)")
    return "\n".join(lines) + "\n"


def klipper_lines(calibration: Calibration, choice, axis: str) -> list[str]:
    """The keys of one axis and the comments that say what they are."""
    rec = calibration.recommended
    lines = [f"# objective {calibration.settings.objective}: "
             f"{OBJECTIVE_RULES[calibration.settings.objective]}"]
    if choice is not rec:
        lines += [f"# NOT the recommendation: cmmsd recommends {rec.label}, which Klipper "
                  "does not have; by the same objective among the candidates Klipper can "
                  f"express this is {choice.label}. They differ by:",
                  f"#   recommended: {_cost(rec, calibration)}",
                  f"#   written:     {_cost(choice, calibration)}"]
    if choice.tuned_by == "cmmsd" and calibration.settings.ei_definition != "klipper" \
            and "ei" in choice.name:
        lines.append("# cmmsd's EI was tuned with its humps re-solved to the tolerance; "
                     "Klipper's EI keeps them lower (use --ei-definition klipper to compare)")
    damping = klipper_damping(choice)
    if damping != choice.design_damping:
        lines.append(f"# the design damping {choice.design_damping:.3f} is above the "
                     f"{KLIPPER_MAX_DAMPING:g} Klipper accepts: {damping:g} written, which "
                     "Klipper's shaper places slightly differently")
    lines += [f"shaper_type_{axis}: {choice.name}", f"shaper_freq_{axis}: {choice.frequency:.1f}",
              f"damping_ratio_{axis}: {damping:.3f}"]
    accel = max_acceleration(choice)
    if math.isfinite(accel):
        lines += [f"# [printer] max_accel advice for the {axis} axis: at most "
                  f"{1e3 * accel:.0f} mm/s^2 keeps this shaper's smoothing under "
                  f"{1e3 * KLIPPER_MAX_SMOOTHING:g} mm (Klipper's rule and measure, 5 mm/s "
                  "square corner velocity)"]
    return lines


def shaper_fragment(calibration: Calibration) -> str:
    """A TOML fragment of the recommendation and the ``cmmsd shaper`` line that draws it."""
    rec = calibration.recommended
    settings = calibration.settings
    lines = ["# written by cmmsd calibrate: the recommended shaping of this axis", "[shaping]",
             f'kind = "{rec.name}"', f"frequency_hz = {rec.frequency:.6g}",
             f"damping = {rec.design_damping:.6g}"]
    if rec.shaper is not None:
        lines += [f"tolerance = {settings.tolerance:g}",
                  f'ei_definition = "{settings.ei_definition}"',
                  "times_s = [" + ", ".join(f"{t:.9g}" for t in rec.shaper.times) + "]",
                  "amplitudes = [" + ", ".join(f"{a:.9g}" for a in rec.shaper.amplitudes) + "]",
                  f"# cmmsd shaper --kind {rec.name} --freq {rec.frequency:.6g} "
                  f"--damping {rec.design_damping:.6g} --tolerance {settings.tolerance:g}"]
    else:
        acceleration = settings.reference.acceleration
        lines += [f"ramp_time_s = {rec.duration:.9g}",
                  f"jerk_m_s3 = {acceleration / rec.duration:.9g}  # at {acceleration:g} m/s^2"]
    return "\n".join(lines) + "\n"


def report_text(calibration: Calibration, summary: dict, suffix: str = "") -> str:
    fit, rec = calibration.fit, calibration.recommended
    low, high = calibration.damping_range
    lines = ["# Calibration", "", f"Sources: {', '.join(summary['sources'])}", ""]
    lines += [f"- {note}" for note in summary["notes"]]
    lines += ["", "## Modes", "",
              f"Model: {fit.kind} modal terms fitted jointly over {fit.band[0]:.4g}-"
              f"{fit.band[1]:.4g} Hz; bins of {calibration.spectrum.bin_width:.4g} Hz"
              + (f", {calibration.spectrum.averages:g} averages"
                 if calibration.spectrum.averages else "") + ".", "",
              "| frequency [Hz] | ± [Hz] | damping [-] | ± [-] | note |", "|---|---|---|---|---|"]
    for m in fit.modes:
        if m.damping is None:
            lines.append(f"| {m.frequency:.4g} | {m.frequency_std:.2g} | not resolved "
                         f"(≤ {m.damping_bound:.3g}) | - | {m.damping_reason} |")
        else:
            lines.append(f"| {m.frequency:.4g} | {m.frequency_std:.2g} | {m.damping:.4f} | "
                         f"{m.damping_std:.2g} | |")
    ref = calibration.settings.reference
    settings = calibration.settings
    lines += ["", "## Objective", "",
              f"**{settings.objective}**: {OBJECTIVE_RULES[settings.objective]}"
              + ("" if settings.objective == "klipper" else
                 f"; tolerance {100 * settings.vibration_tolerance:g} % by "
                 f"{settings.measure}'s measure") + ". The Pareto front "
              f"(`pareto.png`): {', '.join(calibration.pareto)}.", "",
              "## Candidates", "",
              f"Two measures for every candidate. **cmmsd's**: remaining vibration is the "
              f"power-weighted RMS of each candidate's residual vibration over the measured "
              f"resonances, at the worst damping of {low:.3g}-{high:.3g} "
              f"({calibration.damping_range_source}); smoothing is the path's lag beyond the "
              f"delay (a Var(t) / 2) at {ref.acceleration:g} m/s² ({1e3 * ref.acceleration:,.0f} "
              "mm/s²). **Klipper's**: its "
              "thresholded ratio (vibrations under max/20 ignored) on its normalised "
              "spectrum at its test dampings 0.075, 0.1, 0.15, and its smoothing at "
              "5000 mm/s² with a 5 mm/s square corner velocity; its max_accel keeps that "
              "smoothing under 0.12 mm. cmmsd-tuned candidates are designed at damping "
              f"{calibration.design_damping:.3g}, Klipper-tuned ones (its scan) at 0.1. "
              f"Reference move: {ref.distance:g} m ({1e3 * ref.distance:g} mm) at "
              f"{ref.acceleration:g} m/s² ({1e3 * ref.acceleration:,.0f} mm/s²), no velocity "
              "limit; unshaped "
              f"{calibration.unshaped_move_time:.4f} s, physical limit "
              f"{calibration.physical_limit:.4f} s (the minimum-time move that leaves the "
              "dominant mode, undamped, at rest; a negative time lost is bought with "
              "vibration).", "",
              "| candidate | frequency [Hz] | remaining vibration [%] | at design damping [%] "
              "| Klipper's vibration [%] | duration [ms] | smoothing [µm] "
              "| Klipper's smoothing [mm] | max_accel [mm/s²] | move [s] "
              "| lost vs limit [ms] |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in sorted(calibration.candidates, key=lambda c: c.remaining_vibration):
        mark = (" **recommended**" if c is rec else
                " (runner-up)" if c is calibration.runner_up else "")
        lines.append(f"| {c.label}{mark} | {c.frequency:.4g} | {100 * c.remaining_vibration:.2f} | "
                     f"{100 * c.remaining_at_design:.2f} | {100 * c.klipper_vibration:.2f} | "
                     f"{1e3 * c.duration:.2f} | {1e6 * c.smoothing:.1f} | "
                     f"{1e3 * c.klipper_smoothing:.3f} | "
                     f"{1e3 * c.klipper_max_acceleration:.0f} | {c.reference_move_time:.4f} | "
                     f"{1e3 * c.time_lost:.2f} |")
    if calibration.exact_jerk:
        e = calibration.exact_jerk
        lines += ["", f"Exact jerk rule on the reference move (cancels {e['mode_hz']:.4g} Hz "
                  f"undamped): jerk {e['jerk_m_s3']:.4g} m/s³, move {e['move_time_s']:.4f} s, "
                  f"{1e3 * e['time_lost_s']:.2f} ms over the limit; {e['note']}."]
    own = calibration.klipper_recommended
    lines += ["", "## Recommendation", "", calibration.reason + ".", ""]
    if own is not None and own is not rec:
        lines += [f"Klipper's own selection on this spectrum: {_cost(own, calibration)}.", ""]
    x = suffix
    lines += [f"Files: `calibration{x}.json`, `calibration{x}.png` (spectrum and each "
              f"candidate's vibration reduction), `pareto{x}.png` (vibration against "
              "smoothing, the front, the choice and the runner-up), "
              f"`robustness{x}.png` (vibration left against a frequency error), "
              f"`klipper.cfg`{' (every axis calibrated together)' if x else ''}, "
              f"`shaper{x}.toml`.", ""]
    return "\n".join(lines)


def write_calibration(out, calibration: Calibration, sources: list[str], notes: list[str],
                      axis: str | None, suffix: str = "",
                      klipper: bool = True) -> dict[str, Path]:
    """Write the text outputs into the output folder ``out``; returns their paths.
    ``suffix`` names one axis's files among several (``calibration_x.json``); without
    ``klipper`` the caller writes one ``klipper.cfg`` for every axis."""
    summary = calibration_summary(calibration, sources, notes)
    paths = {"json": out.file(f"calibration{suffix}.json"),
             "report": out.file(f"report{suffix}.md"),
             "fragment": out.file(f"shaper{suffix}.toml")}
    write_text(paths["json"], json_text(summary))
    write_text(paths["report"], report_text(calibration, summary, suffix))
    write_text(paths["fragment"], shaper_fragment(calibration))
    if klipper:
        paths["klipper"] = out.file("klipper.cfg")
        write_text(paths["klipper"], klipper_section(calibration, axis))
    return paths


def write_klipper_config(out, per_axis: dict) -> Path:
    """One ``klipper.cfg`` for the axes calibrated together (:func:`klipper_config`)."""
    path = out.file("klipper.cfg")
    write_text(path, klipper_config(per_axis))
    return path
