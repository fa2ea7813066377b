"""What is learned across iterations: the per-sample Kalman filter of Theorem 2 and the
Jerk Tuning Algorithm."""

from .jerk_tuning import IterationRecord, jerk_from_masses, run_jerk_tuning
from .learners import PaperFilter, PooledLearner
from .kalman import EstimatorState, ModalMassEstimator, initial_state, kalman_update, stop_stage_mean
from .pooled import (FrictionTerms, PooledEstimator, PooledState, identification_signals,
                     observation_matrix, relative_error)
from .regression import regression_signals
from .stability import StabilityGuard
from .workspace import MassEstimate, MassMapLearner, MoveSchedule, schedule_move

__all__ = ["PaperFilter", "PooledLearner", "FrictionTerms", "PooledEstimator", "PooledState", "identification_signals",
           "observation_matrix", "relative_error", "EstimatorState", "IterationRecord", "ModalMassEstimator", "initial_state",
           "jerk_from_masses", "kalman_update", "regression_signals", "run_jerk_tuning",
           "stop_stage_mean", "StabilityGuard", "MassEstimate", "MassMapLearner",
           "MoveSchedule", "schedule_move"]
