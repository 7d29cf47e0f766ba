"""``riccati.riccati_sweep``'s report of where Q_uu + μI is not positive definite (issue 19's mutation run: a sweep
that took a failure at step 0 for success survived, since no test made the very first step indefinite)."""

import numpy as np
import pytest

from rh_ddp.riccati import riccati_sweep


def _sweep(bad_steps, n=4, mu=0.0):
    nx, nu = 2, 1
    l_x, l_u = np.zeros((n, nx)), np.ones((n, nu))
    l_xx, l_uu, l_ux = np.zeros((n, nx, nx)), np.ones((n, nu, nu)), np.zeros((n, nu, nx))
    for k in bad_steps:
        l_uu[k] = -5.0
    f_x = np.tile(np.eye(nx), (n, 1, 1))
    f_u = np.tile(np.array([[0.0], [0.1]]), (n, 1, 1))
    V_x, V_xx = np.zeros(nx), np.zeros((nx, nx))
    Ks, kappas, dV = np.zeros((n, nu, nx)), np.zeros((n, nu)), np.zeros(2)
    return riccati_sweep(l_x, l_u, l_xx, l_uu, l_ux, f_x, f_u, V_x, V_xx, 0, n, mu, Ks, kappas, dV), kappas


@pytest.mark.parametrize("bad, first", [((), None), ((0,), 0), ((2,), 2), ((1, 3), 3)])
def test_the_sweep_names_the_first_indefinite_step_from_the_end_step_0_included(bad, first):
    failed, kappas = _sweep(bad)
    assert failed == first and (failed is None) == (first is None)
    if first is None:
        assert np.allclose(kappas, -1.0)  # κ = -Q_uu⁻¹ Q_u with Q_uu = 1, Q_u = 1 (V = 0 throughout)


def test_regularisation_makes_the_indefinite_step_definite():
    failed, kappas = _sweep((0,), mu=6.0)
    assert failed is None
    assert kappas[0, 0] == pytest.approx(-1.0 / (-5.0 + 6.0))
