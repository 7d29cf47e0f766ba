"""Contact forces held: their derivatives against central differences on the manifold (point, flat and planar
contacts, anchored off the feet and at velocity level), the friction pyramid's rows, the penalty cost's derivatives,
and a problem whose every stance node holds them."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from rh_ddp.errors import ShapeError
from rh_ddp.legged import (ContactDynamics, ContactForceBarrier, ContactForceLimits, ContactForcePenalty,
                           ManifoldRunningCost,
                           MultibodyState, contact_cone_rows, frame_id, load_robot, static_torques,
                           with_contact_force_limits)
from rh_ddp.numdiff import NumDiffRunningCost
from rh_ddp.robots import two_link_walker as walker

H = 1e-6
SOLO_FEET = ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]
SOLES = ["left_sole_link", "right_sole_link"]


def rel_err(A, A_fd) -> float:
    return float(np.linalg.norm(A - A_fd) / max(np.linalg.norm(A_fd), 1.0))


def _displaced(model, q, frames, offset, flat):
    """Anchors ``offset`` m (and, flat, ~offset rad) off where the frames are: the feet stand off their anchors."""
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    shift = pin.SE3(pin.exp3(np.array([2.0, -3.0, 1.0]) * offset), np.array([1.0, -1.0, 0.5]) * offset)
    placed = [data.oMf[frame_id(model, f)] * shift for f in frames]
    return placed if flat else [p.translation.copy() for p in placed]


def _solo(anchored: bool):
    rm = load_robot("solo12")
    model = rm.model
    rng = np.random.default_rng(3)
    q = pin.integrate(model, rm.reference("standing"), 0.05 * rng.standard_normal(model.nv))
    x = np.concatenate([q, 0.3 * rng.standard_normal(model.nv)])
    anchors = _displaced(model, q, SOLO_FEET, 0.01, flat=False) if anchored else None
    return ContactDynamics(model, SOLO_FEET, anchors=anchors), x, 0.5 * rng.standard_normal(12)


def _talos(anchored: bool):
    rm = load_robot("talos_legs")
    model = rm.model
    rng = np.random.default_rng(7)
    q = pin.integrate(model, rm.reference("half_sitting"), 0.05 * rng.standard_normal(model.nv))
    x = np.concatenate([q, 0.3 * rng.standard_normal(model.nv)])
    anchors = _displaced(model, q, SOLES, 0.01, flat=True) if anchored else None
    return ContactDynamics(model, SOLES, anchors=anchors, contact_type="6d"), x, rng.standard_normal(model.nv - 6)


def _walker(anchored: bool):
    model = load_robot(walker.default_urdf_path(), floating_base=False).model
    rng = np.random.default_rng(5)
    x = np.concatenate([[0.1, 0.95, 0.3, -0.6], rng.normal(size=4)])
    anchors = [np.array([0.12, -0.01])] if anchored else None
    mode = ContactDynamics(model, ["stance_foot"], anchors=anchors, contact_type="planar_xz")
    return mode, x, rng.normal(size=mode.nu)


MODES = {"solo12 point feet": _solo, "talos_legs flat soles": _talos, "walker planar foot": _walker}


@pytest.mark.parametrize("anchored", [True, False], ids=["anchored off the feet", "velocity level"])
@pytest.mark.parametrize("which", list(MODES))
def test_contact_force_derivatives_match_central_differences_on_the_manifold(which, anchored):
    mode, x, u = MODES[which](anchored)
    state = MultibodyState(mode.model)
    f, f_x, f_u = mode.contact_force_derivatives(x, u)
    forces = lambda z: mode.contact_force_derivatives(z, u)[0].ravel()  # noqa: E731
    fd_x = np.stack([(forces(state.integrate(x, H * e)) - forces(state.integrate(x, -H * e))) / (2 * H)
                     for e in np.eye(state.ndx)], axis=1)
    fd_u = np.stack([(mode.contact_force_derivatives(x, u + H * e)[0].ravel()
                      - mode.contact_force_derivatives(x, u - H * e)[0].ravel()) / (2 * H) for e in np.eye(mode.nu)],
                    axis=1)
    assert rel_err(f_x, fd_x) < 1e-6 and rel_err(f_u, fd_u) < 1e-6
    # the same forces the report measures (contact_forces, world axes), in the contact models' axes
    world = mode.contact_forces(x, u)
    if mode.contact_type == "6d":
        data = mode.model.createData()
        pin.framesForwardKinematics(mode.model, data, x[:mode.model.nq])
        for i, name in enumerate(mode.contact_frames):
            R = data.oMf[frame_id(mode.model, name)].rotation
            world[i] = (world[i].reshape(-1, 3) @ R).ravel()
    np.testing.assert_allclose(f, world, rtol=1e-10, atol=1e-10)


def test_the_inscribed_pyramid_keeps_every_force_it_admits_inside_the_cone():
    rng = np.random.default_rng(0)
    limits = ContactForceLimits(friction=0.7, min_normal_force=2.0)
    C, c = contact_cone_rows("3d", limits)
    forces = rng.uniform(-10.0, 10.0, size=(20000, 3))
    admitted = np.all(forces @ C.T + c >= 0.0, axis=1)
    assert admitted.sum() > 500
    f = forces[admitted]
    assert np.all(f[:, 2] >= 2.0) and np.all(np.hypot(f[:, 0], f[:, 1]) <= 0.7 * f[:, 2] + 1e-12)
    # a force on a face, and on the normal limit, has a zero row
    assert np.isclose(min(C @ np.array([0.7 / math.sqrt(2), 0.0, 1.0 + 1.0]) + c), 0.0)
    Cp, cp = contact_cone_rows("planar_xz", limits)
    assert np.allclose(Cp @ np.array([0.7 * 3.0, 3.0]) + cp, [1.0, 0.0, 4.2])


def test_a_raised_apex_keeps_every_force_it_admits_a_margin_inside_the_cone():
    """The pyramid with its apex at f_n = a: every force it admits is inside the cone shifted up by a (so inside
    the cone itself with room μ a / √2 at least), a force on its face is a cone's force with a less normal force,
    and the normal row is unchanged."""
    rng = np.random.default_rng(1)
    limits, a = ContactForceLimits(friction=0.7, min_normal_force=0.0), 1.5
    for kind in ("3d", "planar_xz"):
        C, c = contact_cone_rows(kind, limits, apex=a)
        C0, c0 = contact_cone_rows(kind, limits)
        np.testing.assert_array_equal(C, C0)
        assert c[0] == c0[0]
        forces = rng.uniform(-10.0, 10.0, size=(20000, C.shape[1]))
        admitted = forces[np.all(forces @ C.T + c >= 0.0, axis=1)]
        assert len(admitted) > 300
        tangential = np.abs(admitted[:, 0]) if kind == "planar_xz" else np.hypot(admitted[:, 0], admitted[:, 1])
        normal = admitted[:, -1]
        assert np.all(tangential <= 0.7 * (normal - a) + 1e-12)
        on_face = np.array([0.7 * 2.0, 2.0 + a]) if kind == "planar_xz" else \
            np.array([0.7 / math.sqrt(2) * 2.0, 0.0, 2.0 + a])
        assert np.isclose(min((C @ on_face + c)[1:]), 0.0)


@pytest.mark.parametrize("which", list(MODES))
def test_the_penalty_cost_matches_central_differences_and_vanishes_where_the_limits_hold(which):
    mode, x, u = MODES[which](True)
    state = MultibodyState(mode.model)
    base = ManifoldRunningCost(state, 0.1 * np.eye(state.ndx), 1e-2 * np.eye(mode.nu), x)
    f = mode.contact_force_derivatives(x, u)[0]
    normal = f[:, 1] if mode.contact_type == "planar_xz" else f[:, 2]
    # a minimum between the contacts' normal forces (and a tight cone): some rows violated, others not
    cost = ContactForcePenalty(base, mode, ContactForceLimits(friction=0.3, min_normal_force=float(np.median(normal))))
    z = cost.scaled_margins(x, u)
    assert np.any(z < 0) and np.any(z > 0), "the case must violate some limits and hold others"
    l_x, l_u, l_xx, l_uu, l_ux = cost.derivatives(x[None], u[None])
    n_x, n_u = NumDiffRunningCost(cost).derivatives(x[None], u[None])[:2]
    assert rel_err(l_x[0], n_x[0]) < 1e-4 and rel_err(l_u[0], n_u[0]) < 1e-4  # a scalar of ~1e4 differenced
    # Gauss-Newton: the base's Hessians plus G' diag(φ'') G over the rows (2 W on the violated rows within the
    # quadratic range, 0 elsewhere), G from differences of z
    b_x, b_u, b_xx, b_uu, b_ux = base.derivatives(x[None], u[None])
    d2 = cost.row_cost(z)[2]
    assert np.any(d2 > 0)
    G_x = np.stack([(cost.scaled_margins(state.integrate(x, H * e), u)
                     - cost.scaled_margins(state.integrate(x, -H * e), u)) / (2 * H) for e in np.eye(state.ndx)],
                   axis=1)
    G_u = np.stack([(cost.scaled_margins(x, u + H * e) - cost.scaled_margins(x, u - H * e)) / (2 * H)
                    for e in np.eye(mode.nu)], axis=1)
    assert rel_err(l_xx[0], b_xx[0] + G_x.T @ (d2[:, None] * G_x)) < 1e-5
    assert rel_err(l_uu[0], b_uu[0] + G_u.T @ (d2[:, None] * G_u)) < 1e-5
    assert rel_err(l_ux[0], b_ux[0] + G_u.T @ (d2[:, None] * G_x)) < 1e-5
    # at rest on its contacts with the static torques every force pushes well inside the cone: no penalty at all
    q0 = x[:mode.model.nq]
    rest = np.concatenate([q0, np.zeros(mode.model.nv)])
    held = ContactDynamics.anchored_at(mode.model, mode.contact_frames, rest, contact_type=mode.contact_type)
    tau = np.asarray(static_torques(mode.model, q0, mode.contact_frames, contact_type=mode.contact_type))
    if mode.contact_type != "planar_xz":
        resting = ContactForcePenalty(base, held, ContactForceLimits(friction=0.7, min_normal_force=1.0))
        assert np.all(resting.margins(rest, tau) > 0)
        assert resting.value(rest, tau) == base.value(rest, tau)


def test_the_penalty_holds_the_normal_force_a_margin_above_its_limit():
    """The normal row is f_n − f_min − η s (η = CONTACT_NORMAL_MARGIN): a foot the plan unloads ends at or above
    f_min, not a residual below it; the barrier (HS-DDP's, from inside) keeps no margin of its own."""
    from rh_ddp.legged import CONTACT_NORMAL_MARGIN

    mode, x, u = _solo(True)
    base = ManifoldRunningCost(MultibodyState(mode.model), np.eye(36), np.eye(12), x)
    limits = ContactForceLimits(friction=0.5, min_normal_force=1.0)
    penalty, barrier = ContactForcePenalty(base, mode, limits), ContactForceBarrier(base, mode, limits)
    s = penalty.scale
    f = np.tile([0.0, 0.0, 1.0 + 0.5 * CONTACT_NORMAL_MARGIN * s], len(mode.contact_frames))
    rows = penalty.C @ f + penalty.c
    np.testing.assert_allclose(rows[0::5], -0.5 * CONTACT_NORMAL_MARGIN * s)  # within the margin: priced
    np.testing.assert_allclose((barrier.C @ f + barrier.c)[0::5], 0.5 * CONTACT_NORMAL_MARGIN * s)
    assert penalty.limits == limits  # what the plan is judged by is the limit itself
    with pytest.raises(ShapeError, match="normal margin"):
        ContactForcePenalty(base, mode, limits, normal_margin=1.0)


def test_the_penalty_is_quadratic_near_its_limits_and_linear_far_beyond():
    """φ = W min(0, z)² down to z = −h, then its tangent: value and slope continuous at −h (central differences of φ
    itself), zero where the limits hold, a bounded slope however far a warm start breaks them."""
    from rh_ddp.legged.force_limits import PENALTY_QUADRATIC_RANGE as h

    mode, x, u = _solo(True)
    base = ManifoldRunningCost(MultibodyState(mode.model), np.eye(36), np.eye(12), x)
    cost = ContactForcePenalty(base, mode, ContactForceLimits(), weight=3.0)
    z = np.array([-50.0, -h - 0.3, -h - 1e-6, -h + 1e-6, -0.4, -1e-3, 0.0, 0.2])
    phi, d1, d2 = cost.row_cost(z)
    eps = 1e-7
    np.testing.assert_allclose(d1, (cost.row_cost(z + eps)[0] - cost.row_cost(z - eps)[0]) / (2 * eps), rtol=1e-6,
                               atol=1e-6)
    np.testing.assert_allclose(phi[[2, 3]], 3.0 * h * h, rtol=1e-5)
    np.testing.assert_allclose(phi[4], 3.0 * 0.16) and np.testing.assert_array_equal(phi[6:], 0.0)
    assert np.all(d1[:2] == -6.0 * h) and np.all(d2[:3] == 0.0) and np.all(d2[3:6] == 6.0)


def test_the_relaxed_barrier_is_twice_differentiable_convex_and_finite_through_its_relaxation():
    """φ(z) = −W ln z above δ, its quadratic extension below: value, slope and curvature agree at δ from both sides
    (against central differences of φ itself), φ'' > 0 everywhere, φ(1) = 0, finite for violated rows (z < 0)."""
    mode, x, u = _solo(True)
    base = ManifoldRunningCost(MultibodyState(mode.model), np.eye(36), np.eye(12), x)
    barrier = ContactForceBarrier(base, mode, ContactForceLimits(), weight=2.0, relaxation=0.05)
    delta, h = 0.05, 1e-7
    below, above = barrier.row_cost(np.array([delta - 1e-9])), barrier.row_cost(np.array([delta + 1e-9]))
    for a, b in zip(below, above):
        assert np.allclose(a, b, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose([a[0] for a in above], [-2.0 * math.log(delta), -2.0 / delta, 2.0 / delta ** 2],
                               rtol=1e-6)
    z = np.array([-0.3, -1e-3, 0.0, 0.02, 0.049, 0.051, 0.2, 1.0, 3.0])
    phi, d1, d2 = barrier.row_cost(z)
    fd1 = (barrier.row_cost(z + h)[0] - barrier.row_cost(z - h)[0]) / (2 * h)
    fd2 = (barrier.row_cost(z + h)[1] - barrier.row_cost(z - h)[1]) / (2 * h)
    np.testing.assert_allclose(d1, fd1, rtol=1e-6)
    np.testing.assert_allclose(d2, fd2, rtol=1e-5)
    assert np.all(np.isfinite(phi)) and np.all(d2 > 0) and phi[7] == 0.0 and np.all(np.diff(phi) < 0)
    with pytest.raises(ShapeError, match="relaxation"):
        ContactForceBarrier(base, mode, ContactForceLimits(), relaxation=0.0)


@pytest.mark.parametrize("which", list(MODES))
def test_the_barrier_cost_matches_central_differences_and_is_active_where_the_limits_hold(which):
    """The barrier's gradient against central differences on the manifold (feet off their anchors; rows on both
    sides of its relaxation), its Gauss–Newton Hessians G' diag(φ'') G over every row, and, unlike the penalty, a
    curvature where every limit holds: the one that enters the feedback gains of a plan that keeps its forces in."""
    mode, x, u = MODES[which](True)
    state = MultibodyState(mode.model)
    base = ManifoldRunningCost(state, 0.1 * np.eye(state.ndx), 1e-2 * np.eye(mode.nu), x)
    f = mode.contact_force_derivatives(x, u)[0]
    normal = f[:, 1] if mode.contact_type == "planar_xz" else f[:, 2]
    cost = ContactForceBarrier(base, mode, ContactForceLimits(friction=0.3, min_normal_force=float(np.median(normal))))
    z = cost.scaled_margins(x, u)
    assert np.any(z <= cost.relaxation) and np.any(z > cost.relaxation), "rows on both branches"
    l_x, l_u, l_xx, l_uu, l_ux = cost.derivatives(x[None], u[None])
    n_x, n_u = NumDiffRunningCost(cost).derivatives(x[None], u[None])[:2]
    assert rel_err(l_x[0], n_x[0]) < 1e-5 and rel_err(l_u[0], n_u[0]) < 1e-5
    b_x, b_u, b_xx, b_uu, b_ux = base.derivatives(x[None], u[None])
    G_x = np.stack([(cost.margins(state.integrate(x, H * e), u) - cost.margins(state.integrate(x, -H * e), u))
                    / (2 * H) for e in np.eye(state.ndx)], axis=1) / cost.scale
    G_u = np.stack([(cost.margins(x, u + H * e) - cost.margins(x, u - H * e)) / (2 * H)
                    for e in np.eye(mode.nu)], axis=1) / cost.scale
    d2 = cost.row_cost(z)[2]
    assert rel_err(l_xx[0], b_xx[0] + G_x.T @ (d2[:, None] * G_x)) < 1e-5
    assert rel_err(l_uu[0], b_uu[0] + G_u.T @ (d2[:, None] * G_u)) < 1e-5
    assert rel_err(l_ux[0], b_ux[0] + G_u.T @ (d2[:, None] * G_x)) < 1e-5
    if mode.contact_type == "planar_xz":  # (the walker has no static stance on its one foot)
        return
    # at rest with the static torques every limit holds with room: the penalty adds nothing, the barrier a
    # positive curvature in u
    q0 = x[:mode.model.nq]
    rest = np.concatenate([q0, np.zeros(mode.model.nv)])
    standing = ContactDynamics.anchored_at(mode.model, mode.contact_frames, rest, contact_type=mode.contact_type)
    tau = np.asarray(static_torques(mode.model, q0, mode.contact_frames, contact_type=mode.contact_type))
    limits = ContactForceLimits(friction=0.7, min_normal_force=1.0)
    held, penalty = ContactForceBarrier(base, standing, limits), ContactForcePenalty(base, standing, limits)
    assert np.all(held.margins(rest, tau) > 0)
    plain = base.derivatives(rest[None], tau[None])[3][0]
    extra = np.linalg.eigvalsh(held.derivatives(rest[None], tau[None])[3][0] - plain)
    assert extra.max() > 1e-6 and extra.min() > -1e-12
    np.testing.assert_array_equal(penalty.derivatives(rest[None], tau[None])[3][0], plain)


def test_with_contact_force_limits_wraps_each_stance_mode_once_and_nothing_else():
    from rh_ddp.config import parse_config
    from pathlib import Path

    examples = Path(__file__).resolve().parents[1] / "examples"
    p = parse_config((examples / "solo12_landing.toml").read_text(), base_dir=examples, source="s.toml").problem
    for barrier, wrap in ((False, ContactForcePenalty), (True, ContactForceBarrier)):
        held = with_contact_force_limits(p, ContactForceLimits(), barrier=barrier)
        assert [(s.lo, s.hi) for s in held.segments] == [(s.lo, s.hi) for s in p.segments]
        for old, new in zip(p.segments, held.segments):
            if old.node.has_control and old.node.dynamics.contact_frames:
                assert type(new.node.cost) is wrap and new.node.cost.base is old.node.cost
                assert new.node.cost.weight == (1e-3 if barrier else 1e4)
            else:
                assert new.node is old.node  # free flight and the reset: the same nodes
    assert with_contact_force_limits(p, None) is p


def test_a_plan_holding_the_forces_solves_hs_ddp_without_them_first(monkeypatch):
    """With [limits] contact_forces (the default), HS-DDP solves the nominal problem without the force limits from the config's
    warm start, then the limited one from that result (rh_ddp.plan.solve_config), and RH-DDP starts from the
    second; without them, one HS-DDP solve."""
    from pathlib import Path

    from rh_ddp import plan as plan_module
    from rh_ddp.config import parse_config

    text = (Path(__file__).parents[1] / "examples" / "solo12_landing.toml").read_text()
    calls = []

    def record(problem, warm_start=None, options=None, callback=None):
        calls.append((problem, warm_start))
        return SimpleNamespace(worst_cost=1.0, status=SimpleNamespace(value="converged"), iterations=7,
                               message="stopped", us=np.zeros((problem.horizon, problem.nu)))

    monkeypatch.setattr(plan_module, "solve", record)
    held = parse_config(text.replace("[solver]\n", "[limits]\ncontact_forces = true\n\n[solver]\n", 1))

    def penalised(problem):
        return any(isinstance(s.node.cost, ContactForcePenalty) for s in problem.segments if s.node.has_control)

    results = plan_module.solve_config(held)
    (first, warm), (second, from_first), (third, from_second) = calls
    assert first is held.force_free_nominal and not penalised(first) and first.disturbance_set.num_vertices == 1
    np.testing.assert_array_equal(warm, held.warm_start(held.problem))
    assert second is held.nominal_problem and penalised(second) and from_first is not None
    # HS-DDP (d = 0 alone) holds them by the barrier, RH-DDP (every vertex) by the penalty
    assert all(type(s.node.cost) is ContactForceBarrier for s in second.segments
               if s.node.has_control and s.node.dynamics.contact_frames)
    assert all(type(s.node.cost) is ContactForcePenalty for s in held.problem.segments
               if s.node.has_control and s.node.dynamics.contact_frames)
    assert from_first is not warm and from_first.iterations == 7  # the first solve's result
    assert third is held.problem and penalised(third) and from_second is results["hs-ddp"]
    assert "from its plan without the contact-force limits: converged after 7 iterations" in results["hs-ddp"].message
    calls.clear()
    free = text.replace("[solver]\n", "[limits]\ncontact_forces = false\n\n[solver]\n", 1)
    plan_module.solve_config(parse_config(free))
    assert len(calls) == 2 and parse_config(free).force_free_nominal is None


def test_the_limits_example_holds_the_forces_in_the_rollout_of_every_vertex():
    """examples/solo12_landing_limits.toml is the landing with [limits] (2.5 N·m, μ = 0.7, the forces held). The
    forces' penalty is part of every vertex's cost: on the same rollouts (a policy under each vertex of D)
    the held problem's cost at vertex i is the landing's plus exactly W Σ_k |min(0, z(f(x_ik, u_ik)))|² over
    that vertex's own stance nodes (z the penalty's scaled rows), so the worst case the robust solve lowers counts a pull or a slip on any
    vertex's rollout, not only on the worst or the nominal one; and the penalty binds on some of them."""
    from pathlib import Path

    from rh_ddp import SolverOptions, evaluate, solve
    from rh_ddp.config import parse_config

    examples = Path(__file__).parents[1] / "examples"
    # the forces and torques alone (the speed limits, on by default, off by name), against no limits at all
    speeds_off = "[limits]\njoint_speed = false\nmax_touchdown_speed = false\n"
    # μ = 0.2 instead of the example's 0.7: the landing without limits, planned under the semi-implicit step, no
    # longer slips at 0.7, and the penalty must bind somewhere for the sum below to say anything
    held = parse_config((examples / "solo12_landing_limits.toml").read_text().replace("[limits]\n", speeds_off)
                        .replace("friction = 0.7", "friction = 0.2"), base_dir=examples)
    free = parse_config((examples / "solo12_landing.toml").read_text().replace(
        "[solver]\n", speeds_off + "torque = false\ncontact_forces = false\n\n[solver]\n", 1), base_dir=examples)
    np.testing.assert_array_equal(held.problem.x0, free.problem.x0)
    bounds = [s.node.control_bounds for s in held.problem.segments if s.node.has_control]
    assert all(np.all(b.lower == -2.5) and np.all(b.upper == 2.5) for b in bounds) and free.problem.u_bounds is None
    bounded = free.problem.with_control_bounds(bounds[0])
    # a policy with feedback (an open-loop replay buckles off d = 0): HS-DDP's plan for the landing without limits
    policy = solve(free.nominal_problem, warm_start=free.warm_start(free.problem),
                   options=SolverOptions(max_iter=30)).policy
    vertices = held.problem.disturbance_set.vertices
    with_forces, without = evaluate(held.problem, policy, vertices), evaluate(bounded, policy, vertices)
    np.testing.assert_array_equal(with_forces.xs, without.xs)  # the same rollouts, clamped to 2.5 N·m
    assert np.all(np.isfinite(with_forces.costs)) and np.abs(with_forces.us).max() <= 2.5
    penalties = []
    for xs, us in zip(with_forces.xs, with_forces.us):
        total = 0.0
        for seg in held.problem.segments:
            cost = seg.node.cost if seg.node.has_control else None
            if isinstance(cost, ContactForcePenalty):
                assert cost.limits == ContactForceLimits(friction=0.2, min_normal_force=0.0)
                for k in range(seg.lo, seg.hi):
                    v = -np.minimum(_penalised_rows(cost, xs[k], us[k]), 0.0)  # each row's violation
                    total += cost.weight * np.sum(np.where(v > 1.0, 2.0 * v - 1.0, v * v))  # (Huber beyond 1)
        penalties.append(total)
    np.testing.assert_allclose(with_forces.costs - without.costs, penalties, rtol=1e-9, atol=1e-12)
    assert max(penalties) > 0 and len(penalties) == 4


def _penalised_rows(cost, x, u):
    """The penalty's rows at (x, u) for point feet, written out from the class docstring, in units of the robot's
    weight s: f_n − f_min − η s, and each face of the pyramid of (1 − ε) μ with its apex at η s,
    μ' (f_n − η s) ± f_t,i (μ' = (1 − ε) μ / √2)."""
    from rh_ddp.legged import CONTACT_FORCE_MARGIN, CONTACT_NORMAL_MARGIN

    s, limits = cost.scale, cost.limits
    mu = (1.0 - CONTACT_FORCE_MARGIN) * limits.friction / math.sqrt(2.0)
    rows = []
    for f in cost.mode.cone_axes_forces(x, u).reshape(-1, 3):
        rows += [f[2] - limits.min_normal_force - CONTACT_NORMAL_MARGIN * s]
        rows += [mu * (f[2] - CONTACT_NORMAL_MARGIN * s) + sign * f[axis] for axis in (0, 1) for sign in (-1.0, 1.0)]
    return np.array(rows) / s


@pytest.mark.slow
def test_hs_ddp_holds_the_limits_under_every_disturbance_by_the_barrier_not_by_the_penalty():
    """examples/solo12_landing_limits.toml: HS-DDP plans d = 0 alone. Holding the force limits by the exterior
    penalty there, its feedback under d = (−0.3, +0.3) (a softer, faster touchdown) asks a foot for more friction
    than the cone gives; by the barrier (the plan it solves in rh-ddp plan) every closed-loop rollout of a 5 x 5
    grid over D, through the full nonlinear reset, keeps every foot pushing inside its cone, within 2.5 N·m, and
    lands."""
    from pathlib import Path

    from rh_ddp import evaluate, solve
    from rh_ddp.config import parse_config
    from rh_ddp.plan import contact_force_use

    examples = Path(__file__).parents[1] / "examples"
    config = parse_config((examples / "solo12_landing_limits.toml").read_text(), base_dir=examples)
    free = solve(config.force_free_nominal, warm_start=config.warm_start(config.problem), options=config.hs_options)
    by_penalty = config.force_free_nominal
    by_penalty = with_contact_force_limits(by_penalty, ContactForceLimits(friction=0.7))
    ds = config.problem.disturbance_set.grid(5)
    use = {}
    for name, nominal in (("barrier", config.nominal_problem), ("penalty", by_penalty)):
        plan = solve(nominal, warm_start=free, options=config.hs_options)
        ev = evaluate(config.problem, plan.policy, ds)  # the robust problem's rollouts: every grid point
        use[name] = contact_force_use(config.problem, ev.xs, ev.us, config.friction)
        use[name]["falls"] = int(np.count_nonzero(config.falls(ev.xs)))
        use[name]["max_torque"] = float(np.abs(ev.us).max())
    assert use["penalty"]["max_friction_ratio"] > 1.1, use
    held = use["barrier"]
    assert held["max_friction_ratio"] <= 1.0 and held["min_normal_force"] >= 0.0, use
    assert held["falls"] == 0 and held["max_torque"] <= 2.5 + 1e-12, use


def test_a_normal_force_minimum_the_initial_stance_cannot_carry_is_one_sentence_before_the_solve():
    """Solo12 (2.5 kg: 24.5 N) trotting from rest on two feet: two contacts each pushing at least 13 N carry more than
    its weight, which is all they carry at rest: refused naming the key, the contacts and both numbers; 12 N is
    accepted."""
    from pathlib import Path

    from rh_ddp.config import ConfigError, parse_config

    examples = Path(__file__).parents[1] / "examples"
    text = (examples / "solo12_trot.toml").read_text()

    def with_minimum(f_min):
        return text.replace("[solver]\n", f"[limits]\ncontact_forces = true\nmin_normal_force = {f_min}\n\n[solver]\n",
                            1)

    with pytest.raises(ConfigError) as excinfo:
        parse_config(with_minimum(13.0), base_dir=examples, source="trot.toml")
    message = str(excinfo.value)
    assert message.startswith("trot.toml: [limits] min_normal_force = 13 N: the 2 contacts of the initial stance "
                              "(FR_FOOT, HL_FOOT) each pushing that hard carry 26 N, more than the robot's weight")
    assert message.count("\n") == 0 and "no plan can meet it from x0" in message
    config = parse_config(with_minimum(12.0), base_dir=examples, source="trot.toml")
    assert config.force_free_nominal is not None
