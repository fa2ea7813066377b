"""Compile the numerical kernels once, visibly (issue 24, item 2).

numba compiles each kernel on its first call and keeps the machine code in the
package's ``__pycache__`` (``cache=True``): the first use of a fresh install costs
minutes, every later process loads the code in about a second. Without this module
those minutes fall inside whatever the user ran first, silently. ``python -m
cmmsd.sim.warmup`` (which ``make demo`` and ``make test`` run once per install) calls
every public path on a tiny problem so that each kernel is compiled for the types the
package passes it, says so on one line before it starts, and reports what it
compiled, how long it took, and any kernel no path reached (compiled on its first
use instead). :func:`kernels_cached` says, without compiling anything, whether a
process would have to compile (the command line prints a line when it would).
"""

from __future__ import annotations

import importlib
import os
import sys
import time
from pathlib import Path

# the modules holding numba kernels (cache=True everywhere)
KERNEL_MODULES = ("cmmsd.sim.kernels", "cmmsd.sim.lockstep", "cmmsd.sim.modal",
                  "cmmsd.sim.lockstep_modal",
                  "cmmsd.model.exponential", "cmmsd.learning.zero_phase",
                  "cmmsd.learning.screening")
# the kernels Python calls (the others are compiled into these, not on their own)
ENTRY_POINTS = ("cmmsd.sim.kernels.build_continuous", "cmmsd.sim.kernels.run_trial",
                "cmmsd.sim.kernels.run_batch", "cmmsd.sim.lockstep.run_lockstep",
                "cmmsd.sim.lockstep.run_lockstep_fused",
                "cmmsd.sim.modal.run_trial_modal", "cmmsd.sim.modal.run_batch_modal",
                "cmmsd.sim.lockstep_modal.run_lockstep_modal",
                "cmmsd.model.exponential.expm", "cmmsd.model.exponential.expm_stack",
                "cmmsd.learning.zero_phase._filter_forwards_backwards",
                "cmmsd.learning.screening._median_filter",
                "cmmsd.learning.screening._window_counts")
NOTICE = ("cmmsd: compiling the numerical kernels once for this install (a few minutes "
          "on a fresh machine; later runs load them from the cache in seconds)")


def kernels_cached() -> bool:
    """Whether every kernel module has numba cache index files beside it (numba's
    ``<module>.<function>-<line>.py<version>.nbi``): a cheap test that needs neither
    numba nor the modules imported. A stale index (an edited source) still counts as
    cached here; numba then recompiles that kernel alone."""
    import cmmsd

    root = Path(cmmsd.__file__).parent
    tag = f"py{sys.version_info.major}{sys.version_info.minor}"
    for module in KERNEL_MODULES:
        parts = module.split(".")[1:]
        cache = root.joinpath(*parts[:-1]) / "__pycache__"
        if not any(cache.glob(f"{parts[-1]}.*.{tag}.nbi")):
            return False
    return True


def dispatchers() -> dict[str, object]:
    """Every numba dispatcher of :data:`KERNEL_MODULES`, by qualified name."""
    from numba.core.registry import CPUDispatcher

    found = {}
    for name in KERNEL_MODULES:
        module = importlib.import_module(name)
        for attribute, value in vars(module).items():
            if isinstance(value, CPUDispatcher) and value.py_func.__module__ == name:
                found[f"{name}.{attribute}"] = value
    return found


def _fixtures():
    import numpy as np

    from .. import AccelerationFeedback, CascadeController, Chain, MotorFriction, plan_move

    chain = Chain((200.0, 40.0), (0.95e5,), (80.0,))
    long_chain = Chain((200.0, 20.0, 20.0, 20.0), (0.95e5,) * 3, (80.0,) * 3)
    return dict(chain=chain, long_chain=long_chain,
                af=AccelerationFeedback.from_bandwidth(chain.masses, 2 * np.pi * 10),
                af_long=AccelerationFeedback.from_bandwidth(long_chain.masses, 2 * np.pi * 10),
                cascade=CascadeController.symmetric_optimum(240.0, 1e-3),
                move=plan_move(0.01, 2.0, 4.0, 34.0), sticky=MotorFriction(1.0, 2.0))


def _single_trials() -> None:
    import numpy as np

    from .. import MotorFriction, Sensors, simulate

    f = _fixtures()
    for controller in (f["af"], f["cascade"]):
        for friction in (MotorFriction(), f["sticky"]):
            simulate(f["chain"], controller, f["move"], 200, friction=friction,
                     sensors=Sensors(), rng=np.random.default_rng(0))
    simulate(f["long_chain"], f["af_long"], f["move"], 200, rng=np.random.default_rng(0))


def _batches() -> None:
    import numpy as np

    from .. import TrialSpec, simulate_batch

    f = _fixtures()
    specs = [TrialSpec(f["chain"], f["af"], f["move"], f["sticky"]),
             TrialSpec(f["chain"], f["cascade"], f["move"])]
    simulate_batch(specs * 2, 200, seeds=np.random.SeedSequence(0), lockstep=False)
    _learning()


def _lockstep_and_modes() -> None:
    import numpy as np

    from .. import TrialSpec, simulate_batch
    from ..model import Actuator
    from .simulate import simulate_in_modes

    f = _fixtures()
    # the paper's shape in the fused pass, a drive with a current loop in the pass per phase
    for actuator in (Actuator(), Actuator.realistic()):
        simulate_batch([TrialSpec(f["chain"], f["af"], f["move"])] * 4, 200,
                       seeds=np.random.SeedSequence(0), actuator=actuator)
    simulate_in_modes(f["long_chain"], f["af_long"], f["move"], 200,
                      rng=np.random.default_rng(0))
    simulate_batch([TrialSpec(f["long_chain"], f["af_long"], f["move"])] * 2, 200,
                   seeds=np.random.SeedSequence(0), step="modal", lockstep=False)


def _single_trials_and_lockstep_in_modes() -> None:
    """The single trials' group and the lockstep batch in modes (about 10 s to compile
    on its own, measured): in the first group, since on two cores the third group starts
    only when one of the first two has ended."""
    import numpy as np

    from .. import TrialSpec, simulate_batch

    _single_trials()
    f = _fixtures()
    simulate_batch([TrialSpec(f["long_chain"], f["af_long"], f["move"])] * 2, 200,
                   seeds=np.random.SeedSequence(0), step="modal")


def _learning() -> None:
    import numpy as np

    from ..learning.screening import median_filter, window_counts
    from ..learning.zero_phase import zero_phase_lowpass
    from ..model.exponential import expm, expm_stack

    x = np.linspace(0.0, 1.0, 200)
    zero_phase_lowpass(2, 25.0, 1000.0, x)
    zero_phase_lowpass(2, 25.0, 1000.0, np.column_stack((x, x)))
    median_filter(x, 5)
    window_counts((x > 0.5).astype(int), 5)
    expm(np.eye(3))
    expm_stack(np.zeros((2, 3, 3)))


# every public path on a tiny problem (the types the package passes its kernels), in
# groups that compile independently: on a cold cache each group compiles in its own
# process, so two cores take about half the time (measured: docs in BENCHMARKS.md)
GROUPS = (_single_trials_and_lockstep_in_modes, _batches, _lockstep_and_modes)


def _exercise() -> None:
    for group in GROUPS:
        group()


class BackgroundCompile:
    """The single-trial kernels (:func:`_single_trials`: ``run_trial`` and
    ``build_continuous``, half of a reproduction's cold compile) compiled in another
    process while this one works on, such as the margin rule's tuning, which needs no
    kernel. :meth:`ready` compiles the learners' kernels (:func:`_learning`) here and then
    waits for that process: numba wrote what it compiled to the cache, and this process
    loads it on its first call. Should the other process fail, nothing is lost: this one
    compiles inline what is missing, as without it. Two cores: measured in
    ``bench/cold_start.py``."""

    def __init__(self) -> None:
        import subprocess

        import cmmsd

        root = str(Path(cmmsd.__file__).resolve().parents[1])  # this very package
        path = os.environ.get("PYTHONPATH")
        env = {**os.environ, "PYTHONPATH": root + (os.pathsep + path if path else "")}
        self.process = subprocess.Popen(
            [sys.executable, "-m", "cmmsd.sim.warmup", "--single-trials"], env=env,
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        self.returncode: int | None = None
        self.stderr = ""

    def ready(self) -> None:
        """Compile the learners' kernels here, then wait for the other process (a line
        on standard error if it failed: this process then compiles what it needs)."""
        try:
            _learning()
        finally:
            self.wait()
        if self.returncode != 0:
            last = self.stderr.splitlines()[-1] if self.stderr else "no message"
            print(f"cmmsd: the background compile failed (exit status {self.returncode}: "
                  f"{last}); compiling here instead", file=sys.stderr, flush=True)

    def wait(self) -> None:
        if self.returncode is None:
            _, stderr = self.process.communicate()
            self.returncode = self.process.returncode
            self.stderr = stderr.decode(errors="replace").strip()

    def stop(self) -> None:
        """End the other process if it still runs (an interrupted command)."""
        if self.returncode is None and self.process.poll() is None:
            self.process.kill()
        self.wait()


def _run_group(index: int) -> float:
    started = time.perf_counter()
    GROUPS[index]()
    return time.perf_counter() - started


def compile_kernels(report=print, parallel: bool = True) -> dict:
    """Compile (or load) every kernel through :func:`_exercise`; returns what was done:
    seconds, whether the cache was already there, the kernels with their number of
    specialisations, and those no path reached."""
    cached = kernels_cached()
    started = time.perf_counter()
    workers = min(len(GROUPS), os.cpu_count() or 1)
    if not cached:
        report(NOTICE + (f", in {workers} processes" if parallel and workers > 1 else "")
               + " ...")
        if parallel and workers > 1:
            import concurrent.futures
            import multiprocessing

            context = multiprocessing.get_context("spawn")  # a clean interpreter each
            with concurrent.futures.ProcessPoolExecutor(workers, mp_context=context) as pool:
                list(pool.map(_run_group, range(len(GROUPS))))
    _exercise()  # loads what the processes cached, and compiles anything they did not
    seconds = time.perf_counter() - started
    kernels = dispatchers()
    compiled = {name: len(d.signatures) for name, d in kernels.items() if d.signatures}
    missed = sorted(name for name in ENTRY_POINTS if not kernels[name].signatures)
    report(f"cmmsd: {len(compiled)} kernels ({sum(compiled.values())} specialisations) "
           f"{'ready (loaded from the cache, any stale one recompiled)' if cached else 'compiled'}"
           f" in {seconds:.1f} s"
           + (f"; reached on first use only: {', '.join(missed)}" if missed else ""))
    return {"seconds": seconds, "cached_before": cached, "kernels": compiled,
            "not_reached": missed}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv == ["--single-trials"]:  # BackgroundCompile's process
        _single_trials()
        return 0
    compile_kernels(lambda line: print(line, file=sys.stderr, flush=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
