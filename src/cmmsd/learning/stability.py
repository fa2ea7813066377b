"""A learned parameter set is applied only if the sampled loop it makes is stable.

Acceleration feedback with an overestimated load mass feeds the load's acceleration back
positively: on the Section V axis (2 % damping, 10 Hz bandwidth, 1 kHz) the sampled
loop is stable with an estimate of m2 1.5 times the truth (spectral radius 0.99989) and
unstable at 1.75 times (1.00032), well inside any plausibility range a learner could
state. So before the jerk tuning applies learned
masses, :class:`StabilityGuard` computes the spectral radius of the sampled closed loop
(:func:`cmmsd.control.closed_loop.closed_loop_matrix`, equal to the simulator's loop) of
the candidate controller on every plant the learner cannot rule out: the candidate
masses moved by up to ``spread`` standard deviations (a grid over that box), and the last
accepted masses (the machine as it was, if the new data are the fault). The stiffnesses
and dampings are the ones the user knows (the paper takes K as known; a damping can be
identified from a log with ``cmmsd resonance``).
"""

from __future__ import annotations

from ..boundary import checked, checked_fields

import functools
import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from ..control import AccelerationFeedback
from ..control.loops import closed_loop_matrices, spectral_radii
from ..errors import LearningError
from ..model import Actuator, Chain
from ..validation import finite_array, float_tuple, non_negative, positive


FULL_GRID_LIMIT = 343  # plants of the full grid (7 points on 3 masses)
CORNER_LIMIT = 64  # corners of the box checked, beyond which they are sampled


@functools.lru_cache(maxsize=64)
def _box_steps(n: int, spread: float, points_per_mass: int) -> np.ndarray:
    """The steps of :meth:`StabilityGuard.box_plants` in standard deviations, ``(S, n)``
    (read-only)."""
    offsets = np.linspace(-spread, spread, points_per_mass)
    if points_per_mass ** n <= FULL_GRID_LIMIT:
        # a grid over the box, not only its corners: the loop's stability is not
        # monotonic in the plant's masses (a lighter load shifts its mode as well)
        steps = [np.array(step) for step in itertools.product(offsets, repeat=n)]
    else:
        lines = [np.where(np.arange(n) == i, o, 0.0) for i in range(n) for o in offsets]
        if 2 ** n <= CORNER_LIMIT:
            corners = [np.array(c) for c in itertools.product((-spread, spread), repeat=n)]
        else:
            draws = np.random.default_rng(0).integers(0, 2, size=(CORNER_LIMIT, n))
            corners = list(np.where(draws == 1, spread, -spread))
        steps = lines + corners
    table = np.array(steps, dtype=float).reshape(len(steps), n)
    table.setflags(write=False)
    return table


@checked_fields(LearningError)
@dataclass(frozen=True)
class StabilityGuard:
    """Checks candidate masses before they are applied.

    Attributes:
        stiffnesses, dampings: the chain's springs [N/m] and dampers [N s/m], known
            (none for a rigid axis: the check is then the sampled PD on the mass).
        bandwidth, damping_ratio: how the controller is placed from the masses
            (``AccelerationFeedback.from_bandwidth``) [rad/s, -].
        period: sampling period [s].
        spread: how many standard deviations of the masses the plant may be away.
        margin: the spectral radius must stay below ``1 - margin``.
        points_per_mass: plants checked along each mass's +- spread range (odd: the
            candidate itself is one).
        actuator: the drive the loop runs through (delay, current loop); the default is
            the ideal drive of eq. (1).
        viscous: the motor's viscous friction [N s/m] (0: none, the cautious choice).
    """

    stiffnesses: tuple[float, ...]
    dampings: tuple[float, ...]
    bandwidth: float
    period: float
    damping_ratio: float = 1.0
    spread: float = 3.0
    margin: float = 0.0
    points_per_mass: int = 7
    actuator: Actuator = field(default_factory=Actuator)
    viscous: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.actuator, Actuator):
            raise LearningError("actuator", self.actuator, "must be a cmmsd.model.Actuator")
        non_negative("viscous", self.viscous, LearningError)
        k = float_tuple("stiffnesses", self.stiffnesses, LearningError, min_length=0)
        c = float_tuple("dampings", self.dampings, LearningError, length=len(k))
        if any(x <= 0 for x in k) or any(x < 0 for x in c):
            raise LearningError("(stiffnesses, dampings)", (k, c), "must be > 0 and >= 0")
        object.__setattr__(self, "stiffnesses", k)
        object.__setattr__(self, "dampings", c)
        positive("bandwidth", self.bandwidth, LearningError)
        positive("period", self.period, LearningError)
        positive("damping_ratio", self.damping_ratio, LearningError)
        if not (math.isfinite(self.spread) and self.spread >= 0):
            raise LearningError("spread", self.spread, "must be >= 0 deviations")
        if isinstance(self.points_per_mass, bool) or not isinstance(self.points_per_mass, int) \
                or self.points_per_mass < 2:
            raise LearningError("points_per_mass", self.points_per_mass, "must be an integer >= 2")
        if not (0.0 <= self.margin < 1.0):
            raise LearningError("margin", self.margin, "must be in [0, 1)")

    def spectral_radius(self, controller_masses, plant_masses) -> float:
        return float(self.spectral_radii(controller_masses, [plant_masses])[0])

    def spectral_radii(self, controller_masses, plants) -> np.ndarray:
        """The spectral radius of the sampled loop of the controller placed from
        ``controller_masses`` on each plant of ``plants (P, N)`` [kg], all in one batch
        (:func:`cmmsd.control.loops.closed_loop_matrices`)."""
        controller = AccelerationFeedback.from_bandwidth(controller_masses, self.bandwidth,
                                                         self.damping_ratio)
        plants = np.asarray(plants, dtype=float)
        chain = Chain(tuple(float(m) for m in plants[0]), self.stiffnesses, self.dampings)
        return spectral_radii(closed_loop_matrices(chain, plants, controller, self.period,
                                                   self.actuator, self.viscous))

    def box_plants(self, candidate: np.ndarray, std: np.ndarray) -> list[np.ndarray]:
        """The plants of the box candidate +- spread * std that are checked, by a stated
        rule whose cost is polynomial in N: the full grid of ``points_per_mass`` points
        per mass while it has at most ``FULL_GRID_LIMIT`` plants (N <= 3 at 7 points);
        beyond that, every mass's own line through the candidate (``points_per_mass``
        points, the others at the candidate) and the box's corners, all of them up to
        ``CORNER_LIMIT``, else that many drawn by a fixed-seed generator."""
        if not np.any(std > 0):
            return []
        steps = _box_steps(candidate.size, self.spread, self.points_per_mass)
        # one broadcast over the steps: each row's elements are those of its own sum
        return list(np.maximum(candidate + steps * std, 1e-3 * candidate))

    def refusal(self, candidate, std=None, accepted=None, references=()) -> str | None:
        """Why ``candidate`` must not be applied, or None when every plant it may meet
        (the box of :meth:`box_plants`, the ``accepted`` masses and every mass set in
        ``references``, such as a commissioning model drift cannot move) gives a stable
        loop."""
        n = len(self.stiffnesses) + 1

        def masses(name, value):
            array = finite_array(name, value, LearningError, shape=(n,))
            if np.any(array <= 0):
                raise LearningError(name, array.tolist(), "must be masses > 0 kg")
            return array

        candidate = masses("candidate", candidate)
        std = np.zeros_like(candidate) if std is None else finite_array(
            "std", std, LearningError, shape=(n,))
        if np.any(std < 0):
            raise LearningError("std", std.tolist(), "must be >= 0 kg")
        plants = [candidate] + self.box_plants(candidate, std)
        if accepted is not None:
            plants.append(masses("accepted", accepted))
        if isinstance(references, (str, bytes, dict)) or not hasattr(references, "__iter__"):
            raise LearningError("references", references, "must be a list of mass sets")
        plants += [masses(f"references[{i}]", r) for i, r in enumerate(references)]
        limit = 1.0 - self.margin
        radii = self.spectral_radii(candidate, np.array(plants))
        failing = np.flatnonzero(~(radii < limit))
        if failing.size:  # the first in the order above, as a loop over them would find
            plant, radius = plants[failing[0]], radii[failing[0]]
            return (f"the loop with masses {np.round(candidate, 2).tolist()} would be "
                    f"unstable on a plant of masses {np.round(plant, 2).tolist()} "
                    f"(spectral radius {radius:.6f} >= {limit})")
        return None

    def describe(self, n_masses: int) -> str:
        """What :meth:`refusal` checks, in words."""
        n_box = len(self.box_plants(np.ones(n_masses), np.ones(n_masses)))
        drive = self.actuator.describe() + (
            " (its force limit left out of the linear loop)"
            if math.isfinite(self.actuator.force_limit) else "")
        return (f"spectral radius < {1.0 - self.margin:g} of the sampled loop (period "
                f"{self.period:g} s, bandwidth {self.bandwidth / (2 * math.pi):.4g} Hz, "
                f"stiffnesses {list(self.stiffnesses)} N/m, dampings {list(self.dampings)} "
                f"N s/m, {drive}) "
                f"on the candidate masses and {n_box} plants within {self.spread:g} "
                "standard deviations of them")
