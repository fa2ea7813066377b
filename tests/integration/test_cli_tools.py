"""cmmsd shaper and cmmsd resonance end to end."""

import subprocess

from .test_cli import cmmsd_command
from ..shared_data import needs_shared_data
from ..reference.test_resonance import DAISY


def test_shaper_prints_impulses_and_writes_the_plot(tmp_path):
    completed = subprocess.run(cmmsd_command() + ["shaper", "--kind", "zvd", "--freq", "8.5",
                                                  "--damping", "0.02", "--out", str(tmp_path)],
                               capture_output=True, text=True, timeout=300)
    assert completed.returncode == 0, completed.stderr
    assert "0.499507" in completed.stdout and "time [s]" in completed.stdout
    assert (tmp_path / "shaper_zvd.png").read_bytes()[:4] == b"\x89PNG"


def test_shaper_refuses_bad_damping(tmp_path):
    completed = subprocess.run(cmmsd_command() + ["shaper", "--kind", "zv", "--freq", "5",
                                                  "--damping", "1.5"], capture_output=True,
                               text=True, timeout=300)
    assert completed.returncode == 2
    assert "damping=1.5: must be in [0, 1)" in completed.stderr


@needs_shared_data
def test_resonance_on_the_measured_arm(tmp_path):
    completed = subprocess.run(cmmsd_command() + [
        "resonance", str(DAISY), "--period", "0.01", "--column", "1", "--input-column", "0",
        "--fmin", "2", "--fmax", "30", "--out", str(tmp_path)], capture_output=True, text=True,
        timeout=300)
    assert completed.returncode == 0, completed.stderr
    assert ("12.6" in completed.stdout or "12.7" in completed.stdout)
    assert "unresolved" in completed.stdout
    assert (tmp_path / "spectrum_robot_arm_frf.png").read_bytes()[:4] == b"\x89PNG"


@needs_shared_data
def test_resonance_refuses_a_missing_column(tmp_path):
    completed = subprocess.run(cmmsd_command() + ["resonance", str(DAISY), "--period", "0.01",
                                                  "--column", "5"], capture_output=True,
                               text=True, timeout=300)
    assert completed.returncode == 2
    assert "robot_arm.dat='--column 5': must be a column of the file (0 .. 1)" in \
        completed.stderr
