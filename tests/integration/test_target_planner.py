"""The move planned on the target (issue 22, item 1): the exported C planner against
``cmmsd.trajectory.plan_move`` on a property-tested set of moves, the return move and
moves that reach neither v_max nor a_max included."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from cmmsd import plan_move
from cmmsd.errors import PlanningError
from cmmsd.experiments import PaperScenario
from cmmsd.export import export_from_paper_scenario
from cmmsd.export.sil import CompiledController, find_compiler

from .test_export import write_c

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")
SCENARIO = PaperScenario()
TOLERANCE = 1e-12  # [m, s, ...]: the bound on every row of the plan


@pytest.fixture(scope="module")
def compiled(tmp_path_factory):
    pytest.importorskip("cffi")
    spec = export_from_paper_scenario(SCENARIO, "built-in paper-axis")
    return CompiledController.build(write_c(tmp_path_factory.mktemp("planner"), spec),
                                    "double"), spec


def plan_on_target(compiled, start, distance, v, a, j):
    lib, ffi = compiled.lib, compiled.ffi
    plan = ffi.new("cmmsd_move_plan *")
    code = lib.cmmsd_move_plan_new(plan, start, distance, v, a, j)
    return code, plan


def rows_of(plan) -> np.ndarray:
    return np.array([[plan.segments[i][c] for c in range(5)] for i in range(8)])


def assert_same_plan(compiled, start, distance, v, a, j):
    code, plan = plan_on_target(compiled[0], start, distance, v, a, j)
    assert code == 0
    move = plan_move(distance, v, a, j, start=start)
    expected = move.segments()
    got = rows_of(plan)
    scale = np.maximum(1.0, np.abs(expected))
    assert np.all(np.abs(got - expected) <= TOLERANCE * scale), (got - expected)
    assert plan.samples == int(math.ceil(expected[-1, 0] / SCENARIO.period)) + 1
    return move, plan


moves = st.tuples(
    st.floats(-1.0, 1.0),                                       # start [m]
    st.floats(1e-4, 2.0).flatmap(lambda d: st.sampled_from([d, -d])),  # distance [m]
    st.floats(0.05, 3.0), st.floats(0.1, 20.0),                 # v_max, a_max
    st.one_of(st.floats(1.0, 1e4), st.just(math.inf)))          # j_max


@settings(max_examples=300, derandomize=True, deadline=None)
@given(moves)
def test_the_target_plans_plan_move_s_move(compiled, move):
    start, distance, v, a, j = move
    assert_same_plan(compiled, start, distance, v, a, j)


@pytest.mark.parametrize("case", [
    (0.0, 0.9, 2.0, 4.0, 65.0786),     # Section V: a_max reached, v_max not
    (0.9, -0.9, 2.0, 4.0, 65.0786),    # its return move, from the target
    (0.0, 1e-3, 2.0, 4.0, 65.0786),    # neither limit reached
    (0.2, 2.0, 0.5, 4.0, 500.0),       # cruise at v_max
    (0.0, 0.3, 1.0, 3.0, math.inf),    # bang-bang
])
def test_named_moves_and_their_references(compiled, case):
    move, plan = assert_same_plan(compiled, *case)
    lib, ffi = compiled[0].lib, compiled[0].ffi
    reference = ffi.new("cmmsd_reference *")
    clock = ffi.new("cmmsd_move_clock *")
    lib.cmmsd_move_clock_start(clock)
    times = np.arange(plan.samples + 20) * SCENARIO.period
    p, v, acc, _ = move.at(times)
    for k in range(plan.samples + 20):
        lib.cmmsd_move_plan_next(plan, clock, reference)
        assert abs(reference.position - p[k]) <= 1e-12 * max(1.0, abs(p[k])), k
        assert abs(reference.velocity - v[k]) <= 1e-9 and abs(reference.acceleration
                                                               - acc[k]) <= 1e-6
    assert clock.done and clock.k == plan.samples
    assert reference.position == move.target


def test_the_exported_move_planned_on_the_target_is_the_table_bit_for_bit(compiled):
    built, spec = compiled
    lib, ffi = built.lib, built.ffi
    m = spec.move
    code, plan = plan_on_target(built, m.start, m.distance, m.v_max, m.a_max, m.j_max)
    assert code == 0 and np.array_equal(rows_of(plan), spec.segments)
    assert plan.samples == spec.move_samples
    a, b = ffi.new("cmmsd_reference *"), ffi.new("cmmsd_reference *")
    for k in range(0, spec.move_samples + 5, 7):
        lib.cmmsd_move_reference(k, a)
        lib.cmmsd_move_plan_reference(plan, k, b)
        assert (a.position, a.velocity, a.acceleration) == \
            (b.position, b.velocity, b.acceleration)


@pytest.mark.parametrize("bad", [
    (0.0, 0.0, 1.0, 1.0, 1.0), (0.0, math.nan, 1.0, 1.0, 1.0), (math.inf, 1.0, 1.0, 1.0, 1.0),
    (0.0, 1.0, 0.0, 1.0, 1.0), (0.0, 1.0, 1.0, -1.0, 1.0), (0.0, 1.0, 1.0, 1.0, 0.0),
    (0.0, 1.0, math.inf, 1.0, 1.0), (0.0, 1.0, 1.0, 1.0, math.nan)])
def test_bad_inputs_are_refused_as_plan_move_refuses_them(compiled, bad):
    built = compiled[0]
    code, plan = plan_on_target(built, *bad)
    assert code == 1
    start, distance, v, a, j = bad
    with pytest.raises(PlanningError):
        plan_move(distance, v, a, j, start=start)
