"""`cmmsd loop` (issue 26, item 5): the margins it writes against python-control's, every
force-command loop rebuilt by python-control alone (tests/reference/test_loops.py's
oracle) and its crossings found by scipy's brentq on python-control's own response; the
step figures against python-control's step_info on the same trace."""

import json
import math

import control
import numpy as np
import pytest
import scipy.optimize

from cmmsd.cli import main
from cmmsd.control import AccelerationFeedback, CascadeController
from cmmsd.model import Actuator, Chain

from .test_loops import control_loop

COMMAND = ["loop", "--masses", "200", "40", "--stiffness", "95000", "--bandwidth-hz", "10"]
PERIOD = 1e-3


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("loop") / "loop"
    assert main([*COMMAND, "--out", str(out), "--json"]) == 0
    return out, json.loads((out / "loop.json").read_text())


def controller_of(entry: dict):
    g = entry["gains"]
    if "derivative_gain_n_s_per_m" in g:
        af = AccelerationFeedback.from_bandwidth(tuple(g["masses_kg"]), 2 * math.pi * 10)
        assert af.derivative_gain == pytest.approx(g["derivative_gain_n_s_per_m"], rel=1e-12)
        return af
    return CascadeController(g["position_gain_per_s"], g["velocity_gain_n_s_per_m"],
                             g["integral_time_s"], g["velocity_feedforward"],
                             g["acceleration_feedforward_kg"], g["velocity_filter_s"])


def exact_margins(oracle, period: float):
    """PM, GM and the highest gain crossover of python-control's loop, its crossings
    bracketed on a dense grid and refined by brentq on its exact response."""
    def response(w):
        return complex(oracle(np.exp(1j * w * period)))

    omega = np.linspace(1e-3, math.pi / period * 0.9999, 40000)
    values = np.asarray(oracle(np.exp(1j * omega * period))).ravel()
    gain, imag = np.abs(values) - 1.0, values.imag
    crossovers = [scipy.optimize.brentq(lambda w: abs(response(w)) - 1.0, omega[i], omega[i + 1],
                                        xtol=1e-13)
                  for i in np.flatnonzero(np.sign(gain[:-1]) != np.sign(gain[1:]))]
    phase_crossings = [scipy.optimize.brentq(lambda w: response(w).imag, omega[i],
                                             omega[i + 1], xtol=1e-13)
                       for i in np.flatnonzero(np.sign(imag[:-1]) != np.sign(imag[1:]))]
    pm = min(abs(((math.degrees(np.angle(response(w))) + 360.0) % 360.0) - 180.0)
             for w in crossovers)
    margins_db = [-20 * math.log10(abs(response(w))) for w in phase_crossings
                  if response(w).real < 0 and abs(response(w)) < 1]
    return pm, min(margins_db, default=math.inf), max(crossovers) / (2 * math.pi)


def test_the_command_writes_margins_equal_to_python_control_s(written):
    out, summary = written
    chain = Chain((200.0, 40.0), (95000.0,), (0.0,))
    assert set(summary["controllers"]) == {"af", "pi-paper", "pi-vff", "pi-vff-aff"}
    for name, entry in summary["controllers"].items():
        oracle = control_loop(chain, controller_of(entry), PERIOD, Actuator.realistic())
        pm, gm, crossover = exact_margins(oracle, PERIOD)
        ours = entry["loops"]["force"]
        assert ours["phase_margin_deg"] == pytest.approx(pm, abs=1e-6), name
        assert ours["gain_margin_db"] == pytest.approx(gm, abs=1e-6), name
        assert ours["crossover_hz"] == pytest.approx(crossover, rel=1e-6), name
        # stability: python-control's closed loop's poles against the spectral radius
        poles = control.feedback(oracle, 1).poles()
        assert entry["stable"] == bool(np.all(np.abs(poles) < 1)), name
        assert ours["spectral_radius"] == pytest.approx(np.max(np.abs(poles)), rel=1e-9)
        if name != "af":  # the velocity loop: the position loop open (k_p = 0 in the law)
            cascade = controller_of(entry)

            class OpenPosition:  # the oracle's law reads the kernel's parameters only
                @staticmethod
                def kernel_parameters():
                    return (0.0, *cascade.kernel_parameters()[1:])

            oracle = control_loop(chain, OpenPosition(), PERIOD, Actuator.realistic())
            pm, gm, crossover = exact_margins(oracle, PERIOD)
            ours = entry["loops"]["velocity"]
            assert ours["phase_margin_deg"] == pytest.approx(pm, abs=1e-6), name
            assert ours["gain_margin_db"] == pytest.approx(gm, abs=1e-6), name
            assert ours["crossover_hz"] == pytest.approx(crossover, rel=1e-6), name
    # undamped springs on the realistic drive: AF is unstable (radius 1.00005), and it says
    assert not summary["controllers"]["af"]["stable"]
    assert "**af is UNSTABLE**" in (out / "report.md").read_text()
    for figure in ("bode.png", "nyquist.png", "step.png"):
        assert (out / figure).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the loops as MATLAB state space: python-control's ss of the written matrices has
    # the frequency response of python-control's own loop
    import scipy.io

    mat = scipy.io.loadmat(out / "loops.mat")
    for name, entry in summary["controllers"].items():
        key = f"{name}_force".replace("-", "_")
        system = control.ss(mat[f"{key}_A"], mat[f"{key}_B"], mat[f"{key}_C"], mat[f"{key}_D"],
                            float(mat[f"{key}_Ts"][0, 0]))
        oracle = control_loop(chain, controller_of(entry), PERIOD, Actuator.realistic())
        z = np.exp(1j * np.geomspace(1.0, 3000.0, 50) * PERIOD)
        np.testing.assert_allclose(system(z).ravel(), np.asarray(oracle(z)).ravel(), rtol=1e-8)
    assert mat["plant_A"].shape[0] == mat["plant_A"].shape[1] and "plant_Ts" in mat


def test_the_step_figures_are_python_control_s_step_info(tmp_path):
    from cmmsd.control.loop_study import step_response

    chain = Chain((200.0, 40.0), (95000.0,), (80.0,))
    af = AccelerationFeedback.from_bandwidth((200.0, 40.0), 2 * math.pi * 10)
    step = step_response(chain, af, PERIOD, Actuator.realistic())
    info = control.step_info(step.motor, step.time, yfinal=step.distance)
    assert step.rise_time == pytest.approx(info["RiseTime"], abs=PERIOD)
    assert step.overshoot_pct == pytest.approx(info["Overshoot"], abs=1e-6)
    assert step.settling_time == pytest.approx(info["SettlingTime"], abs=PERIOD)


def test_a_session_s_loops_and_bad_options(tmp_path, capsys):
    from ..integration.test_sessions import section_v_log, section_v_settings
    from cmmsd.sessions import ingest, open_session

    session = open_session(tmp_path / "s", section_v_settings(tmp_path))
    ingest(session, section_v_log(tmp_path, "a.csv", 1))
    assert main(["loop", "--session", str(tmp_path / "s"), "--out", str(tmp_path / "l"),
                 "--no-cascades", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert list(summary["controllers"]) == ["af"] and summary["controllers"]["af"]["stable"]
    assert summary["plant"]["stiffnesses_n_per_m"] == [95000.0]
    assert main(["loop", "--masses", "200", "40", "--out", str(tmp_path / "x")]) == 2
    assert "--stiffness" in capsys.readouterr().err
