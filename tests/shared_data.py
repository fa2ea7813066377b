"""Where the measured data of ../shared/data is (CI lays shared/ beside the clone).
CMMSD_SHARED_DATA overrides the folder. The data are read in place, never copied.

A user's fresh clone has no ../shared: the tests that read it are marked
``shared_data`` (``needs_shared_data`` below) and skip, naming the folder; with ``CI`` set
their absence is a failure instead, because CI always has the folder (tests/conftest.py).
"""

import os
from pathlib import Path

import pytest

SHARED_DATA = Path(os.environ.get("CMMSD_SHARED_DATA",
                                  Path(__file__).resolve().parents[2] / "shared" / "data"))

needs_shared_data = pytest.mark.shared_data


def data_file(*parts: str) -> Path:
    """The path of a measured file (not checked here: collection must not fail without
    the folder; the ``shared_data`` marker skips or fails the test that reads it)."""
    return SHARED_DATA.joinpath(*parts)


def missing_reason(paths: tuple[Path, ...] = ()) -> str | None:
    """Why the measured data cannot be read, or None when it can."""
    if not SHARED_DATA.is_dir():
        return (f"measured data folder {SHARED_DATA} is absent (the ../shared folder beside "
                "the checkout, or CMMSD_SHARED_DATA)")
    for path in paths:
        if not path.is_file():
            return f"measured data file {path} is absent"
    return None


def under_ci() -> bool:
    """``CI`` set to anything but empty, 0, false, no or off (the CI services set
    "true" or "1"; ``CI=false`` is someone saying it is not CI)."""
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no", "off")


def require_shared_data(*paths: Path) -> None:
    """Skip the calling test (or fixture) without the measured data; fail under CI."""
    reason = missing_reason(tuple(paths))
    if reason is None:
        return
    if under_ci():
        pytest.fail(f"{reason}; CI must have it", pytrace=False)
    pytest.skip(reason)
