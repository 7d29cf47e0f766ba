"""A running cost's term on the node's next state (rh_ddp.next_state_cost.NextStateTerm), on a linear system and
a term of the test's own whose values and derivatives are known: l(x, u) = l_0(x, u) + t(A x + B u), its gradient
and Gauss–Newton Hessian through the dynamics' Jacobians, every row of a batch its own (a row whose term is zero
around its next state leaves the others' alone), and a next state that is not finite adds nothing."""

from __future__ import annotations

import numpy as np

from rh_ddp.costs import QuadraticRunningCost
from rh_ddp.next_state_cost import NextStateTerm

rng = np.random.default_rng(11)
NX, NU = 4, 2
A, B = rng.standard_normal((NX, NX)), rng.standard_normal((NX, NU))
C = np.diag([1.0, 2.0, 3.0, 4.0])


class _Linear:
    nx, nu = NX, NU

    def step(self, x, u):
        return A @ x + B @ u

    def jacobians(self, x, u):
        return A, B


class _Hinge(NextStateTerm):
    """t(y) = ½ yᵀ C y where y₀ > 0, 0 elsewhere (None: nothing to add), as a penalty that is zero inside a limit."""

    weight = 1.0

    def next_value(self, y):
        return 0.5 * float(y @ C @ y) if y[0] > 0 else 0.0

    def next_derivatives(self, y):
        return (C @ y, C) if y[0] > 0 else None


def _term():
    base = QuadraticRunningCost(np.eye(NX), 0.1 * np.eye(NU))
    return base, _Hinge(base, _Linear())


def _rows(n):
    xs, us = rng.standard_normal((n, NX)), rng.standard_normal((n, NU))
    return xs, us


def test_the_value_is_the_base_plus_the_term_at_the_next_state_row_by_row():
    base, term = _term()
    xs, us = _rows(8)
    y = xs @ A.T + us @ B.T
    expected = base.value(xs, us) + np.where(y[:, 0] > 0, 0.5 * np.einsum("ij,jk,ik->i", y, C, y), 0.0)
    np.testing.assert_allclose(term.value(xs, us), expected, rtol=1e-12)
    assert (y[:, 0] > 0).any() and (y[:, 0] <= 0).any()  # both kinds of row


def test_the_derivatives_go_through_the_dynamics_jacobians_and_each_row_keeps_its_own():
    base, term = _term()
    xs, us = _rows(8)
    y = xs @ A.T + us @ B.T
    order = np.argsort(y[:, 0] > 0)  # the rows whose term is zero first: each must leave the later ones alone
    xs, us, y = xs[order], us[order], y[order]
    got = term.derivatives(xs, us)
    l_x, l_u, l_xx, l_uu, l_ux = base.derivatives(xs, us)
    for k in range(len(xs)):
        on = y[k, 0] > 0
        g = C @ y[k] if on else np.zeros(NX)
        H = C if on else np.zeros((NX, NX))
        np.testing.assert_allclose(got[0][k], l_x[k] + A.T @ g, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(got[1][k], l_u[k] + B.T @ g, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(got[2][k], l_xx[k] + A.T @ H @ A, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(got[3][k], l_uu[k] + B.T @ H @ B, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(got[4][k], l_ux[k] + B.T @ H @ A, rtol=1e-12, atol=1e-12)
    # the gradient is the value's, by central differences (the Hessian is Gauss-Newton, and exact here: t is quadratic)
    k = int(np.flatnonzero(y[:, 0] > 0.5)[0]) if (y[:, 0] > 0.5).any() else len(xs) - 1
    h = 1e-6
    fd = [(term.value(xs[k] + h * e, us[k]) - term.value(xs[k] - h * e, us[k])) / (2 * h) for e in np.eye(NX)]
    np.testing.assert_allclose(got[0][k], fd, rtol=1e-6, atol=1e-8)


def test_a_next_state_that_is_not_finite_adds_nothing_and_a_state_that_is_not_finite_stays_so():
    base, term = _term()
    xs, us = _rows(3)
    blown = _Hinge(base, type("Blown", (_Linear,), {"step": lambda self, x, u: np.full(NX, np.inf)})())
    np.testing.assert_array_equal(blown.value(xs, us), base.value(xs, us))
    xs[1, 2] = np.nan
    assert np.isnan(term.value(xs, us)[1]) and np.all(np.isfinite(term.value(xs, us)[[0, 2]]))
