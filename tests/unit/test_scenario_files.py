"""Scenario files: every built-in scenario round-trips through TOML into equal frozen
objects, and every bad file names the file, the key path and what is allowed."""

import tomllib

import pytest

from cmmsd.io.catalog import builtin_scenarios, kind_types, load_scenario, show
from cmmsd.io.scenario_files import ScenarioFileError, replace_path, to_plain


@pytest.mark.parametrize("name", sorted(builtin_scenarios()))
def test_every_builtin_round_trips_through_toml(name, tmp_path):
    text = show(name)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    kind, obj, seed = load_scenario(path, tuple(kind_types()))
    assert kind == builtin_scenarios()[name]["kind"]
    if kind == "sweep":
        assert to_plain(obj.base) == tomllib.loads(text)["scenario"]
        assert len(obj.points) > 0
    else:
        assert to_plain(obj) == tomllib.loads(text)["scenario"]


def write(tmp_path, text):
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("text, match", [
    ('kind = "reproduce"\n[scenario]\nbandwdith = 3.0\n',
     r"s.toml: scenario.bandwdith.*is not a key of PaperScenario"),
    ('kind = "reproduce"\n[scenario.sensors]\naccelerometer_noise = "loud"\n',
     r"s.toml: scenario.sensors.accelerometer_noise='loud'.*must be a number"),
    ('kind = "reproduce"\n[scenario.sensors]\naccelerometer_noise = -1.0\n',
     r"s.toml: scenario.sensors.accelerometer_noise.*-1.0.*>= 0"),
    ('kind = "reproduce"\n[scenario.chain]\nmasses = [200.0]\n',
     r"s.toml: scenario"),
    ('kind = "reproduce"\n[scenario]\nn_iterations = 2.5\n',
     r"s.toml: scenario.n_iterations=2.5.*must be an integer"),
    ('kind = "simulate-robot"\n[scenario]\n', r"s.toml: kind='simulate-robot'.*must be one of"),
    ('kind = "reproduce"\nseed = -3\n', r"s.toml: seed=-3.*>= 0"),
    ('kind = "reproduce"\n[scenario\n', r"s.toml.*does not parse"),
])
def test_bad_files_name_the_file_and_the_key(tmp_path, text, match):
    with pytest.raises(ScenarioFileError, match=match):
        load_scenario(write(tmp_path, text), ("reproduce",))


def test_a_file_changes_only_what_it_says(tmp_path):
    _, scenario, seed = load_scenario(write(tmp_path, 'kind = "reproduce"\nseed = 4\n'
                                            '[scenario.friction]\ncoulomb = 3.0\n'),
                                      ("reproduce",))
    assert scenario.friction.coulomb == 3.0
    assert scenario.friction.viscous == 5.0  # the default
    assert seed == 4


def test_replace_path_reaches_into_tuples_and_validates():
    from cmmsd.experiments.learning_run import LearningRun

    run = replace_path(LearningRun(), "axis.chain.stiffnesses[0]", 1.2e5)
    assert run.axis.chain.stiffnesses == (1.2e5,)
    with pytest.raises(ScenarioFileError, match=r"axis.chain.stiffnesses\[3\]"):
        replace_path(LearningRun(), "axis.chain.stiffnesses[3]", 1.0)
    with pytest.raises(ScenarioFileError, match=r"axis.sensors.noise.*not a key of Sensors"):
        replace_path(LearningRun(), "axis.sensors.noise", 1.0)
    with pytest.raises(ScenarioFileError, match=r"learner.*must be one of"):
        replace_path(LearningRun(), "learner", "magic")
