"""Whether the loop a trial runs can stay bounded, known before its numbers are read.

A divergence bound on the states catches a loop that blows up within the trial; it
cannot catch one that grows slowly (a spectral radius of 1.0003 per sample doubles in
2,300 samples), which then returns plausible-looking numbers at one length and
kilometres at another. The sampled linear loop says it at any length: the spectral
radius of its closed-loop matrix (:func:`cmmsd.control.loops.closed_loop_matrix`, the
simulator's loop: plant, drive with its delay and current loop, the accelerometers'
low-pass, the motor's viscous friction, the controller's own states). A radius of 1 or
more flags the trial as diverging (:attr:`cmmsd.sim.Trial.spectral_radius`,
:attr:`cmmsd.sim.BatchResult.spectral_radius`, and an :class:`UnstableLoopWarning`),
whatever kernel ran it (dense, modal, lockstep) and however long it was.

What it leaves out, by construction: Coulomb friction and stiction, the encoder's
quantisation and the force limit (nonlinear; an unstable linear loop may then end in a
bounded limit cycle, which is still flagged), hardening springs and workspace maps (no
single linear loop: None is returned), and an open-loop force (no loop).
"""

from __future__ import annotations

from ..boundary import checked, checked_fields
from ..errors import SimulationError

import functools
import math
import warnings

import numpy as np

from ..control import AccelerationFeedback, CascadeController
from ..model import Actuator, Chain


class UnstableLoopWarning(RuntimeWarning):
    """A trial ran a sampled loop whose spectral radius is 1 or more: its numbers are a
    transient of a diverging loop, not a result."""


@functools.lru_cache(maxsize=4096)
def _radius(chain: Chain, controller, period: float, actuator: Actuator,
            accelerometer_bandwidth: float, viscous: float) -> float:
    from ..control.loops import closed_loop_on_chain

    # bit for bit closed_loop_matrix's matrix (tested), the sampled plant cached and
    # without its three checked intermediate systems
    matrix = closed_loop_on_chain(chain, controller, period, actuator, viscous,
                                  accelerometer_bandwidth)
    return float(np.max(np.abs(np.linalg.eigvals(matrix))))


@checked(SimulationError)
def loop_spectral_radius(chain: Chain, controller, period: float, actuator: Actuator,
                         accelerometer_bandwidth: float = math.inf,
                         viscous: float = 0.0) -> float | None:
    """The spectral radius of the sampled linear loop of ``controller`` on ``chain``
    (see the module), or None where there is no single linear loop (an open-loop force,
    hardening springs). Cached: a learning run asks it once per controller."""
    if not isinstance(controller, (AccelerationFeedback, CascadeController)):
        return None
    if not chain.is_linear:
        return None
    return _radius(chain, controller, float(period), actuator, float(accelerometer_bandwidth),
                   float(viscous))


def warn_if_unstable(radius: float | None, where: str) -> None:
    if radius is not None and not radius < 1.0:
        warnings.warn(UnstableLoopWarning(
            f"{where}: the sampled loop's spectral radius is {radius:.6f} >= 1 (linear part: "
            "Coulomb friction, quantisation and the force limit left out); the trial's "
            "numbers are a transient of a diverging loop, not a result"), stacklevel=4)
