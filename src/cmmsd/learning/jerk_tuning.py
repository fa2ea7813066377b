"""The Jerk Tuning Algorithm of Section IV, steps 1-4.

1. run a trial under acceleration feedback (2) with the current masses and jerk;
2. update the per-sample masses with eqs. (3)-(4) and take their stop-stage mean;
3. update the jerk with eq. (6) from the two-mass frequency of the new masses;
4. go to 1 with the new trajectory.

The loop knows nothing of how a trial is run: ``run_trial(masses, jerk)`` may simulate
or drive a real machine, so long as it returns the trial and the move it followed.
"""

from __future__ import annotations

from ..boundary import checked, checked_fields

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np

from ..errors import LearningError
from ..validation import float_tuple, positive
from ..sim import Trial
from ..trajectory import Move, jerk_for_mode
from .kalman import ModalMassEstimator

if TYPE_CHECKING:
    from .learners import PaperFilter, PooledLearner
    from .stability import StabilityGuard


@dataclass(frozen=True, eq=False)
class IterationRecord:
    """One pass of steps 1-3.

    Attributes:
        iteration: 0 for the first trial.
        masses: masses the controller used in this trial [kg].
        jerk: jerk of this trial's move [m/s^3] (inf: bang-bang).
        learned_masses: stop-stage mean after this trial's update [kg].
        trial, move: what was run.
        plan: what the planner was given besides the masses: the jerk, or the design
            (for example a Shaper) when the loop tunes something else.
        refused: why the learned masses were not applied (a ``StabilityGuard`` found a
            plant they would destabilise), or None; when refused, the next trial keeps
            this trial's masses.
    """

    iteration: int
    masses: tuple[float, ...]
    jerk: float
    learned_masses: tuple[float, ...]
    trial: Trial
    move: Move
    plan: object = None
    refused: str | None = None


@checked(LearningError)
def jerk_from_masses(masses: tuple[float, ...] | np.ndarray, stiffnesses: tuple[float, ...],
                     a_max: float) -> float:
    """Eq. (6) with the first flexible mode of the chain of these masses and the known
    stiffnesses; for two masses this is the paper's two-mass formula."""
    masses = float_tuple("masses", masses, LearningError, min_length=2)
    stiffnesses = float_tuple("stiffnesses", stiffnesses, LearningError,
                              length=len(masses) - 1)
    positive("a_max", a_max, LearningError)
    for name, values in (("masses", masses), ("stiffnesses", stiffnesses)):
        bad = next((i for i, v in enumerate(values) if not (math.isfinite(v) and v > 0)), None)
        if bad is not None:
            raise LearningError(f"{name}[{bad}]", values[bad], "must be a finite number > 0")
    return jerk_for_mode(a_max, first_mode(masses, stiffnesses))


def first_mode(masses: tuple[float, ...], stiffnesses: tuple[float, ...]) -> float:
    """The chain's first flexible natural frequency [rad/s]: the second eigenvalue of the
    mass-scaled stiffness ``M^-1/2 K M^-1/2``, which is tridiagonal for a chain (scipy's
    tridiagonal solver; the same as :meth:`Chain.natural_frequencies`, tested, without
    building a Chain and a dense generalised eigenproblem on every learning step)."""
    import scipy.linalg

    m = np.asarray(masses, dtype=float)
    k = np.asarray(stiffnesses, dtype=float)
    if m.size == 2:  # the paper's two-mass formula
        return math.sqrt(k[0] * (1.0 / m[0] + 1.0 / m[1]))
    diagonal = (np.concatenate(([0.0], k)) + np.concatenate((k, [0.0]))) / m
    off = -k / np.sqrt(m[:-1] * m[1:])
    w2 = scipy.linalg.eigvalsh_tridiagonal(diagonal, off, select="i", select_range=(1, 1))
    return math.sqrt(max(float(w2[0]), 0.0))


@checked(LearningError)
def run_jerk_tuning(
    run_trial: Callable[[tuple[float, ...], float], tuple[Trial, Move]],
    estimator: "ModalMassEstimator | PaperFilter | PooledLearner",
    n_iterations: int,
    *,
    stiffnesses: tuple[float, ...],
    a_max: float,
    tune_jerk: bool = True,
    fixed_jerk: float = math.inf,
    regression_cutoff: float | None = None,
    design: Callable[[tuple[float, ...]], object] | None = None,
    guard: "StabilityGuard | None" = None,
) -> list[IterationRecord]:
    """Run ``n_iterations`` trials of steps 1-4 and record each.

    With ``tune_jerk=False`` only the servo is learned and every move uses
    ``fixed_jerk`` (the paper's Figs. 5-6 use the bang-bang profile, ``inf``).
    ``design(masses)`` replaces step 3's jerk rule: whatever it returns (a shaper, say) is
    given to ``run_trial(masses, design(masses))``.
    ``guard`` checks the learned masses before they are applied: refused masses are
    recorded, and the next trial runs with the last accepted ones.
    """
    if isinstance(n_iterations, bool) or not isinstance(n_iterations, int) or n_iterations < 1:
        raise LearningError("n_iterations", n_iterations, "must be an integer >= 1")
    from .learners import PaperFilter

    learner = (PaperFilter(estimator, **({} if regression_cutoff is None
                                         else {"cutoff": regression_cutoff}))
               if isinstance(estimator, ModalMassEstimator) else estimator)
    masses = tuple(float(m) for m in learner.prior_masses)
    learned_before = False  # the prior guess is no plant to check a candidate against
    records: list[IterationRecord] = []
    for iteration in range(n_iterations):
        if design is not None:
            plan = design(masses)
            jerk = plan if isinstance(plan, float) else math.nan
        else:
            jerk = jerk_from_masses(masses, stiffnesses, a_max) if tune_jerk else fixed_jerk
            plan = jerk
        trial, move = run_trial(masses, plan)
        learned = np.asarray(learner.update(trial, move))  # step 2
        if np.any(learned <= 0.0):
            raise LearningError("learned_masses", tuple(round(float(m), 3) for m in learned),
                                "must stay > 0 kg; the trial did not excite the masses")
        refused = None
        if guard is not None:
            # a learner of the user's own need not know its masses' spread
            refused = guard.refusal(learned, getattr(learner, "mass_std", None),
                                    masses if learned_before else None)
        records.append(IterationRecord(iteration=iteration, masses=masses, jerk=jerk,
                                       learned_masses=tuple(float(x) for x in learned),
                                       trial=trial, move=move, plan=plan, refused=refused))
        if refused is None:
            masses = tuple(float(x) for x in learned)
            learned_before = True
    return records
