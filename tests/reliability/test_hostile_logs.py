"""Hostile and careless log files: refused in under a second with bounded memory, with
an error that names the file, the variable and what is allowed; never read whole first,
never silently reshaped."""

import json
import os
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from cmmsd.io import LogFormatError, LogSchema, read_log
from cmmsd.io import logs as log_module
from cmmsd.sessions import SessionError, SessionSettings, ingest, open_session

SCHEMA = LogSchema.from_dict({"period": 1e-3, "signals": {"encoder": "x", "force": "u"},
                              "unit_checks": False})


def refused_quickly(path, schema=SCHEMA, match=None):
    start = time.perf_counter()
    with pytest.raises(LogFormatError) as caught:
        read_log(path, schema)
    assert time.perf_counter() - start < 1.0  # refused before anything large is read
    if match:
        assert match in str(caught.value)
    return str(caught.value)


def test_special_files_are_refused_before_a_byte_is_read(tmp_path):
    fifo = tmp_path / "log.csv"
    os.mkfifo(fifo)  # reading it would block forever
    assert "not a regular file" in refused_quickly(fifo)
    assert "not a regular file" in refused_quickly(tmp_path)
    if os.path.exists("/dev/zero"):
        assert "not a regular file" in refused_quickly("/dev/zero")
    # the session hashes a log before it reads it: the same check comes first there
    session = open_session(tmp_path / "s", SessionSettings())
    with pytest.raises(LogFormatError, match="not a regular file"):
        ingest(session, fifo)


def test_an_unused_huge_hdf5_dataset_is_never_read(tmp_path):
    import h5py

    path = tmp_path / "log.h5"
    with h5py.File(path, "w") as handle:
        handle["x"] = np.linspace(0, 1e-3, 100)
        handle["u"] = np.zeros(100)
        handle.create_dataset("huge", shape=(2**31,), dtype="f8")  # 16 GiB, never written
    assert path.stat().st_size < 1_000_000
    # in a fresh process, to measure its peak memory
    code = textwrap.dedent(f"""
        import resource, json
        from cmmsd.io import LogSchema, read_log
        schema = LogSchema.from_dict(json.loads({json.dumps(json.dumps(
            {"period": 1e-3, "signals": {"encoder": "x", "force": "u"},
             "unit_checks": False}))}))
        trial = read_log({str(path)!r}, schema)
        print(trial.encoder.size, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    samples, peak_kib = map(int, out.stdout.split())
    assert samples == 100
    # the interpreter with numpy, scipy, h5py (and numba compiling its kernels on a fresh
    # clone: 0.61 GB measured there), not the 16 GiB a read of every dataset would take
    assert peak_kib < 2_000_000


def test_a_mapped_variable_too_large_is_refused_before_it_is_loaded(tmp_path, monkeypatch):
    import h5py
    import scipy.io

    monkeypatch.setattr(log_module, "MAX_ELEMENTS", 1000)
    h5 = tmp_path / "big.h5"
    with h5py.File(h5, "w") as handle:
        handle.create_dataset("x", shape=(10**9,), dtype="f8")  # declared, never written
        handle["u"] = np.zeros(10)
    assert "more than the" in refused_quickly(h5)
    # a compressed MAT variable that decompresses far beyond its file: the header says so
    mat = tmp_path / "bomb.mat"
    scipy.io.savemat(mat, {"x": np.zeros(200_000), "u": np.zeros(200_000)},
                     do_compression=True)
    assert mat.stat().st_size < 10_000
    assert "variable x" in refused_quickly(mat, match="more than the")


def test_wrong_shapes_and_kinds_are_refused_with_the_shape_named(tmp_path):
    import h5py
    import scipy.io

    mat = tmp_path / "matrix.mat"
    scipy.io.savemat(mat, {"x": np.zeros((100, 3)), "u": np.zeros(100)})
    assert "shape (100, 3)" in refused_quickly(mat)
    h5 = tmp_path / "matrix.h5"  # MAT v7.3 is HDF5: the same refusal
    with h5py.File(h5, "w") as handle:
        handle["x"] = np.zeros((3, 100))
        handle["u"] = np.zeros(100)
    assert "shape (3, 100)" in refused_quickly(h5)
    text = tmp_path / "text.mat"
    scipy.io.savemat(text, {"x": "a text variable", "u": np.zeros(100)})
    assert "must be a numeric array" in refused_quickly(text)
    cells = tmp_path / "cells.mat"
    scipy.io.savemat(cells, {"x": np.array([np.zeros(3), "a"], dtype=object), "u": np.zeros(2)})
    assert "must be a numeric array" in refused_quickly(cells)


@pytest.mark.parametrize("content", [b"x,u\n\xff\xfe,1\n", b"\x00\x01\x02garbage",
                                     b"x,u\n1,2\n3\n", b"x,u\n1,nan-ish\n"])
def test_damaged_csv_is_a_typed_error(tmp_path, content):
    path = tmp_path / "log.csv"
    path.write_bytes(content)
    refused_quickly(path)


@pytest.mark.parametrize("scale", [0.0, float("nan"), float("inf"), "2"])
def test_a_schema_scale_must_be_finite_and_not_zero(scale):
    with pytest.raises(LogFormatError, match="scale"):
        LogSchema.from_dict({"period": 1e-3, "signals": {"encoder": {"name": "x", "scale": scale},
                                                          "force": "u"}})


@pytest.mark.parametrize("field, value", [("prior_masses", (-100.0,)), ("prior_masses", (0.0,)),
                                          ("prior_masses", (float("nan"),)),
                                          ("prior_std", 0.0), ("measurement_std", -1.0),
                                          ("change_budget", 0.0)])
def test_settings_that_would_learn_nothing_are_refused(tmp_path, field, value):
    with pytest.raises(SessionError, match=field):
        SessionSettings(**{field: value})
    assert not (tmp_path / "s").exists()


@pytest.mark.filterwarnings("ignore:Mean of empty slice", "ignore:invalid value encountered")
def test_a_log_that_teaches_nothing_is_not_recorded_as_ingested(tmp_path):
    schema = tmp_path / "still.json"
    schema.write_text(json.dumps({"period": 1e-3, "signals": {"encoder": "x", "force": "u"},
                                  "unit_checks": False}))
    log = tmp_path / "still.csv"  # the axis never moves: no equation survives the gating
    log.write_text("x,u\n" + "".join("0,0\n" for _ in range(2000)))
    session = open_session(tmp_path / "s", SessionSettings(log_schema=str(schema)))
    with pytest.raises(SessionError, match="not recorded as ingested"):
        ingest(session, log)
    assert session.history == []
    assert not (tmp_path / "s").exists()  # a session whose first log failed leaves nothing


def test_a_killed_writers_leftovers_are_tidied_and_stale_parameters_rewritten(tmp_path):
    from ..integration.test_sessions import section_v_log, two_mass_schema

    schema = two_mass_schema(tmp_path, unit_checks=False)
    settings = SessionSettings(log_schema=schema, n_masses=2, prior_masses=(100.0, 10.0),
                               prior_std=100.0, measurement_std=5.0)
    folder = tmp_path / "s"
    session = open_session(folder, settings)
    ingest(session, section_v_log(tmp_path, "a.csv", 1))
    from cmmsd.sessions import write_parameters

    write_parameters(session)
    # a writer killed after its state was saved, before parameters.json, mid-write
    ingest(session, section_v_log(tmp_path, "b.csv", 2))
    (folder / ".parameters.json.abc123.tmp").write_text("half")
    reopened = open_session(folder)
    assert not list(folder.glob(".*.tmp"))
    assert any("parameters.json did not belong" in w for w in reopened.warnings)
    written = json.loads((folder / "parameters.json").read_text())
    assert written["state_sha256"] == reopened.seen
    assert len(written["logs"]) == 2
