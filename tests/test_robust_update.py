"""What only the robust update at the reset can do (issue 19): reach the exact minimax to 1e-6, balance the vertex
costs, converge in few iterations, and keep Theorem 1's bound on enough random instances to see a missing β.

An audit planted two bugs that the looser tests let through: dropping β from the reset's value update, and using
eq. (11) (the nominal update) at the reset. Both still reach the minimax within 0.2 % on the double integrator
(321.0229 against 321.0193) — but not to 1e-6 with the vertex costs balanced, nor within the iteration budget
below, and a missing β breaks Theorem 1's bound within a few hundred random instances. The exact minimax comes
from ``lq_reference`` (convex duality, a sparse KKT system: no Riccati recursion, no solver code).
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings

from rh_ddp import SolverOptions, double_integrator_problem, evaluate, solve

from lq_reference import exact_minimax
from test_solver_linear import (F_DI, G_DI, Q_DI, QF_DI, R_DI, linear_hybrid_problems,
                                test_property_theorem1_one_full_step_raises_worst_case_by_at_most_log_v_over_alpha
                                as _theorem1)

# α up to 1e8 leaves the surrogate a gap of log 2 / 1e8: the minimax itself, not an approximation of it, is the target.
TIGHT = SolverOptions(robust_model="lse", tol=1e-12, alpha_max=1e8)  # the robust update at the reset: the LSE's
X0S = [(-0.4162, -1.2591), (0.3, 0.8), (-1.0, 0.0)]


@pytest.fixture(scope="module", params=X0S, ids=lambda x0: f"x0={x0}")
def tight_solve(request):
    x0 = request.param
    exact, lam = exact_minimax(F_DI, G_DI, Q_DI, R_DI, QF_DI, x0, 1000, 800, np.eye(2),
                               offsets=([0.0, 0.0], [0.0, 1.0]))
    problem = double_integrator_problem(x0)
    return problem, solve(problem, options=TIGHT), exact, lam


def test_rh_ddp_reaches_the_exact_minimax_to_1e6(tight_solve):
    problem, result, exact, _ = tight_solve
    assert result.converged, result.message
    assert abs(result.worst_cost - exact) <= 1e-6 * exact
    # the closed-loop worst case of the returned policy is the same number (the vertices are D's worst points)
    grid = evaluate(problem, result.policy, problem.disturbance_set.grid(11))
    assert abs(grid.worst_cost - exact) <= 1e-6 * exact


def test_rh_ddp_balances_the_vertex_costs(tight_solve):
    """At the minimax of this problem both vertices are active (the dual weight λ lies inside (0, 1)), so the two
    costs must be equal; a nominal update at the reset optimises one vertex and leaves the other behind."""
    _, result, _, lam = tight_solve
    assert 0.01 < lam < 0.99
    assert np.ptp(result.vertex_costs) <= 1e-7 * result.worst_cost


def test_rh_ddp_converges_within_25_iterations_at_tight_tolerance(tight_solve):
    _, result, _, _ = tight_solve
    assert result.iterations <= 25, (result.iterations, result.message)
    # every accepted iterate lowered the true worst case, or raised it by at most Theorem 1's log(v)/α
    for info in result.history:
        if info.accepted:
            assert info.reduction >= -math.log(len(result.vertices)) / info.alpha - 1e-9 * result.worst_cost


# Theorem 1 on enough random instances to matter: a dropped β breaks it within ~100 of these (not within 60).
THEOREM1_EXAMPLES = max(600, settings().max_examples)


@settings(max_examples=THEOREM1_EXAMPLES)
@given(linear_hybrid_problems())
@pytest.mark.slow
def test_property_theorem1_on_600_instances(case):
    """Slow (marked slow, run in CI): Theorem 1 on 600 fixed instances: each planted bug of an earlier audit failed
    only 6-10 of them, so fewer would miss it."""
    _theorem1.hypothesis.inner_test(case)
