"""Planar contacts in the general legged API (``contact_type="planar_xz"``), and the two-link walker built on it
(rh_ddp.robots.two_link_walker) against the hand-written reference (tests/reference_walker.py).

Derivatives are compared with central differences on the manifold (h = 1e-6) by the norm-wise relative error
‖A − A_fd‖ / max(‖A_fd‖, 1), on the fixed-base walker and on the same URDF with a free-flyer root (a quaternion
far from identity), with one and two planar contacts.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from rh_ddp.numdiff import tangent_central_difference
from rh_ddp import SolverOptions, evaluate, solve
from rh_ddp.errors import ProblemDefinitionError
from rh_ddp.legged import (PLANAR_XZ, ContactDynamics, ImpactReset, MultibodyState, VelocityDisturbance,
                           load_robot)
from rh_ddp.robots import two_link_walker as walker

import reference_walker as reference

#: The walker's relabelling on the whole state [q; v].
STATE_RELABEL = np.kron(np.eye(2), walker.RELABEL)

H = 1e-6
DERIVATIVE_TOL = 1e-5
MATCH_TOL = 1e-9
#: The contacts' Baumgarte frequency in the KKT checks (K_p = ω², K_d = 2ω), not the default, so that a model
#: ignoring its argument fails.
OMEGA = 17.0


def rel_err(A, A_fd) -> float:
    return float(np.linalg.norm(A - A_fd) / max(np.linalg.norm(A_fd), 1.0))


def manifold_jacobian(fun, x, state: MultibodyState):
    """∂(fun(x ⊕ δ) ⊖ fun(x))/∂δ by central differences on the manifold."""
    return tangent_central_difference(fun, x, state, state, H)


def euclidean_jacobian(fun, z, state: MultibodyState):
    """∂(fun(z + δ) ⊖ fun(z))/∂δ for a Euclidean argument z (controls, disturbances)."""
    return tangent_central_difference(fun, z, state, None, H)


def random_walker_state(rng) -> np.ndarray:
    q = np.array([rng.uniform(-1.0, 1.0), rng.uniform(0.7, 1.1), rng.uniform(-0.6, 0.6), rng.uniform(-1.2, 1.2)])
    return np.concatenate([q, rng.normal(size=4)])


@pytest.fixture(scope="module")
def fixed():
    return load_robot(walker.default_urdf_path(), floating_base=False).model


@pytest.fixture(scope="module")
def floating():
    """The walker's legs on a free-flyer hip (the URDF with a free-flyer root, its hip sliders locked: with them
    the free-flyer's x and z would duplicate them and M would be singular); nq = 9, nv = 8."""
    model = pin.buildModelFromUrdf(walker.default_urdf_path(), pin.JointModelFreeFlyer())  # singular until reduced
    sliders = [model.getJointId(name) for name in ("hip_x", "hip_z")]
    return pin.buildReducedModel(model, sliders, pin.neutral(model))


def floating_state(model, rng) -> np.ndarray:
    """A generic free-flyer walker state: the base tilted and twisted, random joints and velocities."""
    q = pin.integrate(model, pin.neutral(model), 0.4 * rng.standard_normal(model.nv))
    return np.concatenate([q, rng.standard_normal(model.nv)])


# -- (a) derivatives against central differences ----------------------------------------------------------
CASES = [("fixed", ["stance_foot"]), ("floating", ["stance_foot"]), ("floating", ["stance_foot", "swing_foot"])]


@pytest.mark.parametrize("integrator", ["semi_implicit", "euler"])
@pytest.mark.parametrize("which,frames", CASES)
@pytest.mark.parametrize("anchored", [True, False])
def test_planar_contact_dynamics_jacobians_match_fd(fixed, floating, which, frames, anchored, contact_path,
                                                    integrator):
    model = fixed if which == "fixed" else floating
    rng = np.random.default_rng(3)
    state = MultibodyState(model)
    for _ in range(3):
        x = random_walker_state(rng) if which == "fixed" else floating_state(model, rng)
        anchors = [rng.normal(size=2) for _ in frames] if anchored else None
        B = reference.B_INPUT if which == "fixed" else np.eye(model.nv)[:, 6:]  # the free-flyer is unactuated
        dyn = ContactDynamics(model, frames, anchors=anchors, dt=0.003, contact_type=PLANAR_XZ,
                              actuation=reference.B_INPUT if which == "fixed" else None, baumgarte_omega=OMEGA,
                              integrator=integrator)
        # independent planar contacts (all of these) keep both rows at every configuration: the compiled node's case
        assert not dyn._rows.adaptive and (dyn._node is not None) == (contact_path == "compiled")
        u = rng.normal(scale=5.0, size=dyn.nu)
        f_x, f_u = dyn.jacobians(x, u)
        assert rel_err(f_x, manifold_jacobian(lambda y: dyn.step(y, u), x, state)) < DERIVATIVE_TOL
        assert rel_err(f_u, euclidean_jacobian(lambda w: dyn.step(x, w), u, state)) < DERIVATIVE_TOL
        # the KKT holds, checked with Pinocchio's kinematics and inverse dynamics only (no gains or rows of the
        # model): each contact's world (x, z) acceleration follows the Baumgarte law at ω = OMEGA, and
        # M a + h = B u + Σ J_xzᵀ λ with λ the forces the model reports
        q, v = state.split(x)
        a, lam = dyn.acceleration(q, v, u)
        data = model.createData()
        pin.forwardKinematics(model, data, q, v, a)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        forces = dyn.contact_forces(x, u)
        assert forces.shape == (len(frames), 2)
        np.testing.assert_allclose(forces.ravel(), lam, rtol=0, atol=1e-9)
        generalized = B @ u
        for i, f in enumerate(frames):
            fid = model.getFrameId(f)
            acc = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL_WORLD_ALIGNED).linear[[0, 2]]
            vel = pin.getFrameVelocity(model, data, fid, pin.LOCAL_WORLD_ALIGNED).linear[[0, 2]]
            target = -2 * OMEGA * vel
            if anchored:
                target = target - OMEGA ** 2 * (data.oMf[fid].translation[[0, 2]] - anchors[i])
            np.testing.assert_allclose(acc, target, rtol=0, atol=1e-8 * max(1.0, np.abs(target).max()))
            J_xz = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[[0, 2]]
            generalized = generalized + J_xz.T @ forces[i]
        np.testing.assert_allclose(pin.rnea(model, data, q, v, a), generalized, rtol=0, atol=1e-8)


@pytest.mark.parametrize("which", ["fixed", "floating"])
@pytest.mark.parametrize("projection", ["keep", "energy"])
def test_planar_impact_jacobians_match_fd(fixed, floating, which, projection):
    model = fixed if which == "fixed" else floating
    rng = np.random.default_rng(5)
    state = MultibodyState(model)
    if which == "fixed":
        reset = ImpactReset(model, ["swing_foot"], walker.disturbance(), relabel=walker.relabelling(),
                            projection_frames=["stance_foot"], projection=projection, contact_type=PLANAR_XZ)
    else:
        dist = VelocityDisturbance(coordinates=[0, [6, 7]], kinds=["scale", "offset"], nominal=[0.9, 0.0])
        reset = ImpactReset(model, ["swing_foot", "stance_foot"], dist, projection_frames=["swing_foot"],
                            projection=projection, contact_type=PLANAR_XZ)
    for _ in range(3):
        x = random_walker_state(rng) if which == "fixed" else floating_state(model, rng)
        d = rng.uniform(-0.2, 0.2, size=reset.nd)
        P_x, P_d = reset.jacobians(x, d)
        assert rel_err(P_x, manifold_jacobian(lambda y: reset.apply(y, d), x, state)) < DERIVATIVE_TOL
        assert rel_err(P_d, euclidean_jacobian(lambda e: reset.apply(x, e), d, state)) < DERIVATIVE_TOL
        # the post-reset contacts are still, and "keep" keeps the disturbed coordinates of w
        x_plus = reset.apply(x, d)
        J = reset._project._rows.jacobian(x_plus[:model.nq])
        assert np.abs(J @ x_plus[model.nq:]).max() < 1e-10


def test_planar_contact_type_is_checked(fixed):
    with pytest.raises(ProblemDefinitionError, match="planar_xz"):
        ContactDynamics(fixed, ["stance_foot"], contact_type="planar")
    with pytest.raises(ProblemDefinitionError, match="planar_xz"):
        ImpactReset(fixed, ["swing_foot"], walker.disturbance(), contact_type="2d")


# -- (b) the rebuilt walker equals the hand-written one ---------------------------------------------------
@pytest.fixture(scope="module")
def paper_pair():
    return reference.make_walker_problem("paper"), walker.make_walker_problem("paper")


@pytest.fixture(scope="module")
def swing_pair():
    return reference.make_walker_problem("swing"), walker.make_walker_problem("swing")


def _assert_same_models(hand, legged, rng):
    assert np.array_equal(hand.x0, legged.x0)
    assert (hand.horizon, hand.nx, hand.nu) == (legged.horizon, legged.nx, legged.nu)
    assert hand.reset_steps == legged.reset_steps
    D_hand, D_legged = hand.disturbance_set, legged.disturbance_set
    assert np.array_equal(np.sort(D_hand.vertices, axis=0), np.sort(D_legged.vertices, axis=0))
    for mode_hand, mode_legged in zip(hand.modes, legged.modes):
        if mode_hand.anchor is None:
            assert mode_legged.anchors is None
        else:
            assert np.concatenate(mode_legged.anchors) == pytest.approx(mode_hand.anchor, abs=1e-15)
        for _ in range(5):
            x, u = random_walker_state(rng), rng.normal(scale=5.0, size=2)
            assert np.abs(mode_hand.step(x, u) - mode_legged.step(x, u)).max() < MATCH_TOL
            for A, B in zip(mode_hand.jacobians(x, u), mode_legged.jacobians(x, u)):
                assert np.abs(A - B).max() < MATCH_TOL
    r_hand, r_legged = hand.reset_node().reset, legged.reset_node().reset
    for d in D_hand.vertices:
        for _ in range(3):
            x = random_walker_state(rng)
            assert np.abs(r_hand.apply(x, d) - r_legged.apply(x, d)).max() < MATCH_TOL
            for A, B in zip(r_hand.jacobians(x, d), r_legged.jacobians(x, d)):
                assert np.abs(A - B).max() < MATCH_TOL
    # costs
    xs = np.array([random_walker_state(rng) for _ in range(4)])
    us = rng.normal(size=(4, 2))
    assert legged.nodes[0].cost.value(xs, us) == pytest.approx(hand.nodes[0].cost.value(xs, us), rel=1e-12)
    for A, B in zip(hand.nodes[0].cost.derivatives(xs, us), legged.nodes[0].cost.derivatives(xs, us)):
        assert np.abs(np.asarray(A) - np.asarray(B)).max() < MATCH_TOL
    for x in xs:
        assert legged.terminal_cost.value(x) == pytest.approx(hand.terminal_cost.value(x), rel=1e-12)
        for A, B in zip(hand.terminal_cost.derivatives(x), legged.terminal_cost.derivatives(x)):
            assert np.abs(A - B).max() < MATCH_TOL


def test_rebuilt_paper_walker_matches_the_hand_written_one(paper_pair):
    hand, legged = paper_pair
    assert not hand.constraints and not legged.constraints
    _assert_same_models(hand, legged, np.random.default_rng(11))
    assert np.allclose(STATE_RELABEL @ STATE_RELABEL, np.eye(8))


def test_rebuilt_swing_walker_matches_the_hand_written_one(swing_pair):
    hand, legged = swing_pair
    _assert_same_models(hand, legged, np.random.default_rng(12))
    (c_hand,), (c_legged,) = hand.constraints, legged.constraints
    assert c_hand.step == c_legged.step == walker.SWING_RESET_STEP
    rng = np.random.default_rng(13)
    for _ in range(5):
        x = random_walker_state(rng)
        assert np.abs(c_hand.constraint.value(x) - c_legged.constraint.value(x)).max() < MATCH_TOL
        assert np.abs(c_hand.constraint.jacobian(x) - c_legged.constraint.jacobian(x)).max() < MATCH_TOL


def test_nominal_rebuild_has_the_nominal_disturbance_set():
    assert walker.make_walker_problem("paper", robust=False).disturbance_set.is_nominal
    with pytest.raises(ValueError, match="scenario"):
        walker.make_walker_problem("sideways")


# -- (c) HS-DDP and RH-DDP give the same numbers -----------------------------------------------------------
def _solve_and_grid(problem):
    nominal = problem.nominal()
    opts = SolverOptions(max_iter=200, robust_model="lse")  # the demo's: the paper's RH-DDP
    hs = solve(nominal, options=opts)
    rh = solve(problem, warm_start=hs.us, options=opts)
    ds = problem.disturbance_set.grid(21)
    return hs, rh, evaluate(problem, hs.policy, ds).costs, evaluate(problem, rh.policy, ds).costs


@pytest.mark.slow
def test_rebuilt_paper_walker_gives_the_same_hs_and_rh_ddp_results(paper_pair):
    """Slow (marked slow, run in CI): both walkers (hand-written and rebuilt) are solved with both methods and
    evaluated on the grid, to 1e-6 agreement."""
    hand, legged = paper_pair
    hs_h, rh_h, grid_hs_h, grid_rh_h = _solve_and_grid(hand)
    hs_l, rh_l, grid_hs_l, grid_rh_l = _solve_and_grid(legged)
    assert grid_hs_l.max() == pytest.approx(grid_hs_h.max(), rel=1e-6)
    assert grid_rh_l.max() == pytest.approx(grid_rh_h.max(), rel=1e-6)
    assert np.allclose(grid_hs_l, grid_hs_h, rtol=1e-6, atol=0) and np.allclose(grid_rh_l, grid_rh_h, rtol=1e-6, atol=0)
    assert rh_l.worst_cost == pytest.approx(rh_h.worst_cost, rel=1e-6)
    assert np.allclose(rh_l.us, rh_h.us, rtol=1e-6, atol=1e-9)
    # the published numbers (README / demo): worst case over the 21 x 21 grid
    assert round(float(grid_hs_l.max()), 3) == 28.122 and round(float(grid_rh_l.max()), 3) == 28.085
