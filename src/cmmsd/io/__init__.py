"""Logs in and results out; every write is atomic."""

from .atomic import atomic_path, write_text
from .report import (render_report, render_simulation_report, render_sweep_report,
                     render_workspace_report)
from .logs import LogFormatError, LogSchema, SignalSpec, builtin_schema, read_log, write_log_csv
from .results import read_results, write_results

__all__ = ["LogFormatError", "LogSchema", "SignalSpec", "builtin_schema", "read_log",
           "write_log_csv", "atomic_path", "read_results", "render_report", "render_simulation_report",
           "render_workspace_report", "render_sweep_report", "write_results", "write_text"]
