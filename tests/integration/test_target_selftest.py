"""The verification kit on the target (issue 22, item 4): the exported self-test,
cross-compiled with arm-none-eabi-gcc for a Cortex-M4F (float) and a Cortex-M7
(double) and run under qemu-system-arm, replays the simulator's reference vectors
through the exported controllers with the learned gains and passes within its stated
tolerances; on the host too, where an FMA-contracted build is caught by its bit-exact
count.

The target tests need the Debian packages gcc-arm-none-eabi, libnewlib-arm-none-eabi
and qemu-system-arm (.ci/run installs them): they skip, naming what is missing, on a
machine without them, and fail under CI."""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from cmmsd import AccelerationFeedback
from cmmsd.experiments import PaperScenario
from cmmsd.export import export_from_paper_scenario
from cmmsd.export.c_code import generate_c
from cmmsd.export.selftest import SOURCE, generate_selftest, reference_vectors
from cmmsd.export.sil import find_compiler
from ..shared_data import under_ci

SCENARIO = PaperScenario()
TARGET_DIR = Path(__file__).parents[1] / "target"
LINE = re.compile(r"cmmsd selftest (\S+) \((float|double)\): worst (\S+) N of peak (\S+) N, "
                  r"tolerance (\S+) N, (\d+) not bit-exact: (PASS|FAIL)")
# (gcc flags, real type, QEMU machine, QEMU cpu)
TARGETS = {
    "cortex-m4f-float": (["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard",
                          "-mfpu=fpv4-sp-d16"], "float", "mps2-an386", "cortex-m4"),
    "cortex-m7-double": (["-mcpu=cortex-m7", "-mthumb", "-mfloat-abi=hard",
                          "-mfpu=fpv5-d16"], "double", "mps2-an500", "cortex-m7"),
}
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wconversion",
          "-Wshadow", "-Wdouble-promotion", "-O2", "-ffp-contract=off"]


def need(*tools: str) -> None:
    missing = [tool for tool in tools if shutil.which(tool) is None]
    if missing:
        message = (f"{', '.join(missing)} not on this machine (Debian: gcc-arm-none-eabi, "
                   "libnewlib-arm-none-eabi, qemu-system-arm)")
        if under_ci():
            pytest.fail(message + ": CI installs them (.ci/run)")
        pytest.skip(message)


def learned_spec():
    """The Section V export with the learned controller: acceleration feedback on the
    masses the paper's learning converges to (the plant's), its gains 2-4x the first
    guess's, and the three baselines."""
    s = SCENARIO
    spec = export_from_paper_scenario(s, "built-in paper-axis")
    return dataclasses.replace(spec, acceleration_feedback=AccelerationFeedback.from_bandwidth(
        s.chain.masses, s.bandwidth))


@pytest.fixture(scope="module")
def kit(tmp_path_factory) -> Path:
    s = SCENARIO
    spec = learned_spec()
    folder = tmp_path_factory.mktemp("kit")
    for name, text in generate_c(spec, "test").items():
        (folder / name).write_text(text)
    vectors = reference_vectors(spec, s.chain, friction=s.friction, sensors=s.sensors,
                                actuator=s.drive)
    (folder / SOURCE).write_text(generate_selftest(spec, vectors, "test"))
    return folder


def parse(output: str) -> list[tuple]:
    rows = LINE.findall(output)
    assert rows, output
    return rows


def check_rows(rows, real: str) -> None:
    assert {row[0] for row in rows} == {"af", "pi-paper", "pi-vff", "pi-vff-aff"}
    for name, got_real, worst, peak, tolerance, inexact, verdict in rows:
        assert got_real == real and verdict == "PASS", (name, worst, tolerance)
        assert float(worst) <= float(tolerance) and float(peak) > 100.0
        if real == "double":
            assert int(inexact) == 0, name  # bit for bit without contraction


def host_run(kit: Path, tmp_path: Path, real: str, *extra: str) -> str:
    exe = tmp_path / f"selftest-{real}"
    command = [find_compiler(), *STRICT, f"-DCMMSD_REAL={real}", "-DCMMSD_SELFTEST_MAIN",
               *extra, "-I", str(kit), "-o", str(exe), str(kit / "cmmsd_controller.c"),
               str(kit / SOURCE), "-lm"]
    subprocess.run(command, check=True, capture_output=True, text=True)
    return subprocess.run([str(exe)], capture_output=True, text=True, timeout=120).stdout


@pytest.mark.skipif(find_compiler() is None, reason="no C compiler")
@pytest.mark.parametrize("real", ["double", "float"])
def test_the_self_test_passes_on_the_host(kit, tmp_path, real):
    check_rows(parse(host_run(kit, tmp_path, real)), real)


def _host_has_fma() -> bool:
    try:
        return " fma " in Path("/proc/cpuinfo").read_text()
    except OSError:
        return False


@pytest.mark.skipif(find_compiler() is None or not _host_has_fma(),
                    reason="no C compiler, or a CPU without FMA")
def test_a_contracted_build_is_caught_by_the_bit_exact_count(kit, tmp_path):
    rows = parse(host_run(kit, tmp_path, "double", "-mfma", "-ffp-contract=fast"))
    # the run-time check sees the FMAs (measured: 456-1440 of 1512 commands differ, by
    # up to 1.5e-11 of the peak, above the 1e-12 tolerance for three of four)
    assert all(int(row[5]) > 0 for row in rows)


def test_the_float_bound_holds_with_room_and_is_not_vacuous(kit, tmp_path):
    """The error model's bound against the deviation the float build measures."""
    if find_compiler() is None:
        pytest.skip("no C compiler")
    for name, _, worst, peak, tolerance, _, _ in parse(host_run(kit, tmp_path, "float")):
        assert float(worst) > 0.0, name  # single precision is not the double's bits
        # a bound that says something (measured: 2.9-7.0 % of the peak, 6-51x the
        # deviation the float build shows)
        assert float(tolerance) < 0.1 * float(peak), name


@pytest.mark.parametrize("target", sorted(TARGETS))
def test_the_self_test_passes_under_qemu(kit, tmp_path, target, record_property):
    need("arm-none-eabi-gcc", "qemu-system-arm")
    flags, real, machine, cpu = TARGETS[target]
    elf = tmp_path / f"{target}.elf"
    common = ["arm-none-eabi-gcc", *flags, *STRICT, f"-DCMMSD_REAL={real}", "-I", str(kit)]
    # the start-up is test equipment (a vector table holds the stack's address: not ISO C)
    startup = tmp_path / "startup.o"
    subprocess.run(["arm-none-eabi-gcc", *flags, "-O2", "-c", "-o", str(startup),
                    str(TARGET_DIR / "startup.c")], check=True, capture_output=True, text=True)
    built = subprocess.run([*common, "-DCMMSD_SELFTEST_MAIN", "--specs=rdimon.specs",
                            "-T", str(TARGET_DIR / "mps2.ld"), "-o", str(elf), str(startup),
                            str(kit / "cmmsd_controller.c"), str(kit / SOURCE), "-lm"],
                           capture_output=True, text=True)
    assert built.returncode == 0, built.stderr
    run = subprocess.run(["qemu-system-arm", "-machine", machine, "-cpu", cpu, "-nographic",
                          "-semihosting-config", "enable=on,target=native", "-kernel",
                          str(elf)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    check_rows(parse(run.stdout), real)
    # the controller alone: code size and stack of every function (-fstack-usage)
    obj = tmp_path / f"{target}.o"
    subprocess.run([*common, "-fstack-usage", "-c", "-o", str(obj),
                    str(kit / "cmmsd_controller.c")], check=True, capture_output=True,
                   text=True, cwd=tmp_path)
    sizes = subprocess.run(["arm-none-eabi-nm", "--size-sort", "-S", "-t", "d", str(obj)],
                           capture_output=True, text=True, check=True).stdout
    stack = (tmp_path / f"{target}.su").read_text()
    record_property("qemu", run.stdout.strip())
    record_property("sizes", sizes.strip())
    record_property("stack", stack.strip())
    steps = {line.split()[-1]: int(line.split()[1]) for line in sizes.splitlines()
             if line.split()[-1] in ("cmmsd_af_step", "cmmsd_cascade_step")}
    assert set(steps) == {"cmmsd_af_step", "cmmsd_cascade_step"} and max(steps.values()) < 2048
    usage = {line.split("\t")[0].split(":")[-1]: int(line.split("\t")[1])
             for line in stack.splitlines()}
    assert usage["cmmsd_af_step"] <= 64 and usage["cmmsd_cascade_step"] <= 64, usage
    report = Path(os.environ.get("CMMSD_TARGET_REPORT", tmp_path / "report.txt"))
    with open(report, "a", encoding="utf-8") as out:
        out.write(f"== {target}\n{run.stdout}\n{sizes}\n{stack}\n")
    assert np.isfinite(float(parse(run.stdout)[0][2]))


@pytest.mark.skipif(find_compiler() is None, reason="no C compiler")
def test_cmmsd_export_writes_the_kit_and_it_passes(tmp_path):
    from cmmsd.cli import main

    out = tmp_path / "paper-c"
    assert main(["export", "paper-axis", "--target", "c", "--out", str(out)]) == 0
    assert (out / SOURCE).is_file()
    rows = parse(host_run(out, tmp_path, "double"))
    check_rows(rows, "double")
