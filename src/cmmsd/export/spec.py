"""What is exported to a machine: the controllers, the planned move, the sampling, and
where each number came from.

A :class:`ControllerExport` is what the code generators (:mod:`cmmsd.export.c_code`,
:mod:`cmmsd.export.st_code`) turn into code: acceleration feedback (eq. 2) with the
masses and PD gains a session learned (or a scenario's first guess), the cascade
baselines tuned by their stated rule on the same plant and drive, and the reference
move as the table of piecewise-constant-jerk segments the simulator evaluates. Every
number is checked finite here, once, so a generator never writes ``nan`` into code.

Pure: building one from a session reads no file (``cmmsd.io.export_files`` does).
"""

from __future__ import annotations

from ..boundary import checked, checked_fields

import math
import re
from dataclasses import dataclass, field

import numpy as np

from ..control import AccelerationFeedback, CascadeController, Supervision
from ..control.friction_feedforward import FrictionFeedforward
from ..control.baselines import BASELINE_DESCRIPTIONS, BASELINES, MarginRule, baseline, \
    tune_for_margins
from ..errors import ControlError, ParameterError
from ..model import Actuator, Chain
from ..trajectory import Move, plan_move
from ..trajectory.shapers import Shaper, ShapedMove, shape_move
from ..validation import positive

PRECISIONS = ("double", "float")
_CASCADE_NAME = re.compile(r"[a-z][a-z0-9-]{0,31}")
# a symbol prefix (axis_x_): a C and ST identifier part, ending with its separator
_PREFIX = re.compile(r"[a-z][a-z0-9]{0,15}(_[a-z0-9]{1,15}){0,3}_")


class ExportError(ParameterError):
    """A source that cannot be exported as asked."""


@checked_fields(ExportError)
@dataclass(frozen=True)
class CascadeExport:
    """One cascade baseline to export: its name (``pi-vff``), what it is, its gains."""

    name: str
    description: str
    controller: CascadeController

    def __post_init__(self) -> None:
        # the name becomes part of C and ST identifiers (CMMSD_CASCADE_PI_VFF)
        if not isinstance(self.name, str) or not _CASCADE_NAME.fullmatch(self.name):
            raise ExportError("cascade.name", self.name, "must be lower-case letters, digits "
                              "and '-', beginning with a letter (at most 32 characters)")
        if not isinstance(self.description, str):
            raise ExportError("cascade.description", self.description, "must be text")
        if not isinstance(self.controller, CascadeController):
            raise ExportError("cascade.controller", self.controller,
                              "must be a CascadeController")

    @property
    def identifier(self) -> str:
        """The name as a C / ST identifier part (``PI_VFF``)."""
        return self.name.replace("-", "_").upper()


@checked_fields(ExportError)
@dataclass(frozen=True)
class ControllerExport:
    """Everything a generated controller holds (SI units).

    Attributes:
        period: the sampling period ``Ts`` [s]; the step is called every Ts.
        n_masses: N, the chain's masses (N - 1 accelerometers, on masses 2..N).
        move: the planned move (jerk-limited, or shaped); its segment table is exported.
        acceleration_feedback: eq. (2) with the masses and PD gains to use.
        cascades: the cascade baselines (may be empty).
        force_limit: the command is clipped to +-force_limit [N] (inf: none).
        precision: "double" or "float", the generated code's default real type.
        source: what was exported (a session folder, a scenario file).
        provenance: ``(what, where it came from)`` lines for the generated header.
        notes: what the user must know before loading the code (a refused update, a
            baseline not exported, ...).
        supervision: the start check and non-finite hold the code runs under
            (:mod:`cmmsd.control.supervision`; default :meth:`Supervision.for_drive`).
        prefix: what every exported symbol begins with (``cmmsd_``; ``axis_x_`` for
            one axis of several linked into one program), macros in upper case.
        session_digest: the SHA-256 of the session state the controller comes from
            (hex; "" for a scenario): the logger writes it into every log it writes,
            so that ``cmmsd learn`` can tell which controller a log came from.
        friction_feedforward: the learned friction the acceleration feedback feeds
            forward from the move's velocity (:mod:`cmmsd.control.friction_feedforward`),
            or None (the code's terms are 0).
    """

    period: float
    n_masses: int
    move: Move | ShapedMove
    acceleration_feedback: AccelerationFeedback
    cascades: tuple[CascadeExport, ...] = ()
    force_limit: float = math.inf
    precision: str = "double"
    source: str = ""
    provenance: tuple[tuple[str, str], ...] = ()
    notes: tuple[str, ...] = ()
    move_description: str = ""
    supervision: Supervision = field(default_factory=Supervision.for_drive)
    prefix: str = "cmmsd_"
    session_digest: str = ""
    friction_feedforward: FrictionFeedforward | None = None
    segments: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        positive("period", self.period, ExportError)
        if isinstance(self.n_masses, bool) or not isinstance(self.n_masses, int) \
                or self.n_masses < 1:
            raise ExportError("n_masses", self.n_masses, "must be an integer >= 1")
        if not isinstance(self.acceleration_feedback, AccelerationFeedback):
            raise ExportError("acceleration_feedback", self.acceleration_feedback,
                              "must be an AccelerationFeedback")
        if len(self.acceleration_feedback.masses) != self.n_masses:
            raise ExportError("acceleration_feedback.masses", self.acceleration_feedback.masses,
                              f"must hold n_masses = {self.n_masses} masses")
        for cascade in self.cascades:
            if not isinstance(cascade, CascadeExport):
                raise ExportError("cascades", cascade, "must hold CascadeExport items")
        if not isinstance(self.move, (Move, ShapedMove)):
            raise ExportError("move", self.move, "must be a Move or a ShapedMove")
        segments = np.ascontiguousarray(self.move.segments(), dtype=float)
        if not np.all(np.isfinite(segments)):
            raise ExportError("move", self.move_description or self.move,
                              "has a segment that is not finite")
        if not np.all(np.diff(segments[:, 0]) >= 0):
            raise ExportError("move", self.move_description, "segment starts must not decrease")
        object.__setattr__(self, "segments", segments)
        if not (self.force_limit > 0):  # inf allowed; nan refused
            raise ExportError("force_limit", self.force_limit, "must be > 0 N (inf: none)")
        if self.precision not in PRECISIONS:
            raise ExportError("precision", self.precision, f"must be one of {PRECISIONS}")
        if not isinstance(self.supervision, Supervision):
            raise ExportError("supervision", self.supervision, "must be a Supervision")
        if self.friction_feedforward is not None and not isinstance(
                self.friction_feedforward, FrictionFeedforward):
            raise ExportError("friction_feedforward", self.friction_feedforward,
                              "must be a FrictionFeedforward or None")
        if not isinstance(self.session_digest, str) or not re.fullmatch(
                r"(|[0-9a-f]{64})", self.session_digest):
            raise ExportError("session_digest", self.session_digest,
                              "must be a SHA-256 in hex, or empty")
        if not isinstance(self.prefix, str) or not _PREFIX.fullmatch(self.prefix):
            raise ExportError("prefix", self.prefix, "must be lower-case letters and digits "
                              "in up to 4 words joined and ended by '_', beginning with a "
                              "letter (axis_x_)")

    @property
    def friction_terms(self) -> tuple[float, float, float]:
        """(b [N s/m], c [N], f_0 [N]) of the friction feed-forward; zeros without."""
        ff = self.friction_feedforward
        return (0.0, 0.0, 0.0) if ff is None else (ff.viscous, ff.coulomb, ff.offset)

    @property
    def identity(self) -> str:
        """What identifies the exported controller: the first 16 hex digits of the
        SHA-256 of its parameter blocks and its move's segment table (the same
        numbers, the same identity; the logger writes it into every log)."""
        import hashlib

        from .parameter_block import af_block, cascade_block

        digest = hashlib.sha256(af_block(self, self.session_digest or None))
        for cascade in self.cascades:
            digest.update(cascade_block(self, cascade, self.session_digest or None))
        digest.update(np.ascontiguousarray(self.segments).tobytes())
        return digest.hexdigest()[:16]

    @property
    def move_samples(self) -> int:
        """Samples until the move has ended (its last segment begins)."""
        return int(math.ceil(self.segments[-1, 0] / self.period)) + 1


@dataclass(frozen=True)
class Shaping:
    """How the move is shaped, as ``cmmsd calibrate`` recommends it (``shaper.toml``):
    an input shaper convolved with the bang-bang move (the shaper replaces the jerk
    limit, as in Klipper and the reproduction's shaper learning), or the jerk ramp of
    ``ramp_time`` [s] (the jerk becomes a_max / ramp_time). ``source`` says where it
    came from."""

    shaper: Shaper | None = None
    ramp_time: float | None = None
    source: str = ""

    def __post_init__(self) -> None:
        if (self.shaper is None) == (self.ramp_time is None):
            raise ExportError("shaping", self.source, "must give a shaper or a ramp time")
        if self.ramp_time is not None:
            positive("shaping.ramp_time", self.ramp_time, ExportError)


def planned_move(distance: float, v_max: float, a_max: float, jerk: float, start: float,
                 shaping: Shaping | None) -> tuple[Move | ShapedMove, str]:
    """The move to export, and what set its jerk or shape."""
    if shaping is None:
        return plan_move(distance, v_max, a_max, jerk, start=start), ""
    if shaping.shaper is not None:
        move = shape_move(plan_move(distance, v_max, a_max, start=start), shaping.shaper)
        return move, (f"shaped by {shaping.shaper.name} from {shaping.source} (a bang-bang "
                      "move convolved with it; the jerk limit is the shaper's)")
    ramp_jerk = a_max / shaping.ramp_time
    return plan_move(distance, v_max, a_max, ramp_jerk, start=start), (
        f"the jerk ramp of {shaping.ramp_time:.6g} s from {shaping.source}: "
        f"{ramp_jerk:.6g} m/s^3 at {a_max:g} m/s^2")


def _check_finite(name: str, value) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ExportError(name, value, "must be a number") from None
    if not math.isfinite(number):
        raise ExportError(name, value, "must be finite")
    return number


def acceleration_feedback_from(controller: dict, source: str) -> AccelerationFeedback:
    """The controller a session's ``parameters.json`` records, checked."""
    if not isinstance(controller, dict) or not controller.get("masses"):
        reason = controller.get("refused") if isinstance(controller, dict) else None
        raise ExportError("session", source, "holds no learned masses that passed its checks"
                          + (f" (the last update was refused: {reason})" if reason else "")
                          + ": learn from a log first (cmmsd learn), or export a scenario")
    masses = controller["masses"]
    if not isinstance(masses, list):
        raise ExportError("controller.masses", masses, "must be a list of masses [kg]")
    masses = tuple(_check_finite(f"controller.masses[{i}]", m) for i, m in enumerate(masses))
    k1 = _check_finite("controller.derivative_gain", controller.get("derivative_gain"))
    k2 = _check_finite("controller.proportional_gain", controller.get("proportional_gain"))
    try:
        return AccelerationFeedback(masses, k1, k2)
    except ControlError as error:
        raise ExportError(f"{source}: controller.{error.name}", error.value,
                          error.allowed) from None


# What `cmmsd export` accepts of a session's controller before writing it into code,
# whatever its files say (a state's SHA-256 can be recomputed by whoever edits it): the
# box below, gains that follow from the masses by the session's own rule, and a loop
# that the stability check finds stable again, now, on the drive the export is for.
MASS_BOX = (1e-6, 1e6)  # [kg]
EXPORT_SPECTRAL_RADIUS = 1.0  # the re-check's bound, as the session's guard (margin 0)


def revalidated_controller(controller: dict, settings, period: float, drive: Actuator,
                           source: str, anchor: dict | None = None,
                           unchecked: bool = False) -> tuple[AccelerationFeedback, str]:
    """The session's controller as it may be exported, and what was checked, in words.

    Refused (:class:`ExportError`, naming the value): masses outside
    :data:`MASS_BOX` or not finite; a bandwidth that is not finite or not below the
    Nyquist rate ``pi / period``; gains that are not ``from_bandwidth`` of the
    masses (an edited file); a jerk that is not finite and > 0; a controller the session
    could not check for stability (unless ``unchecked``); and one whose sampled loop on
    its own masses and on the session's anchor, through ``drive``, has a spectral radius
    of 1 or more (:class:`cmmsd.learning.StabilityGuard`, recomputed here)."""
    af = acceleration_feedback_from(controller, source)
    low, high = MASS_BOX
    for i, m in enumerate(af.masses):
        if not (low <= m <= high):
            raise ExportError(f"controller.masses[{i}]", m,
                              f"must be within [{low:g}, {high:g}] kg to be exported")
    bandwidth = _check_finite("controller.bandwidth", controller.get("bandwidth"))
    if not (0.0 < bandwidth < math.pi / period):
        raise ExportError("controller.bandwidth", bandwidth, f"must be in (0, pi / Ts = "
                          f"{math.pi / period:.6g}) rad/s")
    expected = AccelerationFeedback.from_bandwidth(af.masses, bandwidth)
    for name, have, want in (("derivative_gain", af.derivative_gain, expected.derivative_gain),
                             ("proportional_gain", af.proportional_gain,
                              expected.proportional_gain)):
        if not math.isclose(have, want, rel_tol=1e-12, abs_tol=0.0):
            raise ExportError(f"controller.{name}", have, f"must follow from the masses and "
                              f"the bandwidth ({want!r}); the file was edited or damaged")
    jerk = controller.get("jerk")
    if jerk is not None and not (_check_finite("controller.jerk", jerk) > 0):
        raise ExportError("controller.jerk", jerk, "must be > 0 m/s^3 or absent")
    stability = str(controller.get("stability"))
    n = len(af.masses)
    can_check = n == 1 or bool(settings.stiffnesses and settings.dampings)
    if not can_check:
        if not unchecked:
            raise ExportError("session", source, "cannot check the stability of its "
                              f"controller (no stiffnesses and dampings for its {n} masses: "
                              f"{stability}); give them (cmmsd learn --reconfigure "
                              "--stiffness --damping), or pass --unchecked to export it "
                              "anyway (stated in the code)")
        return af, ("NOT CHECKED: the session knows no stiffnesses and dampings; exported "
                    "with --unchecked")
    if not stability.startswith("checked"):
        raise ExportError("controller.stability", stability, "must say the session checked it")
    from ..learning import StabilityGuard

    guard = StabilityGuard(settings.stiffnesses, settings.dampings, bandwidth, period,
                           actuator=drive)
    plants = [af.masses] + ([anchor["masses"]] if isinstance(anchor, dict)
                            and isinstance(anchor.get("masses"), list)
                            and len(anchor["masses"]) == n else [])
    radii = [guard.spectral_radius(af.masses, plant) for plant in plants]
    worst = int(np.argmax(radii))
    if not radii[worst] < EXPORT_SPECTRAL_RADIUS:
        raise ExportError("controller", f"masses {list(af.masses)} kg",
                          f"gives an unstable loop on the plant of masses "
                          f"{list(map(float, plants[worst]))} kg through {_describe_drive(drive)} "
                          f"(spectral radius {radii[worst]:.6f} >= 1): not exported")
    where = "its masses" + (" and the session's anchor" if len(plants) > 1 else "")
    return af, (f"re-checked at export: spectral radius {max(radii):.6f} < 1 on {where}, "
                f"through {_describe_drive(drive)}, period {period:g} s; the session's "
                f"check: {stability}")


def tuned_cascades(chain: Chain, period: float, drive: Actuator, rule: MarginRule,
                   viscous: float) -> tuple[tuple[CascadeExport, ...], str]:
    """The baseline family tuned by ``rule`` on this plant and drive (as
    ``cmmsd reproduce`` tunes it), and the rule's description."""
    tuned = tune_for_margins(chain, period, drive, chain.total_mass, rule, viscous)
    return tuple(CascadeExport(name, BASELINE_DESCRIPTIONS[name], baseline(name, tuned))
                 for name in BASELINES), rule.describe()


@checked(ExportError)
def export_from_paper_scenario(scenario, source: str, precision: str = "double",
                               cascades: bool = True,
                               shaping: Shaping | None = None) -> ControllerExport:
    """The Section V controller before any learning: acceleration feedback with the
    scenario's initial masses and bandwidth, the eq. (6) jerk of those masses, and the
    baselines tuned on the scenario's chain and drive."""
    from ..learning import jerk_from_masses

    s = scenario
    masses = s.initial_masses
    controller = AccelerationFeedback.from_bandwidth(masses, s.bandwidth)
    jerk = jerk_from_masses(masses, s.chain.stiffnesses, s.a_max) if s.chain.n_masses > 1 \
        else math.inf
    move, shaped = planned_move(s.distance, s.v_max, s.a_max, jerk, 0.0, shaping)
    family, rule = (tuned_cascades(s.chain, s.period, s.drive, s.margin_rule,
                                   s.friction.viscous) if cascades else ((), "not exported"))
    provenance = (
        ("source", source),
        ("masses", f"the scenario's initial_masses {list(masses)} kg (nothing learned yet)"),
        ("PD gains", f"k_1 = 2 w m_1, k_2 = w^2 m_1 at w = {s.bandwidth:.6g} rad/s"),
        ("move", _describe_move(move)),
        ("jerk", shaped or (f"eq. (6) with the initial masses and stiffness "
                            f"{list(s.chain.stiffnesses)} N/m" if math.isfinite(jerk)
                            else "none (a rigid axis)")),
        ("cascades", f"tuned on the scenario's chain and drive: {rule}"),
        ("drive", f"force limit {s.drive.force_limit:g} N"),
    )
    return ControllerExport(period=s.period, n_masses=s.chain.n_masses, move=move,
                            acceleration_feedback=controller, cascades=family,
                            force_limit=s.drive.force_limit, precision=precision,
                            source=source, provenance=provenance,
                            move_description=_describe_move(move))


@checked(ExportError)
def export_from_session(parameters: dict, settings, period: float, *, source: str,
                        distance: float, v_max: float, a_max: float | None,
                        start: float = 0.0, force_limit: float = math.inf,
                        drive: Actuator | None = None, precision: str = "double",
                        cascades: bool = True, version: str = "",
                        shaping: Shaping | None = None, anchor: dict | None = None,
                        unchecked: bool = False) -> ControllerExport:
    """The controller a learning session applies (its ``parameters.json``), the move it
    plans (``distance``, ``v_max``, ``a_max`` [m, m/s, m/s^2] with the session's eq. (6)
    jerk, or a trapezoid when the session has none), and the baselines tuned on the
    learned chain (where the session knows its springs) and ``drive``.

    A session whose last update was refused exports the last controller that passed,
    and the notes say so. Every value is checked again before it is written
    (:func:`revalidated_controller`, on ``drive``), whatever the session's files say."""
    controller = parameters.get("controller") if isinstance(parameters, dict) else None
    drive = drive if drive is not None else Actuator()
    af, checked = revalidated_controller(controller, settings, period, drive, source,
                                         anchor, unchecked)
    n = len(af.masses)
    if n != settings.n_masses:
        raise ExportError("controller.masses", list(af.masses),
                          f"must hold the session's {settings.n_masses} masses")
    a_max = settings.a_max if a_max is None else a_max
    if a_max is None:
        raise ExportError("--a-max", None, "the session has no planner acceleration: give one")
    jerk = controller.get("jerk")
    jerk = math.inf if jerk is None else _check_finite("controller.jerk", jerk)
    move, shaped = planned_move(distance, v_max, a_max, jerk, start, shaping)
    notes = []
    refused = controller.get("refused")
    if refused:
        notes.append("the session's last update was refused (" + str(refused) + "); this is "
                     "the last controller that passed its checks, masses "
                     f"{[round(m, 6) for m in af.masses]} kg")
    if checked.startswith("NOT CHECKED"):
        notes.append("the stability of this controller was NOT CHECKED (the session knows "
                     "no stiffnesses and dampings); it was exported because --unchecked was "
                     "given")
    family: tuple[CascadeExport, ...] = ()
    rule_text = "not exported"
    if cascades and (n == 1 or (settings.stiffnesses and settings.dampings)):
        chain = Chain(af.masses, settings.stiffnesses, settings.dampings)
        learned = parameters.get("parameters", {})
        viscous = max(float(learned.get("viscous", 0.0)), 0.0) if isinstance(learned, dict) \
            else 0.0
        try:
            family, rule_text = tuned_cascades(chain, period, drive, MarginRule(), viscous)
        except ControlError as error:
            raise ExportError("cascades", f"{error.name}={error.value}", f"{error.allowed}; "
                              "pass --no-cascades to export acceleration feedback "
                              "alone") from None
        rule_text = f"tuned on the learned chain and the drive given: {rule_text}"
    elif cascades:
        notes.append("no cascade baseline: the session knows no stiffnesses and dampings to "
                     "tune it on (give them with cmmsd learn --stiffness --damping)")
    provenance = (
        ("source", source),
        ("session state", f"SHA-256 {parameters.get('state_sha256')}"),
        ("logs learned", ", ".join(map(str, parameters.get("logs", []))) or "none"),
        ("masses", f"{list(af.masses)} kg"),
        ("std", ", ".join(f"{k} {v:.4g}" for k, v in (parameters.get("std") or {}).items())),
        ("PD gains", f"k_1 = {af.derivative_gain!r} N s/m, k_2 = {af.proportional_gain!r} N/m"
                     f" (bandwidth {controller.get('bandwidth')} rad/s)"),
        ("stability", checked),
        ("move", _describe_move(move)),
        ("jerk", shaped or ("the session's eq. (6) jerk" if math.isfinite(jerk)
                            else "none recorded by the session: a trapezoid (bang-bang "
                                 "jerk)")),
        ("cascades", rule_text),
        ("drive", f"force limit {force_limit:g} N; cascades tuned for {_describe_drive(drive)}"),
        ("cmmsd", version),
    )
    state_digest = parameters.get("state_sha256")
    state_digest = state_digest if isinstance(state_digest, str) and re.fullmatch(
        r"[0-9a-f]{64}", state_digest) else ""
    return ControllerExport(period=period, n_masses=n, move=move, acceleration_feedback=af,
                            cascades=family, force_limit=force_limit, precision=precision,
                            source=source, provenance=provenance, notes=tuple(notes),
                            move_description=_describe_move(move),
                            session_digest=state_digest)


def _describe_move(move: Move | ShapedMove) -> str:
    base = move.move if isinstance(move, ShapedMove) else move
    text = (f"from {base.start:g} m by {base.distance:g} m, v_max {base.v_max:g} m/s, "
            f"a_max {base.a_max:g} m/s^2, j_max {base.j_max:g} m/s^3, "
            f"{move.duration:.6g} s")
    if isinstance(move, ShapedMove):
        text += f", shaped ({len(move.shaper.times)} impulses, {move.shaper.duration:.6g} s)"
    return text


def _describe_drive(drive: Actuator) -> str:
    return drive.describe()
