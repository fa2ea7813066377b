"""The regression of Theorem 2 from what a machine measures.

Summing the rows of eq. (1) gives ``u = sum_i m_i x_i''`` (plus friction, which the
paper leaves unmodelled). The motor acceleration comes from the encoder, the others from
the accelerometers, u from the measured force. Learning happens between trials, so the
signals are filtered forward and backward (zero phase): the same low-pass is applied to
every signal of the equation, which keeps the equation true for constant masses while
removing the encoder's quantisation noise, which double differentiation amplifies.
"""

from __future__ import annotations

from ..boundary import checked, checked_fields

import numpy as np

from ..errors import LearningError
from ..sim import Trial
from ..validation import positive
from .zero_phase import zero_phase_lowpass

DEFAULT_CUTOFF = 25.0  # [Hz] above the flexible modes of interest, below quantisation noise


@checked(LearningError)
def regression_signals(trial: Trial, cutoff: float = DEFAULT_CUTOFF,
                       order: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(accelerations (n, N), force (n,))`` of ``u = a^T M`` for one trial.

    Args:
        trial: a simulated trial or an imported log.
        cutoff: zero-phase Butterworth cut-off [Hz], below the Nyquist frequency.
        order: filter order.
    """
    fc = positive("cutoff", cutoff, LearningError)
    nyquist = 0.5 / trial.period
    if fc >= nyquist:
        raise LearningError("cutoff", fc, f"must be below the Nyquist frequency {nyquist} Hz")
    if trial.n_samples < 64:
        raise LearningError("trial.n_samples", trial.n_samples, "must be >= 64 to filter")
    if fc < 1.0 / (trial.n_samples * trial.period):
        raise LearningError("cutoff", fc, "must be at least 1 / the trial's duration "
                            f"({1.0 / (trial.n_samples * trial.period):.4g} Hz)")
    def smooth(x: np.ndarray) -> np.ndarray:
        return zero_phase_lowpass(order, fc, 1.0 / trial.period, x)

    position = smooth(trial.encoder)
    motor_acceleration = np.gradient(np.gradient(position, trial.period), trial.period)
    accelerations = np.column_stack((motor_acceleration, smooth(trial.accelerometers)))
    return accelerations, smooth(force_signal(trial))


def force_signal(trial: Trial) -> np.ndarray:
    """The measured force on the sample instants. A simulated trial's force is held over
    [t_k, t_k+1) (``trial.force`` is known): it is centred on t_k, like the central
    differences of the encoder, which span [t_k-1, t_k+1]. A log's force is taken as
    sampled."""
    force = trial.force_measured
    if trial.force is None:
        return force
    return np.concatenate((force[:1], 0.5 * (force[1:] + force[:-1])))
