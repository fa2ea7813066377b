"""Any valid scenario written as TOML reads back as an equal object (the file is a
faithful description of the run), and a sweep's points validate as their objects do."""

import tomllib

from hypothesis import given, reject
from hypothesis import strategies as st

from cmmsd.errors import ExperimentError
from cmmsd.experiments import PaperScenario
from cmmsd.io.scenario_files import dumps_toml, from_plain, to_plain
from cmmsd.model import Chain, MotorFriction
from cmmsd.sim import Sensors


@st.composite
def scenarios(draw):
    n = draw(st.integers(2, 4))
    chain = Chain(tuple(draw(st.lists(st.floats(1.0, 500.0), min_size=n, max_size=n))),
                  tuple(draw(st.lists(st.floats(1e3, 1e7), min_size=n - 1, max_size=n - 1))),
                  tuple(draw(st.lists(st.floats(0.0, 500.0), min_size=n - 1,
                                      max_size=n - 1))))
    coulomb = draw(st.floats(0.0, 50.0))
    friction = MotorFriction(coulomb, draw(st.floats(0.0, 50.0)),
                             coulomb + draw(st.floats(0.0, 20.0)))
    sensors = Sensors(encoder_resolution=draw(st.floats(1e-9, 1e-4)),
                      accelerometer_noise=draw(st.floats(0.0, 1.0)),
                      force_noise=draw(st.floats(0.0, 10.0)),
                      accelerometer_bandwidth=draw(st.sampled_from([float("inf"), 200.0])))
    try:
        return PaperScenario(chain=chain, friction=friction, sensors=sensors,
                             initial_masses=tuple(m * 0.5 for m in chain.masses),
                             prior_std=(100.0,) * n, bandwidth=draw(st.floats(10.0, 200.0)),
                             trial_duration=draw(st.floats(4.0, 6.0)))
    except ExperimentError:  # a soft chain whose slowest move outlasts the trial
        reject()


@given(scenarios())
def test_a_scenario_survives_its_toml(scenario):
    text = dumps_toml({"kind": "reproduce", "scenario": to_plain(scenario)})
    back = from_plain(PaperScenario, tomllib.loads(text)["scenario"], "f.toml")
    assert to_plain(back) == to_plain(scenario)
    assert back.chain == scenario.chain and back.sensors == scenario.sensors
