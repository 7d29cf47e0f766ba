"""Touchdowns triggered by the guard, not by the clock (issue 35): vector-space hybrid systems whose impact
happens where the foot meets a ground of uncertain height, and the exact derivatives through it.

One concept a module: a contact mode and its semi-implicit step (:mod:`.mode`), the guard (:mod:`.guard`), the
reset (:mod:`.reset`), the period through a touchdown (:mod:`.touchdown`). The maths: docs/design-terrain.md.
"""

from .guard import FootHeight, GroundGuard, StateComponentHeight
from .mode import Mode, StepJacobians, semi_implicit_jacobians, semi_implicit_step, vector_field
from .reset import PlasticImpact, Reset
from .policy import BranchedEventPolicy, EventPolicy, FeedbackLaw
from .problem import TouchdownProblem
from .rollout import EventRollout, PolicyGradient, event_rollout, rollout_gradient
from .touchdown import (GrazingTouchdown, TouchdownStep, classical_saltation, crossing_fraction, touchdown_step)

__all__ = ["BranchedEventPolicy", "EventPolicy", "EventRollout", "FeedbackLaw", "PolicyGradient", "TouchdownProblem", "event_rollout",
           "rollout_gradient", "FootHeight", "GrazingTouchdown", "GroundGuard", "Mode", "PlasticImpact", "Reset", "StateComponentHeight",
           "StepJacobians", "TouchdownStep", "classical_saltation", "crossing_fraction", "semi_implicit_jacobians",
           "semi_implicit_step", "touchdown_step", "vector_field"]
