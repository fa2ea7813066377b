"""Trial logs of real machines: CSV, MAT (v5 through scipy, v7.3 through h5py) and HDF5,
mapped to the canonical signals of a :class:`~cmmsd.sim.Trial` by a small schema.

A schema names, for each canonical signal, the column (or variable) that holds it and
how to scale it to SI units: ``{"period": 0.001, "time": "t", "signals": {"encoder":
{"name": "qm"}, "force": {"name": "vir", "scale_by": "gtau"}, "reference": {"name":
"qg"}}}``. Canonical signals: ``encoder`` [m], ``force`` [N] (measured motor force),
``reference`` [m] (optional), ``accelerometer_2`` .. ``accelerometer_N`` [m/s^2]
(optional, in order), ``position_<coordinate>`` [m] (optional: the other axes' positions,
for learning a workspace map). Every error names the file and the column.
"""

from __future__ import annotations

from ..boundary import checked, checked_fields

import json
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from ..sim import Trial


class LogFormatError(ParameterError):
    """A log or a log schema that cannot be read as asked."""


@checked_fields(LogFormatError)
@dataclass(frozen=True)
class SignalSpec:
    """Where one canonical signal is: column ``name``, multiplied by ``scale`` and, when
    ``scale_by`` names a scalar variable of the file, by that variable."""

    name: str
    scale: float = 1.0
    scale_by: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise LogFormatError("schema signal name", self.name, "must be a column name")
        if isinstance(self.scale, bool) or not isinstance(self.scale, (int, float)) \
                or not math.isfinite(self.scale) or self.scale == 0.0:
            raise LogFormatError(f"schema.signals.{self.name}.scale", self.scale,
                                 "must be a finite number other than 0")
        if self.scale_by is not None and (not isinstance(self.scale_by, str) or not self.scale_by):
            raise LogFormatError(f"schema.signals.{self.name}.scale_by", self.scale_by,
                                 "must name a scalar variable of the file")


@checked_fields(LogFormatError)
@dataclass(frozen=True)
class LogSchema:
    """How to read a log: the sampling ``period`` [s] (or None to take it from the
    ``time`` column), the ``time`` column (checked for uniform sampling when given), and
    the canonical ``signals``."""

    signals: dict[str, SignalSpec]
    period: float | None = None
    time: str | None = None
    sampling_tolerance: float = 1e-3  # relative spread of the sample intervals allowed
    unit_checks: bool = True  # refuse signals whose units are detectably wrong
    plausible_speed: float = 20.0  # [m/s] no machine axis moves faster

    def __post_init__(self) -> None:
        for required in ("encoder", "force"):
            if required not in self.signals:
                raise LogFormatError("schema.signals", sorted(self.signals),
                                     f"must map the canonical signal '{required}'")
        allowed = {"encoder", "force", "reference"}
        for name in self.signals:
            if name not in allowed and not name.startswith(("accelerometer_", "position_")):
                raise LogFormatError(f"schema.signals.{name}", name, "is not a canonical signal "
                                     "(encoder, force, reference, accelerometer_2 .., "
                                     "position_<coordinate>)")
        if self.period is None and self.time is None:
            raise LogFormatError("schema.period", None, "give the period or a time column")
        if self.period is not None and not (isinstance(self.period, (int, float))
                                            and not isinstance(self.period, bool)
                                            and math.isfinite(self.period)
                                            and 0 < self.period < 1):
            raise LogFormatError("schema.period", self.period, "must be a sampling period in "
                                 "(0, 1) s")
        for name, value, low in (("sampling_tolerance", self.sampling_tolerance, 0.0),
                                 ("plausible_speed", self.plausible_speed, 0.0)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value <= low:
                raise LogFormatError(f"schema.{name}", value, "must be a finite number > 0")
        if self.time is not None and (not isinstance(self.time, str) or not self.time):
            raise LogFormatError("schema.time", self.time, "must be a column name")

    @classmethod
    def from_dict(cls, data: dict, source: str = "schema") -> "LogSchema":
        if not isinstance(data, dict):
            raise LogFormatError(source, type(data).__name__, "must be a schema object "
                                 "(a JSON object with 'signals')")
        if not isinstance(data.get("signals"), dict):
            raise LogFormatError(f"{source}: signals", data.get("signals"),
                                 "must be an object of canonical signal -> column")
        try:
            signals = {key: SignalSpec(**value) if isinstance(value, dict) else SignalSpec(value)
                       for key, value in data["signals"].items()}
            return cls(signals=signals, period=data.get("period"), time=data.get("time"),
                       sampling_tolerance=data.get("sampling_tolerance", 1e-3),
                       unit_checks=data.get("unit_checks", True),
                       plausible_speed=data.get("plausible_speed", 20.0))
        except (KeyError, TypeError) as error:
            raise LogFormatError(source, data, f"is not a log schema ({error})") from None

    @classmethod
    def from_file(cls, path: str | os.PathLike[str]) -> "LogSchema":
        from .bounded import read_text

        path = Path(path)
        text = read_text(path, "schema", name="schema", error=LogFormatError)
        try:
            return cls.from_dict(json.loads(text), str(path))
        except (json.JSONDecodeError, RecursionError) as error:
            raise LogFormatError("schema", str(path), f"could not be read ({error})") from None


@checked(LogFormatError)
def builtin_schema(name: str) -> LogSchema:
    """A schema that ships with cmmsd (``emps``: the EMPS benchmark's .mat files)."""
    path = Path(__file__).parent / "schemas" / f"{name}.json"
    if not path.is_file():
        available = sorted(p.stem for p in path.parent.glob("*.json"))
        raise LogFormatError("schema", name, f"is not a built-in schema ({available})")
    return LogSchema.from_file(path)


MAX_LOG_BYTES = 1 << 30  # a log file is at most 1 GiB (cmmsd.io.bounded.LIMITS["log"])
MAX_ELEMENTS = 50_000_000  # one mapped variable holds at most 5e7 numbers (400 MB)


def check_log_file(path: Path) -> int:
    """Refuse what is not a regular file of a bounded size before any byte is read (a
    device or a FIFO given as a log would be read forever); returns the size [bytes]."""
    from .bounded import check_input_file

    size = check_input_file(path, "log", name="log", error=LogFormatError)
    if size == 0:
        raise LogFormatError("log", str(path), "is empty")
    return size


def _check_elements(path: Path, name: str, shape: tuple[int, ...]) -> None:
    count = int(np.prod(shape, dtype=np.float64)) if shape else 1
    if count > MAX_ELEMENTS:
        raise LogFormatError(f"{path.name}: variable {name}", f"shape {tuple(shape)}",
                             f"holds {count:.3g} numbers, more than the {MAX_ELEMENTS:.0e} a "
                             "log variable may hold (checked before anything is loaded)")


def _read_columns(path: Path, wanted: set[str] | None = None) -> dict[str, np.ndarray]:
    """The file's columns; for MAT and HDF5 only the ``wanted`` variables are read, each
    checked for its size before it is loaded (a small file may declare a huge or
    compressed variable)."""
    suffix = path.suffix.lower()
    check_log_file(path)
    if suffix == ".csv":
        return _read_csv(path)
    if suffix == ".mat":
        import scipy.io

        try:
            listing = scipy.io.whosmat(path)
        except NotImplementedError:  # MAT v7.3 is HDF5
            return _read_hdf5(path, wanted)
        except Exception as error:  # scipy raises many kinds on a foreign file
            raise LogFormatError("log", str(path), f"is not a MAT file "
                                 f"({type(error).__name__}: {error})") from None
        names = [name for name, _, _ in listing if wanted is None or name in wanted]
        for name, shape, kind in listing:
            if name in names:
                if kind not in ("double", "single", "int8", "uint8", "int16", "uint16",
                                "int32", "uint32", "int64", "uint64", "logical"):
                    raise LogFormatError(f"{path.name}: variable {name}", f"a MATLAB {kind}",
                                         "must be a numeric array")
                _check_elements(path, name, shape)
        if not names:
            return {}
        try:
            raw = scipy.io.loadmat(path, variable_names=names)
        except Exception as error:  # a damaged stream after a good header
            raise LogFormatError("log", str(path), f"is a damaged MAT file "
                                 f"({type(error).__name__}: {error})") from None
        return {k: np.asarray(v) for k, v in raw.items() if not k.startswith("__")}
    if suffix in (".h5", ".hdf5"):
        return _read_hdf5(path, wanted)
    raise LogFormatError("log", str(path), "must be .csv, .mat or .h5/.hdf5")


CSV_HEAD_BYTES = 64 << 10  # the header line must end within the first 64 KiB
_IDENTITY = re.compile(rb"# cmmsd log: export ([0-9a-f]{16}), session state ([0-9a-f]{64}|none)")


def log_identity(path: str | os.PathLike[str]) -> dict | None:
    """What the exported logger wrote on a CSV log's first line: ``{"export": the
    export's identity, "session": the session state's SHA-256 or None}``; None for a
    log without that line (another logger, a simulated trial)."""
    path = Path(path)
    if path.suffix.lower() != ".csv":
        return None
    check_log_file(path)
    with open(path, "rb") as handle:
        first = handle.readline(256)
    match = _IDENTITY.match(first)
    if match is None:
        return None
    session = match.group(2).decode()
    return {"export": match.group(1).decode(), "session": None if session == "none" else session}


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    """A CSV log's columns, every cell a number (pyarrow's parser: a 100 MB log in about
    a second, in memory about the size of its numbers). The first 64 KiB are looked at
    first: a NUL byte (a sparse or binary file) or no line break there is refused before
    the rest is read."""
    import csv

    import pyarrow as pa
    import pyarrow.csv as arrow_csv

    with open(path, "rb") as handle:  # a regular file: check_log_file said so
        head = handle.read(CSV_HEAD_BYTES)
    if b"\0" in head:
        raise LogFormatError("log", str(path), f"holds a NUL byte at {head.index(0)}: not a "
                             "CSV text file")
    if b"\n" not in head:
        raise LogFormatError("log", str(path), "has no line break in its first "
                             f"{CSV_HEAD_BYTES >> 10} KiB: not a CSV table")
    # leading lines that begin with '#' are comments (the exported logger's identity
    # line, read by log_identity): the header is the first other line
    lines = head.split(b"\n")
    comments = 0
    while comments < len(lines) - 1 and lines[comments].startswith(b"#"):
        comments += 1
    first = lines[comments].rstrip(b"\r")
    try:
        header = [h.strip() for h in next(csv.reader([first.decode("utf-8")]))]
    except UnicodeDecodeError as error:
        raise LogFormatError("log", str(path), f"is not UTF-8 text ({error.reason} at byte "
                             f"{error.start})") from None
    except (csv.Error, StopIteration) as error:
        raise LogFormatError("log", str(path), f"is not a CSV table ({error})") from None
    duplicates = sorted({h for h in header if header.count(h) > 1})
    if duplicates or not all(header):
        raise LogFormatError("log", str(path), f"has a header with an empty or repeated "
                             f"column name ({duplicates or header})")
    options = arrow_csv.ConvertOptions(column_types={h: pa.float64() for h in header},
                                       null_values=[], quoted_strings_can_be_null=False)
    try:
        table = arrow_csv.read_csv(path, read_options=arrow_csv.ReadOptions(
            column_names=header, skip_rows=1 + comments), convert_options=options)
    except pa.ArrowInvalid as error:
        text = str(error).splitlines()[0][:200]
        what = ("has rows of different lengths" if "columns, got" in text else
                "has a non-numeric cell" if "conversion error" in text else
                "is not a CSV table")
        raise LogFormatError("log", str(path), f"{what} ({text})") from None
    if table.num_rows < 1:
        raise LogFormatError("log", str(path), "has no data rows under its header")
    return {name: table.column(name).to_numpy() for name in header}


def _read_hdf5(path: Path, wanted: set[str] | None = None) -> dict[str, np.ndarray]:
    try:
        import h5py
    except ImportError:  # pragma: no cover - h5py is a dependency
        raise LogFormatError("log", str(path), "needs h5py for HDF5 / MAT v7.3") from None
    try:
        with h5py.File(path, "r") as handle:
            found = {}
            handle.visititems(lambda name, obj: found.__setitem__(name, obj)
                              if isinstance(obj, h5py.Dataset) else None)
            out = {}
            for name, dataset in found.items():
                if wanted is not None and name not in wanted:
                    continue  # never read what the schema does not map
                if dataset.dtype.kind not in "fiub":
                    raise LogFormatError(f"{path.name}: dataset {name}", str(dataset.dtype),
                                         "must be numeric")
                _check_elements(path, name, dataset.shape)
                out[name] = np.asarray(dataset)
            for name in list(found):  # the names, for the missing-column message
                out.setdefault(name, None)
            return out
    except OSError as error:
        raise LogFormatError("log", str(path), f"is not an HDF5 file ({error})") from None
    except (KeyError, RuntimeError, ValueError, TypeError) as error:  # h5py on damage
        raise LogFormatError("log", str(path), f"is a damaged HDF5 file "
                             f"({type(error).__name__}: {str(error)[:200]})") from None


@checked(LogFormatError)
def read_log(path: str | os.PathLike[str], schema: LogSchema) -> Trial:
    """Read one trial log into a :class:`Trial` (measured signals only)."""
    path = Path(path)
    wanted = {spec.name for spec in schema.signals.values()}
    wanted |= {spec.scale_by for spec in schema.signals.values() if spec.scale_by}
    if schema.time is not None:
        wanted.add(schema.time)
    columns = _read_columns(path, wanted)

    def column(spec: SignalSpec, canonical: str) -> np.ndarray:
        if columns.get(spec.name) is None:
            raise LogFormatError(f"{path.name}: column", spec.name,
                                 f"is missing (needed for '{canonical}'); the file has "
                                 f"{sorted(columns)[:20]}")
        raw = np.asarray(columns[spec.name])
        if sum(size > 1 for size in raw.shape) > 1:
            raise LogFormatError(f"{path.name}: column {spec.name}", f"shape {raw.shape}",
                                 "must be one signal (a vector, or an N x 1 / 1 x N matrix); "
                                 "map each column of a matrix on its own")
        if raw.dtype.kind not in "fiub":
            raise LogFormatError(f"{path.name}: column {spec.name}", str(raw.dtype),
                                 "must be numeric")
        values = raw.astype(float).reshape(-1)
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise LogFormatError(f"{path.name}: column {spec.name}", f"NaN or inf at row {bad[0]}",
                                 "must be finite")
        scale = spec.scale
        if spec.scale_by is not None:
            if spec.scale_by not in columns:
                raise LogFormatError(f"{path.name}: column", spec.scale_by,
                                     f"is missing (the scale of '{canonical}')")
            if columns.get(spec.scale_by) is None:
                raise LogFormatError(f"{path.name}: column", spec.scale_by,
                                     f"is missing (the scale of '{canonical}')")
            factor = np.asarray(columns[spec.scale_by], dtype=float).reshape(-1)
            if factor.size != 1 or not math.isfinite(factor[0]) or factor[0] == 0.0:
                raise LogFormatError(f"{path.name}: column {spec.scale_by}", factor.shape,
                                     "must be one finite number other than 0 (a scale)")
            scale *= float(factor[0])
        return values * scale

    signals = {name: column(spec, name) for name, spec in schema.signals.items()}
    lengths = {name: v.size for name, v in signals.items()}
    n = lengths["encoder"]
    for name, length in lengths.items():
        if length != n:
            raise LogFormatError(f"{path.name}: column {schema.signals[name].name}",
                                 f"{length} samples", f"must have as many as the encoder ({n})")
    if n < 2:
        raise LogFormatError(f"{path.name}", f"{n} samples", "must hold at least 2 samples")
    period = schema.period
    if schema.time is not None:
        time = column(SignalSpec(schema.time), "time")
        if time.size != n:
            raise LogFormatError(f"{path.name}: column {schema.time}", f"{time.size} samples",
                                 f"must have as many as the encoder ({n})")
        steps = np.diff(time)
        median = float(np.median(steps))
        if median <= 0 or np.max(np.abs(steps - median)) > schema.sampling_tolerance * median:
            worst = int(np.argmax(np.abs(steps - median)))
            raise LogFormatError(f"{path.name}: column {schema.time}",
                                 f"step {steps[worst]:.6g} s at row {worst}",
                                 f"sampling must be uniform (median step {median:.6g} s, "
                                 f"tolerance {schema.sampling_tolerance:g} relative)")
        if period is None:
            period = median
        elif abs(median - period) > schema.sampling_tolerance * period:
            raise LogFormatError(f"{path.name}: column {schema.time}", f"step {median:.6g} s",
                                 f"does not match the schema's period {period} s")
    accelerometer_names = sorted((k for k in signals if k.startswith("accelerometer_")),
                                 key=lambda k: int(k.split("_")[1]))
    if schema.unit_checks:
        _check_units(path, schema, signals, float(period), accelerometer_names)
    accelerometers = (np.column_stack([signals[k] for k in accelerometer_names])
                      if accelerometer_names else np.empty((n, 0)))
    zeros = np.zeros(n)
    workspace = {k[len("position_"):]: v for k, v in signals.items() if k.startswith("position_")}
    return Trial(period=float(period), reference_position=signals.get("reference", zeros),
                 reference_velocity=zeros, reference_acceleration=zeros,
                 encoder=signals["encoder"], accelerometers=accelerometers,
                 force_measured=signals["force"], workspace_positions=workspace or None)


def _check_units(path: Path, schema: LogSchema, signals: dict[str, np.ndarray], period: float,
                 accelerometer_names: list[str]) -> None:
    """Refuse what is detectably in the wrong units or sign, from the signals' consistency:

    - the encoder's speed beyond ``plausible_speed`` (mm or counts read as m);
    - the reference against the encoder: the encoder follows it, so their excursions must
      agree within a factor 2 (one of them in other units);
    - each accelerometer against the encoder's second derivative, both low-passed far
      below any flexible mode (2 Hz, where the chain moves as one body): their ratio must
      lie within a factor 2 (g read as m/s^2 gives 0.1, a sign error -1);
    - the force against the encoder's acceleration, low-passed the same: positive (a
      force that decelerates the motor when pushing it is a sign error).

    The force's scale cannot be checked without the mass, which is what is learned."""
    import scipy.signal

    encoder = signals["encoder"]
    name = schema.signals["encoder"].name
    n = encoder.size
    speed = np.abs(np.diff(encoder)) / period
    if speed.size and float(np.quantile(speed, 0.999)) > schema.plausible_speed:
        raise LogFormatError(f"{path.name}: column {name}",
                             f"speed {float(np.quantile(speed, 0.999)):.4g} m/s",
                             f"must be below {schema.plausible_speed:g} m/s for a machine axis: "
                             "is it in mm or encoder counts? (set the schema's scale)")
    excursion = float(np.ptp(encoder))
    if "reference" in signals and excursion > 0:
        ratio = float(np.ptp(signals["reference"])) / excursion
        if not 0.5 <= ratio <= 2.0:
            raise LogFormatError(f"{path.name}: column {schema.signals['reference'].name}",
                                 f"{ratio:.4g} times the encoder's excursion",
                                 "must agree with the encoder it is followed by within a "
                                 "factor 2: one of them is in other units")
    cutoff = min(2.0, 0.1 / period)
    if n < 200 or excursion == 0:
        return
    sos = scipy.signal.butter(2, cutoff, fs=1.0 / period, output="sos")
    smooth = scipy.signal.sosfiltfilt(sos, encoder)
    acceleration = np.gradient(np.gradient(smooth, period), period)
    edge = min(n // 10, int(round(0.1 / period)))  # padding keeps the filters' edges mild
    core = slice(edge, n - edge)
    energy = float(acceleration[core] @ acceleration[core])
    if energy <= 0 or np.sqrt(energy / max(n - 2 * edge, 1)) < 1e-3:
        return  # too little motion to tell

    def ratio(signal: np.ndarray) -> float:
        low = scipy.signal.sosfiltfilt(sos, signal)
        low = low - np.mean(low[core])
        return float(low[core] @ acceleration[core] / energy)

    for canonical in accelerometer_names:
        gain = ratio(signals[canonical])
        if not 0.5 <= gain <= 2.0:
            hint = " (sign)" if gain < 0 else (" (g, not m/s^2?)" if 0.05 < gain < 0.2 else "")
            raise LogFormatError(f"{path.name}: column {schema.signals[canonical].name}",
                                 f"{gain:.4g} times the encoder's acceleration below {cutoff:g} Hz",
                                 f"must be within a factor 2 of it: wrong units or sign{hint}")
    if ratio(signals["force"]) <= 0:
        raise LogFormatError(f"{path.name}: column {schema.signals['force'].name}",
                             "opposes the encoder's acceleration", "must push the way the motor "
                             "accelerates: a sign error (set a negative scale)")


@checked(LogFormatError)
def write_log_csv(path: str | os.PathLike[str], trial: Trial) -> Path:
    """Export a trial (simulated or read) as CSV in the canonical columns, atomically."""
    from .atomic import atomic_path

    others = trial.workspace_positions or {}
    header = ["t", "encoder", "force", "reference"] + [
        f"accelerometer_{i + 2}" for i in range(trial.accelerometers.shape[1])] + [
        f"position_{name}" for name in others]
    data = np.column_stack((trial.time, trial.encoder, trial.force_measured,
                            trial.reference_position, trial.accelerometers,
                            *[np.asarray(v, dtype=float) for v in others.values()]))
    with atomic_path(path) as temporary:
        np.savetxt(temporary, data, delimiter=",", header=",".join(header), comments="",
                   fmt="%.17g")
    return Path(path)


CANONICAL_CSV = LogSchema(signals={"encoder": SignalSpec("encoder"), "force": SignalSpec("force"),
                                   "reference": SignalSpec("reference")}, time="t")
