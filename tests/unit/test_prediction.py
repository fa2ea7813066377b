"""The per-log prediction check of a session (issue 26, item 5: MATLAB's ``compare`` fit
percentage and ``resid``'s autocorrelation test), against its definitions computed here
independently, on residuals whose whiteness is known."""

import numpy as np
import scipy.signal

from cmmsd.learning.uncertainty import prediction


def regression(residual, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(residual.size, 2))
    theta = np.array([200.0, 40.0])
    return x, x @ theta + residual, theta


def test_the_fit_percentage_is_matlabs_compare():
    residual = np.random.default_rng(1).normal(size=4000)
    x, y, theta = regression(residual)
    guess = theta * 1.1
    check = prediction(x, y, guess)
    expected = 100 * (1 - np.linalg.norm(y - x @ guess) / np.linalg.norm(y - y.mean()))
    assert abs(check.fit_percent - expected) < 1e-9
    assert check.own_fit_percent > check.fit_percent
    assert abs(check.residual_rms - np.sqrt(np.mean((y - x @ guess) ** 2))) < 1e-9


def test_a_white_residual_stays_inside_the_band_and_a_coloured_one_does_not():
    white = np.random.default_rng(2).normal(size=4000)
    coloured = scipy.signal.lfilter([1.0], [1.0, -0.9], white)  # AR(1), rho_k = 0.9^k
    assert prediction(*regression(white)[:2], np.zeros(2)).lags_outside <= 2  # of 20, 99 %
    check = prediction(*regression(coloured)[:2], np.zeros(2))
    assert check.lags == 20 and check.lags_outside == 20
