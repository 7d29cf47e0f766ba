"""The structures a solve builds from its models' declarations are kept for the same problem's next solve
(rh_ddp.declared) only while the declarations are the same: a matrix or x0 changed in place is seen, and the
solve after it is the solve of the changed problem. And the finiteness test of the derivatives layer."""

import numpy as np

from rh_ddp import SolverOptions, double_integrator_problem, solve
from rh_ddp.declared import declarations_key, kept
from rh_ddp.derivatives import all_finite

LSE = SolverOptions(robust_model="lse")


def _problem():
    return double_integrator_problem(robust=True, horizon=60, reset_step=48)


def _same(a, b):
    for name in ("xs", "us", "Ks", "kappas", "vertex_costs"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert (a.worst_cost, a.iterations) == (b.worst_cost, b.iterations)


def test_a_second_solve_reuses_what_the_first_built_and_gives_the_same_numbers():
    problem = _problem()
    first = solve(problem, options=LSE)
    store = kept(problem)
    assert {"constant derivatives", "linear-quadratic rollout", "control box"} <= set(store)
    assert kept(problem) is store
    _same(solve(problem, options=LSE), first)


def test_a_matrix_changed_in_place_is_built_again():
    problem = _problem()
    solve(problem, options=LSE)
    key, store = declarations_key(problem), kept(problem)
    problem.nodes[0].dynamics.F[0, 1] = 0.011  # the same object, another matrix
    assert declarations_key(problem) != key
    assert kept(problem) is not store
    changed = _problem()
    changed.nodes[0].dynamics.F[0, 1] = 0.011
    _same(solve(problem, options=LSE), solve(changed, options=LSE))


def test_x0_changed_in_place_is_seen():
    problem = _problem()
    solve(problem, options=LSE)
    problem.x0[:] = [0.3, -0.2]
    _same(solve(problem, options=LSE), solve(double_integrator_problem([0.3, -0.2], robust=True, horizon=60,
                                                                       reset_step=48), options=LSE))


def test_all_finite_reads_every_entry():
    assert all_finite(np.array([1e308, 1e308]), np.zeros((3, 2)))  # (their sum would overflow)
    assert not all_finite(np.zeros(2), np.array([1.0, np.nan]))
    assert not all_finite(np.array([np.inf, -np.inf]))
    assert not all_finite(np.array([[1.0], [np.inf]]))
    assert all_finite(np.zeros((0, 2)))
