"""The reproduction's figures show what they exist to show, with units on every axis."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from cmmsd.experiments import PaperScenario, run_reproduction  # noqa: E402
from cmmsd.plotting.figures import (plot_jerk_and_servo, plot_motor_position,  # noqa: E402
                                    plot_planner_sensitivity)

# a reproduction of its own (in process, for the figures' objects): 21 s, in make test-all
pytestmark = pytest.mark.slow


BEFORE_TRIALS = []  # the progress messages each time the hook was called


@pytest.fixture(scope="module")
def result():
    messages = []
    return run_reproduction(PaperScenario(n_iterations=4), seed=0, progress=messages.append,
                            before_trials=lambda: BEFORE_TRIALS.append(list(messages)))


def test_the_hook_before_the_trials_is_called_once_after_the_tuning(result):
    # the command line waits there for the kernels it compiles in another process
    assert BEFORE_TRIALS == [["tuning the baselines on the drive",
                              "tuning the baselines of the later studies",
                              "compiling the simulator's kernels"]]


def test_fig6_shows_the_overshoot_it_exists_to_show(result):
    fig, ax = plt.subplots()
    plot_motor_position(result.cascade_bang_bang, result.af_initial, result.af_tuned_servo, 3, ax,
                        others={n: bang for n, (_, bang, _) in result.baselines.items()
                                if n != "pi-vff"})  # as the reproduction draws it
    assert {"pi-paper baseline", "pi-vff-aff baseline"} <= {
        line.get_label() for line in ax.get_lines()}
    low, high = ax.get_ylim()
    assert high >= 1e3 * result.af_initial.motor_overshoot > 1.2  # the 1.3 mm of AF initial
    assert low <= -high + 1e-9
    # scaled to the stop: the 0.2 mm band is at least a twentieth of the frame (the
    # approach once set it to about +-270 mm, issue 25, item 9)
    assert high <= 20 * 0.2
    # everything after the move's end is inside the frame, but for the other baselines,
    # whose slower approach may enter it from below (they do not set the frame)
    for line in (x for x in ax.get_lines() if not x.get_label().endswith(" baseline")):
        t, y = line.get_xdata(), line.get_ydata()
        settled = np.asarray(y)[np.asarray(t) >= result.af_initial.move.duration + 0.05]
        assert settled.size == 0 or np.max(np.abs(settled)) < high
    assert "[mm]" in ax.get_ylabel() and "[s]" in ax.get_xlabel()
    plt.close(fig)


def test_fig9_draws_identical_planners_once_and_clips_no_lobe(result):
    fig, ax = plt.subplots()
    plot_planner_sensitivity(result.planners, result.scenario.a_max, ax)
    curves = [line.get_ydata() for line in ax.get_lines()]
    for i in range(len(curves)):
        for j in range(i):
            assert not np.allclose(curves[i], curves[j], rtol=1e-9, atol=1e-12)
    labels = [line.get_label() for line in ax.get_lines()]
    names = [row.name for row in result.planners.rows]
    assert sorted(n for label in labels for n in label.split(" = ")) == sorted(names)
    assert ax.get_ylim()[1] > max(float(np.max(c)) for c in curves)
    assert "[-]" in ax.get_xlabel() and "%" in ax.get_ylabel()
    plt.close(fig)


def test_fig8_axes_carry_units_and_its_band_shows(result):
    fig, ax = plt.subplots()
    plot_jerk_and_servo(result.af_initial_jerk, result.af_tuned, ax)
    assert "[mm]" in ax.get_ylabel() and "[s]" in ax.get_xlabel()
    assert ax.get_ylim()[1] <= 20 * 2.0  # the 2 mm band, not the approach, sets the scale
    plt.close(fig)


def test_fig7_has_a_panel_per_baseline_with_the_statement_s_verdict(result):
    """Issue 25, item 6: Fig. 7 draws every baseline, each panel titled with the 2 mm
    entries it shows and whether the paper's statement holds for it, as the claims row."""
    from cmmsd.plotting.figures import plot_cascade_load_per_baseline

    fig, axes = plt.subplots(1, len(result.baselines))
    plot_cascade_load_per_baseline(result.baselines, axes)
    for ax, (name, (_, bang, jerk)) in zip(axes, result.baselines.items()):
        title = ax.get_title()
        bang_t = bang.settling["load_2mm"]["from_start"]
        jerk_t = jerk.settling["load_2mm"]["from_start"]
        assert title.startswith(f"{name}: load within 2 mm at {bang_t:.3f} s -> {jerk_t:.3f} s")
        assert ("holds" in title) == (jerk_t < bang_t)
        low, high = ax.get_ylim()
        assert low <= -2.0 and high >= 2.0  # the band is inside the frame
    plt.close(fig)
