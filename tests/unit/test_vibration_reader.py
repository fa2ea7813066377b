"""The one vibration reader: every layout it recognises, written here by the tests
themselves (Klipper's raw and PSD CSV included), and the errors of bad files."""

from pathlib import Path

import numpy as np
import pytest
import scipy.io
import scipy.signal

from cmmsd.io.logs import LogSchema, SignalSpec, write_log_csv
from cmmsd.io.vibration import (VibrationFormatError, period_from_time, read_vibration,
                                read_vibrations)
from cmmsd.sim import Trial

RATE = 3200.0  # an ADXL345 in Klipper


def ringing(n=6400, period=1 / RATE, f=55.0, seed=0):
    t = np.arange(n) * period
    rng = np.random.default_rng(seed)
    return t, np.sin(2 * np.pi * f * t) * 1000.0 + rng.normal(size=n)  # mm/s^2


def write_klipper_raw(path, t, x, y=None, z=None, jitter=0.0, seed=0):
    rng = np.random.default_rng(seed)
    y = np.zeros_like(x) if y is None else y
    z = np.full_like(x, 9810.0) if z is None else z
    t = t + jitter * (t[1] - t[0]) * rng.uniform(-1, 1, t.size)
    with open(path, "w") as handle:
        handle.write("#time,accel_x,accel_y,accel_z\n")
        for row in zip(t, x, y, z):
            handle.write("%.6f,%.3f,%.3f,%.3f\n" % row)
    return path


def write_klipper_psd(path, frequencies, psd_x, psd_y=None, extra_columns=True,
                      normalisation="older"):
    """A Klipper PSD table; with ``extra_columns`` SHAPER_CALIBRATE's, whose power Klipper
    normalises by the frequency (its older or its newer way) before writing it."""
    psd_y = np.zeros_like(psd_x) if psd_y is None else psd_y
    psd_z = np.zeros_like(psd_x)
    if extra_columns:
        f = np.asarray(frequencies, dtype=float)
        if normalisation == "older":
            gain = np.where(f < 5.0, 0.0, 1.0 / (f + 0.1))
        else:
            gain = np.tanh(0.1 * f) / (f + 0.1)
        psd_x, psd_y = psd_x * gain, psd_y * gain
    header = "freq,psd_x,psd_y,psd_z,psd_xyz" + (",mzv(53.8),ei(64.2)" if extra_columns else "")
    with open(path, "w") as handle:
        handle.write(header + "\n")
        for row in zip(frequencies, psd_x, psd_y, psd_z, psd_x + psd_y + psd_z):
            handle.write(",".join("%.6e" % v for v in row) + (",0.1,0.2" if extra_columns else "")
                         + "\n")
    return path


def test_klipper_raw_csv_is_read_in_m_s2_with_the_axis_from_its_name(tmp_path):
    t, x = ringing()
    path = write_klipper_raw(tmp_path / "raw_data_x_20261218_1200.csv", t, x, jitter=0.1)
    record = read_vibration(path)
    assert record.layout == "klipper-raw" and record.axis == "x" and record.motion_driven
    assert record.period == pytest.approx(1 / RATE, rel=1e-4)
    np.testing.assert_allclose(record.signal, x * 1e-3, atol=1e-6)  # mm/s^2 -> m/s^2
    assert any("mm/s^2" in note for note in record.notes)
    # the schema-like override of the unit: the file says g, say so
    scaled = read_vibration(path, scale=9.81)
    np.testing.assert_allclose(scaled.signal, x * 9.81, rtol=1e-6, atol=1e-2)
    assert any("--scale" in note for note in scaled.notes)
    other = read_vibration(path, axis="y")
    assert other.axis == "y" and np.allclose(other.signal, 0.0)
    # options that do not apply are refused, not ignored
    with pytest.raises(VibrationFormatError, match="do not apply to Klipper's files"):
        read_vibration(path, column=2)
    series = tmp_path / "series.csv"
    np.savetxt(series, np.column_stack((t, x)), delimiter=",", header="t,a", comments="")
    with pytest.raises(VibrationFormatError, match="applies to Klipper's files only"):
        read_vibration(series, axis="x")
    schema = LogSchema(signals={"encoder": SignalSpec("a"), "force": SignalSpec("a")},
                       period=1e-3)
    with pytest.raises(VibrationFormatError, match="applies to .mat/.h5 logs only"):
        read_vibration(series, schema=schema)


def test_klipper_raw_csv_without_an_axis_in_its_name_asks_for_one(tmp_path):
    t, x = ringing()
    path = write_klipper_raw(tmp_path / "accel.csv", t, x)
    with pytest.raises(VibrationFormatError, match="give --axis x, y or z"):
        read_vibration(path)
    with pytest.raises(VibrationFormatError, match="a raw record has x, y and z"):
        read_vibration(path, axis="xyz")


def test_klipper_psd_csv_is_read_as_a_spectrum(tmp_path):
    t, x = ringing()
    f, p = scipy.signal.welch(x, fs=RATE, nperseg=2048)
    path = write_klipper_psd(tmp_path / "resonances_x_20261218.csv", f, p,
                             extra_columns=False)
    record = read_vibration(path)
    assert record.layout == "klipper-psd" and record.signal is None
    spectrum = record.spectrum
    assert spectrum.kind == "psd" and spectrum.averages is None
    np.testing.assert_allclose(spectrum.frequencies, f[1:], rtol=1e-6)
    np.testing.assert_allclose(spectrum.power, p[1:] * 1e-6, rtol=1e-5)  # (mm/s^2)^2/Hz
    total = read_vibration(path, axis="xyz")
    np.testing.assert_allclose(total.spectrum.power, p[1:] * 1e-6, rtol=1e-5)


@pytest.mark.parametrize("normalisation", ["older", "newer"])
def test_shaper_calibrate_s_output_is_read_as_the_psd_it_normalised(tmp_path, normalisation):
    """calibration_data_*.csv (shaper columns after psd_xyz): Klipper divided its power by
    the frequency; read back as the PSD it came from, not as a PSD (issue 23, item 9)."""
    t, x = ringing()
    f, p = scipy.signal.welch(x, fs=RATE, nperseg=2048)
    path = write_klipper_psd(tmp_path / f"calibration_data_x_{normalisation}.csv", f, p,
                             normalisation=normalisation)
    record = read_vibration(path)
    kept = f >= 5.0 if normalisation == "older" else f > 0
    np.testing.assert_allclose(record.spectrum.frequencies, f[kept], rtol=1e-6)
    np.testing.assert_allclose(record.spectrum.power, p[kept] * 1e-6, rtol=1e-4)
    assert any("SHAPER_CALIBRATE" in note and normalisation in note for note in record.notes)


def test_a_cmmsd_csv_export_gives_the_accelerometer_over_the_force(tmp_path):
    n, period = 2000, 1e-3
    rng = np.random.default_rng(1)
    force, acc = rng.normal(size=n), rng.normal(size=(n, 2))
    trial = Trial(period=period, reference_position=np.zeros(n), reference_velocity=np.zeros(n),
                  reference_acceleration=np.zeros(n), encoder=np.zeros(n), accelerometers=acc,
                  force_measured=force)
    path = write_log_csv(tmp_path / "trial.csv", trial)
    record = read_vibration(path)
    assert record.layout == "cmmsd-log" and record.period == pytest.approx(period)
    np.testing.assert_allclose(record.signal, acc[:, 1])  # the last accelerometer (the tip)
    np.testing.assert_allclose(record.excitation, force)
    alone = read_vibration(path, use_input=False, column="accelerometer_2")
    assert alone.excitation is None
    np.testing.assert_allclose(alone.signal, acc[:, 0])


def test_a_time_series_csv_takes_its_period_from_the_time_column(tmp_path):
    t = np.arange(500) * 2e-3
    path = tmp_path / "series.csv"
    np.savetxt(path, np.column_stack((t, np.sin(t))), delimiter=",", header="time_s,acc",
               comments="")
    record = read_vibration(path)
    assert record.layout == "time-series" and record.period == pytest.approx(2e-3)
    with pytest.raises(VibrationFormatError, match="does not match --period"):
        read_vibration(path, period=1e-3)
    gap = t.copy()
    gap[300:] += 0.01  # five samples lost
    np.savetxt(path, np.column_stack((gap, np.sin(t))), delimiter=",", header="time_s,acc",
               comments="")
    split = read_vibration(path)  # five samples lost: two parts, analysed apart
    assert split.breaks == (300,) and any("split into 2 parts" in n for n in split.notes)
    jitter = t + np.where(np.arange(t.size) == 200, 0.6e-3, 0.0)  # off the grid, no gap
    np.savetxt(path, np.column_stack((jitter, np.sin(t))), delimiter=",",
               header="time_s,acc", comments="")
    with pytest.raises(VibrationFormatError, match=r"series.csv.*off the uniform grid"):
        read_vibration(path)


def test_a_headerless_two_column_table_is_input_then_output(tmp_path):
    data = np.random.default_rng(2).normal(size=(300, 2))
    path = tmp_path / "arm.dat"
    np.savetxt(path, data, delimiter="\t")
    with pytest.raises(VibrationFormatError, match=r"arm.dat.*give --period"):
        read_vibration(path)
    record = read_vibration(path, period=0.01)
    np.testing.assert_allclose(record.signal, data[:, 1], rtol=1e-12)
    np.testing.assert_allclose(record.excitation, data[:, 0], rtol=1e-12)
    assert any("(input, output)" in note for note in record.notes)
    swapped = read_vibration(path, period=0.01, column=0, input_column=1)
    np.testing.assert_allclose(swapped.signal, data[:, 0], rtol=1e-12)


def test_a_channel_of_a_multi_channel_matrix_is_read_by_its_index(tmp_path):
    """A structure's record of 30 accelerometers and 2 shakers as one 8523 x 30 matrix
    (and its transpose, as MATLAB users save it): --column data:INDEX picks a channel."""
    rng = np.random.default_rng(8)
    data = rng.normal(size=(8523, 30))
    forces = rng.normal(size=(8523, 2))
    mat = tmp_path / "structure.mat"
    scipy.io.savemat(mat, {"data": data, "forces": forces.T})
    record = read_vibration(mat, column="data:7", input_column="forces:1", period=1 / 1024)
    np.testing.assert_array_equal(record.signal, data[:, 7])
    np.testing.assert_array_equal(record.excitation, forces[:, 1])
    with pytest.raises(VibrationFormatError, match=r"must be 0 \.\. 29 .*30 channels of 8523"):
        read_vibration(mat, column="data:30", period=1 / 1024)
    with pytest.raises(VibrationFormatError, match=r"--column data:INDEX"):
        read_vibration(mat, column="data", period=1 / 1024)
    h5py = pytest.importorskip("h5py")
    h5 = tmp_path / "structure.h5"
    with h5py.File(h5, "w") as handle:
        handle["data"] = data
    np.testing.assert_array_equal(read_vibration(h5, column="data:29", period=1e-3).signal,
                                  data[:, 29])


def test_mat_and_hdf5_through_the_log_reader(tmp_path):
    n, period = 3000, 1e-3
    rng = np.random.default_rng(3)
    qm = np.cumsum(rng.normal(size=n)) * 1e-6
    force, acc = rng.normal(size=n), rng.normal(size=n)
    mat = tmp_path / "log.mat"
    scipy.io.savemat(mat, {"qm": qm[:, None], "F": force[:, None], "a2": acc[:, None]})
    schema = LogSchema(signals={"encoder": SignalSpec("qm"), "force": SignalSpec("F"),
                                "accelerometer_2": SignalSpec("a2")}, period=period,
                       unit_checks=False)
    record = read_vibration(mat, schema=schema)
    assert record.layout == "schema"
    np.testing.assert_allclose(record.signal, acc)
    np.testing.assert_allclose(record.excitation, force)
    with pytest.raises(VibrationFormatError, match=r"give --schema.*\['F', 'a2', 'qm'\]"):
        read_vibration(mat)
    plain = read_vibration(mat, column="a2", period=period)
    assert plain.layout == "variables"
    np.testing.assert_allclose(plain.signal, acc)
    h5py = pytest.importorskip("h5py")
    h5 = tmp_path / "log.h5"
    with h5py.File(h5, "w") as handle:
        handle["acc"] = acc
    np.testing.assert_allclose(read_vibration(h5, column="acc", period=period).signal, acc)


def test_unknown_layouts_and_bad_files_name_the_file_and_what_to_change(tmp_path):
    odd = tmp_path / "odd.csv"
    odd.write_text("alpha,beta\n1,2\n3,4\n")
    with pytest.raises(VibrationFormatError, match=r"odd.csv.*is not a layout cmmsd reads"):
        read_vibration(odd)
    ragged = tmp_path / "ragged.csv"
    ragged.write_text("t,a\n0,1\n0.1\n")
    with pytest.raises(VibrationFormatError, match=r"ragged.csv.*row 3 has 1 cells"):
        read_vibration(ragged)
    wide = tmp_path / "wide.dat"
    np.savetxt(wide, np.ones((10, 3)))
    with pytest.raises(VibrationFormatError, match=r"wide.dat.*give --column"):
        read_vibration(wide, period=0.01)
    words = tmp_path / "words.csv"
    words.write_text("t,a\n0,1\n0.1,x\n")
    with pytest.raises(VibrationFormatError, match=r"words.csv.*non-numeric"):
        read_vibration(words)
    binary = tmp_path / "bin.csv"
    binary.write_bytes(b"\xff\xfe\x00junk")
    with pytest.raises(VibrationFormatError, match="UTF-8"):
        read_vibration(binary)
    with pytest.raises(VibrationFormatError, match="--period"):
        read_vibration(wide, period=-1.0)


def resonant(duration=8.0, rate=RATE, f=55.0, damping=0.03, seed=0):
    """White noise through one mode (scipy's bilinear transform of its accelerance),
    sampled at ``rate``: a record to identify [mm/s^2]."""
    w = 2 * np.pi * f
    b, a = scipy.signal.bilinear([1.0, 0.0, 0.0], [1.0, 2 * damping * w, w * w], fs=rate)
    noise = np.random.default_rng(seed).normal(size=int(duration * rate))
    t = np.arange(noise.size) / rate
    return t, scipy.signal.lfilter(b, a, noise) * 1000.0


def identified(paths, **options):
    from cmmsd.analysis.resonance import identify_records

    records = read_vibrations(paths, **options)
    assert len({r.period for r in records}) == 1
    fit, _ = identify_records([r.signal for r in records], records[0].period,
                              kind="accelerance", f_min=20.0, f_max=200.0, n_modes=1)
    return fit.modes[0], records


def test_files_sampled_at_slightly_different_rates_are_resampled_onto_the_lowest(tmp_path):
    """Klipper's raw files of one printer at 3200 and 3180 Hz: the faster one is resampled
    (resample_poly 159/160), said so, and the average reads the mode both files read."""
    t1, x1 = resonant(rate=3200.0, seed=1)
    t2, x2 = resonant(rate=3180.0, seed=2)
    a = write_klipper_raw(tmp_path / "raw_data_x_a.csv", t1, x1)
    b = write_klipper_raw(tmp_path / "raw_data_x_b.csv", t2, x2)
    mode, records = identified([a, b])
    assert records[0].period == pytest.approx(1 / 3180.0, rel=1e-4)
    assert any("resampled from 3200 Hz onto 3180 Hz" in n for n in records[0].notes)
    assert abs(mode.frequency - 55.0) <= max(3 * mode.frequency_std, 0.01 * 55.0)
    alone, _ = identified([b])
    assert abs(mode.frequency - alone.frequency) <= 3 * max(mode.frequency_std,
                                                           alone.frequency_std)
    t3, x3 = resonant(rate=1600.0, seed=3)  # a factor of two: also resampled, onto 1600
    c = write_klipper_raw(tmp_path / "raw_data_x_c.csv", t3, x3)
    assert read_vibrations([a, c])[0].period == pytest.approx(1 / 1600.0, rel=1e-4)
    f, p = scipy.signal.welch(x1, fs=RATE, nperseg=1024)
    psd = write_klipper_psd(tmp_path / "calibration_data_x.csv", f, p)
    with pytest.raises(VibrationFormatError, match="not both"):
        read_vibrations([a, psd])


def test_a_record_with_a_gap_is_split_and_its_parts_averaged(tmp_path):
    """A raw record with 20 ms lost (64 samples at 3200 Hz): split where the time jumps,
    said so, each part's spectrum apart; the mode is the one the unbroken record reads."""
    t, x = resonant(seed=4)
    whole = write_klipper_raw(tmp_path / "raw_data_x_whole.csv", t, x)
    keep = np.ones(t.size, dtype=bool)
    keep[12000:12064] = False
    broken = write_klipper_raw(tmp_path / "raw_data_x_gap.csv", t[keep], x[keep], jitter=0.1)
    record = read_vibration(broken)
    assert record.breaks == (12000,) and record.signal.size == t.size - 64
    assert any("1 gap(s)" in n and "split into 2 parts" in n for n in record.notes)
    mode, parts = identified([broken])
    assert len(parts) == 2 and [p.signal.size for p in parts] == [12000, t.size - 12064]
    reference, _ = identified([whole])
    assert abs(mode.frequency - reference.frequency) <= 3 * max(mode.frequency_std,
                                                               reference.frequency_std)
    # a part too short to add an average is dropped, and the note says how many samples
    keep[-200:-100] = False
    short = read_vibration(write_klipper_raw(tmp_path / "raw_data_x_short.csv", t[keep],
                                             x[keep]))
    assert len(short.breaks) == 1 and "100 samples in parts shorter" in " ".join(short.notes)
    # a change of rate inside one file is still refused, with the way out
    tt = np.concatenate((t[:6000], t[6000] + np.arange(6000) * 2 / RATE))
    with pytest.raises(VibrationFormatError, match="off the uniform grid|one rate"):
        read_vibration(write_klipper_raw(tmp_path / "raw_data_x_rates.csv", tt, x[:12000]))


def test_psd_tables_on_other_bins_are_put_on_the_coarsest_keeping_each_bins_power(tmp_path):
    """Two PSDs of one printer at 1.609 and 1.517 Hz bins (Klipper's files of two
    sessions): bin-averaged onto the 1.609 Hz bins over the band both cover, the band's
    power kept to 0.5 %, and the mode read from their average."""
    from cmmsd.analysis.modes import identify_modes

    def table(step, name):
        f = np.arange(0.0, 400.0, step)
        w, z = 55.0, 0.04
        power = 1e4 * f ** 4 / ((w * w - f * f) ** 2 + (2 * z * w * f) ** 2) + 1.0
        return write_klipper_psd(tmp_path / name, f, power, extra_columns=False), f, power

    a, fa, pa = table(3200 / 1989, "resonances_x_a.csv")
    b, fb, pb = table(3200 / 2109, "resonances_x_b.csv")
    records = read_vibrations([a, b])
    spectra = [r.spectrum for r in records]
    assert all(np.array_equal(s.frequencies, spectra[0].frequencies) for s in spectra)
    assert spectra[0].bin_width == pytest.approx(3200 / 1989)
    assert any("put on the coarsest" in n for n in records[0].notes)
    # the power of the resampled bins over 20-300 Hz against the analytic spectrum's
    # integral over the same bins (scipy.integrate.quad), both in (m/s^2)^2
    import scipy.integrate

    width = spectra[1].bin_width
    band = (spectra[1].frequencies > 20) & (spectra[1].frequencies < 300)
    centres = spectra[1].frequencies[band]
    kept = spectra[1].power[band].sum() * width
    low, high = centres[0] - width / 2, centres[-1] + width / 2
    exact = scipy.integrate.quad(lambda f: 1e-6 * (1e4 * f ** 4 / ((55.0 ** 2 - f * f) ** 2 +
                                 (2 * 0.04 * 55.0 * f) ** 2) + 1.0), low, high,
                                 points=[55.0], limit=200)[0]
    assert kept == pytest.approx(exact, rel=5e-3)
    from cmmsd.analysis.modes import average_spectra

    fit = identify_modes(average_spectra(spectra), f_min=20.0, f_max=200.0, n_modes=1,
                         kind="accelerance")
    assert abs(fit.modes[0].frequency - 55.0) <= 0.01 * 55.0


def test_period_from_time_accepts_jitter_below_a_quarter_period():
    t = np.arange(1000) * 1e-3
    jitter = np.random.default_rng(4).uniform(-0.2, 0.2, t.size) * 1e-3
    assert period_from_time(__import__("pathlib").Path("x"), t + jitter) == pytest.approx(
        1e-3, rel=1e-3)


@pytest.mark.parametrize("name, axis", [
    ("resonances_x_20230101_1200", "x"), ("raw_data_y_a", "y"),
    ("calibration_data_z_20240101", "z"),
    # the user's words before Klipper's name do not decide (issue 23, item 8)
    ("Tighter_Z_Belts_resonances_x_20230101", "x"), ("Tighter_Z_Belts_resonances_y_2", "y"),
    ("printer-a.x.psd", "x"), ("x_axis", "x"),
    ("z_belt_x_test", None), ("resonances", None), ("box_sweep", None),
    ("resonances_x_then_resonances_y", None)])
def test_the_axis_comes_from_klipper_s_name_never_from_a_loose_token(name, axis):
    from cmmsd.io.vibration import axis_from_name

    assert axis_from_name(Path(f"{name}.csv")) == axis


def test_x_and_y_files_of_one_printer_read_their_own_axes(tmp_path):
    """Klipper PSD tables named by the user with a Z in front: each file its own axis."""
    rows = "freq,psd_x,psd_y,psd_z,psd_xyz\n" + "".join(
        f"{f},{1.0 + f},{2.0 + f},{3.0 + f},{6.0 + 3 * f}\n" for f in range(5, 200, 5))
    read = {}
    for axis in ("x", "y"):
        path = tmp_path / f"Tighter_Z_Belts_resonances_{axis}_20230101.csv"
        path.write_text(rows)
        read[axis] = read_vibration(path)
    assert read["x"].axis == "x" and read["y"].axis == "y"
    assert read["x"].spectrum.power[0] != read["y"].spectrum.power[0]
    ambiguous = tmp_path / "z_belt_x_test.csv"
    ambiguous.write_text(rows)
    with pytest.raises(VibrationFormatError, match="--axis"):
        read_vibration(ambiguous)
    assert read_vibration(ambiguous, axis="x").axis == "x"
