"""Vibration records, read one way for every command (``cmmsd resonance``, ``cmmsd
calibrate``).

A file is recognised by its content, never by a flag that could disagree with it:

=================  ==========================================  =========================
layout             how it is recognised                        acceleration unit
=================  ==========================================  =========================
``klipper-raw``    header ``#time,accel_x,accel_y,accel_z``    mm/s^2 (Klipper's), x1e-3
``klipper-psd``    header ``freq,psd_x,psd_y,psd_z,psd_xyz``   (mm/s^2)^2/Hz, x1e-6
``cmmsd-log``      header with ``t,encoder,force``             m/s^2 (cmmsd's export)
``time-series``    a header with a time column (``t``,         as given (assumed m/s^2)
                   ``time``, ``time_s``, ``timestamp``)
``table``          numbers from the first line (whitespace     as given (assumed m/s^2)
                   or commas), e.g. DaISy's ``u y`` columns
``schema``         ``.mat``/``.h5`` with a cmmsd log schema    the schema's scales
``variables``      ``.mat``/``.h5`` with ``column`` naming a   as given (assumed m/s^2)
                   variable (``VAR:INDEX``: a channel of a
                   matrix) and ``period``
=================  ==========================================  =========================

A ``klipper-psd`` table with shaper columns after ``psd_xyz`` (``mzv(53.8)``, ...) is
SHAPER_CALIBRATE's output, whose power Klipper divided by the frequency: that
normalisation is undone (and the notes say which of Klipper's two versions it was).
``scale`` overrides the assumed unit (the factor to m/s^2). A time column gives the
period: the timestamps must lie on a uniform grid (no sample further than a quarter of a
period from it; Klipper's timestamps jitter by less) and agree with ``period`` if given.
Where the time jumps (samples lost), the record is split into its parts, each analysed
alone (:meth:`VibrationRecord.split`); files at other rates are resampled onto the lowest
and tables on other bins put on the coarsest (:func:`read_vibrations`), and the notes say
so.
A headerless table of two columns is read as DaISy and system identification lay them
out: the input (force, torque) then the output (acceleration); one column is the output
alone; with more, ``column`` must say which is the acceleration. Every error names the
file and what to change.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..analysis.modes import MeasuredSpectrum, ResonanceError
from .logs import LogFormatError, LogSchema, _read_columns, check_log_file, read_log

KLIPPER_ACCELERATION_SCALE = 1e-3  # Klipper's accelerometer data are in mm/s^2
TIME_COLUMNS = ("t", "time", "time_s", "timestamp")
AXES = ("x", "y", "z", "xyz")
GRID_TOLERANCE = 0.25  # a timestamp may lie this share of a period off the uniform grid
GAP_STEPS = 1.75  # a step this many periods long is a gap (samples were lost), not jitter
MIN_PART_SHARE = 0.05  # a part between gaps shorter than this share of the record is dropped
MIN_PART_SAMPLES = 64
MAX_GAPS = 10  # more jumps than this (or 0.1 % of the samples) is not a record with gaps


class VibrationFormatError(LogFormatError):
    """A vibration record that cannot be read as asked."""


@dataclass(frozen=True, eq=False)
class VibrationRecord:
    """One file's acceleration record, in SI units.

    Attributes:
        source: the file.
        layout: how it was read (see the module's table).
        period: the sampling period [s] (None for a spectrum table).
        signal: the acceleration [m/s^2], time-major (None for a spectrum table).
        excitation: the measured input of the record when it has one (force, torque).
        spectrum: the spectrum of a spectrum table (None for a time record).
        axis: the axis read (Klipper's files), or None.
        notes: what was assumed (units, column conventions), to be reported.
        klipper_spectrum: a Klipper PSD table's ``psd_xyz`` (the sum Klipper's own
            selection scores), restored like the axis's column; None otherwise.
    """

    source: str
    layout: str
    period: float | None = None
    signal: np.ndarray | None = None
    excitation: np.ndarray | None = None
    spectrum: MeasuredSpectrum | None = None
    axis: str | None = None
    notes: tuple[str, ...] = field(default=())
    klipper_spectrum: MeasuredSpectrum | None = None
    breaks: tuple[int, ...] = field(default=())

    def split(self) -> list["VibrationRecord"]:
        """The record's uninterrupted parts, one record each (itself when it has no gap):
        a spectrum is averaged over parts, never across a gap."""
        if not self.breaks:
            return [self]
        bounds = (0, *self.breaks, self.signal.size)
        return [dataclasses.replace(  # the source stays the file: names derive from it
            self, signal=self.signal[a:b],
            excitation=None if self.excitation is None else self.excitation[a:b], breaks=())
            for a, b in zip(bounds[:-1], bounds[1:])]

    @property
    def motion_driven(self) -> bool:
        """Klipper's sweeps drive the axis by its commanded motion (transmissibility)."""
        return self.layout.startswith("klipper")


def _fail(path: Path, what: object, allowed: str) -> VibrationFormatError:
    return VibrationFormatError(f"{path}", what, allowed)


def _text_table(path: Path) -> tuple[list[str] | None, np.ndarray, str]:
    """The header (None without one), the numbers and the delimiter of a text table."""
    from .bounded import read_bytes

    data = read_bytes(path, "vibration text", name=str(path), error=VibrationFormatError)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise _fail(path, f"byte {error.start}", "must be UTF-8 text (a CSV or whitespace "
                    "table)") from None
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    if not lines:
        raise _fail(path, "no lines", "must hold a table")
    first = lines[0]
    delimiter = "," if "," in first else None
    cells = [c.strip() for c in (first.split(",") if delimiter else first.split())]
    header = None
    body = lines
    try:
        [float(c) for c in cells]
    except ValueError:
        header = [c.lstrip("#").strip().lower() for c in cells]
        body = lines[1:]
    # Klipper writes comment lines after the header in some versions; skip them
    body = [line for line in body if not line.startswith("#")]
    if not body:
        raise _fail(path, "no data rows", "must have rows of numbers under its header")
    try:
        rows = [[float(c) for c in (line.split(",") if delimiter else line.split())]
                for line in body]
    except ValueError as error:
        raise _fail(path, "a non-numeric cell", f"every row under the header must be numbers "
                    f"({error})") from None
    width = len(rows[0])
    bad = next((i for i, row in enumerate(rows) if len(row) != width), None)
    if bad is not None:
        raise _fail(path, f"row {bad + 1 + (header is not None)} has {len(rows[bad])} cells",
                    f"every row must have {width} cells like the first")
    if header is not None and len(header) != width:
        raise _fail(path, f"header of {len(header)} names", f"must name the {width} columns")
    values = np.asarray(rows, dtype=float)
    bad_cells = np.argwhere(~np.isfinite(values))
    if bad_cells.size:
        row, col = bad_cells[0]
        raise _fail(path, f"NaN or inf at row {row + 1}, column {col + 1}", "must be finite")
    return header, values, delimiter or "whitespace"


def period_from_time(path: Path, time: np.ndarray, period: float | None = None,
                     column: str = "time") -> float:
    """The sampling period of a time column: the timestamps must lie on a uniform grid
    (within ``GRID_TOLERANCE`` of a period) and agree with ``period`` when it is given."""
    if time.size < 3:
        raise _fail(path, f"{time.size} samples", "a record needs at least 3 samples")
    index = np.arange(time.size, dtype=float)
    step, start = (float(v) for v in np.polyfit(index, time, 1))  # jitter-free grid
    if not step > 0:
        raise _fail(path, f"column {column} from {time[0]:g} to {time[-1]:g}",
                    "the time must increase")
    grid = start + step * index
    off = np.abs(time - grid)
    worst = int(np.argmax(off))
    if off[worst] > GRID_TOLERANCE * step or np.any(np.diff(time) <= 0):
        raise _fail(path, f"column {column}: sample {worst} at {time[worst]:.9g} s is "
                    f"{off[worst] / step:.2g} periods off the uniform grid of {step:.6g} s",
                    "sampling must be uniform (a gap or a rate change splits the record: "
                    "give its parts as separate files)")
    if period is not None and abs(step - period) > 1e-3 * period:
        raise _fail(path, f"column {column}: step {step:.6g} s",
                    f"does not match --period {period:g} s (leave --period out to use the "
                    "time column)")
    return step


def time_grid(path: Path, time: np.ndarray, period: float | None = None,
              column: str = "time") -> tuple[float, np.ndarray, tuple[int, ...], str | None]:
    """The sampling period of a time column that may have gaps (lost samples, a paused
    logger): (period, the samples kept, the breaks between parts among the kept samples,
    a note or None). Each part between gaps must lie on a uniform grid of one period
    (:func:`period_from_time`); a part too short to add a Welch average is dropped, and
    the note says so. A change of rate within a file is refused."""
    steps = np.diff(time)
    if time.size < 3 or np.any(steps <= 0):
        return period_from_time(path, time, period, column), np.arange(time.size), (), None
    typical = float(np.median(steps))
    gaps = np.flatnonzero(steps > GAP_STEPS * typical) + 1
    if not gaps.size:
        return period_from_time(path, time, period, column), np.arange(time.size), (), None
    if gaps.size > max(MAX_GAPS, 1e-3 * time.size):
        raise _fail(path, f"column {column}: the time jumps at {gaps.size} places (first at "
                    f"{time[gaps[0]]:.9g} s)", "a file must keep one rate and have few gaps "
                    "(a rate change or a broken clock: give its parts as separate files, "
                    "those are resampled onto one rate)")
    bounds = [0, *gaps.tolist(), time.size]
    shortest = max(MIN_PART_SAMPLES, int(MIN_PART_SHARE * time.size))
    parts = [(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b - a >= shortest]
    if not parts:
        raise _fail(path, f"column {column}: {gaps.size} gaps", f"leave no part of at least "
                    f"{shortest} samples between them: record without interruption")
    found = [period_from_time(path, time[a:b], period, column) for a, b in parts]
    step = float(np.average(found, weights=[b - a for a, b in parts]))
    if max(found) - min(found) > 1e-3 * step:
        raise _fail(path, f"column {column}: parts sampled every {min(found):.6g} to "
                    f"{max(found):.6g} s", "a file must keep one rate (give its parts as "
                    "separate files: those are resampled onto one rate)")
    kept = np.concatenate([np.arange(a, b) for a, b in parts])
    breaks = tuple(int(v) for v in np.cumsum([b - a for a, b in parts])[:-1])
    lost = [float(time[g] - time[g - 1] - step) for g in gaps]
    dropped = time.size - kept.size
    note = (f"{path.name}: {gaps.size} gap(s) in column {column} (the longest "
            f"{max(lost):.3g} s): the record is split into {len(parts)} parts, each "
            "analysed alone and their spectra averaged"
            + (f"; {dropped} samples in parts shorter than {shortest} dropped" if dropped
               else ""))
    return step, kept, breaks, note


# the names Klipper gives its files: <kind>_<axis>_<suffix>.csv (TEST_RESONANCES,
# ACCELEROMETER_MEASURE, SHAPER_CALIBRATE); a user's own words may precede them
# ("Tighter_Z_Belts_resonances_x_...")
KLIPPER_NAME = re.compile(r"(?:^|[_\-.])(?:resonances|raw_data|calibration_data)_(x|y|z)"
                          r"(?:[_\-.]|$)")


def axis_from_name(path: Path) -> str | None:
    """The axis a file's name gives: the token after Klipper's own prefix (``resonances_``,
    ``raw_data_``, ``calibration_data_``) wherever it stands; else the one x/y/z token of
    the name; None where there is none, or several that disagree (then --axis decides)."""
    stem = path.stem.lower()
    klipper = KLIPPER_NAME.findall(stem)
    if klipper:
        return klipper[-1] if len(set(klipper)) == 1 else None
    tokens = set(re.findall(r"(?:^|[_\-.])(x|y|z)(?=[_\-.]|$)", stem))
    return tokens.pop() if len(tokens) == 1 else None


# a column of a shaper's response that Klipper's SHAPER_CALIBRATE appends ("mzv(53.8)")
SHAPER_COLUMN = re.compile(r"[a-z0-9_]+\(\d+(\.\d+)?\)")
KLIPPER_MIN_FREQ = 5.0  # [Hz] below which Klipper's calibration treats the PSD as noise


def _undo_shaper_calibrate(frequencies, power, keep):
    """The PSD before SHAPER_CALIBRATE's normalisation (its saved table is divided by the
    frequency, for the shaper's score). Two versions of Klipper normalise differently:
    the older divides by f + 0.1 Hz and zeroes the bins below 5 Hz; the newer multiplies
    by tanh(0.1 f) / (f + 0.1) and zeroes nothing. Zeroed bins below 5 Hz tell which;
    those bins are left out (no power survived there)."""
    low = keep & (frequencies < KLIPPER_MIN_FREQ)
    if np.any(low) and np.all(power[low] == 0.0):
        return (power * (frequencies + 0.1), keep & (frequencies >= KLIPPER_MIN_FREQ),
                "its power x (f + 0.1 Hz) to undo the older normalisation (bins below 5 Hz "
                "zeroed: left out)")
    gain = np.tanh(0.5 / KLIPPER_MIN_FREQ * frequencies) / (frequencies + 0.1)
    usable = keep & (gain > 0.0)
    restored = np.where(usable, power / np.where(usable, gain, 1.0), 0.0)
    return (restored, usable, "its power / (tanh(0.1 f) / (f + 0.1 Hz)) to undo the newer "
            "normalisation")


def _pick_axis(path: Path, axis: str | None, header: list[str], prefix: str) -> str:
    chosen = axis or axis_from_name(path)
    if chosen is None:
        raise _fail(path, "no axis", f"the file holds {', '.join(h for h in header if h.startswith(prefix))}"
                    ": give --axis x, y or z (the file's name names no axis, or several: "
                    "Klipper names its files resonances_<axis>_..., raw_data_<axis>_...)")
    if chosen not in AXES or f"{prefix}{chosen}" not in header:
        raise _fail(path, f"--axis {chosen}", f"must be one of the file's columns "
                    f"{[h[len(prefix):] for h in header if h.startswith(prefix)]}")
    return chosen


def _column_index(path: Path, header: list[str] | None, width: int, column, name: str) -> int:
    if isinstance(column, str) and not column.lstrip("-").isdigit():
        if header is None or column.lower() not in header:
            raise _fail(path, f"{name} {column}", f"must be one of the columns "
                        f"{header or list(range(width))}")
        return header.index(column.lower())
    index = int(column)
    if not 0 <= index < width:
        raise _fail(path, f"{name} {index}", f"must be a column of the file (0 .. {width - 1})")
    return index


def read_vibration(path: str | os.PathLike[str], *, axis: str | None = None,
                   period: float | None = None, column: str | int | None = None,
                   input_column: str | int | None = None, use_input: bool = True,
                   schema: LogSchema | None = None, scale: float | None = None
                   ) -> VibrationRecord:
    """Read one vibration record (see the module's docstring for the layouts).

    Args:
        path: the file.
        axis: Klipper's axis (x, y, z; xyz for the PSD's sum); default from the file name.
        period: the sampling period [s] of a file without a time column.
        column, input_column: the acceleration and the input column (name or 0-based
            index) of a table; ``use_input=False`` ignores a table's input.
        schema: a cmmsd log schema for .mat/.h5 logs (accelerometer and force).
        scale: the factor that turns the file's acceleration into m/s^2 (overrides the
            layout's assumption).
    """
    path = Path(path)
    check_log_file(path)
    if period is not None and not (isinstance(period, (int, float)) and math.isfinite(period)
                                   and period > 0):
        raise VibrationFormatError("--period", period, "must be a finite number of seconds > 0")
    if scale is not None and not (isinstance(scale, (int, float)) and math.isfinite(scale)
                                  and scale != 0):
        raise VibrationFormatError("--scale", scale, "must be a finite number other than 0")
    suffix = path.suffix.lower()
    notes: list[str] = []
    if suffix in (".mat", ".h5", ".hdf5"):
        return _read_binary(path, period, column, input_column, use_input, schema, scale)
    if schema is not None:
        raise _fail(path, "--schema", "applies to .mat/.h5 logs only; a text file is read by "
                    "its header (see cmmsd resonance --help)")
    header, values, delimiter = _text_table(path)
    width = values.shape[1]
    klipper = header is not None and (header[:4] == ["time", "accel_x", "accel_y", "accel_z"]
                                      or header[:5] == ["freq", "psd_x", "psd_y", "psd_z",
                                                        "psd_xyz"])
    if klipper and (column is not None or input_column is not None):
        raise _fail(path, "--column/--input-column", "do not apply to Klipper's files: choose "
                    "the axis with --axis")
    if not klipper and axis is not None:
        raise _fail(path, f"--axis {axis}", "applies to Klipper's files only; choose a "
                    "column with --column")
    if header and header[:4] == ["time", "accel_x", "accel_y", "accel_z"]:
        if axis == "xyz":
            raise _fail(path, "--axis xyz", "a raw record has x, y and z; give one of them")
        chosen = _pick_axis(path, axis, header, "accel_")
        factor = KLIPPER_ACCELERATION_SCALE if scale is None else scale
        notes.append(f"Klipper raw accelerometer data: axis {chosen}; acceleration read in "
                     f"mm/s^2 (x{factor:g} to m/s^2)" if scale is None else
                     f"Klipper raw accelerometer data: axis {chosen}; acceleration x{factor:g} "
                     "to m/s^2 (--scale)")
        step, kept, breaks, gap_note = time_grid(path, values[:, 0], period, "time")
        notes += [gap_note] if gap_note else []
        return VibrationRecord(str(path), "klipper-raw", step,
                               values[kept, header.index(f"accel_{chosen}")] * factor, None,
                               None, chosen, tuple(notes), breaks=breaks)
    if header and header[:5] == ["freq", "psd_x", "psd_y", "psd_z", "psd_xyz"]:
        chosen = _pick_axis(path, axis, header, "psd_")
        factor = KLIPPER_ACCELERATION_SCALE if scale is None else scale
        notes.append(f"Klipper PSD table: axis {chosen}; power read in (mm/s^2)^2/Hz "
                     f"(x{factor ** 2:g} to (m/s^2)^2/Hz); its number of averages is not "
                     "recorded, so the scatter is measured from the table" if scale is None
                     else f"Klipper PSD table: axis {chosen}; power x{factor ** 2:g} (--scale)")
        frequencies = values[:, 0]
        power = values[:, header.index(f"psd_{chosen}")] * factor ** 2
        total = values[:, header.index("psd_xyz")] * factor ** 2
        keep = frequencies > 0
        total_keep = keep
        if any(SHAPER_COLUMN.fullmatch(h) for h in header[5:]):
            total, total_keep, _ = _undo_shaper_calibrate(frequencies, total, keep)
            power, keep, how = _undo_shaper_calibrate(frequencies, power, keep)
            notes.append(f"Klipper SHAPER_CALIBRATE output (shaper columns "
                         f"{', '.join(header[5:])}): {how}")
        try:
            spectrum = MeasuredSpectrum(frequencies[keep], power[keep], "psd",
                                        source=str(path))
            summed = MeasuredSpectrum(frequencies[total_keep], total[total_keep], "psd",
                                      source=f"{path} (psd_xyz)")
        except ResonanceError as error:
            raise _fail(path, error.value, error.allowed) from None
        return VibrationRecord(str(path), "klipper-psd", None, None, None, spectrum, chosen,
                               tuple(notes), summed)
    if header and {"t", "encoder", "force"} <= set(header):
        accelerometers = sorted((h for h in header if h.startswith("accelerometer_")),
                                key=lambda h: int(h.split("_")[1]))
        if column is None and not accelerometers:
            raise _fail(path, "a cmmsd log without accelerometer columns",
                        "give --column (an acceleration column) or export the log with "
                        "accelerometers")
        index = (header.index(accelerometers[-1]) if column is None
                 else _column_index(path, header, width, column, "--column"))
        factor = 1.0 if scale is None else scale
        step, kept, breaks, gap_note = time_grid(path, values[:, header.index("t")], period,
                                                 "t")
        excitation = values[kept, header.index("force")] if use_input else None
        notes.append(f"cmmsd log: acceleration {header[index]} [m/s^2]"
                     + (", input force [N] (an FRF)" if use_input else ""))
        notes += [gap_note] if gap_note else []
        return VibrationRecord(str(path), "cmmsd-log", step, values[kept, index] * factor,
                               excitation, None, None, tuple(notes), breaks=breaks)
    if header:
        times = [h for h in header if h in TIME_COLUMNS]
        if not times:
            raise _fail(path, f"header {header[:8]}", "is not a layout cmmsd reads: give a time "
                        f"column (one of {', '.join(TIME_COLUMNS)}), or Klipper's "
                        "'#time,accel_x,accel_y,accel_z' or 'freq,psd_x,psd_y,psd_z,psd_xyz', "
                        "or a headerless table with --period")
        time_index = header.index(times[0])
        others = [i for i in range(width) if i != time_index]
        if column is None and len(others) != 1:
            raise _fail(path, f"columns {[header[i] for i in others]}",
                        "give --column: which one is the acceleration")
        index = others[0] if column is None else _column_index(path, header, width, column,
                                                                "--column")
        step, kept, breaks, gap_note = time_grid(path, values[:, time_index], period,
                                                 header[time_index])
        excitation = None
        if input_column is not None and use_input:
            excitation = values[kept, _column_index(path, header, width, input_column,
                                                    "--input-column")]
        factor = 1.0 if scale is None else scale
        notes.append(f"time series: acceleration {header[index]} (unit assumed m/s^2"
                     + (")" if scale is None else f", x{factor:g} by --scale)"))
        notes += [gap_note] if gap_note else []
        return VibrationRecord(str(path), "time-series", step, values[kept, index] * factor,
                               excitation, None, None, tuple(notes), breaks=breaks)
    # a headerless table
    if period is None:
        raise _fail(path, "no time column", "give --period (the sampling period [s]): the "
                    "file has no header and no time")
    if column is None:
        if width == 1:
            index, inferred_input = 0, None
        elif width == 2:
            index, inferred_input = 1, 0
            notes.append("headerless two-column table read as (input, output): column 0 is "
                         "the input, column 1 the acceleration (--column/--input-column "
                         "change it)")
        else:
            raise _fail(path, f"{width} columns", "give --column: which one is the "
                        "acceleration (and --input-column for a measured input)")
    else:
        index, inferred_input = _column_index(path, None, width, column, "--column"), None
    chosen_input = inferred_input if input_column is None else _column_index(
        path, None, width, input_column, "--input-column")
    excitation = values[:, chosen_input] if (chosen_input is not None and use_input) else None
    factor = 1.0 if scale is None else scale
    notes.append(f"table ({delimiter}-separated): acceleration column {index} (unit assumed "
                 f"m/s^2{'' if scale is None else f', x{factor:g} by --scale'}), period "
                 f"{period:g} s (--period)")
    return VibrationRecord(str(path), "table", float(period), values[:, index] * factor,
                           excitation, None, None, tuple(notes))


def _read_binary(path, period, column, input_column, use_input, schema, scale):
    if schema is not None:
        trial = read_log(path, schema)
        if trial.accelerometers.shape[1] == 0:
            raise _fail(path, "a schema without accelerometers",
                        "map an accelerometer_2 .. signal in the schema")
        factor = 1.0 if scale is None else scale
        return VibrationRecord(str(path), "schema", trial.period,
                               trial.accelerometers[:, -1] * factor,
                               trial.force_measured if use_input else None, None, None,
                               ("log read by its schema: the last accelerometer [m/s^2]"
                                + (", input force [N]" if use_input else ""),))
    if column is None or period is None:
        listing = _variable_names(path)
        raise _fail(path, "a .mat/.h5 file", "give --schema (a cmmsd log schema), or "
                    f"--column VARIABLE and --period (the file has {listing[:20]})")
    def split(name):
        """``VARIABLE`` or ``VARIABLE:INDEX`` (a column of a matrix variable)."""
        text = str(name)
        base, sep, index = text.rpartition(":")
        if sep and base and index.isdigit():
            return base, int(index)
        return text, None

    wanted = {split(column)[0]} | ({split(input_column)[0]} if input_column is not None
                                   else set())
    columns = _read_columns(path, wanted)

    def variable(name):
        base, index = split(name)
        raw = columns.get(base)
        if raw is None:
            raise _fail(path, f"variable {base}", f"is missing; the file has "
                        f"{sorted(columns)[:20]}")
        raw = np.asarray(raw)
        if raw.dtype.kind not in "fiub":
            raise _fail(path, f"variable {base} of type {raw.dtype}", "must be numeric")
        if index is not None:
            # a matrix of channels, time-major (samples x channels) as a logger writes it;
            # MATLAB users often save the transpose, so the longer side is time
            if raw.ndim != 2:
                raise _fail(path, f"--column {name}: variable {base} of shape {raw.shape}",
                            "VARIABLE:INDEX picks a column of a 2-D matrix")
            matrix = raw if raw.shape[0] >= raw.shape[1] else raw.T
            if not 0 <= index < matrix.shape[1]:
                raise _fail(path, f"--column {name}", f"the channel must be 0 .. "
                            f"{matrix.shape[1] - 1} (variable {base} holds {matrix.shape[1]} "
                            f"channels of {matrix.shape[0]} samples)")
            raw = matrix[:, index]
        elif sum(s > 1 for s in raw.shape) > 1:
            raise _fail(path, f"variable {base} of shape {raw.shape}",
                        f"must be one numeric signal (a vector); pick a channel of a matrix "
                        f"with --column {base}:INDEX (0-based)")
        values = raw.astype(float).reshape(-1)
        if not np.all(np.isfinite(values)):
            raise _fail(path, f"variable {name}", "must be finite")
        return values

    signal = variable(column) * (1.0 if scale is None else scale)
    excitation = variable(input_column) if (input_column is not None and use_input) else None
    if excitation is not None and excitation.size != signal.size:
        raise _fail(path, f"variable {input_column}: {excitation.size} samples",
                    f"must have as many as {column} ({signal.size})")
    return VibrationRecord(str(path), "variables", float(period), signal, excitation, None,
                           None, (f"variable {column} (unit assumed m/s^2), period {period:g} s",))


def _variable_names(path: Path) -> list[str]:
    import scipy.io

    try:
        return sorted(name for name, _, _ in scipy.io.whosmat(path))
    except Exception:  # MAT v7.3 and HDF5: the datasets' names
        return sorted(k for k in _read_columns(path, set()))


def read_vibrations(paths, **options) -> list[VibrationRecord]:
    """Several files of one axis, to be averaged: one layout kind (time records or
    spectrum tables), each record's parts between gaps apart, records at other rates
    resampled onto the lowest (scipy's resample_poly), tables on other bins put on the
    coarsest (:func:`cmmsd.analysis.modes.on_common_bins`); what was done is in the
    records' notes."""
    records = [read_vibration(p, **options) for p in paths]
    if not records:
        raise VibrationFormatError("logs", [], "give at least one file")
    first = records[0]
    for record in records[1:]:
        if (record.spectrum is None) != (first.spectrum is None):
            raise _fail(Path(record.source), f"a {record.layout} file",
                        f"cannot be averaged with {first.source} (a {first.layout} file): "
                        "give time records or spectrum tables, not both")
    if first.spectrum is not None:
        return _on_common_bins(records)
    records = [part for record in records for part in record.split()]
    return _on_one_rate(records)


RESAMPLING_DENOMINATOR = 1000  # rates are brought to ratios p/q with q at most this


def _on_one_rate(records: list[VibrationRecord]) -> list[VibrationRecord]:
    slowest = max(r.period for r in records)
    if all(abs(r.period - slowest) <= 1e-6 * slowest for r in records):
        return records
    import fractions

    import scipy.signal

    out = []
    for record in records:
        if abs(record.period - slowest) <= 1e-6 * slowest:
            out.append(record)
            continue
        ratio = fractions.Fraction(record.period / slowest).limit_denominator(
            RESAMPLING_DENOMINATOR)
        if abs(float(ratio) - record.period / slowest) > 1e-6 * record.period / slowest:
            raise _fail(Path(record.source), f"sampled at {1 / record.period:.6g} Hz",
                        f"cannot be resampled onto {1 / slowest:.6g} Hz by a ratio p/q with q "
                        f"<= {RESAMPLING_DENOMINATOR}: calibrate it separately")
        up, down = ratio.numerator, ratio.denominator

        def resampled(x):
            return None if x is None else scipy.signal.resample_poly(x, up, down)

        note = (f"{Path(record.source).name}: resampled from {1 / record.period:.6g} Hz onto "
                f"{1 / slowest:.6g} Hz (the lowest rate of the files; resample_poly x{up}/"
                f"{down}, its anti-alias filter) to be averaged")
        out.append(dataclasses.replace(record, period=slowest, signal=resampled(record.signal),
                                       excitation=resampled(record.excitation),
                                       notes=record.notes + (note,)))
    return out


def _on_common_bins(records: list[VibrationRecord]) -> list[VibrationRecord]:
    from ..analysis.modes import ResonanceError, on_common_bins

    try:
        spectra, note = on_common_bins([r.spectrum for r in records])
        summed = [r.klipper_spectrum for r in records]
        if all(s is not None for s in summed):
            summed, _ = on_common_bins(summed)
    except ResonanceError as error:
        raise VibrationFormatError("logs", [r.source for r in records],
                                   f"{error.value}: {error.allowed}") from None
    if note is None:
        return records
    return [dataclasses.replace(r, spectrum=s, notes=r.notes + (note,) * (i == 0),
                                klipper_spectrum=summed[i] if r.klipper_spectrum is not None
                                else None)
            for i, (r, s) in enumerate(zip(records, spectra))]
