"""The measured EMPS axis: mass and friction recovered through the log reader, within 2 %
of the published IDIM-LS values (Janot, Gautier and Brunot 2019), and the force of the
pulse experiment predicted as well as the authors' model does."""

import pytest

from cmmsd.io import builtin_schema, read_log
from cmmsd.learning import FrictionTerms, PooledEstimator, identification_signals, relative_error

from ..shared_data import data_file, require_shared_data

PUBLISHED = {"m1": 95.1089, "viscous": 203.5034, "coulomb": 20.3935, "offset": -3.1648}


@pytest.fixture(scope="module")
def estimate():
    require_shared_data()
    trial = read_log(data_file("emps", "DATA_EMPS.mat"), builtin_schema("emps"))
    observation, names, force = identification_signals(trial, FrictionTerms())
    estimator = PooledEstimator(names, [0.0] * 4, [1e6] * 4, measurement_std=2.0)
    state = estimator.update(observation, force)
    return state, estimator, observation, force


def test_parameters_within_2_percent_of_the_published(estimate):
    state, estimator, _, _ = estimate
    for name, value in PUBLISHED.items():
        assert state.as_dict()[name] == pytest.approx(value, rel=0.02), name
    # the excitation is as good as the authors report (their condition number: 26)
    assert estimator.condition_number() < 30


def test_relative_errors_match_the_published(estimate):
    state, _, observation, force = estimate
    assert relative_error(observation, force, state.mean) == pytest.approx(0.0408, abs=0.005)
    pulses = read_log(data_file("emps", "DATA_EMPS_PULSES.mat"), builtin_schema("emps"))
    x, _, y = identification_signals(pulses, FrictionTerms())
    assert relative_error(x, y, state.mean) == pytest.approx(0.0598, abs=0.006)


def test_without_friction_terms_the_force_is_explained_far_worse(estimate):
    # u = m a alone (the paper's regression): on this symmetric excitation the mass stays
    # close, but the friction force is left in the residual
    state_f, _, observation_f, force_f = estimate
    trial = read_log(data_file("emps", "DATA_EMPS.mat"), builtin_schema("emps"))
    observation, names, force = identification_signals(trial, None)
    state = PooledEstimator(names, [0.0], [1e6], 2.0).update(observation, force)
    assert relative_error(observation, force, state.mean) > 5 * relative_error(
        observation_f, force_f, state_f.mean)
