"""Where a sweep's rows go: Parquet, written as they arrive, readable after any kill.

Each batch of rows that comes back is one Parquet file
``points/part-<first point>-<rows>-<digest of its points>.parquet``, written to a
temporary file, fsynced and renamed: a sweep killed at any moment leaves only whole
parts, two batches never share a name, and the folder reads as one table
(``pyarrow.dataset`` or ``pandas.read_parquet(folder / "points")``). ``sweep.json``
records the sweep's digest: a folder of another sweep's results is refused rather than
mixed. On every read each part is verified (it parses with the sweep's schema, holds the
rows its name says, of this sweep's digest); a damaged or foreign part is moved to
``points/quarantine/`` with a warning, and its points are computed again. When the sweep
ends, ``results.parquet`` holds every row once, sorted by point.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from pathlib import Path

from ..io.atomic import atomic_path, write_text
from ..io.bounded import read_text
from ..io.confined import subfolder
from .spec import Sweep, SweepSpecError
from .worker import VERSION_COLUMNS

def _arrow_schema(sweep: Sweep):
    import pyarrow as pa

    fields = [pa.field("point", pa.int64()), pa.field("replicate", pa.int64()),
              pa.field("sweep", pa.string()), pa.field("digest", pa.string()),
              pa.field("status", pa.string()), pa.field("error", pa.string()),
              pa.field("elapsed", pa.float64()), pa.field("worker", pa.string())]
    fields += [pa.field(name, pa.string()) for name in VERSION_COLUMNS]
    for key, values in sweep.axis_values.items():
        if all(isinstance(v, bool) for v in values):
            kind = pa.bool_()
        elif all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
            kind = pa.float64()
        else:
            kind = pa.string()
        fields.append(pa.field(key, kind))
    fields += [pa.field(name, pa.float64()) for name in sweep.spec.metrics]
    fields.append(pa.field("traceback", pa.string()))
    return pa.schema(fields)


PART_NAME = re.compile(r"part-\d{9,}-\d+-[0-9a-f]{16}\.parquet")


class ResultStore:
    """The results folder of one sweep."""

    def __init__(self, folder: str | os.PathLike[str], sweep: Sweep) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        # a points/ that is a link would take the parts, and the quarantine's renames,
        # out of the folder: refused (cmmsd.io.confined)
        self.parts = subfolder(self.folder, "points", "out/points")
        self.sweep = sweep
        self.schema = _arrow_schema(sweep)
        marker = self.folder / "sweep.json"
        if marker.exists():
            try:
                recorded = json.loads(read_text(marker, "manifest", name="sweep.json",
                                                error=SweepSpecError))["digest"]
            except (OSError, ValueError, KeyError, TypeError) as error:
                raise SweepSpecError("out", str(self.folder),
                                     f"holds an unreadable sweep.json ({error})") from None
            if recorded != sweep.digest:
                raise SweepSpecError("out", str(self.folder),
                                     f"holds the results of another sweep (digest {recorded}, "
                                     f"this one {sweep.digest}); choose another folder")
        else:
            write_text(marker, json.dumps({"name": sweep.name, "digest": sweep.digest,
                                           "points": len(sweep.points)}, indent=1) + "\n")
        self.warnings: list[str] = []

    def tidy(self) -> None:
        """Remove the temporary files of writes a kill interrupted (only by the folder's
        lock holder: another writer's would be in flight)."""
        for leftover in list(self.parts.glob(".*.tmp")) + list(self.folder.glob(".*.tmp")):
            leftover.unlink(missing_ok=True)

    def _part_files(self) -> list[Path]:
        """The parts this store wrote: regular files named as :meth:`append` names them
        (anything else in points/ is the user's, never read, moved or removed)."""
        return sorted(path for path in self.parts.iterdir() if PART_NAME.fullmatch(path.name)
                      and path.is_file() and not path.is_symlink())

    def _read_part(self, path: Path):
        """The part's table, or None after moving a damaged or foreign part aside."""
        import pyarrow.parquet as pq

        problem = None
        table = None
        try:
            table = pq.read_table(path, schema=self.schema)
            fields = path.stem.split("-")
            expected = int(fields[2]) if len(fields) == 4 else None
            if expected is not None and table.num_rows != expected:
                problem = f"holds {table.num_rows} rows, its name says {expected}"
            elif set(table.column("digest").to_pylist()) - {self.sweep.digest}:
                problem = "holds rows of another sweep"
        except Exception as error:  # pyarrow raises many types for a damaged file
            problem = f"cannot be read ({type(error).__name__}: {str(error)[:120]})"
        if problem is None:
            return table
        quarantine = subfolder(self.parts, "quarantine", "out/points/quarantine")
        os.replace(path, quarantine / path.name)
        self.warnings.append(f"{path.name} {problem}; moved to points/quarantine/, its "
                             "points are computed again")
        return None

    def append(self, rows: list[dict]) -> Path:
        """Write one batch of rows as a new part, atomically."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        import pyarrow.types as kinds

        def cell(key, value):
            if kinds.is_string(self.schema.field(key).type):
                return str(value)
            return _cell(value)

        rows = [{**row, "sweep": self.sweep.name, "digest": self.sweep.digest,
                 **{key: cell(key, value) for key, value in
                    self.sweep.points[row["point"]].values.items()}} for row in rows]
        table = pa.Table.from_pylist(rows, schema=self.schema)
        points = sorted(row["point"] for row in rows)
        key = hashlib.sha256(f"{self.sweep.digest}:{points}".encode()).hexdigest()[:16]
        target = self.parts / f"part-{points[0]:09d}-{len(rows)}-{key}.parquet"
        with atomic_path(target) as temporary:
            pq.write_table(table, temporary)
        return target

    def table(self):
        """Every row written so far, each point once (the first written), by point."""
        import pyarrow as pa

        tables = [t for t in (self._read_part(p) for p in self._part_files()) if t is not None]
        if not tables:
            return self.schema.empty_table()
        table = pa.concat_tables(tables)
        seen, keep = set(), []
        for i, point in enumerate(table.column("point").to_pylist()):
            if point not in seen:
                seen.add(point)
                keep.append(i)
        table = table.take(keep)
        return table.sort_by("point")

    def done(self) -> set[int]:
        return set(self.table().column("point").to_pylist())

    def consolidate(self) -> Path:
        """``results.parquet``: every row once, by point (atomically)."""
        import pyarrow.parquet as pq

        target = self.folder / "results.parquet"
        with atomic_path(target) as temporary:
            pq.write_table(self.table(), temporary)
        return target


def _cell(value):
    if isinstance(value, bool) or isinstance(value, str):
        return value
    if isinstance(value, (int, float)):
        return float(value)
    return str(value)
