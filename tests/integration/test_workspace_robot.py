"""The workspace map on the robot's X axis: moves never learned, scheduled from the map,
against their own learned optimum; a curved mass field; the CLI end to end."""

import json
import subprocess

import numpy as np
import pytest

from cmmsd.experiments import RobotScenario, WorkspaceStudy, run_workspace_study
from cmmsd.experiments.robot import _grid, y_axis_map, z_axis_map
from cmmsd.model import Chain, ParameterMap

from .test_cli import cmmsd_command


@pytest.fixture(scope="module")
def study():
    return run_workspace_study(seed=0)


def test_unlearned_moves_get_within_half_a_percent_of_their_own_optimum(study):
    assert len(study["tests"]) == 4
    for t in study["tests"]:
        assert abs(t["jerk_error_vs_own"]) <= 0.005, t["move"]
        assert abs(t["jerk_error_vs_true"]) <= 0.005, t["move"]
        assert t["mass_error_vs_true"] <= 0.01
        assert t["map"]["trusted"]
        # and the move behaves like its own optimum: settling within 2 ms
        assert t["map"]["settle_time"] == pytest.approx(t["own"]["settle_time"], abs=2e-3)


def test_the_map_knows_where_it_was_not_taught(study):
    m = study["map"]
    points, std = np.asarray(m["points"]), np.asarray(m["std"])
    taught = np.isclose(points[:, 1], 0.7)  # two training moves ran along z = 0.7
    untaught = np.isclose(points[:, 1], 0.0)  # below every training move
    assert np.all(std[untaught, 1] > std[taught, 1])
    error = np.abs(np.asarray(m["mean"]) - np.asarray(m["true"]))
    # the truth lies within three deviations nearly everywhere
    assert np.mean(error <= 3 * std + 0.05) >= 0.9


def test_a_curved_mass_field_is_followed_within_two_percent():
    def chain(x, z):
        return Chain((200.0, 30.0 + 40.0 * (z / 0.8) ** 2), (0.95e5 * (1 - 0.15 * x),), (80.0,))

    x_map = ParameterMap.from_function(("x", "z"), (_grid("x"), _grid("z")), chain)
    robot = RobotScenario(maps={"x": x_map, "y": y_axis_map(), "z": z_axis_map()})
    result = run_workspace_study(WorkspaceStudy(robot=robot), seed=1)
    for t in result["tests"]:
        assert abs(t["jerk_error_vs_own"]) <= 0.02, t["move"]


def test_cli_writes_the_workspace_study(tmp_path):
    out = tmp_path / "ws"
    completed = subprocess.run(cmmsd_command() + ["simulate", "--scenario", "workspace",
                                                  "--out", str(out)],
                               capture_output=True, text=True, timeout=600)
    assert completed.returncode == 0, completed.stderr
    summary = json.loads((out / "results.json").read_text())
    assert len(summary["tests"]) == 4
    assert (out / "workspace_map.png").stat().st_size > 10_000
    assert "Moves never learned" in (out / "report.md").read_text()
    assert "own jerk" in completed.stdout
