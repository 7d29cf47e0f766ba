r"""Equality constraints on the state at a step: at a reset (a switching surface), between resets (a swing foot's
height at mid-swing) or at the end, by augmented Lagrangian.

HS-DDP's way (reference [17] of the paper): a constraint :math:`g(x_s) = 0` at step s adds to the cost the term

.. math::  \phi(x_s) = \lambda^\top g(x_s) + \tfrac{\rho}{2}\, \|g(x_s)\|^2

so the value function at step s gains :math:`\phi_x = g_x^\top(\lambda + \rho g)` and, Gauss–Newton,
:math:`\phi_{xx} = \rho\, g_x^\top g_x`. At a reset step m the term sits on the pre-reset state x_m, shared by
every disturbance vertex, and is added to V just *before* the reset (after the worst-case update); at a step s
between resets it is added to V_s between the sweeps of the nodes after and before it (the problem's segments
are cut at s, :class:`~rh_ddp.problem.HybridProblem`); at the final step n it is added to the terminal cost of
every vertex's rollout. An outer loop solves the DDP with λ, ρ fixed,
then updates λ ← λ + ρ g (the first-order multiplier update) and raises ρ when the violation did not fall by a
factor ``violation_decrease``, until max |g| ≤ ``tol``. The reported costs (eq. 2) never include φ.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ProblemDefinitionError
from .problem import HybridProblem


@dataclass(frozen=True)
class ConstraintOptions:
    tol: float = 1e-4               # max |g| accepted (1e-4 m = 0.1 mm for a foot height)
    rho0: float = 1e2
    rho_growth: float = 10.0
    rho_max: float = 1e10
    violation_decrease: float = 0.25
    max_outer: int = 20
    # The DDP at fixed multipliers need not converge tightly: its solution only sets the next multipliers, and a
    # robust solve can creep along a flat valley for hundreds of iterations at 1e-9. Relative, like SolverOptions.tol.
    inner_tol: float = 1e-6


class AugmentedLagrangian:
    """The multipliers λ and penalty ρ of a problem's step constraints, and φ with its derivatives."""

    def __init__(self, problem: HybridProblem, options: ConstraintOptions | None = None):
        self.options = options or ConstraintOptions()
        for c in problem.constraints:
            if not 1 <= c.step <= problem.horizon:  # x_0 is given: a constraint on it could not be met by any control
                raise ProblemDefinitionError(
                    f"a state constraint at step {c.step} must be at a step 1..n = {problem.horizon} (x_0 is given).")
        self.terms = [(c.step, c.constraint) for c in problem.constraints]
        self.last_reset_step = max(problem.reset_steps, default=-1)
        self.lams = [np.zeros(c.ng) for _, c in self.terms]
        self.rho = self.options.rho0

    def __bool__(self) -> bool:
        return bool(self.terms)

    def values(self, X: np.ndarray) -> np.ndarray:
        """Σ φ over the terms for each rollout in X (b, n+1, nx) -> (b,)."""
        total = np.zeros(X.shape[0])
        for (step, c), lam in zip(self.terms, self.lams):
            with np.errstate(all="ignore"):
                g = np.array([c.value(x) for x in X[:, step]])
                total += g @ lam + 0.5 * self.rho * np.einsum("bi,bi->b", g, g)
        return total

    def add_to_value(self, step: int, x: np.ndarray, V_x: np.ndarray, V_xx: np.ndarray):
        """V_x + φ_x, V_xx + φ_xx for the terms at ``step`` (new arrays)."""
        for (s, c), lam in zip(self.terms, self.lams):
            if s == step:
                g, G = c.value(x), c.jacobian(x)
                V_x = V_x + G.T @ (lam + self.rho * g)
                V_xx = V_xx + self.rho * G.T @ G
        return V_x, V_xx

    def violation(self, X: np.ndarray) -> float:
        """max |g| over terms and rollouts X (b, n+1, nx)."""
        worst = 0.0
        for step, c in self.terms:
            for x in X[:, step]:
                worst = max(worst, float(np.max(np.abs(c.value(x)), initial=0.0)))
        return worst

    def update(self, X: np.ndarray, previous_violation: float) -> None:
        """λ ← λ + ρ g, then raise ρ if the violation did not fall enough. X (v, n+1, nx): every vertex's rollout.

        Before the reset every vertex shares the state, so a switching-surface multiplier is updated from it. A
        terminal constraint sees one final state per vertex but the policy has one multiplier: with a single
        vertex it is updated as usual; with several, only the penalty grows (the feedback gains then steer every
        vertex's final state onto the constraint, the violation falling like 1/ρ).
        """
        for i, (step, c) in enumerate(self.terms):
            if step <= self.last_reset_step or X.shape[0] == 1:
                self.lams[i] = self.lams[i] + self.rho * c.value(X[0, step])
        if self.violation(X) > self.options.violation_decrease * previous_violation:
            self.rho = min(self.rho * self.options.rho_growth, self.options.rho_max)
