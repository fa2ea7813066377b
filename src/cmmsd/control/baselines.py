"""The industrial baselines, each tuned by a stated rule on the drive it runs on.

The paper compares acceleration feedback with "the conventional P-PI control"
(k_p = 14 1/s) and says nothing of its feed-forward or how its PI was tuned, yet which
feed-forward a cascade has decides most of the timing claims. So there is no single
baseline here but a family, all with the same feedback and differing only in
feed-forward (which does not change a loop's margins):

- ``pi-paper``: the P-PI read literally, no feed-forward;
- ``pi-vff``: with velocity feed-forward;
- ``pi-vff-aff``: with velocity and acceleration (inertia) feed-forward, using the
  rigid-body mass the drive is commissioned with.

The feedback is tuned by :func:`tune_for_margins`: with the velocity PI's corner a fixed
fraction of its design crossover (``T_i = integral_ratio * m / K_v``), the largest
velocity gain ``K_v`` for which every loop of the cascade (velocity, position and the
loop at the force command; :mod:`cmmsd.control.loops`), sampled, on the flexible plant
with the drive's delay and current loop and the velocity filter, keeps at least the
required phase and gain margins. A coarse geometric grid finds the last passing gain,
then bisection refines it to 0.1 %; the rule is deterministic, so it reproduces its own
margins (tested).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import ControlError
from ..model import Actuator, Chain
from ..validation import non_negative, positive
from .cascade import CascadeController
from .loops import LoopMargins, each_loop, loop_figures

BASELINES = ("pi-paper", "pi-vff", "pi-vff-aff")
BASELINE_DESCRIPTIONS = {
    "pi-paper": "P-PI, no feed-forward (the paper's cascade read literally)",
    "pi-vff": "P-PI with velocity feed-forward",
    "pi-vff-aff": "P-PI with velocity and acceleration (rigid-body inertia) feed-forward",
}


@dataclass(frozen=True)
class MarginRule:
    """How the cascade's velocity PI is tuned (SI units, degrees, decibels).

    Attributes:
        phase_margin_deg, gain_margin_db: what every loop must keep.
        position_gain: ``k_p`` [1/s] (the paper's 14).
        integral_ratio: ``T_i = integral_ratio * m / K_v``: the PI corner this many
            times below the rigid-body design crossover ``K_v / m``.
        velocity_filter: time constant [s] of the filter on the encoder's velocity.
            A 1 um encoder at 1 kHz resolves velocity in steps of 1 mm/s; 1 ms halves
            a one-count step's force kick in the first sample.
        gain_range: the design crossovers ``K_v / m`` searched [Hz], low and high.
    """

    phase_margin_deg: float = 45.0
    gain_margin_db: float = 6.0
    position_gain: float = 14.0
    integral_ratio: float = 4.0
    velocity_filter: float = 1e-3
    gain_range: tuple[float, float] = (1.0, 200.0)

    def __post_init__(self) -> None:
        positive("phase_margin_deg", self.phase_margin_deg, ControlError)
        positive("gain_margin_db", self.gain_margin_db, ControlError)
        positive("position_gain", self.position_gain, ControlError)
        positive("integral_ratio", self.integral_ratio, ControlError)
        non_negative("velocity_filter", self.velocity_filter, ControlError)
        low, high = (positive(f"gain_range[{i}]", v, ControlError)
                     for i, v in enumerate(self.gain_range))
        if not low < high:
            raise ControlError("gain_range", self.gain_range, "must be (low, high), low < high")

    def describe(self) -> str:
        return (f"largest K_v with PM >= {self.phase_margin_deg:g} deg and GM >= "
                f"{self.gain_margin_db:g} dB on every loop (velocity, position, force "
                f"command), sampled, with the drive; T_i = {self.integral_ratio:g} m / K_v, "
                f"k_p = {self.position_gain:g} 1/s, velocity filter "
                f"{self.velocity_filter * 1e3:g} ms")


@dataclass(frozen=True)
class TunedCascade:
    """A tuned feedback and what its loops measure."""

    controller: CascadeController
    rigid_mass: float
    loops: dict[str, LoopMargins] = field(compare=False)


def _cascade(rule: MarginRule, rigid_mass: float, velocity_gain: float) -> CascadeController:
    return CascadeController(
        position_gain=rule.position_gain, velocity_gain=velocity_gain,
        integral_time=rule.integral_ratio * rigid_mass / velocity_gain,
        velocity_feedforward=False, velocity_filter=rule.velocity_filter)


def tune_for_margins(chain: Chain, period: float, actuator: Actuator, rigid_mass: float,
                     rule: MarginRule = MarginRule(), viscous: float = 0.0) -> TunedCascade:
    """The fastest velocity PI that keeps ``rule``'s margins on this plant and drive;
    ``rigid_mass`` [kg] is the mass the drive is commissioned with (feed-forward none:
    see :func:`baseline`)."""
    m = positive("rigid_mass", rigid_mass, ControlError)
    if not isinstance(rule, MarginRule):
        raise ControlError("rule", rule, "must be a MarginRule")
    try:  # the rule is deterministic: one tuning per (plant, drive, rule) in a process
        return _tuned(chain, period, actuator, m, rule, viscous)
    except TypeError:  # an unhashable argument: tuned without the cache
        return _tune(chain, period, actuator, m, rule, viscous)


@functools.lru_cache(maxsize=64)
def _tuned(chain, period, actuator, m, rule, viscous) -> TunedCascade:
    return _tune(chain, period, actuator, m, rule, viscous)


def _tune(chain, period, actuator, m, rule, viscous) -> TunedCascade:
    def figures(gain: float) -> dict[str, LoopMargins]:
        return loop_figures(chain, _cascade(rule, m, gain), period, actuator, viscous)

    def passes(gain: float) -> bool:
        """Whether every loop of ``figures(gain)`` meets the rule's margins, stopping at
        the first that misses (the same margins, the same verdict, without the loops
        after it)."""
        return all(loop.meets(rule.phase_margin_deg, rule.gain_margin_db) for _, loop in
                   each_loop(chain, _cascade(rule, m, gain), period, actuator, viscous))

    low_hz, high_hz = rule.gain_range
    gains = m * 2 * math.pi * np.geomspace(low_hz, high_hz, 40)
    # the largest passing gain of the grid, searched from the top (the passing gains need
    # not be contiguous: the first pass from above is the largest)
    best = next((g for g in gains[::-1] if passes(g)), None)
    if best is None:
        raise ControlError(
            "rule", rule.describe(),
            f"no velocity gain with a design crossover in {low_hz:g} .. {high_hz:g} Hz meets "
            "the margins on this plant and drive")
    following = gains[np.searchsorted(gains, best) + 1] if best < gains[-1] else None
    if following is not None:
        low, high = best, following
        while high / low > 1.001:
            middle = math.sqrt(low * high)
            if passes(middle):
                low = middle
            else:
                high = middle
        best = low
    return TunedCascade(controller=_cascade(rule, m, best), rigid_mass=m, loops=figures(best))


def baseline(name: str, tuned: TunedCascade) -> CascadeController:
    """The tuned feedback with the feed-forward that ``name`` (one of BASELINES) has."""
    if name not in BASELINES:
        raise ControlError("baseline", name, f"must be one of {BASELINES}")
    return replace(tuned.controller, velocity_feedforward=name != "pi-paper",
                   acceleration_feedforward=tuned.rigid_mass if name == "pi-vff-aff" else 0.0)
