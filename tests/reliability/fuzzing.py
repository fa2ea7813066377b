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
         lambda g: True),
        ("MarginRule", st.builds(lambda a, b, c, d: (lambda: MarginRule(a, b, c, d)), n, n, n, n),
         finite_fields),
        ("simulate", st.builds(
            lambda k, ts, x0: (lambda: _simulate_axis(k, ts, x0)), n, n, t),
         lambda trial: bool(np.all(np.isfinite(trial.positions)))),
        ("SessionSettings", st.builds(
            lambda m, s, r, b: (lambda: SessionSettings(prior_masses=m, prior_std=s,
                                                        measurement_std=r, change_budget=b)),
            t, n, n, n), lambda s: True),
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
