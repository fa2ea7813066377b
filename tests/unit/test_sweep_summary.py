"""A sweep's summary (issue 26, item 12): a signed error pooled over -10 %, 0, +10 %
reads about 0 as a mean, so its magnitude's mean is given beside it and shown; failed
points are counted by their reason."""

import numpy as np
import pytest

from cmmsd.plotting.figures import _sweep_point
from cmmsd.sweep.summary import summarize


def columns(errors, status=None, error_texts=None):
    n = len(errors)
    return {"point": np.arange(n, dtype=float),
            "status": np.array(status or ["ok"] * n, dtype=object),
            "error": np.array(error_texts or [""] * n, dtype=object),
            "method": np.array(["pooled"] * n, dtype=object),
            "jerk_error": np.array(errors, dtype=float)}


def test_a_signed_error_is_shown_by_its_magnitude():
    summary = summarize(columns([-0.10, 0.0, 0.10] * 4), ["method"], ["jerk_error"])
    stats = summary["axes"]["method"][0]["jerk_error"]
    assert stats["mean"] == pytest.approx(0.0, abs=1e-12)  # what the figure once showed
    assert stats["mean_abs"] == pytest.approx(0.2 / 3)
    value, bar, label = _sweep_point(stats, "jerk_error")
    assert value == pytest.approx(0.2 / 3) and label.startswith("mean |jerk_error|")
    assert bar == pytest.approx(np.std([0.1, 0, 0.1] * 4, ddof=1) / np.sqrt(12))


def test_failed_points_are_counted_by_reason():
    status = ["ok", "error", "error", "timeout"]
    texts = ["", "LearningError: diverged", "LearningError: diverged", ""]
    summary = summarize(columns([0.0, np.nan, np.nan, np.nan], status, texts), ["method"],
                        ["jerk_error"])
    assert summary["failure_reasons"] == {"LearningError": 2, "timeout": 1}
