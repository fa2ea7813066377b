"""Every `cmmsd ...` line in a command block of README.md and docs/*.md is a command the
CLI accepts as written (issue 26, item 3): its subcommand and options parse, in the
fast suite. tests/integration/test_documented_blocks.py (slow) runs every block end to
end, in order, with the files a user would have."""

import re
import shlex
from pathlib import Path

import pytest

from cmmsd.cli import build_parser

ROOT = Path(__file__).resolve().parents[2]
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def documented_commands():
    for document in DOCUMENTS:
        for block in re.findall(r"```[a-z]*\n(.*?)```", document.read_text(), re.S):
            block = block.replace("\\\n", " ")  # a command continued on the next line
            for line in block.splitlines():
                line = line.strip()
                if not line.startswith("cmmsd "):
                    continue
                # the shell's part: a comment, a pipe, a redirection, a second command
                words = []
                for word in shlex.split(line, comments=True)[1:]:
                    if word in ("|", ">", ">>", "&&", ";") or word.startswith(">"):
                        break
                    words.append(word)
                yield pytest.param(words, id=f"{document.name}: {' '.join(words)}"[:90])


@pytest.mark.parametrize("words", list(documented_commands()))
def test_a_documented_command_parses_as_written(words):
    try:
        args = build_parser().parse_args(words)
    except SystemExit as exit_:
        pytest.fail(f"`cmmsd {' '.join(words)}` is refused by the CLI (exit {exit_.code})")
    assert callable(args.handler)


def test_there_are_documented_commands_to_check():
    assert len(list(documented_commands())) >= 20
