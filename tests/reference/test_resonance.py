"""Resonance identification on simulated signals with known modes, and on the measured
DaISy flexible-arm data in ../shared/data."""

import numpy as np
import pytest

from cmmsd import Chain, OpenLoopForce, simulate
from cmmsd.analysis import ResonanceError, identify_resonances

from ..shared_data import data_file, needs_shared_data

DAISY = data_file("daisy-robot-arm", "robot_arm.dat")


def excited(chain, n, seed):
    force = np.random.default_rng(seed).normal(size=n) * 50
    trial = simulate(chain, OpenLoopForce(force), None, n)
    return trial.accelerations[:, -1], force


CHAINS = [Chain((200.0, 40.0), (0.95e5,), (120.0,)),   # the Section V axis, 8.5 Hz, 3.4 %
          Chain((200.0, 40.0), (0.95e5,), (40.0,)),    # the same, 1.1 %
          Chain((5.0, 3.0), (400.0,), (2.0,))]         # 2.3 Hz, 3.7 %


@pytest.mark.parametrize("chain", CHAINS, ids=["8.5Hz-3%", "8.5Hz-1%", "2.3Hz-4%"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_frequency_response_identifies_the_mode(chain, seed):
    acceleration, force = excited(chain, 300_000, seed)
    (mode,), spec = identify_resonances(acceleration, 1e-3, force, f_min=1.0, f_max=100.0,
                                        n_modes=1)
    f_true = chain.natural_frequencies()[1] / (2 * np.pi)
    z_true = chain.damping_ratios()[0]
    assert spec.kind == "frf"
    assert mode.frequency == pytest.approx(f_true, rel=0.01)
    assert mode.damping == pytest.approx(z_true, rel=0.2)
    assert mode.half_power_damping == pytest.approx(z_true, rel=0.2)
    assert mode.resolved
    assert abs(mode.frequency - f_true) < 5 * mode.frequency_std + 1e-3 * f_true


@pytest.mark.parametrize("chain", CHAINS[:2], ids=["8.5Hz-3%", "8.5Hz-1%"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_output_only_spectrum_identifies_the_mode(chain, seed):
    # without the input, the Welch spectrum's scatter needs a longer record for damping
    acceleration, _ = excited(chain, 1_000_000, seed)
    (mode,), spec = identify_resonances(acceleration, 1e-3, f_min=1.0, f_max=100.0, n_modes=1)
    assert spec.kind == "psd"
    assert mode.frequency == pytest.approx(chain.natural_frequencies()[1] / (2 * np.pi), rel=0.01)
    assert mode.damping == pytest.approx(chain.damping_ratios()[0], rel=0.2)


def test_two_separated_modes_are_both_found():
    chain = Chain((50.0, 10.0, 1.0), (2e4, 3e4), (20.0, 3.0))  # 5.7 Hz and 30 Hz
    acceleration, force = excited(chain, 300_000, 4)
    modes, _ = identify_resonances(acceleration, 1e-3, force, f_min=1.0, f_max=100.0,
                                   n_modes=2)
    found = sorted(m.frequency for m in modes)
    np.testing.assert_allclose(found, chain.natural_frequencies()[1:] / (2 * np.pi), rtol=0.01)


@needs_shared_data
def test_measured_flexible_arm_resonances():
    # DaISy 96-009 publishes no values; the data README's survey found peaks of |Y/U| at
    # about 0.059 and 0.127 cycles/sample (DFT of the whole record, lightly smoothed)
    data = np.loadtxt(DAISY)
    modes, spec = identify_resonances(data[:, 1], 1.0, data[:, 0], f_min=0.02, f_max=0.3,
                                      n_modes=2)
    found = sorted(m.frequency for m in modes)
    assert found[0] == pytest.approx(0.059, abs=0.006)
    assert found[1] == pytest.approx(0.127, abs=0.004)
    # 1024 samples: the half-power bands span too few bins, and the tool says so
    assert all(m.damping is None and m.damping_reason for m in modes)
    assert all(0.0 < m.damping_bound < 0.5 for m in modes)


def test_bad_signals_are_refused():
    x = np.random.default_rng(0).normal(size=1000)
    # each message names the option to change
    with pytest.raises(ResonanceError,
                       match=r"signal=.*too short for modes down to 1 Hz.*raise --fmin"):
        identify_resonances(x, 1e-3, f_min=1.0)
    with pytest.raises(ResonanceError, match=r"f_max=600.0: must be below the Nyquist.*--fmax"):
        identify_resonances(np.zeros(100_000), 1e-3, f_max=600.0)
    with pytest.raises(ResonanceError, match=r"signal=.*must be finite"):
        identify_resonances(np.full(50_000, np.nan), 1e-3)
    with pytest.raises(ResonanceError, match=r"excitation=.*shape"):
        identify_resonances(np.zeros(50_000), 1e-3, excitation=np.zeros(10))
