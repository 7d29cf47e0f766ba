"""Physics and derivative tests of the two-link walker's models: the product's (rh_ddp.robots.two_link_walker, on
rh_ddp.legged's planar contacts) and the hand-written reference (tests/reference_walker.py), each checked on its
own; tests/test_legged_planar.py checks that the two agree.

Derivatives are compared with central differences (rh_ddp.numdiff, h = 1e-6) by the norm-wise relative error
‖A − A_fd‖ / max(‖A_fd‖, 1). The stance dynamics are compared with an independent Pinocchio computation
(``pin.constraintDynamics`` and ``pin.computeConstraintDynamicsDerivatives`` on a 3-D anchor constraint with the
same Baumgarte gains, solved by Pinocchio's proximal algorithm), and the impact with ``pin.impulseDynamics`` and
``pin.computeImpulseDynamicsDerivatives`` on a 3-D point contact. The contact force and impulse derivatives, which
only the hand-written KKT solution exposes, are the reference's.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from rh_ddp.errors import ModelLoadError
from rh_ddp.numdiff import NumDiffDynamics, NumDiffReset
from rh_ddp.robots import two_link_walker as walker

import reference_walker as reference

FD_STEP = 1e-6
DERIVATIVE_TOL = 1e-5
BOX_VERTICES = np.array([[-0.2, -0.2], [-0.2, 0.2], [0.2, -0.2], [0.2, 0.2]])


def relative_error(A, A_fd) -> float:
    return float(np.linalg.norm(A - A_fd) / max(np.linalg.norm(A_fd), 1.0))


def random_state(rng) -> np.ndarray:
    """A generic state: hip around standing height, legs anywhere reasonable, velocities O(1)."""
    q = np.array([rng.uniform(-1.0, 1.0), rng.uniform(0.7, 1.1), rng.uniform(-0.6, 0.6), rng.uniform(-1.2, 1.2)])
    v = rng.normal(scale=1.0, size=4)
    return np.concatenate([q, v])


def heel_strike_state(rng) -> np.ndarray:
    """Just before touchdown of a forward step: stance foot planted at the origin, swing foot on the ground
    ahead (θ2 = 2θ1), hip moving forwards over the stance foot, swing leg at some rate."""
    theta1 = rng.uniform(0.1, 0.4)
    theta1_dot = rng.uniform(0.3, 2.0)
    theta2_dot = rng.uniform(-2.0, 2.0)
    q = np.array([np.sin(theta1), np.cos(theta1), theta1, 2.0 * theta1])
    # stance foot still: v_x = l cos θ1 θ̇1, v_z = −l sin θ1 θ̇1
    v = np.array([np.cos(theta1) * theta1_dot, -np.sin(theta1) * theta1_dot, theta1_dot, theta2_dot])
    return np.concatenate([q, v])


IMPLEMENTATIONS = ["product", "reference"]


@pytest.fixture(scope="module", params=IMPLEMENTATIONS)
def stance(request):
    if request.param == "product":
        return walker.stance_mode(anchor=(0.03, -0.01))
    return reference.WalkerStanceDynamics(anchor=(0.03, -0.01))


@pytest.fixture(scope="module", params=IMPLEMENTATIONS)
def impact(request):
    return walker.impact_reset() if request.param == "product" else reference.WalkerImpactReset()


def anchor_of(mode):
    """The (x, z) anchor of a stance mode of either implementation (None: velocity-level)."""
    if hasattr(mode, "anchors"):
        return None if mode.anchors is None else mode.anchors[0]
    return mode.anchor


def model_of(model_holder):
    """The Pinocchio model of a mode or reset of either implementation."""
    return model_holder.model if hasattr(model_holder, "model") else model_holder.kin.model


def impact_velocity(impact, q, v_minus):
    """v̂⁺, the rigid impact's velocity before the relabelling."""
    out = impact.impact_velocity(q, v_minus)
    return out[0] if isinstance(out, tuple) else out


def impact_derivatives(impact, q, v_minus):
    """(v̂⁺, ∂v̂⁺/∂q, ∂v̂⁺/∂v⁻) of the rigid impact alone."""
    if isinstance(impact, reference.WalkerImpactReset):
        return impact.impact_derivatives(q, v_minus)
    return impact._impact.impulse(q, v_minus)  # rh_ddp.legged's impulse projector: (Π v, ∂(Π v)/∂q, Π)


# -- model and conventions ---------------------------------------------------------------------------------

def test_urdf_has_the_documented_parameters():
    model = walker.robot().model
    assert (model.nq, model.nv) == (4, 4)
    masses = {model.names[j]: model.inertias[j].mass for j in range(1, model.njoints)}
    assert masses == pytest.approx({"hip_x": 0.0, "hip_z": walker.HIP_MASS,
                                    "stance_hip": walker.LEG_MASS, "swing_hip": walker.LEG_MASS})
    for joint in ("stance_hip", "swing_hip"):
        inertia = model.inertias[model.getJointId(joint)]
        assert inertia.lever == pytest.approx([0.0, 0.0, -walker.LEG_LENGTH / 2])
        rod = walker.LEG_MASS * walker.LEG_LENGTH ** 2 / 12.0
        assert inertia.inertia[0, 0] == pytest.approx(rod) and inertia.inertia[1, 1] == pytest.approx(rod)
    assert model.gravity.linear == pytest.approx([0.0, 0.0, -walker.GRAVITY])


def test_angle_conventions_and_double_support_combination():
    theta1 = 0.3
    x = np.array([0.0, 1.0, theta1, 2.0 * theta1, 0, 0, 0, 0])  # 2θ1 − θ2 = 0
    stance_foot, swing_foot = walker.foot_positions(x)
    assert stance_foot == pytest.approx([-np.sin(theta1), 1.0 - np.cos(theta1)])  # θ1 > 0: foot behind the hip
    assert swing_foot == pytest.approx([np.sin(theta1), 1.0 - np.cos(theta1)])  # the same height, ahead
    x_hanging = np.array([0.2, 1.0, 0.0, 0.0, 0, 0, 0, 0])
    assert walker.foot_positions(x_hanging)[0] == pytest.approx([0.2, 0.0])
    assert walker.swing_foot_height(x_hanging) == pytest.approx(0.0)
    x_open = np.array([0.0, 1.0, theta1, 2.0 * theta1 + 0.1, 0, 0, 0, 0])  # 2θ1 − θ2 < 0: swing foot raised
    assert walker.swing_foot_height(x_open) > walker.foot_positions(x_open)[0][1]


def test_reference_loader_reports_missing_unparsable_and_incomplete_urdf(tmp_path):
    with pytest.raises(ModelLoadError, match="does not exist"):
        reference.load_walker_model(tmp_path / "nope.urdf")
    garbage = tmp_path / "garbage.urdf"
    garbage.write_text("<robot name='x'><link name='a'></robot")
    with pytest.raises(ModelLoadError, match="could not be parsed"):
        reference.load_walker_model(garbage)
    text = open(walker.default_urdf_path()).read()
    no_swing_foot = text.replace('name="swing_foot"', 'name="toe"')
    path = tmp_path / "no_swing_foot.urdf"
    path.write_text(no_swing_foot)
    with pytest.raises(ModelLoadError, match="swing_foot"):
        reference.load_walker_model(path)
    with pytest.raises(ModelLoadError):
        reference.WalkerStanceDynamics(urdf_path=tmp_path / "nope.urdf")


# -- derivatives against finite differences -----------------------------------------------------------------

def _assert_jacobians_match_central_differences(stance, seed: int, points: int):
    rng = np.random.default_rng(seed)
    numdiff = NumDiffDynamics(stance, h=FD_STEP)
    for _ in range(points):
        x = random_state(rng)
        u = rng.normal(scale=5.0, size=2)
        f_x, f_u = stance.jacobians(x, u)
        f_x_fd, f_u_fd = numdiff.jacobians(x, u)
        assert f_x.shape == (8, 8) and f_u.shape == (8, 2)
        assert relative_error(f_x, f_x_fd) <= DERIVATIVE_TOL
        assert relative_error(f_u, f_u_fd) <= DERIVATIVE_TOL


def test_stance_jacobians_match_central_differences(stance):
    _assert_jacobians_match_central_differences(stance, 11, 6)


@pytest.mark.parametrize("anchor", [(0.03, -0.01), None])
def test_stance_mode_jacobians_match_central_differences_on_both_paths(anchor, contact_path):
    """The product's stance mode, anchored away from the foot and at velocity level, on the compiled node and on
    the Python path (the ``stance`` fixture above is built once, on whichever path is in use)."""
    stance = walker.stance_mode(anchor=anchor)
    assert (stance._node is not None) == (contact_path == "compiled")
    _assert_jacobians_match_central_differences(stance, 13, 4)


def test_reset_jacobians_match_central_differences(impact):
    rng = np.random.default_rng(12)
    numdiff = NumDiffReset(impact, h=FD_STEP)
    states = [random_state(rng) for _ in range(4)] + [heel_strike_state(rng) for _ in range(2)]
    for x in states:
        d = rng.uniform(-0.2, 0.2, size=2)
        P_x, P_d = impact.jacobians(x, d)
        P_x_fd, P_d_fd = numdiff.jacobians(x, d)
        assert P_x.shape == (8, 8) and P_d.shape == (8, 2)
        assert relative_error(P_x, P_x_fd) <= DERIVATIVE_TOL
        assert relative_error(P_d, P_d_fd) <= DERIVATIVE_TOL


def test_contact_force_and_impulse_derivatives_match_central_differences():
    """∂λ and ∂Λ (the reference's KKT solutions): the only outputs that see the term keeping the force fixed in
    world axes."""
    from rh_ddp.numdiff import central_difference

    stance, impact = reference.WalkerStanceDynamics(anchor=(0.03, -0.01)), reference.WalkerImpactReset()
    rng = np.random.default_rng(19)
    for _ in range(3):
        x = random_state(rng)
        q, v = x[:4], x[4:]
        u = rng.normal(scale=5.0, size=2)
        _, _, stance_sol = stance.kkt_derivatives(q, v, u)
        z = np.concatenate([q, v, u])
        force_fd = central_difference(lambda z: stance.acceleration(z[:4], z[4:8], z[8:])[1], z, FD_STEP)
        assert relative_error(stance_sol[4:], force_fd) <= DERIVATIVE_TOL
        _, impulse, impact_sol = impact.impact_kkt_derivatives(q, v)
        impulse_fd = central_difference(lambda z: impact.impact_velocity(z[:4], z[4:])[1], x, FD_STEP)
        assert relative_error(impact_sol[4:], impulse_fd) <= DERIVATIVE_TOL
        # the impulse is what changes the momentum: M (v̂⁺ − v⁻) = J_swᵀ Λ
        v_hat = impact.impact_velocity(q, v)[0]
        M = pin.crba(impact.kin.model, impact.kin.model.createData(), q)
        J_sw = impact.kin.point_jacobian(q, impact.kin.walker.swing_foot_id)
        assert M @ (v_hat - v) == pytest.approx(J_sw.T @ impulse, abs=1e-10 * max(1.0, np.abs(impulse).max()))


# -- stance dynamics: independent computation and drift ------------------------------------------------------

def _pinocchio_anchor_constraint(dynamics):
    """Pinocchio's own constraint dynamics for the same stance contact: a 3-D anchor constraint between the
    stance foot and its ground point, LOCAL_WORLD_ALIGNED, with the same Baumgarte gains."""
    model = model_of(dynamics)
    foot = model.frames[model.getFrameId(walker.STANCE_FOOT)]
    anchor = pin.SE3(np.eye(3), np.array([anchor_of(dynamics)[0], 0.0, anchor_of(dynamics)[1]]))
    constraint = pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, model, foot.parentJoint, foot.placement,
                                          0, anchor, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    constraint.setBaumgarteCorrectorParameters(pin.BaumgarteCorrectorParameters(dynamics.Kp, dynamics.Kd))
    models = pin.StdVec_RigidConstraintModel()
    models.append(constraint)
    datas = pin.StdVec_RigidConstraintData()
    datas.append(constraint.createData())
    data = model.createData()
    pin.initConstraintDynamics(model, data, models, datas)
    # The planar model cannot move along y, so that constraint row is empty; the proximal damping mu handles it.
    return model, data, models, datas, pin.ProximalSettings(1e-14, 1e-8, 200)


def test_stance_dynamics_agree_with_pinocchio_constraint_dynamics(stance):
    model, data, models, datas, prox = _pinocchio_anchor_constraint(stance)
    rng = np.random.default_rng(13)
    for _ in range(5):
        x = random_state(rng)
        q, v = x[:4], x[4:]
        u = rng.normal(scale=5.0, size=2)
        qdd, lam = stance.acceleration(q, v, u)
        qdd_ref = pin.constraintDynamics(model, data, q, v, reference.B_INPUT @ u, models, datas, prox)
        assert np.allclose(qdd, qdd_ref, atol=1e-9 * max(1.0, np.abs(qdd_ref).max()))
        assert np.allclose(lam, data.lambda_c[[0, 2]], atol=1e-8 * max(1.0, np.abs(lam).max()))
        assert abs(data.lambda_c[1]) < 1e-9
        _, qdd_q, qdd_v, qdd_u = stance.acceleration_derivatives(q, v, u)
        ddq_dq, ddq_dv, ddq_dtau, dlam_dq, dlam_dv, dlam_dtau = (
            a.copy() for a in pin.computeConstraintDynamicsDerivatives(model, data, models, datas, prox))
        assert relative_error(qdd_q, ddq_dq) < 1e-9
        assert relative_error(qdd_v, ddq_dv) < 1e-9
        assert relative_error(qdd_u, ddq_dtau @ reference.B_INPUT) < 1e-9
        if isinstance(stance, reference.WalkerStanceDynamics):  # the force's derivatives: the reference's KKT
            _, _, kkt_sol = stance.kkt_derivatives(q, v, u)
            assert relative_error(kkt_sol[4:, :4], dlam_dq[[0, 2]]) < 1e-9
            assert relative_error(kkt_sol[4:, 4:8], dlam_dv[[0, 2]]) < 1e-9


def test_stance_kkt_by_hand_from_mass_matrix_and_jacobian(stance):
    """The paper's KKT solved by numpy from crba, nonLinearEffects, the frame Jacobian and J̇ v."""
    model = model_of(stance)
    data = model.createData()
    fid = model.getFrameId(walker.STANCE_FOOT)
    x = np.array([0.1, 0.93, 0.2, 0.5, 0.7, -0.1, 0.8, -1.1])
    q, v, u = x[:4], x[4:], np.array([2.0, -1.5])
    M = pin.crba(model, data, q)
    h = pin.nonLinearEffects(model, data, q, v)
    pin.forwardKinematics(model, data, q, v, np.zeros(4))
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    J = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[[0, 2]]
    Jdot_v = pin.getFrameClassicalAcceleration(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).linear[[0, 2]]
    error = data.oMf[fid].translation[[0, 2]] - anchor_of(stance)
    kkt = np.block([[M, -J.T], [J, np.zeros((2, 2))]])
    rhs = np.concatenate([reference.B_INPUT @ u - h, -Jdot_v - stance.Kd * J @ v - stance.Kp * error])
    solution = np.linalg.solve(kkt, rhs)
    x_next = stance.step(x, u)
    assert x_next[:4] == pytest.approx(q + walker.DT * v, abs=1e-14)
    assert x_next[4:] == pytest.approx(v + walker.DT * solution[:4], abs=1e-12)
    assert stance.acceleration(q, v, u)[1] == pytest.approx(solution[4:], rel=1e-10)


def _stance_rollout(dynamics, x, steps, rng):
    """A 1.5 s stance under a PD posture controller plus random torques (std 5 N m); returns the largest
    distance of the stance foot from its anchor and the trajectory."""
    noise = rng.normal(scale=5.0, size=(steps, 2))
    xs, worst = [x], 0.0
    for k in range(steps):
        u = np.array([-300.0 * (x[2] - 0.1) - 60.0 * x[6], -100.0 * (x[3] + 0.3) - 20.0 * x[7]]) + noise[k]
        x = dynamics.step(x, u)
        xs.append(x)
        worst = max(worst, float(np.linalg.norm(walker.foot_positions(x)[0] - anchor_of(dynamics))))
    return worst, np.array(xs)


def test_stance_foot_drift_below_one_millimetre_over_1_5_s(impact):
    x_minus = np.array([np.sin(0.25), np.cos(0.25), 0.25, 0.5, 1.2 * np.cos(0.25), -1.2 * np.sin(0.25), 1.2, 0.3])
    x_plus = impact.apply(x_minus, np.zeros(2))
    steps = int(round(1.5 / walker.DT))
    module = reference if isinstance(impact, reference.WalkerImpactReset) else walker
    drift, xs = _stance_rollout(module.stance_mode_for(x_plus), x_plus, steps, np.random.default_rng(14))
    assert drift <= 1e-3
    assert np.abs(xs[:, 6]).max() > 0.5  # the motion is not trivial: the stance leg swings at > 0.5 rad/s
    assert walker.hip_height(xs).min() > 0.9
    drift_unstabilised, _ = _stance_rollout(module.stance_mode_for(x_plus, baumgarte_omega=0.0), x_plus, steps,
                                            np.random.default_rng(14))
    assert drift < 0.5 * drift_unstabilised  # the Baumgarte position term is what keeps the foot put


# -- impact reset ------------------------------------------------------------------------------------------

def test_rigid_impact_loses_energy_stops_the_swing_foot_and_keeps_angular_momentum(impact):
    rng = np.random.default_rng(15)
    for _ in range(10):
        x = heel_strike_state(rng)
        q, v_minus = x[:4], x[4:]
        v_hat = impact_velocity(impact, q, v_minus)
        x_hat = np.concatenate([q, v_hat])
        assert walker.kinetic_energy(x_hat) <= walker.kinetic_energy(x) + 1e-12
        assert np.abs(walker.foot_velocities(x_hat)[1]).max() <= 1e-10
        impact_point = walker.foot_positions(x)[1]
        L_before = walker.angular_momentum_about(x, impact_point)
        L_after = walker.angular_momentum_about(x_hat, impact_point)
        assert L_after == pytest.approx(L_before, abs=1e-10 * max(1.0, abs(L_before)))
        # ... but not about the old stance foot, where no impulse acted: the test can tell the difference
        L_stance_before = walker.angular_momentum_about(x, walker.foot_positions(x)[0])
        L_stance_after = walker.angular_momentum_about(x_hat, walker.foot_positions(x)[0])
        assert abs(L_stance_after - L_stance_before) > 1e-3


def test_new_stance_foot_is_still_for_every_disturbance(impact):
    rng = np.random.default_rng(16)
    interior = rng.uniform(-0.2, 0.2, size=(6, 2))
    for _ in range(5):
        x = heel_strike_state(rng)
        for d in np.vstack([BOX_VERTICES, interior, np.zeros((1, 2))]):
            x_plus = impact.apply(x, d)
            assert np.abs(walker.foot_velocities(x_plus)[0]).max() <= 1e-8
            # the new stance foot is the old swing foot, where it touched down; q is only relabelled
            assert walker.foot_positions(x_plus)[0] == pytest.approx(walker.foot_positions(x)[1], abs=1e-12)
            assert walker.foot_positions(x_plus)[1] == pytest.approx(walker.foot_positions(x)[0], abs=1e-12)


def test_disturbance_scales_energy_and_the_named_velocities(impact):
    rng = np.random.default_rng(17)
    x = heel_strike_state(rng)
    q, v_minus = x[:4], x[4:]
    v_hat = impact_velocity(impact, q, v_minus)
    ke_impact = walker.kinetic_energy(np.concatenate([q, v_hat]))
    v_relabelled = walker.RELABEL @ v_hat
    for delta in (-0.2, 0.0, 0.13, 0.2):
        # equal factors scale the whole (constraint-consistent) velocity, so the energy by (0.8 + δ)²
        x_plus = impact.apply(x, np.array([delta, delta]))
        assert walker.kinetic_energy(x_plus) == pytest.approx((0.8 + delta) ** 2 * ke_impact, rel=1e-12)
    d = np.array([0.1, -0.15])
    x_plus = impact.apply(x, d)
    assert x_plus[4] == pytest.approx((0.8 + d[0]) * v_relabelled[0])
    assert x_plus[7] == pytest.approx((0.8 + d[1]) * v_relabelled[3])
    assert x_plus[:4] == pytest.approx(walker.RELABEL @ q)


def test_relabelling_twice_is_the_identity_and_keeps_the_physical_state():
    x = np.array([0.3, 0.95, 0.2, 0.45, 0.5, -0.1, 0.6, -0.9])
    assert walker.RELABEL @ walker.RELABEL == pytest.approx(np.eye(4))
    assert walker.relabel_state(walker.relabel_state(x)) == pytest.approx(x, abs=1e-15)
    swapped = walker.relabel_state(x)
    feet, feet_swapped = walker.foot_positions(x), walker.foot_positions(swapped)
    assert feet_swapped[0] == pytest.approx(feet[1]) and feet_swapped[1] == pytest.approx(feet[0])
    assert walker.kinetic_energy(swapped) == pytest.approx(walker.kinetic_energy(x), rel=1e-12)


def test_impact_agrees_with_pinocchio_impulse_dynamics(impact):
    model = model_of(impact)
    foot = model.frames[model.getFrameId(walker.SWING_FOOT)]
    contact = pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, model, foot.parentJoint, foot.placement,
                                       pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    models = pin.StdVec_RigidConstraintModel()
    models.append(contact)
    datas = pin.StdVec_RigidConstraintData()
    datas.append(contact.createData())
    data = model.createData()
    pin.initConstraintDynamics(model, data, models, datas)
    prox = pin.ProximalSettings(1e-15, 1e-12, 200)
    rng = np.random.default_rng(18)
    for _ in range(4):
        x = random_state(rng)
        q, v_minus = x[:4], x[4:]
        v_hat, vhat_q, vhat_v = impact_derivatives(impact, q, v_minus)
        v_ref = pin.impulseDynamics(model, data, q, v_minus, models, datas, 0.0, prox).copy()
        pin.computeImpulseDynamicsDerivatives(model, data, models, datas, 0.0, prox)
        assert v_hat == pytest.approx(v_ref, abs=1e-9)
        assert relative_error(vhat_q, data.ddq_dq) < 1e-8
        # Pinocchio differentiates the velocity jump v⁺ − v⁻
        assert relative_error(vhat_v, data.ddq_dv + np.eye(4)) < 1e-8
