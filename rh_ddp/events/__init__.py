"""Touchdowns triggered by the guard, not by the clock (issue 35): vector-space hybrid systems whose impact
happens where the foot meets a ground of uncertain height, and the exact derivatives through it.

One concept a module: a contact mode and its semi-implicit step (:mod:`.mode`), the guard (:mod:`.guard`), the
reset (:mod:`.reset`), the period through a touchdown (:mod:`.touchdown`), the problem that computes every node's
model (:mod:`.problem`), the event-triggered policies (:mod:`.policy`), a fixed-step plan run event-triggered (:mod:`.fixed_step`) and rollouts (:mod:`.rollout`), the
reference robot (:mod:`.hopper`), the robust optimum by an independent method (:mod:`.reference`), and the numbers
of the design notes (:mod:`.report`, ``python -m rh_ddp.events.report``). The solver is
:class:`rh_ddp.solvers.event_tree.EventTreeSolver`. The maths: docs/design-terrain.md.
"""

from .guard import FootHeight, GroundGuard, StateComponentHeight
from .hopper import hopper_landing
from .mode import Mode, StepJacobians, semi_implicit_jacobians, semi_implicit_step, vector_field
from .fixed_step import ChartedLaw, fixed_step_event_policy
from .policy import BranchedEventPolicy, EventPolicy, FeedbackLaw
from .problem import TouchdownProblem
from .reference import ReferenceSolution, epigraph_reference, interval_values
from .reset import PlasticImpact, Reset
from .rollout import EventRollout, PolicyGradient, continued_rollout, event_rollout, policy_gradient, rollout_gradient
from .touchdown import (GrazingTouchdown, TouchdownStep, classical_saltation, contact_saltation, continued_fraction,
                        continued_touchdown_step, crossing_fraction, touchdown_step)

__all__ = ["BranchedEventPolicy", "ChartedLaw", "EventPolicy", "EventRollout", "FeedbackLaw", "FootHeight", "GrazingTouchdown",
           "GroundGuard", "Mode", "PlasticImpact", "PolicyGradient", "ReferenceSolution", "Reset",
           "StateComponentHeight", "StepJacobians", "TouchdownProblem", "TouchdownStep", "classical_saltation",
           "contact_saltation", "continued_fraction", "continued_rollout", "continued_touchdown_step",
           "crossing_fraction", "epigraph_reference", "event_rollout",
           "fixed_step_event_policy", "hopper_landing", "interval_values", "policy_gradient",
           "rollout_gradient",
           "semi_implicit_jacobians", "semi_implicit_step", "touchdown_step", "vector_field"]
