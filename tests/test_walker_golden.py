"""The walker's paper task gives the numbers it gave before it was rebuilt on rh_ddp.legged: golden values measured
on the hand-written walker (commit 1f77403, the README's HS 28.122, RH 28.085), to 1e-9 relative.

The solves are the demo's and ``rh-ddp plan examples/two_link_walker.toml``'s: HS-DDP on D = {0} from zero torques,
RH-DDP on D = [-0.2, 0.2]² from HS-DDP's controls, 200 iterations at most. The grid's worst case of the README is
at the vertex (-0.2, -0.2), so the vertices' closed-loop costs give it. (The swing scenario's golden numbers are
in tests/test_walker_swing.py, whose solves are that scenario's.)
"""

from __future__ import annotations

import numpy as np
import pytest

from rh_ddp import SolverOptions, evaluate, solve
from rh_ddp.robots import two_link_walker as walker

GOLDEN_REL = 1e-9
#: x0 of the paper task (the natural step's state one step before touchdown), as the hand-written walker gave it.
GOLDEN_X0 = [0.5795300497237472, 0.9833497165053956, 0.18320149302936697, 0.3687084823442135, 0.836488273770888,
             -0.1556129836675228, 0.8507871218802951, 0.7784342803714469]
GOLDEN_HS_NOMINAL = 6.384755836966006       # HS-DDP's cost at d = 0
GOLDEN_HS_WORST = 28.12150151988932         # HS-DDP's policy in closed loop, worst over D (at d = (-0.2, -0.2))
GOLDEN_RH_WORST = 28.085153764882094        # RH-DDP's worst case over the vertices (= over the grid)
GOLDEN_HS_VERTICES = {(-0.2, -0.2): 28.12150151988932, (-0.2, 0.2): 27.366524728325718,
                      (0.2, -0.2): 4.876224232782641, (0.2, 0.2): 5.043801580468899}
GOLDEN_ITERATIONS = {"hs-ddp": 3, "rh-ddp": 70}


@pytest.fixture(scope="module")
def paper():
    problem = walker.make_walker_problem("paper")
    options = SolverOptions(max_iter=200, robust_model="lse")  # the paper's RH-DDP, as the demo names it
    hs = solve(problem.nominal(), options=options)
    rh = solve(problem, warm_start=hs.us, options=options)
    return problem, hs, rh


def test_the_paper_x0_is_the_hand_written_walkers():
    np.testing.assert_allclose(walker.natural_step_x0().x0, GOLDEN_X0, rtol=0, atol=1e-12)


def test_paper_hs_and_rh_ddp_give_the_golden_numbers(paper):
    problem, hs, rh = paper
    assert hs.converged and rh.converged
    assert (hs.iterations, rh.iterations) == (GOLDEN_ITERATIONS["hs-ddp"], GOLDEN_ITERATIONS["rh-ddp"])
    assert hs.worst_cost == pytest.approx(GOLDEN_HS_NOMINAL, rel=GOLDEN_REL)
    assert rh.worst_cost == pytest.approx(GOLDEN_RH_WORST, rel=GOLDEN_REL)
    vertices = problem.disturbance_set.vertices
    closed_loop = evaluate(problem, hs.policy, vertices).costs
    for d, cost in zip(vertices, closed_loop):
        assert cost == pytest.approx(GOLDEN_HS_VERTICES[tuple(np.round(d, 1))], rel=GOLDEN_REL)
    assert closed_loop.max() == pytest.approx(GOLDEN_HS_WORST, rel=GOLDEN_REL)
    # the README's three digits
    assert (round(float(closed_loop.max()), 3), round(rh.worst_cost, 3)) == (28.122, 28.085)
