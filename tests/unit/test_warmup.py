"""The kernels compiled once, visibly (issue 24, item 2): the warm-up reaches every kernel
Python calls, each with one specialisation (a second would double its compile time on
a fresh install), says what it did, and the cache test tells a fresh install apart."""

from __future__ import annotations

from cmmsd.sim import warmup


def test_the_warm_up_reaches_every_entry_point_once():
    # in a process of its own: another test's call with other types would add
    # specialisations to this process's kernels
    import json
    import subprocess
    import sys

    program = ("import json; from cmmsd.sim import warmup; lines = []; "
               "report = warmup.compile_kernels(lines.append, parallel=False); "
               "print(json.dumps([report, lines]))")
    out = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True,
                         check=True, timeout=900)
    report, lines = json.loads(out.stdout.splitlines()[-1])
    assert report["not_reached"] == []
    assert set(warmup.ENTRY_POINTS) <= set(report["kernels"])
    assert {name: count for name, count in report["kernels"].items() if count != 1} == {}
    assert lines[-1].startswith(f"cmmsd: {len(report['kernels'])} kernels")
    assert warmup.kernels_cached()  # after it, every kernel module has its cache index


def test_a_module_without_a_cache_reads_as_not_cached(monkeypatch):
    monkeypatch.setattr(warmup, "KERNEL_MODULES", warmup.KERNEL_MODULES + ("cmmsd.sim.nothing",))
    assert not warmup.kernels_cached()


def test_every_kernel_module_is_listed():
    """A kernel in a module the warm-up does not list would compile silently."""
    import pathlib

    import cmmsd

    root = pathlib.Path(cmmsd.__file__).parent
    holding = sorted("cmmsd." + ".".join(p.relative_to(root).with_suffix("").parts)
                     for p in root.rglob("*.py") if "numba.njit" in p.read_text()
                     and p.name != "warmup.py")
    assert holding == sorted(warmup.KERNEL_MODULES)


def test_the_background_compile_runs_the_single_trials_in_another_process():
    background = warmup.BackgroundCompile()
    assert background.process.args[-1] == "--single-trials"
    background.ready()  # the learners' kernels here, then the other process's end
    assert background.returncode == 0, background.stderr
    background.stop()  # ended already: nothing to do, nothing raised


def test_a_failing_background_compile_leaves_the_compiling_to_this_process(monkeypatch,
                                                                          capsys):
    import shutil

    monkeypatch.setattr(warmup.sys, "executable", shutil.which("false"))
    background = warmup.BackgroundCompile()
    background.ready()  # returns: this process compiles on first call what is missing
    assert background.returncode == 1
    assert "background compile failed (exit status 1" in capsys.readouterr().err


def test_an_interrupted_command_ends_the_background_process():
    background = warmup.BackgroundCompile()
    background.stop()
    assert background.process.poll() is not None


def test_the_command_line_compiles_in_the_background_only_on_a_fresh_install(monkeypatch):
    from cmmsd import cli

    monkeypatch.setattr(warmup, "kernels_cached", lambda: True)
    assert cli._background_compile() is None
    monkeypatch.setattr(warmup, "kernels_cached", lambda: False)
    monkeypatch.setenv("CMMSD_NO_BACKGROUND_COMPILE", "1")
    assert cli._background_compile() is None
    monkeypatch.delenv("CMMSD_NO_BACKGROUND_COMPILE")
    background = cli._background_compile()
    try:
        assert isinstance(background, warmup.BackgroundCompile)
    finally:
        background.stop()
