"""The learned friction as feed-forward (issue 22, item 5; ``cmmsd export
--friction-ff``): the exported C and ST add it as ``cmmsd.simulate`` adds its
``feedforward`` (bit for bit), it reaches the drive in the parameter block, and it
shrinks the tracking error that the friction leaves."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from cmmsd import simulate
from cmmsd.cli import main
from cmmsd.control.friction_feedforward import FrictionFeedforward, reference_velocities
from cmmsd.errors import ControlError
from cmmsd.experiments import PaperScenario
from cmmsd.export import export_from_paper_scenario
from cmmsd.export.parameter_block import KIND_ACCELERATION_FEEDBACK, af_block, decode_block
from cmmsd.export.sil import CompiledController, find_compiler, run_in_the_loop
from cmmsd.export.st_code import generate_st
from cmmsd.sim.stepper import PlantStepper

from ..st_interpreter import Instance, load

S = PaperScenario()
# what a session learns of the Section V axis's friction (Coulomb 10 N, viscous 5 N s/m;
# the stiction of 12 N is not in the model): its terms, rounded
LEARNED = FrictionFeedforward(viscous=7.7, coulomb=9.8, offset=-1.7)
N_SAMPLES = 1500


@pytest.fixture(scope="module")
def spec():
    return dataclasses.replace(export_from_paper_scenario(S, "built-in paper-axis"),
                               friction_feedforward=LEARNED)


def expected_trial(spec, law=None, n_samples=N_SAMPLES, seed=5, with_ff=True):
    law = law or spec.acceleration_feedback
    ff = LEARNED.force(reference_velocities(spec.segments, n_samples, S.period)) \
        if with_ff else None
    return simulate(S.chain, law, spec.move, n_samples, period=S.period,
                    friction=S.friction, sensors=S.sensors, actuator=S.drive,
                    rng=np.random.default_rng(seed), supervision=spec.supervision,
                    feedforward=ff)


def test_the_terms_are_checked_and_the_force_is_the_formula():
    with pytest.raises(ControlError, match="viscous"):
        FrictionFeedforward(viscous=float("nan"))
    with pytest.raises(ControlError, match="coulomb"):
        FrictionFeedforward.from_learned({"viscous": 1.0, "offset": 0.0})
    v = np.array([-0.5, 0.0, 2.0])
    assert LEARNED.force(v).tolist() == [7.7 * -0.5 - 9.8 - 1.7, -1.7, 7.7 * 2.0 + 9.8 - 1.7]


def test_the_reference_velocities_are_the_simulator_s(spec):
    trial = expected_trial(spec, with_ff=False)
    assert np.array_equal(reference_velocities(spec.segments, N_SAMPLES, S.period),
                          trial.reference_velocity)


def test_the_block_carries_the_terms(spec):
    block = decode_block(af_block(spec), kind=KIND_ACCELERATION_FEEDBACK, n_masses=2,
                         period=S.period)
    assert block.values[-3:] == (LEARNED.viscous, LEARNED.coulomb, LEARNED.offset)


@pytest.mark.skipif(find_compiler() is None, reason="no C compiler on this machine")
def test_the_compiled_feedforward_is_the_simulated_one_bit_for_bit(tmp_path, spec):
    pytest.importorskip("cffi")
    from .test_export import write_c

    compiled = CompiledController.build(write_c(tmp_path / "c", spec), "double")
    plant = PlantStepper(S.chain, compiled.segments, N_SAMPLES, period=S.period,
                         friction=S.friction, sensors=S.sensors, actuator=S.drive,
                         rng=np.random.default_rng(5))
    got = run_in_the_loop(compiled, plant)
    expected = expected_trial(spec)
    assert np.array_equal(got.force, expected.force)
    assert np.array_equal(got.positions, expected.positions)
    # the code without the terms is the simulation without them (they are data)
    block = af_block(dataclasses.replace(spec, friction_feedforward=None))
    plant = PlantStepper(S.chain, compiled.segments, N_SAMPLES, period=S.period,
                         friction=S.friction, sensors=S.sensors, actuator=S.drive,
                         rng=np.random.default_rng(5))
    without = run_in_the_loop(compiled, plant, parameter_block=block)
    assert np.array_equal(without.force, expected_trial(spec, with_ff=False).force)


def test_the_interpreted_st_adds_the_same_feedforward(spec):
    blocks = load(generate_st(spec, "test")["cmmsd_controller.st"])
    move, servo = Instance(blocks["FB_JerkLimitedMove"]), \
        Instance(blocks["FB_AccelerationFeedback"])
    n = 1200
    plant = PlantStepper(S.chain, spec.segments, n, period=S.period, friction=S.friction,
                         sensors=S.sensors, actuator=S.drive, rng=np.random.default_rng(5))
    for _ in range(n):
        move(Start=True)
        measured = plant.measure()
        servo(Reset=True, ReferencePosition=move.Position, MoveVelocity=move.Velocity,
              ReferenceAcceleration=move.Acceleration, Encoder=measured.encoder,
              Accelerometers=list(measured.accelerometers))
        plant.apply(servo.Force, (move.Position, move.Velocity, move.Acceleration))
    assert np.array_equal(plant.trial().force, expected_trial(spec, n_samples=n).force)


def test_the_feedforward_shrinks_the_tracking_error_friction_leaves(spec):
    """On the Section V axis with the learned masses: the motor's RMS tracking error
    during the move, with and without the learned friction fed forward (the same noise):
    measured 20.3 -> 15.0 um (seeds 5-7 alike); what stays is mostly the stiction
    (12 N) the learned model has no term for."""
    from cmmsd import AccelerationFeedback

    learned = AccelerationFeedback.from_bandwidth(S.chain.masses, S.bandwidth)
    moving = slice(0, spec.move_samples)
    errors = {}
    for with_ff in (False, True):
        trial = expected_trial(spec, law=learned, with_ff=with_ff)
        error = trial.reference_position[moving] - trial.positions[moving, 0]
        errors[with_ff] = float(np.sqrt(np.mean(error ** 2)))
    assert errors[True] < 0.8 * errors[False], errors


def test_the_cli_exports_a_session_s_learned_friction(tmp_path, capsys):
    from cmmsd.io.export_files import log_schema_document

    from .test_export_sessions import learn, make_log

    schema = tmp_path / "schema.json"
    schema.write_text(json.dumps(log_schema_document(2, S.period)))
    session = tmp_path / "session"
    assert learn(session, make_log(tmp_path / "a.csv", (200.0, 40.0), 1), schema) == 0
    parameters = json.loads((session / "parameters.json").read_text())
    out = tmp_path / "with-ff"
    assert main(["export", str(session), "--target", "c", "--out", str(out),
                 "--distance", "0.9", "--v-max", "2", "--force-limit", "2500",
                 "--no-cascades", "--friction-ff"]) == 0
    document = json.loads((out / "export.json").read_text())
    terms = document["friction_feedforward"]
    assert [terms["viscous"], terms["coulomb"], terms["offset"]] == [
        parameters["parameters"][name] for name in ("viscous", "coulomb", "offset")]
    assert "friction feed-forward: b = " in (out / "cmmsd_controller.h").read_text()
    assert main(["export", str(session), "--target", "c", "--out", str(tmp_path / "none"),
                 "--distance", "0.9", "--v-max", "2", "--force-limit", "2500",
                 "--no-cascades"]) == 0
    assert json.loads((tmp_path / "none" / "export.json").read_text())[
        "friction_feedforward"] is None
    assert main(["export", "paper-axis", "--target", "c", "--out", str(tmp_path / "s"),
                 "--friction-ff"]) == 2
    assert "--friction-ff" in capsys.readouterr().err
