"""``cmmsd export``'s files: what a session or scenario holds for export, and the target
folder written whole or not at all.

The folder is assembled in a temporary folder beside the target (each file fsynced),
then renamed into place, so an interrupted or failed export leaves nothing partial: the
target is either absent, the previous export, or the new one. A target may be replaced
only when it is a previous export holding nothing but the files its manifest lists
(the user's own files in it are never deleted); anything else is refused, naming what
is in the way.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from pathlib import Path

from .atomic import _fsync_directory, current_umask
from .outputs import _BOOKKEEPING, MANIFEST, read_manifest

EXPORT_KIND = "export"


def log_schema_document(n_masses: int, period: float) -> dict:
    """The schema ``cmmsd learn --schema`` reads the generated logger's CSV with."""
    signals = {"encoder": {"name": "encoder"}, "force": {"name": "force"},
               "reference": {"name": "reference"}}
    signals.update({f"accelerometer_{i}": {"name": f"accelerometer_{i}"}
                    for i in range(2, n_masses + 1)})
    return {"description": "The trial log written by cmmsd export's generated logger: t [s] = "
                           "k Ts, encoder [m], force [N] (the motor force of each sample), "
                           "reference [m], accelerometer_i [m/s^2] of masses 2..N.",
            "period": period, "time": "t", "sampling_tolerance": 1e-6, "signals": signals}


def read_shaping(path: str | os.PathLike[str]):
    """The shaping ``cmmsd calibrate`` recommends (its ``shaper.toml``), as a
    :class:`cmmsd.export.spec.Shaping`: the shaper designed anew from its kind,
    frequency, damping, tolerance and EI definition (exact, where the file's impulses
    have 9 digits), or the jerk ramp's time."""
    import tomllib

    from ..export.spec import ExportError, Shaping
    from ..trajectory.shapers import design_shaper

    from .bounded import read_text

    path = Path(path)
    text = read_text(path, "shaper", name="--shaper", error=ExportError)
    try:
        data = tomllib.loads(text)
        shaping = data["shaping"]
        kind = shaping["kind"]
    except (tomllib.TOMLDecodeError, KeyError, TypeError, RecursionError) as error:
        raise ExportError("--shaper", str(path), f"is not a shaper.toml of cmmsd calibrate "
                          f"({error})") from None
    try:
        if kind == "jerk":
            return Shaping(ramp_time=float(shaping["ramp_time_s"]), source=str(path))
        shaper = design_shaper(kind, float(shaping["frequency_hz"]),
                               float(shaping.get("damping", 0.0)),
                               float(shaping.get("tolerance", 0.05)),
                               str(shaping.get("ei_definition", "cmmsd")))
    except (KeyError, TypeError, ValueError) as error:
        raise ExportError("--shaper", str(path), f"holds no usable shaping ({error})") from None
    return Shaping(shaper=shaper, source=str(path))


def read_session_for_export(folder: str | os.PathLike[str]):
    """``(parameters, settings, period, anchor)`` of a learning session folder: its
    ``parameters.json`` (checked to belong to its saved state, and its controller to be
    the one the state applied), its settings, the sampling period of the last log it
    learned, and its anchor (the masses drift cannot move)."""
    from ..export.spec import ExportError
    from ..sessions import open_session
    from ..sessions.session import has_state

    folder = Path(folder)
    if not has_state(folder):
        raise ExportError("SOURCE", str(folder), "is a folder without a learning session "
                          "(no state.json): give a session folder (cmmsd learn) or a "
                          "scenario file")
    from .locking import exclusive

    # under the session's lock: a cmmsd learn running now is named, not raced; a folder
    # this user cannot write is read as it is (no writer of this user can race it)
    import contextlib

    writable = os.access(folder, os.W_OK)
    with exclusive(folder, "session") if writable else contextlib.nullcontext():
        session = open_session(folder, read_only=True)  # checks the state's checksum
        path = folder / "parameters.json"
        from .bounded import read_text

        text = read_text(path, "session file", name="session", error=ExportError)
        try:
            parameters = json.loads(text)
        except (ValueError, RecursionError) as error:
            raise ExportError("session", str(path), f"could not be read ({error})") from None
    if not session.history:
        raise ExportError("session", str(folder), "has learned no log yet: no learned masses "
                          "to export")
    if not isinstance(parameters, dict) or parameters.get("state_sha256") != session.seen:
        raise ExportError("session", str(path), "does not belong to the session's saved "
                          "state (another writer?): run cmmsd session show and export again")
    if parameters.get("controller") != session.applied:
        raise ExportError("session", str(path), "holds a controller that is not the one the "
                          "session's state applied (the file was edited): run cmmsd session "
                          "show, or cmmsd learn again, and export again")
    if session.settings.has_map:
        raise ExportError("session", str(folder), "learns a workspace map of the masses: its "
                          "controller is scheduled per move (cmmsd.learning.schedule_move), "
                          "not one set of masses to export")
    period = session.history[-1].get("period")
    if isinstance(period, bool) or not isinstance(period, (int, float)) or not (
            0.0 < period < 1.0):
        raise ExportError("session: history[-1].period", period, "must be a sampling period "
                          "in (0, 1) s")
    # the learned parameters (the friction terms of --friction-ff) from the checksummed
    # state, whatever parameters.json says
    state = session.estimator.state
    parameters = {**parameters, "parameters": dict(zip(state.names,
                                                       map(float, state.mean)))}
    return parameters, session.settings, float(period), session.anchor


def _check_target(target: Path, kind: str, force: bool = False) -> tuple[dict | None, list[str]]:
    """The target's earlier export manifest (None when new or empty) and, with
    ``force``, the files in it that no manifest lists (the user's: carried over into the
    new export, never deleted); without ``force`` a folder of another export kind, or
    with files added, is refused. A folder no cmmsd export wrote is refused either way."""
    from ..export.spec import ExportError

    if not target.exists():
        return None, []
    if not target.is_dir():
        raise ExportError("--out", str(target), "is a file: give a folder to export into")
    entries = sorted(e.name for e in target.iterdir())
    if not entries:
        return None, []
    manifest = read_manifest(target)
    if manifest is None or not str(manifest.get("kind")).startswith(EXPORT_KIND):
        shown = ", ".join(entries[:5]) + (", ..." if len(entries) > 5 else "")
        raise ExportError("--out", str(target), f"exists and holds other files ({shown}): "
                          "export into a new folder (nothing was written; --force does not "
                          "take over a folder no cmmsd export wrote)")
    if manifest["kind"] != kind and not force:
        raise ExportError("--out", str(target), f"holds an {manifest['kind']!r} (of "
                          f"`{manifest.get('command', '?')}`), not {kind!r}: the two would "
                          "mix; export into another folder, or pass --force to replace it "
                          "(nothing was written)")
    from .confined import listed_files

    listed = set(listed_files(manifest.get("files", []), f"{target / MANIFEST}: files")) \
        | _BOOKKEEPING  # the manifest and the lock's files are not the user's
    extra = [e for e in entries if e not in listed and not e.startswith(".cmmsd-probe-")]
    if extra and not force:
        raise ExportError("--out", str(target), f"is an earlier export with files added to it "
                          f"({', '.join(extra[:5])}); they would be lost: export into a new "
                          "folder, move them out, or pass --force (they are then kept beside "
                          "the new export; nothing was written)")
    return manifest, extra


def write_export(target: str | os.PathLike[str], files: dict[str, str | bytes], *,
                 command: str, kind: str = EXPORT_KIND, force: bool = False) -> Path:
    """Write ``files`` (name -> text, or bytes for a parameter block) as the folder
    ``target``, whole or not at all;
    ``kind`` (``export c``, ``export st``) keeps one target's code from replacing the
    other's."""
    from .. import __version__
    from ..export.spec import ExportError
    from .locking import held

    target = Path(target)
    parent = target.parent if str(target.parent) else Path(".")
    parent.mkdir(parents=True, exist_ok=True)
    with held(parent / f".{target.name}.export.lock", lambda holder: ExportError(
            "--out", str(target), f"is being written by {holder} (another cmmsd export); "
            "wait for it to finish")):
        previous, kept = _check_target(target, kind, force)
        if previous is not None and previous.get("kind") != kind:
            previous = None  # another kind replaced (--force): a new export's dates
        staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=parent))
        try:
            os.chmod(staging, 0o777 & ~current_umask())
            now = time.strftime("%Y-%m-%dT%H:%M:%S%z")
            manifest = {"kind": kind, "command": command, "cmmsd_version": __version__,
                        "created": (previous or {}).get("created", now), "updated": now,
                        "files": sorted(files)}
            for name, text in {**files, MANIFEST: json.dumps(manifest, indent=1) + "\n"}.items():
                path = staging / name
                binary = isinstance(text, bytes)  # a parameter block
                with open(path, "wb" if binary else "w",
                          **({} if binary else {"encoding": "utf-8"})) as handle:
                    handle.write(text)
                    handle.flush()
                    os.fsync(handle.fileno())
                os.chmod(path, 0o666 & ~current_umask())
            for name in kept:  # the user's files of a forced export: moved over, not lost
                if name not in files and name != MANIFEST:
                    os.replace(target / name, staging / name)
            _fsync_directory(staging)
            if target.exists():
                aside = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".old",
                                              dir=parent))
                os.replace(target, aside / "export")
                os.replace(staging, target)
                shutil.rmtree(aside, ignore_errors=True)
            else:
                os.replace(staging, target)
            _fsync_directory(parent)
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            raise
    return target
