"""What computes the force: acceleration feedback (Theorem 1) and the cascaded baseline."""

from .acceleration_feedback import AccelerationFeedback
from .cascade import CascadeController
from .supervision import Supervision
from .closed_loop import closed_loop_matrix, feedforward_loop
from .loops import (DiscreteSystem, LoopMargins, controller_system, loop_at_force, loop_figures,
                    margins, pd_loop, plant_with_drive, position_loop, spectral_radius, velocity_loop)

__all__ = ["AccelerationFeedback", "CascadeController", "DiscreteSystem", "LoopMargins",
           "closed_loop_matrix", "controller_system", "feedforward_loop", "loop_at_force",
           "loop_figures", "margins", "pd_loop", "plant_with_drive", "position_loop", "spectral_radius",
           "Supervision", "velocity_loop"]
