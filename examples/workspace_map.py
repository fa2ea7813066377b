"""Learn a map of the robot X axis's modal masses over (x, z) from a few moves, then
schedule the acceleration feedback and the eq. (6) jerk of moves it never learned.

Run: python examples/workspace_map.py
"""

import numpy as np

from cmmsd.experiments import WorkspaceStudy, run_workspace_study

study = WorkspaceStudy()
result = run_workspace_study(study, seed=0)
print("moves never learned (x and z in m): map jerk, own learned jerk, error")
for t in result["tests"]:
    print(f"  x {t['move'][0]:.2f} -> {t['move'][1]:.2f}, z {t['move'][2]:.2f}:"
          f" {t['map']['jerk']:6.2f} {t['own']['jerk']:6.2f} m/s^3"
          f" {100 * t['jerk_error_vs_own']:+.2f} %  trusted: {t['map']['trusted']}")

# the learner on its own: where is the load mass known, and how well?
points = np.asarray(result["map"]["points"])
std = np.asarray(result["map"]["std"])[:, 1]
for z in (0.0, 0.4, 0.8):
    on = np.isclose(points[:, 1], z)
    print(f"load mass std at z = {z:.1f} m: {std[on].min():.2f} .. {std[on].max():.2f} kg")
