"""The learning loop closed through files, as on a real machine, with the generated code
in the loop (software in the loop).

Each iteration: ``cmmsd export`` writes the C code of the current controller; the code
is compiled and run on the simulated Section V axis (the simulator's exact plant, with
its friction, sensors, noise and realistic drive), and its generated logger writes the
trial's CSV; ``cmmsd learn`` ingests that log into the session. The first controller
is the scenario's initial guess (``cmmsd export paper-axis``); the next ones are exported
from the session.

Needs a C compiler and cffi (``pip install 'cmmsd[sil]'``).
Run: python examples/learn_through_files.py [WORK_FOLDER]
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from cmmsd.cli import main as cmmsd
from cmmsd.experiments import PaperScenario
from cmmsd.export.sil import CompiledController, run_in_the_loop
from cmmsd.sim.stepper import PlantStepper

ITERATIONS = 3
SEED = 2026


def run(command: list[str]) -> None:
    print("$ cmmsd " + " ".join(command))
    status = cmmsd(command)
    if status not in (0, 3):  # 3: learned, the new controller refused (the old one stays)
        raise SystemExit(f"cmmsd {command[0]} failed with exit status {status}")


def trial_on_the_machine(code: Path, log: Path, scenario: PaperScenario, seed) -> None:
    """One trial of the compiled code on the simulated axis, logged by the code."""
    compiled = CompiledController.build(code)
    plant = PlantStepper(scenario.chain, compiled.segments, scenario.n_samples,
                         period=scenario.period, friction=scenario.friction,
                         sensors=scenario.sensors, actuator=scenario.drive,
                         rng=np.random.default_rng(seed))
    run_in_the_loop(compiled, plant, log=log)
    print(f"  trial of {code.name} on the axis -> {log.name}")


def session_settings(scenario: PaperScenario, schema: str) -> str:
    """The session's settings (a scenario file of kind learn): the learner of
    ``cmmsd reproduce``'s estimator study, "pooled, with friction terms" (prior std 100 kg,
    measurement std 5 N, the 25 Hz regression cut-off), the axis's known spring and
    damper for eq. (6) and the stability check, and the logger's schema."""
    from cmmsd.io.scenario_files import dumps_toml
    from cmmsd.learning.regression import DEFAULT_CUTOFF

    return dumps_toml({"kind": "learn", "scenario": {
        "log_schema": schema, "n_masses": scenario.chain.n_masses, "friction": True,
        "cutoff": DEFAULT_CUTOFF, "prior_masses": list(scenario.initial_masses),
        "prior_std": 100.0, "measurement_std": scenario.measurement_std,
        "bandwidth": scenario.bandwidth, "a_max": scenario.a_max,
        "stiffnesses": list(scenario.chain.stiffnesses),
        "dampings": list(scenario.chain.dampings)}})


def learn_through_files(work: Path, scenario: PaperScenario = PaperScenario(),
                        iterations: int = ITERATIONS, seed: int = SEED) -> dict:
    """Run the loop in ``work``; return the session's parameters.json."""
    session = work / "session"
    seeds = np.random.SeedSequence(seed).spawn(iterations)
    code = work / "code-0"
    run(["export", "paper-axis", "--target", "c", "--out", str(code), "--no-cascades"])
    for i in range(iterations):
        log = work / f"trial-{i}.csv"
        trial_on_the_machine(code, log, scenario, seeds[i])
        schema = str(code / "cmmsd_log_schema.json")
        if i == 0:
            settings = work / "session-settings.toml"
            settings.write_text(session_settings(scenario, schema))
            run(["learn", str(session), str(log), "--settings", str(settings)])
        else:
            run(["learn", str(session), str(log)])
        code = work / f"code-{i + 1}"
        run(["export", str(session), "--target", "c", "--out", str(code), "--no-cascades",
             "--distance", str(scenario.distance), "--v-max", str(scenario.v_max),
             "--force-limit", repr(scenario.drive.force_limit)])
    return json.loads((session / "parameters.json").read_text())


if __name__ == "__main__":
    folder = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(
        prefix="cmmsd-loop-"))
    parameters = learn_through_files(folder)
    controller = parameters["controller"]
    print(f"learned masses {np.round(parameters['masses'], 2).tolist()} kg, jerk "
          f"{controller['jerk']:.3f} m/s^3 after {ITERATIONS} trials (files in {folder})")
