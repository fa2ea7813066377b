"""The reliability corpora, shared by the test suite (bounded, derandomised) and
``make fuzz`` (``bench/fuzz.py``, the long version that prints the counts).

Each case is classified as one of
- ``typed``: refused with one of the project's typed errors (CmmsdError);
- ``ok``: accepted, and what came back is sane (every number finite where it must be);
- ``garbage``: accepted, and what came back is not sane;
- ``bare``: any other exception (a Python traceback for the user);
- ``hang``: did not finish within its time (checked with an alarm).
"""

from __future__ import annotations

import dataclasses
import math
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
from hypothesis import strategies as st

from cmmsd.errors import CmmsdError

OUTCOMES = ("typed", "ok", "garbage", "bare", "hang")

# values a careless caller or an attacker passes where a number belongs
hostile_numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**400), max_value=10**400),
    st.sampled_from([0, -0.0, -1, 1e-300, 1e300, True, False, "1", "nan", None, b"\x00",
                     [], [1.0], (1.0, 2.0), {}, complex(1, 1), np.float64("nan"),
                     np.array([1.0, 2.0])]))
hostile_tuples = st.one_of(
    st.lists(hostile_numbers, max_size=4).map(tuple),
    st.sampled_from([(), None, "abc", (200.0,) * 40, ((1.0,),), 5.0]))


class _Alarm(BaseException):  # not caught by a library's "except Exception"
    pass


def _alarm(signum, frame):
    raise _Alarm()


def classify(call, sane=lambda result: True, seconds: float = 5.0) -> str:
    """Run ``call()``; the outcome class and nothing else (the counts are the point)."""
    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        result = call()
    except _Alarm:
        return "hang"
    except CmmsdError:
        return "typed"
    except Exception:  # noqa: BLE001 - counting them is the point
        return "bare"
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    try:
        return "ok" if sane(result) else "garbage"
    except Exception:  # noqa: BLE001
        return "garbage"


def finite_fields(result, allowed_inf: tuple[str, ...] = ()) -> bool:
    """Every float field of a frozen parameter object is finite (or an allowed inf)."""
    for f in dataclasses.fields(result):
        value = getattr(result, f.name)
        values = value if isinstance(value, tuple) else (value,)
        for v in values:
            if isinstance(v, float) and not math.isfinite(v):
                if not (f.name in allowed_inf and v == math.inf):
                    return False
    return True


def api_cases():
    """(name, strategy of a zero-argument call, sanity check) for every constructor a
    user calls with numbers."""
    from cmmsd import (AccelerationFeedback, Actuator, CascadeController, Chain, MotorFriction,
                       Sensors, plan_move)
    from cmmsd.control.baselines import MarginRule
    from cmmsd.learning import StabilityGuard
    from cmmsd.sessions import SessionSettings
    from cmmsd.trajectory import design_shaper

    n, t = hostile_numbers, hostile_tuples
    return [
        ("Chain", st.builds(lambda m, k, c: (lambda: Chain(m, k, c)), t, t, t), finite_fields),
        ("MotorFriction", st.builds(lambda a, b, c: (lambda: MotorFriction(a, b, c)), n, n, n),
         finite_fields),
        ("Sensors", st.builds(lambda a, b, c: (lambda: Sensors(a, b, c)), n, n, n),
         lambda r: finite_fields(r, ("accelerometer_bandwidth",))),
        ("Actuator", st.builds(lambda a, b, c: (lambda: Actuator(a, b, c)), n, n, n),
         lambda r: finite_fields(r, ("force_limit",))),
        ("AccelerationFeedback", st.builds(
            lambda m, k1, k2: (lambda: AccelerationFeedback(m, k1, k2)), t, n, n), finite_fields),
        ("AccelerationFeedback.from_bandwidth", st.builds(
            lambda m, w: (lambda: AccelerationFeedback.from_bandwidth(m, w)), t, n), finite_fields),
        ("CascadeController", st.builds(
            lambda a, b, c, d, e: (lambda: CascadeController(a, b, c, True, d, e)), n, n, n, n, n),
         finite_fields),
        ("CascadeController.symmetric_optimum", st.builds(
            lambda m, ts, kp: (lambda: CascadeController.symmetric_optimum(m, ts, kp)), n, n, n),
         finite_fields),
        ("plan_move", st.builds(lambda d, v, a, j: (lambda: plan_move(d, v, a, j)), n, n, n, n),
         lambda move: math.isfinite(move.duration) and move.duration >= 0),
        ("design_shaper", st.builds(lambda k, f, z: (lambda: design_shaper(k, f, z)),
                                    st.sampled_from(["zv", "zvd", "ei", "bogus", 3, None]), n, n),
         lambda s: bool(np.all(np.isfinite(s.amplitudes)) and np.all(np.isfinite(s.times)))),
        ("StabilityGuard", st.builds(
            lambda k, c, w, ts: (lambda: StabilityGuard(k, c, w, ts)), t, t, n, n),
         lambda g: all(math.isfinite(x) and x > 0 for x in (g.bandwidth, g.period))),
        ("MarginRule", st.builds(lambda a, b, c, d: (lambda: MarginRule(a, b, c, d)), n, n, n, n),
         finite_fields),
        ("simulate", st.builds(
            lambda k, ts, x0: (lambda: _simulate_axis(k, ts, x0)), n, n, t),
         lambda trial: bool(np.all(np.isfinite(trial.positions)))),
        ("SessionSettings", st.builds(
            lambda m, s, r, b: (lambda: SessionSettings(prior_masses=m, prior_std=s,
                                                        measurement_std=r, change_budget=b)),
            t, n, n, n), lambda s: all(math.isfinite(m) and m > 0 for m in s.prior_masses)
         and all(math.isfinite(x) and x > 0 for x in (s.prior_std, s.measurement_std,
                                                      s.change_budget))),
    ]


def _simulate_axis(n_samples, period, initial_state):
    """The Section V axis under AF, with hostile sample counts, periods and states."""
    from cmmsd import AccelerationFeedback, Chain, plan_move, simulate

    chain = Chain((200.0, 40.0), (0.95e5,), (80.0,))
    move = plan_move(0.01, 2.0, 4.0, 34.0)
    controller = AccelerationFeedback.from_bandwidth((200.0, 40.0), 62.8)
    if isinstance(n_samples, (int, float)) and not isinstance(n_samples, bool) \
            and abs(n_samples) > 20_000:
        n_samples = 20_000  # hostile in kind, not in run time
    return simulate(chain, controller, move, n_samples, period=period,
                    initial_state=None if initial_state == () else initial_state)


GOOD_CSV = "t,x,u\n" + "".join(f"{k * 1e-3:.3f},{1e-4 * k:.6f},{np.sin(k):.4f}\n"
                                for k in range(200))


def malformed_logs(folder: Path, rng: np.random.Generator, count: int):
    """A corpus of damaged logs: truncations, byte flips, garbage, bombs, wrong shapes,
    special files; each with the suffix of the format it pretends to be."""
    import h5py
    import scipy.io

    folder.mkdir(parents=True, exist_ok=True)
    good = {}
    good["csv"] = GOOD_CSV.encode()
    mat = folder / "good.mat"
    scipy.io.savemat(mat, {"t": np.arange(200) * 1e-3, "x": np.arange(200) * 1e-4,
                           "u": np.sin(np.arange(200))}, do_compression=True)
    good["mat"] = mat.read_bytes()
    h5 = folder / "good.h5"
    with h5py.File(h5, "w") as handle:
        for name, values in (("t", np.arange(200) * 1e-3), ("x", np.arange(200) * 1e-4),
                             ("u", np.sin(np.arange(200)))):
            handle[name] = values
    good["h5"] = h5.read_bytes()
    cases = []
    for i in range(count):
        suffix = ("csv", "mat", "h5")[i % 3]
        data = bytearray(good[suffix])
        kind = i % 4
        if kind == 0:  # truncated
            data = data[: int(rng.integers(0, len(data)))]
        elif kind == 1:  # bit flips
            for _ in range(int(rng.integers(1, 20))):
                position = int(rng.integers(0, len(data)))
                data[position] ^= 1 << int(rng.integers(0, 8))
        elif kind == 2:  # garbage of the same length
            data = bytearray(rng.integers(0, 256, len(data), dtype=np.uint8).tobytes())
        else:  # a good head with garbage appended
            data += rng.integers(0, 256, int(rng.integers(1, 4000)), dtype=np.uint8).tobytes()
        path = folder / f"case{i}.{suffix}"
        path.write_bytes(bytes(data))
        cases.append(path)
    fifo = folder / "fifo.csv"
    if not fifo.exists():
        os.mkfifo(fifo)
    cases += [fifo, folder, Path("/dev/zero")]
    bomb = folder / "bomb.mat"
    scipy.io.savemat(bomb, {"x": np.zeros((3, 1000)), "u": np.zeros(1000)}, do_compression=True)
    cases.append(bomb)
    return cases


LOG_SCHEMA = {"time": "t", "signals": {"encoder": "x", "force": "u"}, "unit_checks": False}


def log_outcome(path: Path) -> str:
    from cmmsd.io import LogSchema, read_log

    schema = LogSchema.from_dict(LOG_SCHEMA)
    return classify(lambda: read_log(path, schema),
                    lambda trial: bool(np.all(np.isfinite(trial.encoder))
                                       and np.all(np.isfinite(trial.force_measured))))


def mutated_tomls(folder: Path, rng: np.random.Generator, count: int):
    """Built-in scenario files, damaged: truncated, bytes flipped, values swapped for
    hostile ones, tables nested deep, non-UTF-8."""
    from cmmsd.io.catalog import builtin_scenarios
    from cmmsd.io.scenario_files import dumps_toml

    folder.mkdir(parents=True, exist_ok=True)
    texts = [dumps_toml(doc).encode() for doc in builtin_scenarios().values()]
    hostile = [b"-1", b"0", b"nan", b"inf", b"1e400", b"99999999999999999999", b'"text"',
               b"[]", b"{}", b"true", b"[[1,2],[3]]"]
    cases = []
    for i in range(count):
        data = bytearray(texts[i % len(texts)])
        kind = i % 5
        if kind == 0:
            data = data[: int(rng.integers(0, len(data)))]
        elif kind == 1:
            for _ in range(int(rng.integers(1, 10))):
                position = int(rng.integers(0, len(data)))
                data[position] ^= 1 << int(rng.integers(0, 8))
        elif kind == 2:  # a value replaced by a hostile one
            lines = bytes(data).split(b"\n")
            candidates = [k for k, line in enumerate(lines) if b" = " in line]
            k = candidates[int(rng.integers(0, len(candidates)))]
            key = lines[k].split(b" = ")[0]
            lines[k] = key + b" = " + hostile[int(rng.integers(0, len(hostile)))]
            data = bytearray(b"\n".join(lines))
        elif kind == 3:
            data = bytearray(b"kind = \"reproduce\"\nx = " + b"[" * 5000 + b"]" * 5000)
        else:
            data = bytearray(b"kind = \"reproduce\"\n\xff\xfe = 1\n")
        path = folder / f"case{i}.toml"
        path.write_bytes(bytes(data))
        cases.append(path)
    return cases


def toml_outcome(path: Path) -> str:
    from cmmsd.io.catalog import load_scenario

    return classify(lambda: load_scenario(path, ("reproduce", "simulate-paper", "simulate-robot",
                                                 "workspace", "learn", "sweep")))


CLI_CASES = [
    ["reproduce", "--seed", "-1"], ["reproduce", "--seed", "x"],
    ["simulate", "--scenario", "nonexistent"], ["simulate", "--scenario", "/dev/null"],
    ["sweep", "examples/robustness.toml", "--workers", "-1"],
    ["sweep", "examples/robustness.toml", "--workers", "0"],
    ["sweep", "examples/robustness.toml", "--scheduler", "garbage", "--out", "{tmp}/s"],
    ["learn", "{tmp}/session", "/dev/zero"], ["learn", "{tmp}/session", "{tmp}"],
    ["learn", "{tmp}/session", "{tmp}/missing.mat"],
    ["learn", "{tmp}/session", "{tmp}/x.csv", "--prior-masses", "-100"],
    ["learn", "{tmp}/session", "{tmp}/x.csv", "--prior-masses", "nan"],
    ["shaper", "--kind", "zv", "--freq", "-5"], ["shaper", "--kind", "bogus", "--freq", "5"],
    ["shaper", "--kind", "zv", "--freq", "nan"],
    ["resonance", "/dev/zero", "--period", "0.001"],
    ["reproduce", "--out", "{tmp}/afile", "--quick"],
    ["scenario", "show", "nonexistent"],
]


def cli_outcome(arguments: list[str], folder: Path, timeout: float = 120.0) -> str:
    """``typed``: exit 2 with one ``cmmsd: error:`` line and no traceback; ``bare``: a
    traceback or another exit code; ``hang``: over ``timeout``."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "afile").write_text("a file where a folder is asked for")
    (folder / "x.csv").write_text(GOOD_CSV)
    command = [sys.executable, "-m", "cmmsd.cli"] + [a.replace("{tmp}", str(folder))
                                                     for a in arguments]
    try:
        completed = subprocess.run(command, capture_output=True, text=True, timeout=timeout,
                                   cwd=Path(__file__).resolve().parents[2])
    except subprocess.TimeoutExpired:
        return "hang"
    if "Traceback" in completed.stderr:
        return "bare"
    if completed.returncode == 2 and ("cmmsd: error:" in completed.stderr
                                      or "error:" in completed.stderr):
        return "typed"
    return "ok" if completed.returncode == 0 else "bare"


def run_corpora(api_examples: int, logs: int, tomls: int, cli: bool, folder: Path,
                seed: int = 0) -> dict[str, Counter]:
    """Every corpus, its outcome counts (for ``make fuzz``)."""
    from hypothesis import HealthCheck, given, settings

    counts: dict[str, Counter] = {}
    api = Counter()
    for name, strategy, sane in api_cases():
        @settings(max_examples=api_examples, derandomize=True, deadline=None, database=None,
                  suppress_health_check=list(HealthCheck))
        @given(strategy)
        def one(call):
            api[classify(call, sane)] += 1
        one()
    counts["api"] = api
    rng = np.random.default_rng(seed)
    counts["logs"] = Counter(log_outcome(p) for p in malformed_logs(folder / "logs", rng, logs))
    counts["toml"] = Counter(toml_outcome(p) for p in mutated_tomls(folder / "toml", rng, tomls))
    if cli:
        counts["cli"] = Counter(cli_outcome(a, folder / f"cli{i}")
                                for i, a in enumerate(CLI_CASES))
    return counts


def report(counts: dict[str, Counter], seconds: float) -> str:
    lines = ["| corpus | cases | typed errors | accepted, sane | bare exceptions | hangs | "
             "silent garbage |", "|---|---|---|---|---|---|---|"]
    total = Counter()
    for name, c in counts.items():
        total.update(c)
        lines.append(f"| {name} | {sum(c.values())} | {c['typed']} | {c['ok']} | {c['bare']} | "
                     f"{c['hang']} | {c['garbage']} |")
    lines.append(f"| all | {sum(total.values())} | {total['typed']} | {total['ok']} | "
                 f"{total['bare']} | {total['hang']} | {total['garbage']} |")
    lines.append(f"\n{seconds:.1f} s")
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover - bench/fuzz.py is the entry point
    start = time.perf_counter()
    print(report(run_corpora(50, 60, 60, False, Path("/tmp/cmmsd-fuzz")),
                 time.perf_counter() - start))


# the command line: every command's every argument given hostile values, one at a time,
# into a valid command (run in one child process, each case timed by an alarm)
HOSTILE_NUMBERS = ["nan", "inf", "-inf", "1e400", "-1", "abc", "", "1e-400", "0x10",
                   "99999999999999999999999"]
HOSTILE_CHOICES = ["bogus", "", "IDEAL"]
HOSTILE_INPUTS = ["{fifo}", "/dev/zero", "/dev/null", "{tmp}", "{tmp}/missing.csv",
                  "{tmp}/garbage.bin", "{tmp}/sparse.csv", "{tmp}/afile"]
HOSTILE_OUTPUTS = ["/dev/zero", "{fifo}", "{tmp}/afile", "/proc/cmmsd-no-such/x"]
HOSTILE_NAMES = ["bogus", "", "../../etc/passwd", "x" * 5000]


def cli_corpus() -> list[list[str]]:
    """Hostile command lines: for each command, a valid base, and each of its arguments
    replaced by the hostile values of its kind ({tmp}, {fifo}: filled in per run)."""
    def variants(base: list[str], option: str, values: list[str]) -> list[list[str]]:
        out = []
        for value in values:
            if option.startswith("@"):  # a positional at that index of the base
                index = int(option[1:])
                out.append(base[:index] + [value] + base[index + 1:])
            elif option in base:
                i = base.index(option)
                out.append(base[:i + 1] + [value] + base[i + 2:])
            else:
                out.append(base + [option, value])
        return out

    vibration = "{tmp}/vibration.csv"
    log, schema = "{tmp}/log.csv", "{tmp}/schema.json"
    commands = {
        ("reproduce", "--quick", "--out", "{tmp}/r"): {
            "--seed": HOSTILE_NUMBERS, "--scenario": HOSTILE_INPUTS,
            "--drive": HOSTILE_CHOICES, "--out": HOSTILE_OUTPUTS},
        ("simulate", "--scenario", "paper-axis", "--out", "{tmp}/s"): {
            "--seed": HOSTILE_NUMBERS, "--scenario": HOSTILE_INPUTS, "--out": HOSTILE_OUTPUTS},
        ("shaper", "--kind", "zv", "--freq", "40", "--out", "{tmp}/sh"): {
            "--kind": HOSTILE_CHOICES, "--freq": HOSTILE_NUMBERS,
            "--damping": HOSTILE_NUMBERS, "--tolerance": HOSTILE_NUMBERS,
            "--out": HOSTILE_OUTPUTS},
        ("resonance", vibration, "--out", "{tmp}/res"): {
            "@1": HOSTILE_INPUTS, "--axis": HOSTILE_CHOICES, "--period": HOSTILE_NUMBERS,
            "--column": HOSTILE_NAMES, "--input-column": HOSTILE_NAMES,
            "--schema": HOSTILE_INPUTS, "--scale": HOSTILE_NUMBERS,
            "--fmin": HOSTILE_NUMBERS, "--fmax": HOSTILE_NUMBERS,
            "--modes": HOSTILE_NUMBERS, "--model": HOSTILE_CHOICES, "--out": HOSTILE_OUTPUTS},
        ("calibrate", vibration, "--out", "{tmp}/cal"): {
            "@1": HOSTILE_INPUTS, "--axis": HOSTILE_CHOICES, "--period": HOSTILE_NUMBERS,
            "--column": HOSTILE_NAMES, "--schema": HOSTILE_INPUTS,
            "--scale": HOSTILE_NUMBERS, "--fmin": HOSTILE_NUMBERS, "--fmax": HOSTILE_NUMBERS,
            "--modes": HOSTILE_NUMBERS, "--model": HOSTILE_CHOICES,
            "--tolerance": HOSTILE_NUMBERS, "--ei-definition": HOSTILE_CHOICES,
            "--vibration-tolerance": HOSTILE_NUMBERS, "--max-smoothing": HOSTILE_NUMBERS,
            "--profile": HOSTILE_CHOICES, "--objective": HOSTILE_CHOICES,
            "--measure": HOSTILE_CHOICES, "--distance": HOSTILE_NUMBERS,
            "--acceleration": HOSTILE_NUMBERS, "--out": HOSTILE_OUTPUTS},
        ("calibrate", "--verify", vibration, vibration, "--shaper", "{tmp}/shaper.toml",
         "--out", "{tmp}/chk"): {
            "@2": HOSTILE_INPUTS, "@3": HOSTILE_INPUTS, "--shaper": HOSTILE_INPUTS,
            "--verify-tolerance": HOSTILE_NUMBERS, "--out": HOSTILE_OUTPUTS},
        ("export", "paper-axis", "--target", "c", "--out", "{tmp}/ex"): {
            "@1": HOSTILE_INPUTS, "--target": HOSTILE_CHOICES, "--out": HOSTILE_OUTPUTS,
            "--precision": HOSTILE_CHOICES, "--distance": HOSTILE_NUMBERS,
            "--v-max": HOSTILE_NUMBERS, "--a-max": HOSTILE_NUMBERS,
            "--shaper": HOSTILE_INPUTS},
        ("export", "{tmp}/session", "--target", "st", "--out", "{tmp}/exs", "--distance",
         "0.9", "--v-max", "2", "--force-limit", "800"): {
            "--distance": HOSTILE_NUMBERS, "--v-max": HOSTILE_NUMBERS,
            "--a-max": HOSTILE_NUMBERS, "--start": HOSTILE_NUMBERS,
            "--force-limit": HOSTILE_NUMBERS, "--drive": HOSTILE_CHOICES},
        ("learn", "{tmp}/new-session", log, "--schema", schema, "--masses", "2",
         "--prior-masses", "100", "10"): {
            "@1": HOSTILE_INPUTS, "@2": HOSTILE_INPUTS, "--schema": HOSTILE_INPUTS,
            "--masses": HOSTILE_NUMBERS, "--prior-masses": HOSTILE_NUMBERS,
            "--bandwidth-hz": HOSTILE_NUMBERS, "--a-max": HOSTILE_NUMBERS,
            "--stiffness": HOSTILE_NUMBERS, "--damping": HOSTILE_NUMBERS},
        ("learn", "{tmp}/new-session-2", log, "--settings", "x.toml"): {
            "--settings": HOSTILE_INPUTS},
        ("session", "show", "{tmp}/session"): {"@2": HOSTILE_INPUTS},
        ("session", "history", "{tmp}/session"): {"@2": HOSTILE_INPUTS},
        ("sweep", "{tmp}/sweep.toml", "--out", "{tmp}/sw"): {
            "@1": HOSTILE_INPUTS, "--out": HOSTILE_OUTPUTS, "--scheduler": HOSTILE_NAMES,
            "--workers": HOSTILE_NUMBERS},
        ("scenario", "show", "paper-axis"): {"@2": HOSTILE_NAMES},
        ("scenario", "check", "{tmp}/afile"): {"@2": HOSTILE_INPUTS},
    }
    corpus = []
    for base, options in commands.items():
        for option, values in options.items():
            corpus += variants(list(base), option, values)
    return corpus


# runs command lines through cmmsd.cli.main in this one child process: stdin is a JSON
# object {"cwd", "seconds", "warm_up": [argv, ...], "cases": [argv, ...]}; each warm-up
# case runs unmeasured (the modules a command imports on first use), then each case under
# an alarm of "seconds", and its result is printed as one JSON line: the exit code (or
# "hang", "exception"), the end of stderr, the seconds, and the growth of the process's
# peak resident size [MB]
CASE_HARNESS = """
import contextlib, io, json, os, resource, signal, sys, time
request = json.loads(sys.stdin.read())
os.chdir(request["cwd"])
from cmmsd.cli import main

class Hang(BaseException):
    pass

def alarm(*_):
    raise Hang()

def run(argv, seconds):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    err = io.StringIO()
    started = time.perf_counter()
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            code = main(argv)
    except Hang:
        code = "hang"
    except SystemExit as stop:
        code = stop.code
    except BaseException as error:
        code = "exception"
        err.write("Traceback: " + type(error).__name__ + ": " + str(error)[:300])
    signal.setitimer(signal.ITIMER_REAL, 0)
    return {"code": code, "stderr": err.getvalue()[-600:],
            "seconds": time.perf_counter() - started,
            "grown_mb": (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024}

signal.signal(signal.SIGALRM, alarm)
for argv in request["warm_up"]:
    run(argv, request["seconds"])
for argv in request["cases"]:
    print(json.dumps(run(argv, request["seconds"])), flush=True)
"""


def run_cases(cases: list[list[str]], cwd: Path, seconds: float,
              warm_up: list[list[str]] = ()) -> list[dict]:
    """Each command line of ``cases`` through :data:`CASE_HARNESS`, in one child process;
    its result per case (a case the child did not answer, because it died, is missing)."""
    import json

    completed = subprocess.run(
        [sys.executable, "-c", CASE_HARNESS],
        input=json.dumps({"cwd": str(cwd), "seconds": seconds, "warm_up": list(warm_up),
                          "cases": cases}),
        capture_output=True, text=True, timeout=seconds * (len(cases) + len(warm_up)) + 600,
        env={**os.environ, "COLUMNS": "200"})
    results = [json.loads(line) for line in completed.stdout.splitlines() if line.strip()]
    if len(results) < len(cases):
        results.append({"code": "died", "stderr": "Traceback: " + completed.stderr[-500:],
                        "seconds": 0.0, "grown_mb": 0.0})
    return results


def cli_folder(folder: Path) -> Path:
    """The inputs the CLI corpus refers to: a FIFO, garbage, a sparse file, a vibration
    record, a log, its schema, a learned session, a sweep file."""
    import json

    folder.mkdir(parents=True, exist_ok=True)
    (folder / "afile").write_text("a file where a folder is asked for")
    (folder / "garbage.bin").write_bytes(bytes(range(256)) * 64)
    with open(folder / "sparse.csv", "wb") as handle:
        handle.truncate(4 << 30)
    if not (folder / "fifo").exists():
        os.mkfifo(folder / "fifo")
    t = np.arange(4096) * 1e-3
    signal_ = np.sin(2 * np.pi * 40 * t) * np.exp(-2 * t) \
        + 0.01 * np.random.default_rng(0).standard_normal(t.size)
    (folder / "vibration.csv").write_text("time,accel\n" + "".join(
        f"{a:.6f},{b:.6f}\n" for a, b in zip(t, signal_)))
    from cmmsd import AccelerationFeedback, Chain, plan_move, simulate
    from cmmsd.io import write_log_csv
    from cmmsd.io.export_files import log_schema_document
    from cmmsd.io.catalog import robustness_sweep
    from cmmsd.io.scenario_files import dumps_toml
    from cmmsd.sim import Sensors

    chain = Chain((200.0, 40.0), (0.95e5,), (80.0,))
    trial = simulate(chain, AccelerationFeedback.from_bandwidth((200.0, 40.0), 62.8),
                     plan_move(0.9, 2.0, 4.0, 34.0), 2500, sensors=Sensors(),
                     rng=np.random.default_rng(1))
    write_log_csv(folder / "log.csv", trial)
    (folder / "schema.json").write_text(json.dumps(log_schema_document(2, 1e-3)))
    (folder / "shaper.toml").write_text('[shaping]\nkind = "zv"\nfrequency_hz = 40.0\n'
                                        'damping = 0.05\n')
    from cmmsd.cli import main

    with open(os.devnull, "w") as quiet:
        import contextlib

        with contextlib.redirect_stdout(quiet), contextlib.redirect_stderr(quiet):
            main(["learn", str(folder / "session"), str(folder / "log.csv"), "--schema",
                  str(folder / "schema.json"), "--masses", "2", "--prior-masses", "100", "10",
                  "--stiffness", "95000", "--damping", "80", "--a-max", "4"])
    document = robustness_sweep(quick=True)
    document["sweep"]["axes"] = document["sweep"]["axes"][:1]
    document["sweep"]["axes"][0]["values"] = [0.0]
    document["scenario"]["iterations"] = 1
    (folder / "sweep.toml").write_text(dumps_toml(document))
    return folder


def cli_outcomes(corpus: list[list[str]], folder: Path, seconds: float = 120.0) -> Counter:
    """Each case of ``corpus`` run by ``cmmsd.cli.main`` in one child process: ``typed``
    (exit 2 with a ``cmmsd: error:`` line, or argparse's usage error), ``ok`` (exit 0, or
    3: a learning update refused as designed), ``bare`` (a traceback or another exit),
    ``hang`` (over ``seconds``)."""
    import json

    cli_folder(folder)
    filled = [[a.replace("{tmp}", str(folder)).replace("{fifo}", str(folder / "fifo"))
               for a in argv] for argv in corpus]
    results = run_cases(filled, folder, seconds)
    counts: Counter = Counter()
    details = []
    for argv, result in zip(corpus, results):
        code, err = result["code"], result["stderr"]
        if code == "hang":
            outcome = "hang"
        elif "Traceback" in err:
            outcome = "bare"
        elif code == 2 and "error:" in err:
            outcome = "typed"
        elif code in (0, 3):
            outcome = "ok"
        else:
            outcome = "bare"
        counts[outcome] += 1
        if outcome in ("bare", "hang"):
            details.append((argv, code, err[-300:]))
    missing = len(corpus) - sum(counts.values())
    if missing:  # the child died: what it did not answer counts as bare
        counts["bare"] += missing
        details.append((corpus[len(corpus) - missing], "died", results[-1]["stderr"]))
    counts.details = details  # type: ignore[attr-defined]
    return counts
