"""The built-in scenarios, and scenario files read into the objects each command runs.

``kind`` says which command a file is for and what ``[scenario]`` holds::

    | kind | command | ``[scenario]`` holds |
    |---|---|---|
    | reproduce | ``cmmsd reproduce --scenario F`` | ``PaperScenario`` |
    | simulate-paper | ``cmmsd simulate --scenario F`` | ``PaperScenario`` |
    | simulate-robot | ``cmmsd simulate --scenario F`` | ``RobotScenario`` |
    | workspace | ``cmmsd simulate --scenario F`` | ``WorkspaceStudy`` |
    | learn | ``cmmsd learn --settings F`` | ``SessionSettings`` |
    | sweep | ``cmmsd sweep F`` | ``LearningRun`` (the base point; ``[sweep]`` the axes) |
"""

from __future__ import annotations

import os
from pathlib import Path

from .scenario_files import (ScenarioFileError, dumps_toml, file_seed, from_plain, read_toml,
                             to_plain)


def kind_types() -> dict[str, type]:
    from ..experiments import PaperScenario, RobotScenario, WorkspaceStudy
    from ..experiments.learning_run import LearningRun
    from ..sessions import SessionSettings

    return {"reproduce": PaperScenario, "simulate-paper": PaperScenario,
            "simulate-robot": RobotScenario, "workspace": WorkspaceStudy,
            "learn": SessionSettings, "sweep": LearningRun}


def robustness_sweep(quick: bool = False) -> dict:
    """The robustness study that ships (``examples/robustness.toml`` is this document):
    the Section V axis over accelerometer noise, friction, stiffness error and initial-mass
    error, for the paper's filter and the project's default learner. ``quick``: a corner
    of it, for tests."""
    from ..experiments.learning_run import LearningRun
    from ..sweep.spec import SweepAxis, SweepSpec, sweep_document

    axes = (
        SweepAxis("axis.sensors.accelerometer_noise", values=(0.0, 0.02, 0.1, 0.3)),
        SweepAxis("friction_scale", values=(0.0, 1.0, 3.0)),
        SweepAxis("stiffness_error", values=(-0.2, 0.0, 0.2)),
        SweepAxis("initial_mass_error", values=(-0.5, 0.0, 1.0)),
        SweepAxis("learner", values=("paper", "pooled")),
    )
    replicates = 2
    if quick:
        axes = tuple(SweepAxis(a.key, values=a.values[::2] if len(a.values) > 2
                               else a.values) for a in axes[:2]) + (axes[-1],)
        replicates = 1
    spec = SweepSpec(axes=axes, replicates=replicates, points_per_task=6, timeout=300.0,
                     metrics=("jerk_error", "mass_error", "iterations_to_2pct", "cycle_time",
                              "residual_vibration", "rms_tracking_error", "refused_updates"),
                     holds={"jerk_error": 0.02})
    return sweep_document("robustness", spec, LearningRun(iterations=4), seed=2026)


def builtin_scenarios() -> dict[str, dict]:
    """Every built-in scenario as the plain data of its file."""
    from ..experiments import PaperScenario, RobotScenario, WorkspaceStudy
    from ..sessions import SessionSettings

    def document(kind: str, obj) -> dict:
        return {"kind": kind, "seed": 0, "scenario": to_plain(obj)}

    return {
        "paper": document("reproduce", PaperScenario()),
        "paper-axis": document("simulate-paper", PaperScenario()),
        "robot": document("simulate-robot", RobotScenario()),
        "workspace": document("workspace", WorkspaceStudy()),
        "emps": document("learn", SessionSettings()),
        "robustness": robustness_sweep(),
    }


def show(name: str) -> str:
    """A built-in scenario as TOML, with a header saying how to run it."""
    scenarios = builtin_scenarios()
    if name not in scenarios:
        raise ScenarioFileError("scenario", name, f"is not built in ({sorted(scenarios)})")
    data = scenarios[name]
    header = (f"# cmmsd built-in scenario '{name}' (kind {data['kind']}); SI units.\n"
              "# Edit and run it with the command of its kind (see cmmsd scenario --help).\n")
    return header + dumps_toml(data)


def load_scenario(source: str | os.PathLike[str], kinds: tuple[str, ...]):
    """``(kind, object, seed)`` from a scenario file, or from a built-in name."""
    path = Path(source)
    if path.suffix == ".toml" or path.exists():
        data = read_toml(path)
        origin = str(path)
    else:
        scenarios = builtin_scenarios()
        if str(source) not in scenarios:
            raise ScenarioFileError("scenario", str(source), "is neither a .toml file nor a "
                                    f"built-in scenario ({sorted(scenarios)})")
        data, origin = scenarios[str(source)], f"built-in {source}"
    kind = data.get("kind")
    if kind not in kinds:
        raise ScenarioFileError(f"{origin}: kind", kind, f"must be one of {list(kinds)} here")
    if kind == "sweep":
        from ..sweep.spec import parse_sweep

        sweep = parse_sweep(data, origin)
        return kind, sweep, sweep.seed
    seed = file_seed(data, origin, {"kind", "seed", "scenario"})
    obj = from_plain(kind_types()[kind], data.get("scenario", {}), origin, "scenario")
    return kind, obj, seed


__all__ = ["builtin_scenarios", "kind_types", "load_scenario", "robustness_sweep", "show"]
