"""Output folders that never mix: each folder a command writes carries a manifest.

``FOLDER/.cmmsd-output.json`` records the kind of output (``reproduce``, ``simulate
robot``, ``sweep NAME``, ``resonance``, ...), the command line, the cmmsd version, when it
was created and last written, and the files the last run wrote. A later command may
write into the folder only if it is of the same kind; a folder of another kind, or a
non-empty folder with no manifest (the user's own files), is refused unless ``force``.
With ``force``, the files the previous manifest lists are removed first (never a file
it does not list), so the folder never holds one run's report beside another's figure.

The folder is locked for the whole write (``cmmsd.io.locking``): a second command into
it is refused at once. The manifest is written atomically before any output (``state``
"incomplete"), again as each file is named, and once more at the end ("complete"): a run
stopped halfway leaves a folder of its own kind, which the same command writes again
without ``--force``.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

from ..errors import ParameterError
from .atomic import write_text
from .confined import listed_files, remove_listed_file
from .locking import LOCK, OWNER, exclusive

MANIFEST = ".cmmsd-output.json"
_BOOKKEEPING = {MANIFEST, LOCK, OWNER}


class OutputFolderError(ParameterError):
    """An output folder that holds something else."""


@dataclass
class OutputFolder:
    """A folder being written by one command (see :func:`output_folder`)."""

    path: Path
    kind: str
    files: list[str] = field(default_factory=list)
    record: dict | None = None  # the manifest as written so far (state "incomplete")

    def file(self, name: str) -> Path:
        """The path of an output file, recorded in the manifest at once (so a run
        stopped before its end leaves a folder its own command can write again)."""
        if name not in self.files:
            self.files.append(name)
            if self.record is not None and name not in self.record["files"]:
                self.record["files"] = sorted({*self.record["files"], name})
                write_text(self.path / MANIFEST, json.dumps(self.record, indent=1) + "\n")
        return self.path / name


def read_manifest(folder: str | os.PathLike[str]) -> dict | None:
    """The folder's manifest, or None when it has none (or an unreadable one)."""
    from .bounded import read_text

    try:
        data = json.loads(read_text(Path(folder) / MANIFEST, "manifest"))
    except (OSError, ValueError, RecursionError):  # InputFileError is a ValueError
        return None
    return data if isinstance(data, dict) and isinstance(data.get("kind"), str) else None


def _user_entries(folder: Path) -> list[str]:
    return sorted(entry.name for entry in folder.iterdir()
                  if entry.name not in _BOOKKEEPING and not entry.name.startswith(".cmmsd-probe-")
                  and not entry.name.startswith(f"{OWNER}."))


def check_output_folder(folder: Path, kind: str, force: bool,
                        accepts: tuple[str, ...] = ()) -> dict | None:
    """Refuse a folder of another kind, or a non-empty one without a manifest; return
    its manifest (None when new). ``accepts``: files that mark a folder of this kind
    written before manifests existed (a sweep's ``parts``, a session's ``state.json``)."""
    if folder.exists() and not folder.is_dir():
        raise OSError(17, "File exists", str(folder))
    if not folder.exists():
        return None
    manifest = read_manifest(folder)
    hint = "; choose another --out, or pass --force to replace what it holds"
    if manifest is not None:
        if manifest["kind"] != kind and not force:
            raise OutputFolderError(
                "--out", str(folder), f"holds the output of `{manifest.get('command', '?')}` "
                f"(kind {manifest['kind']!r}), not of kind {kind!r}: the two would mix" + hint)
        return manifest
    entries = _user_entries(folder)
    if entries and not force and not any(name in entries for name in accepts):
        shown = ", ".join(entries[:5]) + (", ..." if len(entries) > 5 else "")
        raise OutputFolderError("--out", str(folder), f"is not empty ({shown}) and was not "
                                "written by cmmsd (no " + MANIFEST + ")" + hint)
    return None


@contextlib.contextmanager
def output_folder(folder: str | os.PathLike[str], kind: str, *, force: bool = False,
                  accepts: tuple[str, ...] = (),
                  command: str | None = None) -> Iterator[OutputFolder]:
    """Check, lock and prove writable ``folder`` for output of ``kind``, before any
    long computation; yield it; on success write its manifest (``command``: the command
    line recorded, by default this process's). With ``force`` a folder of another kind
    is taken over: the files its manifest lists are removed first."""
    folder = Path(folder)
    manifest = check_output_folder(folder, kind, force, accepts)  # before creating anything
    if manifest is not None:  # checked before --force touches anything
        listed_files(manifest.get("files", []), f"{folder / MANIFEST}: files")
    with exclusive(folder, "output folder"):
        manifest = check_output_folder(folder, kind, force, accepts)  # now under the lock
        if manifest is not None:
            listed_files(manifest.get("files", []), f"{folder / MANIFEST}: files")
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".cmmsd-probe-"):
            pass  # writable: an OSError here is reported in one line by the CLI
        if manifest is not None and manifest["kind"] != kind:
            for name in listed_files(manifest.get("files", []), f"{folder / MANIFEST}: files"):
                remove_listed_file(folder, name)
        from .. import __version__

        now = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        same = manifest is not None and manifest["kind"] == kind
        previous = (listed_files(manifest.get("files", []), f"{folder / MANIFEST}: files")
                    if same else [])
        # written before any output, marked incomplete, and updated as files land: a run
        # stopped halfway leaves a folder of its kind, which the same command writes again
        record = {"kind": kind, "command": command or " ".join(["cmmsd", *sys.argv[1:]]),
                  "cmmsd_version": __version__,
                  "created": manifest.get("created", now) if same else now, "updated": now,
                  "state": "incomplete", "files": sorted(previous)}
        write_text(folder / MANIFEST, json.dumps(record, indent=1) + "\n")
        out = OutputFolder(folder, kind, record=record)
        yield out
        record["files"] = sorted(set(out.files) | set(previous))
        record["updated"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        record["state"] = "complete"
        write_text(folder / MANIFEST, json.dumps(record, indent=1) + "\n")
