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
import sys
import time
from pathlib import Path

# the modules holding numba kernels (cache=True everywhere)
KERNEL_MODULES = ("cmmsd.sim.kernels", "cmmsd.sim.lockstep", "cmmsd.sim.modal",
                  "cmmsd.model.exponential", "cmmsd.learning.zero_phase",
                  "cmmsd.learning.screening")
# the kernels Python calls (the others are compiled into these, not on their own)
ENTRY_POINTS = ("cmmsd.sim.kernels.build_continuous", "cmmsd.sim.kernels.run_trial",
                "cmmsd.sim.kernels.run_batch", "cmmsd.sim.lockstep.run_lockstep",
                "cmmsd.sim.modal.run_trial_modal", "cmmsd.sim.modal.run_batch_modal",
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


def _exercise() -> None:
    """Every public path on a tiny problem (the types the package passes its kernels)."""
    import numpy as np

    from .. import (AccelerationFeedback, CascadeController, Chain, MotorFriction, Sensors,
                    TrialSpec, plan_move, simulate, simulate_batch)
    from .simulate import simulate_in_modes
    from ..learning.screening import median_filter, window_counts
    from ..learning.zero_phase import zero_phase_lowpass
    from ..model.exponential import expm, expm_stack

    chain = Chain((200.0, 40.0), (0.95e5,), (80.0,))
    long_chain = Chain((200.0, 20.0, 20.0, 20.0), (0.95e5,) * 3, (80.0,) * 3)
    af = AccelerationFeedback.from_bandwidth(chain.masses, 2 * np.pi * 10)
    af_long = AccelerationFeedback.from_bandwidth(long_chain.masses, 2 * np.pi * 10)
    cascade = CascadeController.symmetric_optimum(240.0, 1e-3)
    move = plan_move(0.01, 2.0, 4.0, 34.0)
    sticky = MotorFriction(1.0, 2.0)
    for controller in (af, cascade):
        for friction in (MotorFriction(), sticky):
            simulate(chain, controller, move, 200, friction=friction, sensors=Sensors(),
                     rng=np.random.default_rng(0))
    specs = [TrialSpec(chain, af, move, sticky), TrialSpec(chain, cascade, move)]
    for lockstep in (True, False):
        simulate_batch(specs * 2, 200, seeds=np.random.SeedSequence(0), lockstep=lockstep)
    simulate_batch([TrialSpec(chain, af, move)] * 4, 200, seeds=np.random.SeedSequence(0))
    simulate(long_chain, af_long, move, 200, rng=np.random.default_rng(0))
    simulate_in_modes(long_chain, af_long, move, 200, rng=np.random.default_rng(0))
    simulate_batch([TrialSpec(long_chain, af_long, move)] * 2, 200,
                   seeds=np.random.SeedSequence(0), step="modal")
    x = np.linspace(0.0, 1.0, 200)
    zero_phase_lowpass(2, 25.0, 1000.0, x)
    zero_phase_lowpass(2, 25.0, 1000.0, np.column_stack((x, x)))
    median_filter(x, 5)
    window_counts((x > 0.5).astype(int), 5)
    expm(np.eye(3))
    expm_stack(np.zeros((2, 3, 3)))


def compile_kernels(report=print) -> dict:
    """Compile (or load) every kernel through :func:`_exercise`; returns what was done:
    seconds, whether the cache was already there, the kernels with their number of
    specialisations, and those no path reached."""
    cached = kernels_cached()
    if not cached:
        report(NOTICE + " ...")
    started = time.perf_counter()
    _exercise()
    seconds = time.perf_counter() - started
    kernels = dispatchers()
    compiled = {name: len(d.signatures) for name, d in kernels.items() if d.signatures}
    missed = sorted(name for name in ENTRY_POINTS if not kernels[name].signatures)
    report(f"cmmsd: {len(compiled)} kernels ({sum(compiled.values())} specialisations) "
           f"{'loaded from the cache' if cached else 'compiled'} in {seconds:.1f} s"
           + (f"; reached on first use only: {', '.join(missed)}" if missed else ""))
    return {"seconds": seconds, "cached_before": cached, "kernels": compiled,
            "not_reached": missed}


def main() -> int:
    compile_kernels(lambda line: print(line, file=sys.stderr, flush=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
