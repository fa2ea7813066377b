"""The generated Structured Text, run by an independent interpreter
(``tests/st_interpreter.py``) against the simulator's plant: in the loop it is the
simulated controller bit for bit, with the same supervision (start check, non-finite
hold, latched fault, conditional integration), a move counter that saturates, and
Reset and Start acting on their rising edges."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from cmmsd import plan_move, simulate
from cmmsd.control import Supervision
from cmmsd.control.supervision import (FAULT_LATCHED, NONFINITE_INPUT, SATURATED,
                                       START_REFUSED)
from cmmsd.experiments import PaperScenario
from cmmsd.export import export_from_paper_scenario
from cmmsd.export.st_code import generate_st
from cmmsd.sim.stepper import PlantStepper

from ..st_interpreter import Instance, load

SCENARIO = PaperScenario()
N_SAMPLES = 1600


@pytest.fixture(scope="module")
def spec():
    return dataclasses.replace(export_from_paper_scenario(SCENARIO, "built-in paper-axis"),
                               supervision=Supervision(start_tolerance=1e-4, hold_samples=3))


@pytest.fixture(scope="module")
def blocks(spec):
    return load(generate_st(spec, "test")["cmmsd_controller.st"])


def cascade_inputs(spec, index: int) -> dict:
    c = spec.cascades[index].controller
    p = c.kernel_parameters()
    return dict(PositionGain=p[0], VelocityGain=p[1], IntegralGain=p[2],
                VelocityFeedforward=p[3], AccelerationFeedforward=p[4],
                FilterCoefficient=c.filter_coefficient(spec.period))


def run_st(spec, blocks, controller: str, *, initial_state=None, dropout=None,
           reset_pulse=False, start_tolerance=None, by_set=False):
    s = SCENARIO
    move = Instance(blocks["FB_JerkLimitedMove"])
    if controller == "af":
        servo, gains = Instance(blocks["FB_AccelerationFeedback"]), {}
    else:
        servo = Instance(blocks["FB_Cascade"])
        index = [c.name for c in spec.cascades].index(controller)
        gains = {"ParameterSet": index + 1} if by_set else cascade_inputs(spec, index)
    if start_tolerance is not None:
        gains["StartTolerance"] = start_tolerance
    plant = PlantStepper(s.chain, spec.segments, N_SAMPLES, period=s.period,
                         friction=s.friction, sensors=s.sensors, actuator=s.drive,
                         rng=np.random.default_rng(6), initial_state=initial_state)
    samples = []
    for k in range(N_SAMPLES):
        move(Start=True)  # a rising edge at k = 0, held from there
        samples.append(move.Sample)
        measured = plant.measure()
        encoder = math.nan if dropout is not None and dropout[k] else measured.encoder
        inputs = dict(Reset=(k == 0) if reset_pulse else True,
                      ReferencePosition=move.Position,
                      ReferenceAcceleration=move.Acceleration, Encoder=encoder, **gains)
        if controller == "af":
            inputs["Accelerometers"] = list(measured.accelerometers)
        servo(**inputs)
        assert math.isfinite(servo.Force)
        plant.apply(servo.Force, (move.Position, move.Velocity, move.Acceleration))
    assert servo.Error == bool(servo.Status & (START_REFUSED | FAULT_LATCHED))
    assert servo.ErrorID == (servo.Status if servo.Error else 0)
    return plant.trial(), servo.Status, samples, move


def law(spec, controller):
    if controller == "af":
        return spec.acceleration_feedback
    return next(c.controller for c in spec.cascades if c.name == controller)


@pytest.mark.parametrize("case", ["nominal", "offset", "saturated", "dropout", "latched"])
@pytest.mark.parametrize("controller", ["af", "pi-vff"])
def test_the_interpreted_st_is_the_simulated_controller(spec, blocks, controller, case):
    s = SCENARIO
    n = s.chain.n_masses
    z0 = np.concatenate([np.full(n, 0.3), np.zeros(n)]) if case in ("offset", "saturated") \
        else None
    # saturated: from the offset without a start check, so that the limit is reached and
    # the cascade's conditional integration decides the trial
    rules = Supervision(math.inf, 3) if case == "saturated" else spec.supervision
    dropout = None
    if case in ("dropout", "latched"):
        dropout = np.zeros(N_SAMPLES, dtype=bool)
        dropout[[300, 900, 901]] = True
        if case == "latched":
            dropout[1200:1210] = True
    expected = simulate(s.chain, law(spec, controller), spec.move, N_SAMPLES,
                        period=s.period, friction=s.friction, sensors=s.sensors,
                        actuator=s.drive, rng=np.random.default_rng(6), initial_state=z0,
                        supervision=rules, encoder_dropout=dropout)
    got, status, _, _ = run_st(spec, blocks, controller, initial_state=z0, dropout=dropout,
                               start_tolerance=rules.start_tolerance)
    assert np.array_equal(got.force, expected.force), (controller, case)
    assert np.array_equal(got.positions, expected.positions), (controller, case)
    assert status == int(expected.metrics["supervision"]), (controller, case)
    bits = {"nominal": 0, "offset": START_REFUSED, "saturated": SATURATED,
            "dropout": NONFINITE_INPUT, "latched": FAULT_LATCHED}[case]
    assert status & bits == bits


def test_reset_and_start_act_on_their_rising_edges_and_the_count_saturates(spec, blocks):
    held, _, samples, move = run_st(spec, blocks, "af")
    pulsed, _, _, _ = run_st(spec, blocks, "af", reset_pulse=True)
    assert np.array_equal(held.force, pulsed.force)  # held TRUE: no re-initialisation
    assert samples[:3] == [0, 1, 2] and samples[-1] == spec.move_samples
    assert move.Done and move.Position == spec.segments[-1, 1]
    assert samples.count(spec.move_samples) == N_SAMPLES - spec.move_samples


@settings(max_examples=60, derandomize=True, deadline=None)
@given(st.tuples(st.floats(-1.0, 1.0),
                 st.floats(1e-4, 2.0).flatmap(lambda d: st.sampled_from([d, -d])),
                 st.floats(0.05, 3.0), st.floats(0.1, 20.0),
                 st.one_of(st.floats(1.0, 1e4), st.just(math.inf))))
def test_the_plc_plans_plan_move_s_move(blocks, move):
    """FB_MovePlanner (PLCopen style) against cmmsd.trajectory.plan_move: the same
    segment table to 1e-12, the same sample count, Done at the end."""
    start, distance, v, a, j = move
    planner = Instance(blocks["FB_MovePlanner"])
    planner(Execute=True, StartPosition=start, Distance=distance, VMax=v, AMax=a,
            JMax=0.0 if math.isinf(j) else j)
    assert not planner.Error and planner.ErrorID == 0
    expected = plan_move(distance, v, a, j, start=start).segments()
    got = np.column_stack([planner.SegmentStart, planner.SegmentPosition,
                           planner.SegmentVelocity, planner.SegmentAcceleration,
                           planner.SegmentJerk])
    assert np.all(np.abs(got - expected) <= 1e-12 * np.maximum(1.0, np.abs(expected)))
    assert planner.MoveSamples == int(math.ceil(expected[-1, 0] / SCENARIO.period)) + 1


def test_the_plc_planner_follows_plcopen_conventions(blocks):
    planner = Instance(blocks["FB_MovePlanner"])
    planner(Execute=True, StartPosition=0.9, Distance=-0.9, VMax=2.0, AMax=4.0, JMax=65.0)
    assert planner.Busy and not planner.Done and planner.Sample == 0
    for _ in range(planner.MoveSamples + 3):
        planner(Execute=True)  # held: no re-planning
    assert planner.Done and not planner.Busy and planner.Position == 0.0
    planner(Execute=False)
    planner(Execute=True, Distance=0.0)  # a rising edge with a bad input
    assert planner.Error and planner.ErrorID == 1
    assert planner.Done and planner.Position == 0.0  # the last good plan is kept


@pytest.mark.parametrize("controller", ["pi-paper", "pi-vff", "pi-vff-aff"])
def test_every_baseline_is_a_selectable_parameter_set(spec, blocks, controller):
    """FB_Cascade's ParameterSet n runs the n-th exported baseline, the simulated one."""
    s = SCENARIO
    expected = simulate(s.chain, law(spec, controller), spec.move, N_SAMPLES,
                        period=s.period, friction=s.friction, sensors=s.sensors,
                        actuator=s.drive, rng=np.random.default_rng(6),
                        supervision=spec.supervision)
    got, _, _, _ = run_st(spec, blocks, controller, by_set=True)
    assert np.array_equal(got.force, expected.force), controller


@pytest.mark.parametrize("block", ["FB_AccelerationFeedback", "FB_Cascade"])
def test_a_task_cycle_other_than_the_period_is_refused(blocks, block):
    """TaskCycle, checked at the rising edge of Reset: another cycle than the exported
    Ts refuses the move (Error, 0 N, ErrorID 17 = CYCLE_MISMATCH + START_REFUSED); the
    exported one, within 1e-6, or 0 (not checked) runs it."""
    for cycle, refused in ((2e-3, True), (1e-3 * (1 + 5e-7), False), (0.0, False),
                           (float("nan"), True)):
        servo = Instance(blocks[block])
        servo(Reset=True, ReferencePosition=0.0, ReferenceAcceleration=4.0, Encoder=0.0,
              TaskCycle=cycle)
        assert servo.Error == refused and servo.ErrorID == (17 if refused else 0), cycle
        if refused:
            assert servo.Force == 0.0
        for _ in range(3):  # refused, it stays so; accepted, it runs
            servo(Reset=True, ReferencePosition=1e-4, ReferenceAcceleration=4.0,
                  Encoder=0.0, TaskCycle=cycle)
        assert (servo.Force == 0.0) == refused, cycle
