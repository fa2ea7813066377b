"""Named scenarios and the runs that produce a report; pure (no files, no plots)."""

from .paper import PaperScenario, Reproduction, Run, run_reproduction
from .robot import AxisRun, RobotRun, RobotScenario, run_paper_axis, run_robot_cycle
from .workspace import WorkspaceStudy, run_workspace_study

__all__ = ["WorkspaceStudy", "run_workspace_study", "AxisRun", "PaperScenario", "Reproduction", "RobotRun", "RobotScenario", "Run",
           "run_paper_axis", "run_reproduction", "run_robot_cycle"]
