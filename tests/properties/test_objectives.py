"""The recommendation rule (issue 23): over any set of candidates, the choice lies on the
Pareto front of (vibration, smoothing) by the stated measure, meets the tolerance when
any front candidate does, is the best of those by the objective's key, never takes the
jerk ramp against an impulse shaper of a third of its smoothing, and its runner-up
loses by the same rule. The front is checked against an independent sweep (sort by
vibration, keep the strictly falling smoothing), not the implementation's pairwise
test."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from cmmsd.calibration import MEASURES, choose, pareto_front
from cmmsd.calibration.recommend import JERK_SMOOTHING_RATIO, Candidate

FAMILIES = ("zv", "mzv", "ei", "2hump_ei", "3hump_ei", "zvdd", "jerk")


def _candidate(name, tuned_by, v, s, t, kv, ks):
    return Candidate(name=name, frequency=50.0, design_damping=0.1,
                     remaining_vibration=v, remaining_at_design=v, duration=0.01,
                     smoothing=s, max_acceleration_for_smoothing=1.0,
                     reference_move_time=t, time_lost=t - 0.1, tuned_by=tuned_by,
                     klipper_vibration=kv, klipper_smoothing=ks,
                     klipper_max_acceleration=1.0, klipper_score=1.0)


# distinct values (drawn from a grid, then made unique) keep ties out of the
# comparisons so the rule's order is the only thing under test
_fraction = st.integers(0, 400).map(lambda k: k / 2000.0)
_smoothing = st.integers(1, 4000).map(lambda k: k * 1e-6)
_move = st.integers(100, 600).map(lambda k: k * 1e-3)
candidate_sets = st.lists(
    st.tuples(st.sampled_from(FAMILIES), st.sampled_from(("cmmsd", "klipper")), _fraction,
              _smoothing, _move, _fraction, _smoothing),
    min_size=1, max_size=12,
    unique_by=(lambda x: (x[0], x[1]), lambda x: x[2], lambda x: x[3], lambda x: x[4],
               lambda x: x[5], lambda x: x[6]),
).map(lambda rows: [_candidate(*r) for r in rows])


def _front_by_sweep(candidates, measure):
    """Independent oracle: with distinct values, the front is the running minimum of
    smoothing in order of increasing vibration."""
    def smooth(c):
        return c.smoothing if measure == "cmmsd" else c.klipper_smoothing

    def vib(c):
        return c.remaining_vibration if measure == "cmmsd" else c.klipper_vibration

    front, best = [], math.inf
    for c in sorted(candidates, key=vib):
        if smooth(c) < best:
            front.append(c)
            best = smooth(c)
    return front


def _key(objective, measure):
    if objective == "smoothing":
        return lambda c: (c.smoothing_by(measure), c.reference_move_time)
    return lambda c: (c.reference_move_time, c.smoothing_by(measure))


@settings(max_examples=300)
@given(candidate_sets, st.sampled_from(MEASURES))
def test_the_front_is_the_independent_sweep(candidates, measure):
    assert {c.label for c in pareto_front(candidates, measure)} == \
        {c.label for c in _front_by_sweep(candidates, measure)}


@settings(max_examples=300)
@given(candidate_sets, st.sampled_from(("machine", "smoothing")), st.sampled_from(MEASURES),
       st.sampled_from((0.0, 0.02, 0.05, 0.1)))
def test_the_choice_follows_the_stated_rule(candidates, objective, measure, tolerance):
    chosen, runner, reason, front = choose(candidates, objective, tolerance, measure)
    assert chosen in front and front == pareto_front(candidates, measure)
    impulse_ok = [c for c in candidates
                  if c.name != "jerk" and c.vibration(measure) <= tolerance]
    excluded = [c for c in front if c.name == "jerk" and any(
        JERK_SMOOTHING_RATIO * o.smoothing_by(measure) <= c.smoothing_by(measure)
        for o in impulse_ok)]
    feasible = [c for c in front if c.vibration(measure) <= tolerance and c not in excluded]
    key = _key(objective, measure)
    if feasible:
        assert chosen.vibration(measure) <= tolerance
        assert key(chosen) == min(key(c) for c in feasible)
        assert chosen not in excluded
    else:  # nothing meets the tolerance: the least vibration on the front, said so
        assert chosen.vibration(measure) == min(c.vibration(measure) for c in front)
    if runner is not None:
        assert runner is not chosen and runner in front and reason
        if runner in feasible:
            assert key(runner) >= key(chosen)
        if runner in excluded:
            assert "impulse shaper" in reason
    else:
        assert len(front) == 1


@settings(max_examples=200)
@given(candidate_sets, st.sampled_from(MEASURES))
def test_the_choice_does_not_depend_on_the_order_given(candidates, measure):
    forward = choose(candidates, "machine", 0.05, measure)[0]
    backward = choose(candidates[::-1], "machine", 0.05, measure)[0]
    assert forward.label == backward.label


def test_a_jerk_ramp_loses_to_an_impulse_shaper_of_a_third_of_its_smoothing():
    jerk = _candidate("jerk", "cmmsd", 0.001, 3.0e-4, 0.150, 0.001, 3.0e-4)
    ei = _candidate("ei", "cmmsd", 0.040, 0.99e-4, 0.200, 0.040, 0.99e-4)
    assert choose([jerk, ei], "machine", 0.05, "cmmsd")[0] is ei
    closer = _candidate("ei", "cmmsd", 0.040, 1.01e-4, 0.200, 0.040, 1.01e-4)
    assert choose([jerk, closer], "machine", 0.05, "cmmsd")[0] is jerk  # faster, allowed


def test_an_empty_set_chooses_nothing():
    assert choose([], "machine", 0.05, "cmmsd") == (None, None, "", [])
