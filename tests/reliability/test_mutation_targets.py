"""The refusals the audit planted bugs into, each asserted on its own, so that removing
one fails a test (bench/mutation.py plants them; issue 27, item 6)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cmmsd.errors import CmmsdError, LearningError
from cmmsd.io import LogSchema, read_log
from cmmsd.learning import StabilityGuard
from cmmsd.sessions import SessionError, SessionSettings


@pytest.mark.parametrize("prior", [0.0, -1.0, -1e-9])
def test_a_prior_mass_of_zero_or_less_is_refused(prior):
    with pytest.raises(SessionError, match=r"prior_masses\[0\]"):
        SessionSettings(prior_masses=(prior,))


@pytest.mark.parametrize("bandwidth", [math.nan, math.inf, -1.0, 0.0])
def test_the_guard_refuses_a_bandwidth_that_is_not_a_positive_number(bandwidth):
    with pytest.raises(LearningError, match="bandwidth"):
        StabilityGuard((1e5,), (50.0,), bandwidth, 1e-3)


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_a_log_with_a_non_finite_sample_is_refused(tmp_path, bad):
    rows = "".join(f"{k * 1e-3:.3f},{1e-4 * k:.6f},{(bad if k == 7 else '1.0')}\n"
                   for k in range(100))
    path = tmp_path / "log.csv"
    path.write_text("t,x,u\n" + rows)
    schema = LogSchema.from_dict({"time": "t", "signals": {"encoder": "x", "force": "u"},
                                  "unit_checks": False})
    with pytest.raises(CmmsdError, match="row 7"):
        read_log(path, schema)


def test_sane_checks_are_not_constant():
    """The fuzz's sanity checks of the guard and the settings look at the result."""
    from .fuzzing import api_cases

    checks = {name: sane for name, _, sane in api_cases()}
    guard = StabilityGuard.__new__(StabilityGuard)
    object.__setattr__(guard, "bandwidth", math.nan)
    object.__setattr__(guard, "period", 1e-3)
    assert not checks["StabilityGuard"](guard)
    settings = SessionSettings.__new__(SessionSettings)
    object.__setattr__(settings, "prior_masses", (-1.0,))
    object.__setattr__(settings, "prior_std", 1.0)
    object.__setattr__(settings, "measurement_std", 1.0)
    object.__setattr__(settings, "change_budget", 0.25)
    assert not checks["SessionSettings"](settings)
    assert np.isfinite(1.0)
