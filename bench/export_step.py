"""What the exported controller costs on a CPU: ns per call of each generated function,
compiled with the strict flags at -O2, and its static memory; beside it, in the same
run, the simulator's whole closed-loop sample (numba, one thread) and one call of the
generated step from Python through cffi (the software-in-the-loop path).

Run: python bench/export_step.py   (needs a C compiler; prints a message and exits 0
without one)
"""

from __future__ import annotations

import json
import math
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cmmsd.experiments import PaperScenario
from cmmsd.export import export_from_paper_scenario
from cmmsd.export.c_code import generate_c
from cmmsd.export.documents import export_document
from cmmsd.export.sil import STRICT_FLAGS, CompiledController, find_compiler

CALLS = 20_000_000

HARNESS = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "cmmsd_controller.h"

#define TABLE 4096
static cmmsd_reference references[TABLE];
static cmmsd_real encoders[TABLE];
static cmmsd_real accelerations[TABLE][CMMSD_ACCELEROMETER_SLOTS];

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

int main(int argc, char **argv)
{
    long calls = atol(argv[1]), k;
    volatile cmmsd_real sink = 0;
    cmmsd_af_state af;
    cmmsd_cascade_state cascade;
    char row[CMMSD_LOG_ROW_CAPACITY];
    double start, move_ns, af_ns, cascade_ns, log_ns;
    int i;
    for (i = 0; i < TABLE; ++i) {
        cmmsd_move_reference((long)i * CMMSD_MOVE_SAMPLES / TABLE, &references[i]);
        encoders[i] = references[i].position - (cmmsd_real)1e-6 * (cmmsd_real)(i % 7);
        accelerations[i][0] = references[i].acceleration * (cmmsd_real)1.01;
    }
    start = now();
    for (k = 0; k < calls; ++k) {
        cmmsd_reference r;
        cmmsd_move_reference(k % CMMSD_MOVE_SAMPLES, &r);
        sink += r.position;
    }
    move_ns = (now() - start) / (double)calls * 1e9;
    cmmsd_af_init(&af, encoders[0], references[0].position);
    start = now();
    for (k = 0; k < calls; ++k) {
        long j = k & (TABLE - 1);
        sink += cmmsd_af_step(&af, &CMMSD_AF_LEARNED, &references[j], encoders[j],
                              accelerations[j]);
    }
    af_ns = (now() - start) / (double)calls * 1e9;
    cmmsd_cascade_init(&cascade, encoders[0], references[0].position);
    start = now();
    for (k = 0; k < calls; ++k) {
        long j = k & (TABLE - 1);
        sink += cmmsd_cascade_step(&cascade, &CMMSD_CASCADE_PI_VFF, &references[j],
                                   encoders[j]);
    }
    cascade_ns = (now() - start) / (double)calls * 1e9;
    start = now();
    for (k = 0; k < calls / 20; ++k) {
        long j = k & (TABLE - 1);
        sink += (cmmsd_real)cmmsd_log_row(row, (int)sizeof row, k, encoders[j],
                                          references[j].acceleration * (cmmsd_real)300,
                                          references[j].position, accelerations[j]);
    }
    log_ns = (now() - start) / (double)(calls / 20) * 1e9;
    printf("%.3f %.3f %.3f %.3f %lu %lu %lu\n", move_ns, af_ns, cascade_ns, log_ns,
           (unsigned long)sizeof(cmmsd_af_state), (unsigned long)sizeof(cmmsd_cascade_state),
           (unsigned long)sizeof(cmmsd_reference));
    return sink == 12345.0 ? 1 : 0;
}
"""


def object_sizes(compiler: str, folder: Path, real: str) -> tuple[int, int, int]:
    """(text incl. read-only data, data, bss) bytes of the controller's object file."""
    obj = folder / f"controller-{real}.o"
    subprocess.run([compiler, *STRICT_FLAGS, f"-DCMMSD_REAL={real}", "-c", "-o", str(obj),
                    str(folder / "cmmsd_controller.c")], check=True)
    out = subprocess.run(["size", str(obj)], capture_output=True, text=True, check=True).stdout
    text, data, bss = (int(x) for x in out.splitlines()[1].split()[:3])
    return text, data, bss


def simulator_sample_ns(spec, scenario: PaperScenario) -> float:
    """The simulator's whole closed-loop sample (reference, sensors, AF law, metrics,
    exact plant step) in a batch on one thread, ideal sensors."""
    import numba

    from cmmsd import Sensors, TrialSpec, simulate_batch

    numba.set_num_threads(1)
    specs = [TrialSpec(scenario.chain, spec.acceleration_feedback, spec.move, scenario.friction)
             for _ in range(200)]
    n = scenario.n_samples
    seeds = np.random.SeedSequence(1)
    simulate_batch(specs, n, seeds=seeds, sensors=Sensors.ideal())
    best = math.inf
    for _ in range(3):
        start = time.perf_counter()
        simulate_batch(specs, n, seeds=seeds, sensors=Sensors.ideal())
        best = min(best, (time.perf_counter() - start) / (len(specs) * n) * 1e9)
    return best


def cffi_call_ns(folder: Path) -> float:
    compiled = CompiledController.build(folder, "double")
    ffi, lib = compiled.ffi, compiled.lib
    state = ffi.new("cmmsd_af_state *")
    reference = ffi.new("cmmsd_reference *")
    acc = ffi.new("cmmsd_real[]", 1)
    params = ffi.addressof(lib, "CMMSD_AF_LEARNED")
    lib.cmmsd_af_init(state, 0.0, 0.0)
    n = 200_000
    best = math.inf
    for _ in range(3):
        start = time.perf_counter()
        for k in range(n):
            lib.cmmsd_af_step(state, params, reference, 1e-6, acc)
        best = min(best, (time.perf_counter() - start) / n * 1e9)
    return best


def main() -> int:
    compiler = find_compiler()
    if compiler is None:
        print("export_step: skipped, no C compiler (cc, gcc, clang or $CC)")
        return 0
    scenario = PaperScenario()
    spec = export_from_paper_scenario(scenario, "built-in paper-axis")
    folder = Path(tempfile.mkdtemp(prefix="cmmsd-bench-export-"))
    for name, text in generate_c(spec, "bench").items():
        (folder / name).write_text(text)
    (folder / "export.json").write_text(json.dumps(export_document(spec, "c", "bench")))
    (folder / "harness.c").write_text(HARNESS)
    print(f"machine: {platform.machine()}, {platform.processor() or '?'}; compiler "
          f"{subprocess.run([compiler, '--version'], capture_output=True, text=True).stdout.splitlines()[0]}")
    print(f"flags: {' '.join(STRICT_FLAGS)}; {CALLS:,} calls each (the logger: 1/20 of them)")
    results = {}
    for real in ("double", "float"):
        exe = folder / f"harness-{real}"
        subprocess.run([compiler, "-std=c99", "-O2", f"-DCMMSD_REAL={real}", "-I", str(folder),
                        "-o", str(exe), str(folder / "harness.c"),
                        str(folder / "cmmsd_controller.c"), "-lm"], check=True)
        runs = [subprocess.run([str(exe), str(CALLS)], capture_output=True, text=True)
                .stdout.split() for _ in range(3)]
        best = [min(float(r[i]) for r in runs) for i in range(4)]
        sizes = runs[0][4:]
        text, data, bss = object_sizes(compiler, folder, real)
        results[real] = best
        print(f"{real:6s}: move {best[0]:.1f} ns, AF step {best[1]:.1f} ns, cascade step "
              f"{best[2]:.1f} ns, log row {best[3]:.0f} ns per call; state AF {sizes[0]} B, "
              f"cascade {sizes[1]} B, reference {sizes[2]} B; object text+rodata {text} B, "
              f"data {data} B, bss {bss} B")
    sample = simulator_sample_ns(spec, scenario)
    through_cffi = cffi_call_ns(folder)
    move_and_af = results["double"][0] + results["double"][1]
    print(f"simulator's whole closed-loop sample (numba, 1 thread): {sample:.1f} ns; "
          f"generated move + AF step: {move_and_af:.1f} ns, ratio {move_and_af / sample:.2f}x")
    print(f"the AF step called from Python through cffi (the SIL path): {through_cffi:.0f} ns, "
          f"{through_cffi / results['double'][1]:.0f}x the compiled call")
    budget = spec.period * 1e9
    print(f"share of the {spec.period * 1e3:g} ms sample period: move + AF step "
          f"{move_and_af / budget:.2e} (double), "
          f"{(results['float'][0] + results['float'][1]) / budget:.2e} (float)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
