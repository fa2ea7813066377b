"""The known input of Klipper's resonance test, divided out of the spectrum
(cmmsd.analysis.excitation): its PSD against a time-domain simulation of the swept square
wave, and the modes of simulated sweeps (20-150 Hz, damping 0.02-0.15) read within 1 %
and 2 standard deviations once the input is divided out, where read as white they are
not."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.signal

from cmmsd.analysis.excitation import SweepInput
from cmmsd.analysis.modes import ResonanceError, estimate_spectrum
from cmmsd.analysis.resonance import identify_records
from cmmsd.cli import main

RATE = 1600.0  # [Hz] the accelerometer's rate (Klipper's ADXL345 runs at 3200)


def swept_square_wave(sweep: SweepInput, rate: float = RATE) -> tuple[np.ndarray, np.ndarray]:
    """The commanded acceleration of the test, written here from its description alone
    (accel_per_hz * f, its sign alternating every half period of the swept frequency)."""
    t = np.arange(int(sweep.duration * rate)) / rate
    frequency = sweep.min_freq + sweep.hz_per_sec * t
    phase = 2 * np.pi * (sweep.min_freq * t + 0.5 * sweep.hz_per_sec * t * t)
    return t, sweep.accel_per_hz * frequency * np.sign(np.sin(phase))


def toolhead_acceleration(modes, sweep: SweepInput, noise: float = 0.02, seed: int = 0,
                          rate: float = RATE) -> np.ndarray:
    """The measured acceleration: the commanded one through each mode's transmissibility
    (scipy.signal.lsim), weighted, plus sensor noise [m/s^2]."""
    t, command = swept_square_wave(sweep, rate)
    response = np.zeros_like(t)
    for frequency, damping, weight in modes:
        w = 2 * np.pi * frequency
        plant = scipy.signal.lti([2 * damping * w, w * w], [1, 2 * damping * w, w * w])
        response += weight * scipy.signal.lsim(plant, command, t)[1]
    return response + noise * np.random.default_rng(seed).standard_normal(t.size)


def test_the_input_psd_is_the_simulated_sweeps_welch_estimate():
    sweep = SweepInput(min_freq=20.0, max_freq=120.0)
    _, command = swept_square_wave(sweep)
    measured = estimate_spectrum(command, 1 / RATE, segment_length=4096)
    inside = (measured.frequencies > 25.0) & (measured.frequencies < 115.0)
    predicted = sweep.input_power(measured.frequencies[inside], measured.record_duration)
    ratio = measured.power[inside] / predicted
    # the band's mean within 3 %, and over every 5 Hz (the bins ripple by up to 40 %: the
    # square wave's edges fall on the sample grid) within 10 %: the f^2 shape, not only
    # its level
    assert abs(np.mean(ratio) - 1.0) < 0.03
    per_5_hz = int(round(5.0 / measured.bin_width))
    smoothed = np.convolve(ratio, np.ones(per_5_hz) / per_5_hz, mode="valid")
    assert np.all(np.abs(smoothed - 1.0) < 0.10), smoothed
    # outside the band the input is not known: zero there, and the division cuts it off
    assert np.all(sweep.input_power(np.array([10.0, 130.0])) == 0.0)
    divided = sweep.divide(measured)
    assert divided.frequencies[0] >= 20.0 and divided.frequencies[-1] <= 120.0


# seeded draws: one or two modes in 20-150 Hz, damping 0.02-0.15 (the printer band)
CASES = [((87.0, 0.057), (125.0, 0.027)), ((69.8, 0.026), (97.8, 0.026)), ((104.8, 0.05),),
         ((76.5, 0.137), (146.6, 0.13)), ((84.1, 0.108),), ((27.9, 0.092),),
         ((42.0, 0.05), (87.0, 0.08)), ((21.0, 0.02),), ((150.0, 0.15),)]


@pytest.mark.parametrize("modes", CASES, ids=lambda m: "+".join(f"{f:g}Hz" for f, _ in m))
def test_modes_of_a_simulated_sweep_are_read_within_one_percent_and_two_std(modes):
    sweep = SweepInput(min_freq=10.0, max_freq=170.0)
    signal = toolhead_acceleration([(f, z, 1.0 / len(modes)) for f, z in modes], sweep,
                                   seed=len(modes))
    fit, _ = identify_records([signal], 1 / RATE, kind="transmissibility", sweep=sweep)
    assert len(fit.modes) == len(modes)
    for (frequency, damping), mode in zip(modes, fit.modes):
        assert abs(mode.frequency - frequency) <= 0.01 * frequency
        assert abs(mode.frequency - frequency) <= 2 * mode.frequency_std + 0.002 * frequency
        if mode.resolved:  # a resolved damping within 3 std of the truth
            assert abs(mode.damping - damping) <= 3 * mode.damping_std + 0.02 * damping
        else:  # an unresolved one has a bound that bounds
            assert mode.damping_bound >= damping


def test_read_as_white_the_sweep_biases_the_mode():
    """Why the division is needed: without it, the f^2 tilt moves the 42 and 87 Hz modes
    by more than their own stated uncertainty. (The broad rise it adds above them, fitted
    as very damped "modes" the fit cannot place within 10 %, is dropped as the
    spectrum's shape, not reported.)"""
    sweep = SweepInput(min_freq=20.0, max_freq=120.0)
    signal = toolhead_acceleration([(42.0, 0.05, 0.6), (87.0, 0.08, 0.4)], sweep)
    white, _ = identify_records([signal], 1 / RATE, kind="transmissibility")
    divided, _ = identify_records([signal], 1 / RATE, kind="transmissibility", sweep=sweep)
    for true in (42.0, 87.0):
        nearest = min(white.modes, key=lambda m: abs(m.frequency - true))
        assert abs(nearest.frequency - true) > 2 * nearest.frequency_std
    # the broad rise (before the placement rule: 238 +- 32 Hz and 190 +- 15,000 Hz) is
    # not reported as modes
    assert all(m.frequency_std <= 0.1 * m.frequency for m in white.modes)
    assert len(divided.modes) == 2
    assert all(abs(m.frequency - true) <= 2 * m.frequency_std + 0.002 * true
               for m, true in zip(divided.modes, (42.0, 87.0)))


def test_no_mode_is_read_from_a_sweep_of_a_rigid_axis():
    sweep = SweepInput(min_freq=20.0, max_freq=150.0)
    for seed in range(3):
        signal = toolhead_acceleration([(2000.0, 0.5, 1.0)], sweep, seed=seed)
        with pytest.raises(ResonanceError, match="no peak above the noise"):
            identify_records([signal], 1 / RATE, kind="transmissibility", sweep=sweep)


@pytest.mark.parametrize("field,value", [("accel_per_hz", 0.0), ("hz_per_sec", float("nan")),
                                         ("min_freq", -1.0), ("max_freq", True)])
def test_a_sweep_refuses_what_is_not_a_sweep(field, value):
    with pytest.raises(ResonanceError, match=field):
        SweepInput(**{field: value})
    with pytest.raises(ResonanceError, match="min_freq"):
        SweepInput(min_freq=100.0, max_freq=50.0)


def test_an_frf_has_no_sweep_to_divide():
    sweep = SweepInput(min_freq=20.0, max_freq=120.0)
    _, command = swept_square_wave(sweep)
    frf = estimate_spectrum(command, 1 / RATE, excitation=command, segment_length=2048)
    with pytest.raises(ResonanceError, match="FRF"):
        sweep.divide(frf)


@pytest.mark.parametrize("choice", [("--sweep-input", "klipper"), ()],
                         ids=["asked", "by-default"])
def test_cmmsd_resonance_divides_klippers_sweep_out_of_a_raw_file(tmp_path, capsys, choice):
    sweep = SweepInput(min_freq=30.0, max_freq=80.0)
    t, _ = swept_square_wave(sweep)
    signal = toolhead_acceleration([(52.0, 0.06, 1.0)], sweep)
    path = tmp_path / "raw_data_x_test.csv"
    table = np.column_stack([t, signal * 1e3, 0 * t, 9810 + 0 * t])  # Klipper's mm/s^2
    np.savetxt(path, table, delimiter=",", header="time,accel_x,accel_y,accel_z",
               fmt="%.6f")
    code = main(["resonance", str(path), *choice, "--sweep-band", "30",
                 "80", "--out", str(tmp_path / "out"), "--json"])
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    assert any("sweep's input divided out" in note for note in result["notes"])
    modes = result["modes"]
    assert len(modes) == 1 and abs(modes[0]["frequency_hz"] - 52.0) < 0.52
    assert result["band_hz"][0] >= 30.0 and result["band_hz"][1] <= 80.0


def test_a_damping_the_sweep_crossed_too_fast_is_a_bound_not_a_value():
    """A 21 Hz mode at damping 0.02 swept at 1 Hz/s: 2.2 time constants across its
    half-power band; its peak broadens and the fit reads 0.025 +- 0.001. It is reported
    unresolved with a bound above the truth; swept at 0.2 Hz/s (11 time constants) the
    fit reads it within 5 % and the sweep check lets it be (the record is then too short
    for the +-7 % a resolved damping needs)."""
    modes = [(21.0, 0.02, 1.0)]
    fast = SweepInput(min_freq=10.0, max_freq=170.0)
    fit, _ = identify_records([toolhead_acceleration(modes, fast)], 1 / RATE,
                              kind="transmissibility", sweep=fast)
    mode, = fit.modes
    assert not mode.resolved and "time constants" in mode.damping_reason
    assert mode.damping_bound >= 0.02
    slow = SweepInput(min_freq=15.0, max_freq=27.0, hz_per_sec=0.2)
    fit, _ = identify_records([toolhead_acceleration(modes, slow)], 1 / RATE,
                              kind="transmissibility", sweep=slow)
    mode, = fit.modes
    assert slow.time_constants_across(21.0, 0.02) >= 10
    assert abs(mode.fitted_damping - 0.02) <= 0.05 * 0.02
    assert mode.damping_reason is None or "time constants" not in mode.damping_reason
