"""results.json: the machine-readable output of ``cmmsd reproduce``."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from .atomic import write_text


def _finite(value: Any) -> Any:
    # JSON has no inf or NaN; cmmsd writes "not settled" and "bang-bang" as null.
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


SOFTWARE = ("numpy", "scipy", "numba", "matplotlib", "h5py", "pyarrow", "rich")


def software_versions() -> dict[str, str]:
    """The versions that produced a result: cmmsd, Python and the numerical libraries."""
    import platform
    from importlib import metadata

    from .. import __version__

    versions = {"cmmsd": __version__, "python": platform.python_version()}
    for name in SOFTWARE:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def write_results(target: str | os.PathLike[str], summary: dict) -> Path:
    """Write ``summary`` as JSON (no inf or NaN: null), with ``software``: the versions
    of cmmsd and of the libraries that computed it."""
    text = json.dumps(_finite({**summary, "software": software_versions()}), indent=2,
                      allow_nan=False) + "\n"
    return write_text(target, text)


def json_text(summary: dict) -> str:
    """``summary`` as the JSON a command prints with ``--json`` (no inf or NaN)."""
    return json.dumps(_finite(summary), indent=1, allow_nan=False) + "\n"


def read_results(source: str | os.PathLike[str]) -> dict:
    from .bounded import read_text

    return json.loads(read_text(source, "results"))
