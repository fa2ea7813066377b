"""Every path argument of every command, given a FIFO, /dev/zero, a device, a 16 GiB
sparse file or a file that would decompress to 4x a limit, is refused with a typed
error in under a second and with under 300 MB of memory (issue 27, item 1).

The cases run in one child process (``fuzzing.run_cases``: its imports paid once,
outside the timing): each case's time is measured around ``cmmsd.cli.main``, its memory
as the growth of the process's peak resident size (``resource``); an alarm ends a case
that hangs."""

from __future__ import annotations

import gzip
import json
import os
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from cmmsd.io.export_files import log_schema_document
from cmmsd.io.logs import MAX_ELEMENTS

from ..integration.test_export_sessions import S, make_log
from .fuzzing import run_cases

SECONDS = 1.0
# what each refusal says: the stat names the file's kind before anything is opened
EXPECTED = {"fifo": "is a FIFO", "zero": "is a device", "device": "is a device",
            "sparse 16 GiB": "16 GiB"}
PEAK_MB = 300.0
BOMB_ELEMENTS = 4 * MAX_ELEMENTS  # 1.6 GB of doubles once decompressed



def _mat_bomb(path: Path, name: str, elements: int) -> None:
    """A MAT v5 file with one compressed double vector of ``elements`` zeros (written as
    a zlib stream in chunks: the file is about 1 MB for 1.6 GB of data)."""
    data_bytes = 8 * elements
    name_bytes = name.encode()
    padded = name_bytes + b"\0" * (-len(name_bytes) % 8)
    body = (struct.pack("<II", 6, 8) + struct.pack("<II", 6, 0)  # array flags: double
            + struct.pack("<II", 5, 8) + struct.pack("<ii", elements, 1)  # dimensions
            + struct.pack("<II", 1, len(name_bytes)) + padded  # name (miINT8)
            + struct.pack("<II", 9, data_bytes))  # the real part (miDOUBLE)
    matrix = struct.pack("<II", 14, len(body) + data_bytes) + body
    compressor = zlib.compressobj(1)
    chunks = [compressor.compress(matrix)]
    zeros = bytes(64 << 20)
    left = data_bytes
    while left:
        step = min(left, len(zeros))
        chunks.append(compressor.compress(zeros[:step]))
        left -= step
    chunks.append(compressor.flush())
    stream = b"".join(chunks)
    header = b"MATLAB 5.0 MAT-file, cmmsd test bomb".ljust(116) + b"\0" * 8 + \
        struct.pack("<H", 0x0100) + b"IM"
    path.write_bytes(header + struct.pack("<II", 15, len(stream)) + stream)


def _h5_bomb(path: Path, name: str, elements: int) -> None:
    import h5py

    with h5py.File(path, "w") as handle:  # chunks never written: a small file
        handle.create_dataset(name, shape=(elements,), dtype="f8", chunks=(1 << 20,),
                              compression="gzip", fillvalue=0.0)


@pytest.fixture(scope="module")
def hostile(tmp_path_factory):
    """For each file suffix a command reads, the five hostile files, and the good
    inputs that the other arguments of a command need."""
    root = tmp_path_factory.mktemp("bounded")
    good = {"log": make_log(root / "good.csv", (200.0, 40.0), 1)}
    good["schema"] = root / "schema.json"
    good["schema"].write_text(json.dumps(log_schema_document(2, S.period)))
    files: dict[str, dict[str, Path]] = {}
    for suffix in (".csv", ".mat", ".h5", ".json", ".toml"):
        kinds = {}
        fifo = root / f"fifo{suffix}"
        os.mkfifo(fifo)
        kinds["fifo"] = fifo
        for kind, device in (("zero", "/dev/zero"), ("device", "/dev/null")):
            link = root / f"{kind}{suffix}"
            link.symlink_to(device)
            kinds[kind] = link
        sparse = root / f"sparse{suffix}"
        with open(sparse, "wb") as handle:
            handle.truncate(16 << 30)
        kinds["sparse 16 GiB"] = sparse
        bomb = root / f"bomb{suffix}"
        if suffix == ".mat":
            _mat_bomb(bomb, "encoder", BOMB_ELEMENTS)
        elif suffix == ".h5":
            _h5_bomb(bomb, "encoder", BOMB_ELEMENTS)
        else:  # text formats: 4x the kind's limit of zeros, gzipped
            from cmmsd.io.bounded import LIMITS

            size = 4 * LIMITS["log" if suffix == ".csv" else "scenario" if suffix == ".toml"
                              else "schema"]
            with gzip.open(bomb, "wb", compresslevel=1) as handle:
                zeros = bytes(min(size, 64 << 20))
                for _ in range(size // len(zeros)):
                    handle.write(zeros)
        kinds["compressed 4x"] = bomb
        files[suffix] = kinds
    return root, good, files


def _cases(root: Path, good: dict, files: dict) -> list[tuple[str, str, list[str]]]:
    """(path argument, hostile kind, argv) for every command's path argument."""
    schema, log = str(good["schema"]), str(good["log"])
    learn = ["--masses", "2", "--prior-masses", "100", "10", "--stiffness", "95000",
             "--damping", "80", "--a-max", "4"]
    arguments = {
        "learn LOG (.csv)": (".csv", lambda p, o: ["learn", o, p, "--schema", schema, *learn]),
        "learn LOG (.mat)": (".mat", lambda p, o: ["learn", o, p, "--schema", schema, *learn]),
        "learn LOG (.h5)": (".h5", lambda p, o: ["learn", o, p, "--schema", schema, *learn]),
        "learn --schema": (".json", lambda p, o: ["learn", o, log, "--schema", p, *learn]),
        "learn --settings": (".toml", lambda p, o: ["learn", o, log, "--settings", p]),
        "resonance LOG (.csv)": (".csv", lambda p, o: ["resonance", p, "--out", o]),
        "resonance LOG (.mat)": (".mat", lambda p, o: ["resonance", p, "--out", o,
                                                       "--column", "encoder", "--period",
                                                       "0.001"]),
        "resonance --schema": (".json", lambda p, o: ["resonance", log, "--schema", p,
                                                      "--out", o]),
        "calibrate FILE (.csv)": (".csv", lambda p, o: ["calibrate", p, "--out", o]),
        "calibrate FILE (.h5)": (".h5", lambda p, o: ["calibrate", p, "--out", o,
                                                      "--column", "encoder", "--period",
                                                      "0.001"]),
        "export SOURCE": (".toml", lambda p, o: ["export", p, "--target", "c", "--out", o]),
        "export --shaper": (".toml", lambda p, o: ["export", "paper-axis", "--target", "c",
                                                   "--out", o, "--shaper", p]),
        "sweep SPEC": (".toml", lambda p, o: ["sweep", p, "--out", o]),
        "simulate --scenario": (".toml", lambda p, o: ["simulate", "--scenario", p,
                                                       "--out", o]),
        "reproduce --scenario": (".toml", lambda p, o: ["reproduce", "--scenario", p,
                                                        "--out", o]),
        "scenario check": (".toml", lambda p, o: ["scenario", "check", p]),
        "session show (its state.json)": (".json", None),
        "learn SESSION (its state.json)": (".json", None),
        "export SESSION (its state.json)": (".json", None),
    }
    cases = []
    for label, (suffix, build) in arguments.items():
        for kind, path in files[suffix].items():
            out = str(root / "out" / f"{label}-{kind}".replace(" ", "_").replace("/", "_"))
            if build is None:  # a session folder whose state.json is the hostile file
                folder = root / "sessions" / f"{label}-{kind}".replace(" ", "_")
                folder.mkdir(parents=True)
                (folder / "state.json").symlink_to(path)
                command = label.split()[0]
                argv = {"session": ["session", "show", str(folder)],
                        "learn": ["learn", str(folder), log],
                        "export": ["export", str(folder), "--target", "c", "--out", out,
                                   "--distance", "0.9", "--v-max", "2",
                                   "--force-limit", "800"]}[command]
            else:
                argv = build(str(path), out)
            cases.append((label, kind, argv))
    return cases


PATH_ARGUMENTS = ("learn LOG (.csv)", "learn LOG (.mat)", "learn LOG (.h5)", "learn --schema",
                  "learn --settings", "resonance LOG (.csv)", "resonance LOG (.mat)",
                  "resonance --schema", "calibrate FILE (.csv)", "calibrate FILE (.h5)",
                  "export SOURCE", "export --shaper", "sweep SPEC", "simulate --scenario",
                  "reproduce --scenario", "scenario check", "session show (its state.json)",
                  "learn SESSION (its state.json)", "export SESSION (its state.json)")


@pytest.fixture(scope="module")
def outcomes(hostile):
    """Every case run once, in one child process: ``{path argument: [(kind, result)]}``."""
    root, good, files = hostile
    cases = _cases(root, good, files)
    assert sorted({label for label, _, _ in cases}) == sorted(PATH_ARGUMENTS)
    # each case once with a path that does not exist first, unmeasured: what is timed
    # is the refusal, not the first import of the command's modules
    missing = str(root / "does-not-exist")
    hostile_paths = {str(p) for k in files.values() for p in k.values()}
    warm_up = [[missing if a in hostile_paths else a for a in argv] for _, _, argv in cases]
    results = run_cases([argv for _, _, argv in cases], root, 20.0, warm_up)
    assert len(results) == len(cases), results[-1]["stderr"]
    grouped: dict[str, list] = {}
    for (label, kind, _), result in zip(cases, results):
        grouped.setdefault(label, []).append((kind, result))
    return grouped


@pytest.mark.parametrize("argument", PATH_ARGUMENTS)
def test_a_path_argument_refuses_hostile_files_at_once(outcomes, argument):
    """A FIFO, /dev/zero, /dev/null, a 16 GiB sparse file and a file that decompresses
    to 4x its limit: each a typed error naming what it is, under a second, under 300 MB."""
    failures = []
    for kind, result in outcomes[argument]:
        problems = []
        if result["code"] != 2:
            problems.append(f"exit {result['code']}")
        if "Traceback" in result["stderr"] or "cmmsd: error:" not in result["stderr"]:
            problems.append("no typed error")
        said = EXPECTED.get(kind)
        if said and said not in result["stderr"]:  # refused for what it is, at the stat
            problems.append(f"not said to be {said!r}")
        if result["seconds"] >= SECONDS:
            problems.append(f"{result['seconds']:.2f} s")
        if result["grown_mb"] >= PEAK_MB:
            problems.append(f"{result['grown_mb']:.0f} MB")
        if problems:
            failures.append(f"given {kind}: {', '.join(problems)}: "
                            f"{result['stderr'].strip()[-200:]}")
    assert len(outcomes[argument]) == 5
    assert not failures, "\n".join(failures)


def test_an_hdf5_log_with_an_unused_16_gib_dataset_is_read_without_touching_it(tmp_path):
    import time

    import h5py

    from cmmsd.io.logs import read_log
    from cmmsd.io.logs import LogSchema

    columns = np.genfromtxt(make_log(tmp_path / "a.csv", (200.0, 40.0), 2), delimiter=",",
                            names=True)
    path = tmp_path / "log.h5"
    with h5py.File(path, "w") as handle:
        for name in columns.dtype.names:
            handle[name] = columns[name]
        handle.create_dataset("unused", shape=(2 << 30,), dtype="f8", chunks=(1 << 20,),
                              compression="gzip", fillvalue=0.0)  # 16 GiB, never written
    schema = LogSchema.from_dict(log_schema_document(2, S.period), "schema")
    started = time.perf_counter()
    trial = read_log(path, schema)
    assert time.perf_counter() - started < 2.0
    assert trial.encoder.size == columns.size


def test_the_documented_limits_are_the_ones_in_force():
    from cmmsd.io.bounded import limits_table

    page = (Path(__file__).parents[2] / "docs" / "limits.md").read_text()
    assert limits_table() in page
