"""Software in the loop: the generated C code compiled with the system's C compiler,
loaded through cffi, and driven sample by sample against the simulator's exact plant
(:class:`cmmsd.sim.stepper.PlantStepper`), with the simulator's sensors, friction and
noise streams.

This is an edge (it runs a compiler and loads a shared library): the numerical core
never imports it. It needs ``cffi`` (``pip install 'cmmsd[sil]'``) and a C99 compiler
(``cc``, or ``$CC``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import shlex
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import CmmsdError, MissingDependencyError
from ..sim.stepper import PlantStepper
from ..sim.trial import Trial
from .c_code import HEADER, SOURCE, cffi_declarations, log_row_capacity
from .spec import ExportError

# what a controls engineer compiles drive code with: any warning is an error
STRICT_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2")


class CompilerError(CmmsdError):
    """The C compiler refused the generated code, or is missing."""


def find_compiler() -> str | None:
    """``$CC`` if set, else ``cc``, ``gcc`` or ``clang`` on the PATH; None if none."""
    configured = os.environ.get("CC")
    if configured:
        return configured
    for name in ("cc", "gcc", "clang"):
        if shutil.which(name):
            return name
    return None


def compile_c(folder: str | os.PathLike[str], output: str | os.PathLike[str], *,
              precision: str = "double", shared: bool = True,
              flags: tuple[str, ...] = STRICT_FLAGS) -> Path:
    """Compile the exported ``cmmsd_controller.c`` in ``folder`` into ``output``: a
    shared library (``shared``) or an object file."""
    compiler = find_compiler()
    if compiler is None:
        raise CompilerError("no C compiler found (set CC, or install cc/gcc/clang)")
    source = Path(folder) / SOURCE
    if not source.is_file():
        raise ExportError("folder", str(folder), f"holds no {SOURCE}: export C code into it")
    real = "float" if precision == "float" else "double"
    command = [*shlex.split(compiler), *flags, f"-DCMMSD_REAL={real}", "-I", str(folder)]
    command += ["-fPIC", "-shared", "-o", str(output), str(source), "-lm"] if shared else \
        ["-c", "-o", str(output), str(source)]
    result = subprocess.run(command, capture_output=True, text=True, check=False)
    if result.returncode != 0:
        raise CompilerError(f"{shlex.join(command)} failed:\n{result.stderr.strip()}")
    return Path(output)


@dataclass
class CompiledController:
    """The generated code of an export folder, compiled and loaded in this process
    (``ffi``, ``lib`` from cffi); ``document`` is the folder's ``export.json``."""

    folder: Path
    document: dict
    precision: str
    ffi: object
    lib: object

    @classmethod
    def build(cls, folder: str | os.PathLike[str],
              precision: str | None = None) -> "CompiledController":
        """Compile the C code exported into ``folder`` (as ``precision``, default the
        export's) and load it."""
        import json

        try:
            import cffi
        except ImportError:
            raise MissingDependencyError("software in the loop", "cffi", "cmmsd[sil]") from None
        folder = Path(folder)
        if not (folder / HEADER).is_file() or not (folder / "export.json").is_file():
            raise ExportError("folder", str(folder), f"holds no C export ({HEADER}, "
                              "export.json): run cmmsd export --target c")
        document = json.loads((folder / "export.json").read_text(encoding="utf-8"))
        precision = precision or document["precision"]
        ffi = cffi.FFI()
        ffi.cdef(cffi_declarations((folder / HEADER).read_text(encoding="utf-8"), precision))
        build = Path(tempfile.mkdtemp(prefix="cmmsd-sil-"))
        try:
            library = compile_c(folder, build / f"libcmmsd_controller_{precision}.so",
                                precision=precision)
            lib = ffi.dlopen(str(library))
        finally:
            shutil.rmtree(build, ignore_errors=True)  # a loaded library stays mapped
        return cls(folder, document, precision, ffi, lib)

    @property
    def n_masses(self) -> int:
        return int(self.document["n_masses"])

    @property
    def segments(self) -> np.ndarray:
        """The exported move's segment table (the plant starts at its start)."""
        return np.array(self.document["move"]["segments"]["rows"], dtype=float)


def run_in_the_loop(compiled: CompiledController, plant: PlantStepper, *,
                    controller: str = "af", log: str | os.PathLike[str] | None = None,
                    encoder_dropout: np.ndarray | None = None,
                    parameter_block: bytes | None = None) -> Trial:
    """One trial of the compiled controller on ``plant``: at every sample the generated
    move clock gives the reference of ``t_k``, the plant's sensors are read, the
    generated step computes the force and the plant advances with it. ``controller``:
    "af" or a cascade's name (``pi-vff``). ``log``: write the trial's CSV with the
    generated logger (atomically), as a machine would. ``encoder_dropout``: where True,
    the controller is given a NaN encoder reading (as ``simulate(encoder_dropout=)``).
    The controller's supervision status is ``Trial.metrics["supervision"]``.
    ``parameter_block``: run with the parameters loaded from this block
    (:mod:`cmmsd.export.parameter_block`) by the generated loader, as a drive loads a
    new controller without being rebuilt, instead of the exported constants."""
    ffi, lib = compiled.ffi, compiled.lib
    n = compiled.n_masses
    if plant.n != n:
        raise ExportError("plant", f"{plant.n} masses", f"must have the exported {n}")
    reference = ffi.new("cmmsd_reference *")
    clock = ffi.new("cmmsd_move_clock *")
    accelerometers = ffi.new("cmmsd_real[]", max(n - 1, 1))
    if controller == "af":
        state = ffi.new("cmmsd_af_state *")
        params = ffi.addressof(lib, "CMMSD_AF_LEARNED") if parameter_block is None else \
            load_parameter_block(compiled, parameter_block, "af")

        def init(encoder: float, position: float) -> int:
            return lib.cmmsd_af_init(state, params, encoder, position)

        def step(encoder: float) -> float:
            return lib.cmmsd_af_step(state, params, reference, encoder, accelerometers)
    else:
        names = [c["name"] for c in compiled.document["cascades"]]
        if controller not in names:
            raise ExportError("controller", controller,
                              f"must be 'af' or an exported cascade {names}")
        state = ffi.new("cmmsd_cascade_state *")
        params = ffi.addressof(lib, "CMMSD_CASCADE_" + controller.replace("-", "_").upper()) \
            if parameter_block is None else load_parameter_block(compiled, parameter_block,
                                                                 "cascade")

        def init(encoder: float, position: float) -> int:
            return lib.cmmsd_cascade_init(state, params, encoder, position)

        def step(encoder: float) -> float:
            return lib.cmmsd_cascade_step(state, params, reference, encoder)
    capacity = log_row_capacity(n)
    row = ffi.new("char[]", capacity)
    lines: list[bytes] = []
    if log is not None:
        header = ffi.new("char[]", 512)
        if lib.cmmsd_log_header(header, 512) < 0:
            raise ExportError("log header", "", "did not fit its buffer")
        lines.append(ffi.string(header))
    dropout = np.zeros(plant.n_samples, dtype=bool) if encoder_dropout is None else \
        np.asarray(encoder_dropout, dtype=bool)
    if dropout.shape != (plant.n_samples,):
        raise ExportError("encoder_dropout", dropout.shape, f"must be ({plant.n_samples},)")
    lib.cmmsd_move_clock_start(clock)
    for k in range(plant.n_samples):
        lib.cmmsd_move_clock_next(clock, reference)
        measured = plant.measure()
        encoder = math.nan if dropout[k] else measured.encoder
        for i in range(n - 1):
            accelerometers[i] = measured.accelerometers[i]
        if k == 0:
            init(encoder, reference.position)
        command = step(encoder)
        plant.apply(command, (reference.position, reference.velocity, reference.acceleration))
        if log is not None:
            length = lib.cmmsd_log_row(row, capacity, k, encoder,
                                       float(plant.force_measured[k]), reference.position,
                                       accelerometers)
            if length < 0:
                raise ExportError("log row", k, "did not fit CMMSD_LOG_ROW_CAPACITY")
            lines.append(ffi.buffer(row, length)[:])
    if log is not None:
        from ..io.atomic import atomic_path

        with atomic_path(log) as temporary:
            temporary.write_bytes(b"".join(lines))
    trial = plant.trial()
    metrics = dict(trial.metrics or {})
    metrics["supervision"] = float(state.status)
    return dataclasses.replace(trial, metrics=metrics)


def load_parameter_block(compiled: CompiledController, block: bytes, kind: str,
                         task_period: float | None = None):
    """A parameter struct (cffi) filled by the generated loader from ``block``;
    :class:`ExportError` with the loader's code when it refuses the block."""
    from .parameter_block import ERRORS

    ffi, lib = compiled.ffi, compiled.lib
    params = ffi.new(f"cmmsd_{kind}_params *")
    period = float(compiled.document["period"]) if task_period is None else task_period
    load = lib.cmmsd_af_params_load if kind == "af" else lib.cmmsd_cascade_params_load
    code = load(ffi.from_buffer("unsigned char[]", block), len(block), period, params)
    if code != 0:
        raise ExportError("parameter_block", f"error {code} ({ERRORS.get(code, '?')})",
                          "must pass the generated loader's checks")
    return params


def relative_deviation(a: np.ndarray, b: np.ndarray) -> float:
    """``max |a - b| / max |b|`` (0 when both are 0)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    scale = float(np.max(np.abs(b))) if b.size else 0.0
    difference = float(np.max(np.abs(a - b))) if a.size else 0.0
    return difference / scale if scale > 0 else difference
