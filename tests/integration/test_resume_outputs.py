"""Outputs that resume (issue 26, item 3): the manifest is written before any output
(state "incomplete") and updated as files land, so a run stopped halfway leaves a
folder its own command writes again without --force, and the stop message says so."""

import json

import pytest

import cmmsd.experiments
from cmmsd.cli import main
from cmmsd.io.outputs import MANIFEST, output_folder


class ReachedTheWork(Exception):
    """Raised where the computation starts: the folder was accepted."""


def test_an_interrupted_reproduce_reruns_into_its_folder(tmp_path, monkeypatch, capsys):
    out = tmp_path / "results"

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cmmsd.experiments, "run_reproduction", interrupted)
    assert main(["reproduce", "--quick", "--out", str(out)]) == 130
    stderr = capsys.readouterr().err
    assert f"run `cmmsd reproduce --quick --out {out}` again" in stderr
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["kind"] == "reproduce" and manifest["state"] == "incomplete"

    def reached(*args, **kwargs):
        raise ReachedTheWork

    monkeypatch.setattr(cmmsd.experiments, "run_reproduction", reached)
    with pytest.raises(ReachedTheWork):  # accepted: the same command, no --force
        main(["reproduce", "--quick", "--out", str(out)])
    # another kind is still refused
    assert main(["loop", "--masses", "200", "40", "--stiffness", "95000", "--no-cascades",
                 "--out", str(out)]) == 2
    assert "kind 'reproduce'" in capsys.readouterr().err


def test_the_manifest_lists_each_file_as_it_lands_and_ends_complete(tmp_path):
    folder = tmp_path / "o"
    with pytest.raises(KeyboardInterrupt):
        with output_folder(folder, "demo") as out:
            out.file("a.txt").write_text("a")
            assert json.loads((folder / MANIFEST).read_text())["files"] == ["a.txt"]
            raise KeyboardInterrupt
    stopped = json.loads((folder / MANIFEST).read_text())
    assert stopped["state"] == "incomplete" and stopped["files"] == ["a.txt"]
    with output_folder(folder, "demo") as out:  # the same kind: written again
        out.file("b.txt").write_text("b")
    done = json.loads((folder / MANIFEST).read_text())
    assert done["state"] == "complete" and done["files"] == ["a.txt", "b.txt"]


def test_the_output_kind_comes_from_the_scenario_s_content_not_its_name(tmp_path, capsys):
    """A robot scenario saved as paper-axis.toml is a robot's output: refused beside a
    paper-axis run, accepted beside a robot run (the help's own example)."""
    assert main(["scenario", "show", "robot"]) == 0
    disguised = tmp_path / "paper-axis.toml"
    disguised.write_text(capsys.readouterr().out)
    robot = tmp_path / "robot-out"
    assert main(["simulate", "--scenario", "robot", "--out", str(robot)]) == 0
    assert main(["simulate", "--scenario", str(disguised), "--out", str(robot)]) == 0
    paper = tmp_path / "paper-out"
    assert main(["simulate", "--scenario", "paper", "--out", str(paper)]) == 0
    capsys.readouterr()
    assert main(["simulate", "--scenario", str(disguised), "--out", str(paper)]) == 2
    assert "kind 'simulate paper-axis'" in capsys.readouterr().err


def test_export_force_replaces_another_kind_and_keeps_the_user_s_files(tmp_path, capsys):
    """Issue 26, item 3: `export --force` replaces an export of another kind, and an
    export with files added keeps them beside the new one; a folder no export wrote is
    refused even with --force."""
    out = tmp_path / "axis-code"
    assert main(["export", "paper-axis", "--target", "c", "--out", str(out)]) == 0
    assert main(["export", "paper-axis", "--target", "st", "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
    (out / "my-notes.txt").write_text("commissioning notes")
    assert main(["export", "paper-axis", "--target", "st", "--out", str(out),
                 "--force"]) == 0
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["kind"] == "export st"
    assert (out / "my-notes.txt").read_text() == "commissioning notes"  # kept
    assert "my-notes.txt" not in manifest["files"] and not any(
        name.endswith(".c") for name in manifest["files"])
    assert not any(p.suffix in (".c", ".h") for p in out.iterdir())  # the C export is gone
    own = tmp_path / "mine"
    own.mkdir()
    (own / "data.csv").write_text("1,2\n")
    capsys.readouterr()
    assert main(["export", "paper-axis", "--target", "c", "--out", str(own), "--force"]) == 2
    assert "no cmmsd export wrote" in capsys.readouterr().err
    assert sorted(p.name for p in own.iterdir()) == ["data.csv"]
