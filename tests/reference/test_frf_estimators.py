"""H1 and H2 (issue 23, item 5): with noise on the measured force, H1 = S_uy / S_uu reads
every |H| low by S_uu / (S_uu + S_nn), and H2 = S_yy / S_yu does not; with noise on the
acceleration, the other way round (Bendat and Piersol, ch. 9). Checked against the
exact FRF of a simulated mode, and the choice stated in the command's notes."""

import json

import numpy as np
import pytest

from cmmsd.analysis.modes import estimate_spectrum
from cmmsd.cli import main

from .test_mode_identification import modal_record

PERIOD = 1e-3
INPUT_NOISE = 0.3  # the force sensor's noise std over the force's std


def exact_power(f, frequency=40.0, damping=0.03):
    d = frequency ** 2 - f ** 2 + 2j * damping * frequency * f
    return np.abs(-f * f / d) ** 2


@pytest.fixture(scope="module")
def noisy_input():
    y, u = modal_record([40.0], [0.03], [1.0], PERIOD, 200_000, seed=5, noise=0.0)
    measured = u + INPUT_NOISE * np.random.default_rng(6).normal(size=u.size)
    return y, measured


def test_h2_is_unbiased_by_noise_on_the_input_and_h1_is_not(noisy_input):
    y, u = noisy_input
    h1 = estimate_spectrum(y, PERIOD, u, 2048, estimator="h1")
    h2 = estimate_spectrum(y, PERIOD, u, 2048, estimator="h2")
    f = h1.frequencies
    band = (f > 20) & (f < 80)
    ratio1 = np.median(h1.power[band] / exact_power(f[band]))
    ratio2 = np.median(h2.power[band] / exact_power(f[band]))
    expected = (1.0 / (1.0 + INPUT_NOISE ** 2)) ** 2  # |H1|^2 low by the square
    assert abs(ratio1 / expected - 1) < 0.03
    assert abs(ratio2 - 1) < 0.03


def test_an_unknown_estimator_is_refused():
    y, u = modal_record([40.0], [0.03], [1.0], PERIOD, 4096, seed=1)
    with pytest.raises(ValueError, match="estimator"):
        estimate_spectrum(y, PERIOD, u, 1024, estimator="h3")


def test_the_command_states_the_estimator(tmp_path, capsys, noisy_input):
    y, u = noisy_input
    path = tmp_path / "log.csv"
    n = 60_000
    np.savetxt(path, np.column_stack([np.arange(n) * PERIOD, 0 * y[:n], u[:n], 0 * y[:n],
                                      y[:n]]), delimiter=",", comments="",
               header="t,encoder,force,reference,accelerometer_2", fmt="%.9g")
    for estimator, text in (("h1", "H1 = S_uy / S_uu"), ("h2", "H2 = S_yy / S_yu")):
        assert main(["resonance", str(path), "--frf-estimator", estimator, "--json",
                     "--out", str(tmp_path / estimator)]) == 0
        result = json.loads(capsys.readouterr().out)
        assert any(text in note for note in result["notes"])
        assert [round(m["frequency_hz"]) for m in result["modes"]] == [40]
