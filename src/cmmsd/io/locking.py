"""One writer per folder: an OS file lock on ``FOLDER/.cmmsd.lock``, held for as long as
a command writes there, and removed when the command lets go (issue 26, item 3).

On POSIX the lock is ``fcntl.flock`` on a file opened without following links. It dies
with its process, so a killed writer never leaves a folder locked (the file of a killed
writer stays, empty of meaning: the next writer takes it over). Removing a lock file on
release is safe only with the check every taker makes here: after ``flock`` succeeds,
the file it locked must still be the one at the path (same device and inode). A taker
that locked a file its holder had just removed (and so released) sees the path gone or
replaced and tries again, so two writers never hold "the" lock at once. ``filelock``
keeps its Unix lock files for exactly this reason, so it is used only on Windows, where
it removes its files itself.

The holder's process id and command are written into the lock file just after it is
taken, only to name the holder in the second writer's error."""

from __future__ import annotations

import contextlib
import json
import os
import stat
import sys
import threading
import time
from pathlib import Path
from typing import Callable, Iterator

from ..errors import ParameterError

LOCK = ".cmmsd.lock"
OWNER = ".cmmsd.lock.owner"  # the note's own file before the note moved into the lock


class FolderLockedError(ParameterError):
    """Another process writes to this folder."""


NOTE_LIMIT = 4096  # bytes of an owner note read at most


def _read_note(path: Path) -> str:
    """The owner note, read without following a link and at most NOTE_LIMIT bytes (a
    planted FIFO or device is not waited on: O_NONBLOCK, and only a regular file read)."""
    flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
    descriptor = os.open(path, flags)
    try:
        if not stat.S_ISREG(os.fstat(descriptor).st_mode):
            raise OSError(f"{path} is not a regular file")
        return os.read(descriptor, NOTE_LIMIT).decode("utf-8")
    finally:
        os.close(descriptor)


def _owner(path: Path, patience: float = 1.0,
           read: Callable[[], str] | None = None) -> str:
    """Who holds the lock at ``path`` (a lock file, or a folder: its LOCK), from the note
    the holder writes into it just after taking it, so a contender that came in between
    waits for it a little. ``read``: the note read otherwise (from the contender's own
    descriptor of the held file, which still holds the note once its holder removed it)."""
    path = Path(path)
    if path.is_dir():
        path = path / LOCK
    deadline = time.monotonic() + patience
    while True:
        try:
            data = json.loads(read() if read is not None else _read_note(path))
            return (f"process {int(data['pid'])} ({data.get('command', '?')}, since "
                    f"{data.get('since', '?')})")
        except (OSError, ValueError, KeyError, TypeError):
            if time.monotonic() > deadline:
                return "another process (it left no note of its process id)"
            time.sleep(0.02)


def _note() -> bytes:
    return json.dumps({"pid": os.getpid(),
                       "command": " ".join([Path(sys.argv[0]).name] + sys.argv[1:3]),
                       "since": time.strftime("%Y-%m-%dT%H:%M:%S")}).encode("utf-8")


class _Busy(Exception):
    """The lock is held by another process (``holder`` names it, when known)."""

    def __init__(self, holder: str | None = None) -> None:
        super().__init__(holder)
        self.holder = holder


def _take_posix(path: Path) -> int:
    """Open and flock ``path``; the descriptor of the file that is, at the moment of
    return, the one at ``path`` (see the module's note); _Busy when another holds it."""
    import fcntl

    flags = (os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0)
             | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    for _ in range(1000):  # each retry means a holder let go meanwhile: bounded, not spun
        try:
            descriptor = os.open(path, flags, 0o666)
        except OSError as error:
            if os.path.islink(path):  # a planted link is never a lock: removed, not followed
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(path)
                continue
            raise error
        try:
            if not stat.S_ISREG(os.fstat(descriptor).st_mode):
                raise ParameterError("lock file", str(path), "is not a regular file (a "
                                     "FIFO or device stands at its name); remove it")
            try:
                fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                # the note is read from the file this taker has open: the holder may
                # finish and remove it meanwhile, the text stays readable here
                holder = _owner(path, read=lambda: os.pread(descriptor, NOTE_LIMIT, 0)
                                .decode("utf-8"))
                raise _Busy(holder) from None
            mine = os.fstat(descriptor)
            try:
                there = os.stat(path, follow_symlinks=False)
            except FileNotFoundError:
                there = None
            if there is not None and (there.st_dev, there.st_ino) == (mine.st_dev, mine.st_ino):
                os.ftruncate(descriptor, 0)
                os.write(descriptor, _note())
                return descriptor
        except BaseException:
            os.close(descriptor)
            raise
        os.close(descriptor)  # locked a file its holder removed: take the new one
    raise ParameterError("lock file", str(path), "kept being replaced while it was taken "
                         "(1000 tries); another program removes it")


def _let_go_posix(path: Path, descriptor: int) -> None:
    """Remove the lock file while still holding it, then release: a taker waiting on
    this file finds the path gone and takes a new one."""
    try:
        there = os.stat(path, follow_symlinks=False)
        mine = os.fstat(descriptor)
        if (there.st_dev, there.st_ino) == (mine.st_dev, mine.st_ino):
            os.unlink(path)
    except FileNotFoundError:
        pass
    finally:
        os.close(descriptor)  # closing the last descriptor releases the flock


class _Held:
    """One process's hold of one lock file: re-entrant, counted."""

    def __init__(self) -> None:
        self.depth = 0
        self.release: Callable[[], None] | None = None


_THREAD = threading.local()  # holds per thread: a second thread is a second writer


def _acquire(path: Path) -> Callable[[], None]:
    """Take ``path`` (raises _Busy); the function that lets it go."""
    if os.name == "posix":
        descriptor = _take_posix(path)
        return lambda: _let_go_posix(path, descriptor)
    from filelock import FileLock, Timeout  # Windows: filelock removes its own files

    lock = FileLock(str(path))
    try:
        lock.acquire(timeout=0)
    except Timeout:
        raise _Busy() from None
    return lock.release


@contextlib.contextmanager
def held(path: str | os.PathLike[str], refuse: Callable[[str], Exception]) -> Iterator[Path]:
    """Hold the lock file ``path`` for the block, and remove it after; when another
    process holds it, raise ``refuse(holder)`` at once. Re-entrant within a thread
    (another thread of the same process is refused, as another process is)."""
    path = Path(path)
    key = str(path.parent.resolve() / path.name)
    holds = _THREAD.__dict__.setdefault("holds", {})
    hold = holds.setdefault(key, _Held())
    if hold.depth == 0:
        try:
            hold.release = _acquire(path)
        except _Busy as busy:
            raise refuse(busy.holder or _owner(path)) from None
    hold.depth += 1
    try:
        yield path
    finally:
        hold.depth -= 1
        if hold.depth == 0 and hold.release is not None:
            release, hold.release = hold.release, None
            release()


@contextlib.contextmanager
def exclusive(folder: str | os.PathLike[str], what: str) -> Iterator[Path]:
    """Hold ``folder``'s lock; a second writer gets :class:`FolderLockedError` at once,
    naming the holder. Re-entrant within a thread (a command that holds it may call
    functions that take it again). ``what`` names the folder's role in the error. The
    lock file is removed when the outermost hold ends, and the separate owner note an
    earlier cmmsd left (``.cmmsd.lock.owner``) is removed when the lock is taken."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)

    def refuse(holder: str) -> Exception:
        return FolderLockedError(what, str(folder),
                                 f"is being written by {holder}; wait for it to finish "
                                 "(two writers would lose each other's work)")

    with held(folder / LOCK, refuse):
        for leftover in (folder / OWNER, folder / f"{OWNER}.{os.getpid()}"):
            with contextlib.suppress(FileNotFoundError, IsADirectoryError, PermissionError):
                os.unlink(leftover)  # unlink removes a link, never what it points to
        yield folder
