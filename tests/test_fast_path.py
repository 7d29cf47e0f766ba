"""The package's compiled kernels (rh_ddp.kernels) against the numpy oracles of tests/reference_kernels.py.

The solver (compiled Riccati sweep and worst-case update, the compiled linear-quadratic rollout where the models
declare that structure) and the reference solver (numpy Riccati step node by node, numpy worst case, the generic
rollout) must give the same iterates to 1e-10: on the double integrator (HS-DDP and RH-DDP), on random linear
hybrid problems, and on a nonlinear user model (which takes the generic rollout with the compiled Riccati sweep).
The compiled rollout is checked against the generic rollout on its own. No test here times anything; speed lives
in benchmarks/.
"""

import math
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import reference_kernels as reference
from rh_ddp import (AffineReset, DisturbanceSet, DynamicsModel, HybridProblem, LinearDynamics, OptionError,
                    QuadraticRunningCost, QuadraticTerminalCost, ResetEvent, ResetModel, SolverOptions,
                    double_integrator_problem, solve, trajectory_costs, worst_case_value)
from rh_ddp import kernels
from rh_ddp.derivatives import ProblemDerivatives
from rh_ddp.jit import njit_cached
from rh_ddp.problem import ResetNode, StageNode
from rh_ddp.riccati import compiled_reset_step, reset_step
from rh_ddp.rollout import LinearQuadraticRollout, Policy, simulate
from rh_ddp.solver import DDPSolver

TOL = 1e-10
#: The backward pass's gains: Q_uu⁻¹ amplifies the two paths' rounding by the problem's conditioning.
GAINS_TOL = 1e-8


def close(a, b, tol=TOL):
    """Equal to tol relative to the larger magnitude (and absolutely near 0)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    scale = max(1.0, float(np.max(np.abs(b), initial=0.0)))
    return a.shape == b.shape and bool(np.all(np.abs(a - b) <= tol * scale))


def assert_same_result(r_np, r_nb, tol=TOL, beta_tol=1e-8):
    assert r_np.status == r_nb.status, (r_np.message, r_nb.message)
    assert r_np.iterations == r_nb.iterations
    assert r_np.worst_vertex == r_nb.worst_vertex
    assert math.isclose(r_np.worst_cost, r_nb.worst_cost, rel_tol=tol, abs_tol=tol)
    for name in ("xs", "us", "vertex_costs", "vertex_xs"):
        assert close(getattr(r_nb, name), getattr(r_np, name), tol), name
    for name in ("Ks", "kappas"):  # the backward pass's, which β scales: to β's tolerance where it is looser
        assert close(getattr(r_nb, name), getattr(r_np, name), max(tol, beta_tol)), name
    assert len(r_np.history) == len(r_nb.history)
    for a, b in zip(r_np.history, r_nb.history):
        assert (a.accepted, a.step, a.alpha, a.worst_vertex) == (b.accepted, b.step, b.alpha, b.worst_vertex)
        assert math.isclose(a.worst_cost, b.worst_cost, rel_tol=tol, abs_tol=tol)
        assert math.isclose(a.expected_reduction, b.expected_reduction, rel_tol=beta_tol, abs_tol=tol)
        assert math.isclose(a.beta, b.beta, rel_tol=beta_tol, abs_tol=tol)


# -- the double integrator (paper §5.1) -------------------------------------------------------------------

@pytest.mark.parametrize("robust", [False, True])
def test_double_integrator_solver_equals_the_reference(robust):
    problem = double_integrator_problem(robust=robust)
    r_np, r_nb = reference.reference_solve(problem), solve(problem, options=SolverOptions(robust_model="lse"))
    assert r_nb.converged
    assert_same_result(r_np, r_nb)
    # and the figures the README quotes
    assert math.isclose(r_nb.worst_cost, 321.02 if robust else 229.04, abs_tol=0.01)


def test_the_retired_backend_option_is_ignored_when_numba_and_refused_otherwise_in_one_sentence():
    with pytest.warns(FutureWarning, match="backend is retired and ignored"):
        assert SolverOptions.from_mapping({"backend": "numba"}) == SolverOptions()  # configs that name it still work
    with pytest.raises(OptionError, match=r"backend is retired.*tests/reference_kernels.py.*'numpy'") as exc:
        SolverOptions.from_mapping({"backend": "numpy"})
    assert str(exc.value).count(". ") == 0 and "\n" not in str(exc.value)
    with pytest.raises(OptionError, match="backend"):
        SolverOptions.from_mapping({"backend": "fortran"})


def test_compiled_rollout_applies_only_to_linear_quadratic_models():
    problem = double_integrator_problem()
    assert LinearQuadraticRollout.for_problem(problem) is not None

    class MyLinear(LinearDynamics):  # a subclass that overrides the map: it no longer declares affine structure
        def step(self, x, u):
            return super().step(x, u)

    class MyCost(QuadraticRunningCost):  # likewise for a cost that overrides its value
        def value(self, x, u):
            return super().value(x, u)

    class SameLinear(LinearDynamics):  # a subclass that changes nothing keeps the declaration
        pass

    dyn = problem.modes[0]
    sub = HybridProblem.from_schedule(problem.x0, MyLinear(dyn.F, dyn.G), problem.nodes[0].cost, problem.terminal_cost,
                        problem.horizon, problem.reset_schedule())
    assert LinearQuadraticRollout.for_problem(sub) is None
    cost = MyCost(problem.nodes[0].cost.Q, problem.nodes[0].cost.R)
    sub = HybridProblem.from_schedule(problem.x0, dyn, cost, problem.terminal_cost, problem.horizon, problem.reset_schedule())
    assert LinearQuadraticRollout.for_problem(sub) is None
    assert LinearQuadraticRollout.for_problem(NonlinearPendulumProblem.make()) is None
    same = HybridProblem.from_schedule(problem.x0, SameLinear(dyn.F, dyn.G), problem.nodes[0].cost,
                                       problem.terminal_cost, problem.horizon, problem.reset_schedule())
    assert LinearQuadraticRollout.for_problem(same) is not None


# -- random linear hybrid problems ------------------------------------------------------------------------

@st.composite
def linear_hybrid_problems(draw):
    """Random LQ hybrid problems with everything the compiled rollout handles: two modes with drifts, affine
    reset, references in the costs, one to 16 vertices, or no reset at all."""
    seed = draw(st.integers(0, 2**31 - 1))
    nx = draw(st.integers(1, 4))
    nu = draw(st.integers(1, 3))
    nd = draw(st.integers(1, 3))
    v = draw(st.integers(1, 16))
    n = draw(st.integers(3, 30))
    with_reset = draw(st.booleans()) or v > 1
    m = draw(st.integers(0, n - 1))
    two_modes = with_reset and draw(st.booleans())
    alpha = draw(st.sampled_from([0.01, 1.0, 100.0]))
    rule = draw(st.sampled_from(["tight", "paper"]))
    rng = np.random.default_rng(seed)

    def dynamics():
        return LinearDynamics(np.eye(nx) + 0.3 * rng.normal(size=(nx, nx)), rng.normal(size=(nx, nu)),
                              0.1 * rng.normal(size=nx))

    modes = [dynamics(), dynamics()] if two_modes else dynamics()
    L = rng.normal(size=(nx, nx))
    running = QuadraticRunningCost(0.1 * L @ L.T, np.eye(nu) * rng.uniform(0.1, 2.0), rng.normal(size=nx),
                                   rng.normal(size=nu))
    terminal = QuadraticTerminalCost(np.eye(nx) * rng.uniform(1.0, 10.0), rng.normal(size=nx))
    events = []
    if with_reset:
        V = rng.normal(size=(v, nd))
        V = V - V.mean(axis=0) if v > 1 else np.zeros((1, nd))
        reset = AffineReset(np.eye(nx) + 0.3 * rng.normal(size=(nx, nx)), rng.normal(size=(nx, nd)),
                            0.1 * rng.normal(size=nx))
        events = [ResetEvent(m, reset, DisturbanceSet(V))]
    problem = HybridProblem.from_schedule(rng.normal(size=nx), modes, running, terminal, n, events)
    us = rng.normal(size=(n, nu))
    for ev in events:
        us[ev.step] = 0.0
    return problem, us, alpha, rule


def _vertices(problem):
    return problem.scenario_vertices()


def _solver(problem, oracle=False, alpha=1.0, rule="tight", mu=1e-9):
    """A DDPSolver (the reference solver if ``oracle``) whose named steps a test calls one by one, at a given α,
    β rule and μ."""
    solver = (reference.ReferenceSolver if oracle else DDPSolver)(problem, SolverOptions(beta_rule=rule))
    solver.alpha, solver.mu = alpha, mu
    return solver


@given(linear_hybrid_problems(), st.sampled_from([0.0, 1.0, 0.25]))
@pytest.mark.slow
def test_property_compiled_rollout_equals_reference(case, eps):
    """Slow (marked slow, run in CI): a hypothesis property: the compiled rollout against the numpy reference on
    every generated problem (the profile's example budget)."""
    problem, us, _, _ = case
    rng = np.random.default_rng(1)
    n, nx, nu = problem.horizon, problem.nx, problem.nu
    policy = Policy(rng.normal(size=(n + 1, nx)), us, 0.3 * rng.normal(size=(n, nu, nx)))
    kappas = rng.normal(size=(n, nu))
    D = _vertices(problem)
    X, U = simulate(problem, policy, D, kappas, eps)
    costs = trajectory_costs(problem, X, U)
    fast = LinearQuadraticRollout.for_problem(problem)
    assert fast is not None
    X2, U2, costs2 = fast(policy, D, kappas, eps)
    assert close(X2, X) and close(U2, U) and close(costs2, costs)


@given(linear_hybrid_problems())
@pytest.mark.slow
def test_property_compiled_backward_pass_equals_reference(case):
    """Slow (marked slow, run in CI): a hypothesis property: the compiled backward pass against the numpy reference
    on every generated problem (the profile's example budget)."""
    problem, us, alpha, rule = case
    D = _vertices(problem)
    out = []
    for oracle in (True, False):
        bp = _solver(problem, oracle, alpha, rule)
        bp.set_candidate(Policy(np.zeros((problem.horizon + 1, problem.nx)), us,
                                np.zeros((problem.horizon, problem.nu, problem.nx))))
        dV = bp.backward_pass()
        out.append((bp, dV))
    (bp_np, dV_np), (bp_nb, dV_nb) = out
    assert dV_np is not None and dV_nb is not None
    assert close(dV_nb, dV_np)
    # the gains to GAINS_TOL: on an ill-conditioned generated problem (an expected reduction of 3e7) the two
    # paths' rounding already differs by 2e-10 of the largest gain; a wrong kernel differs at order one
    assert close(bp_nb.Ks, bp_np.Ks, GAINS_TOL) and close(bp_nb.kappas, bp_np.kappas, GAINS_TOL)
    assert math.isclose(bp_nb.beta, bp_np.beta, rel_tol=1e-8, abs_tol=TOL)


def test_the_reference_solver_runs_the_numpy_oracles_and_the_solver_the_compiled_kernels(monkeypatch):
    """Without this, the comparisons above could compare the compiled kernels with themselves."""
    calls = {"riccati_step": 0, "worst_case_value": 0}
    for name in calls:
        original = getattr(reference, name)

        def counted(*args, _original=original, _name=name):
            calls[_name] += 1
            return _original(*args)

        monkeypatch.setattr(reference, name, counted)
    problem = double_integrator_problem(horizon=20, reset_step=12)
    xs, us = np.zeros((21, 2)), np.zeros((20, 1))
    assert _solver(problem).backward_pass(xs, us, 0) is not None
    assert _solver(problem).fast_rollout is not None
    assert calls == {"riccati_step": 0, "worst_case_value": 0}
    oracle = _solver(problem, oracle=True)
    assert oracle.backward_pass(xs, us, 0) is not None
    assert oracle.fast_rollout is None
    assert calls == {"riccati_step": 19, "worst_case_value": 1}  # 19 stage nodes and the reset node


@given(linear_hybrid_problems())
@settings(max_examples=int(os.environ.get("RH_DDP_PROPERTY_EXAMPLES", "20")))
@pytest.mark.slow
def test_property_solves_agree(case):
    """Slow (marked slow, run in CI): a hypothesis property: two whole solves (compiled and reference) per generated
    problem, on 20 problems (each is two 30-iteration solves; the long campaign, RH_DDP_PROPERTY_EXAMPLES, runs as
    many as the other properties)."""
    problem, us, alpha, rule = case
    opts = dict(beta_rule=rule, alpha0=alpha, alpha_max=max(alpha, 1e3), max_iter=30, robust_model="lse")
    r_np = reference.reference_solve(problem, warm_start=us, options=SolverOptions(**opts))
    r_nb = solve(problem, warm_start=us, options=SolverOptions(**opts))
    # Whole solves compound rounding over 30 iterations, and on rare ill-conditioned instances the tight β's
    # bisection decides feasibility on a nearly active condition, where the oracle's and the kernel's eigenvalue
    # rounding move β by up to ~1e-5 relative (both valid; README "Guarantees"): costs and trajectories to 1e-6,
    # β, the expected reduction and the gains β scales to 1e-4. A wrong formula differs by orders more; the single-kernel properties
    # above hold to 1e-10.
    assert_same_result(r_np, r_nb, tol=1e-6, beta_tol=1e-4)


def test_indefinite_q_uu_fails_in_the_solver_and_the_reference_at_the_same_regularisation():
    """A user cost with a concave control term: Q_uu + μI is indefinite for small μ in both sweeps."""

    class ConcaveControlCost(QuadraticRunningCost):
        def derivatives(self, xs, us):
            l_x, l_u, l_xx, l_uu, l_ux = super().derivatives(xs, us)
            return l_x, l_u, l_xx, l_uu - 3.0 * np.eye(len(self.R)), l_ux

    problem = double_integrator_problem(horizon=50, reset_step=30)
    problem = HybridProblem.from_schedule(problem.x0, problem.modes, ConcaveControlCost(problem.nodes[0].cost.Q, [[1.0]]),
                            problem.terminal_cost, 50, problem.reset_schedule())
    D = _vertices(problem)
    xs, us = np.zeros((51, 2)), np.zeros((50, 1))
    for mu in (1e-9, 1.0, 2.9, 3.5, 10.0):
        got = [_solver(problem, oracle, 1.0, "tight", mu).backward_pass(xs, us, 0) for oracle in (True, False)]
        assert (got[0] is None) == (got[1] is None)
        if got[0] is not None:
            assert close(got[1], got[0])


# -- the reset's worst-case update -------------------------------------------------------------------------

@given(st.integers(0, 2**31 - 1), st.integers(1, 6), st.integers(2, 32),
       st.sampled_from([0.01, 1.0, 100.0, 1e4]), st.sampled_from(["tight", "paper"]))
def test_property_worst_case_value_matches_the_reference(seed, nx, v, alpha, rule):
    rng = np.random.default_rng(seed)
    L = rng.normal(size=(nx, nx))
    A = L @ L.T + 0.1 * np.eye(nx)
    B = rng.normal(size=(v, nx)) * rng.uniform(0.01, 10.0)
    C = rng.normal(size=v) * rng.uniform(0.01, 10.0)
    ref = reference.worst_case_value(A, B, C, alpha, rule)
    got = worst_case_value(A, B, C, alpha, rule)  # rh_ddp's, compiled
    assert math.isclose(got.beta, ref.beta, rel_tol=1e-8, abs_tol=1e-300)
    assert math.isclose(got.lse0, ref.lse0, rel_tol=1e-14)
    assert close(got.V_x, ref.V_x) and close(got.V_xx, ref.V_xx, 1e-9) and close(got.s, ref.s)
    assert close(got.gaps, ref.gaps, 1e-12)


@given(st.integers(0, 2**31 - 1), st.integers(1, 5), st.integers(1, 3), st.integers(1, 6),
       st.sampled_from([0.01, 1.0, 100.0]), st.sampled_from(["tight", "paper"]), st.sampled_from([1.0, 0.3]))
def test_property_compiled_reset_step_matches_the_numpy_statement(seed, nx, nd, v, alpha, rule, eta):
    """rh_ddp.riccati.compiled_reset_step (eq. 11 or eq. 18 compiled, rh_ddp.kernels.reset_quadratics) against
    rh_ddp.riccati.reset_step (eq. 18 in numpy), both with the compiled worst case: the same update."""
    rng = np.random.default_rng(seed)
    P_x, P_d = rng.normal(size=(nx, nx)), rng.normal(size=(nx, nd))
    L = rng.normal(size=(nx, nx))
    V_x, V_xx = rng.normal(size=nx), L @ L.T + 0.1 * np.eye(nx)
    offsets = rng.normal(size=(v, nd))
    offsets[rng.integers(v)] = 0.0  # the linearisation vertex
    ref = reset_step(P_x, P_d, V_x, V_xx, offsets, alpha, rule, worst_case_value, eta)
    got = compiled_reset_step(P_x, P_d, V_x, V_xx, offsets, alpha, rule, eta)
    assert close(got.V_x, ref.V_x, 1e-12) and close(got.V_xx, ref.V_xx, 1e-9)
    assert (got.worst_case is None) == (ref.worst_case is None) == (v == 1)
    if v > 1:
        assert math.isclose(got.worst_case.beta, ref.worst_case.beta, rel_tol=1e-8, abs_tol=1e-300)


@given(st.integers(0, 2**31 - 1), st.integers(0, 40))
def test_property_declared_cost_gradients_match_the_numpy_statement(seed, lo):
    """The derivatives layer's gradients of declared quadratic costs (rh_ddp.kernels.quadratic_gradients, one
    compiled call) against 2(x − x_ref)'Q and 2(u − u_ref)'R in numpy, from node lo on, on a problem whose two
    modes have different weights and references (zero rows at the reset node and before lo)."""
    rng = np.random.default_rng(seed)
    nx, nu, n, m = 3, 2, 40, 25
    def cost():
        Lq, Lr = rng.normal(size=(nx, nx)), rng.normal(size=(nu, nu))
        return QuadraticRunningCost(Lq @ Lq.T, Lr @ Lr.T + np.eye(nu), x_ref=rng.normal(size=nx),
                                    u_ref=rng.normal(size=nu))
    F, G = np.eye(nx) + 0.1 * rng.normal(size=(nx, nx)), rng.normal(size=(nx, nu))
    before, after = StageNode(LinearDynamics(F, G), cost()), StageNode(LinearDynamics(F, G), cost())
    reset = ResetNode(AffineReset(np.eye(nx), np.ones((nx, 1))), DisturbanceSet.box([-1.0], [1.0]))
    problem = HybridProblem(rng.normal(size=nx), [before] * m + [reset] + [after] * (n - m - 1),
                            QuadraticTerminalCost(np.eye(nx)))
    xs, us = rng.normal(size=(n + 1, nx)), rng.normal(size=(n, nu))
    der = ProblemDerivatives(problem).along(xs, us, np.zeros(1), lo)
    l_x, l_u = reference.quadratic_gradients(problem, xs, us, lo)
    assert close(der.l_x, l_x, 1e-13) and close(der.l_u, l_u, 1e-13)
    assert not der.l_x[m].any() and not der.l_x[:lo].any() and not der.l_u[:lo].any()


# -- a nonlinear user model: generic rollout, compiled Riccati sweep --------------------------------------

class PendulumDynamics(DynamicsModel):
    """A torque-driven pendulum, explicit Euler: θ' = θ + Δt ω, ω' = ω + Δt (−sin θ − 0.1 ω + u)."""

    nx, nu = 2, 1

    def __init__(self, dt=0.05):
        self.dt = dt

    def step(self, x, u):
        return np.array([x[0] + self.dt * x[1], x[1] + self.dt * (-np.sin(x[0]) - 0.1 * x[1] + u[0])])

    def jacobians(self, x, u):
        dt = self.dt
        return (np.array([[1.0, dt], [-dt * np.cos(x[0]), 1.0 - 0.1 * dt]]), np.array([[0.0], [dt]]))


class KickReset(ResetModel):
    """An impact that scales the rate nonlinearly and kicks it by d: ω⁺ = ω − 0.2 sin(ω) + d."""

    nx, nd = 2, 1

    def apply(self, x, d):
        return np.array([x[0], x[1] - 0.2 * np.sin(x[1]) + d[0]])

    def jacobians(self, x, d):
        return np.array([[1.0, 0.0], [0.0, 1.0 - 0.2 * np.cos(x[1])]]), np.array([[0.0], [1.0]])


class NonlinearPendulumProblem:
    @staticmethod
    def make(robust=True, n=80, m=50):
        D = DisturbanceSet.box([-0.3], [0.3]) if robust else DisturbanceSet.nominal(1)
        return HybridProblem.from_schedule(np.array([1.0, 0.0]), PendulumDynamics(), QuadraticRunningCost(np.diag([1.0, 0.1]),
                             [[0.05]]), QuadraticTerminalCost(np.diag([50.0, 10.0])), n,
                             [ResetEvent(m, KickReset(), D)])


@pytest.mark.parametrize("robust", [False, True])
def test_nonlinear_user_model_solver_equals_the_reference(robust):
    problem = NonlinearPendulumProblem.make(robust)
    opts = SolverOptions(max_iter=60, robust_model="lse")  # the reference is the paper's RH-DDP
    r_np = reference.reference_solve(problem, options=opts)
    r_nb = solve(problem, options=opts)
    assert r_nb.iterations > 1
    assert_same_result(r_np, r_nb, tol=1e-9)


# -- compilation -------------------------------------------------------------------------------------------

def test_kernels_compile_without_a_cache_location():
    """Where numba finds no writable cache directory (here: a function without a source file), the decorator
    falls back to in-memory compilation instead of raising."""
    namespace = {}
    exec(compile("def twice(a):\n    return 2.0 * a\n", "<generated>", "exec"), namespace)
    twice = njit_cached(namespace["twice"])
    assert twice(np.ones(3)).tolist() == [2.0, 2.0, 2.0]


def test_each_problem_size_gets_its_own_compiled_kernel():
    assert kernels.dims(3) == (0, 0, 0)
    for nx, nu in ((1, 1), (3, 2)):
        rng = np.random.default_rng(nx)
        problem = HybridProblem.from_schedule(rng.normal(size=nx), LinearDynamics(np.eye(nx), rng.normal(size=(nx, nu))),
                                QuadraticRunningCost(np.eye(nx), np.eye(nu)), QuadraticTerminalCost(np.eye(nx)), 5)
        assert_same_result(reference.reference_solve(problem), solve(problem))
