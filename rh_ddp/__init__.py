"""rh-ddp: Robust Hybrid DDP (RH-DDP) for legged robots through uncertain impacts.

The public API is what this module re-exports; everything else is internal.
"""

from .adaptive_policy import ImpactAdaptivePolicy
from .costs import QuadraticRunningCost, QuadraticTerminalCost, RunningCost, TerminalCost
from .double_integrator import double_integrator_problem
from .errors import (DisturbanceSetError, ModelLoadError, OptionError, ProblemDefinitionError, RhDdpError,
                     ShapeError)
from .initial_state_box import InitialStateBox
from .lower_bound import vertex_optimal_costs
from .lse import log_sum_exp, softmax, worst_case_value
from .problem import (AffineReset, ControlBounds, DisturbanceSet, DynamicsModel, HybridProblem, LinearDynamics, ResetEvent,
                      LinearStateConstraint, ResetModel, ResetNode, ShiftedReset, StageNode, StateConstraint,
                      StepConstraint)
from .rollout import Evaluation, Policy, evaluate, simulate, trajectory_costs
from .scenario_tree import ScenarioTreeSolver
from .solver import DDPSolver, IterationInfo, SolveResult, SolverOptions, SolverStatus, VerboseLog, solve
from .solvers.options import IgnoredOptionWarning

__version__ = "0.1.0"

__all__ = [
    "AffineReset", "ControlBounds", "DDPSolver", "DisturbanceSet", "DisturbanceSetError", "DynamicsModel", "Evaluation", "HybridProblem",
    "ImpactAdaptivePolicy", "InitialStateBox", "IterationInfo", "LinearDynamics", "LinearStateConstraint", "ModelLoadError", "OptionError", "Policy", "ProblemDefinitionError",
    "QuadraticRunningCost", "QuadraticTerminalCost", "ResetEvent", "ResetModel", "ResetNode", "RhDdpError", "RunningCost", "ScenarioTreeSolver", "ShapeError", "ShiftedReset",
    "SolveResult", "StageNode", "SolverOptions", "IgnoredOptionWarning", "SolverStatus", "StateConstraint", "StepConstraint", "TerminalCost", "VerboseLog", "double_integrator_problem", "evaluate",
    "log_sum_exp", "simulate", "softmax", "solve", "trajectory_costs", "vertex_optimal_costs", "worst_case_value",
]
