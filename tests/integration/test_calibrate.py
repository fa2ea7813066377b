"""``cmmsd calibrate`` end to end: the measured DaISy arm, a printer-like axis recorded
as Klipper records it (the test writes the files), the recommendation checked by an
independent simulation of the shaped move, and the errors of bad input."""

import json
import math

import numpy as np
import pytest
import scipy.signal

from cmmsd.analysis.excitation import SweepInput

from ..reference.test_mode_identification import modal_record
from ..reference.test_sweep_input import toolhead_acceleration
from ..shared_data import data_file, needs_shared_data
from ..unit.test_vibration_reader import write_klipper_psd, write_klipper_raw
from .test_user_experience import cmmsd

DAISY = data_file("daisy-robot-arm", "robot_arm.dat")
PRINTER = dict(frequencies=[43.0, 64.0], dampings=[0.06, 0.09], residues=[0.6, 0.4])
RATE = 3200.0


# the printer's test: Klipper's TEST_RESONANCES swept faster and narrower than its defaults
# (so that a record is 25 s), stated to cmmsd as a user would (SWEPT)
SWEEP = SweepInput(min_freq=20.0, max_freq=120.0, hz_per_sec=4.0)
SWEPT = ("--hz-per-sec", "4", "--sweep-band", "20", "120")


def printer_sweep(seed: int) -> np.ndarray:
    """The toolhead's acceleration [m/s^2] of a printer-like axis (two modes, 43 and 64 Hz,
    damping 0.06 and 0.09, motion-driven) under SWEEP, with sensor noise."""
    return toolhead_acceleration(list(zip(PRINTER["frequencies"], PRINTER["dampings"],
                                          PRINTER["residues"])), SWEEP, noise=0.05,
                                 seed=seed, rate=RATE)


@pytest.fixture(scope="module")
def printer_files(tmp_path_factory):
    """Three Klipper raw records of the printer's sweep, in mm/s^2 as Klipper writes
    them, with jittered timestamps and a noisy y."""
    folder = tmp_path_factory.mktemp("printer")
    paths = []
    for seed in range(3):
        x = printer_sweep(seed)
        t = np.arange(x.size) / RATE
        rng = np.random.default_rng(seed)
        paths.append(write_klipper_raw(folder / f"raw_data_x_{seed}.csv", t, x * 1e3,
                                       y=rng.normal(size=x.size) * 50.0, jitter=0.05,
                                       seed=seed))
    return paths


def _shaped_bang_bang(times, amplitudes, t, distance=0.05, acceleration=5.0):
    """The bang-bang reference move's acceleration convolved with impulses."""
    half = math.sqrt(distance / acceleration)
    a = np.zeros_like(t)
    for ti, ai in zip(times, amplitudes):
        a += ai * acceleration * (((t >= ti) & (t < ti + half)).astype(float)
                                  - ((t >= ti + half) & (t < ti + 2 * half)))
    return a


def simulated_remaining_vibration(candidate: dict) -> float:
    """The independent check: the printer's two modes as continuous transfer functions
    (scipy.signal.lsim), driven by the shaped reference move's commanded acceleration;
    the RMS ringing of the load's acceleration in the 0.4 s after the move, as a fraction
    of the unshaped move's."""
    dt = 4e-5  # 25 steps per period of the higher mode
    t = np.arange(0, 0.8, dt)

    def ringing(command, end):
        load = np.zeros_like(t)
        for f, z, r in zip(PRINTER["frequencies"], PRINTER["dampings"], PRINTER["residues"]):
            w = 2 * math.pi * f
            system = scipy.signal.lti([r * 2 * z * w, r * w * w], [1, 2 * z * w, w * w])
            load += scipy.signal.lsim(system, command, t)[1]
        after = (t >= end) & (t < end + 0.4)
        return float(np.sqrt(np.mean(load[after] ** 2)))

    unshaped = ringing(_shaped_bang_bang([0.0], [1.0], t), 0.2)
    if candidate["name"] == "jerk":
        ramp = candidate["duration_s"]
        steps = max(2, int(round(ramp / dt)))
        times, amplitudes = np.arange(steps) * dt, np.full(steps, 1.0 / steps)
        end = 0.2 + ramp
    else:
        times, amplitudes = candidate["times_s"], candidate["amplitudes"]
        end = 0.2 + candidate["duration_s"]
    return ringing(_shaped_bang_bang(times, amplitudes, t), end) / unshaped


KLIPPER_FAMILIES = ("zv", "mzv", "zvd", "ei", "2hump_ei", "3hump_ei")


def _machine_rule(candidates, tolerance):
    """The machine objective re-stated from the JSON alone: on the Pareto front of
    (cmmsd's vibration, smoothing), within the tolerance, the shortest move."""
    front = [c for c in candidates if not any(
        o is not c and o["remaining_vibration"] <= c["remaining_vibration"]
        and o["smoothing_m"] <= c["smoothing_m"]
        and (o["remaining_vibration"] < c["remaining_vibration"]
             or o["smoothing_m"] < c["smoothing_m"]) for o in candidates)]
    feasible = [c for c in front if c["remaining_vibration"] <= tolerance]
    return min(feasible, key=lambda c: (c["reference_move_time_s"], c["smoothing_m"]))


@pytest.mark.slow  # 14 s: an independent time-domain simulation of the printer
def test_a_printer_like_axis_gets_a_shaper_that_an_independent_simulation_confirms(
        printer_files, tmp_path):
    out = tmp_path / "cal"
    result = cmmsd("calibrate", *printer_files, "--out", out, "--json", *SWEPT,
                   "--objective", "machine", "--measure", "cmmsd")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["schema"] == "cmmsd-calibration/2"
    assert summary["spectrum"]["model"] == "transmissibility"  # Klipper files: motion-driven
    assert any("mm/s^2" in note for note in summary["notes"])
    assert any("3 files averaged" in note for note in summary["notes"])
    assert any(note.startswith("profile printer (Klipper's files); objective machine")
               for note in summary["notes"])
    found = sorted(m["frequency_hz"] for m in summary["modes"])
    np.testing.assert_allclose(found, PRINTER["frequencies"], rtol=0.02)
    assert summary["objective"]["name"] == "machine"
    tolerance = summary["settings"]["vibration_tolerance"]
    rec = summary["recommended"]
    # the choice is the stated rule's, re-derived from the JSON
    assert rec["label"] == _machine_rule(summary["candidates"], tolerance)["label"]
    assert rec["label"] in summary["pareto_front"]
    # and the independent simulation of the true plant confirms its promise
    simulated = {c["label"]: simulated_remaining_vibration(c) for c in summary["candidates"]}
    assert simulated[rec["label"]] <= tolerance, (rec["label"], simulated)
    assert summary["runner_up"] is not None and summary["runner_up_reason"]
    assert summary["runner_up"]["label"] in summary["reason"]
    # the trade-off table and the files
    report = (out / "report.md").read_text()
    assert "| candidate | frequency [Hz] | remaining vibration [%]" in report
    assert "Klipper's vibration [%]" in report and "## Objective" in report
    assert "**recommended**" in report and "physical limit" in report
    for name in ("calibration.json", "calibration.png", "robustness.png", "pareto.png",
                 "klipper.cfg", "shaper.toml"):
        assert (out / name).stat().st_size > 0
    klipper = (out / "klipper.cfg").read_text()
    assert "[input_shaper]" in klipper and "shaper_freq_x:" in klipper
    # the Klipper snippet: the recommendation, or the same objective among the candidates
    # Klipper can express (issue 23, item 3), said so with both costs; max_accel advice
    expressible = [c for c in summary["candidates"] if c["name"] in KLIPPER_FAMILIES]
    expected = rec if rec["name"] in KLIPPER_FAMILIES else _machine_rule(expressible,
                                                                         tolerance)
    assert f"shaper_type_x: {expected['name']}" in klipper
    assert summary["klipper"]["shaper_type"] == expected["name"]
    assert summary["klipper"]["is_the_recommendation"] == (expected["label"] == rec["label"])
    if expected["label"] != rec["label"]:
        assert "NOT the recommendation" in klipper and "#   written:" in klipper
    accel = expected["klipper_max_accel_m_s2"]
    assert f"at most {1e3 * accel:.0f} mm/s^2" in klipper
    assert summary["klipper"]["max_accel_mm_s2"] == pytest.approx(1e3 * accel, rel=1e-12)
    assert f'kind = "{rec["name"]}"' in (out / "shaper.toml").read_text()
    # every candidate's cost is stated against the physical limit, in both measures
    for c in summary["candidates"]:
        assert c["reference_move_time_s"] == pytest.approx(
            summary["physical_limit_s"] + c["time_lost_s"], rel=1e-12)
        assert 0 <= c["klipper_remaining_vibration"] <= 1 and c["klipper_smoothing_m"] > 0
    # the printer profile's own default: Klipper's selection, the cfg its choice
    result = cmmsd("calibrate", *printer_files, "--out", tmp_path / "k", "--json", *SWEPT)
    own = json.loads(result.stdout)
    assert own["objective"]["name"] == "klipper"
    assert own["recommended"]["tuned_by"] == "klipper"
    assert own["recommended"]["label"] == own["klipper_own_choice"]["label"]
    assert own["klipper"]["is_the_recommendation"] is True
    config = (tmp_path / "k" / "klipper.cfg").read_text()
    assert f"shaper_type_x: {own['recommended']['name']}" in config
    assert f"shaper_freq_x: {own['recommended']['frequency_hz']:.1f}" in config
    assert "damping_ratio_x: 0.100" in config


def test_klipper_psd_tables_are_averaged_and_calibrated(tmp_path):
    paths = []
    for seed in range(2):
        f, p = scipy.signal.welch(printer_sweep(10 + seed) * 1e3, fs=RATE, nperseg=2048)
        paths.append(write_klipper_psd(tmp_path / f"calibration_data_x_{seed}.csv", f, p))
    result = cmmsd("calibrate", *paths, "--out", tmp_path / "out", "--json", *SWEPT,
                   "--ei-definition", "klipper")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    found = sorted(m["frequency_hz"] for m in summary["modes"])
    np.testing.assert_allclose(found, PRINTER["frequencies"], rtol=0.03)
    assert summary["settings"]["ei_definition"] == "klipper"
    assert summary["klipper"]["shaper_type"] in ("zv", "mzv", "zvd", "ei", "2hump_ei",
                                                 "3hump_ei")
    config = (tmp_path / "out" / "klipper.cfg").read_text()
    assert f"shaper_type_x: {summary['klipper']['shaper_type']}" in config
    # the same tables measured on z (Klipper's name; a user's "_Y_" before it does not
    # decide): no key written for an axis Klipper cannot shape
    z_paths = []
    for i, path in enumerate(paths):
        table = np.loadtxt(path, delimiter=",", skiprows=1)[:, :5]
        table[:, 3], table[:, 1] = table[:, 1], 0.0  # the power on z, none on x
        z_paths.append(tmp_path / f"belts_Y_calibration_data_z_{i}.csv")
        np.savetxt(z_paths[-1], table, delimiter=",", header="freq,psd_x,psd_y,psd_z,psd_xyz",
                   comments="")
    result = cmmsd("calibrate", *z_paths, "--out", tmp_path / "z", "--ei-definition",
                   "klipper", "--json", *SWEPT)
    assert result.returncode == 0, result.stderr
    # the table's zero bins below Klipper's band hold no data: before they were fitted,
    # the z modes came out at 13.8, 28.1 and 77.9 Hz (+- 240-1,200 Hz)
    found = sorted(m["frequency_hz"] for m in json.loads(result.stdout)["modes"])
    np.testing.assert_allclose(found, PRINTER["frequencies"], rtol=0.03)
    config = (tmp_path / "z" / "klipper.cfg").read_text()
    assert "z axis" in config and "shaper_type" not in config


def test_x_and_y_of_one_printer_go_into_one_config_under_their_own_keys(tmp_path):
    """Issue 23, items 4 and 8: never an average of two axes; each axis calibrated as
    alone, its files suffixed, one klipper.cfg with both axes' keys and the printer's
    max_accel the smaller of theirs."""
    modes = {"x": ([43.0, 64.0], [0.06, 0.09]), "y": ([37.0], [0.05])}
    paths = {}
    for axis, (frequencies, dampings) in modes.items():
        n = int(20 * RATE)
        y, _ = modal_record(frequencies, dampings, [0.6, 0.4][:len(frequencies)], 1 / RATE,
                            n, 20, noise=0.05, kind="transmissibility")
        f, p = scipy.signal.welch(y * 1e3, fs=RATE, nperseg=2048)
        # a user's "_Z_" earlier in the name does not decide: Klipper's token does
        path = tmp_path / f"Tighter_Z_Belts_resonances_{axis}_1.csv"
        psd_x, psd_y = (p, 1e-3 * np.ones_like(p)) if axis == "x" else (1e-3 * np.ones_like(p), p)
        paths[axis] = write_klipper_psd(path, f, psd_x, psd_y, extra_columns=False)
    # white-driven tables, not sweeps (so read as white); Klipper's band: above it this
    # record's noise fits a mode
    band = ("--fmax", "200", "--sweep-input", "none")
    both = cmmsd("calibrate", paths["x"], paths["y"], "--out", tmp_path / "xy", "--json", *band)
    assert both.returncode == 0, both.stderr
    summaries = json.loads(both.stdout)["axes"]
    assert sorted(summaries) == ["x", "y"]
    config = (tmp_path / "xy" / "klipper.cfg").read_text()
    advice = []
    for axis, (frequencies, _) in modes.items():
        alone = cmmsd("calibrate", paths[axis], "--out", tmp_path / axis, "--json", *band)
        assert alone.returncode == 0, alone.stderr
        single = json.loads(alone.stdout)
        together = summaries[axis]
        np.testing.assert_allclose(sorted(m["frequency_hz"] for m in together["modes"]),
                                   frequencies, rtol=0.03)
        assert together["recommended"] == single["recommended"]
        klipper = together["klipper"]
        assert f"shaper_type_{axis}: {klipper['shaper_type']}\n" in config
        assert f"shaper_freq_{axis}: {klipper['shaper_freq']:.1f}\n" in config
        assert f"shaper_type_{axis}" in (tmp_path / axis / "klipper.cfg").read_text()
        assert (tmp_path / "xy" / f"calibration_{axis}.json").is_file()
        assert (tmp_path / "xy" / f"report_{axis}.md").is_file()
        advice.append(klipper["max_accel_mm_s2"])
    assert f"printer: at most {min(advice):.0f} mm/s^2" in config
    # a file that does not name its axis cannot be put with those that do
    unnamed = tmp_path / "psd_unnamed.csv"
    unnamed.write_text(paths["x"].read_text())
    mixed = cmmsd("calibrate", paths["x"], paths["y"], unnamed, "--out", tmp_path / "mixed",
                  *band)
    assert mixed.returncode != 0 and "--axis" in mixed.stderr


def test_verify_checks_the_recommended_shaper_against_tests_with_it_on_and_off(tmp_path):
    """Issue 23, item 6, end to end: calibrate a before-test, apply the shaper.toml it
    wrote to the after-test's command (a time-domain simulation,
    tests/reference/test_shaper_verification.py), and check it; an after-test that was
    not shaped reads as not held."""
    from cmmsd.io.export_files import read_shaping

    from ..reference import test_shaper_verification as oracle

    command = np.random.default_rng(3).normal(size=int(60 * oracle.RATE))

    def table(name, signal):
        f, p = scipy.signal.welch(oracle._response(signal) * 1e3, fs=oracle.RATE,
                                  nperseg=4096)
        keep = f <= 400.0
        return write_klipper_psd(tmp_path / name, f[keep], p[keep], extra_columns=False)

    before = table("resonances_x_before.csv", command)
    white = ("--sweep-input", "none")  # the tests are white-driven, not sweeps
    result = cmmsd("calibrate", before, "--out", tmp_path / "cal", "--json", *white)
    assert result.returncode == 0, result.stderr
    shaper = read_shaping(tmp_path / "cal" / "shaper.toml").shaper
    after = table("resonances_x_after.csv", oracle._shaped(command, oracle._on_samples(shaper)))
    unshaped = table("resonances_x_again.csv", command + 0.0)
    check = cmmsd("calibrate", "--verify", before, after, "--shaper",
                  tmp_path / "cal" / "shaper.toml", "--out", tmp_path / "check", "--json",
                  *white)
    assert check.returncode == 0, check.stderr
    summary = json.loads(check.stdout)
    assert summary["prediction_held"], summary["modes"]
    assert min(m["measured_reduction_db"] for m in summary["modes"]) < -6.0
    for name in ("verification.json", "report.md", "verification.png"):
        assert (tmp_path / "check" / name).is_file()
    again = cmmsd("calibrate", "--verify", before, unshaped, "--shaper",
                  tmp_path / "cal" / "shaper.toml", "--out", tmp_path / "again", "--json",
                  *white)
    assert again.returncode == 0, again.stderr
    assert not json.loads(again.stdout)["prediction_held"]
    missing = cmmsd("calibrate", "--verify", before, after, "--out", tmp_path / "none")
    assert missing.returncode != 0 and "--shaper" in missing.stderr


@needs_shared_data
def test_the_daisy_arm_gives_its_two_modes_with_default_options(tmp_path):
    # the file holds no time: the period is the one fact it lacks (0.01 s, the README's)
    result = cmmsd("calibrate", DAISY, "--period", "0.01", "--out", tmp_path / "arm",
                   "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    found = sorted(m["frequency_hz"] for m in summary["modes"])
    assert len(found) == 2
    assert found[0] == pytest.approx(5.9, abs=0.6)   # the README's survey: 0.059 and
    assert found[1] == pytest.approx(12.7, abs=0.4)  # 0.127 cycles/sample
    assert summary["spectrum"]["kind"] == "frf"
    # 1024 samples cannot resolve these dampings: said, not guessed
    for mode in summary["modes"]:
        assert mode["damping"] is None and mode["damping_reason"]
    # unresolved dampings design over the stated default range, not 0 to their bounds
    assert summary["damping_range_source"].startswith("default 0.075-0.15")
    assert summary["damping_range"] == [0.075, 0.15]


@needs_shared_data
def test_resonance_reads_the_daisy_arm_like_calibrate(tmp_path):
    result = cmmsd("resonance", DAISY, "--period", "0.01", "--out", tmp_path / "r", "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert sorted(round(m["frequency_hz"]) for m in summary["modes"]) == [6, 13]


def test_bad_input_names_the_file_and_what_to_change(tmp_path, printer_files):
    short = tmp_path / "short.csv"
    t = np.arange(300) / RATE
    write_klipper_raw(short, t, np.sin(2 * np.pi * 50 * t) * 1e3)
    result = cmmsd("calibrate", short, "--axis", "x", "--fmin", "1", "--out", tmp_path / "a")
    assert result.returncode == 2
    assert "short.csv" in result.stderr and "raise --fmin" in result.stderr
    result = cmmsd("calibrate", printer_files[0], "--fmax", "2000", "--out", tmp_path / "b")
    assert result.returncode == 2 and "--fmax" in result.stderr and "Nyquist" in result.stderr
    noise = tmp_path / "raw_data_x_noise.csv"
    n = int(10 * RATE)
    write_klipper_raw(noise, np.arange(n) / RATE,
                      np.random.default_rng(0).normal(size=n) * 100)
    result = cmmsd("calibrate", noise, "--out", tmp_path / "c")
    assert result.returncode == 2 and "no peak above the noise" in result.stderr
    slow = tmp_path / "raw_data_x_slow.csv"
    write_klipper_raw(slow, np.arange(n) / 1600.0, np.zeros(n))
    # a file at another rate is resampled onto the lowest (and said so), not refused
    result = cmmsd("calibrate", printer_files[0], slow, "--out", tmp_path / "d")
    assert result.returncode == 0, result.stderr
    assert "raw_data_x_0.csv: resampled from 3200 Hz onto 1600 Hz" in result.stdout
    odd = tmp_path / "odd.csv"
    odd.write_text("alpha,beta\n1,2\n3,4\n")
    result = cmmsd("calibrate", odd, "--out", tmp_path / "e")
    assert result.returncode == 2 and "odd.csv" in result.stderr
    assert "is not a layout cmmsd reads" in result.stderr
    assert not (tmp_path / "e").exists()  # nothing written on a refused input
