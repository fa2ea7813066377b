"""The direct-ILC baseline: its convergence condition and its convergence."""

from dataclasses import replace

import numpy as np
import pytest

from cmmsd import CascadeController
from cmmsd.control import feedforward_loop
from cmmsd.experiments.direct import compare_direct_indirect, ilc_response
from cmmsd.experiments.paper import PaperScenario
from cmmsd.model import Actuator
from cmmsd.learning.ilc import InverseModelILC, PDLearningLaw, convergence_margin, loop_response


def true_response(s, cascade):
    return loop_response(*feedforward_loop(s.chain, cascade, s.period), s.period, s.n_samples)


def test_inverse_model_condition_holds_below_the_q_filter():
    # |Q (1 - alpha G_true / G_model)| < 1 where Q passes: the rigid model is good enough
    s = PaperScenario()
    cascade = CascadeController.symmetric_optimum(s.chain.total_mass, s.period)
    model, true = ilc_response(s, cascade), true_response(s, cascade)
    frequencies = np.fft.rfftfreq(2 * s.n_samples, s.period)
    ilc = InverseModelILC(model, s.period, s.n_samples)
    q = 1.0 / (1.0 + (frequencies / ilc.q_cutoff) ** 4)
    with np.errstate(divide="ignore", invalid="ignore"):  # G = 0 at DC (integral action)
        margin = np.abs(q * (1 - ilc.alpha * true / model))
    passband = (frequencies > 0.05) & (frequencies < ilc.q_cutoff)
    assert margin[passband].max() < 1.0


def test_pd_law_margin_is_evaluated_on_the_sampled_loop():
    s = PaperScenario()
    cascade = CascadeController.symmetric_optimum(s.chain.total_mass, s.period)
    margin = convergence_margin(*feedforward_loop(s.chain, cascade, s.period), PDLearningLaw(2e5, 2e3), s.period,
                                np.array([0.5, 1.0, 50.0]))
    assert margin[-1] < 0.1  # the Q filter switches learning off far above its cut-off
    assert np.all(margin > 0)


@pytest.mark.parametrize("drive", ["realistic", "ideal"])
def test_ilc_converges_and_indirect_learning_generalises(drive):
    s = PaperScenario() if drive == "realistic" else replace(PaperScenario(), drive=Actuator())
    result = compare_direct_indirect(s, s.chain.masses, seed=0, iterations=5)
    errors = [row["rms_tracking_error_um"] for row in result["direct_iterations"]]
    assert errors[-1] < errors[0] / 5
    assert all(b < a for a, b in zip(errors, errors[1:]))
    # on a move it did not learn, the learned feed-forward no longer fits (it loses more
    # than 5x of its tracking on the learned move); the learned masses fit every move
    # (within 1.5x), and AF tracks the other move better than the cascade with the stale
    # feed-forward on either drive (14 against 104 um realistic, 51 um ideal). This is
    # the margin-rule baseline's result: the stiffer symmetric-optimum cascade (72 Hz, no
    # velocity filter) on the ideal drive edged out AF there (12 against 14 um).
    learned_direct = errors[-1]
    other = {k: result[k]["rms_tracking_error_um"]
             for k in ("direct_on_other_move", "indirect_on_other_move")}
    assert other["direct_on_other_move"] > 5 * learned_direct
    indirect = result["indirect"]["rms_tracking_error_um"]
    assert other["indirect_on_other_move"] < 1.5 * indirect
    assert other["indirect_on_other_move"] < other["direct_on_other_move"]
