"""The exported C against MISRA C:2012 (issue 22, Low): cppcheck's MISRA addon finds no
required-rule violation in any exported variant, and every advisory rule it reports is
one docs/export.md lists with the reason for the deviation. Needs cppcheck (.ci/run
installs it): skips, naming it, on a machine without it, and fails under CI."""

from __future__ import annotations

import dataclasses
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from cmmsd.experiments import PaperScenario
from cmmsd.export import export_from_paper_scenario
from cmmsd.export.c_code import generate_c
from ..shared_data import under_ci

# MISRA C:2012's category of each rule the addon has reported on this code at some time
# (Amendment 2 numbering); a rule missing here fails the test until it is classified
CATEGORY = {"2.3": "advisory", "2.5": "advisory", "8.7": "advisory", "8.9": "advisory",
            "10.1": "required", "10.3": "required", "10.4": "required", "10.6": "required",
            "10.8": "required", "11.4": "advisory", "11.9": "required",
            "12.1": "advisory", "12.3": "advisory", "13.3": "advisory", "14.4": "required",
            "15.5": "advisory", "15.7": "required", "18.4": "advisory", "19.2": "advisory"}
DOCS = Path(__file__).parents[2] / "docs" / "export.md"


def need_cppcheck() -> str:
    path = shutil.which("cppcheck")
    if path is None:
        message = "cppcheck is not installed (Debian package cppcheck)"
        if under_ci():
            pytest.fail(message + ": CI installs it (.ci/run)")
        pytest.skip(message)
    return path


def variants():
    from .test_export import rigid_spec, three_mass_spec

    # the paper axis (AF with an accelerometer, three cascades); a three-mass chain and a
    # rigid axis, prefixed, in float: the generator's other branches (about 27 s each)
    paper = export_from_paper_scenario(PaperScenario(), "built-in paper-axis")
    return {"paper": paper,
            "three masses, prefixed, float": dataclasses.replace(
                three_mass_spec()[0], prefix="axis_x_", precision="float"),
            "rigid": rigid_spec()}


def findings(cppcheck: str, folder: Path) -> dict[str, int]:
    completed = subprocess.run(
        [cppcheck, "--addon=misra", "--std=c99", "-q", "--error-exitcode=0",
         str(next(folder.glob("*.c")))], capture_output=True, text=True, timeout=600)
    rules = re.findall(r"\[misra-c2012-(\d+\.\d+)\]", completed.stdout + completed.stderr)
    assert "misra" not in completed.stderr or rules, completed.stderr[-2000:]
    counts: dict[str, int] = {}
    for rule in rules:
        counts[rule] = counts.get(rule, 0) + 1
    return counts


def documented_deviations() -> set[str]:
    section = DOCS.read_text().split("### MISRA C:2012")[1].split("\n## ")[0]
    return set(re.findall(r"^\| (\d+\.\d+) \|", section, re.M))


@pytest.mark.parametrize("variant", ["paper", "three masses, prefixed, float", "rigid"])
def test_no_required_rule_is_violated_and_every_advisory_one_is_documented(tmp_path,
                                                                          variant):
    cppcheck = need_cppcheck()
    spec = variants()[variant]
    for name, text in generate_c(spec, "test").items():
        (tmp_path / name).write_text(text)
    counts = findings(cppcheck, tmp_path)
    unknown = sorted(set(counts) - set(CATEGORY))
    assert not unknown, f"classify MISRA rules {unknown} (required or advisory)"
    required = {rule: n for rule, n in counts.items() if CATEGORY[rule] == "required"}
    assert not required, (variant, required)
    undocumented = sorted(set(counts) - documented_deviations())
    assert not undocumented, f"advisory rules {undocumented} have no deviation note"


def test_the_check_sees_a_required_rule_violation(tmp_path):
    """The check itself: a planted `if (x)` on a double (rule 14.4) is reported."""
    cppcheck = need_cppcheck()
    (tmp_path / "planted.c").write_text(
        "double f(double x);\ndouble f(double x)\n{\n    double y = 0.0;\n"
        "    if (x) {\n        y = 1.0;\n    }\n    return y;\n}\n")
    assert "14.4" in findings(cppcheck, tmp_path)
