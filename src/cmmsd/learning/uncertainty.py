"""Uncertainty that can be believed: what one log's data really determine, whether two
logs agree, and which parameters only their combination determines.

The pooled estimator's covariance (``PooledState.covariance``) is the weighted least
squares one: it takes every equation's residual as independent with the variance R of
``measurement_std``. A trial's residuals are neither: they are filtered (the 100 Hz
low-pass of the identification signals spans tens of samples at 1 kHz) and carry what
the model lacks (a friction law, a mode), correlated over whole moves. On the EMPS logs
that makes the information-based standard deviation of the mass 0.03 kg, while the two
logs' masses differ by 1.45 kg.

Here, per log:

- the log's own least-squares fit with a **sandwich covariance** ``A^-1 S A^-1``
  (``A = X^T X``) whose middle term ``S`` is estimated by **batch means**: the scores
  ``x_t r_t`` are summed over ``blocks`` contiguous blocks of the record and
  ``S = B/(B-1) sum_b g_b g_b^T``. It is valid for residuals correlated over less than a
  block (a 32nd of the record), whatever their variance, and reduces to the ordinary
  covariance for independent residuals;
- **consistency** of two estimates: ``chi2 = d^T (C_a + C_b)^-1 d`` with p degrees of
  freedom, and its tail probability;
- across logs, per parameter, the **Birge ratio** ``sqrt(chi2_j / (K - 1))`` of the K
  logs' estimates around their pooled one (``chi2_j = sum_k (theta_kj - theta_j)^2 /
  C_k,jj``): where the logs disagree beyond their own uncertainty (the model does not
  explain them all), that parameter's pooled standard deviation is scaled by it, as
  metrology and the particle data group scale inconsistent measurements (per parameter:
  a joint ratio would be diluted by the parameters on which the logs agree);
- **correlated pairs**: parameters whose correlation exceeds a limit are named, since
  only their combination is determined.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import LearningError

BLOCKS = 32  # batch means: a 25 s log at 1 kHz gives blocks of 0.77 s
MISMATCH_PROBABILITY = 1e-3  # a log whose estimate is this unlikely under both is a mismatch
CORRELATION_LIMIT = 0.99  # beyond it, a pair of parameters is named as ill-conditioned
IDENTIFIABLE_CONDITION = 1e10  # a log whose normalised X^T X is worse determines no own fit


@dataclass(frozen=True)
class OwnFit:
    """One log's own least-squares fit.

    Attributes:
        mean: the parameters (p,).
        covariance: the batch-means sandwich covariance (p, p).
        model_covariance: ``sigma^2 A^-1``, the covariance if the residuals were
            independent (what the pooled estimator's covariance amounts to).
        residual_std: RMS of the residuals [N]; n: equations.
    """

    mean: np.ndarray
    covariance: np.ndarray
    model_covariance: np.ndarray
    residual_std: float
    n: int

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))

    @property
    def inflation(self) -> np.ndarray:
        """How many times the independent-residual standard deviation is too small."""
        return self.std / np.sqrt(np.diag(self.model_covariance))


def sandwich_fit(observation: np.ndarray, force: np.ndarray, blocks: int = BLOCKS) -> OwnFit | None:
    """The log's own fit with its batch-means sandwich covariance, or None when the log
    does not determine every parameter (its normalised ``X^T X`` is singular) or has
    too few equations for ``blocks`` blocks of at least 4 (time-ordered rows)."""
    x = np.asarray(observation, dtype=float)
    y = np.asarray(force, dtype=float)
    if x.ndim != 2 or y.shape != (x.shape[0],):
        raise LearningError("observation", x.shape, f"must be (n, p) with force (n,) {y.shape}")
    n, p = x.shape
    if blocks < 2:
        raise LearningError("blocks", blocks, "must be >= 2")
    if n < max(4 * blocks, p + 1):
        return None
    a = x.T @ x
    scale = np.sqrt(np.diag(a))
    if not np.all(scale > 0) or np.linalg.cond(a / np.outer(scale, scale)) > IDENTIFIABLE_CONDITION:
        return None
    a_inv = np.linalg.inv(a)
    mean = a_inv @ (x.T @ y)
    residual = y - x @ mean
    scores = x * residual[:, None]
    edges = np.linspace(0, n, blocks + 1).astype(int)
    sums = np.add.reduceat(scores, edges[:-1], axis=0)
    middle = sums.T @ sums * (blocks / (blocks - 1))
    covariance = a_inv @ middle @ a_inv
    variance = float(residual @ residual) / (n - p)
    return OwnFit(mean=mean, covariance=0.5 * (covariance + covariance.T),
                  model_covariance=variance * a_inv, residual_std=math.sqrt(variance), n=n)


@dataclass(frozen=True)
class PartialFit:
    """What a log that does not determine every parameter does determine: its fit of the
    combinations ``c = W^T theta`` it identifies (a one-way move determines Coulomb
    friction plus the offset, not each), with their sandwich covariance.

    Attributes:
        directions: ``W`` (p, r), the combinations as columns over the parameters.
        fit: the combinations' own fit (:class:`OwnFit` of r values).
    """

    directions: np.ndarray
    fit: OwnFit

    @property
    def rank(self) -> int:
        return int(self.directions.shape[1])

    def of(self, mean: np.ndarray, covariance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Another estimate of the parameters as these combinations (mean, covariance)."""
        w = self.directions
        return w.T @ np.asarray(mean, dtype=float), w.T @ np.asarray(covariance, dtype=float) @ w


def partial_fit(observation: np.ndarray, force: np.ndarray, blocks: int = BLOCKS
                ) -> PartialFit | None:
    """The combinations a log determines alone (the right singular vectors of its
    column-normalised regressors whose singular values are within the identifiable
    condition of the largest) and their sandwich fit; None when it determines none."""
    x = np.asarray(observation, dtype=float)
    y = np.asarray(force, dtype=float)
    if x.ndim != 2 or y.shape != (x.shape[0],):
        raise LearningError("observation", x.shape, f"must be (n, p) with force (n,) {y.shape}")
    scale = np.sqrt(np.einsum("ij,ij->j", x, x))
    scale = np.where(scale > 0, scale, 1.0)
    _, singular, vt = np.linalg.svd(x / scale, full_matrices=False)
    if singular.size == 0 or not singular[0] > 0:
        return None
    keep = (singular / singular[0]) ** 2 >= 1.0 / IDENTIFIABLE_CONDITION
    basis = vt[keep].T  # (p, r): orthonormal over the normalised parameters
    fit = sandwich_fit((x / scale) @ basis, y, blocks)
    if fit is None:
        return None
    return PartialFit(directions=basis * scale[:, None], fit=fit)  # c = (s V)^T theta


@dataclass(frozen=True)
class Prediction:
    """How well an estimate made before a log predicts that log's force (MATLAB's
    ``compare`` and ``resid``): ``fit_percent = 100 (1 - |y - X theta| / |y - mean y|)``
    for the estimate before (``predicted``) and the log's own least squares (``own``);
    the RMS of the prediction residual [N]; of the own fit's residual autocorrelation at
    lags 1 .. ``lags``, how many lie outside the 99 % band +-2.58/sqrt(n) of white noise
    (filtered signals are never white: it says how far from white, the sandwich
    covariance allows for it)."""

    fit_percent: float
    own_fit_percent: float
    residual_rms: float
    own_residual_rms: float
    lags: int
    lags_outside: int

    def to_dict(self) -> dict:
        return {"fit_percent": self.fit_percent, "own_fit_percent": self.own_fit_percent,
                "residual_rms_n": self.residual_rms, "own_residual_rms_n": self.own_residual_rms,
                "autocorrelation_lags": self.lags,
                "autocorrelation_lags_outside_99": self.lags_outside}


def prediction(observation: np.ndarray, force: np.ndarray, mean: np.ndarray, lags: int = 20
               ) -> Prediction:
    """The prediction of ``force`` by ``mean`` (an estimate made without this log)."""
    x = np.asarray(observation, dtype=float)
    y = np.asarray(force, dtype=float)
    spread = float(np.linalg.norm(y - y.mean())) or 1.0
    predicted = y - x @ np.asarray(mean, dtype=float)
    own = y - x @ np.linalg.lstsq(x, y, rcond=None)[0]
    centred = own - own.mean()
    energy = float(centred @ centred) or 1.0
    lags = max(1, min(lags, y.size - 1))
    rho = np.array([centred[k:] @ centred[:-k] for k in range(1, lags + 1)]) / energy
    band = 2.58 / math.sqrt(y.size)
    return Prediction(fit_percent=100.0 * (1.0 - float(np.linalg.norm(predicted)) / spread),
                      own_fit_percent=100.0 * (1.0 - float(np.linalg.norm(own)) / spread),
                      residual_rms=float(np.sqrt(np.mean(predicted ** 2))),
                      own_residual_rms=float(np.sqrt(np.mean(own ** 2))),
                      lags=lags, lags_outside=int(np.count_nonzero(np.abs(rho) > band)))


@dataclass(frozen=True)
class Consistency:
    """``chi2`` of a difference with ``dof`` degrees of freedom and its tail
    ``probability``; ``worst``: the parameter with the largest normalised difference."""

    chi2: float
    dof: int
    probability: float
    worst: int
    worst_sigmas: float


def consistency(mean_a, covariance_a, mean_b, covariance_b) -> Consistency:
    """Whether two estimates agree within their covariances (independent estimates)."""
    import scipy.stats

    d = np.asarray(mean_a, dtype=float) - np.asarray(mean_b, dtype=float)
    c = np.asarray(covariance_a, dtype=float) + np.asarray(covariance_b, dtype=float)
    chi2 = float(d @ np.linalg.pinv(c, hermitian=True) @ d)
    sigmas = np.abs(d) / np.sqrt(np.diag(c))
    worst = int(np.argmax(sigmas))
    return Consistency(chi2=chi2, dof=d.size, probability=float(scipy.stats.chi2.sf(chi2, d.size)),
                       worst=worst, worst_sigmas=float(sigmas[worst]))


@dataclass(frozen=True)
class PooledUncertainty:
    """The logs' own fits pooled (inverse-covariance weighting with the prior).

    Attributes:
        mean, covariance: the pooled estimate and its covariance from the sandwiches.
        birge_ratios: per parameter, ``sqrt(chi2_j / (K - 1))`` of the logs around
            ``mean`` (ones for one log).
        chi2, dof: the logs' joint scatter (dof = p (K - 1)), for the record.
        scaled_covariance: ``D covariance D`` with ``D = diag(max(1, birge_ratios))``:
            what is reported.
    """

    mean: np.ndarray
    covariance: np.ndarray
    birge_ratios: np.ndarray
    chi2: float
    dof: int

    @property
    def birge_ratio(self) -> float:
        """The largest per-parameter ratio."""
        return float(np.max(self.birge_ratios))

    @property
    def scaled_covariance(self) -> np.ndarray:
        d = np.maximum(1.0, self.birge_ratios)
        return self.covariance * np.outer(d, d)

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.diag(self.scaled_covariance))


def pool(fits: list[tuple[np.ndarray, np.ndarray]], prior_mean, prior_information) -> PooledUncertainty:
    """Pool the logs' own fits ``(mean, covariance)`` with the prior."""
    prior_information = np.asarray(prior_information, dtype=float)
    information = prior_information.copy()
    eta = prior_information @ np.asarray(prior_mean, dtype=float)
    weights = []
    for mean, covariance in fits:
        w = np.linalg.pinv(np.asarray(covariance, dtype=float), hermitian=True)
        weights.append(w)
        information += w
        eta += w @ np.asarray(mean, dtype=float)
    covariance = np.linalg.inv(information)
    pooled = covariance @ eta
    chi2 = float(sum((np.asarray(m) - pooled) @ w @ (np.asarray(m) - pooled)
                     for (m, _), w in zip(fits, weights)))
    dof = pooled.size * (len(fits) - 1)
    if len(fits) > 1:
        per_parameter = sum((np.asarray(m) - pooled) ** 2 / np.diag(np.asarray(c))
                            for m, c in fits)
        ratios = np.sqrt(per_parameter / (len(fits) - 1))
    else:
        ratios = np.ones(pooled.size)
    return PooledUncertainty(mean=pooled, covariance=covariance, birge_ratios=ratios,
                             chi2=chi2, dof=dof)


def correlated_pairs(covariance, names, limit: float = CORRELATION_LIMIT) -> list[tuple[str, str, float]]:
    """Pairs of parameters whose correlation exceeds ``limit`` in magnitude: only their
    combination is determined (for example Coulomb friction and an offset when the
    axis always moves one way)."""
    c = np.asarray(covariance, dtype=float)
    d = np.sqrt(np.diag(c))
    rho = c / np.outer(d, d)
    pairs = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            if abs(rho[i, j]) > limit:
                pairs.append((names[i], names[j], float(rho[i, j])))
    return pairs
