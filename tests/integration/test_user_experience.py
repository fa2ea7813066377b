"""The command line as a new user meets it (issue 12), end to end: sessions that do what
they are told, output folders that never mix, files others can read, stopping a sweep
with real signals, units in the tables, and the conventions of a command-line tool."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ..shared_data import data_file, needs_shared_data
from .test_cli import cmmsd_command
from .test_sessions import section_v_log, two_mass_schema


def cmmsd_process(*args, cwd=None, timeout=300):
    """The installed command in its own process (where the process itself matters)."""
    return subprocess.run(cmmsd_command() + [str(a) for a in args], capture_output=True,
                          text=True, timeout=timeout, cwd=cwd,
                          env={**os.environ, "COLUMNS": "200"})


def cmmsd(*args, cwd=None):
    """``cmmsd.cli.main`` in this process, its output captured: the same code path as the
    command without an interpreter start per call (``test_cli`` runs the process)."""
    import contextlib
    import io

    from cmmsd.cli import main

    out, err = io.StringIO(), io.StringIO()
    previous = os.getcwd()
    saved_columns = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "200"
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                status = main([str(a) for a in args])
            except SystemExit as exit_:  # argparse: --help, --version, usage errors
                status = exit_.code
    finally:
        os.chdir(previous)
        if saved_columns is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = saved_columns
    return subprocess.CompletedProcess(args, status, out.getvalue(), err.getvalue())


# --- sessions ---------------------------------------------------------------------

def test_a_first_call_that_fails_creates_no_session_folder(tmp_path):
    log = section_v_log(tmp_path, "a.csv", 1)
    typo = cmmsd_process("learn", tmp_path / "s1", log, "--schema", "nosuch")
    assert typo.returncode == 2 and "is not a built-in schema" in typo.stderr
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x\n0,1\n")
    failed = cmmsd("learn", tmp_path / "s2", bad)
    assert failed.returncode == 2
    assert not (tmp_path / "s1").exists() and not (tmp_path / "s2").exists()


@pytest.fixture
def two_mass_session(tmp_path):
    schema = two_mass_schema(tmp_path, unit_checks=False)
    folder = tmp_path / "axis"
    created = cmmsd("learn", folder, section_v_log(tmp_path, "a.csv", 1), "--schema", schema,
                    "--masses", "2", "--prior-masses", "100", "10", "--stiffness", "95000",
                    "--damping", "80", "--a-max", "4")
    assert created.returncode == 0, created.stderr
    return folder, schema


@pytest.mark.parametrize("option", [["--masses", "3"], ["--no-friction"],
                                    ["--prior-masses", "90", "10"], ["--bandwidth-hz", "12"],
                                    ["--a-max", "3"], ["--stiffness", "90000"],
                                    ["--damping", "60"], ["--schema", "emps"]])
def test_an_option_that_differs_from_the_stored_settings_is_refused(two_mass_session, tmp_path,
                                                                    option):
    folder, _ = two_mass_session
    before = (folder / "state.json").read_bytes()
    refused = cmmsd("learn", folder, section_v_log(tmp_path, "b.csv", 2), *option)
    assert refused.returncode == 2, refused.stdout
    assert "was created with other settings" in refused.stderr
    assert "--reconfigure" in refused.stderr
    assert (folder / "state.json").read_bytes() == before  # nothing learned, nothing changed


def test_the_same_options_again_or_none_use_the_stored_settings(two_mass_session, tmp_path):
    folder, schema = two_mass_session
    again = cmmsd("learn", folder, section_v_log(tmp_path, "b.csv", 2), "--masses", "2",
                  "--schema", schema, "--bandwidth-hz", "10")
    assert again.returncode == 0, again.stderr
    plain = cmmsd("learn", folder, section_v_log(tmp_path, "c.csv", 3))
    assert plain.returncode == 0, plain.stderr
    assert len(json.loads((folder / "parameters.json").read_text())["logs"]) == 3


def test_settings_file_and_explicit_options_together_are_refused(tmp_path):
    both = cmmsd("learn", tmp_path / "s", section_v_log(tmp_path, "a.csv", 1),
                 "--settings", "emps", "--masses", "2")
    assert both.returncode == 2
    assert "--settings='emps': cannot be combined with --masses" in both.stderr
    assert not (tmp_path / "s").exists()


def test_the_schema_is_copied_so_the_session_works_from_anywhere(two_mass_session, tmp_path):
    folder, schema = two_mass_session
    Path(schema).unlink()  # the file the session was created with is gone
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    later = cmmsd("learn", folder.resolve(), section_v_log(tmp_path, "b.csv", 2), cwd=elsewhere)
    assert later.returncode == 0, later.stderr
    stored = json.loads((folder / "state.json").read_text())["payload"]["settings"]
    assert stored["schema_document"]["signals"]["accelerometer_2"] == "accelerometer_2"


def test_reconfigure_changes_what_may_change_and_is_recorded(two_mass_session, tmp_path):
    folder, _ = two_mass_session
    changed = cmmsd("learn", folder, "--reconfigure", "--bandwidth-hz", "8")
    assert changed.returncode == 0, changed.stderr
    controller = json.loads((folder / "parameters.json").read_text())["controller"]
    assert controller["bandwidth"] == pytest.approx(2 * np.pi * 8)
    history = json.loads(cmmsd("session", "history", folder, "--json").stdout)
    actions = [item["action"] for item in history["journal"]]
    assert actions == ["created", "reconfigured"]
    assert "bandwidth" in history["journal"][1]["detail"]
    fixed = cmmsd("learn", folder, "--reconfigure", "--masses", "3")
    assert fixed.returncode == 2 and "cannot change on an existing session" in fixed.stderr


def test_session_show_and_reset(two_mass_session, tmp_path):
    folder, _ = two_mass_session
    shown = json.loads(cmmsd("session", "show", folder, "--json").stdout)
    assert shown["settings"]["n_masses"] == 2 and shown["logs"] == 1
    assert [p["unit"] for p in shown["parameters"]] == ["kg", "kg", "N s/m", "N", "N"]
    table = cmmsd("session", "show", folder)
    assert "kg" in table.stdout  # the parameters' unit column
    # the settings in the units of the options: the bandwidth typed in Hz reads in Hz
    # (stored in rad/s), and the controller as text, not a Python dict
    assert "bandwidth [Hz] (--bandwidth-hz)" in table.stdout
    assert "62.83" not in table.stdout and "{'" not in table.stdout
    reset = cmmsd("session", "reset", folder)
    assert reset.returncode == 0, reset.stderr
    archived = [p for p in folder.iterdir() if p.name.startswith("reset-")]
    assert len(archived) == 1 and (archived[0] / "state.json").exists()
    anew = cmmsd("learn", folder, section_v_log(tmp_path, "b.csv", 2), "--schema",
                 two_mass_schema(tmp_path, unit_checks=False), "--masses", "2",
                 "--prior-masses", "100", "10", "--bandwidth-hz", "5")
    assert anew.returncode == 0, anew.stderr  # new settings: a new session
    assert json.loads((folder / "parameters.json").read_text())["logs"] == ["b.csv"]


def test_an_ill_conditioned_pair_is_named_with_its_correlation(two_mass_session):
    """A move one way only: Coulomb friction and an offset are one regressor (a
    simulated log gave 6.79 +- 710 N for each, condition number 7e8, unflagged)."""
    folder, _ = two_mass_session
    shown = cmmsd("session", "show", folder)
    assert "ill-conditioned: coulomb and offset are correlated -1.0000" in \
        " ".join(shown.stdout.split())
    summary = json.loads(cmmsd("session", "show", folder, "--json").stdout)
    pairs = [c["pair"] for c in summary["uncertainty"]["correlated"]]
    assert ["coulomb", "offset"] in pairs
    assert "ill-conditioned" in (folder / "report.md").read_text()


@needs_shared_data
def test_a_model_mismatch_is_reported_by_the_call_that_found_it(tmp_path):
    emps, pulses = data_file("emps", "DATA_EMPS.mat"), data_file("emps", "DATA_EMPS_PULSES.mat")
    first = json.loads(cmmsd("learn", tmp_path / "s", emps, pulses, "--json").stdout)
    assert len(first["mismatches"]) == 1 and "m1" in first["mismatches"][0]
    again = json.loads(cmmsd("learn", tmp_path / "s", emps, pulses, "--json").stdout)
    assert [r["ingested"] for r in again["logs_this_call"]] == [False, False]
    assert again["mismatches"] == []  # nothing new was learned: nothing new to report
    assert again["uncertainty"]["mismatches"] == ["DATA_EMPS_PULSES.mat"]  # kept in history


def test_an_impossible_bandwidth_says_no_controller_exists(tmp_path):
    learned = cmmsd("learn", tmp_path / "s", section_v_log(tmp_path, "a.csv", 1), "--schema",
                    two_mass_schema(tmp_path, unit_checks=False), "--masses", "2",
                    "--prior-masses", "100", "10", "--stiffness", "95000", "--damping", "80",
                    "--bandwidth-hz", "1e6")
    assert learned.returncode == 3, learned.stdout + learned.stderr
    assert "no controller has passed yet" in learned.stdout
    assert "the controller above is the last one that passed" not in learned.stdout
    assert json.loads((tmp_path / "s" / "parameters.json").read_text())["controller"].get(
        "derivative_gain") is None


# --- output folders ---------------------------------------------------------------

def test_output_of_another_kind_is_refused_and_force_replaces_it(tmp_path):
    out = tmp_path / "out"
    assert cmmsd("shaper", "--kind", "zv", "--freq", "10", "--out", out).returncode == 0
    other = cmmsd("reproduce", "--quick", "--out", out)
    assert other.returncode == 2
    assert "holds the output of `cmmsd shaper" in other.stderr and "--force" in other.stderr
    assert json.loads((out / ".cmmsd-output.json").read_text())["kind"] == "shaper"
    # the same kind may add to it: a second shaper's plot beside the first
    assert cmmsd("shaper", "--kind", "zvd", "--freq", "10", "--out", out).returncode == 0
    assert {"shaper_zv.png", "shaper_zvd.png"} <= {p.name for p in out.iterdir()}


def test_a_sweep_into_a_simulate_folder_is_refused(tmp_path):
    out = tmp_path / "sim"
    assert cmmsd("simulate", "--scenario", "robot", "--out", out).returncode == 0
    again = cmmsd("simulate", "--scenario", "paper", "--out", out)
    assert again.returncode == 2 and "kind 'simulate robot'" in again.stderr
    swept = cmmsd("sweep", "robustness", "--out", out)
    assert swept.returncode == 2 and "not of kind 'sweep robustness'" in swept.stderr
    forced = cmmsd("simulate", "--scenario", "paper", "--out", out, "--force")
    assert forced.returncode == 0, forced.stderr
    assert not (out / "path.png").exists()  # the robot's figure is not left beside the paper's


def test_a_folder_of_the_users_own_files_is_refused_unless_forced(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    refused = cmmsd("shaper", "--kind", "zv", "--freq", "10", "--out", out)
    assert refused.returncode == 2 and "is not empty (notes.txt)" in refused.stderr
    forced = cmmsd("shaper", "--kind", "zv", "--freq", "10", "--out", out, "--force")
    assert forced.returncode == 0
    assert (out / "notes.txt").read_text() == "mine"  # never a file the manifest does not list


def test_a_second_command_into_a_folder_being_written_is_refused(tmp_path):
    from cmmsd.io.locking import exclusive

    out = tmp_path / "busy"
    with exclusive(out, "output folder"):  # a first command, still writing
        second = cmmsd_process("shaper", "--kind", "zv", "--freq", "10", "--out", out)
    assert second.returncode == 2 and "is being written by process" in second.stderr
    assert not (out / "shaper_zv.png").exists()


def _resonant_log(path: Path) -> Path:
    import scipy.signal

    rng = np.random.default_rng(0)
    period, f, zeta = 1e-3, 40.0, 0.03
    w = 2 * np.pi * f
    system = scipy.signal.cont2discrete(([w ** 2], [1, 2 * zeta * w, w ** 2]), period)
    force = rng.standard_normal(20_000)
    response = scipy.signal.lfilter(system[0].ravel(), system[1], force)
    np.savetxt(path, np.column_stack((force, response)), delimiter=",")
    return path


def test_resonance_psd_then_frf_keeps_both_figures(tmp_path):
    log = _resonant_log(tmp_path / "axis.csv")
    out = tmp_path / "spectra"
    psd = cmmsd("resonance", log, "--period", "1e-3", "--column", "1", "--out", out, "--json")
    frf = cmmsd("resonance", log, "--period", "1e-3", "--column", "1", "--input-column", "0",
                "--out", out, "--json")
    assert psd.returncode == 0 and frf.returncode == 0, psd.stderr + frf.stderr
    assert json.loads(psd.stdout)["figure"] != json.loads(frf.stdout)["figure"]
    assert (out / "spectrum_axis_psd.png").exists() and (out / "spectrum_axis_frf.png").exists()
    assert json.loads(frf.stdout)["modes"][0]["frequency_hz"] == pytest.approx(40.0, rel=0.02)


@pytest.mark.parametrize("umask", [0o022, 0o027])
def test_files_are_written_with_the_users_umask(tmp_path, umask):
    from cmmsd.io import write_text

    previous = os.umask(umask)
    try:
        target = write_text(tmp_path / "report.md", "x")
    finally:
        os.umask(previous)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask
    shaped = subprocess.run(["sh", "-c", f"umask {umask:03o} && exec \"$@\"", "sh",
                             *cmmsd_command(), "shaper", "--kind", "zv", "--freq", "10",
                             "--out", str(tmp_path / "s")], capture_output=True, text=True,
                            timeout=300)
    assert shaped.returncode == 0, shaped.stderr
    assert (tmp_path / "s" / "shaper_zv.png").stat().st_mode & 0o777 == 0o666 & ~umask


# --- stopping a sweep ---------------------------------------------------------------

def _children(pid: int) -> list[int]:
    """Every descendant: the pool's workers are its forkserver's children."""
    listed = subprocess.run(["ps", "--ppid", str(pid), "-o", "pid="], capture_output=True,
                            text=True).stdout
    direct = [int(line) for line in listed.split()]
    return direct + [grandchild for child in direct for grandchild in _children(child)]


@pytest.mark.skipif(not os.path.exists("/proc/self/task"), reason="needs Linux ps and /proc")
@pytest.mark.parametrize("signum, status, group", [
    (signal.SIGINT, 130, False), (signal.SIGTERM, 143, False),
    (signal.SIGINT, 130, True)],  # Ctrl-C in a terminal: the whole process group
    ids=["SIGINT-parent", "SIGTERM-parent", "Ctrl-C-group"])
def test_a_signal_stops_the_sweep_at_once(tmp_path, signum, status, group):
    import tomli_w

    from .test_sweeps import small_sweep

    data = small_sweep(points_per_task=1)
    data["sweep"]["replicates"] = 30  # 120 points: minutes of work
    spec = tmp_path / "spec.toml"
    spec.write_text(tomli_w.dumps(data))
    # the machine's speed now, measured just before the sweep: a fresh interpreter importing
    # the sweep's runner (about 0.3 s idle; 3-7x that under load, where the stop slows as
    # much); "at once" is within 2 s or 5 of those, whichever is longer (issue 26, item 7)
    started = time.monotonic()
    subprocess.run([sys.executable, "-c", "import cmmsd.sweep.runner"], check=True)
    bound = max(2.0, 5.0 * (time.monotonic() - started))
    out = tmp_path / "out"
    # SIGINT restored to its default in the child: a test run started in the background
    # of a non-interactive shell inherits SIGINT ignored, and so would the sweep
    process = subprocess.Popen(cmmsd_command() + ["sweep", str(spec), "--out", str(out),
                                                  "--workers", "2"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               start_new_session=group,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(out.glob("points/part-*.parquet"))) < 2:
        time.sleep(0.05)
    children = _children(process.pid)
    assert children, "no worker processes"
    sent = time.monotonic()
    if group:
        os.killpg(process.pid, signum)  # the workers get it too, and must not print
    else:
        process.send_signal(signum)  # the parent only, as timeout, CI or a scheduler do
    _, stderr = process.communicate(timeout=60)
    stopped_after = time.monotonic() - sent
    assert process.returncode == status, stderr
    assert stopped_after < bound, f"stopped {stopped_after:.2f} s after {signum!r} " \
        f"(bound {bound:.2f} s)"
    assert "Traceback" not in stderr
    assert "again to resume" in stderr and signal.Signals(signum).name in stderr
    kept = len(list(out.glob("points/part-*.parquet")))
    assert 2 <= kept < 120
    deadline = time.monotonic() + 10  # multiprocessing's resource tracker exits on EOF
    alive = children
    while alive and time.monotonic() < deadline:
        alive = [pid for pid in alive if os.path.exists(f"/proc/{pid}")
                 and "Z" not in Path(f"/proc/{pid}/stat").read_text().split()[2]]
        time.sleep(0.05)
    assert not alive, f"orphaned workers {alive}"


# --- units and conventions ------------------------------------------------------------

def test_version_and_python_dash_m(tmp_path):
    from cmmsd import __version__

    from importlib import metadata

    assert __version__ == metadata.version("cmmsd")
    shown = cmmsd_process("--version")
    assert shown.returncode == 0 and shown.stdout.strip() == f"cmmsd {__version__}"
    module = subprocess.run([sys.executable, "-m", "cmmsd", "--version"], capture_output=True,
                            text=True, timeout=60)
    assert module.stdout.strip() == f"cmmsd {__version__}"


SUBCOMMANDS = ["reproduce", "simulate", "shaper", "resonance", "learn", "session", "sweep",
               "scenario"]


@pytest.mark.parametrize("command", SUBCOMMANDS)
def test_every_subcommand_help_has_a_description_and_an_example(command):
    shown = cmmsd(command, "--help")
    assert shown.returncode == 0
    usage, _, rest = shown.stdout.partition("\n\n")
    description = rest.split("\n\n")[0]
    assert len(description.split()) >= 8, description  # a sentence, not the usage again
    assert f"examples:\n  cmmsd {command}" in shown.stdout or \
        (command == "sweep" and "examples:\n  cmmsd scenario show" in shown.stdout)


def test_help_loads_no_numerical_library():
    """`cmmsd --help` must answer at once (issue 12: under 0.3 s; measured in
    bench/cli_startup.py): it imports argparse and cmmsd's errors, nothing heavy."""
    probe = ("import sys, cmmsd.cli\ncmmsd.cli.build_parser().format_help()\n"
             "print(sorted(m for m in ('numpy', 'scipy', 'numba', 'matplotlib', 'rich', "
             "'h5py', 'pyarrow', 'dask') if m in sys.modules))")
    loaded = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                            timeout=60)
    assert loaded.stdout.strip() == "[]", loaded.stdout + loaded.stderr


def test_json_output_is_the_same_numbers_as_the_table(tmp_path):
    shown = cmmsd("shaper", "--kind", "zvd", "--freq", "8.5", "--damping", "0.02",
                  "--out", tmp_path, "--force")
    as_json = cmmsd("shaper", "--kind", "zvd", "--freq", "8.5", "--damping", "0.02",
                    "--out", tmp_path, "--json")
    data = json.loads(as_json.stdout)  # stdout is JSON only
    for t in data["times_s"]:
        assert f"{t:.6f}" in shown.stdout
    assert "time [s]" in shown.stdout and "amplitude [-]" in shown.stdout


def test_simulate_json_is_the_results_file(tmp_path):
    out = tmp_path / "paper"
    shown = cmmsd("simulate", "--scenario", "paper", "--out", out, "--json")
    assert shown.returncode == 0, shown.stderr
    printed = json.loads(shown.stdout)
    written = json.loads((out / "results.json").read_text())
    assert printed == written  # the software versions included, as in the file
    assert printed["software"]["cmmsd"]


def test_the_license_file_matches_the_metadata():
    from importlib import metadata

    root = Path(__file__).resolve().parents[2]
    assert (root / "LICENSE").read_text().startswith("MIT License")
    meta = metadata.metadata("cmmsd")
    assert meta["License-Expression"] == "MIT"
    assert meta.get_all("Project-URL") and meta["Author"]


def test_to_statespace_without_python_control_names_the_extra(monkeypatch):
    from cmmsd import Chain
    from cmmsd.errors import MissingDependencyError

    monkeypatch.setitem(sys.modules, "control", None)  # import control -> ImportError
    with pytest.raises(MissingDependencyError, match=r"pip install 'cmmsd\[control\]'"):
        Chain((1.0, 2.0), (100.0,), (0.0,)).to_statespace()


@pytest.mark.parametrize("value", ["-1", "0", "nan"])
def test_a_bad_bandwidth_is_refused_in_hz_as_typed(tmp_path, value):
    """Issue 26, item 8: the refusal quotes the option and unit the user typed (Hz), not
    the rad/s the setting is stored in; no session folder is created."""
    refused = cmmsd("learn", tmp_path / "s", section_v_log(tmp_path, "a.csv", 1),
                    "--bandwidth-hz", value)
    assert refused.returncode == 2
    assert "--bandwidth-hz" in refused.stderr and "> 0 Hz" in refused.stderr
    assert "rad/s" not in refused.stderr and not (tmp_path / "s").exists()
