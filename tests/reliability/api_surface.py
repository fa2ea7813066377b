"""Every public callable of cmmsd, with one valid call each, and hostile values for its
parameters: the shared strategies of the API fuzz (``test_api_fuzz.py``, bounded and
derandomised, and ``make fuzz``, the long run).

A case replaces one argument of a valid call by a hostile value (a wrong type, an empty
or huge or ragged or complex or object array, NaN and inf, a nested container, None, a
string, a boolean) and classifies the outcome (:func:`fuzzing.classify`): a typed error,
an accepted call with a sane result (no NaN anywhere in it, and the callable's own check),
garbage, a bare exception, or a hang.

Public callables not fuzzed here are listed in :data:`NOT_HERE` with the corpus that
covers them (files and folders: the file corpora and the CLI cases; long runs: the
end-to-end tests)."""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
from hypothesis import strategies as st

from .fuzzing import hostile_numbers

# values where a number, an array, a tuple, an object or a text belongs
hostile_arrays = st.sampled_from([
    np.array([]), np.zeros((0, 3)), np.array([np.nan, 1.0]), np.array([np.inf, 1.0]),
    np.array([1 + 1j, 2.0]), np.array(["a", "b"]), np.array([object(), 1.0], dtype=object),
    np.zeros((2, 2, 2)), np.ones(3), np.full(5, 1e308), np.array([True, False]),
    [[1.0, 2.0], [3.0]], [1.0, "x"], [[[]]], np.array(5.0)])
hostile_containers = st.sampled_from([
    (), [], {}, {"a": 1}, set(), (1.0, (2.0, 3.0)), [None], (None,), ("1", "2"),
    (math.nan,), (math.inf, 1.0), (-1.0, -2.0), (0.0, 0.0), (1e-300,) * 3, (1e300,) * 3,
    tuple(range(200))])
hostile_objects = st.sampled_from([None, object(), "text", b"bytes", "", "nan", True, False,
                                   lambda: 1, type, Ellipsis, 1 + 1j])
hostile_values = st.one_of(hostile_numbers, hostile_arrays, hostile_containers,
                           hostile_objects)


def _no_nan(value, depth: int = 0) -> bool:
    """Whether a result holds no NaN, looking through containers and parameter objects
    (not through arrays of objects, nor deeper than 4 levels)."""
    if depth > 4:
        return True
    if isinstance(value, (bool, np.bool_, str, bytes)) or value is None:
        return True
    if isinstance(value, (float, np.floating)):
        return not math.isnan(value)
    if isinstance(value, np.ndarray):
        return value.dtype.kind not in "fc" or not bool(np.any(np.isnan(value)))
    if isinstance(value, dict):
        return all(_no_nan(v, depth + 1) for v in value.values())
    if isinstance(value, (tuple, list)):
        return all(_no_nan(v, depth + 1) for v in value[:1000])
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return all(_no_nan(getattr(value, f.name), depth + 1) for f in dataclasses.fields(value))
    return True


def sane_modes(result) -> bool:
    """A mode fit's modes are numbers (its model power is NaN outside the band: by
    design), also inside (fit, spectrum) pairs and calibrations."""
    fit = result[0] if isinstance(result, tuple) else getattr(result, "fit", result)
    modes = fit if isinstance(fit, list) else getattr(fit, "modes", ())
    return all(_no_nan(mode) or math.isfinite(mode.frequency) for mode in modes)


def sane_move(move) -> bool:
    return bool(math.isfinite(move.duration) and all(math.isfinite(d) and d >= 0
                                                     for d in move.durations))


@functools.lru_cache(maxsize=1)
def fixtures() -> dict:
    """The valid objects the examples are built from (made once)."""
    from cmmsd import (AccelerationFeedback, Actuator, CascadeController, Chain,
                       MotorFriction, Sensors, plan_move, simulate)
    from cmmsd.analysis import estimate_spectrum, identify_modes
    from cmmsd.learning import ModalMassEstimator
    from cmmsd.trajectory import design_shaper

    chain = Chain((200.0, 40.0), (0.95e5,), (80.0,))
    af = AccelerationFeedback.from_bandwidth((200.0, 40.0), 2 * math.pi * 10)
    cascade = CascadeController.symmetric_optimum(240.0, 1e-3)
    move = plan_move(0.01, 2.0, 4.0, 34.0)
    trial = simulate(chain, af, move, 600, sensors=Sensors(), rng=np.random.default_rng(0))
    rng = np.random.default_rng(1)
    t = np.arange(2048) * 1e-3
    signal = np.sin(2 * math.pi * 40 * t) * np.exp(-t) + 0.01 * rng.standard_normal(t.size)
    spectrum = estimate_spectrum(signal, 1e-3, segment_length=1024)
    fit = identify_modes(spectrum, f_min=20.0, f_max=200.0)
    return {"chain": chain, "af": af, "cascade": cascade, "move": move, "trial": trial,
            "signal": signal, "spectrum": spectrum, "fit": fit,
            "shaper": design_shaper("zv", 40.0), "drive": Actuator(),
            "friction": MotorFriction(1.0, 2.0), "sensors": Sensors(),
            "estimator": lambda: ModalMassEstimator((100.0, 10.0), (50.0, 10.0), 2.0, 0.0, 600)}


def examples() -> list[tuple[str, object, dict, object]]:
    """``(name, callable, valid keyword arguments, extra sanity check or None)``."""
    import cmmsd
    from cmmsd import analysis, calibration, control, learning, model, sim, trajectory
    from cmmsd.export import CascadeExport
    from cmmsd.io import LogSchema, SignalSpec, builtin_schema

    f = fixtures()
    chain, af, cascade, move = f["chain"], f["af"], f["cascade"], f["move"]
    trial, spectrum, fit, shaper = f["trial"], f["spectrum"], f["fit"], f["shaper"]
    a2 = np.zeros((2, 2))
    out = [
        ("Chain", cmmsd.Chain, dict(masses=(200.0, 40.0), stiffnesses=(0.95e5,),
                                    dampings=(80.0,)), None),
        ("Actuator", cmmsd.Actuator, dict(force_limit=800.0, current_loop_time_constant=1e-4,
                                          computation_delay=True), None),
        ("MotorFriction", cmmsd.MotorFriction, dict(coulomb=1.0, viscous=2.0, static=3.0),
         None),
        ("Sensors", cmmsd.Sensors, dict(encoder_resolution=1e-6, accelerometer_noise=0.02,
                                        force_noise=2.0, accelerometer_bias=0.0,
                                        accelerometer_bandwidth=300.0), None),
        ("AccelerationFeedback", cmmsd.AccelerationFeedback,
         dict(masses=(200.0, 40.0), derivative_gain=100.0, proportional_gain=1000.0), None),
        ("AccelerationFeedback.from_bandwidth", cmmsd.AccelerationFeedback.from_bandwidth,
         dict(masses=(200.0, 40.0), bandwidth=62.8, damping_ratio=1.0), None),
        ("CascadeController", cmmsd.CascadeController,
         dict(position_gain=14.0, velocity_gain=3e4, integral_time=0.01,
              velocity_feedforward=True, acceleration_feedforward=10.0,
              velocity_filter=1e-3), None),
        ("CascadeController.symmetric_optimum", cmmsd.CascadeController.symmetric_optimum,
         dict(rigid_mass=240.0, sample_period=1e-3), None),
        ("two_mass_frequency", cmmsd.two_mass_frequency,
         dict(stiffness=1e5, load_mass=40.0, motor_mass=200.0), None),
        ("plan_move", cmmsd.plan_move, dict(distance=0.9, v_max=2.0, a_max=4.0, j_max=34.0,
                                            start=0.0), sane_move),
        ("Path", cmmsd.Path, dict(moves=(move, cmmsd.plan_move(-0.01, 2.0, 4.0, 34.0,
                                                               start=0.01)),
                                  start_times=(0.0, 2.0)), None),
        ("OpenLoopForce", cmmsd.OpenLoopForce, dict(force=np.zeros(10)), None),
        ("TrialSpec", cmmsd.TrialSpec, dict(chain=chain, controller=af, reference=move), None),
        ("simulate", cmmsd.simulate, dict(chain=chain, controller=af, reference=move,
                                          n_samples=300, period=1e-3, step="auto"), None),
        ("simulate_batch", cmmsd.simulate_batch,
         dict(specs=[cmmsd.TrialSpec(chain, af, move)], n_samples=300,
              seeds=np.random.SeedSequence(0)), None),
        ("simulate_in_modes", sim.simulate_in_modes,
         dict(chain=chain, controller=af, reference=move, n_samples=300), None),
        ("check_sampling", sim.check_sampling, dict(chain=chain, period=1e-3), None),
        ("loop_spectral_radius", sim.loop_spectral_radius,
         dict(chain=chain, controller=af, period=1e-3, actuator=f["drive"]), None),
        ("zoh", model.zoh, dict(a=np.array([[0.0, 1.0], [-1.0, 0.0]]),
                                b=np.array([[0.0], [1.0]]), period=1e-3), None),
        ("ParameterMap", cmmsd.ParameterMap,
         dict(coordinates=("x",), grid=(np.array([0.0, 1.0]),),
              masses=np.array([[200.0, 40.0], [200.0, 50.0]]),
              stiffnesses=np.array([[1e5], [1e5]]), dampings=np.array([[80.0], [80.0]])), None),
        ("closed_loop_matrix", control.closed_loop_matrix,
         dict(chain=chain, controller=af, period=1e-3), None),
        ("controller_system", control.controller_system,
         dict(controller=cascade, n_masses=2, period=1e-3), None),
        ("loop_at_force", control.loop_at_force, dict(chain=chain, controller=af, period=1e-3),
         None),
        ("pd_loop", control.pd_loop, dict(chain=chain, controller=af, period=1e-3), None),
        ("position_loop", control.position_loop,
         dict(chain=chain, controller=cascade, period=1e-3), None),
        ("velocity_loop", control.velocity_loop,
         dict(chain=chain, controller=cascade, period=1e-3), None),
        ("plant_with_drive", control.plant_with_drive, dict(chain=chain, period=1e-3), None),
        ("feedforward_loop", control.feedforward_loop,
         dict(chain=chain, controller=af, period=1e-3), None),
        ("spectral_radius", control.spectral_radius, dict(matrix=np.eye(3) * 0.5), None),
        ("DiscreteSystem", control.DiscreteSystem,
         dict(a=np.eye(2) * 0.5, b=np.ones((2, 1)), c=np.ones((1, 2)), d=np.zeros((1, 1)),
              period=1e-3), None),
        ("closed_loop_mode", trajectory.closed_loop_mode,
         dict(a_closed=control.closed_loop_matrix(chain, af, 1e-3), period=1e-3), None),
        ("exact_jerk", trajectory.exact_jerk,
         dict(distance=0.9, v_max=2.0, a_max=4.0, omega=53.4), None),
        ("minimum_time_move", trajectory.minimum_time_move,
         dict(distance=0.9, acceleration=4.0, omega=53.4, damping=0.02), None),
        ("design_shaper", trajectory.design_shaper,
         dict(kind="zvd", frequency=40.0, damping=0.05, tolerance=0.05), None),
        ("Shaper", trajectory.Shaper, dict(amplitudes=(0.5, 0.5), times=(0.0, 0.01)), None),
        ("JerkRamp", trajectory.JerkRamp, dict(duration=0.05), None),
        ("shape_move", trajectory.shape_move, dict(move=move, shaper=shaper), None),
        ("ShapedMove", trajectory.ShapedMove, dict(move=move, shaper=shaper), None),
        ("insensitivity", trajectory.insensitivity, dict(shaper=shaper, frequency=40.0), None),
        ("residual_vibration", trajectory.residual_vibration,
         dict(shaper=shaper, frequencies=np.array([30.0, 40.0]), damping=0.05), None),
        ("worst_residual_vibration", trajectory.worst_residual_vibration,
         dict(shaper=shaper, frequencies=np.array([30.0, 40.0]), damping_range=(0.0, 0.1)),
         None),
        ("plan_synchronized", trajectory.plan_synchronized,
         dict(start=np.zeros(2), target=np.array([0.5, 0.2]), v_max=np.ones(2),
              a_max=np.ones(2) * 4, j_max=np.ones(2) * 40), None),
        ("jerk_for_mode", cmmsd.jerk_for_mode, dict(a_max=4.0, omega_m=53.4), None),
        ("mode_period", trajectory.mode_period, dict(omega_m=53.4), None),
        ("residual_vibration_amplitude", cmmsd.residual_vibration_amplitude,
         dict(a_max=4.0, jerk=34.0, omega_m=53.4), None),
        ("jerk_from_masses", learning.jerk_from_masses,
         dict(masses=(200.0, 40.0), stiffnesses=(0.95e5,), a_max=4.0), None),
        ("StabilityGuard", learning.StabilityGuard,
         dict(stiffnesses=(0.95e5,), dampings=(80.0,), bandwidth=62.8, period=1e-3), None),
        ("StabilityGuard.refusal", learning.StabilityGuard((0.95e5,), (80.0,), 62.8,
                                                           1e-3).refusal,
         dict(candidate=(200.0, 40.0), std=(1.0, 1.0), accepted=(200.0, 40.0)), None),
        ("ModalMassEstimator", learning.ModalMassEstimator,
         dict(initial_masses=(100.0, 10.0), initial_std=(50.0, 10.0), measurement_std=2.0,
              drift_std=0.0, n_samples=600), None),
        ("initial_state", learning.initial_state,
         dict(n_samples=10, masses=(100.0, 10.0), covariance=np.eye(2)), None),
        ("FrictionTerms", learning.FrictionTerms,
         dict(viscous=True, coulomb=True, offset=False, deadband=1e-3), None),
        ("PooledEstimator", learning.PooledEstimator,
         dict(names=["m1", "m2"], prior_mean=[100.0, 10.0], prior_std=[50.0, 10.0],
              measurement_std=2.0), None),
        ("PooledLearner", learning.PooledLearner,
         dict(initial_masses=(100.0, 10.0), mass_std=50.0, measurement_std=2.0), None),
        ("PaperFilter", learning.PaperFilter, dict(estimator=f["estimator"](), cutoff=25.0),
         None),
        ("identification_signals", learning.identification_signals,
         dict(trial=trial, cutoff=100.0, decimation=2, drop=10), None),
        ("observation_matrix", learning.observation_matrix,
         dict(accelerations=np.ones((10, 2)), velocity=np.linspace(-1, 1, 10)), None),
        ("relative_error", learning.relative_error,
         dict(observation=np.ones((10, 2)), force=np.ones(10), parameters=np.ones(2)), None),
        ("regression_signals", learning.regression_signals, dict(trial=trial, cutoff=25.0),
         None),
        ("stop_stage_mean", learning.stop_stage_mean,
         dict(masses=np.ones((10, 2)), time=np.arange(10) * 0.1, start=0.2, end=0.6), None),
        ("overshoot", analysis.overshoot, dict(signal=np.array([0.0, 1.1, 1.0]), start=0.0,
                                               target=1.0), None),
        ("settling_time", analysis.settling_time,
         dict(time=np.arange(4) * 0.1, signal=np.array([0.0, 1.1, 1.0, 1.0]), target=1.0,
              tolerance=0.05), None),
        ("estimate_spectrum", analysis.estimate_spectrum,
         dict(signal=f["signal"], period=1e-3, segment_length=512), None),
        ("spectrum", analysis.spectrum, dict(signal=f["signal"], period=1e-3), None),
        ("identify_modes", analysis.identify_modes,
         dict(spectrum=spectrum, f_min=20.0, f_max=200.0, n_modes=2), sane_modes),
        ("identify_record", analysis.identify_record,
         dict(signal=f["signal"], period=1e-3, f_min=20.0, f_max=200.0), sane_modes),
        ("identify_records", analysis.identify_records,
         dict(signals=[f["signal"], f["signal"]], period=1e-3, f_min=20.0, f_max=200.0),
         sane_modes),
        ("identify_resonances", analysis.identify_resonances,
         dict(signal=f["signal"], period=1e-3, f_min=20.0, f_max=200.0), sane_modes),
        ("MeasuredSpectrum", analysis.MeasuredSpectrum,
         dict(frequencies=np.linspace(0, 100, 11), power=np.ones(11)), None),
        ("remaining_vibration", calibration.remaining_vibration,
         dict(candidate=shaper, frequencies=np.array([30.0, 40.0]),
              weights=np.array([1.0, 2.0]), dampings=np.array([0.0, 0.1])), None),
        ("ReferenceMove", calibration.ReferenceMove, dict(distance=0.05, acceleration=5.0),
         None),
        ("CalibrationSettings", calibration.CalibrationSettings,
         dict(damping_range=(0.0, 0.1), tolerance=0.05), None),
        ("calibrate", calibration.calibrate, dict(spectrum=spectrum, fit=fit),
         sane_modes),
        ("verify_shaping", calibration.verify_shaping,
         dict(before=spectrum, after=spectrum, fit=fit, shaper=shaper), None),
        ("shaping_power_gain", calibration.shaping_power_gain,
         dict(frequencies=np.linspace(0.0, 100.0, 11), shaper=shaper), None),
        ("SignalSpec", SignalSpec, dict(name="x", scale=1.0), None),
        ("LogSchema", LogSchema, dict(signals={"encoder": SignalSpec("x"),
                                               "force": SignalSpec("u")}, period=1e-3), None),
        ("LogSchema.from_dict", LogSchema.from_dict,
         dict(data={"period": 1e-3, "signals": {"encoder": "x", "force": "u"}}), None),
        ("builtin_schema", builtin_schema, dict(name="emps"), None),
        ("CascadeExport", CascadeExport, dict(name="pi-vff", description="the baseline",
                                              controller=cascade), None),
        ("kalman_update", learning.kalman_update, dict(
            state=learning.initial_state(4, (100.0, 10.0), np.eye(2)),
            regressors=np.ones((4, 2)), observations=np.ones(4), measurement_variance=1.0,
            drift_covariance=np.zeros((2, 2))), None),
    ]
    del a2
    return out


def not_here() -> dict[str, str]:
    """The public callables the API corpus does not call, and what covers them."""
    return {
        "read_log, write_log_csv, read_results, write_results, write_text, atomic_path":
            "files: the log and TOML corpora, tests/reliability/test_bounded_inputs.py",
        "sessions (open_session, ingest, save, ...)": "files and folders: the CLI cases, "
            "tests/reliability/test_confinement.py",
        "run_sweep, load_sweep, parse_sweep, ResultStore, connect": "the TOML corpus and the "
            "sweep tests",
        "run_reproduction, run_paper_axis, run_robot_cycle, run_workspace_study, "
        "run_jerk_tuning": "long runs: the end-to-end tests",
        "plotting, render_*_report": "outputs of the runs above: the end-to-end tests",
        "export_from_session, export_from_paper_scenario, ControllerExport": "the export "
            "tests (crafted sessions, hostile names)",
        "results (Trial, BatchResult, LoopMargins, Mode, ModeFit, Candidate, ...)":
            "returned, not called with user values",
    }


def cases_for(example, value_strategy=hostile_values):
    """A strategy of zero-argument calls: ``example`` with one argument replaced."""
    name, function, kwargs, _ = example
    keys = sorted(kwargs)
    return st.tuples(st.sampled_from(keys), value_strategy).map(
        lambda pair: functools.partial(function, **{**kwargs, pair[0]: pair[1]}))


def sane_for(example):
    _, _, _, extra = example

    def sane(result) -> bool:  # the callable's own check replaces the generic one
        return _no_nan(result) if extra is None else bool(extra(result))
    return sane
