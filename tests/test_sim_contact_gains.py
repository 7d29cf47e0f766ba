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
                                            contact_velocity_gains, stance_nodes, without_contact_feedback)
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
    blind = without_contact_feedback(problem, policy)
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
    # flight gains and the policy given are untouched
    np.testing.assert_array_equal(blind.Ks[:nodes[0][0]], policy.Ks[:nodes[0][0]])
    gains, after = contact_velocity_gains(problem, policy), contact_velocity_gains(problem, blind)
    assert np.all(gains["on_contacts"] > 1.0) and np.all(after["on_contacts"] < 1e-9 * gains["on_contacts"])
    assert np.all(gains["on_positions"] > 1.0) and np.all(after["on_positions"] < 1e-9 * gains["on_positions"])
    np.testing.assert_allclose(after["on_motion"], gains["on_motion"], rtol=1e-9)


def _position_feedback(policy, k, dq):
    nv = dq.shape[0]
    return policy.Ks[k][:, :nv] @ dq


def test_the_contact_points_displacement_is_not_fed_back_and_the_configurations_they_allow_are(landing):
    """K_q (I − P_p): a configuration error that keeps the stance feet where the plan holds them (J_p δq = 0) is
    answered as the solver's gains answer it; the least-energy one that moves them (a sunk or slipped foot) is not."""
    problem, policy = landing
    model, nq, nv = problem.state.model, problem.state.nq, problem.state.nv
    blind = without_contact_feedback(problem, policy)
    rng = np.random.default_rng(2)
    for k, frames, kind in list(stance_nodes(problem))[::9]:
        q = policy.xs[k][:nq]
        J_p = contact_point_rows(contact_jacobian(model, model.createData(), q, frames, kind), kind)
        keeping = np.linalg.svd(J_p)[2][J_p.shape[0]:].T @ rng.standard_normal(nv - J_p.shape[0])
        scale = np.abs(policy.Ks[k]).max() * np.abs(keeping).max()
        np.testing.assert_allclose(_position_feedback(blind, k, keeping), _position_feedback(policy, k, keeping),
                                   atol=1e-9 * scale)
        J_p_plus, P_p = contact_position_maps(model, q, frames, kind)
        sunk = J_p_plus @ np.tile([0.0, 0.0, -0.015], len(frames))  # every foot 1.5 cm into the ground
        assert np.abs(_position_feedback(blind, k, sunk)).max() < 1e-9 * np.abs(_position_feedback(policy, k,
                                                                                                  sunk)).max()
        np.testing.assert_allclose(P_p @ P_p, P_p, atol=1e-9)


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


def test_a_flat_contact_keeps_the_feedback_on_its_orientation():
    """A sole's tilt (a rotation of the sole about its own origin, the feet's points left where they are) is still
    answered: only the contact points' linear rows are projected off the position gains."""
    config = load_config("examples/zoo/talos_legs_landing.toml")
    problem = config.problem
    model, nq, nv = problem.state.model, problem.state.nq, problem.state.nv
    warm = Policy.open_loop(problem, config.warm_start(problem))
    policy = Policy(warm.xs, warm.us, np.random.default_rng(4).standard_normal(warm.Ks.shape))
    blind = without_contact_feedback(problem, policy)
    k, frames, kind = next(iter(stance_nodes(problem)))
    assert kind == "6d"
    q = policy.xs[k][:nq]
    data = model.createData()
    J = contact_jacobian(model, data, q, frames, kind)  # six local rows per sole
    J_p = contact_point_rows(J, kind)
    assert J_p.shape[0] == 3 * len(frames)
    # a configuration error that tilts the first sole and moves no contact point
    tilt = np.linalg.lstsq(np.vstack([J_p, J[3:6]]), np.concatenate([np.zeros(J_p.shape[0]), [0.05, 0.0, 0.0]]),
                           rcond=None)[0]
    np.testing.assert_allclose(_position_feedback(blind, k, tilt), _position_feedback(policy, k, tilt),
                               atol=1e-9 * np.abs(_position_feedback(policy, k, tilt)).max())


def test_an_adaptive_policy_loses_it_on_every_leaf(landing):
    problem, policy = landing
    seg = next(s for s in problem.segments if not s.node.has_control)
    vertices = seg.node.disturbances.vertices
    L = len(vertices)
    Ks = np.stack([policy.Ks * (1 + i) for i in range(L)])
    adaptive = ImpactAdaptivePolicy(np.repeat(policy.xs[None], L, 0), np.repeat(policy.us[None], L, 0), Ks,
                                    [seg.lo], [vertices])
    blind = without_contact_feedback(problem, adaptive)
    single = without_contact_feedback(problem, policy)
    for i in range(L):
        np.testing.assert_allclose(blind.Ks[i], single.Ks * (1 + i), rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(adaptive.Ks, Ks)


def test_an_unknown_feedback_is_one_sentence(tmp_path):
    with pytest.raises(SimulateError, match="feedback 'soft'"):
        check_inputs("mujoco", None, None, None, False, tmp_path / "plan.npz", "soft")
