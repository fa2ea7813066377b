"""What step 2 of the Jerk Tuning Algorithm can be: a learner takes a trial and the move
it followed and returns the masses the controller and the planner use next.

- :class:`PaperFilter`: the per-sample filter of eqs. (3)-(4) and the stop-stage mean.
- :class:`PooledLearner`: every sample of a trial pooled into one weighted least-squares
  update (the masses of the Section V axis do not vary along its move), optionally with
  friction terms on the motor, which the paper's regression leaves out.
"""

from __future__ import annotations

from ..boundary import checked, checked_fields

import functools

import dataclasses

import numpy as np

from ..errors import LearningError
from ..validation import finite_array, float_tuple, positive
from ..sim import Trial
from .kalman import ModalMassEstimator, stop_stage_mean
from .pooled import FrictionTerms, PooledEstimator, identification_samples
from .regression import DEFAULT_CUTOFF, regression_signals
from .screening import median_filter, window_counts


@checked_fields(LearningError)
class PaperFilter:
    """Eqs. (3)-(4) per sample, then the stop-stage mean (the paper's step 2)."""

    name = "paper filter (per sample, eqs. 3-4)"

    def __init__(self, estimator: ModalMassEstimator, cutoff: float = DEFAULT_CUTOFF) -> None:
        self.estimator = estimator
        self.cutoff = cutoff

    @property
    def prior_masses(self) -> np.ndarray:
        return self.estimator.prior_masses

    # the stop-stage mean of per-sample estimates has no one covariance to report
    mass_std = None

    def update(self, trial: Trial, move) -> np.ndarray:
        accelerations, force = regression_signals(trial, cutoff=self.cutoff)
        self.estimator.update(accelerations, force)
        return stop_stage_mean(self.estimator.masses, trial.time, move.deceleration_start,
                               move.duration)


@functools.lru_cache(maxsize=16)
def _chi2_gate(probability: float) -> float:
    # scipy.stats' quantile costs more than the rest of a gate; it is a constant
    import scipy.stats

    return float(np.sqrt(scipy.stats.chi2.isf(probability, 1)))


@checked_fields(LearningError)
class PooledLearner:
    """All samples of a trial in one update of a :class:`PooledEstimator`.

    Args:
        initial_masses, mass_std: the prior of the masses [kg].
        measurement_std: sqrt(R) of one sample's equation [N].
        friction: the friction terms estimated with the masses (None: the paper's model).
        friction_std: prior standard deviation of each friction term [N s/m, N, N].
        drift_std: per-trial drift of the masses [kg].
        cutoff: the low-pass of the signals [Hz].
    """

    def __init__(self, initial_masses, mass_std, measurement_std: float,
                 friction: FrictionTerms | None = FrictionTerms(deadband=1e-3),
                 friction_std: float = 1e3,
                 drift_std: float = 0.1, cutoff: float = DEFAULT_CUTOFF) -> None:
        masses = np.array(float_tuple("initial_masses", initial_masses, LearningError,
                                      min_length=1))
        if np.any(masses <= 0):
            raise LearningError("initial_masses", masses.tolist(), "must be masses > 0 kg")
        spread = finite_array("mass_std", mass_std, LearningError, shape=(None,)) \
            if np.ndim(mass_std) else np.array([positive("mass_std", mass_std, LearningError)])
        if spread.size not in (1, masses.size) or np.any(spread <= 0):
            raise LearningError("mass_std", mass_std, f"must be > 0 kg, one value or "
                                f"{masses.size}")
        self.friction = friction
        self.cutoff = cutoff
        self.prior_masses = masses
        self.n_masses = masses.size
        self.estimator = self._new_estimator(masses, mass_std, measurement_std, friction_std,
                                             drift_std)
        self.n_mass_parameters = self.estimator.state.mean.size - self._n_terms
        self.estimator_prior = self.estimator.state.mean.copy()  # the prior mean
        self.name = ("pooled, with friction terms" if friction is not None
                     else "pooled, the paper's model")

    @property
    def _n_terms(self) -> int:
        return 0 if self.friction is None else len(self.friction.names())

    def _new_estimator(self, masses, mass_std, measurement_std, friction_std,
                       drift_std) -> PooledEstimator:
        """The estimator over (masses, friction terms); a learner over the workspace
        replaces it with one over the masses at its map's nodes."""
        n_terms = self._n_terms
        names = [f"m{i + 1}" for i in range(masses.size)] + (
            [] if self.friction is None else self.friction.names())
        return PooledEstimator(
            names, np.concatenate((masses, np.zeros(n_terms))),
            np.concatenate((np.broadcast_to(mass_std, masses.shape), np.full(n_terms, friction_std))),
            measurement_std, np.concatenate((np.full(masses.size, drift_std), np.zeros(n_terms))))

    @property
    def mass_std(self) -> np.ndarray:
        """Standard deviations of the masses last returned by ``update`` [kg]."""
        return self.estimator.state.std[:self.n_masses]

    # Plausibility, gating and change detection (what the learner does not trust)
    plausible_range = (0.1, 10.0)  # the first learned masses within these factors of the prior
    plausible_step = 3.0  # later ones within this factor of the current estimate
    # chi-square gate: a residual whose square, over its robustly estimated variance, has a
    # chi-square(1) tail probability below 1e-6 is an outlier (about 4.9 deviations)
    outlier_probability = 1e-6
    # identifiability: the mass block's normalised information matrix is this badly
    # conditioned when the trials do not tell the masses apart
    identifiability_limit = 1e4
    change_ratio = 3.0  # the previous estimate predicts the trial this much worse: a change

    events: list

    @property
    def gate(self) -> float:
        """The gate in robust standard deviations, from ``outlier_probability``."""
        return _chi2_gate(self.outlier_probability)

    def update(self, trial: Trial, move) -> np.ndarray:
        """Learn from one trial; return the masses to use next [kg]."""
        return self._learn(trial, None)

    # hooks that a learner over the workspace (cmmsd.learning.workspace) replaces
    def _rows(self, observation: np.ndarray, samples: np.ndarray, positions) -> np.ndarray:
        """The observation rows in the estimator's parameters (here: the masses)."""
        return observation

    def _forget_masses(self, information: np.ndarray) -> np.ndarray:
        """The information after a detected change: the masses' prior again."""
        k = self.n_mass_parameters
        information = information.copy()
        information[:k, :] = 0.0
        information[:, :k] = 0.0
        information[np.arange(k), np.arange(k)] = 1.0 / 100.0**2
        return information

    def _mass_information(self, state, positions) -> np.ndarray:
        """The information on the chain's masses where the trial was taken."""
        return state.information[:self.n_masses, :self.n_masses]

    def _learn(self, trial: Trial, positions) -> np.ndarray:
        if trial.n_masses != self.n_masses:
            raise LearningError("trial", f"{trial.n_masses} masses",
                                f"must have the learner's {self.n_masses}")
        if not hasattr(self, "events"):
            self.events = []
        trial, faulty = self._repair_sensors(trial)
        # the move starts at t = 0 with its first acceleration: drop three time constants
        # of the zero-phase filter at each end, where its edge padding distorts
        reach = int(round(3.0 / (self.cutoff * trial.period)))
        exclude = np.convolve(faulty, np.ones(2 * reach + 1), mode="same") > 0 \
            if faulty.any() else None
        observation, _, force, samples = identification_samples(
            trial, self.friction, cutoff=self.cutoff, decimation=1, drop=reach,
            moving_only=self.friction is not None, exclude=exclude)
        observation = self._rows(observation, samples, positions)
        previous = self.estimator.state
        observation, force = self._gate(observation, force, previous)
        if previous.iterations > 0 and self._changed(observation, force, previous):
            # the machine changed: forget the masses (keep the friction), learn afresh
            self.events.append(f"trial {previous.iterations}: the residuals left their band, "
                               "a change of the masses is assumed; their covariance is reset")
            self.estimator.state = dataclasses.replace(
                previous, information=self._forget_masses(previous.information))
        self.last_equations = (observation, force)  # what this trial taught, for its own fit
        state = self.estimator.update(observation, force)
        k = self.n_mass_parameters
        masses = state.mean[:k].copy()
        block = self._mass_information(state, positions)
        scale = np.sqrt(np.diag(block))
        condition = float(np.linalg.cond(block / np.outer(scale, scale)))
        if self.n_masses > 1 and condition > self.identifiability_limit:
            self.events.append(f"trial {previous.iterations}: the trials do not excite the "
                               f"masses separately (condition number {condition:.3g}); only "
                               "their combination is learned")
        # plausible: within plausible_step of the current estimate where that is known
        # (relative std below 10 %), within plausible_range of the prior elsewhere
        prior = self.estimator_prior[:k]
        low, high = (f * prior for f in self.plausible_range)
        if previous.iterations > 0:
            current = previous.mean[:k]
            known = previous.std[:k] <= 0.1 * np.abs(current)
            low = np.where(known, current / self.plausible_step, low)
            high = np.where(known, current * self.plausible_step, high)
        if np.any(masses < low) or np.any(masses > high) or not np.all(np.isfinite(masses)):
            self.events.append(f"trial {previous.iterations}: learned masses "
                               f"{np.round(masses, 2).tolist()[:8]} outside the plausible "
                               "range; rolled back to the last good estimate")
            self.estimator.state = previous
            return previous.mean[:k].copy()
        return masses

    def _repair_sensors(self, trial: Trial):
        """Raw samples that cannot be trusted are repaired before any filter smears them:
        force spikes (beyond twice the gate in deviations from a 9-sample median)
        are bridged by interpolation; accelerometer samples that are NaN or stuck (exactly
        constant for 50 samples while the motor accelerates) are bridged for the filters
        and returned as faulty, to be left out with the filters' reach around them."""
        accelerometers = trial.accelerometers.copy()
        faulty = np.zeros(trial.n_samples, dtype=bool)
        force = trial.force_measured.copy()
        median = median_filter(force, 9)
        deviation = force - median
        # the scale is the larger of the robust deviation and what the 99th percentile
        # implies for a normal law: a drive's own single-sample force steps (its
        # derivative term on a quantised encoder) are signal, not spikes, and they are
        # more than 1 % of the samples; a sensor's spikes are fewer
        magnitude = np.abs(deviation)
        scale = max(1.4826 * np.median(magnitude), np.quantile(magnitude, 0.99) / 2.576) + 1e-12
        spikes = magnitude > 2 * self.gate * scale  # twice the gate: spikes only
        if spikes.any():
            self.events.append(f"trial {self.estimator.state.iterations}: {int(spikes.sum())} "
                               "spikes in the raw signals, bridged")
            force[spikes] = median[spikes]
        if accelerometers.shape[1]:
            faulty |= ~np.all(np.isfinite(accelerometers), axis=1)
            window = 50
            flat = np.zeros(trial.n_samples, dtype=bool)
            for column in accelerometers.T:
                same = np.concatenate(([False], np.diff(column) == 0))
                flat |= window_counts(same, window) >= window - 1
            moving = np.abs(np.gradient(np.gradient(trial.encoder, trial.period),
                                        trial.period)) > 0.5
            stuck = flat & (window_counts(moving, window) > 0)
            faulty |= stuck
            if faulty.any():
                self.events.append(f"trial {self.estimator.state.iterations}: "
                                   f"{int(faulty.sum())} accelerometer samples NaN or stuck, "
                                   "left out")
        if faulty.any():
            good = ~faulty
            if good.sum() < 64:
                raise LearningError("trial", f"{int(faulty.sum())} faulty samples",
                                    "leave too few good samples to learn from")
            index = np.arange(trial.n_samples)
            for j in range(accelerometers.shape[1]):
                accelerometers[faulty, j] = np.interp(index[faulty], index[good],
                                                      accelerometers[good, j])
        return (dataclasses.replace(trial, accelerometers=accelerometers, force_measured=force),
                faulty)

    def _gate(self, observation, force, prior_state):
        """Leave out samples whose residual from this trial's own fit is an outlier."""
        fit, *_ = np.linalg.lstsq(observation, force, rcond=None)
        residual = force - observation @ fit
        scale = 1.4826 * np.median(np.abs(residual - np.median(residual))) + 1e-12
        inliers = (residual / scale) ** 2 <= self.gate**2
        if not inliers.all():
            self.events.append(f"trial {prior_state.iterations}: {int((~inliers).sum())} "
                               "samples gated as outliers")
        return observation[inliers], force[inliers]

    def _changed(self, observation, force, state) -> bool:
        """The previous estimate predicts this trial's force ``change_ratio`` times worse
        (RMS) than the trial's own best fit: the machine changed, or the estimate diverged.
        Comparing with the trial's own fit keeps an imperfect model (unmodelled friction)
        from reading as a change. The part of the prediction error that the previous
        estimate's own uncertainty can explain is not counted: the mean of ``(x^T d)^2``
        for an error d ~ N(0, P) has the expectation ``mean(x^T P x)`` and is dominated by
        a few directions of P, so up to 9 times that (3 deviations of one chi-square
        degree of freedom) is allowed. A trial where the learner knew little (a new place
        in the workspace) is then no change."""
        fit, *_ = np.linalg.lstsq(observation, force, rcond=None)
        own = np.sqrt(np.mean((force - observation @ fit) ** 2)) + 1e-12
        predicted = np.mean((force - observation @ state.mean) ** 2)
        expected = np.mean(np.einsum("ij,jk,ik->i", observation, state.covariance, observation))
        return bool(np.sqrt(max(predicted - 9.0 * expected, 0.0)) / own > self.change_ratio)

    @property
    def parameters(self) -> dict[str, float]:
        """Every estimated parameter by name (masses [kg] and friction terms)."""
        return self.estimator.state.as_dict()
