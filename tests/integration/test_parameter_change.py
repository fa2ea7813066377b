"""A change of parameters on the drive (issue 22, item 2): taken at standstill, refused
with a code while the reference moves unless asked for, and bumpless for a cascade (its
integral keeps the force it holds); the generated C against the rule of
``cmmsd.control.supervision``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cmmsd import AccelerationFeedback, simulate
from cmmsd.control.supervision import (CHANGE_OK, CHANGE_REFUSED_MOVING, bumpless_integral,
                                       change_allowed)
from cmmsd.experiments import PaperScenario
from cmmsd.export.st_code import generate_st
from cmmsd.sim.stepper import PlantStepper

from ..st_interpreter import Instance, load
from .test_export import needs_compiler
from .test_parameter_blocks import compiled, spec  # noqa: F401 (the same export, compiled)

S = PaperScenario()
SETTLE = 800  # samples after the move's end: the standstill the change waits for


def first_cascade(compiled, spec):
    """The exported constants of the first baseline (a cffi struct)."""
    return compiled.ffi.addressof(compiled.lib, "CMMSD_CASCADE_" + spec.cascades[0].name
                                  .replace("-", "_").upper())[0]


def test_the_rule():
    assert change_allowed(0.25, 0.25, 0.0)
    assert not change_allowed(0.25, 0.2500001, 0.0)
    assert not change_allowed(0.25, 0.25, 1e-9)  # at the turning point of a move
    assert change_allowed(0.0, 0.3, 4.0, while_moving=True)
    assert not change_allowed(math.nan, math.nan, 0.0)  # NaN never equals itself
    assert bumpless_integral(2.0, 3.0, 6.0) * 6.0 == pytest.approx(2.0 * 3.0)


def _cascade_trial(compiled, spec, request, while_moving=0, bumpless=True, ask_from=1):
    """The first exported cascade in the loop, a change to ``request`` (a params struct)
    asked before every sample until taken. Returns the forces, the codes the C gave, the
    rule's answers, the sample of the change, and the integral before and after it."""
    ffi, lib = compiled.ffi, compiled.lib
    n_samples = int(round(spec.move.duration / S.period)) + SETTLE
    plant = PlantStepper(S.chain, compiled.segments, n_samples, period=S.period,
                         friction=S.friction, sensors=S.sensors, actuator=S.drive,
                         rng=np.random.default_rng(3))
    active = ffi.new("cmmsd_cascade_params *")
    active[0] = first_cascade(compiled, spec)
    state = ffi.new("cmmsd_cascade_state *")
    reference = ffi.new("cmmsd_reference *")
    clock = ffi.new("cmmsd_move_clock *")
    lib.cmmsd_move_clock_start(clock)
    forces, codes, rule = [], [], []
    changed, integrals = None, None
    for k in range(n_samples):
        lib.cmmsd_move_clock_next(clock, reference)
        encoder = plant.measure().encoder
        if k == 0:
            lib.cmmsd_cascade_init(state, active, encoder, reference.position)
        elif changed is None and k >= ask_from:
            rule.append(change_allowed(state.previous_reference, reference.position,
                                       reference.acceleration, bool(while_moving)))
            before = state.integral
            if bumpless:
                code = lib.cmmsd_cascade_params_change(state, reference, while_moving,
                                                       request, active)
            else:  # the plain swap, for comparison
                code = CHANGE_OK if rule[-1] else CHANGE_REFUSED_MOVING
                if code == CHANGE_OK:
                    active[0] = request[0]
            codes.append(code)
            if code == CHANGE_OK:
                changed, integrals = k, (before, state.integral)
        forces.append(lib.cmmsd_cascade_step(state, active, reference, encoder))
        plant.apply(forces[-1], (reference.position, reference.velocity,
                                 reference.acceleration))
    return np.array(forces), codes, rule, changed, integrals, plant.trial()


@needs_compiler
def test_a_change_waits_for_standstill_and_keeps_the_integral_force(compiled, spec):
    """Asked at every sample from the move's first, the change is refused (code 1) while
    the reference moves, exactly where the rule says so, and the loop until then is the
    exported cascade's simulated trial bit for bit; it is taken once the move has ended,
    with the integral's force kept: the command steps by a fraction of what a plain swap
    of the gains gives."""
    ffi, lib = compiled.ffi, compiled.lib
    original = first_cascade(compiled, spec)
    request = ffi.new("cmmsd_cascade_params *", original)
    request.integral_gain = original.integral_gain * 0.5
    request.velocity_gain = original.velocity_gain * 0.8
    forces, codes, rule, changed, (before, after), trial = _cascade_trial(compiled, spec,
                                                                          request)
    assert codes == [CHANGE_OK if allowed else CHANGE_REFUSED_MOVING for allowed in rule]
    move_samples = int(round(spec.move.duration / S.period))
    assert CHANGE_REFUSED_MOVING in codes and changed >= move_samples, (changed, move_samples)
    n = len(forces)
    expected = simulate(S.chain, spec.cascades[0].controller, spec.move, n, period=S.period,
                        friction=S.friction, sensors=S.sensors, actuator=S.drive,
                        rng=np.random.default_rng(3))
    assert np.array_equal(trial.force[:changed], expected.force[:changed])
    assert after * request.integral_gain == pytest.approx(before * original.integral_gain,
                                                          rel=1e-12)
    bumpless_step = abs(forces[changed] - forces[changed - 1])
    plain_forces, _, _, plain_changed, _, _ = _cascade_trial(compiled, spec, request,
                                                          bumpless=False)
    assert plain_changed == changed
    plain_step = abs(plain_forces[changed] - plain_forces[changed - 1])
    held = abs(original.integral_gain * before)  # the force the integral holds
    assert held > 1.0, held  # friction: there is something to keep
    assert plain_step > 0.3 * held and bumpless_step < 0.2 * plain_step, \
        (bumpless_step, plain_step, held)


@needs_compiler
def test_a_change_asked_while_moving_is_taken_at_once(compiled, spec):
    ffi, lib = compiled.ffi, compiled.lib
    original = first_cascade(compiled, spec)
    request = ffi.new("cmmsd_cascade_params *", original)
    request.integral_gain = original.integral_gain * 0.5
    _, codes, _, changed, _, _ = _cascade_trial(compiled, spec, request, while_moving=1)
    assert codes == [CHANGE_OK] and changed == 1


@needs_compiler
def test_an_af_change_is_refused_while_moving_and_leaves_the_active_set(compiled, spec):
    ffi, lib = compiled.ffi, compiled.lib
    learned = AccelerationFeedback.from_bandwidth(S.chain.masses, S.bandwidth)
    active = ffi.new("cmmsd_af_params *", ffi.addressof(lib, "CMMSD_AF_LEARNED")[0])
    request = ffi.new("cmmsd_af_params *", active[0])
    request.derivative_gain = learned.derivative_gain
    request.proportional_gain = learned.proportional_gain
    state = ffi.new("cmmsd_af_state *")
    reference = ffi.new("cmmsd_reference *")
    lib.cmmsd_af_init(state, active, 0.0, 0.0)
    state.previous_reference = 0.1
    reference.position, reference.acceleration = 0.1001, 0.0
    kept = (active.derivative_gain, active.proportional_gain)
    assert lib.cmmsd_af_params_change(state, reference, 0, request, active) == \
        CHANGE_REFUSED_MOVING
    assert (active.derivative_gain, active.proportional_gain) == kept
    reference.position = 0.1
    assert lib.cmmsd_af_params_change(state, reference, 0, request, active) == CHANGE_OK
    assert active.derivative_gain == learned.derivative_gain
    assert lib.cmmsd_af_params_change(state, reference, 1, request, active) == CHANGE_OK


def _st_cascade_trial(spec, gains, request, ask_from):
    """The same trial with the generated ST's FB_Cascade (interpreted): its gain inputs
    ``gains`` until sample ``ask_from``, ``request`` from there."""
    blocks = load(generate_st(spec, "test")["cmmsd_controller.st"])
    move, servo = Instance(blocks["FB_JerkLimitedMove"]), Instance(blocks["FB_Cascade"])
    n_samples = int(round(spec.move.duration / S.period)) + SETTLE
    plant = PlantStepper(S.chain, spec.segments, n_samples, period=S.period,
                         friction=S.friction, sensors=S.sensors, actuator=S.drive,
                         rng=np.random.default_rng(3))
    forces, refused = [], []
    for k in range(n_samples):
        move(Start=True)
        servo(Reset=True, ReferencePosition=move.Position,
              ReferenceAcceleration=move.Acceleration, Encoder=plant.measure().encoder,
              **(request if k >= ask_from else gains))
        forces.append(servo.Force)
        refused.append(servo.ChangeRefused)
        plant.apply(servo.Force, (move.Position, move.Velocity, move.Acceleration))
    return np.array(forces), refused


@needs_compiler
def test_the_st_cascade_changes_its_gains_as_the_c_code(compiled, spec):
    """New gain inputs from sample 200 (mid-move): FB_Cascade refuses them
    (ChangeRefused) exactly while the C code's change is refused, takes them at the same
    sample with the same bumpless integral, and gives the C code's forces bit for bit."""
    ffi, lib = compiled.ffi, compiled.lib
    c = spec.cascades[0].controller
    p = c.kernel_parameters()
    gains = dict(PositionGain=p[0], VelocityGain=p[1], IntegralGain=p[2],
                 VelocityFeedforward=p[3], AccelerationFeedforward=p[4],
                 FilterCoefficient=c.filter_coefficient(spec.period))
    request = dict(gains, IntegralGain=p[2] * 0.5, VelocityGain=p[1] * 0.8)
    original = first_cascade(compiled, spec)
    asked = ffi.new("cmmsd_cascade_params *", original)
    asked.integral_gain, asked.velocity_gain = request["IntegralGain"], request["VelocityGain"]
    c_forces, codes, _, changed, _, _ = _cascade_trial(compiled, spec, asked, ask_from=200)
    st_forces, refused = _st_cascade_trial(spec, gains, request, ask_from=200)
    assert np.array_equal(st_forces, c_forces)
    assert refused[200:changed] == [True] * (changed - 200) and not any(refused[changed:])
    assert not any(refused[:200]) and codes.count(CHANGE_REFUSED_MOVING) == changed - 200
