"""Hostile arguments to every public callable (issue 27, item 3): each of a valid call's
arguments replaced, one at a time, by wrong types, empty, huge, ragged, complex and
object arrays, NaN and inf, nested containers, None, text and booleans (the shared
strategies of ``api_surface``). Each case ends in one of the project's typed errors or a
sane result: never a bare exception, a hang, or silent garbage. ``make fuzz`` runs the
same corpus longer (at least 5,000 cases) and prints the counts."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings

from .api_surface import cases_for, examples, sane_for
from .fuzzing import classify

EXAMPLES = examples()
SLOW = {"identify_modes", "identify_record", "identify_records", "identify_resonances",
        "calibrate", "simulate_batch", "simulate_in_modes"}


def test_every_valid_example_is_accepted():
    """The examples are valid calls: what the fuzz mutates starts from a good call."""
    outcomes = {name: classify(lambda f=function, k=kwargs: f(**k), sane_for(example))
                for example in EXAMPLES for name, function, kwargs, _ in [example]}
    assert all(outcome == "ok" for outcome in outcomes.values()), \
        {n: o for n, o in outcomes.items() if o != "ok"}


@pytest.mark.parametrize("example", EXAMPLES, ids=[e[0] for e in EXAMPLES])
def test_hostile_arguments_give_typed_errors_or_sane_results(example):
    outcomes = []

    @settings(max_examples=8 if example[0] in SLOW else 30, derandomize=True, deadline=None,
              database=None, suppress_health_check=list(HealthCheck))
    @given(cases_for(example))
    def one(call):
        outcome = classify(call, sane_for(example))
        outcomes.append(outcome)
        assert outcome in ("typed", "ok"), (outcome, call.keywords)

    one()
    assert outcomes
