"""`cmmsd resonance` with its defaults on cmmsd's own 2.5 s move log (issue 26, item 9):
the move excites the axis only up to about 8 Hz, below the 12.8 Hz the record's length
sets as the lowest frequency, and the error says so and what works, instead of
"f_min=12.8: must be below f_max = 9.6 Hz" for two values the user never gave."""

from cmmsd.cli import main

from .test_sessions import section_v_log


def test_a_move_log_s_empty_default_band_is_explained(tmp_path, capsys):
    log = section_v_log(tmp_path, "trial.csv", 1)
    assert main(["resonance", str(log), "--out", str(tmp_path / "r")]) == 2
    error = capsys.readouterr().err
    assert "is empty: the record's input excites the axis only up to" in error
    assert "32 / its length, the default --fmin" in error
    assert "--fmin down to 6.4 Hz" in error and "--no-input" in error
    assert not (tmp_path / "r").exists()
