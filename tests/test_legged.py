"""rh_ddp.legged on Solo12 (example-robot-data): manifold state, analytic Jacobians against central finite
differences taken ON THE MANIFOLD (perturb with integrate(x, h e_j), compare outputs with difference), the rigid
impact's physics, the costs' derivatives, the builder's errors, and the landing scenario."""

from __future__ import annotations

import os

import numpy as np
import pinocchio as pin
import pytest

from rh_ddp.numdiff import tangent_central_difference
from rh_ddp.errors import DisturbanceSetError, ModelLoadError, ProblemDefinitionError, ShapeError
from rh_ddp.legged import (LWA, ContactDynamics, ContactHeightConstraint, DisturbanceFunction,
                           FrameTranslationTerm, ImpactReset, ManifoldRunningCost, ManifoldTerminalCost,
                           MultibodyState, Relabelling, VelocityDisturbance, frame_positions, legged_problem,
                           load_robot, static_torques)

FEET = ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]
H = 1e-6
TOL = 1e-5


@pytest.fixture(scope="module")
def solo():
    return load_robot("solo12")


@pytest.fixture(scope="module")
def state(solo):
    return MultibodyState(solo.model)


@pytest.fixture(scope="module")
def point(solo):
    """A generic state: tilted, twisted base (the quaternion far from identity), random joints and velocities."""
    rng = np.random.default_rng(1)
    q = pin.integrate(solo.model, solo.reference("standing"), 0.3 * rng.standard_normal(solo.model.nv))
    v = rng.standard_normal(solo.model.nv)
    return np.concatenate([q, v]), rng.standard_normal(12)


def manifold_jacobian(fun, x, state: MultibodyState):
    """∂(fun(x ⊕ δ) ⊖ fun(x))/∂δ by central differences on the manifold."""
    return tangent_central_difference(fun, x, state, state, H)


def euclidean_jacobian(fun, z, state: MultibodyState):
    """∂(fun(z + δ) ⊖ fun(z))/∂δ for a Euclidean argument z (controls, disturbances)."""
    return tangent_central_difference(fun, z, state, None, H)


def rel_err(A, B):
    return np.abs(A - B).max() / max(1.0, np.abs(B).max())


# -- state space -------------------------------------------------------------------------------------------
def test_state_dimensions_and_roundtrip(state, point):
    x, _ = point
    assert (state.nx, state.ndx) == (37, 36)
    rng = np.random.default_rng(2)
    dx = 0.5 * rng.standard_normal(36)  # a rotation of less than π, so difference recovers it
    y = state.integrate(x, dx)
    assert abs(np.linalg.norm(y[3:7]) - 1.0) < 1e-12  # the quaternion stays unit
    np.testing.assert_allclose(state.difference(x, y), dx, atol=1e-10)
    assert np.allclose(state.difference(state.zero(), state.zero()), 0.0)


def test_state_broadcasts_over_leading_dimensions(state, point):
    x, _ = point
    rng = np.random.default_rng(3)
    dX = 0.1 * rng.standard_normal((2, 3, 36))
    Y = state.integrate(x, dX)
    assert Y.shape == (2, 3, 37)
    np.testing.assert_allclose(Y[1, 2], state.integrate(x, dX[1, 2]))
    D = state.difference(x, Y)
    assert D.shape == (2, 3, 36)
    np.testing.assert_allclose(D, dX, atol=1e-10)


def test_state_jacobians_match_manifold_differences(state, point):
    x, _ = point
    rng = np.random.default_rng(4)
    dx = 0.2 * rng.standard_normal(36)
    x1 = state.integrate(x, rng.standard_normal(36))
    J0, J1 = state.Jintegrate(x, dx)
    assert rel_err(J0, manifold_jacobian(lambda z: state.integrate(z, dx), x, state)) < TOL
    assert rel_err(J1, euclidean_jacobian(lambda z: state.integrate(x, z), dx, state)) < TOL
    D0, D1 = state.Jdifference(x, x1)
    # difference's output lives in R^ndx, so its Jacobians are plain central differences of it
    for J, fun, at in ((D0, lambda z: state.difference(z, x1), x), (D1, lambda z: state.difference(x, z), x1)):
        cols = [(fun(state.integrate(at, H * e)) - fun(state.integrate(at, -H * e))) / (2 * H) for e in np.eye(36)]
        assert rel_err(J, np.stack(cols, 1)) < TOL


def _vector_space_models():
    """Models whose joints are all vector spaces: the two-link walker (two sliders, two hinges, one of them
    unaligned) and a fixed-base arm of every such joint type."""
    from rh_ddp.robots import two_link_walker
    arm = pin.Model()
    parent = 0
    for i, joint in enumerate([pin.JointModelRZ(), pin.JointModelPX(), pin.JointModelRevoluteUnaligned(0.6, 0.0, 0.8),
                               pin.JointModelPrismaticUnaligned(0.0, 0.6, 0.8), pin.JointModelTranslation(),
                               pin.JointModelRY()]):
        parent = arm.addJoint(parent, joint, pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.3])), f"j{i}")
        arm.appendBodyToJoint(parent, pin.Inertia.Random(), pin.SE3.Identity())
    return {"walker": two_link_walker.robot().model, "arm": arm}


@pytest.mark.parametrize("which", ["walker", "arm"])
def test_a_vector_space_state_is_euclidean_with_pinocchios_numbers(which):
    """On vector-space joints the state's ⊕/⊖ (whole arrays, no loop) and its Jacobians are Pinocchio's."""
    model = _vector_space_models()[which]
    st = MultibodyState(model)
    assert st.euclidean and st.nx == st.ndx
    rng = np.random.default_rng(7)
    X0, X1 = rng.standard_normal((2, 5, st.nx))
    nq = model.nq
    ref_diff = np.stack([np.concatenate([pin.difference(model, a[:nq], b[:nq]), b[nq:] - a[nq:]])
                         for a, b in zip(X0, X1)])
    ref_int = np.stack([np.concatenate([pin.integrate(model, a[:nq], b[:nq]), a[nq:] + b[nq:]])
                        for a, b in zip(X0, X1)])
    np.testing.assert_array_equal(st.difference(X0, X1), ref_diff)
    np.testing.assert_array_equal(st.integrate(X0, X1), ref_int)
    D0, D1 = pin.dDifference(model, X0[0, :nq], X1[0, :nq])
    J0, J1 = st.Jdifference(X0[0], X1[0])
    np.testing.assert_array_equal(J0[:nq, :nq], D0)
    np.testing.assert_array_equal(J1[:nq, :nq], D1)
    I0, I1 = pin.dIntegrate(model, X0[0, :nq], X1[0, :nq])
    K0, K1 = st.Jintegrate(X0[0], X1[0])
    np.testing.assert_array_equal(K0[:nq, :nq], I0)
    np.testing.assert_array_equal(K1[:nq, :nq], I1)


def test_a_state_with_a_lie_group_joint_is_not_euclidean(state):
    """Solo12's free flyer, and one continuous (unbounded) joint, keep Pinocchio's ⊕/⊖ row by row."""
    assert not state.euclidean
    model = pin.Model()
    model.addJoint(0, pin.JointModelRUBZ(), pin.SE3.Identity(), "wheel")
    assert not MultibodyState(model).euclidean


# -- contact dynamics --------------------------------------------------------------------------------------
@pytest.mark.parametrize("integrator", ["semi_implicit", "euler"])
@pytest.mark.parametrize("contacts,anchored", [((), False), (FEET, True), (FEET[:2], False)])
def test_contact_dynamics_jacobians_match_manifold_fd(solo, state, point, contacts, anchored, contact_path,
                                                      integrator):
    x, u = point
    anchors = None
    if anchored:  # anchors a few mm off the feet, so the Baumgarte position term acts
        anchors = list(frame_positions(solo.model, x[:19], contacts) + 0.005 * np.arange(12).reshape(4, 3) / 12)
    dyn = ContactDynamics(solo.model, contacts, anchors=anchors, dt=0.01, integrator=integrator)
    assert dyn.integrator == integrator
    assert (dyn._node is not None) == (contact_path == "compiled")
    assert dyn.state.ndx == 36 and dyn.nu == 12
    f_x, f_u = dyn.jacobians(x, u)
    assert f_x.shape == (36, 36) and f_u.shape == (36, 12)
    assert rel_err(f_x, manifold_jacobian(lambda z: dyn.step(z, u), x, state)) < TOL
    assert rel_err(f_u, euclidean_jacobian(lambda w: dyn.step(x, w), u, state)) < TOL


def test_the_semi_implicit_step_moves_the_configuration_with_the_new_velocity(solo, point, contact_path):
    """q⁺ = q ⊕ Δt v⁺ (semi-implicit) against q⁺ = q ⊕ Δt v (explicit), both with v⁺ = v + Δt v̇: a torque moves
    the configuration in the same step only under the semi-implicit one, by Δt² v̇ to first order."""
    x, u = point
    q, v = x[:19], x[19:]
    semi = ContactDynamics(solo.model, (), dt=0.01)
    explicit = ContactDynamics(solo.model, (), dt=0.01, integrator="euler")
    assert semi.integrator == "semi_implicit"
    a, _ = semi.acceleration(q, v, u)
    v_next = v + 0.01 * a
    np.testing.assert_allclose(semi.step(x, u), np.concatenate([pin.integrate(solo.model, q, 0.01 * v_next), v_next]),
                               atol=1e-12)
    np.testing.assert_allclose(explicit.step(x, u), np.concatenate([pin.integrate(solo.model, q, 0.01 * v), v_next]),
                               atol=1e-12)
    # the explicit step's configuration ignores u; the semi-implicit one's does not
    u2 = u + 1.0
    assert np.array_equal(explicit.step(x, u2)[:19], explicit.step(x, u)[:19])
    assert np.abs(semi.step(x, u2)[:19] - semi.step(x, u)[:19]).max() > 1e-6
    with pytest.raises(ProblemDefinitionError, match="integrator"):
        ContactDynamics(solo.model, (), integrator="rk4")


def test_contact_dynamics_holds_contacts_with_baumgarte(solo, point):
    x, u = point
    q, v = x[:19], x[19:]
    anchors = frame_positions(solo.model, q, FEET) + 0.01
    dyn = ContactDynamics(solo.model, FEET, anchors=list(anchors), baumgarte_omega=20.0)
    a, _ = dyn.acceleration(q, v, u)
    data = solo.model.createData()
    pin.forwardKinematics(solo.model, data, q, v, a)
    pin.updateFramePlacements(solo.model, data)
    for f, anchor in zip(FEET, anchors):
        fid = solo.model.getFrameId(f)
        acc = pin.getFrameClassicalAcceleration(solo.model, data, fid, LWA).linear
        vel = pin.getFrameVelocity(solo.model, data, fid, LWA).linear
        np.testing.assert_allclose(acc, -400.0 * (data.oMf[fid].translation - anchor) - 40.0 * vel, atol=1e-8)


def test_free_flight_is_ballistic(solo):
    """No contacts, zero torque, joints at rest: the whole robot falls with g (the Euler step on the manifold: the
    configuration moves by Δt v⁺ under the semi-implicit default, by Δt v under the explicit step)."""
    x = np.concatenate([solo.reference("standing"), np.zeros(18)])
    x[19] = 0.3
    for integrator, dz in (("semi_implicit", -0.0981 * 0.01), ("euler", 0.0)):
        y = ContactDynamics(solo.model, (), dt=0.01, integrator=integrator).step(x, np.zeros(12))
        assert np.isclose(y[0], x[0] + 0.003) and np.isclose(y[2], x[2] + dz) and np.isclose(y[21], -0.0981)
        np.testing.assert_allclose(y[7:19], x[7:19])


def test_standing_torques_hold_the_posture(solo):
    q = solo.reference("standing")
    u = static_torques(solo.model, q, FEET)
    dyn = ContactDynamics.anchored_at(solo.model, FEET, np.concatenate([q, np.zeros(18)]))
    a, lam = dyn.acceleration(q, np.zeros(18), u)
    assert np.abs(a).max() < 1e-8
    assert np.all(lam.reshape(4, 3)[:, 2] > 0) and np.isclose(lam[2::3].sum(), 9.81 * pin.computeTotalMass(solo.model), rtol=1e-9)


# -- impact reset ------------------------------------------------------------------------------------------
def _impacts(model):
    user = DisturbanceFunction(
        fun=lambda x, d: x[19:] * (1.0 + d[0] * np.sin(x[7])),
        jacobians_fun=lambda x, d: (np.hstack([_dfun_dq(x, d), (1 + d[0] * np.sin(x[7])) * np.eye(18)]),
                                    (x[19:] * np.sin(x[7]))[:, None]),
        nd=1)
    return {
        "keep": ImpactReset(model, FEET, VelocityDisturbance([2, 0], "scale", [1.0, 0.9])),
        "energy": ImpactReset(model, FEET, VelocityDisturbance([[2], [0, 1]], ["scale", "offset"]), projection="energy"),
        "two-feet-keep": ImpactReset(model, FEET[:2], VelocityDisturbance([2, 5], ["offset", "scale"])),
        "user": ImpactReset(model, FEET, user),
    }


def _dfun_dq(x, d):
    """∂/∂δq of v (1 + d sin q_7): only the joint coordinate FL_HAA (q[7], tangent index 6) enters."""
    out = np.zeros((18, 18))
    out[:, 6] = x[19:] * d[0] * np.cos(x[7])
    return out


@pytest.mark.parametrize("name", ["keep", "energy", "two-feet-keep", "user"])
def test_impact_jacobians_match_manifold_fd(solo, state, point, name):
    x, _ = point
    reset = _impacts(solo.model)[name]
    d = np.array([0.12, -0.2])[:reset.nd]
    P_x, P_d = reset.jacobians(x, d)
    assert P_x.shape == (36, 36) and P_d.shape == (36, reset.nd)
    assert rel_err(P_x, manifold_jacobian(lambda z: reset.apply(z, d), x, state)) < TOL
    assert rel_err(P_d, euclidean_jacobian(lambda w: reset.apply(x, w), d, state)) < TOL


def test_relabelling_hook_chains_into_the_jacobians(solo, state, point):
    """A relabelling that mirrors the robot left/right (y → −y, roll and yaw flipped; left legs ↔ right legs with
    HAA sign flipped): the post-reset contacts are the mirrored feet."""
    model = solo.model
    nq, nv = 19, 18
    Rv = np.zeros((nv, nv))
    Rv[:6, :6] = np.diag([1, -1, 1, -1, 1, -1])
    legs = {0: 3, 3: 0, 6: 9, 9: 6}  # FL<->FR, HL<->HR (joint blocks of 3)
    for a, b in legs.items():
        Rv[6 + a:9 + a, 6 + b:9 + b] = np.diag([-1, 1, 1])

    def mirror(x):
        q, v = x[:nq], x[nq:]
        qm = np.empty(nq)
        qm[:3] = q[:3] * [1, -1, 1]
        qm[3:7] = q[3:7] * [-1, 1, -1, 1]  # quaternion (x, y, z, w) of the mirrored rotation
        qm[7:] = Rv[6:, 6:] @ q[7:]
        return np.concatenate([qm, Rv @ v])

    jac = np.block([[Rv, np.zeros((nv, nv))], [np.zeros((nv, nv)), Rv]])
    reset = ImpactReset(model, FEET[:3], VelocityDisturbance([2]), relabel=Relabelling(mirror, lambda x: jac),
                        projection_frames=["FR_FOOT", "FL_FOOT", "HR_FOOT"])
    x, _ = point
    d = np.array([0.1])
    x_plus = reset.apply(x, d)
    # the relabelling's Jacobian is right (checked on the manifold), so the chain is tested end to end
    assert rel_err(jac, manifold_jacobian(mirror, x, state)) < TOL
    P_x, P_d = reset.jacobians(x, d)
    assert rel_err(P_x, manifold_jacobian(lambda z: reset.apply(z, d), x, state)) < TOL
    assert rel_err(P_d, euclidean_jacobian(lambda w: reset.apply(x, w), d, state)) < TOL
    assert _contact_speed(model, x_plus, ["FR_FOOT", "FL_FOOT", "HR_FOOT"]) < 1e-8


def _contact_speed(model, x, frames):
    data = model.createData()
    pin.computeJointJacobians(model, data, x[:19])
    pin.updateFramePlacements(model, data)
    return max(np.abs(pin.getFrameJacobian(model, data, model.getFrameId(f), LWA)[:3] @ x[19:]).max()
               for f in frames)


def _kinetic_energy(model, x):
    return float(pin.computeKineticEnergy(model, model.createData(), x[:19], x[19:]))


def test_impact_stops_the_feet_at_every_vertex_and_loses_energy(solo, point):
    from rh_ddp.problem import DisturbanceSet

    x, _ = point
    model = solo.model
    for name, reset in _impacts(model).items():
        frames = reset.projection_frames
        D = DisturbanceSet.box([-0.3] * reset.nd, [0.3] * reset.nd)
        for d in D.vertices:
            assert _contact_speed(model, reset.apply(x, d), frames) < 1e-8, (name, d)
        # the rigid impact itself (eq. 35) never adds kinetic energy, and here removes some
        v_hat = reset.impact_velocity(x[:19], x[19:])
        x_hat = np.concatenate([x[:19], v_hat])
        assert _kinetic_energy(model, x_hat) < _kinetic_energy(model, x)
        assert _contact_speed(model, x_hat, reset.contact_frames) < 1e-8


def test_keep_projection_keeps_the_disturbed_coordinates(solo, point):
    """v⁺ keeps the disturbed coordinates at their disturbed values w (the energy projection does not), stops the
    feet, and is the M-closest such velocity to w: the KKT solution built here from Pinocchio's M and foot
    Jacobians and the selection rows K of the disturbed coordinates."""
    x, _ = point
    model = solo.model
    reset = _impacts(model)["keep"]
    d = np.array([0.2, -0.1])
    q = x[:19]
    v_hat = reset.impact_velocity(q, x[19:])
    w = v_hat.copy()
    w[2], w[0] = (1.0 + d[0]) * v_hat[2], (0.9 + d[1]) * v_hat[0]  # "scale" about the nominal [1.0, 0.9]
    x_plus = reset.apply(x, d)
    v_plus = x_plus[19:]
    np.testing.assert_allclose(x_plus[:19], x[:19])  # q unchanged
    np.testing.assert_allclose(v_plus[[2, 0]], w[[2, 0]], rtol=1e-12, atol=1e-12)  # kept: the disturbed values
    assert _contact_speed(model, x_plus, FEET) < 1e-8
    # the minimiser of ½(v − w)ᵀM(v − w) s.t. J v = 0, K v = K w, from its KKT system
    data = model.createData()
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    J = np.vstack([pin.getFrameJacobian(model, data, model.getFrameId(f), LWA)[:3] for f in FEET])
    K = np.eye(18)[[2, 0]]
    A = np.vstack([J, K])
    kkt = np.block([[M, A.T], [A, np.zeros((len(A), len(A)))]])
    rhs = np.concatenate([M @ w, np.zeros(len(J)), K @ w])
    np.testing.assert_allclose(v_plus, np.linalg.solve(kkt, rhs)[:18], rtol=0, atol=1e-9 * np.abs(w).max())
    # the projection moved the other coordinates (w itself does not stop the feet), and the energy projection,
    # a second rigid impact, would not have kept the disturbed ones
    assert _contact_speed(model, np.concatenate([q, w]), FEET) > 1e-3
    energy = ImpactReset(model, FEET, VelocityDisturbance([2, 0], "scale", [1.0, 0.9]), projection="energy")
    assert np.abs(energy.apply(x, d)[19:][[2, 0]] - w[[2, 0]]).max() > 1e-3


# -- costs -------------------------------------------------------------------------------------------------
def test_costs_derivatives_match_fd(solo, state, point):
    x, u = point
    rng = np.random.default_rng(5)
    A = rng.standard_normal((36, 36))
    Q = A @ A.T / 36
    x_ref = state.integrate(x, 0.4 * rng.standard_normal(36))
    terms = [FrameTranslationTerm(solo.model, "FL_FOOT", [0.2, 0.1, 0.0], 3.0)]
    run = ManifoldRunningCost(state, Q, 0.5 * np.eye(12), x_ref, np.ones(12), terms)
    term = ManifoldTerminalCost(state, Q, x_ref, terms)
    xs = np.stack([x, state.integrate(x, 0.1 * rng.standard_normal(36))])
    us = np.stack([u, -u])
    l_x, l_u, l_xx, l_uu, l_ux = run.derivatives(xs, us)
    for k in range(2):
        gx = np.array([(run.value(state.integrate(xs[k], H * e), us[k]) - run.value(state.integrate(xs[k], -H * e), us[k]))
                       / (2 * H) for e in np.eye(36)])
        gu = np.array([(run.value(xs[k], us[k] + H * e) - run.value(xs[k], us[k] - H * e)) / (2 * H) for e in np.eye(12)])
        assert rel_err(l_x[k], gx) < TOL and rel_err(l_u[k], gu) < TOL
    np.testing.assert_allclose(l_uu[0], np.eye(12))
    assert np.all(l_ux == 0.0)
    assert l_xx.shape == (2, 36, 36)
    # value broadcasting: (2, 3, nx) in, (2, 3) out, equal to the row-wise values
    X = state.integrate(x, 0.1 * rng.standard_normal((2, 3, 36)))
    U = rng.standard_normal((2, 3, 12))
    V = run.value(X, U)
    assert V.shape == (2, 3) and np.isclose(V[1, 2], run.value(X[1, 2], U[1, 2]))
    assert term.value(X).shape == (2, 3)
    fx, fxx = term.derivatives(x)
    g = np.array([(term.value(state.integrate(x, H * e)) - term.value(state.integrate(x, -H * e))) / (2 * H)
                  for e in np.eye(36)])
    assert rel_err(fx, g) < TOL and fxx.shape == (36, 36)


def test_gauss_newton_hessian_at_the_reference(state, point):
    """At x = x_ref, (x ⊖ x_ref) has Jacobian I and vanishes, so l_xx = 2 J_dᵀ Q J_d = 2Q is the exact Hessian."""
    x, _ = point
    rng = np.random.default_rng(6)
    Q = np.diag(rng.uniform(0.1, 2.0, 36))
    term = ManifoldTerminalCost(state, Q, x)
    _, Hxx = term.derivatives(x)
    np.testing.assert_allclose(Hxx, 2 * Q, atol=1e-10)
    fd = np.array([[(term.value(state.integrate(x, H * (ei + ej))) - term.value(state.integrate(x, H * (ei - ej)))
                     - term.value(state.integrate(x, H * (ej - ei))) + term.value(state.integrate(x, -H * (ei + ej))))
                    / (4 * H * H) for ej in np.eye(36)[:4]] for ei in np.eye(36)[:4]])
    np.testing.assert_allclose(Hxx[:4, :4], fd, rtol=1e-3, atol=1e-3)


def test_touchdown_constraint_jacobian(solo, state, point):
    x, _ = point
    g = ContactHeightConstraint(solo.model, FEET, ground_height=0.02)
    G = g.jacobian(x)
    assert G.shape == (4, 36)
    assert rel_err(G, np.stack([(g.value(state.integrate(x, H * e)) - g.value(state.integrate(x, -H * e))) / (2 * H)
                                for e in np.eye(36)], 1)) < TOL


def test_level_sole_rows_and_their_jacobian_on_the_manifold():
    """Flat soles (6-D contacts) touch down level: two more rows per sole, the x and y world components of its z
    axis; central differences on the manifold at random configurations off the reference (base tilted, legs bent)."""
    rm = load_robot("talos_legs")
    model = rm.model
    st = MultibodyState(model)
    soles = ["left_sole_link", "right_sole_link"]
    g = ContactHeightConstraint(model, soles, ground_height=0.01, level=soles)
    assert g.ng == 6
    rng = np.random.default_rng(12)
    q0 = model.referenceConfigurations["half_sitting"]
    for _ in range(3):
        q = pin.integrate(model, q0, 0.3 * rng.standard_normal(model.nv))
        x = np.concatenate([q, rng.standard_normal(model.nv)])
        value = g.value(x)
        data = model.createData()
        pin.framesForwardKinematics(model, data, q)
        for i, f in enumerate(soles):
            placement = data.oMf[model.getFrameId(f)]
            assert value[i] == pytest.approx(placement.translation[2] - 0.01, abs=1e-12)
            np.testing.assert_allclose(value[2 + 2 * i: 4 + 2 * i], placement.rotation[:2, 2], atol=1e-12)
        G = g.jacobian(x)
        fd = np.stack([(g.value(st.integrate(x, H * e)) - g.value(st.integrate(x, -H * e))) / (2 * H)
                       for e in np.eye(st.ndx)], 1)
        assert G.shape == (6, st.ndx) and rel_err(G, fd) < TOL
    level_only_one = ContactHeightConstraint(model, soles, level=soles[1:])
    assert level_only_one.ng == 4 and level_only_one.level == soles[1:]
    with pytest.raises(ProblemDefinitionError, match="not among the touchdown frames"):
        ContactHeightConstraint(model, soles[:1], level=soles[1:])


def test_a_flat_contacts_touchdown_condition_holds_the_soles_level_and_a_point_contacts_does_not():
    from rh_ddp.legged.builder import Impact, _schedule_constraints

    rm = load_robot("talos_legs")
    soles = ("left_sole_link", "right_sole_link")
    impact = Impact(step=5, frames=soles, after=soles, disturbance=VelocityDisturbance([2]), d_lower=[-0.1],
                    d_upper=[0.1])
    flat = _schedule_constraints(rm.model, (), [impact], 0.0, level_soles=True)
    point = _schedule_constraints(rm.model, (), [impact], 0.0)
    assert [c.constraint.level for c in flat] == [list(soles)] and flat[0].constraint.ng == 6
    assert [c.constraint.level for c in point] == [[]] and point[0].constraint.ng == 2


# -- builder errors ----------------------------------------------------------------------------------------
def _build(**over):
    from rh_ddp.robots import solo12_landing as s

    kw = dict(robot="solo12", contacts_before=(), contacts_after=FEET, impact_frames=FEET,
              disturbance=VelocityDisturbance([2, 0]), d_lower=[-0.3, -0.3], d_upper=[0.3, 0.3],
              x0=s.landing_x0(), horizon=30, dt=0.01, reset_step=12)
    kw.update(over)
    return legged_problem(kw.pop("robot"), kw.pop("contacts_before"), kw.pop("contacts_after"),
                          kw.pop("impact_frames"), **kw)


def _one_sentence(exc):
    text = str(exc.value)
    assert "\n" not in text and text.endswith(".") and len(text) < 400, text


def test_bad_inputs_raise_clear_errors(tmp_path):
    with pytest.raises(ModelLoadError, match="does not exist") as e:
        _build(robot=str(tmp_path / "missing.urdf"))
    _one_sentence(e)
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot")
    with pytest.raises(ModelLoadError, match="could not be parsed") as e:
        _build(robot=str(bad))
    _one_sentence(e)
    with pytest.raises(ModelLoadError, match="unknown robot 'solo13'") as e:
        _build(robot="solo13")
    _one_sentence(e)
    with pytest.raises(ModelLoadError, match="no frame named 'FL_TOE'") as e:
        _build(impact_frames=["FL_TOE"])
    _one_sentence(e)
    with pytest.raises(DisturbanceSetError, match="does not contain 0") as e:
        _build(d_lower=[0.1, -0.3])
    _one_sentence(e)
    with pytest.raises(ShapeError, match="x0") as e:
        _build(x0=np.zeros(36))
    _one_sentence(e)
    with pytest.raises(ProblemDefinitionError) as e:
        _build(impact_frames=["FL_FOOT"], contacts_after=["FR_FOOT"])
    _one_sentence(e)


def test_packaged_walker_urdf_loads_as_fixed_base():
    import importlib.resources

    path = str(importlib.resources.files("rh_ddp.urdf") / "two_link_walker.urdf")
    assert os.path.isfile(path)
    rm = load_robot(path, floating_base=False)
    assert (rm.model.nq, rm.model.nv) == (4, 4)
    # a free-flyer root above its hip sliders translates the robot twice: M is singular, and loading says so
    with pytest.raises(ModelLoadError, match="singular joint-space mass matrix.*'hip_x', 'hip_z'") as e:
        load_robot(path)
    _one_sentence(e)


# -- the landing scenario ----------------------------------------------------------------------------------
def test_landing_scenario_shape_touchdown_and_warm_start():
    from rh_ddp.robots import solo12_landing as s

    assert np.isclose(s.ground_height(), s.GROUND_HEIGHT, atol=1e-9)
    p = s.make_problem()
    m = p.reset_steps[0]
    assert (p.nx, p.ndx, p.nu, p.horizon, m) == (37, 36, 12, s.HORIZON, s.RESET_STEP)
    assert p.disturbance_set.num_vertices == 4
    assert s.make_problem(robust=False).disturbance_set.is_nominal
    us = s.warm_start(p)
    x, xs = p.x0, [p.x0]
    for k in range(p.horizon):
        if k == m:
            # zero-torque flight: all four feet reach the ground exactly at the reset step
            assert np.abs(p.constraints[0].constraint.value(x)).max() < 1e-8
            x = p.reset_node().reset.apply(x, np.zeros(2))
        else:
            x = p.nodes[k].dynamics.step(x, us[k])
        xs.append(x)
    xs = np.array(xs)
    assert not s.falls(xs) and xs[:, 2].min() > 0.2 and abs(xs[-1, 2] - 0.235) < 0.01
    # m = 1 under the semi-implicit step: u_0 moves x_1, so the touchdown is a condition and the contacts after it
    # are velocity-level (explicit Euler: no condition, anchored at the touchdown points x0 fixes)
    p1 = s.make_problem(reset_step=1)
    assert len(p1.constraints) == 1 and p1.modes[1].anchors is None and p1.horizon == s.HORIZON - s.RESET_STEP + 1


def test_level_soles_from_the_config_reach_the_touchdown_condition_and_need_flat_contacts():
    from pathlib import Path

    from rh_ddp.config import parse_config
    from rh_ddp.config.values import ConfigError

    text = Path("examples/zoo/talos_legs_landing.toml").read_text()
    default = parse_config(text).problem
    level = parse_config(text.replace('type = "6d"', 'type = "6d"\nlevel_soles = true', 1)).problem
    (c_default,), (c_level,) = default.constraints, level.constraints
    assert c_default.constraint.ng == 2 and c_level.constraint.ng == 6 and c_level.step == c_default.step
    assert c_level.constraint.level == ["left_sole_link", "right_sole_link"]
    point = Path("examples/solo12_landing.toml").read_text().replace('type = "3d"', 'type = "3d"\nlevel_soles = true', 1)
    assert "level_soles = true" in point
    with pytest.raises(ConfigError, match=r"\[contacts\] level_soles holds flat soles level .* needs \[contacts\] type"):
        parse_config(point)
    with pytest.raises(ProblemDefinitionError, match="level_soles holds flat soles level"):
        _build(level_soles=True)
