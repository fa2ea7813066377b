"""User text never becomes code: a session folder whose path holds a trigraph line
splice (``??/`` + newline), C and ST comment closers and openers, pragmas and non-ASCII
exports C that compiles to exactly the symbols of a benign export, and ST whose blocks
are exactly the benign ones (issue 27, C)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from hypothesis import given, settings, strategies as st

from cmmsd.cli import main
from cmmsd.export.comments import COMMENT_CHARACTERS, comment_text
from cmmsd.export.sil import find_compiler
from cmmsd.io.export_files import log_schema_document

from .test_export_sessions import S, make_log

COMPILER = find_compiler()
# the attack of the audit: "x*??" "/" "\n" "/" ... re-forms "*/" after the trigraph and
# the line splice; the last part is what would be compiled if the comment closed
HOSTILE_PARTS = ("x*??", "\n", "int cmmsd_injected(void){return 1;} (* *) {attribute} "
                 "*) (* ??= \\ é")


@pytest.fixture(scope="module")
def sessions(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("hostile")
    schema = root / "schema.json"
    schema.write_text(json.dumps(log_schema_document(2, S.period)))
    log = make_log(root / "a.csv", (200.0, 40.0), 1)
    folders = {"benign": root / "benign" / "session",
               "hostile": root.joinpath(*HOSTILE_PARTS)}
    for folder in folders.values():
        assert main(["learn", str(folder), str(log), "--schema", str(schema), "--masses", "2",
                     "--prior-masses", "100", "10", "--stiffness", "95000", "--damping",
                     "80", "--a-max", "4"]) == 0
    return folders


def _export(folder: Path, out: Path, target: str) -> Path:
    assert main(["export", str(folder), "--out", str(out), "--target", target,
                 "--distance", "0.9", "--v-max", "2", "--force-limit", "800"]) == 0
    return out


def _defined_symbols(folder: Path, flags: list[str]) -> set[str]:
    obj = folder / "controller.o"
    subprocess.run([COMPILER, *flags, "-c", "-I", str(folder), "-o", str(obj),
                    str(folder / "cmmsd_controller.c")], check=True, capture_output=True)
    listed = subprocess.run(["nm", "--defined-only", str(obj)], check=True,
                            capture_output=True, text=True).stdout
    return {line.split()[-1] for line in listed.splitlines() if line.strip()}


def test_the_hostile_path_reaches_the_comments_only_as_allowed_characters(sessions, tmp_path):
    out = _export(sessions["hostile"], tmp_path / "c", "c")
    for name in ("cmmsd_controller.h", "cmmsd_controller.c"):
        text = (out / name).read_text(encoding="utf-8")
        assert "??" not in text and "\\\n" not in text and text.isascii()
    header = (out / "cmmsd_controller.h").read_text()
    # the path, each character outside the allow-list one "_" (the line wrapped)
    assert "x___/_/int" in header
    assert "cmmsd_injected(void)_return 1;_ (_ _) _attribute_ _) (_ __= _ _" in header
    block = header[:header.index("*/") + 2]  # the first comment ends where it should
    assert block.count("*/") == 1 and "#ifndef CMMSD_CONTROLLER_H" not in block


@pytest.mark.skipif(COMPILER is None or shutil.which("nm") is None,
                    reason="needs a C compiler and nm")
@pytest.mark.parametrize("flags", [["-std=c99"], ["-std=c11"], ["-std=gnu99", "-trigraphs"],
                                   ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]])
def test_a_hostile_folder_compiles_to_exactly_the_intended_symbols(sessions, tmp_path, flags):
    benign = _defined_symbols(_export(sessions["benign"], tmp_path / "benign", "c"), flags)
    hostile = _defined_symbols(_export(sessions["hostile"], tmp_path / "hostile", "c"), flags)
    assert hostile == benign
    assert "cmmsd_injected" not in hostile and "cmmsd_af_step" in hostile


def test_a_hostile_folder_gives_exactly_the_intended_st_blocks(sessions, tmp_path):
    blark = pytest.importorskip("blark.parse", reason="the ST grammar test needs blark")
    texts = {kind: (_export(folder, tmp_path / kind, "st") / "cmmsd_controller.st").read_text()
             for kind, folder in sessions.items()}
    # the logger's identity line holds the session states' digests (hex only), which differ
    identity = re.compile(r"(IdentityLine : STRING\(255\) := '# cmmsd log: export )"
                          r"[0-9a-f]{16}, session state [0-9a-f]{64}(\$N';)")
    for text in texts.values():
        assert len(identity.findall(text)) == 1
    plain = {kind: identity.sub(r"\1ID\2", text) for kind, text in texts.items()}
    # the hostile path is in the header's comment alone: from the first block on, the
    # text is the benign one character for character (but that identity), so the grammar
    # must read the header and the first block (the whole text: about 70 s)
    first = {kind: text.index("FUNCTION_BLOCK ") for kind, text in plain.items()}
    assert plain["hostile"][first["hostile"]:] == plain["benign"][first["benign"]:]
    assert "{" not in plain["hostile"][:first["hostile"]]  # no pragma in the header
    end = texts["hostile"].index("END_FUNCTION_BLOCK") + len("END_FUNCTION_BLOCK")
    result = blark.parse_source_code(texts["hostile"][:end])
    assert result.exception is None, result.exception
    assert [str(block.children[2]) for block in result.tree.children] == ["FB_JerkLimitedMove"]
    assert re.findall(r"^FUNCTION_BLOCK (\w+)", texts["hostile"], re.M) == [
        "FB_JerkLimitedMove", "FB_MovePlanner", "FB_AccelerationFeedback", "FB_Cascade",
        "FB_TrialLog"]


@settings(max_examples=300, derandomize=True, deadline=None)
@given(st.text())
def test_comment_text_leaves_only_the_allow_list(text):
    safe = comment_text(text)
    assert len(safe) == len(text)
    assert set(safe) <= COMMENT_CHARACTERS
    for token in ("*/", "/*", "(*", "*)", "??", "\\", "{", "}", "\n", "\r"):
        assert token not in safe
