"""Folders confined and states checked field by field (issue 27, items 4 and 5): no
write or removal leaves its folder through a symbolic link or a crafted manifest, a
lock note never follows a planted link, every crafted state field gives a typed error
naming it, a session is read without writing, and sweep workers die with their parent."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from cmmsd.errors import CmmsdError
from cmmsd.io.confined import ConfinementError, listed_files, plain_name
from cmmsd.io.locking import LOCK, OWNER, _owner, exclusive
from cmmsd.io.outputs import MANIFEST, output_folder


def _sweep():
    from cmmsd.io.catalog import robustness_sweep
    from cmmsd.sweep import parse_sweep

    return parse_sweep(robustness_sweep(quick=True))


def test_a_symlinked_points_folder_is_refused_and_the_outside_untouched(tmp_path):
    from cmmsd.sweep.store import ResultStore

    outside = tmp_path / "outside"
    outside.mkdir()
    victim = outside / "part-000000000-1-0123456789abcdef.parquet"
    victim.write_text("a user's file")
    out = tmp_path / "sweep"
    out.mkdir()
    (out / "points").symlink_to(outside)
    with pytest.raises(ConfinementError, match="not a symbolic link"):
        ResultStore(out, _sweep())
    assert sorted(p.name for p in outside.iterdir()) == [victim.name]
    assert victim.read_text() == "a user's file"


def test_only_files_cmmsd_wrote_are_read_or_quarantined(tmp_path):
    from cmmsd.sweep.store import ResultStore

    store = ResultStore(tmp_path / "sweep", _sweep())
    mine = store.parts / "part-000000000-1-0123456789abcdef.parquet"
    mine.write_text("damaged")  # cmmsd's name, damaged: quarantined
    users = store.parts / "part-notes.parquet"
    users.write_text("the user's notes")  # not a name cmmsd writes: left alone
    assert store.done() == set()
    assert (store.parts / "quarantine" / mine.name).exists()
    assert users.read_text() == "the user's notes"
    (store.parts / "quarantine").rename(tmp_path / "elsewhere")
    (store.parts / "quarantine").symlink_to(tmp_path / "elsewhere")
    mine.write_text("damaged again")
    with pytest.raises(ConfinementError):
        store.done()
    assert mine.exists()  # not moved through the link


@pytest.mark.parametrize("files", ["abc", ["../outside.txt"], [1], ["a/b"], {"a": 1},
                                   [".."]])
def test_a_crafted_manifest_cannot_remove_a_file_the_command_did_not_write(tmp_path, files):
    folder = tmp_path / "out"
    folder.mkdir()
    (tmp_path / "outside.txt").write_text("keep")
    for name in ("a", "b", "c"):
        (folder / name).write_text(name)
    (folder / MANIFEST).write_text(json.dumps({"kind": "other", "files": files}))
    with pytest.raises(ConfinementError):
        with output_folder(folder, "reproduce", force=True):
            pass
    assert sorted(p.name for p in folder.iterdir() if not p.name.startswith(".")) == \
        ["a", "b", "c"]
    assert (tmp_path / "outside.txt").read_text() == "keep"


def test_force_removes_only_listed_plain_files_never_a_folder_or_a_link_target(tmp_path):
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / "old.png").write_text("x")
    (folder / "sub").mkdir()
    target = tmp_path / "target.txt"
    target.write_text("keep")
    (folder / "link").symlink_to(target)
    (folder / MANIFEST).write_text(json.dumps({"kind": "other",
                                               "files": ["old.png", "sub", "link"]}))
    with output_folder(folder, "reproduce", force=True):
        pass
    assert not (folder / "old.png").exists() and (folder / "sub").is_dir()
    assert not (folder / "link").exists() and target.read_text() == "keep"


def test_plain_names():
    assert plain_name("report.md") and not plain_name("../x") and not plain_name("")
    assert not plain_name("a/b") and not plain_name(".") and not plain_name(3)
    assert listed_files(["a", "b"], "files") == ["a", "b"]


def test_the_lock_never_follows_a_planted_link(tmp_path):
    """Links planted at the lock's name and at an earlier cmmsd's owner note are
    removed, never followed, and the lock and its note are gone after the hold."""
    folder = tmp_path / "f"
    folder.mkdir()
    outside = tmp_path / "precious.txt"
    outside.write_text("precious")
    (folder / f"{OWNER}.{os.getpid()}").symlink_to(outside)
    (folder / OWNER).symlink_to(outside)
    (folder / LOCK).symlink_to(outside)
    with exclusive(folder, "test"):
        assert not (folder / LOCK).is_symlink()
        assert json.loads((folder / LOCK).read_text())["pid"] == os.getpid()
    assert outside.read_text() == "precious"
    assert sorted(p.name for p in folder.iterdir()) == []


def test_reading_the_lock_note_does_not_hang_on_a_fifo(tmp_path):
    folder = tmp_path / "f"
    folder.mkdir()
    os.mkfifo(folder / LOCK)
    started = time.monotonic()
    assert "no note" in _owner(folder, patience=0.2)
    assert time.monotonic() - started < 2.0
    with pytest.raises(CmmsdError, match="is not a regular file"):
        with exclusive(folder, "test"):
            pass


@pytest.fixture(scope="module")
def session_folder(tmp_path_factory):
    from cmmsd.sessions import ingest, open_session, write_parameters

    from ..integration.test_sessions import section_v_log, section_v_settings

    root = tmp_path_factory.mktemp("state")
    session = open_session(root / "s", section_v_settings(root))
    ingest(session, section_v_log(root, "a.csv", 1))
    write_parameters(session)
    return root / "s"


def _set(path, value):
    def change(payload):
        *parents, last = path
        node = payload
        for key in parents:
            node = node[key]
        if value is KeyError:
            del node[last]
        else:
            node[last] = value
    return change


CRAFTED = [
    (("history", 0, "sha256"), KeyError, "history[0].sha256"),
    (("history", 0, "period"), "fast", "history[0].period"),
    (("history", 0, "parameters"), [1, 2], "history[0].parameters"),
    (("history",), "none", "history"),
    (("history", 0), 7, "history[0]"),
    (("mean",), "x", "mean"),
    (("mean", 0), "heavy", "mean[0]"),
    (("information",), [[1.0]], "information"),
    (("n_equations",), -4, "n_equations"),
    (("iterations",), 1.5, "iterations"),
    (("names",), [1, 2], "names"),
    (("applied",), "x", "applied"),
    (("applied", "masses"), "heavy", "applied.masses"),
    (("applied", "masses"), [1.0], "applied.masses"),
    (("applied", "derivative_gain"), float("inf"), "applied.derivative_gain"),
    (("anchor",), [1], "anchor"),
    (("anchor", "masses"), [-1.0, 2.0], "anchor.masses[0]"),
    (("anchor", "commissioned"), [1.0], "anchor.commissioned"),
    (("journal",), "x", "journal"),
    (("settings",), "x", "settings"),
    (("settings", "prior_masses"), 5, "settings.prior_masses"),
    (("settings", "n_masses"), "2", "settings.n_masses"),
    (("settings", "bandwidth"), "fast", "settings.bandwidth"),
    (("settings", "friction"), "yes", "settings.friction"),
    (("settings", "map_grid"), [3], "settings.map_grid[0]"),
    (("settings", "schema_document"), [1], "settings.schema_document"),
]


@pytest.mark.parametrize("path, value, field", CRAFTED, ids=[c[2] for c in CRAFTED])
def test_every_crafted_state_field_gives_a_typed_error_naming_it(tmp_path, session_folder,
                                                                 path, value, field):
    import shutil

    from cmmsd.sessions import open_session
    from cmmsd.sessions.session import _digest

    folder = tmp_path / "s"
    shutil.copytree(session_folder, folder)
    (folder / "state.prev.json").unlink(missing_ok=True)  # no fallback: the error shows
    document = json.loads((folder / "state.json").read_text())
    _set(path, value)(document["payload"])
    document["sha256"] = _digest(document["payload"])
    (folder / "state.json").write_text(json.dumps(document))
    for read_only in (False, True):
        with pytest.raises(CmmsdError) as caught:
            open_session(folder, read_only=read_only)
        assert field in str(caught.value), str(caught.value)


def test_a_session_is_shown_and_exported_without_writing_to_its_folder(tmp_path,
                                                                       session_folder,
                                                                       monkeypatch, capsys):
    import shutil

    from cmmsd.cli import main

    folder = tmp_path / "s"
    shutil.copytree(session_folder, folder)
    for leftover in folder.glob(".cmmsd.lock*"):
        leftover.unlink()
    before = {p.name: p.stat().st_mtime_ns for p in folder.iterdir()}
    assert main(["session", "show", str(folder)]) == 0
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda path, mode, **kw: False if Path(path) == folder
                        and mode == os.W_OK else real_access(path, mode, **kw))
    assert main(["export", str(folder), "--out", str(tmp_path / "c"), "--target", "c",
                 "--distance", "0.9", "--v-max", "2", "--force-limit", "800"]) == 0
    assert {p.name: p.stat().st_mtime_ns for p in folder.iterdir()} == before


WORKER_PARENT = textwrap.dedent("""
    import concurrent.futures, multiprocessing, os, sys, time
    from cmmsd.sweep.runner import _ignore_interrupts

    def task():
        return os.getpid()

    if __name__ == "__main__":
        pool = concurrent.futures.ProcessPoolExecutor(
            1, mp_context=multiprocessing.get_context("spawn"),
            initializer=_ignore_interrupts, initargs=(os.getpid(),))
        print(pool.submit(task).result(), flush=True)
        time.sleep(120)
""")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="parent-death signal: Linux")
def test_sweep_workers_die_with_their_parent_even_after_kill_9(tmp_path):
    script = tmp_path / "parent.py"
    script.write_text(WORKER_PARENT)
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    worker = int(parent.stdout.readline())
    parent.kill()
    parent.wait(timeout=10)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            os.kill(worker, 0)
        except ProcessLookupError:
            return
        time.sleep(0.05)
        with open(f"/proc/{worker}/stat") as stat:  # a zombie is dead: reaped by init
            if stat.read().split()[2] == "Z":
                return
    pytest.fail(f"worker {worker} outlived its parent")
