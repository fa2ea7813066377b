"""Writes and removals that stay inside the folder they are for.

A command writes into folders it owns (a sweep's ``points/``, its ``quarantine/``) and
removes only the files it wrote (an output manifest's ``files``). A subfolder that is a
symbolic link would carry those writes, and a rename into ``quarantine/``, to wherever
the link points; a manifest entry such as ``../x`` or a string instead of a list would
name files elsewhere. So every such subfolder is resolved and checked to be a real
folder inside its parent, and every manifest entry to be one plain file name.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from ..errors import ParameterError


class ConfinementError(ParameterError):
    """A path that would lead a write or a removal out of its folder."""


def plain_name(name: object) -> bool:
    """Whether ``name`` is one file name in a folder: text, not empty, no separator, no
    NUL, not ``.`` or ``..``."""
    return (isinstance(name, str) and name not in ("", ".", "..") and "/" not in name
            and "\\" not in name and "\0" not in name and len(name) <= 255)


def subfolder(parent: str | os.PathLike[str], name: str, what: str) -> Path:
    """``parent / name``, made if missing, refused when it is a symbolic link, not a
    folder, or resolves outside ``parent``."""
    if not plain_name(name):
        raise ConfinementError(what, name, "must be one folder name")
    parent = Path(parent)
    path = parent / name
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        path.mkdir(exist_ok=True)
        mode = os.lstat(path).st_mode
    if stat.S_ISLNK(mode) or not stat.S_ISDIR(mode):
        raise ConfinementError(what, str(path), "must be a folder of its own, not a symbolic "
                               "link or a file: cmmsd writes only inside the folder it was "
                               "given (move it away and run again)")
    if path.resolve().parent != parent.resolve():
        raise ConfinementError(what, str(path), f"resolves outside {parent}")
    return path


def listed_files(files: object, where: str) -> list[str]:
    """A manifest's ``files``, checked to be a list of plain file names."""
    if not isinstance(files, list):
        raise ConfinementError(where, files, "must be a list of file names in the folder")
    for i, name in enumerate(files):
        if not plain_name(name):
            raise ConfinementError(f"{where}[{i}]", name, "must be one file name in the "
                                   "folder (no separator, not '.' or '..')")
    return list(files)


def remove_listed_file(folder: Path, name: str) -> bool:
    """Remove ``folder / name`` if it is a regular file or a symbolic link (the link,
    never its target); a folder or anything else is left. Whether it was removed."""
    path = folder / name
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return False
    if stat.S_ISREG(mode) or stat.S_ISLNK(mode):
        path.unlink()
        return True
    return False
