"""Believable uncertainty (issue 12): the batch-means sandwich against the Monte Carlo
scatter of the estimate itself, the consistency test against scipy's chi-square, the
Birge scaling of logs that disagree, ill-conditioned pairs named, and the EMPS logs,
whose masses differ by 43 of the old standard deviations, flagged as a mismatch."""

import json

import numpy as np
import pytest
import scipy.signal
import scipy.stats

from cmmsd.learning.uncertainty import consistency, correlated_pairs, pool, sandwich_fit

from ..shared_data import data_file, needs_shared_data


def regression(rng, n=4000, rho=0.0):
    """Smooth regressors (a move's acceleration and velocity, a constant) and AR(1)
    residuals with coefficient ``rho``, unit variance."""
    t = np.linspace(0.0, 4.0, n)
    x = np.column_stack((np.sin(2 * np.pi * 0.5 * t), np.cos(2 * np.pi * 1.3 * t),
                         np.ones(n)))
    noise = scipy.signal.lfilter([np.sqrt(1 - rho ** 2)], [1.0, -rho], rng.standard_normal(n))
    return x, x @ np.array([2.0, -1.0, 0.5]) + noise


@pytest.mark.parametrize("rho", [0.0, 0.95])
def test_the_sandwich_std_is_the_scatter_of_the_estimate(rho):
    rng = np.random.default_rng(1)
    estimates, reported, model = [], [], []
    for _ in range(400):
        fit = sandwich_fit(*regression(rng, rho=rho))
        estimates.append(fit.mean)
        reported.append(fit.std)
        model.append(np.sqrt(np.diag(fit.model_covariance)))
    scatter = np.std(estimates, axis=0, ddof=1)
    # measured (this seed): reported / scatter 0.94-0.96 (independent) and 0.85-0.87
    # (rho 0.95: batch means is biased low by the correlation that crosses block edges),
    # while the independent-residual std is 6.3-6.5x too small; 400 replications
    assert np.mean(reported, axis=0) == pytest.approx(scatter, rel=0.2)
    if rho > 0:  # the independent-residual std is several times too small
        assert np.all(scatter / np.mean(model, axis=0) > 3.0)
    else:
        assert np.mean(model, axis=0) == pytest.approx(scatter, rel=0.2)


def test_consistency_is_scipys_chi_square():
    a, b = np.array([1.0, 2.0]), np.array([1.3, 1.6])
    ca, cb = np.diag([0.01, 0.04]), np.array([[0.02, 0.005], [0.005, 0.03]])
    check = consistency(a, ca, b, cb)
    d = a - b
    chi2 = d @ np.linalg.inv(ca + cb) @ d
    assert check.chi2 == pytest.approx(chi2, rel=1e-12)
    assert check.probability == pytest.approx(scipy.stats.chi2.sf(chi2, 2), rel=1e-12)
    assert check.worst == 0  # 0.3 / sqrt(0.03) = 1.73 std against 0.4 / sqrt(0.07) = 1.51


def test_the_birge_ratio_scales_only_logs_that_disagree():
    c = np.diag([0.01, 0.01])
    prior = (np.zeros(2), np.eye(2) * 1e-12)
    rng = np.random.default_rng(2)
    agreeing = [(np.array([1.0, 2.0]) + rng.normal(0, 0.1, 2), c) for _ in range(40)]
    ratios = pool(agreeing, *prior).birge_ratios
    assert np.all((0.7 < ratios) & (ratios < 1.3))  # about 1: chi-square of 39 dof each
    apart = [(np.array([1.0, 2.0]), c), (np.array([2.0, 2.0]), c)]  # 7 std apart in m1
    pooled = pool(apart, *prior)
    assert pooled.birge_ratios[0] == pytest.approx(np.sqrt(0.5 ** 2 / 0.01 * 2), rel=1e-6)
    assert pooled.birge_ratios[1] < 1e-9  # the logs agree exactly: not scaled (below 1)
    # the standard error of the mean of 1 and 2, not the 0.07 of two logs pooled naively
    assert pooled.std == pytest.approx([0.5, 0.1 / np.sqrt(2)], rel=1e-6)


def test_collinear_parameters_are_named_with_their_correlation():
    rng = np.random.default_rng(3)
    x = rng.standard_normal((500, 3))
    x[:, 2] = x[:, 1] + 1e-4 * rng.standard_normal(500)  # Coulomb and offset, one way only
    covariance = np.linalg.inv(x.T @ x)
    pairs = correlated_pairs(covariance, ["m1", "coulomb", "offset"])
    assert [(a, b) for a, b, _ in pairs] == [("coulomb", "offset")]
    assert pairs[0][2] < -0.99


@needs_shared_data
def test_the_emps_logs_are_flagged_and_their_spread_is_believable(tmp_path):
    from cmmsd.sessions import SessionSettings, ingest, open_session, write_parameters

    session = open_session(tmp_path / "s", SessionSettings())
    ingest(session, data_file("emps", "DATA_EMPS.mat"))
    ingest(session, data_file("emps", "DATA_EMPS_PULSES.mat"))
    first, second = session.history
    assert "mismatch" not in first and "disagrees" in second["mismatch"]
    spread = abs(first["parameters"]["m1"] - second["parameters"]["m1"])  # 1.45 kg
    parameters = json.loads(write_parameters(session).read_text())
    std = parameters["std"]["m1"]
    model_std = parameters["uncertainty"]["model_std"]["m1"]
    assert spread / model_std > 40  # what was reported before: 0.03 kg
    assert spread / std < 3  # now: 0.71 kg, the standard error of two logs 1.45 kg apart
    assert parameters["uncertainty"]["mismatches"] == ["DATA_EMPS_PULSES.mat"]
