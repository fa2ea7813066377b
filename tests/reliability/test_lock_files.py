"""The folder lock leaves nothing behind (issue 26, item 3) and stays one writer at a
time although its file is removed on release: four processes racing for one folder
never overlap, a killed holder's file is taken over, and a second thread is refused."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading

import pytest

from cmmsd.io.locking import LOCK, FolderLockedError, exclusive, held

RACERS = 4
ROUNDS = 600

RACER = textwrap.dedent("""
    import os, sys, time
    from cmmsd.io.locking import FolderLockedError, exclusive
    folder, rounds = sys.argv[1], int(sys.argv[2])
    won = 0
    for _ in range(rounds):
        try:
            with exclusive(folder, "race"):
                # a second holder at the same time finds this file already there
                descriptor = os.open(os.path.join(folder, "inside"),
                                     os.O_CREAT | os.O_EXCL | os.O_WRONLY)
                os.close(descriptor)
                time.sleep(0.0002)
                os.unlink(os.path.join(folder, "inside"))
                won += 1
        except FolderLockedError:
            pass
    print(won)
""")


@pytest.mark.skipif(os.name != "posix", reason="the removed-on-release lock is POSIX flock")
def test_racers_never_hold_a_removed_lock_at_once(tmp_path):
    folder = tmp_path / "raced"
    folder.mkdir()
    racers = [subprocess.Popen([sys.executable, "-c", RACER, str(folder), str(ROUNDS)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
              for _ in range(RACERS)]
    outcomes = [racer.communicate(timeout=120) for racer in racers]
    for racer, (out, err) in zip(racers, outcomes):
        assert racer.returncode == 0, err  # FileExistsError: two holders at once
    assert sum(int(out) for out, _ in outcomes) > 0
    assert sorted(p.name for p in folder.iterdir()) == []


def test_the_lock_file_is_removed_on_release_also_when_nested(tmp_path):
    with exclusive(tmp_path, "test"):
        with exclusive(tmp_path, "test"):  # re-entrant: the inner exit keeps the lock
            pass
        assert (tmp_path / LOCK).exists()
    assert not (tmp_path / LOCK).exists()
    with pytest.raises(RuntimeError):
        with exclusive(tmp_path, "test"):
            raise RuntimeError("a failing command lets go too")
    assert list(tmp_path.iterdir()) == []


def test_a_second_thread_is_a_second_writer(tmp_path):
    caught = []

    def contender():
        try:
            with exclusive(tmp_path, "test"):
                caught.append("got in")
        except FolderLockedError as error:
            caught.append(str(error))

    with exclusive(tmp_path, "test"):
        thread = threading.Thread(target=contender)
        thread.start()
        thread.join(timeout=30)
    assert len(caught) == 1 and f"is being written by process {os.getpid()}" in caught[0]


@pytest.mark.skipif(os.name != "posix", reason="SIGKILL")
def test_a_killed_holders_file_is_taken_over_and_removed(tmp_path):
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys\nfrom cmmsd.io.locking import exclusive\n"
         f"with exclusive({str(tmp_path)!r}, 'test'):\n"
         "    print('holding', flush=True)\n    sys.stdin.readline()\n"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "holding"
        with pytest.raises(FolderLockedError, match=f"process {holder.pid}"):
            with exclusive(tmp_path, "test"):
                pass
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait(timeout=30)
    assert (tmp_path / LOCK).exists()  # a killed writer cannot clean up ...
    with exclusive(tmp_path, "test"):  # ... but its lock died with it
        pass
    assert not (tmp_path / LOCK).exists()


def test_held_names_the_holder_in_the_callers_error(tmp_path):
    path = tmp_path / ".x.export.lock"
    with held(path, ValueError):
        errors = []
        thread = threading.Thread(target=lambda: errors.append(
            pytest.raises(ValueError, held(path, ValueError).__enter__).value))
        thread.start()
        thread.join(timeout=30)
    assert f"process {os.getpid()}" in str(errors[0])
    assert not path.exists()
