"""`cmmsd resonance` with its defaults on cmmsd's own 2.5 s move log (issue 26, item 9):
the move excites the axis only up to about 8 Hz, below the 12.8 Hz the record's length
sets as the lowest frequency, and the error says so and what works, instead of
"f_min=12.8: must be below f_max = 9.6 Hz" for two values the user never gave; read as
a PSD alone it reports no "modes" in the noise floor."""

from cmmsd.cli import main

from .test_sessions import section_v_log


def test_a_move_log_s_empty_default_band_is_explained(tmp_path, capsys):
    log = section_v_log(tmp_path, "trial.csv", 1)
    assert main(["resonance", str(log), "--out", str(tmp_path / "r")]) == 2
    error = capsys.readouterr().err
    assert "is empty: the record's input excites the axis only up to" in error
    assert "32 / its length, the default --fmin" in error
    # no --fmin can help below that top (stop 31's advice "--fmin down to 6.4 Hz" failed)
    assert "--fmin down to" not in error and "a record of at least 6 s" in error
    assert "--no-input" in error
    assert not (tmp_path / "r").exists()


def test_a_move_log_read_as_a_psd_reports_no_mode_in_the_noise_floor(tmp_path, capsys):
    """Before: 69.6 +- 52 Hz and 370 +- 64 Hz "modes" in a flat floor."""
    log = section_v_log(tmp_path, "trial.csv", 1)
    for extra in ([], ["--fmin", "6.4"]):
        assert main(["resonance", str(log), "--no-input", "--out", str(tmp_path / "r")]
                    + extra) == 2
        error = capsys.readouterr().err
        assert "no peak above the noise" in error and "not resonances" in error
    assert not (tmp_path / "r").exists()
