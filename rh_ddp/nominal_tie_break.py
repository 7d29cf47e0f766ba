"""The nominal tie-break of a robust plan: among plans of the same worst case over D, the one whose nominal cost is
lowest.

The epigraph minimax (:mod:`rh_ddp.solvers.epigraph`) pins only the leaves where the worst case is reached: the
rest of the plan, its cost at d = 0 and at the other vertices, is wherever the solver's path left it (a change of
a contact penalty moved the Solo12 landing's nominal cost by a quarter with the same worst case). So once the
plan is verified and refined over D, ``rh-ddp plan`` solves the robust problem again, from RH-DDP's own warm start,
with a small weight on the nominal cost,

.. math:: \\min_\\pi\\ (1 - w) \\max_\\ell J_\\ell(\\pi) + w\\, J_0(\\pi), \\qquad w = \\text{TIE\\_BREAK\\_WEIGHT}

(``SolverOptions.nominal_weight``), verifies that plan over D the same way, and keeps it only where
:func:`keeps_tie_break` says so: a solve that ended as well (converged where the plan before converged), no limit
broken further and no more falls, stance gains as contact-consistent as the plan's, a verified worst case at most
``TIE_BREAK_TOLERANCE`` above the plan's, and a nominal cost lower by more than ``TIE_BREAK_GAIN``. The minimax
prices a leaf only where it is the worst, so a tie-break that favours the nominal can break a limit at a leaf below
the worst case (started from the minimax's own plan, the Solo12 landing's pulled on the ground at a vertex); such
a plan is solved again once with the exterior penalties heavier (``TIE_BREAK_ESCALATIONS``), as the refinement
does. A tie-break, not a trade of the
worst case for the nominal: that is ``nominal_weight``'s, which a config sets itself and which then replaces this
step. ``[solver] nominal_tie_break = false`` leaves it out; the API's :func:`rh_ddp.solve` solves the minimax
alone, the paper's problem.
"""

from __future__ import annotations

import dataclasses
import math

from .problem import HybridProblem
from .solver import SolveResult, SolverOptions, uses_epigraph
from .verify import Verification, none_broken_further

__all__ = ["TIE_BREAK_ESCALATIONS", "TIE_BREAK_GAIN", "TIE_BREAK_TOLERANCE", "TIE_BREAK_WEIGHT", "applies",
           "keeps_tie_break", "tie_break_options"]

#: The nominal cost's weight w in the tie-break solve: small, so that the worst case still decides.
TIE_BREAK_WEIGHT = 0.02
#: The tie-break's plan is kept only if its verified worst case is at most this fraction above the plan's.
TIE_BREAK_TOLERANCE = 1e-3
#: ... and only if its nominal cost is lower by more than this fraction: another plan of the same worst case and
#: nearly the same nominal is no better.
TIE_BREAK_GAIN = 0.01
#: How many times a tie-break plan that breaks a limit the plan held is solved again with the exterior penalties
#: ``rh_ddp.penalties.PENALTY_GROWTH`` times heavier (the refinement's continuation, :mod:`rh_ddp.penalties`).
TIE_BREAK_ESCALATIONS = 1


def applies(problem: HybridProblem, result: SolveResult, options: SolverOptions) -> bool:
    """Whether the tie-break runs: the epigraph model over every leaf on an uncertain D (a reduced tree,
    ``scenarios`` "active", takes no nominal weight), no nominal weight set, and a plan that did not fail and has a
    finite worst case."""
    return (options.nominal_weight == 0 and options.scenarios == "all" and not problem.disturbance_set.is_nominal
            and uses_epigraph(problem, options) and result.status.value != "failed"
            and math.isfinite(result.worst_cost))


def tie_break_options(options: SolverOptions) -> SolverOptions:
    """RH-DDP's options with the tie-break's nominal weight."""
    return dataclasses.replace(options, nominal_weight=TIE_BREAK_WEIGHT)


def keeps_tie_break(result: SolveResult, previous: SolveResult, new: Verification, old: Verification,
                    nominal_new: float, nominal_old: float, feedback_new: str = "", feedback_old: str = "") -> bool:
    """Whether the tie-break's plan (``result``, verified as ``new``, nominal cost ``nominal_new``, stored with the
    stance gains ``feedback_new``, :func:`rh_ddp.plan.executable`) replaces the plan before it (module docstring).
    Never one whose stored gains act on the stance feet's velocity where the plan's did not (contact-consistent
    gains before, the solver's own after): those are the gains a robot's soft ground makes ring
    (docs/mujoco.md)."""
    if not result.ended_as_well_as(previous):
        return False
    if feedback_old.startswith("contact-consistent") and not feedback_new.startswith("contact-consistent"):
        return False
    worst_new, worst_old = new.worst_cost()["cost"], old.worst_cost()["cost"]
    return (none_broken_further(new, old) and math.isfinite(worst_new)
            and worst_new <= worst_old + TIE_BREAK_TOLERANCE * abs(worst_old)
            and nominal_new < nominal_old - TIE_BREAK_GAIN * abs(nominal_old))
