"""A policy's feedback on its stance contacts' displacement and velocity, and the policy without it
(rh_ddp.legged.contact_feedback)."""

import numpy as np
import pinocchio as pin
import pytest

pytest.importorskip("mujoco")

from rh_ddp.adaptive_policy import ImpactAdaptivePolicy  # noqa: E402
from rh_ddp.config import load_config  # noqa: E402
from rh_ddp.rollout import Policy  # noqa: E402
from rh_ddp.legged.contact_feedback import (contact_jacobian, contact_point_rows, contact_position_maps,  # noqa: E402
                                            contact_velocity_gains, stance_nodes, without_contact_velocity_feedback)
from rh_ddp.sim.replay import SimulateError, check_inputs  # noqa: E402


@pytest.fixture(scope="module")
def landing():
    config = load_config("examples/solo12_landing.toml")
    problem = config.problem
    warm = Policy.open_loop(problem, config.warm_start(problem))
    rng = np.random.default_rng(0)
    return problem, Policy(warm.xs, warm.us, rng.standard_normal(warm.Ks.shape))


def _feedback(problem, policy, k, dv):
    nv = problem.state.nv
    return policy.Ks[k][:, nv:] @ dv


def test_the_contacts_velocity_is_not_fed_back_and_the_motion_they_allow_is(landing):
    problem, policy = landing
    model, nq, nv = problem.state.model, problem.state.nq, problem.state.nv
    blind = without_contact_velocity_feedback(problem, policy)
    nodes = list(stance_nodes(problem))
    assert nodes and nodes[0][0] == problem.reset_steps[0] + 1  # the stance after the landing
    rng = np.random.default_rng(1)
    for k, frames, kind in nodes[::7]:
        J = contact_jacobian(model, model.createData(), policy.xs[k][:nq], frames, kind)
        allowed = np.linalg.svd(J)[2][J.shape[0]:].T @ rng.standard_normal(nv - J.shape[0])  # J v = 0
        np.testing.assert_allclose(_feedback(problem, blind, k, allowed), _feedback(problem, policy, k, allowed),
                                   atol=1e-9 * np.abs(policy.Ks[k]).max() * np.abs(allowed).max())
        # the velocity of least kinetic energy that moves the feet (what a plastic impact removes) is not fed back
        Mq = pin.crba(model, model.createData(), policy.xs[k][:nq])
        Mq = np.triu(Mq) + np.triu(Mq, 1).T
        moving = np.linalg.solve(Mq, J.T @ rng.standard_normal(J.shape[0]))
        assert np.abs(_feedback(problem, blind, k, moving)).max() < 1e-9 * np.abs(_feedback(problem, policy, k,
                                                                                            moving)).max()
    # position gains, flight gains and the policy given are untouched
    nv_cols = slice(nv, None)
    np.testing.assert_array_equal(blind.Ks[..., :nv], policy.Ks[..., :nv])
    np.testing.assert_array_equal(blind.Ks[:nodes[0][0], :, nv_cols], policy.Ks[:nodes[0][0], :, nv_cols])
    gains, after = contact_velocity_gains(problem, policy), contact_velocity_gains(problem, blind)
    assert np.all(gains["on_contacts"] > 1.0) and np.all(after["on_contacts"] < 1e-9 * gains["on_contacts"])
    np.testing.assert_allclose(after["on_motion"], gains["on_motion"], rtol=1e-9)
    np.testing.assert_allclose(after["on_positions"], gains["on_positions"], rtol=1e-12)


def test_the_gain_on_the_contact_points_displacement_is_what_the_position_gains_answer_a_sunk_foot_with(landing):
    """‖K_q J_p⁺‖₂: the largest torque per m of a contact point's displacement along the least-energy configuration
    change that makes it (every foot sunk 1.5 cm is one such displacement); zero for gains that do not see it."""
    problem, policy = landing
    model, nq, nv = problem.state.model, problem.state.nq, problem.state.nv
    k, frames, kind = next(iter(stance_nodes(problem)))
    J_p_plus, P_p = contact_position_maps(model, policy.xs[k][:nq], frames, kind)
    np.testing.assert_allclose(P_p @ P_p, P_p, atol=1e-9)
    sunk = np.tile([0.0, 0.0, -0.015], len(frames))
    gains = contact_velocity_gains(problem, policy)
    torque = policy.Ks[k][:, :nv] @ (J_p_plus @ sunk)
    assert np.linalg.norm(torque) <= gains["on_positions"][0] * np.linalg.norm(sunk) * (1 + 1e-12)
    blind_q = Policy(policy.xs, policy.us, policy.Ks.copy())
    blind_q.Ks[k][:, :nv] = blind_q.Ks[k][:, :nv] @ (np.eye(nv) - P_p)
    assert contact_velocity_gains(problem, blind_q)["on_positions"][0] < 1e-9 * gains["on_positions"][0]


def test_the_contact_point_jacobian_is_the_feet_displacement_under_a_tangent_configuration_error(landing):
    """J_p δq against central finite differences of the contact frames' positions at q ⊕ (±h δq), at configurations
    off the plan's (the projection reads a measured configuration error δq = q̄ ⊖ q through it)."""
    problem, policy = landing
    model, nq, nv = problem.state.model, problem.state.nq, problem.state.nv
    data = model.createData()
    rng = np.random.default_rng(3)
    k, frames, kind = next(iter(stance_nodes(problem)))
    for _ in range(3):
        q = pin.integrate(model, policy.xs[k][:nq], 0.2 * rng.standard_normal(nv))
        J_p = contact_point_rows(contact_jacobian(model, data, q, frames, kind), kind)
        dq, h = rng.standard_normal(nv), 1e-6

        def feet(qq):
            pin.framesForwardKinematics(model, data, qq)
            return np.concatenate([data.oMf[model.getFrameId(f)].translation for f in frames])

        fd = (feet(pin.integrate(model, q, h * dq)) - feet(pin.integrate(model, q, -h * dq))) / (2 * h)
        np.testing.assert_allclose(J_p @ dq, fd, atol=1e-7 * max(1.0, np.abs(fd).max()))


def test_a_flat_contacts_points_are_its_linear_rows():
    """A sole's contact points move with the three linear rows of its six; its rotation rows are left out."""
    config = load_config("examples/zoo/talos_legs_landing.toml")
    problem = config.problem
    model, nq = problem.state.model, problem.state.nq
    k, frames, kind = next(iter(stance_nodes(problem)))
    assert kind == "6d"
    J = contact_jacobian(model, model.createData(), problem.x0[:nq], frames, kind)
    J_p = contact_point_rows(J, kind)
    np.testing.assert_array_equal(J_p, np.vstack([J[0:3], J[6:9]]))


def test_an_adaptive_policy_loses_it_on_every_leaf(landing):
    problem, policy = landing
    seg = next(s for s in problem.segments if not s.node.has_control)
    vertices = seg.node.disturbances.vertices
    L = len(vertices)
    Ks = np.stack([policy.Ks * (1 + i) for i in range(L)])
    adaptive = ImpactAdaptivePolicy(np.repeat(policy.xs[None], L, 0), np.repeat(policy.us[None], L, 0), Ks,
                                    [seg.lo], [vertices])
    blind = without_contact_velocity_feedback(problem, adaptive)
    single = without_contact_velocity_feedback(problem, policy)
    for i in range(L):
        np.testing.assert_allclose(blind.Ks[i], single.Ks * (1 + i), rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(adaptive.Ks, Ks)


def test_an_unknown_feedback_is_one_sentence(tmp_path):
    with pytest.raises(SimulateError, match="feedback 'soft'"):
        check_inputs("mujoco", None, None, None, False, tmp_path / "plan.npz", "soft")
