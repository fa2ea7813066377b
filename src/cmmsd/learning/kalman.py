"""The per-sample Kalman filter of Theorem 2, eqs. (3)-(4).

At every sample time t of the repeated trial, one small filter estimates the modal
masses from the scalar equation ``u(t) = a(t)^T M(t) + noise`` with ``a = (x_1'', ..,
x_N'')``; its "time" is the iteration number k. Following the equations (not the
theorem's wording, see the paper README): R is the measurement-noise variance in the
gain's denominator, Omega the per-iteration drift covariance of the masses added to P.

All samples are updated at once (vectorised). Two algebraically equal forms of eq. (4)
are offered:

- ``"square_root"`` (default): the state keeps a factor ``S`` with ``P = S S^T``; the
  measurement update is Potter's square-root form for a scalar observation and the drift
  ``Omega`` is added by a QR factorisation of ``[S^T; Omega^(1/2)]``. P stays symmetric
  positive semidefinite by construction.
- ``"joseph"``: ``P+ = (I - K a^T) P (I - K a^T)^T + K R K^T + Omega`` on P itself, as
  filterpy does. It is exact in exact arithmetic but, measured here, loses positive
  definiteness in double precision when the regressors of successive iterations are
  nearly collinear (the usual case when a trial is repeated; see
  tests/properties/test_kalman.py), which is why it is not the default.
"""

from __future__ import annotations

from ..boundary import checked, checked_fields

from dataclasses import dataclass
from typing import Literal

import math

import numpy as np

from ..errors import LearningError
from ..validation import finite_array, float_tuple, positive

UpdateForm = Literal["square_root", "joseph"]


@dataclass(frozen=True, eq=False)
class EstimatorState:
    """Per-sample estimates after ``iterations`` updates.

    Attributes:
        masses: ``(n_samples, N)`` estimated modal masses [kg].
        factors: ``(n_samples, N, N)`` square-root factors ``S`` of the error covariances,
            ``P = S S^T`` [kg].
        iterations: number of updates applied.
    """

    masses: np.ndarray
    factors: np.ndarray
    iterations: int = 0

    @classmethod
    def from_covariances(cls, masses: np.ndarray, covariances: np.ndarray,
                         iterations: int = 0) -> "EstimatorState":
        try:
            factors = np.linalg.cholesky(np.asarray(covariances, dtype=float))
        except np.linalg.LinAlgError:
            raise LearningError("covariances", "matrix not positive definite",
                                "must be symmetric positive definite") from None
        return cls(masses=np.asarray(masses, dtype=float), factors=factors,
                   iterations=iterations)

    @property
    def covariances(self) -> np.ndarray:
        """``(n_samples, N, N)`` error covariances ``P = S S^T`` [kg^2] (exactly symmetric)."""
        return np.einsum("kij,klj->kil", self.factors, self.factors)


MAX_SAMPLES = 10**8  # samples of one trial at most (10^5 s at 1 kHz)


@checked(LearningError)
def initial_state(n_samples: int, masses: tuple[float, ...] | np.ndarray,
                  covariance: np.ndarray) -> EstimatorState:
    """The same prior at every sample."""
    if n_samples < 1 or n_samples > MAX_SAMPLES:
        raise LearningError("n_samples", n_samples, f"must be in [1, {MAX_SAMPLES}]")
    m = finite_array("masses", masses, LearningError, shape=(None,))
    if m.size == 0 or np.any(m <= 0):
        raise LearningError("masses", m.tolist(), "must be at least one mass, each > 0 kg")
    p = finite_array("covariance", covariance, LearningError, shape=(m.size, m.size))
    if not np.allclose(p, p.T) or np.any(np.linalg.eigvalsh(0.5 * (p + p.T)) < 0):
        raise LearningError("covariance", "(matrix)", "must be symmetric positive "
                            "semi-definite")
    return EstimatorState.from_covariances(np.tile(m, (n_samples, 1)),
                                           np.tile(p, (n_samples, 1, 1)))


@checked(LearningError)
def kalman_update(state: EstimatorState, regressors: np.ndarray, observations: np.ndarray,
                  measurement_variance: float | np.ndarray, drift_covariance: np.ndarray,
                  form: UpdateForm = "square_root") -> EstimatorState:
    """One iteration of eqs. (3)-(4) at every sample.

    Args:
        state: estimates and covariance factors after iteration k.
        regressors: ``(n_samples, N)`` accelerations ``X''^{k+1}(t)`` [m/s^2].
        observations: ``(n_samples,)`` ``H^{k+1}(t)``, the motor force [N].
        measurement_variance: R [N^2], scalar or per sample ``(n_samples,)``, > 0.
        drift_covariance: Omega ``(N, N)`` [kg^2] added to P after the update.
        form: "square_root" (default) or "joseph", see the module notes.
    """
    m, s = state.masses, state.factors
    n_samples, n = m.shape
    a = finite_array("accelerations", regressors, LearningError, shape=(n_samples, n))
    h = finite_array("force", observations, LearningError, shape=(n_samples,))
    variance = np.asarray(measurement_variance, dtype=float)
    if variance.shape not in ((), (n_samples,)):
        raise LearningError("measurement_variance", f"shape {variance.shape}",
                            f"must be a scalar or ({n_samples},)")
    r = np.broadcast_to(variance, (n_samples,))
    if not np.all((r > 0) & np.isfinite(r)):
        raise LearningError("measurement_variance", measurement_variance, "must be > 0, finite")
    omega = finite_array("drift_covariance", drift_covariance, LearningError, shape=(n, n))
    innovation = h - np.einsum("ki,ki->k", a, m)
    if form == "square_root":
        phi = np.einsum("kji,kj->ki", s, a)  # S^T a
        innovation_variance = r + np.einsum("ki,ki->k", phi, phi)
        gain = np.einsum("kij,kj->ki", s, phi) / innovation_variance[:, None]
        gamma = 1.0 / (1.0 + np.sqrt(r / innovation_variance))
        factors = s - gamma[:, None, None] * gain[:, :, None] * phi[:, None, :]  # Potter
        if np.any(omega != 0.0):
            root = _psd_root(omega)
            stacked = np.concatenate(
                (np.transpose(factors, (0, 2, 1)), np.broadcast_to(root.T, (n_samples, n, n))),
                axis=1)
            upper = np.linalg.qr(stacked, mode="r")  # P + Omega = R^T R
            factors = np.transpose(upper, (0, 2, 1))
    elif form == "joseph":
        p = state.covariances
        pa = np.einsum("kij,kj->ki", p, a)
        innovation_variance = r + np.einsum("ki,ki->k", a, pa)
        gain = pa / innovation_variance[:, None]
        i_ka = np.eye(n)[None, :, :] - gain[:, :, None] * a[:, None, :]
        p = (np.einsum("kij,kjl,kml->kim", i_ka, p, i_ka)
             + r[:, None, None] * gain[:, :, None] * gain[:, None, :] + omega[None, :, :])
        p = 0.5 * (p + np.transpose(p, (0, 2, 1)))
        return EstimatorState.from_covariances(m + gain * innovation[:, None], p,
                                               state.iterations + 1)
    else:
        raise LearningError("form", form, "must be 'square_root' or 'joseph'")
    return EstimatorState(masses=m + gain * innovation[:, None], factors=factors,
                          iterations=state.iterations + 1)


def _psd_root(matrix: np.ndarray) -> np.ndarray:
    """A square root ``L`` with ``L L^T = matrix`` for a positive semidefinite matrix."""
    values, vectors = np.linalg.eigh(matrix)
    if np.any(values < -1e-12 * max(1.0, float(np.abs(values).max()))):
        raise LearningError("drift_covariance", matrix.tolist(), "must be positive semidefinite")
    return vectors * np.sqrt(np.clip(values, 0.0, None))


@checked_fields(LearningError)
class ModalMassEstimator:
    """The per-sample filter of Theorem 2 with its settings and its current state.

    Args:
        initial_masses: prior ``m_1 .. m_N`` [kg] (the paper starts from (100, 10)).
        initial_std: prior standard deviation of each mass [kg] (diagonal P^0).
        measurement_std: standard deviation of one sample's force equation, sqrt(R) [N].
        drift_std: per-iteration drift of each mass, sqrt of Omega's diagonal [kg].
        n_samples: samples per trial (the same at every iteration).
        form: how eq. (4) is computed, "square_root" (default) or "joseph".

    ``update(accelerations, force)`` applies eqs. (3)-(4) to one trial and returns the
    new :class:`EstimatorState`; the state is a value, replaced at every update.
    """

    def __init__(self, initial_masses: tuple[float, ...], initial_std: tuple[float, ...],
                 measurement_std: float, drift_std: tuple[float, ...] | float,
                 n_samples: int, form: UpdateForm = "square_root") -> None:
        masses = float_tuple("initial_masses", initial_masses, LearningError, min_length=1)
        for i, value in enumerate(masses):
            if value <= 0.0:
                raise LearningError(f"initial_masses[{i}]", value, "must be > 0 kg")
        n = len(masses)
        std = float_tuple("initial_std", initial_std, LearningError, length=n)
        for i, value in enumerate(std):
            if value <= 0.0:
                raise LearningError(f"initial_std[{i}]", value, "must be > 0 kg")
        drift = (float_tuple("drift_std", drift_std, LearningError, length=n)
                 if np.ndim(drift_std) else (float(drift_std),) * n)
        for i, value in enumerate(drift):
            if not value >= 0.0:
                raise LearningError(f"drift_std[{i}]", value, "must be >= 0 kg")
        measurement_std = positive("measurement_std", measurement_std, LearningError)
        if not math.isfinite(measurement_std * measurement_std) or measurement_std < 1e-150:
            raise LearningError("measurement_std", measurement_std, "must be within "
                                "[1e-150, 1e150] (its square must be a float)")
        self.measurement_variance = measurement_std * measurement_std
        self.drift_covariance = np.diag(np.square(drift))
        if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) \
                or n_samples < 1:
            raise LearningError("n_samples", n_samples, "must be an integer >= 1")
        if form not in ("square_root", "joseph"):
            raise LearningError("form", form, "must be 'square_root' or 'joseph'")
        self.form: UpdateForm = form
        self.prior_masses = np.asarray(masses)
        self.prior_covariance = np.diag(np.square(std))
        self.state = initial_state(int(n_samples), masses, self.prior_covariance)

    @property
    def masses(self) -> np.ndarray:
        """Per-sample estimates ``(n_samples, N)`` [kg]."""
        return self.state.masses

    @property
    def covariances(self) -> np.ndarray:
        """Per-sample covariances ``(n_samples, N, N)`` [kg^2]."""
        return self.state.covariances

    def update(self, accelerations: np.ndarray, force: np.ndarray) -> EstimatorState:
        self.state = kalman_update(self.state, accelerations, force,
                                   self.measurement_variance, self.drift_covariance, self.form)
        return self.state


@checked(LearningError)
def stop_stage_mean(masses: np.ndarray, time: np.ndarray, start: float, end: float) -> np.ndarray:
    """Step 2 of the Jerk Tuning Algorithm: the mean of the per-sample estimates over the
    stop stage ``start <= t <= end`` [s] (the deceleration of the move)."""
    time = finite_array("time", time, LearningError, shape=(None,))
    masses = finite_array("masses", masses, LearningError, shape=(time.size, None))
    window = (time >= start) & (time <= end)
    if not np.any(window):
        raise LearningError("stop stage", (start, end), "contains no sample of the trial")
    return masses[window].mean(axis=0)
