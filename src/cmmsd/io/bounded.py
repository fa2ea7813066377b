"""One bounded opener for every file a user names.

Logs, log schemas, settings and scenario files, sweep files, shaper files, vibration
records and session states all come from paths a user types. Each is read through
:func:`check_input_file` / :func:`read_text` / :func:`read_bytes`, which

- refuse what is not a regular file (a FIFO, a device such as ``/dev/zero``, a socket, a
  folder) from ``stat`` alone, before anything is opened;
- refuse a file larger than its kind's limit (:data:`LIMITS`, stated in
  ``docs/limits.md``) from ``stat`` alone, so a 16 GiB sparse file costs nothing;
- open with ``O_NONBLOCK`` (a file swapped for a FIFO between the ``stat`` and the
  ``open`` is not waited on) and check the opened file again with ``fstat``;
- read at most the limit plus one byte, whatever the file claims.

So a refusal takes one ``stat`` and no memory. What is inside a binary log (a MAT or
HDF5 variable that would decompress to gigabytes) is bounded where it is parsed
(:mod:`cmmsd.io.logs`: the declared shape of every mapped variable is checked before
it is loaded, and unmapped ones are never touched).
"""

from __future__ import annotations

import os
import stat

from ..errors import ParameterError

KiB, MiB, GiB = 1 << 10, 1 << 20, 1 << 30
LIMITS = {
    "log": 1 * GiB,  # a trial log (.csv, .mat, .h5), read whole
    "vibration text": 64 * MiB,  # a vibration or spectrum table read as text
    "schema": 1 * MiB,  # a log schema (.json)
    "scenario": 1 * MiB,  # a scenario, settings or sweep file (.toml)
    "shaper": 64 * KiB,  # a shaper.toml of cmmsd calibrate
    "state": 256 * MiB,  # a session's state.json (its history grows with the logs)
    "session file": 256 * MiB,  # a session's parameters.json
    "manifest": 1 * MiB,  # an output folder's .cmmsd-output.json
    "results": 256 * MiB,  # a results.json read back
}


class InputFileError(ParameterError):
    """A file named by the user that is not a regular file of a bounded size."""


def _limit(kind: str) -> int:
    if kind not in LIMITS:
        raise KeyError(f"no size limit for files of kind {kind!r}")
    return LIMITS[kind]


def _describe(size: int) -> str:
    for unit, scale in (("GiB", GiB), ("MiB", MiB), ("KiB", KiB)):
        if size >= scale:
            return f"{size / scale:.3g} {unit}"
    return f"{size} bytes"


def check_input_file(path: str | os.PathLike[str], kind: str, *, name: str | None = None,
                     error: type[ParameterError] = InputFileError) -> int:
    """The size of ``path`` [bytes] once it is known to be a regular file within its
    kind's limit; otherwise ``error(name, path, why)``. Nothing is opened."""
    limit = _limit(kind)
    label = name or kind
    try:
        status = os.stat(path)
    except FileNotFoundError:
        raise error(label, str(path), "does not exist") from None
    except OSError as problem:
        raise error(label, str(path), f"cannot be read ({problem.strerror})") from None
    if not stat.S_ISREG(status.st_mode):
        what = ("a folder" if stat.S_ISDIR(status.st_mode) else
                "a FIFO" if stat.S_ISFIFO(status.st_mode) else
                "a device" if stat.S_ISCHR(status.st_mode) or stat.S_ISBLK(status.st_mode)
                else "a socket" if stat.S_ISSOCK(status.st_mode) else "not a regular file")
        raise error(label, str(path), f"is {what}, not a regular file: give the {kind} file "
                    "itself")
    if status.st_size > limit:
        raise error(label, str(path), f"is {_describe(status.st_size)}; a {kind} file may be "
                    f"at most {_describe(limit)} (checked before reading)")
    return status.st_size


def read_bytes(path: str | os.PathLike[str], kind: str, *, name: str | None = None,
               error: type[ParameterError] = InputFileError) -> bytes:
    """The bytes of ``path``, read only if it is a regular file within its kind's limit,
    and never more than the limit plus one byte."""
    check_input_file(path, kind, name=name, error=error)
    limit = _limit(kind)
    label = name or kind
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        descriptor = os.open(path, flags)
    except OSError as problem:
        raise error(label, str(path), f"cannot be read ({problem.strerror})") from None
    try:
        if not stat.S_ISREG(os.fstat(descriptor).st_mode):  # swapped since the stat
            raise error(label, str(path), "is not a regular file")
        chunks, total = [], 0
        while total <= limit:
            chunk = os.read(descriptor, min(1 * MiB, limit + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
    except OSError as problem:
        raise error(label, str(path), f"cannot be read ({problem.strerror})") from None
    finally:
        os.close(descriptor)
    if total > limit:
        raise error(label, str(path), f"grew beyond {_describe(limit)} while it was read")
    return b"".join(chunks)


def read_text(path: str | os.PathLike[str], kind: str, *, name: str | None = None,
              error: type[ParameterError] = InputFileError) -> str:
    """The UTF-8 text of ``path`` (see :func:`read_bytes`); a file that is not UTF-8,
    or holds a NUL byte (no text format cmmsd reads has one), is refused."""
    data = read_bytes(path, kind, name=name, error=error)
    nul = data.find(b"\0")
    if nul >= 0:
        raise error(name or kind, str(path), f"holds a NUL byte at {nul}: not a text file")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as problem:
        raise error(name or kind, str(path), f"is not UTF-8 text ({problem.reason} at byte "
                    f"{problem.start})") from None


def limits_table() -> str:
    """The limits as a Markdown table (docs/limits.md is checked against it)."""
    rows = ["| kind of file | largest accepted |", "|---|---|"]
    rows += [f"| {kind} | {_describe(limit)} |" for kind, limit in LIMITS.items()]
    return "\n".join(rows) + "\n"


__all__ = ["InputFileError", "LIMITS", "check_input_file", "limits_table", "read_bytes",
           "read_text"]
