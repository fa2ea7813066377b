"""Learning sessions that persist across runs of a real machine.

A session folder holds ``state.json``: the pooled estimator's state (parameters, their
information matrix, equations seen), the settings it was created with, and the history
of every log ingested (by SHA-256, so a log is never counted twice and an interrupted run
resumes where it stopped). The file carries a schema version and the SHA-256 of its
payload. Writing is atomic and keeps the previous good state:

1. the new state goes to a temporary file, flushed and fsynced;
2. the current ``state.json`` is renamed to ``state.prev.json``;
3. the temporary file is renamed to ``state.json`` (and the folder fsynced).

A crash at any point leaves either the new or the previous state readable. On load, a
state whose checksum fails is set aside (``state.corrupt-N.json``) and the previous good
state is used, with a warning; a state of another schema version is refused with a
clear error and left untouched.

One writer at a time: every save holds the folder's OS lock (``cmmsd.io.locking``; the
command line holds it for the whole call, so a second ``cmmsd learn`` on the folder is
refused at once, naming the first), and a save refuses to replace a state that another
writer saved after this session was loaded: no log reported as ingested is ever lost.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import math

from ..errors import CmmsdError, ParameterError
from ..validation import float_tuple, non_negative, positive
from ..learning import (FrictionTerms, MassMapLearner, PooledEstimator, PooledLearner,
                        PooledState, StabilityGuard, identification_signals, jerk_from_masses)
from ..learning.uncertainty import (BLOCKS, MISMATCH_PROBABILITY, PooledUncertainty,
                                    consistency, correlated_pairs, partial_fit, pool,
                                    prediction, sandwich_fit)
from ..io.atomic import _fsync_directory, atomic_path
from ..io.locking import FolderLockedError, exclusive
from ..io.logs import LogSchema, builtin_schema, check_log_file, log_identity, read_log

SCHEMA_VERSION = 1
STATE = "state.json"
PREVIOUS = "state.prev.json"


class SessionError(ParameterError):
    """A session folder or state that cannot be used as asked."""


class SettingsDifferError(SessionError):
    """Settings asked of an existing session differ from those it was created with."""

    def __init__(self, folder: Path, changes: list[tuple[str, object, object]]) -> None:
        self.changes = changes
        shown = "; ".join(f"{name}: stored {_short(old)}, asked {_short(new)}"
                          for name, old, new in changes)
        super().__init__("session", str(folder), f"was created with other settings ({shown}); "
                         "nothing was changed. Drop the options to use the stored settings, "
                         "or pass --reconfigure to change them (recorded in its journal)")


@dataclass(frozen=True)
class SessionSettings:
    """How the session learns (fixed at its creation).

    Attributes:
        log_schema: a built-in schema name ("emps") or a path to a schema JSON.
        n_masses: masses of the chain (1 for a rigid axis such as EMPS).
        friction: estimate viscous, Coulomb and offset terms with the masses.
        cutoff, decimation: the preprocessing (see cmmsd.learning.identification_signals).
        prior_masses, prior_std: the prior of the masses [kg].
        measurement_std: sqrt(R) [N].
        bandwidth: the acceleration feedback's bandwidth [rad/s], for the controller
            written to parameters.json.
        a_max: the planner's acceleration [m/s^2], for the eq. (6) jerk (None: no jerk).
        stiffnesses, dampings: the chain's known springs [N/m] and dampers [N s/m]; the
            stiffnesses give the jerk, both the stability check of the new controller.
        map_coordinates, map_grid, own_coordinate, curvature_std: a workspace map of the
            masses instead of one set (see cmmsd.learning.MassMapLearner); the logs then
            carry ``position_<coordinate>`` for the coordinates other than the own one.
        estimator: "robust" (the default: :class:`cmmsd.learning.PooledLearner`, which
            bridges force spikes, leaves out NaN or stuck accelerometer samples, gates
            outliers, detects a change of the machine, rolls back implausible estimates
            and reports each in the history) or "idim" (the EMPS authors' IDIM-LS
            preparation with ``decimation``, nothing left out). A session saved before
            this setting existed keeps "idim".
        drive: the drive the new controller's stability is checked on: "realistic"
            (the default: one sample of computation delay and a 1500 Hz current loop,
            :meth:`cmmsd.model.Actuator.realistic`, as the cascades of ``cmmsd
            reproduce`` assume) or "ideal" (eq. (1) alone). A session saved before this
            setting existed keeps "ideal", how it was checked.
        change_budget: how far, relative, any mass may move from the session's anchor
            (its first trusted estimate, or the last change the user accepted) before a
            new controller needs ``accept_change``; a slow drift, a creeping sensor gain,
            adds up against it however small each step is.
    """

    log_schema: str = "emps"
    n_masses: int = 1
    friction: bool = True
    cutoff: float = 100.0
    decimation: int = 10
    prior_masses: tuple[float, ...] = (100.0,)
    prior_std: float = 1e6
    measurement_std: float = 2.0
    bandwidth: float = 2.0 * math.pi * 10.0
    a_max: float | None = None
    stiffnesses: tuple[float, ...] = ()
    dampings: tuple[float, ...] = ()
    map_coordinates: tuple[str, ...] = ()
    map_grid: tuple[tuple[float, ...], ...] = ()
    own_coordinate: str | None = None
    curvature_std: float = 150.0
    estimator: str = "robust"
    change_budget: float = 0.25
    drive: str = "realistic"
    schema_document: dict | None = None  # the schema file's content, copied at creation

    def __post_init__(self) -> None:
        for name in ("log_schema",):
            if not isinstance(getattr(self, name), str):
                raise SessionError(f"settings.{name}", getattr(self, name), "must be text")
        if not isinstance(self.friction, bool):
            raise SessionError("settings.friction", self.friction, "must be true or false")
        if self.drive not in DRIVES:
            raise SessionError("settings.drive", self.drive, f"must be one of {sorted(DRIVES)}")
        if isinstance(self.decimation, bool) or not isinstance(self.decimation, int) \
                or self.decimation < 1:
            raise SessionError("settings.decimation", self.decimation, "must be an integer >= 1")
        if not all(isinstance(c, str) for c in self.map_coordinates):
            raise SessionError("settings.map_coordinates", self.map_coordinates,
                               "must be coordinate names (text)")
        if self.own_coordinate is not None and not isinstance(self.own_coordinate, str):
            raise SessionError("settings.own_coordinate", self.own_coordinate,
                               "must be a coordinate name or null")
        if self.schema_document is not None and not isinstance(self.schema_document, dict):
            raise SessionError("settings.schema_document", self.schema_document,
                               "must be a schema object or null")
        for name in ("bandwidth", "a_max", "change_budget", "prior_std", "measurement_std",
                     "cutoff", "curvature_std"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool)
                                      or not isinstance(value, (int, float))):
                raise SessionError(f"settings.{name}", value, "must be a number")
        for i, nodes in enumerate(self.map_grid):
            float_tuple(f"settings.map_grid[{i}]", nodes, SessionError, min_length=1)
        if self.estimator not in ("robust", "idim"):
            raise SessionError("settings.estimator", self.estimator, "must be 'robust' or 'idim'")
        if isinstance(self.n_masses, bool) or not isinstance(self.n_masses, int) \
                or self.n_masses < 1:
            raise SessionError("settings.n_masses", self.n_masses, "must be an integer >= 1")
        object.__setattr__(self, "prior_masses", float_tuple(
            "settings.prior_masses", self.prior_masses, SessionError, min_length=1))
        for name in ("stiffnesses", "dampings"):
            object.__setattr__(self, name, float_tuple(f"settings.{name}", getattr(self, name),
                                                       SessionError))
        if len(self.prior_masses) != self.n_masses:
            raise SessionError("settings.prior_masses", self.prior_masses,
                               f"must hold {self.n_masses} masses")
        if self.stiffnesses and len(self.stiffnesses) != self.n_masses - 1:
            raise SessionError("settings.stiffnesses", self.stiffnesses,
                               f"must hold n_masses - 1 = {self.n_masses - 1} values [N/m]")
        if self.dampings and len(self.dampings) != len(self.stiffnesses):
            raise SessionError("settings.dampings", self.dampings,
                               "must hold one value per stiffness [N s/m]")
        if len(self.map_grid) != len(self.map_coordinates):
            raise SessionError("settings.map_grid", self.map_grid,
                               f"must hold one node list per map coordinate "
                               f"{self.map_coordinates}")
        if not (math.isfinite(self.bandwidth) and self.bandwidth > 0):
            raise SessionError("settings.bandwidth", self.bandwidth, "must be > 0 rad/s")
        if self.a_max is not None and not (math.isfinite(self.a_max) and self.a_max > 0):
            raise SessionError("settings.a_max", self.a_max, "must be > 0 m/s^2 or None")
        if not positive("settings.change_budget", self.change_budget, SessionError) < 10:
            raise SessionError("settings.change_budget", self.change_budget,
                               "must be a fraction > 0 (0.25: any mass may move 25 % from "
                               "the anchor)")
        for i, m in enumerate(self.prior_masses):  # finite floats already
            if m <= 0:
                raise SessionError(f"settings.prior_masses[{i}]", m, "must be a mass > 0 kg")
        for name in ("prior_std", "measurement_std", "cutoff", "curvature_std"):
            positive(f"settings.{name}", getattr(self, name), SessionError)
        for i, value in enumerate(self.stiffnesses):
            positive(f"settings.stiffnesses[{i}]", value, SessionError)
        for i, value in enumerate(self.dampings):
            non_negative(f"settings.dampings[{i}]", value, SessionError)

    @property
    def has_map(self) -> bool:
        return bool(self.map_coordinates)

    def to_dict(self) -> dict:
        return {"log_schema": self.log_schema, "n_masses": self.n_masses,
                "friction": self.friction, "cutoff": self.cutoff,
                "decimation": self.decimation, "prior_masses": list(self.prior_masses),
                "prior_std": self.prior_std, "measurement_std": self.measurement_std,
                "bandwidth": self.bandwidth, "a_max": self.a_max,
                "stiffnesses": list(self.stiffnesses), "dampings": list(self.dampings),
                "map_coordinates": list(self.map_coordinates),
                "map_grid": [list(g) for g in self.map_grid],
                "own_coordinate": self.own_coordinate, "curvature_std": self.curvature_std,
                "estimator": self.estimator, "change_budget": self.change_budget,
                "drive": self.drive, "schema_document": self.schema_document}

    @classmethod
    def from_dict(cls, data: dict) -> "SessionSettings":
        if not isinstance(data, dict):
            raise SessionError("settings", type(data).__name__, "must be an object")
        data = dict(data)
        data.setdefault("estimator", "idim")  # how a session saved before the setting learned
        data.setdefault("drive", "ideal")  # and how it checked stability
        for key in ("prior_masses", "stiffnesses", "dampings", "map_coordinates", "map_grid"):
            if key in data and not isinstance(data[key], (list, tuple)):
                raise SessionError(f"settings.{key}", data[key], "must be a list")
            if key in data:
                data[key] = tuple(data[key])
        if "map_grid" in data:
            for i, nodes in enumerate(data["map_grid"]):
                if not isinstance(nodes, (list, tuple)):
                    raise SessionError(f"settings.map_grid[{i}]", nodes, "must be a list")
            data["map_grid"] = tuple(tuple(g) for g in data["map_grid"])
        try:
            return cls(**data)
        except TypeError as error:
            raise SessionError("settings", sorted(data), f"are not session settings ({error})") \
                from None

    def new_map_learner(self) -> MassMapLearner:
        return MassMapLearner(self.map_coordinates, tuple(np.array(g) for g in self.map_grid),
                              self.prior_masses, min(self.prior_std, 1e4), self.curvature_std,
                              self.measurement_std,
                              friction=FrictionTerms(deadband=1e-3) if self.friction else None,
                              cutoff=self.cutoff, own_coordinate=self.own_coordinate)

    def schema(self) -> LogSchema:
        if self.schema_document is not None:  # the copy: the session reads its logs the
            return LogSchema.from_dict(self.schema_document, self.log_schema)  # same anywhere
        path = Path(self.log_schema)
        return LogSchema.from_file(path) if path.suffix == ".json" else builtin_schema(
            self.log_schema)

    def with_schema_copied(self) -> "SessionSettings":
        """These settings with a schema file's content copied in (validated), so the
        session does not depend on the file, nor on the folder it is run from."""
        if self.schema_document is not None or Path(self.log_schema).suffix != ".json":
            if self.schema_document is None:
                builtin_schema(self.log_schema)  # a typo is refused before any folder exists
            return self
        return dataclasses.replace(self, schema_document=read_schema_document(self.log_schema))

    def difference(self, other: "SessionSettings") -> list[tuple[str, object, object]]:
        """(setting, self's value, other's value) for every setting that differs."""
        mine, theirs = self.comparable(), other.comparable()
        return [(key, mine[key], theirs[key]) for key in mine if mine[key] != theirs[key]]

    def comparable(self) -> dict:
        """The settings as compared: a schema by its content, not by its file's name."""
        data = self.to_dict()
        if data["schema_document"] is not None:
            data["log_schema"] = data.pop("schema_document")
        else:
            del data["schema_document"]
        return data

    def terms(self) -> FrictionTerms | None:
        return FrictionTerms() if self.friction else None

    def new_learner(self) -> PooledLearner | MassMapLearner | None:
        """The learner of a robust or map session (None for "idim")."""
        if self.has_map:
            return self.new_map_learner()
        if self.estimator == "robust":
            return PooledLearner(self.prior_masses, min(self.prior_std, 1e4),
                                 self.measurement_std,
                                 friction=FrictionTerms(deadband=1e-3) if self.friction else None,
                                 cutoff=self.cutoff)
        return None

    def new_estimator(self) -> PooledEstimator:
        """The plain estimator of an "idim" session."""
        names = [f"m{i + 1}" for i in range(self.n_masses)]
        n_terms = 0
        if self.friction:
            names += FrictionTerms().names()
            n_terms = 3
        masses = list(self.prior_masses) + [0.0] * n_terms
        return PooledEstimator(names, masses, [self.prior_std] * len(names),
                               self.measurement_std)


# what a session may change after its creation (``cmmsd learn --reconfigure``): how new
# logs are read, and the controller written from what is learned. The others define what
# the estimator's state means (its parameters and their prior); changing them needs a new
# session (``cmmsd session reset``).
RECONFIGURABLE = frozenset({"log_schema", "schema_document", "bandwidth", "a_max",
                            "stiffnesses", "dampings", "change_budget", "drive"})
DRIVES = ("realistic", "ideal")  # what each one is: drive_actuator(name).describe()


def drive_actuator(name: str):
    """The drive a session checks stability on (``SessionSettings.drive``)."""
    from ..model import Actuator

    return Actuator.realistic() if name == "realistic" else Actuator()


def read_schema_document(path: str | os.PathLike[str]) -> dict:
    """A log schema file's content, validated (:class:`LogSchema`)."""
    from ..io.bounded import read_text

    text = read_text(path, "schema", name="schema", error=SessionError)
    try:
        document = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as error:
        raise SessionError("schema", str(path), f"could not be read ({error})") from None
    LogSchema.from_dict(document, str(path))
    return document


@dataclass
class Session:
    folder: Path
    settings: SessionSettings
    estimator: PooledEstimator
    history: list[dict] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    learner: PooledLearner | MassMapLearner | None = None
    applied: dict | None = None  # the last controller that passed the stability check
    seen: str | None = None  # SHA-256 of the state this session loaded or last saved
    anchor: dict | None = None  # masses drift cannot move: the first trusted estimate
    journal: list[dict] = field(default_factory=list)  # creation, reconfigurations, flags

    @property
    def saved(self) -> bool:
        """False for a new session not yet written (its folder is made by its first log)."""
        return self.seen is not None

    def ingested(self, digest: str) -> bool:
        return any(entry["sha256"] == digest for entry in self.history)


def _payload(session: Session) -> dict:
    state = session.estimator.state
    return {"schema_version": SCHEMA_VERSION, "settings": session.settings.to_dict(),
            "names": list(state.names), "mean": state.mean.tolist(),
            "information": state.information.tolist(), "n_equations": state.n_equations,
            "iterations": state.iterations, "history": session.history,
            "applied": session.applied, "anchor": session.anchor,
            "journal": session.journal}


def _digest(payload: dict) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def save(session: Session) -> Path:
    """Write the state atomically, keeping the previous good one as state.prev.json,
    under the folder's lock; refused when another writer saved since this session was
    loaded (its work would be lost)."""
    payload = _payload(session)
    digest = _digest(payload)
    document = {"payload": payload, "sha256": digest}
    target = session.folder / STATE
    with exclusive(session.folder, "session"):
        on_disk = _recorded_digest(target)
        if on_disk is not None and on_disk != session.seen:  # seen None: created meanwhile
            who = _creator(target) if session.seen is None else None
            raise SessionError("session", str(session.folder),
                               ("was created by another writer meanwhile" + (
                                   f" ({who})" if who else "") if session.seen is None else
                                "was changed by another writer since it was opened")
                               + "; nothing of this call was saved: open the session again "
                               "and repeat it")
        with atomic_path(target.with_name(".state.next.json")) as temporary:
            temporary.write_text(json.dumps(document, indent=1), encoding="utf-8")
        staged = target.with_name(".state.next.json")
        if target.exists():
            os.replace(target, session.folder / PREVIOUS)
        os.replace(staged, target)
        _fsync_directory(session.folder)
    session.seen = digest
    return target


def _creator(path: Path) -> str | None:
    """Who created the session at ``path``, from its journal (None if it does not say)."""
    from ..io.bounded import read_text

    try:
        journal = json.loads(read_text(path, "state", error=SessionError))["payload"]["journal"]
        created = next(e for e in journal if e.get("action") == "created")
        return f"{created['by']}, at {created['time']}" if created.get("by") else None
    except (OSError, ValueError, KeyError, TypeError, StopIteration, RecursionError):
        return None


def _recorded_digest(path: Path) -> str | None:
    from ..io.bounded import read_text

    try:
        return json.loads(read_text(path, "state", error=SessionError)).get("sha256")
    except (OSError, ValueError, AttributeError, RecursionError):  # SessionError included
        return None


def _parse(path: Path) -> dict:
    from ..io.bounded import read_text

    text = read_text(path, "state", name=str(path), error=SessionError)
    try:
        document = json.loads(text)
        payload = document["payload"]
        recorded = document["sha256"]
    except (json.JSONDecodeError, KeyError, TypeError, RecursionError) as error:
        raise SessionError(str(path), "unreadable", f"is not a session state ({error})") from None
    if _digest(payload) != recorded:
        raise SessionError(str(path), "checksum mismatch", "is corrupted (its SHA-256 does not "
                           "match its content)")
    return payload


def _field_error(field_name: str, value, allowed: str) -> SessionError:
    return SessionError(f"state.json: {field_name}", value, allowed)


def _number(field_name: str, value, *, integer: bool = False, positive_only: bool = False):
    kinds = (int,) if integer else (int, float)
    if isinstance(value, bool) or not isinstance(value, kinds) or not math.isfinite(value) \
            or (positive_only and value <= 0) or (integer and value < 0):
        raise _field_error(field_name, value, "must be a finite " + (
            "whole number >= 0" if integer else "number > 0" if positive_only else "number"))
    return value


def _masses(field_name: str, value, n: int | None) -> None:
    if not isinstance(value, list) or (n is not None and len(value) != n) or not value:
        raise _field_error(field_name, value, f"must be a list of {n or 'the'} masses [kg]")
    for i, m in enumerate(value):
        _number(f"{field_name}[{i}]", m, positive_only=True)


def _check_payload(payload) -> None:
    """Every field of a state a crafted or damaged file could get wrong (its SHA-256
    can be recomputed by whoever edits it), checked for type and range, so that each
    gives a typed error naming the field instead of a traceback later."""
    if not isinstance(payload, dict):
        raise _field_error("payload", type(payload).__name__, "must be an object")
    for key, kind in (("settings", dict), ("names", list), ("mean", list),
                      ("information", list), ("history", list)):
        if not isinstance(payload.get(key), kind):
            raise _field_error(key, payload.get(key), f"must be a {kind.__name__}")
    names = payload["names"]
    if not all(isinstance(n, str) for n in names):
        raise _field_error("names", names, "must be parameter names (text)")
    size = len(names)
    if len(payload["mean"]) != size:
        raise _field_error("mean", payload["mean"], f"must hold {size} numbers")
    for i, value in enumerate(payload["mean"]):
        _number(f"mean[{i}]", value)
    information = payload["information"]
    if len(information) != size or not all(isinstance(r, list) and len(r) == size
                                           for r in information):
        raise _field_error("information", "(matrix)", f"must be a {size} x {size} matrix")
    for i, row in enumerate(information):
        for j, value in enumerate(row):
            _number(f"information[{i}][{j}]", value)
    _number("n_equations", payload.get("n_equations"), integer=True)
    _number("iterations", payload.get("iterations"), integer=True)
    for i, entry in enumerate(payload["history"]):
        where = f"history[{i}]"
        if not isinstance(entry, dict):
            raise _field_error(where, entry, "must be an object")
        for key in ("log", "sha256"):
            if not isinstance(entry.get(key), str) or not entry[key]:
                raise _field_error(f"{where}.{key}", entry.get(key), "must be text")
        _number(f"{where}.period", entry.get("period"), positive_only=True)
        parameters = entry.get("parameters")
        if not isinstance(parameters, dict) or set(parameters) != set(names):
            raise _field_error(f"{where}.parameters", parameters,
                               f"must give every parameter {names}")
        for name, value in parameters.items():
            _number(f"{where}.parameters.{name}", value)
        for key in ("events",):
            if key in entry and not isinstance(entry[key], list):
                raise _field_error(f"{where}.{key}", entry[key], "must be a list")
        for key in ("std", "own_fit", "consistency", "refused_change"):
            if entry.get(key) is not None and not isinstance(entry[key], dict):
                raise _field_error(f"{where}.{key}", entry[key], "must be an object or null")
        change = entry.get("refused_change")
        if change is not None:
            _masses(f"{where}.refused_change.masses", change.get("masses"), None)
            _masses(f"{where}.refused_change.anchor", change.get("anchor"), None)
            _number(f"{where}.refused_change.change", change.get("change"))
    applied = payload.get("applied")
    if applied is not None:
        if not isinstance(applied, dict):
            raise _field_error("applied", applied, "must be an object or null")
        if "masses" in applied:
            _masses("applied.masses", applied["masses"], None)
            for key in ("derivative_gain", "proportional_gain", "bandwidth"):
                _number(f"applied.{key}", applied.get(key), positive_only=True)
            if applied.get("jerk") is not None:
                _number("applied.jerk", applied["jerk"], positive_only=True)
        for key in ("refused", "stability"):
            if applied.get(key) is not None and not isinstance(applied[key], str):
                raise _field_error(f"applied.{key}", applied[key], "must be text or null")
    anchor = payload.get("anchor")
    if anchor is not None:
        if not isinstance(anchor, dict):
            raise _field_error("anchor", anchor, "must be an object or null")
        _masses("anchor.masses", anchor.get("masses"), None)
        if anchor.get("commissioned") is not None:
            _masses("anchor.commissioned", anchor["commissioned"], len(anchor["masses"]))
        if not isinstance(anchor.get("source"), str):
            raise _field_error("anchor.source", anchor.get("source"), "must be text")
    journal = payload.get("journal", [])
    if not isinstance(journal, list) or not all(isinstance(e, dict) for e in journal):
        raise _field_error("journal", journal, "must be a list of objects")


def _restore(folder: Path, payload: dict, warnings: list[str]) -> Session:
    version = payload.get("schema_version") if isinstance(payload, dict) else None
    if version != SCHEMA_VERSION:
        raise SessionError(str(folder / STATE), f"schema_version {version}",
                           f"must be {SCHEMA_VERSION}; this cmmsd cannot read that session "
                           "(nothing was changed)")
    _check_payload(payload)
    settings = SessionSettings.from_dict(payload["settings"])
    n = settings.n_masses
    for key, value in (("applied.masses", (payload.get("applied") or {}).get("masses")),
                       ("anchor.masses", (payload.get("anchor") or {}).get("masses"))):
        if value is not None and len(value) != n:
            raise _field_error(key, value, f"must hold the session's {n} masses")
    learner = settings.new_learner()
    estimator = learner.estimator if learner else settings.new_estimator()
    if list(estimator.state.names) != payload["names"]:
        raise SessionError(str(folder / STATE), payload["names"],
                           f"do not match the settings' parameters {list(estimator.state.names)}")
    estimator.state = PooledState(mean=np.array(payload["mean"]),
                                  information=np.array(payload["information"]),
                                  names=tuple(payload["names"]),
                                  n_equations=payload["n_equations"],
                                  iterations=payload["iterations"])
    return Session(folder, settings, estimator, list(payload["history"]), warnings,
                   learner=learner, applied=payload.get("applied"), seen=_digest(payload),
                   anchor=payload.get("anchor"), journal=list(payload.get("journal", [])))


def has_state(folder: str | os.PathLike[str]) -> bool:
    """Whether ``folder`` holds a session (a state, its previous one, or a staged save)."""
    folder = Path(folder)
    return any((folder / name).exists() for name in (STATE, PREVIOUS, ".state.next.json"))


def open_session(folder: str | os.PathLike[str],
                 settings: SessionSettings | None = None, *,
                 read_only: bool = False) -> Session:
    """Load the session in ``folder``, or begin one with ``settings`` if there is none
    (kept in memory: the folder and its state are written by the first log ingested, so
    a call that fails before leaves nothing behind); then, unless another process is
    writing there, tidy what a killed writer left: temporary files, and a
    parameters.json older than the state.

    ``read_only``: load without writing anything, not even a lock (for ``session show``
    and ``export``, also of a folder the user may not write): a damaged state falls back
    on the previous good one in memory, with a warning, and nothing is tidied."""
    if read_only:
        return _read_session(Path(folder))
    session = _open_session(Path(folder), settings)
    if not session.saved:
        return session
    if settings is not None:
        changes = session.settings.difference(settings.with_schema_copied())
        if changes:
            raise SettingsDifferError(session.folder, changes)
    try:
        with exclusive(session.folder, "session"):
            _tidy(session)
    except FolderLockedError:
        pass  # its writer tidies after itself
    return session


def _read_session(folder: Path) -> Session:
    warnings: list[str] = []
    candidates = [(folder / STATE, None),
                  (folder / ".state.next.json", "an interrupted save's staged state is used"),
                  (folder / PREVIOUS, "the previous good state is used")]
    first_error = None
    for path, note in candidates:
        if not path.exists():
            continue
        try:
            session = _restore(folder, _parse(path), warnings)
        except SessionError as error:
            if "schema_version" in str(error.value):
                raise
            first_error = first_error or error
            continue
        if path.name != STATE:
            reason = f" ({first_error.allowed})" if first_error else " (missing)"
            session.warnings.append(f"{STATE} could not be used{reason}; {note} (read "
                                    "only: nothing was changed)")
        return session
    if first_error is not None:
        raise first_error
    raise SessionError("session", str(folder), "holds no session (no state.json)")


def _tidy(session: Session) -> None:
    for leftover in session.folder.glob(".*.tmp"):  # atomic writes a kill interrupted
        with contextlib.suppress(OSError):
            leftover.unlink()
    parameters = session.folder / "parameters.json"
    if parameters.exists():
        from ..io.bounded import read_text

        try:
            recorded = json.loads(read_text(parameters, "session file",
                                            error=SessionError)).get("state_sha256")
        except (OSError, ValueError, AttributeError, RecursionError):
            recorded = None
        if recorded != session.seen:
            write_parameters(session)
            session.warnings.append("parameters.json did not belong to the saved state (a "
                                    "writer was stopped between the two); it was written anew")


def _open_session(folder: Path, settings: SessionSettings | None) -> Session:
    current, previous = folder / STATE, folder / PREVIOUS
    staged = folder / ".state.next.json"
    warnings: list[str] = []
    if not current.exists() and staged.exists():
        # a crash between the two renames: the staged file is complete (it was fsynced)
        try:
            _parse(staged)
            os.replace(staged, current)
            warnings.append(f"completed an interrupted save ({staged.name} -> {STATE})")
        except SessionError:
            staged.unlink()
    if current.exists():
        try:
            session = _restore(folder, _parse(current), warnings)
        except SessionError as error:
            if "schema_version" in str(error.value) or not previous.exists():
                raise
            n = 1
            while (folder / f"state.corrupt-{n}.json").exists():
                n += 1
            os.replace(current, folder / f"state.corrupt-{n}.json")
            warnings.append(f"{STATE} was corrupted ({error.allowed}); it was kept as "
                            f"state.corrupt-{n}.json and the previous good state is used")
            session = _restore(folder, _parse(previous), warnings)
            save(session)
            return session
        _check_fallback(session, previous)
        return session
    if previous.exists():
        warnings.append(f"{STATE} was missing; the previous good state is used")
        return _restore(folder, _parse(previous), warnings)
    if settings is None:
        raise SessionError("session", str(folder), "has no state; create it with settings")
    if folder.exists() and not folder.is_dir():
        raise OSError(17, "File exists", str(folder))
    if folder.is_dir():
        from ..io.outputs import _user_entries

        entries = [e for e in _user_entries(folder) if not e.startswith("reset-")]
        if entries:
            raise SessionError("session", str(folder), f"is not a session folder and not "
                               f"empty ({', '.join(entries[:5])}); give a new or empty folder")
    settings = settings.with_schema_copied()
    learner = settings.new_learner()
    session = Session(folder, settings, learner.estimator if learner else settings.new_estimator(),
                      [], warnings, learner=learner)
    import sys

    session.journal.append({"time": _now(), "action": "created",
                            "by": f"process {os.getpid()} ("
                                  + " ".join([Path(sys.argv[0]).name] + sys.argv[1:3]) + ")",
                            "detail": "settings fixed: " + _describe(settings.comparable())})
    return session


def _now() -> str:
    import time

    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


def _describe(settings: dict) -> str:
    return ", ".join(f"{key} {value}" for key, value in settings.items()
                     if key != "log_schema" or not isinstance(value, dict)) + (
        "" if not isinstance(settings.get("log_schema"), dict) else ", log_schema (copied)")


def reconfigure(session: Session, settings: SessionSettings) -> list[tuple[str, object, object]]:
    """Change the session's settings to ``settings`` (``cmmsd learn --reconfigure``):
    only what :data:`RECONFIGURABLE` allows; recorded in the journal; the controller is
    written anew from what is learned. Returns the changes."""
    settings = settings.with_schema_copied()
    changes = session.settings.difference(settings)
    fixed = [c for c in changes if c[0] not in RECONFIGURABLE]
    if fixed:
        raise SessionError("--reconfigure", ", ".join(name for name, _, _ in fixed),
                           "cannot change on an existing session: they define what its "
                           "learned state means (stored " + "; ".join(
                               f"{n} {a}" for n, a, _ in fixed) + "); start a new session "
                           "(another folder, or `cmmsd session reset`)")
    if not changes:
        return []
    session.settings = settings
    session.journal.append({"time": _now(), "action": "reconfigured", "detail": "; ".join(
        f"{name}: {_short(old)} -> {_short(new)}" for name, old, new in changes)})
    if session.history:
        session.applied = _controller(session)
    save(session)
    return changes


def _short(value) -> str:
    return "(schema content)" if isinstance(value, dict) else str(value)


def _check_fallback(session: Session, previous: Path) -> None:
    """The previous good state is what a damaged state.json falls back on: verify it on
    every open, and say so when it is gone or damaged (the next save restores it)."""
    if previous.exists():
        try:
            _parse(previous)
        except SessionError as error:
            session.warnings.append(f"{PREVIOUS} is damaged ({error.allowed}): a damaged "
                                    f"{STATE} would have no fallback until the next save")
    elif session.history:
        session.warnings.append(f"{PREVIOUS} is missing: a damaged {STATE} would have no "
                                "fallback until the next save")


def ingest(session: Session, log: str | os.PathLike[str]) -> bool:
    """Update the session with one log; False when that log was ingested before.

    A log never moves the anchor past the change budget by itself: an update beyond it
    is refused and recorded as the log's ``refused_change``, which only
    :func:`accept_refused_change` (``cmmsd learn SESSION --accept-change``) applies, one
    named change at a time, so no call can walk the anchor."""
    path = Path(log)
    check_log_file(path)  # a device, FIFO or huge file is refused before it is read
    try:
        with open(path, "rb") as handle:  # the checksum kept in the history, streamed
            digest = hashlib.file_digest(handle, "sha256").hexdigest()
    except OSError as error:
        raise SessionError("log", str(path), f"could not be read ({error})") from None
    if session.ingested(digest):
        return False
    trial = read_log(path, session.settings.schema())
    if trial.n_masses != session.settings.n_masses:
        raise SessionError(f"{path.name}", f"{trial.n_masses} masses",
                           f"must match the session's {session.settings.n_masses}")
    entry = {"log": path.name, "sha256": digest, "period": trial.period}
    identity = log_identity(path)
    if identity is not None:
        # the exported logger names the session state its controller came from: a log
        # of another state's controller (an older export, another session) is learned
        # from, and said so
        entry["identity"] = {**identity, "applied": session.seen,
                             "matches": identity["session"] == session.seen}
        if not entry["identity"]["matches"]:
            session.warnings.append(
                f"{path.name} was written by the controller of export {identity['export']} "
                f"(session state {identity['session'] or 'none: a scenario export'}), not "
                f"by the one this session applies (state {session.seen}); it is learned "
                "from as a log of that controller")
    before_state = session.estimator.state  # what the logs before this one taught
    if session.learner is not None:
        learner = session.learner
        learner.events = []
        before = session.estimator.state.n_equations
        try:
            learner.update(trial, None)
        except CmmsdError as error:
            raise SessionError(path.name, "log", f"cannot be learned from ({error})") from None
        state = session.estimator.state
        entry["events"] = list(learner.events)
        entry["equations"] = int(state.n_equations - before)
        equations = getattr(learner, "last_equations", None) if not session.settings.has_map \
            else None  # a map's rows are its nodes: one log does not determine them all
    else:
        observation, names, force = identification_signals(
            trial, session.settings.terms(), cutoff=session.settings.cutoff,
            decimation=session.settings.decimation)
        state = session.estimator.update(observation, force)
        entry["equations"] = int(force.size)
        equations = (observation, force)
    if entry["equations"] == 0:
        # nothing was learned: recording the log as ingested would hide it for good
        raise SessionError(path.name, "0 equations", "taught the session nothing (every "
                           "sample was left out: see the events above, the schema's "
                           "signals and scales); it is not recorded as ingested")
    entry["parameters"] = state.as_dict()
    if equations is not None and len(equations[1]):
        _check_against_the_session(session, entry, *equations, before_state)
    elif session.settings.has_map:
        entry["check"] = ("not checked: a map's parameters are its nodes' masses, and one "
                          "log does not determine them all")
    session.history.append(entry)
    entry["std"] = uncertainty_report(session)["std"]  # as reported after this log
    session.applied = _controller(session)
    save(session)
    return True


class NoChangeToAcceptError(SessionError):
    """``--accept-change`` with no refused change of the last log to apply."""


def pending_change(session: Session) -> dict | None:
    """The change the last log's update was refused for (beyond the change budget),
    still to accept; None when there is none (the last update passed, was refused for
    another reason, or its change was accepted already)."""
    if not session.history:
        return None
    entry = session.history[-1]
    change = entry.get("refused_change")
    if not isinstance(change, dict) or entry.get("accept_change"):
        return None
    return change


def accept_refused_change(session: Session) -> dict:
    """Apply the one change the last log's update was refused for because it moved the
    masses beyond the change budget from the anchor (the machine really changed): that
    candidate, and nothing else, becomes the new anchor, recorded in the log's entry and
    the journal. It still has to pass the stability check on its own spread, on the
    masses last applied and on the masses as commissioned (the first trusted estimate,
    which no accepted change moves); a refusal for instability cannot be accepted (the change is
    then not applied, ``accepted`` False, and the session's controller says why).
    Returns ``{"log", "masses", "anchor", "change", "accepted", "applied"}``."""
    change = pending_change(session)
    if change is None:
        last = session.history[-1] if session.history else None
        why = ("the session has learned no log" if last is None else
               f"the last log ({last['log']}) was accepted already" if last.get("accept_change")
               else f"the last log's update ({last['log']}) was not refused for the change "
                    "budget" + (f" (it was refused: {session.applied.get('refused')}, which "
                                "--accept-change cannot override)"
                                if session.applied and session.applied.get("refused") else ""))
        raise NoChangeToAcceptError("--accept-change", "given", f"has nothing to accept: {why}")
    masses = session.estimator.state.mean[:session.settings.n_masses]
    if not np.array_equal(masses, np.asarray(change["masses"], dtype=float)):
        raise SessionError("--accept-change", change["masses"], "is not what the session "
                           f"holds now ({masses.tolist()}): nothing was changed")
    entry = session.history[-1]
    applied = _controller(session, accept_change=True)
    session.applied = applied
    accepted = not applied.get("refused")
    if accepted:  # else unstable where the machine was: the change is not applied
        entry["accept_change"] = True
    session.journal.append({"time": _now(), "action": "change accepted" if accepted else
                            "change to accept refused", "detail": (
        f"{entry['log']}: masses {change['anchor']} -> {change['masses']} kg, "
        f"{change['change']:.1%} from the anchor, beyond the budget of "
        f"{session.settings.change_budget:.0%}" + ("" if accepted else
                                                   f"; refused: {applied['refused']}"))})
    save(session)
    return {"log": entry["log"], "masses": change["masses"], "anchor": change["anchor"],
            "change": change["change"], "accepted": accepted, "applied": applied}


def _check_against_the_session(session: Session, entry: dict, observation, force,
                               before_state: PooledState) -> None:
    """The log checked against what the logs before it taught, recorded in its entry:

    - ``prediction``: how well the estimate before this log predicts its force (fit
      percentage, residual RMS, the residual's autocorrelation), for every log;
    - ``own_fit``: the log's own fit with its sandwich covariance, when it determines
      every parameter; else ``partial_fit``: the combinations it does determine (a
      one-way move: Coulomb friction plus the offset, not each) and their fit;
    - ``consistency`` and ``mismatch``: the own (or partial) fit against the logs' own
      fits pooled (or, where no log had a full own fit, the session's estimate before
      this log, information-based) beyond both uncertainties; ``check`` says which
      comparison was made, or why none could be (the first log, or nothing determined).
    """
    names = list(before_state.names)
    if session.history:
        entry["prediction"] = prediction(observation, force, before_state.mean).to_dict()
    fit = sandwich_fit(observation, force)
    partial = None if fit is not None else partial_fit(observation, force)
    entry["own_fit"] = None if fit is None else {
        "mean": fit.mean.tolist(), "covariance": fit.covariance.tolist(),
        "inflation": fit.inflation.tolist(), "residual_std": fit.residual_std}
    if partial is not None:
        entry["partial_fit"] = {"directions": partial.directions.tolist(),
                                "mean": partial.fit.mean.tolist(),
                                "covariance": partial.fit.covariance.tolist(),
                                "residual_std": partial.fit.residual_std,
                                "rank": partial.rank, "parameters": len(names)}
    if fit is None and partial is None:
        entry["check"] = ("not checked: the log alone determines no combination of the "
                          "parameters")
        return
    before = robust_uncertainty(session)
    if before is not None:
        mean_b, cov_b = before.mean, before.scaled_covariance
        against = f"the {sum(bool(e.get('own_fit')) for e in session.history)} logs' own fits pooled"
    elif session.history:
        mean_b, cov_b = before_state.mean, before_state.covariance
        against = (f"the session's estimate after the {len(session.history)} logs before it "
                   "(information-based: no log had a full own fit)")
    else:
        entry["check"] = "not checked: the first log has nothing before it to agree with"
        return
    if fit is not None:
        mine, mine_cov, theirs, theirs_cov = fit.mean, fit.covariance, mean_b, cov_b
        what, labels = "its own estimate", names
    else:
        mine, mine_cov = partial.fit.mean, partial.fit.covariance
        theirs, theirs_cov = partial.of(mean_b, cov_b)
        what = (f"its estimate of the {partial.rank} of {len(names)} parameter combinations "
                "it determines alone")
        labels = [_combination(partial.directions[:, j], names) for j in range(partial.rank)]
    check = consistency(mine, mine_cov, theirs, theirs_cov)
    entry["consistency"] = {"chi2": check.chi2, "dof": check.dof,
                            "probability": check.probability, "against": against}
    entry["check"] = (f"{what} against {against}: chi-square {check.chi2:.3g} on {check.dof} "
                      "degrees of freedom" + (
                          "" if fit is not None else
                          "; the reported std (the logs' own fits pooled) did not take this "
                          "log in: it has no full own fit" if before is not None else
                          "; the reported std is information-based (no log has a full own "
                          "fit): it took this log in as if its residuals were independent, "
                          "so it is too small by the residuals' correlation"))
    if check.probability < MISMATCH_PROBABILITY:
        worst = labels[check.worst]
        unit = parameter_unit(worst) if fit is not None else ""
        sd_mine = math.sqrt(mine_cov[check.worst][check.worst])
        sd_theirs = math.sqrt(theirs_cov[check.worst][check.worst])
        told = entry.get("prediction")
        entry["mismatch"] = (
            f"this log's {what.removeprefix('its ')} disagrees with {against} beyond both "
            f"uncertainties (chi-square {check.chi2:.3g} on {check.dof} degrees of freedom, "
            f"probability {check.probability:.2g}); most of all {worst}: "
            f"{mine[check.worst]:.4g} +- {sd_mine:.2g}{' ' + unit if unit else ''} against "
            f"{theirs[check.worst]:.4g} +- {sd_theirs:.2g}{' ' + unit if unit else ''} "
            f"({check.worst_sigmas:.1f} standard deviations)"
            + (f"; the estimate before it predicts its force with a fit of "
               f"{told['fit_percent']:.1f} % (its own least squares: "
               f"{told['own_fit_percent']:.1f} %)" if told else "")
            + ". The model does not explain both (a friction law, a mode, a sensor, a "
            "scale, or a changed machine)" + ("; the pooled standard deviations are scaled "
                                               "by the logs' scatter" if fit is not None else ""))


def _combination(direction: np.ndarray, names: list[str]) -> str:
    """A combination of parameters as text, its largest coefficient 1 (``coulomb + 1 offset``)."""
    weights = direction / direction[np.argmax(np.abs(direction))]
    terms = [(w, n) for w, n in zip(weights, names) if abs(w) > 1e-3]
    if len(terms) == 1:
        return terms[0][1]
    return " ".join(f"{'+' if w >= 0 else '-'} {abs(w):.3g} {n}" for w, n in terms).lstrip("+ ")


def robust_uncertainty(session: Session) -> PooledUncertainty | None:
    """The logs' own fits pooled with the prior (sandwich covariances, Birge-scaled), or
    None when no log determined its own fit (a map session, or logs that do not excite
    every parameter)."""
    fits = [(np.array(e["own_fit"]["mean"]), np.array(e["own_fit"]["covariance"]))
            for e in session.history if e.get("own_fit")]
    if not fits:
        return None
    prior = session.settings.new_learner()
    state = (prior.estimator if prior is not None else session.settings.new_estimator()).state
    if len(state.mean) != len(fits[0][0]):
        return None
    return pool(fits, state.mean, state.information)


def uncertainty_report(session: Session) -> dict:
    """What the reported standard deviations are and what they rest on, for
    parameters.json and the CLI: the sandwich-and-Birge std where the logs determine
    their own fits, the information-based one otherwise; the pairs only their
    combination determines."""
    state = session.estimator.state
    names = list(state.names)
    robust = robust_uncertainty(session)
    model_std = state.std
    if robust is None:
        std, covariance = model_std, state.covariance
        method = ("information-based (independent residuals of variance measurement_std^2): "
                  "no log determined its own fit, so no sandwich estimate exists")
    else:
        std = np.maximum(robust.std, model_std)
        covariance = robust.scaled_covariance
        method = (f"sandwich (batch means over {BLOCKS} blocks per log) pooled over "
                  f"{sum(bool(e.get('own_fit')) for e in session.history)} logs, each "
                  "parameter's scaled by the Birge ratio of the logs' scatter where above 1 "
                  f"(largest {robust.birge_ratio:.3g}; joint chi-square {robust.chi2:.3g} "
                  f"on {robust.dof} degrees of freedom); never below the "
                  "information-based std")
    pairs = correlated_pairs(covariance, names)
    return {"std": dict(zip(names, map(float, std))),
            "model_std": dict(zip(names, map(float, model_std))), "method": method,
            "birge_ratios": None if robust is None else dict(
                zip(names, map(float, robust.birge_ratios))),
            "correlated": [{"pair": [a, b], "correlation": rho,
                            "note": f"{a} and {b} are correlated {rho:+.4f}: only their "
                                    "combination is determined by these logs"}
                           for a, b, rho in pairs],
            "mismatches": [e["log"] for e in session.history if e.get("mismatch")]}


def _controller(session: Session, accept_change: bool = False) -> dict:
    """The controller (and jerk) to apply from what is learned, if it passes the
    stability check and the change budget; otherwise the last one that passed (with the
    refusal recorded).

    The check is made on plants that drift cannot move: besides the candidate's own
    spread and the masses last applied, the session's anchor (its first trusted
    estimate, or the last change the user accepted). A sensor gain creeping a little per
    log moves the candidate and the last applied masses together, never the anchor; and
    the total change from the anchor is held to ``settings.change_budget`` however
    gradual it is, unless ``accept_change`` (:func:`accept_refused_change`, the one
    change the last log was refused for) moves the anchor (recorded).

    The anchor and the budget hold for every session, also one that cannot check
    stability (no stiffnesses and dampings for N >= 2): its controller is labelled "not
    checked" and ``cmmsd export`` refuses it unless told ``--unchecked``."""
    settings = session.settings
    if settings.has_map:
        return session.applied  # a map schedules per move: see cmmsd.learning.schedule_move
    from ..control import AccelerationFeedback

    state = session.estimator.state
    n = settings.n_masses
    masses = state.mean[:n]
    if np.any(masses <= 0):
        return {**(session.applied or {}), "refused": f"masses {masses.tolist()} are not > 0"}
    controller = AccelerationFeedback.from_bandwidth(masses, settings.bandwidth)
    candidate = {"masses": masses.tolist(), "derivative_gain": controller.derivative_gain,
                 "proportional_gain": controller.proportional_gain,
                 "bandwidth": settings.bandwidth, "jerk": None, "stability": "not checked "
                 "(give the session stiffnesses and dampings)", "refused": None}
    if settings.stiffnesses and settings.a_max is not None and n >= 2:
        candidate["jerk"] = jerk_from_masses(masses, settings.stiffnesses, settings.a_max)

    def refuse(reason: str) -> dict:
        previous = dict(session.applied) if session.applied else {}
        previous["refused"] = reason
        return previous

    anchor = session.anchor
    change = None
    if anchor is not None:
        reference = np.asarray(anchor["masses"])
        change = float(np.max(np.abs(masses / reference - 1.0)))
        if change > settings.change_budget and not accept_change:
            session.history[-1]["refused_change"] = {
                "masses": masses.tolist(), "anchor": list(anchor["masses"]), "change": change}
            return refuse(
                f"the masses {np.round(masses, 2).tolist()} kg moved {change:.1%} from the "
                f"anchor {np.round(reference, 2).tolist()} kg ({anchor['source']}), beyond "
                f"the change budget of {settings.change_budget:.0%}, however gradually; if "
                "the machine really changed, accept this one change with `cmmsd learn "
                f"{session.folder} --accept-change` (recorded; it must still be stable on "
                "the masses last applied), or commission a new session")
    commissioned = _commissioned(anchor)
    if n == 1 or (settings.stiffnesses and settings.dampings):
        guard = StabilityGuard(settings.stiffnesses, settings.dampings, settings.bandwidth,
                               session.history[-1]["period"],
                               actuator=drive_actuator(settings.drive))
        accepted = None if session.applied is None else session.applied.get("masses")
        # the anchor (unless this is the change accepted away from it), and always the
        # machine as commissioned: a chain of accepted changes cannot walk away from it
        references = [] if anchor is None or accept_change else [anchor["masses"]]
        if commissioned is not None and (not references
                                         or list(commissioned) != list(references[0])):
            references.append(commissioned)
        believed = uncertainty_report(session)["std"]  # the sandwich std, not 1/information
        spread = np.array([believed[name] for name in state.names[:n]])
        reason = guard.refusal(masses, spread, accepted, references)
        if reason is not None:
            return refuse(reason)
        checked = [guard.describe(n)]
        if accepted is not None:
            checked.append(f"the last applied masses {np.round(accepted, 2).tolist()}")
        if references and not accept_change:
            checked.append(f"the anchor {np.round(anchor['masses'], 2).tolist()} "
                           f"({anchor['source']})")
        if commissioned is not None and list(commissioned) != list(anchor["masses"]) \
                or accept_change:
            checked.append(f"the masses as commissioned {np.round(commissioned, 2).tolist()}")
        if change is not None and accept_change:
            checked.append(f"change of {change:.1%} from the previous anchor accepted by "
                           "the user")
        elif change is not None:
            checked.append(f"total change from the anchor {change:.1%}, within the budget "
                           f"of {settings.change_budget:.0%}")
        candidate["stability"] = "checked: " + "; ".join(checked)
        candidate["drive"] = f"{settings.drive} ({guard.actuator.describe()})"
    elif change is not None:
        candidate["stability"] += (f"; total change from the anchor {change:.1%}, within the "
                                   f"budget of {settings.change_budget:.0%}")
    if anchor is None or accept_change:
        log = session.history[-1]["log"]
        session.anchor = {"masses": masses.tolist(),
                          "source": ("first trusted estimate, after " if anchor is None
                                     else "change accepted by the user at ") + log,
                          "commissioned": masses.tolist() if commissioned is None
                          else list(commissioned)}
    return candidate


def _commissioned(anchor: dict | None) -> list[float] | None:
    """The masses of the session's first trusted estimate, kept across accepted changes
    (an anchor saved before they were kept: its own masses)."""
    if anchor is None:
        return None
    return list(anchor.get("commissioned") or anchor["masses"])


def write_parameters(session: Session) -> Path:
    """``parameters.json``: what the controller needs, with standard deviations."""
    state = session.estimator.state
    n = session.settings.n_masses
    uncertainty = uncertainty_report(session)
    data = {"masses": [float(x) for x in state.mean[:n]],
            "parameters": state.as_dict(),
            "std": uncertainty["std"],
            "uncertainty": uncertainty,
            "condition_number": session.estimator.condition_number(),
            "controller": session.applied,
            "state_sha256": session.seen,  # the state these numbers come from
            "logs": [entry["log"] for entry in session.history]}
    if session.settings.has_map:
        learner = session.learner
        k = learner.n_mass_parameters
        std = state.std[:k].reshape(*learner.shape, learner.n_masses)
        data["masses"] = None  # one set per place: the map below, scheduled per move
        data["map"] = {"coordinates": list(learner.coordinates),
                       "grid": [g.tolist() for g in learner.grid],
                       "node_masses": learner.node_masses.tolist(), "node_std": std.tolist()}
    from ..io.atomic import write_text

    with exclusive(session.folder, "session"):
        return write_text(session.folder / "parameters.json", json.dumps(data, indent=2) + "\n")


PARAMETER_UNITS = {"viscous": "N s/m", "coulomb": "N", "offset": "N"}


def parameter_unit(name: str) -> str:
    """The SI unit of a learned parameter: masses (m1, M[node]1) in kg, friction terms."""
    if name in PARAMETER_UNITS:
        return PARAMETER_UNITS[name]
    return "kg" if name.startswith(("m", "M[")) else ""


def describe(session: Session) -> dict:
    """What ``cmmsd session show`` prints: settings, estimate with units and standard
    deviations, the controller applied, the anchor (plain data, for ``--json``)."""
    state = session.estimator.state
    uncertainty = uncertainty_report(session)
    settings = session.settings.to_dict()
    if settings["schema_document"] is not None:
        settings["schema_document"] = "(copied into the session)"
    return {"folder": str(session.folder), "logs": len(session.history),
            "settings": settings,
            "parameters": [{"name": n, "unit": parameter_unit(n), "estimate": float(v),
                            "std": uncertainty["std"][n],
                            "model_std": uncertainty["model_std"][n]}
                           for n, v in zip(state.names, state.mean)],
            "uncertainty": uncertainty,
            "controller": session.applied, "anchor": session.anchor,
            "warnings": list(session.warnings)}


def reset_session(folder: str | os.PathLike[str]) -> Path:
    """Set a session aside so the next ``cmmsd learn`` starts a new one there (with new
    settings): its state, parameters, report and figure move, under the lock, into
    ``reset-<time>/`` in the folder. Nothing is deleted."""
    import time

    folder = Path(folder)
    if not has_state(folder):
        raise SessionError("session", str(folder), "holds no session to reset")
    with exclusive(folder, "session"):
        archive = folder / f"reset-{time.strftime('%Y%m%dT%H%M%S')}"
        n = 1
        while archive.exists():
            archive = folder / f"reset-{time.strftime('%Y%m%dT%H%M%S')}-{n}"
            n += 1
        archive.mkdir()
        for name in (STATE, PREVIOUS, ".state.next.json", "parameters.json", "report.md",
                     "convergence.png"):
            if (folder / name).exists():
                os.replace(folder / name, archive / name)
        _fsync_directory(folder)
    return archive
