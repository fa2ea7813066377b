"""Where a sweep's rows go: Parquet, written as they arrive, readable after any kill.

Each batch of rows that comes back is one Parquet file ``points/part-NNNNNN.parquet``,
written to a temporary file, fsynced and renamed: a sweep killed at any moment leaves
only whole parts, and the folder reads as one table (``pyarrow.dataset`` or
``pandas.read_parquet(folder / "points")``). ``sweep.json`` records the sweep's digest:
a folder of another sweep's results is refused rather than mixed. When the sweep ends,
``results.parquet`` holds every row once, sorted by point.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from ..io.atomic import atomic_path, write_text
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


class ResultStore:
    """The results folder of one sweep."""

    def __init__(self, folder: str | os.PathLike[str], sweep: Sweep) -> None:
        self.folder = Path(folder)
        self.parts = self.folder / "points"
        self.sweep = sweep
        self.schema = _arrow_schema(sweep)
        marker = self.folder / "sweep.json"
        if marker.exists():
            try:
                recorded = json.loads(marker.read_text(encoding="utf-8"))["digest"]
            except (OSError, ValueError, KeyError) as error:
                raise SweepSpecError("out", str(self.folder),
                                     f"holds an unreadable sweep.json ({error})") from None
            if recorded != sweep.digest:
                raise SweepSpecError("out", str(self.folder),
                                     f"holds the results of another sweep (digest {recorded}, "
                                     f"this one {sweep.digest}); choose another folder")
        else:
            self.parts.mkdir(parents=True, exist_ok=True)
            write_text(marker, json.dumps({"name": sweep.name, "digest": sweep.digest,
                                           "points": len(sweep.points)}, indent=1) + "\n")
        self.parts.mkdir(parents=True, exist_ok=True)
        self._next = 1 + max((int(p.stem.split("-")[1]) for p in self._part_files()), default=0)

    def _part_files(self) -> list[Path]:
        return sorted(self.parts.glob("part-*.parquet"))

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
        target = self.parts / f"part-{self._next:06d}.parquet"
        self._next += 1
        with atomic_path(target) as temporary:
            pq.write_table(table, temporary)
        return target

    def table(self):
        """Every row written so far, each point once (the first written), by point."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        tables = [pq.read_table(p, schema=self.schema) for p in self._part_files()]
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
