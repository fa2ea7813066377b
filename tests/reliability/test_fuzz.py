"""The reliability corpora, bounded (``make fuzz`` runs the long version and prints the
counts): hostile arguments to the API's constructors, malformed logs, damaged scenario
files and hostile command lines end in a typed error or a sane result; never a bare
exception, a hang or silent garbage."""

import numpy as np
import pytest

from .fuzzing import (CLI_CASES, api_cases, classify, cli_outcome, log_outcome,
                      malformed_logs, mutated_tomls, toml_outcome)


@pytest.mark.parametrize("name, strategy, sane", api_cases(), ids=lambda x: x if
                         isinstance(x, str) else "")
def test_hostile_arguments_give_typed_errors(name, strategy, sane):
    from hypothesis import given

    outcomes = []

    @given(strategy)
    def one(call):
        outcomes.append(classify(call, sane))

    one()
    assert outcomes and not {"bare", "hang", "garbage"} & set(outcomes), outcomes


def test_malformed_logs_give_typed_errors(tmp_path):
    outcomes = [log_outcome(p) for p in malformed_logs(tmp_path, np.random.default_rng(1), 90)]
    assert outcomes.count("typed") > 60
    assert not {"bare", "hang", "garbage"} & set(outcomes)


def test_damaged_scenario_files_give_typed_errors(tmp_path):
    outcomes = [toml_outcome(p) for p in mutated_tomls(tmp_path, np.random.default_rng(2), 60)]
    assert outcomes.count("typed") > 40
    assert not {"bare", "hang", "garbage"} & set(outcomes)


@pytest.mark.parametrize("arguments", [CLI_CASES[i] for i in (0, 4, 6, 7, 11, 15, 16)],
                         ids=" ".join)
def test_hostile_command_lines_end_in_one_error_line(tmp_path, arguments):
    assert cli_outcome(arguments, tmp_path) == "typed"


@pytest.mark.slow
def test_a_corner_of_the_cli_corpus_ends_in_typed_errors_or_results(tmp_path):
    """Every 25th of the 546 hostile command lines `make fuzz` runs (each command's
    arguments in turn)."""
    from .fuzzing import cli_corpus, cli_outcomes

    counts = cli_outcomes(cli_corpus()[::25], tmp_path, seconds=60)
    assert counts["typed"] >= 15 and not counts["bare"] + counts["hang"], counts.details
