"""Studies beyond one machine: sweeps of learning runs over any scenario key, on a local
process pool or a Dask cluster, resumable, written to Parquet as results arrive."""

from .runner import SweepOutcome, connect, run_sweep
from .spec import Point, Sweep, SweepAxis, SweepSpec, SweepSpecError, load_sweep, parse_sweep
from .store import ResultStore

__all__ = ["Point", "ResultStore", "Sweep", "SweepAxis", "SweepOutcome", "SweepSpec",
           "SweepSpecError", "connect", "load_sweep", "parse_sweep", "run_sweep"]
