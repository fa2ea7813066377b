"""One writer per folder: an OS file lock (``filelock``: ``fcntl.flock`` on POSIX,
``msvcrt.locking`` on Windows) on ``FOLDER/.cmmsd.lock``, held for as long as a command
writes there. The lock dies with its process, so a killed writer never leaves a folder
locked; the last holder's process id and command are noted beside it
(``.cmmsd.lock.owner``, written just after the lock is taken), only to name the holder
in the second writer's error."""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
from pathlib import Path
from typing import Iterator

from ..errors import ParameterError

LOCK = ".cmmsd.lock"
OWNER = ".cmmsd.lock.owner"


class FolderLockedError(ParameterError):
    """Another process writes to this folder."""


def _owner(folder: Path, patience: float = 1.0) -> str:
    """Who holds the lock, from the note it leaves; the holder writes the note just
    after taking the lock, so a contender that came in between waits for it a little."""
    deadline = time.monotonic() + patience
    while True:
        try:
            data = json.loads(_read_note(folder / OWNER))
            return (f"process {int(data['pid'])} ({data.get('command', '?')}, since "
                    f"{data.get('since', '?')})")
        except (OSError, ValueError, KeyError, TypeError):
            if time.monotonic() > deadline:
                return "another process (it left no note of its process id)"
            time.sleep(0.02)


NOTE_LIMIT = 4096  # bytes of an owner note read at most


def _read_note(path: Path) -> str:
    """The owner note, read without following a link and at most NOTE_LIMIT bytes (a
    planted FIFO or device is not waited on: O_NONBLOCK, and only a regular file read)."""
    import stat

    flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
    descriptor = os.open(path, flags)
    try:
        if not stat.S_ISREG(os.fstat(descriptor).st_mode):
            raise OSError(f"{path} is not a regular file")
        return os.read(descriptor, NOTE_LIMIT).decode("utf-8")
    finally:
        os.close(descriptor)


def _write_note(path: Path, text: str) -> None:
    """Write the owner note as a new file of its own: whatever stands at its name (a
    planted symbolic link to a file elsewhere) is removed first, never followed, and the
    file is created with O_EXCL and O_NOFOLLOW."""
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path)  # unlink removes a link, not what it points to
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
    descriptor = os.open(path, flags, 0o666)
    with os.fdopen(descriptor, "w", encoding="utf-8") as handle:
        handle.write(text)


_LOCKS: dict[str, object] = {}  # one lock object per folder and process: re-entrant


@contextlib.contextmanager
def exclusive(folder: str | os.PathLike[str], what: str) -> Iterator[Path]:
    """Hold ``folder``'s lock; a second writer gets :class:`FolderLockedError` at once,
    naming the holder. Re-entrant within a process (a command that holds it may call
    functions that take it again). ``what`` names the folder's role in the error."""
    from filelock import FileLock, Timeout

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    key = str(folder.resolve())
    lock = _LOCKS.get(key)
    if lock is None:
        lock = _LOCKS[key] = FileLock(str(folder / LOCK))
    outermost = not lock.is_locked
    try:
        lock.acquire(timeout=0)
    except Timeout:
        raise FolderLockedError(what, str(folder),
                                f"is being written by {_owner(folder)}; wait for it to "
                                "finish (two writers would lose each other's work)") from None
    try:
        if outermost:
            owner = {"pid": os.getpid(), "command": " ".join(
                        [Path(sys.argv[0]).name] + sys.argv[1:3]),
                     "since": time.strftime("%Y-%m-%dT%H:%M:%S")}
            _write_note(folder / f"{OWNER}.{os.getpid()}", json.dumps(owner))
            os.replace(folder / f"{OWNER}.{os.getpid()}", folder / OWNER)  # replaces a link

        yield folder
    finally:
        lock.release()  # the note stays: the next holder overwrites it
