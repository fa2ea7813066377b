"""The learning loop closed through files, as on a real machine, with the generated code
in the loop (software in the loop).

Each iteration: ``cmmsd export`` writes the C code of the current controller; the code
is compiled and run on the simulated Section V axis (the simulator's exact plant, with
its friction, sensors, noise and realistic drive), and its generated logger writes the
trial's CSV; ``cmmsd learn`` ingests that log into the session. The first controller
is the scenario's initial guess (``cmmsd export paper-axis``); the session is created
with the settings that export writes (``cmmsd_session.toml``: the learner of ``cmmsd
reproduce``'s estimator study, "pooled, with friction terms", the axis's spring and
damper, the log schema and a 25 Hz low-pass); the next controllers are exported from
the session.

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

ITERATIONS = 5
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
        if i == 0:  # the session's settings as the first export wrote them
            run(["learn", str(session), str(log), "--settings",
                 str(code / "cmmsd_session.toml")])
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
