"""Sweep files: points, seeds, and every bad spec refused before any work starts."""

import numpy as np
import pytest

from cmmsd.io.scenario_files import ScenarioFileError
from cmmsd.sweep import SweepSpecError, parse_sweep, run_sweep


def spec(axes, **sweep):
    return {"kind": "sweep", "seed": 5, "sweep": {"axes": axes, **sweep},
            "scenario": {"iterations": 2}}


def test_points_are_the_product_of_the_axes_times_the_replicates():
    sweep = parse_sweep(spec([{"key": "learner", "values": ["paper", "pooled"]},
                              {"key": "stiffness_error", "grid": [-0.1, 0.1, 3]},
                              {"key": "axis.sensors.accelerometer_noise",
                               "random": [0.01, 0.1, 2], "log": True}], replicates=2))
    assert len(sweep.points) == 2 * 3 * 2 * 2
    assert [p.index for p in sweep.points] == list(range(24))
    assert sweep.axis_values["stiffness_error"] == pytest.approx([-0.1, 0.0, 0.1])
    noise = sweep.axis_values["axis.sensors.accelerometer_noise"]
    assert all(0.01 <= x <= 0.1 for x in noise) and noise[0] != noise[1]
    point = sweep.points[7]
    assert point.run.learner == point.values["learner"]
    assert point.run.axis.sensors.accelerometer_noise == point.values[
        "axis.sensors.accelerometer_noise"]
    # the seeds: point i's is the i-th child of the sweep's root, whatever runs with it
    root_children = np.random.SeedSequence(5).spawn(24)
    assert sweep.point_seed(7).generate_state(4).tolist() == \
        root_children[7].generate_state(4).tolist()
    # the same file gives the same random draws and the same digest
    again = parse_sweep(spec([{"key": "learner", "values": ["paper", "pooled"]},
                              {"key": "stiffness_error", "grid": [-0.1, 0.1, 3]},
                              {"key": "axis.sensors.accelerometer_noise",
                               "random": [0.01, 0.1, 2], "log": True}], replicates=2))
    assert again.axis_values == sweep.axis_values and again.digest == sweep.digest


@pytest.mark.parametrize("axes, extra, match", [
    ([{"key": "axis.sensors.noise", "values": [1.0]}], {},
     r"scenario.axis.sensors.noise.*is not a key of Sensors"),
    ([{"key": "axis.sensors.accelerometer_noise", "values": ["loud"]}], {},
     r"scenario.axis.sensors.accelerometer_noise.*must be a number"),
    ([{"key": "axis.sensors.accelerometer_noise", "values": [-0.1]}], {},
     r"axis.sensors.accelerometer_noise.*-0.1.*>= 0"),
    ([{"key": "learner", "values": []}], {}, r"axis learner.*exactly one of values"),
    ([{"key": "stiffness_error", "grid": [0.0, 1.0, 0]}], {}, r"is empty"),
    ([{"key": "learner", "values": ["paper"]}], {"replicates": 0}, r"replicates.*>= 1"),
    ([{"key": "learner", "values": ["paper"]}], {"metrics": ["speed"]}, r"metrics"),
    ([{"key": "learner", "values": ["paper"]}], {"workers": 3}, r"sweep.workers.*not a key"),
])
def test_bad_specs_are_refused_with_the_key(axes, extra, match):
    with pytest.raises(ScenarioFileError, match=match):
        parse_sweep(spec(axes, **extra), "bad.toml")


def test_an_unreachable_scheduler_fails_before_any_work(tmp_path):
    sweep = parse_sweep(spec([{"key": "learner", "values": ["paper"]}]))
    with pytest.raises(SweepSpecError, match=r"scheduler.*127.0.0.1:9.*cannot be reached"):
        run_sweep(sweep, tmp_path / "out", scheduler="tcp://127.0.0.1:9", connect_timeout=2.0)
    assert not (tmp_path / "out").exists()  # nothing was started or written


def test_the_digest_changes_with_the_results_not_with_the_grouping():
    base = spec([{"key": "learner", "values": ["paper", "pooled"]}])
    digest = parse_sweep(base).digest
    regrouped = spec([{"key": "learner", "values": ["paper", "pooled"]}], points_per_task=5)
    assert parse_sweep(regrouped).digest == digest
    reseeded = {**base, "seed": 6}
    assert parse_sweep(reseeded).digest != digest
    other = spec([{"key": "learner", "values": ["paper"]}])
    assert parse_sweep(other).digest != digest


def test_tasks_group_points_to_amortise_scheduling():
    from cmmsd.sweep.spec import SweepSpec, task_size

    assert task_size(SweepSpec(), 432, 2) == 32  # capped: little lost with a killed task
    assert task_size(SweepSpec(), 40, 2) == 5  # about 4 tasks per worker
    assert task_size(SweepSpec(), 3, 8) == 1
    assert task_size(SweepSpec(points_per_task=6), 432, 2) == 6
