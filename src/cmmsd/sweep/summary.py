"""A sweep's results in a few numbers: per axis value, each metric's mean, spread and
count over the points that ran, and the points that failed. Pure: columns in, a dict out
(the same numbers go to the report, the summary JSON and the figures)."""

from __future__ import annotations

import math

import numpy as np


METRIC_UNITS = {"mass_error": "-", "jerk_error": "-", "learned_jerk": "m/s^3",
                "true_jerk": "m/s^3", "iterations_to_2pct": "iterations", "rise_time": "s",
                "cycle_time": "s", "residual_vibration": "m", "rms_tracking_error": "m",
                "refused_updates": "count", "learned_m1": "kg", "learned_m2": "kg",
                "elapsed": "s"}


def metric_unit(metric: str) -> str:
    """The SI unit of a sweep metric ("-" for a relative error; "" when not known)."""
    return METRIC_UNITS.get(metric, "")


def columns_of(table) -> dict[str, np.ndarray]:
    """A pyarrow table as numpy columns (strings as object arrays)."""
    out = {}
    for name in table.column_names:
        values = table.column(name).to_pylist()
        try:
            out[name] = np.array([math.nan if v is None else v for v in values], dtype=float)
        except (TypeError, ValueError):
            out[name] = np.array(["" if v is None else str(v) for v in values], dtype=object)
    return out


# signed errors: their mean over points on both sides cancels (-10 %, 0, +10 % average
# to 0), so the figure and the console show the mean of their magnitude; the signed mean
# stays in the summary beside it
SIGNED = frozenset({"mass_error", "jerk_error"})


# metrics that are NaN when a run never got there (not a failure): their mean over the
# runs that got there flatters whatever often does not; figures show the share reached
CENSORED = frozenset({"iterations_to_2pct"})


def _stats(values: np.ndarray) -> dict:
    """Mean, spread and count of the finite values; ``missing``: the points whose value
    is not finite (for a censored metric: the runs that never got there)."""
    finite = values[np.isfinite(values)]
    missing = int(values.size - finite.size)
    if finite.size == 0:
        return {"n": 0, "missing": missing, "mean": None, "std": None, "min": None,
                "max": None}
    magnitude = np.abs(finite)
    return {"n": int(finite.size), "missing": missing, "mean": float(finite.mean()),
            "std": float(finite.std(ddof=1)) if finite.size > 1 else 0.0,
            "min": float(finite.min()), "max": float(finite.max()),
            "mean_abs": float(magnitude.mean()),
            "std_abs": float(magnitude.std(ddof=1)) if finite.size > 1 else 0.0}


def summarize(columns: dict[str, np.ndarray], axes: list[str], metrics: list[str],
              holds: dict[str, float] | None = None) -> dict:
    """Marginal statistics per axis value, per pair of values of the first two axes, and,
    when an axis takes strings (the method, say), per value of every other axis and of
    that group axis, with the share of points where the method ``holds``."""
    status = columns["status"]
    ok = status == "ok"
    holding = ok.copy()
    for metric, bound in (holds or {}).items():
        with np.errstate(invalid="ignore"):
            holding &= np.abs(columns[metric]) <= bound
    failures = [{"point": int(p), "status": str(s), "error": str(e)}
                for p, s, e, good in zip(columns["point"], status, columns["error"], ok)
                if not good]
    reasons: dict[str, int] = {}
    for f in failures:  # why points failed, the commonest first (the console names them)
        reason = f["error"].split(":")[0][:120] or f["status"]
        reasons[reason] = reasons.get(reason, 0) + 1
    out = {"points": int(status.size), "ok": int(ok.sum()),
           "errors": int((status == "error").sum()), "timeouts": int((status == "timeout").sum()),
           "failures": failures[:50], "failure_reasons": dict(sorted(
               reasons.items(), key=lambda kv: -kv[1])[:10]),
           "metrics": list(metrics), "axes": {}, "pairs": None}
    for axis in axes:
        rows = []
        for value in _ordered(columns[axis]):
            selected = ok & (columns[axis] == value)
            rows.append({"value": _plain(value),
                         **{m: _stats(columns[m][selected]) for m in metrics}})
        out["axes"][axis] = rows
    if len(axes) >= 2:
        first, second = axes[:2]
        cells = []
        for a in _ordered(columns[first]):
            for b in _ordered(columns[second]):
                selected = ok & (columns[first] == a) & (columns[second] == b)
                cells.append({first: _plain(a), second: _plain(b),
                              **{m: _stats(columns[m][selected]) for m in metrics}})
        out["pairs"] = {"axes": [first, second], "cells": cells}
    groups = [a for a in axes if columns[a].dtype == object]
    out["group"] = groups[-1] if groups else None
    out["holds"] = dict(holds or {})
    out["grouped"] = {}
    if out["group"] is not None:
        group = out["group"]
        for axis in (a for a in axes if a != group):
            cells = []
            for value in _ordered(columns[axis]):
                for g in _ordered(columns[group]):
                    selected = (columns[axis] == value) & (columns[group] == g)
                    cells.append({"value": _plain(value), "group": _plain(g),
                                  "points": int(selected.sum()),
                                  "holds": float(holding[selected].mean()) if selected.any()
                                  else None,
                                  **{m: _stats(columns[m][selected & ok]) for m in metrics}})
            out["grouped"][axis] = cells
    return out


def _ordered(values: np.ndarray) -> list:
    seen = []
    for v in values:
        if not any(v == s for s in seen):
            seen.append(v)
    try:
        return sorted(seen)
    except TypeError:
        return seen


def _plain(value):
    if isinstance(value, (np.floating, float)):
        return float(value)
    return str(value)
