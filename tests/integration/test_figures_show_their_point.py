"""Each figure checked for what it must show (issue 12): legends off the data, a top view
with equal scales, sweeps that neither flatter a method by its survivors nor let one
axis's spread swamp the rest, convergence with whole-number ticks and error bars, and a
unit on every axis."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from cmmsd.plotting import figures  # noqa: E402


def _has_unit(label: str) -> bool:
    return "[" in label and label.rstrip().endswith("]") or "[" in label.split("\n")[0]


def test_fig4_legend_is_outside_the_data():
    from cmmsd import plan_move

    fig, ax = plt.subplots()
    figures.plot_reference([plan_move(0.9, 2.0, 4.0, 65.0), plan_move(0.9, 2.0, 4.0, 34.0)], ax)
    fig.canvas.draw()
    legend = ax.get_legend().get_window_extent()
    frame = ax.get_window_extent()
    assert legend.y1 <= frame.y0  # below the axes: it covers no curve
    assert len(ax.get_legend().get_texts()) == 4  # position and acceleration of each move
    plt.close(fig)


def test_path_top_view_has_equal_aspect(tmp_path):
    from cmmsd.experiments import run_robot_cycle
    from cmmsd.io.catalog import load_scenario

    _, scenario, seed = load_scenario("robot", ("simulate-robot",))
    run = run_robot_cycle(scenario, seed=seed)
    captured = {}
    original = figures._save

    def keep(fig, target):
        captured[target.name] = fig
        return target

    figures._save = keep
    try:
        figures.save_simulation_figures(run, tmp_path)
    finally:
        figures._save = original
    top = captured["path.png"].axes[0]
    assert top.get_aspect() == 1.0
    for ax in captured["path.png"].axes + captured["axes.png"].axes:
        assert _has_unit(ax.get_xlabel()) and _has_unit(ax.get_ylabel())
    for fig in captured.values():
        plt.close(fig)


def _summary(reached_paper: int, reached_pooled: int):
    """A grouped sweep summary: the paper's filter reaches 2 % in few runs (fast when it
    does), the pooled learner in all."""
    def cell(value, group, n, missing, mean):
        return {"value": value, "group": group, "points": n + missing, "holds": None,
                "iterations_to_2pct": {"n": n, "missing": missing, "mean": mean, "std": 0.5,
                                       "min": mean, "max": mean},
                "mass_error": {"n": n + missing, "missing": 0, "mean": 0.01, "std": 0.2,
                               "min": 0.0, "max": 1.0}}
    cells = [cell(x, "paper", reached_paper, 10 - reached_paper, 2.0) for x in (0.0, 0.1)] + \
        [cell(x, "pooled", reached_pooled, 10 - reached_pooled, 3.0) for x in (0.0, 0.1)]
    return {"metrics": ["iterations_to_2pct", "mass_error"], "group": "learner",
            "grouped": {"axis.sensors.accelerometer_noise": cells}}


def _shares(fig) -> dict:
    first = fig.axes[0]  # iterations_to_2pct against the noise
    return {bars.get_label(): np.asarray(bars.lines[0].get_ydata())
            for bars in first.containers}


def test_sweep_shows_the_share_reached_not_the_survivors_mean(tmp_path, monkeypatch):
    captured = []
    monkeypatch.setattr(figures, "_save", lambda fig, target: captured.append(fig))
    figures.save_sweep_figure(_summary(reached_paper=2, reached_pooled=10), tmp_path / "s.png")
    fig = captured[-1]
    shown = _shares(fig)
    # the survivors' means (2 against 3 iterations) would flatter the paper's filter
    assert shown["paper"] == pytest.approx([20.0, 20.0])
    assert shown["pooled"] == pytest.approx([100.0, 100.0])
    assert "[%]" in fig.axes[0].get_ylabel()
    # the other metric: bars are standard errors (0.2 / sqrt(10)), not the pooled spread
    second = fig.axes[1]
    segments = np.concatenate([np.asarray(c.get_segments()) for c in second.collections])
    heights = np.abs(segments[:, 1, 1] - segments[:, 0, 1])
    assert heights == pytest.approx(2 * 0.2 / np.sqrt(10), rel=1e-6)
    assert "[-]" in second.get_ylabel() and "[m/s^2]" in second.get_xlabel()
    plt.close(fig)
    # a run that failed never got there either: it counts against the share
    summary = _summary(reached_paper=2, reached_pooled=10)
    for cell in summary["grouped"]["axis.sensors.accelerometer_noise"]:
        cell["points"] += 10  # ten runs of every cell raised
    figures.save_sweep_figure(summary, tmp_path / "s.png")
    assert _shares(captured[-1])["pooled"] == pytest.approx([50.0, 50.0])
    plt.close(captured[-1])


def test_convergence_has_integer_ticks_error_bars_and_units(tmp_path, monkeypatch):
    captured = {}
    monkeypatch.setattr(figures, "_save", lambda fig, target: captured.setdefault("fig", fig))
    history = [{"parameters": {"m1": 95.0 + i, "coulomb": 20.0}, "std": {"m1": 0.5, "coulomb": 1.0},
                **({"mismatch": "x"} if i == 2 else {})} for i in range(3)]
    figures.save_convergence_figure(history, tmp_path / "c.png")
    fig = captured["fig"]
    mass, coulomb = fig.axes
    assert mass.get_ylabel() == "m1 [kg]" and coulomb.get_ylabel() == "coulomb [N]"
    fig.canvas.draw()
    ticks = coulomb.get_xticks()
    assert np.allclose(ticks, np.round(ticks))  # logs are counted, not measured
    bars = np.concatenate([np.asarray(c.get_segments()) for c in mass.collections])
    assert np.abs(bars[:, 1, 1] - bars[:, 0, 1]) == pytest.approx([1.0, 1.0, 1.0])
    assert "model mismatch" in [line.get_label() for line in mass.get_lines()]
    plt.close(fig)


def test_spectrum_and_shaper_axes_carry_units():
    from cmmsd.analysis import identify_resonances
    from cmmsd.trajectory import design_shaper

    rng = np.random.default_rng(0)
    t = np.arange(20_000) * 1e-3
    signal = np.sin(2 * np.pi * 40 * t) + 0.1 * rng.standard_normal(t.size)
    modes, spec = identify_resonances(signal, 1e-3, f_min=5.0, n_modes=1)
    fig, ax = plt.subplots()
    figures.plot_spectrum(spec, modes, ax)
    assert ax.get_xlabel() == "frequency [Hz]" and "PSD [" in ax.get_ylabel()
    plt.close(fig)
    force = rng.standard_normal(t.size)
    response = np.convolve(force, np.exp(-t[:400] * 8) * np.sin(2 * np.pi * 40 * t[:400]))
    modes, spec = identify_resonances(response[:t.size], 1e-3, force, f_min=5.0, n_modes=1)
    fig, ax = plt.subplots()
    figures.plot_spectrum(spec, modes, ax)
    assert spec.kind == "frf" and ax.get_ylabel().startswith("|H|$^2$ [(m/s$^2$/N)")
    plt.close(fig)
    fig, ax = plt.subplots()
    figures.plot_shaper_sensitivity([design_shaper("zv", 10.0)], 10.0, 0.0, ax)
    assert _has_unit(ax.get_xlabel()) and _has_unit(ax.get_ylabel())
    plt.close(fig)
