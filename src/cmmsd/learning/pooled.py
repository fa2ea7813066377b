"""A pooled estimator: the masses (and, optionally, the friction) from all samples at once.

The paper's filter sees one scalar equation per sample and iteration. When the masses
vary slowly, or not at all, along the trial, the samples of a trial can be pooled: the
same Kalman filter (prior, measurement variance R, drift Omega per trial) with every
sample of a trial as one vector measurement. In information form the update is
``Lambda += X^T X / R``, ``eta += X^T y / R``: weighted least squares accumulated across
trials. Its regressors may carry friction terms on the motor, ``u = sum m_i a_i +
F_v v_1 + F_c sign(v_1) + offset``, which the paper's regression leaves out.

``identification_signals`` prepares a trial the way the EMPS authors prepare theirs
(IDIM-LS, Janot, Gautier and Brunot 2019): zero-phase Butterworth of the position,
central differences, edges dropped, every column low-passed and decimated.
"""

from __future__ import annotations

from ..boundary import checked, checked_fields

from dataclasses import dataclass

import math

import numpy as np
import scipy.signal

from ..errors import LearningError
from ..sim import Trial
from ..validation import finite_array, float_tuple, positive
from .regression import force_signal
from .zero_phase import zero_phase_lowpass


@checked_fields(LearningError)
@dataclass(frozen=True)
class FrictionTerms:
    """Which friction terms on the motor are estimated with the masses.

    ``deadband`` [m/s]: below this motor speed the Coulomb regressor is 0 (at rest the
    friction is static, anywhere within the break-away force, not F_c sign(v))."""

    viscous: bool = True
    coulomb: bool = True
    offset: bool = True
    deadband: float = 0.0

    def names(self) -> list[str]:
        return [name for name, on in (("viscous", self.viscous), ("coulomb", self.coulomb),
                                      ("offset", self.offset)) if on]


@checked(LearningError)
def observation_matrix(accelerations: np.ndarray, velocity: np.ndarray,
                       terms: FrictionTerms | None = None) -> tuple[np.ndarray, list[str]]:
    """``[a_1 to a_N, (v_1), (sign v_1), (1)]`` and the names of its columns."""
    a = np.asarray(accelerations, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    a = finite_array("accelerations", a, LearningError, shape=(None, None))
    if a.shape[0] == 0 or a.shape[1] == 0:
        raise LearningError("accelerations", f"shape {a.shape}",
                            "must be (samples, masses), neither empty")
    columns = [a[:, i] for i in range(a.shape[1])]
    names = [f"m{i + 1}" for i in range(a.shape[1])]
    if terms is not None:
        v = finite_array("velocity", velocity, LearningError, shape=(a.shape[0],))
        for name in terms.names():
            sliding = np.sign(v) * (np.abs(v) > terms.deadband)
            columns.append({"viscous": v, "coulomb": sliding, "offset": np.ones_like(v)}[name])
            names.append(name)
    return np.column_stack(columns), names


@checked(LearningError)
def identification_signals(trial: Trial, terms: FrictionTerms | None = None,
                           cutoff: float = 100.0, decimation: int = 10, drop: int = 49,
                           moving_only: bool = False, exclude: np.ndarray | None = None,
                           ) -> tuple[np.ndarray, list[str], np.ndarray]:
    """The observation matrix, its column names and the force of one trial, for pooled
    estimation: ``u = X theta``.

    The encoder is low-passed (zero-phase 4th-order Butterworth at ``cutoff`` [Hz]; the
    EMPS authors use 5 x their 20 Hz position-loop bandwidth) and differentiated by
    central differences; the accelerometers and the force get the same low-pass (the
    force of a simulated trial, held over each sample, is first centred on the sample
    instants, see ``force_signal``); the observation matrix
    is formed at the full rate (sign(v) included), ``drop`` samples are cut at each end
    against edge effects, and every column and the force are low-passed and decimated by
    ``decimation`` (zero phase). With ``moving_only``, samples where the motor is slower
    than ``terms.deadband`` are left out (their static friction is unknown); samples
    flagged in ``exclude`` (faulty sensors) are left out too.
    """
    observation, names, force, _ = identification_samples(
        trial, terms, cutoff, decimation, drop, moving_only, exclude)
    return observation, names, force


def identification_samples(trial: Trial, terms: FrictionTerms | None = None,
                           cutoff: float = 100.0, decimation: int = 10, drop: int = 49,
                           moving_only: bool = False, exclude: np.ndarray | None = None,
                           ) -> tuple[np.ndarray, list[str], np.ndarray, np.ndarray | None]:
    """``identification_signals`` and, without decimation, the indices of the trial's
    samples the rows come from (None with decimation), so that each row can be tagged
    with where in the workspace it was taken."""
    fc = positive("cutoff", cutoff, LearningError)
    if fc >= 0.5 / trial.period:
        raise LearningError("cutoff", fc, f"must be below the Nyquist frequency {0.5 / trial.period} Hz")
    if fc < 1.0 / (trial.n_samples * trial.period):
        raise LearningError("cutoff", fc, "must be at least 1 / the trial's duration "
                            f"({1.0 / (trial.n_samples * trial.period):.4g} Hz): a filter "
                            "slower than the record cannot be designed")
    if isinstance(decimation, bool) or not isinstance(decimation, int) or decimation < 1:
        raise LearningError("decimation", decimation, "must be an integer >= 1")
    if isinstance(drop, bool) or not isinstance(drop, int) or drop < 0:
        raise LearningError("drop", drop, "must be an integer >= 0 (samples cut at each end)")
    if trial.n_samples <= 2 * drop + 64 * decimation:
        raise LearningError("trial.n_samples", trial.n_samples,
                            f"must exceed {2 * drop + 64 * decimation} for this preprocessing")
    # the same low-pass on every signal, the force included, keeps u = X theta true for
    # constant parameters; one call on the stacked columns (each column's result is the
    # same as alone, and the filter's start-up is computed once)
    filtered = zero_phase_lowpass(4, fc, 1.0 / trial.period, np.column_stack(
        (trial.encoder, trial.accelerometers, force_signal(trial))))
    position, others, force = filtered[:, 0], filtered[:, 1:-1], filtered[:, -1].copy()
    velocity = np.gradient(position, trial.period)
    acceleration = np.gradient(velocity, trial.period)
    observation, names = observation_matrix(np.column_stack((acceleration, others)), velocity,
                                            terms)
    keep = np.zeros(trial.n_samples, dtype=bool)
    keep[drop:trial.n_samples - drop] = True
    if moving_only and terms is not None:
        keep &= np.abs(velocity) > terms.deadband
    if exclude is not None:
        keep &= ~np.asarray(exclude, dtype=bool)
    if decimation > 1 and moving_only:
        raise LearningError("moving_only", moving_only, "cannot be combined with decimation")
    observation, force = observation[keep], force[keep]
    if decimation > 1:
        observation = scipy.signal.decimate(observation, decimation, ftype="iir", axis=0,
                                            zero_phase=True)
        force = scipy.signal.decimate(force, decimation, ftype="iir", zero_phase=True)
        return observation, names, force, None
    return observation, names, force, np.flatnonzero(keep)


@dataclass(frozen=True, eq=False)
class PooledState:
    """Estimates after ``iterations`` trials: ``mean`` (p,), ``information`` (p, p)
    (inverse covariance), column ``names``, and the number of equations seen."""

    mean: np.ndarray
    information: np.ndarray
    names: tuple[str, ...]
    n_equations: int = 0
    iterations: int = 0

    @property
    def covariance(self) -> np.ndarray:
        return np.linalg.inv(self.information)

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))

    def as_dict(self) -> dict[str, float]:
        return dict(zip(self.names, (float(x) for x in self.mean)))


@checked_fields(LearningError)
class PooledEstimator:
    """Weighted least squares across trials, as a Kalman filter over trials.

    Args:
        names: the parameters (columns of the observation matrix).
        prior_mean, prior_std: the prior per parameter.
        measurement_std: sqrt(R) of one sample's equation [N].
        drift_std: per-trial drift of each parameter (Omega's diagonal square roots).
        prior_information: a full prior information matrix (p, p) instead of
            ``diag(1 / prior_std**2)``, for priors that couple parameters (a smooth map).
    """

    def __init__(self, names: list[str], prior_mean, prior_std, measurement_std: float,
                 drift_std=0.0, prior_information: np.ndarray | None = None) -> None:
        p = len(names)
        mean = np.array(float_tuple("prior_mean", prior_mean, LearningError, length=p))
        std = np.array(float_tuple("prior_std", prior_std, LearningError, length=p))
        if np.any(std <= 0):
            raise LearningError("prior_std", tuple(std), "must all be > 0")
        if prior_information is None:
            prior_information = np.diag(1.0 / std**2)
        else:
            prior_information = finite_array("prior_information", prior_information,
                                             LearningError, shape=(p, p))
            try:
                np.linalg.cholesky(0.5 * (prior_information + prior_information.T))
            except np.linalg.LinAlgError:
                raise LearningError("prior_information", "matrix",
                                    "must be symmetric positive definite") from None
        measurement_std = positive("measurement_std", measurement_std, LearningError)
        if not math.isfinite(measurement_std * measurement_std) or measurement_std < 1e-150:
            raise LearningError("measurement_std", measurement_std, "must be within "
                                "[1e-150, 1e150] (its square must be a float)")
        self.measurement_variance = measurement_std * measurement_std
        drift = np.broadcast_to(np.asarray(drift_std, dtype=float), (p,))
        if np.any(drift < 0) or not np.all(np.isfinite(drift)):
            raise LearningError("drift_std", drift_std, "must be >= 0")
        self.drift = np.diag(drift**2)
        self.state = PooledState(mean=mean, information=np.array(prior_information, dtype=float),
                                 names=tuple(names))

    def update(self, observation: np.ndarray, force: np.ndarray) -> PooledState:
        s = self.state
        p = len(s.names)
        x = finite_array("observation", observation, LearningError, shape=(None, p))
        y = finite_array("force", force, LearningError, shape=(x.shape[0],))
        information = s.information
        if np.any(self.drift):  # the drift since the last trial, in covariance form
            information = np.linalg.inv(np.linalg.inv(information) + self.drift)
        eta = information @ s.mean + x.T @ y / self.measurement_variance
        information = information + x.T @ x / self.measurement_variance
        information = 0.5 * (information + information.T)
        mean = np.linalg.solve(information, eta)
        self.state = PooledState(mean=mean, information=information, names=s.names,
                                 n_equations=s.n_equations + x.shape[0],
                                 iterations=s.iterations + 1)
        return self.state

    def condition_number(self) -> float:
        """How separately the data excite the parameters (1 = perfectly)."""
        d = np.sqrt(np.diag(self.state.information))
        return float(np.linalg.cond(self.state.information / np.outer(d, d)))


@checked(LearningError)
def relative_error(observation: np.ndarray, force: np.ndarray, parameters: np.ndarray) -> float:
    """``||y - X theta|| / ||y||``, the EMPS authors' relative error."""
    force = finite_array("force", force, LearningError, shape=(None,))
    observation = finite_array("observation", observation, LearningError,
                               shape=(force.size, None))
    parameters = finite_array("parameters", parameters, LearningError,
                              shape=(observation.shape[1],))
    scale = np.linalg.norm(force)
    if not scale > 0:
        raise LearningError("force", "all zeros", "must not be zero everywhere (it divides)")
    residual = force - observation @ parameters
    return float(np.linalg.norm(residual) / scale)
