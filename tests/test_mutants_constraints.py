"""The augmented Lagrangian's multiplier and penalty update itself (issue 19's mutation run: a multiplier update
of the wrong sign, or none for a terminal constraint under D = {0}, survived the solve-level tests, because the
growing penalty alone still drives the violation below the tolerance)."""

import numpy as np
import pytest

from rh_ddp import LinearStateConstraint, StepConstraint, double_integrator_problem
from rh_ddp.constraints import AugmentedLagrangian, ConstraintOptions

C, H = np.array([[1.0, 0.0]]), np.array([-0.9])      # g(x_800) = x_800[0] + 0.9
CF, HF = np.array([[0.0, 1.0]]), np.array([0.0])     # g(x_1000) = x_1000[1]


def _lagrangian(robust: bool, options=None):
    base = double_integrator_problem(robust=robust)
    problem = type(base)(base.x0, base.nodes, base.terminal_cost,
                         [StepConstraint(800, LinearStateConstraint(C, H)),
                          StepConstraint(1000, LinearStateConstraint(CF, HF))])
    return AugmentedLagrangian(problem, options)


def _rollouts(v: int, seed: int = 0) -> np.ndarray:
    X = np.random.default_rng(seed).normal(size=(v, 1001, 2))
    X[:, :801] = X[0, :801]  # before the reset every vertex shares the trajectory
    return X


@pytest.mark.parametrize("robust", [False, True])
def test_the_multipliers_move_by_rho_times_g(robust):
    al = _lagrangian(robust)
    X = _rollouts(2 if robust else 1)
    rho = al.rho
    g_surface = X[0, 800, 0] + 0.9
    g_terminal = X[0, 1000, 1]
    al.update(X, previous_violation=np.inf)
    assert al.lams[0] == pytest.approx([rho * g_surface], rel=1e-14)
    # a terminal constraint's multiplier follows the one final state of D = {0}; with several vertices only the
    # penalty grows
    assert al.lams[1] == pytest.approx([rho * g_terminal if not robust else 0.0], rel=1e-14, abs=0.0)
    al.update(X, previous_violation=np.inf)
    assert al.lams[0] == pytest.approx([2 * rho * g_surface], rel=1e-14)


def test_the_penalty_grows_only_when_the_violation_did_not_fall_enough_and_stops_at_its_maximum():
    options = ConstraintOptions(rho0=10.0, rho_growth=4.0, rho_max=100.0, violation_decrease=0.25)
    al = _lagrangian(False, options)
    X = _rollouts(1)
    violation = al.violation(X)
    assert violation == pytest.approx(max(abs(X[0, 800, 0] + 0.9), abs(X[0, 1000, 1])), rel=1e-15)
    al.update(X, previous_violation=violation / 0.25 * 1.0001)  # fell by more than the factor: ρ kept
    assert al.rho == 10.0
    al.update(X, previous_violation=violation / 0.25 * 0.9999)  # fell by less: ρ grows
    assert al.rho == 40.0
    al.update(X, previous_violation=violation)
    assert al.rho == 100.0  # 160 capped at rho_max
    al.update(X, previous_violation=violation)
    assert al.rho == 100.0


def test_phi_and_its_derivatives_use_lambda_plus_rho_g():
    al = _lagrangian(False)
    X = _rollouts(1, seed=1)
    al.lams = [np.array([0.7]), np.array([-1.3])]
    al.rho = 3.0
    g1, g2 = X[0, 800, 0] + 0.9, X[0, 1000, 1]
    phi = 0.7 * g1 + 1.5 * g1 ** 2 - 1.3 * g2 + 1.5 * g2 ** 2
    assert al.values(X) == pytest.approx([phi], rel=1e-13)
    V_x, V_xx = al.add_to_value(1000, X[0, 1000], np.zeros(2), np.zeros((2, 2)))
    assert np.allclose(V_x, [0.0, -1.3 + 3.0 * g2], rtol=1e-14) and np.allclose(V_xx, [[0, 0], [0, 3.0]])
