"""A contact schedule of several impacts in a config (``[[impacts]]``): the problem it builds (modes, resets, each
impact's disturbance box, the touchdown and swing-height conditions), the PD warm start on a leg that lifts off,
and ``rh-ddp plan`` over the scenario tree's leaves."""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from rh_ddp import evaluate
from rh_ddp.config import parse_config
from rh_ddp.legged import ContactHeightConstraint, frame_positions, stable_pd_gains

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TROT = (EXAMPLES / "solo12_trot.toml").read_text()
WALK = (EXAMPLES / "talos_legs_walk.toml").read_text()
FEET = ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]


def test_the_trot_builds_one_mode_per_stance_and_one_uncertain_reset_per_touchdown():
    config = parse_config(TROT, base_dir=EXAMPLES, source="trot.toml")
    p = config.problem
    assert p.reset_steps == [10, 30]
    assert [mode.contact_frames for mode in p.modes] == [["FR_FOOT", "HL_FOOT"], ["FL_FOOT", "HR_FOOT"], FEET]
    for seg in p.reset_segments:  # each touchdown its own box, independent: 4 x 4 leaves
        np.testing.assert_array_equal(seg.node.disturbances.vertices,
                                      [[-0.1, -0.1], [-0.1, 0.1], [0.1, -0.1], [0.1, 0.1]])
    assert p.scenario_vertices().shape == (16, 4)
    assert config.nominal_problem.scenario_vertices().shape == (1, 4)
    assert config.grid_points == 3  # the default with several impacts: every combination of vertices and centres
    grid = p.disturbance_set.grid(config.grid_points)
    assert grid.shape == (81, 4) and all((grid == v).all(axis=1).any() for v in p.scenario_vertices())


def test_the_touchdowns_and_the_swing_height_are_conditions_on_the_state_at_their_steps():
    config = parse_config(TROT, base_dir=EXAMPLES, source="trot.toml")
    p = config.problem
    model = p.modes[0].model
    ground = frame_positions(model, p.x0[:model.nq], ["FR_FOOT"])[0, 2]  # FR stands on the ground at x0
    by_step = {c.step: c.constraint for c in p.constraints}
    assert sorted(by_step) == [10, 20, 30]  # FR/HL lift off at 10 and touch down at 30: mid-swing at 20
    for step, frames, height in ((10, ["FL_FOOT", "HR_FOOT"], ground), (20, ["FR_FOOT", "HL_FOOT"], ground + 0.03),
                                 (30, ["FR_FOOT", "HL_FOOT"], ground)):
        c = by_step[step]
        assert isinstance(c, ContactHeightConstraint) and c.frames == frames
        assert c.ground_height == pytest.approx(height, abs=1e-12)
        np.testing.assert_allclose(c.value(p.x0), frame_positions(model, p.x0[:model.nq], frames)[:, 2] - height)
    # the segments are cut at the mid-swing step, the modes are not
    assert any(seg.lo == 20 for seg in p.segments) and len(p.modes) == 3


def test_a_config_grid_and_the_one_impact_default_stay_as_given():
    config = parse_config(TROT.replace("grid = 3 ", "grid = 5 "), base_dir=EXAMPLES, source="trot.toml")
    assert config.grid_points == 5
    solo = parse_config((EXAMPLES / "solo12_landing.toml").read_text(), base_dir=EXAMPLES, source="solo.toml")
    assert solo.problem.reset_steps == [solo.problem.reset_steps[0]] and solo.grid_points == 11


def test_the_walk_alternates_single_and_double_support_on_6d_soles():
    config = parse_config(WALK, base_dir=EXAMPLES, source="walk.toml")
    p = config.problem
    assert p.reset_steps == [10, 40] and p.scenario_vertices().shape == (16, 4)
    assert [mode.contact_frames for mode in p.modes] == [["left_sole_link"], ["right_sole_link"],
                                                        ["left_sole_link", "right_sole_link"]]
    assert sorted(c.step for c in p.constraints) == [10, 25, 40]


def test_the_four_step_walk_alternates_the_stance_foot_with_its_middle_touchdowns_uncertain():
    """examples/talos_legs_walk4.toml: four touchdowns, each sole in turn the stance alone, the last into double
    support; the first and last as planned (one scenario each), so 4 x 4 leaves as the four-step trot's."""
    config = parse_config((EXAMPLES / "talos_legs_walk4.toml").read_text(), base_dir=EXAMPLES, source="walk4.toml")
    p = config.problem
    assert p.reset_steps == [10, 40, 70, 100]
    left, right = ["left_sole_link"], ["right_sole_link"]
    assert [mode.contact_frames for mode in p.modes] == [left, right, left, right, left + right]
    sizes = [len(seg.node.disturbances.vertices) for seg in p.reset_segments]
    assert sizes == [1, 4, 4, 1] and p.scenario_vertices().shape == (16, 8)
    assert sorted(c.step for c in p.constraints) == [10, 25, 40, 55, 70, 85, 100]  # touchdowns and mid-swings
    assert config.grid_points == 3 and len(p.disturbance_set.grid(config.grid_points)) == 81


def _warm_start_rollout(config, p) -> np.ndarray:
    """The states (n+1, nx) of problem p at d = 0 under the config's warm-start controls."""
    us = config.warm_start(p)
    xs = [p.x0]
    for k, node in enumerate(p.nodes):
        x = xs[-1]
        xs.append(node.reset.apply(x, np.zeros(node.reset.nd)) if not node.has_control else node.dynamics.step(x, us[k]))
    return np.array(xs)


def test_the_pd_warm_start_caps_its_gains_on_a_leg_that_lifts_off_and_keeps_them_elsewhere():
    """After the first touchdown FR and HL swing free: the stance legs' damping k_d = 0.3 diverges on a light leg
    under explicit Euler (the rollout overflows), the capped gains keep it finite. On four feet nothing is capped."""
    config = parse_config(TROT, base_dir=EXAMPLES, source="trot.toml")
    p = config.problem
    xs = _warm_start_rollout(config, p)
    assert np.all(np.isfinite(xs)) and np.abs(xs[:, 19:]).max() < 50
    swing_mode, stance_mode = p.modes[1], p.modes[2]
    B = swing_mode.B
    q = p.x0[:19]
    kp, kd = stable_pd_gains(swing_mode, q, B, 10.0, 0.3)
    # FR (joints 3..5) and HL (6..8) swing: capped, and no gain above the given ones
    assert np.all(kd[3:9] < 0.3) and np.all(kd <= 0.3) and np.all(kp <= 10.0)
    # the joints together are stable under the step: the spectral radius of the (e, v) map below 1, with the
    # inverse inertia under the mode's contacts from the KKT matrix [[M, Jᵀ], [J, 0]] (its inverse's first block)
    dt, model = swing_mode.dt, swing_mode.model
    data = model.createData()
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    J = np.vstack([pin.getFrameJacobian(model, data, model.getFrameId(f), pin.LOCAL_WORLD_ALIGNED)[:3]
                   for f in swing_mode.contact_frames])
    kkt = np.block([[M, J.T], [J, np.zeros((6, 6))]])
    W = B.T @ np.linalg.inv(kkt)[:18, :18] @ B

    def radius(kp_j, kd_j):
        n = len(kd_j)
        step = np.block([[np.eye(n), dt * np.eye(n)], [-dt * W * kp_j[None], np.eye(n) - dt * W * kd_j[None]]])
        return np.max(np.abs(np.linalg.eigvals(step)))

    assert radius(np.full(12, 10.0), np.full(12, 0.3)) > 1.0
    assert radius(kp, kd) < 1.0
    kp4, kd4 = stable_pd_gains(stance_mode, q, B, 10.0, 0.3)
    assert np.all(kp4 == 10.0) and np.all(kd4 == 0.3)


def _scaled_model(model: pin.Model, s: float) -> pin.Model:
    """A copy of ``model`` with every body's mass and inertia multiplied by s (the same shape, s times heavier)."""
    heavy = pin.Model(model)
    for i, inertia in enumerate(model.inertias):
        heavy.inertias[i] = pin.Inertia(s * inertia.mass, inertia.lever, s * inertia.inertia)
    return heavy


def test_the_auto_pd_gains_are_each_joints_inertia_in_the_mode_times_one_oscillator():
    """warm_start_gains "auto": k_p,j = ω² m_j and k_d,j = 2ζω m_j, m_j = 1 / W_jj with W the joints' inverse inertia
    under the mode's contacts, here from the KKT matrix [[M, Jᵀ], [J, 0]]; the same oscillator on a robot 40 times
    heavier has 40 times the gains, capped where needed (on a swing leg) exactly as much, where fixed gains would
    be the same on both."""
    from rh_ddp.legged import (AUTO_PD_DAMPING, AUTO_PD_FREQUENCY, ContactDynamics, inertia_scaled_gains,
                               mode_pd_gains)

    config = parse_config(TROT, base_dir=EXAMPLES, source="trot.toml")
    p = config.problem
    q = p.x0[:19]
    for mode in (p.modes[1], p.modes[2]):  # two feet (FR and HL swing), four feet
        model, B, n_rows = mode.model, mode.B, 3 * len(mode.contact_frames)
        data = model.createData()
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        J = np.vstack([pin.getFrameJacobian(model, data, model.getFrameId(f), pin.LOCAL_WORLD_ALIGNED)[:3]
                       for f in mode.contact_frames])
        kkt = np.block([[M, J.T], [J, np.zeros((n_rows, n_rows))]])
        m = 1.0 / np.diag(B.T @ np.linalg.inv(kkt)[:18, :18] @ B)
        kp, kd = inertia_scaled_gains(mode, q, B)
        np.testing.assert_allclose(kp, AUTO_PD_FREQUENCY ** 2 * m, rtol=1e-9)
        np.testing.assert_allclose(kd, 2 * AUTO_PD_DAMPING * AUTO_PD_FREQUENCY * m, rtol=1e-9)
        heavy = ContactDynamics(_scaled_model(model, 40.0), mode.contact_frames, dt=mode.dt,
                                contact_type=mode.contact_type, integrator=mode.integrator)
        kp_l, kd_l = mode_pd_gains(mode, q, B, "auto")
        kp_h, kd_h = mode_pd_gains(heavy, q, B, "auto")
        np.testing.assert_allclose(kp_h, 40.0 * kp_l, rtol=1e-8)
        np.testing.assert_allclose(kd_h, 40.0 * kd_l, rtol=1e-8)
        fixed_l, fixed_h = mode_pd_gains(mode, q, B, (10.0, 0.3)), mode_pd_gains(heavy, q, B, (10.0, 0.3))
        assert np.all(fixed_h[0] >= fixed_l[0]) and np.all(fixed_h[0] <= 10.0)
    # the swing legs' own gains are capped (the stance legs' oscillator on them would not be stable), not the stance's
    swing, stance = mode_pd_gains(p.modes[1], q, p.modes[1].B, "auto"), inertia_scaled_gains(p.modes[1], q, p.modes[1].B)
    assert np.all(swing[1] <= stance[1] * (1 + 1e-12))
    with pytest.raises(ValueError, match="'auto'"):
        mode_pd_gains(None, None, p.modes[1].B, "stiff")


def test_the_auto_pd_warm_start_stands_the_biped_on_one_foot_where_the_fixed_gains_let_it_fall():
    """The four-step TALOS walk (48.7 kg, 0.9 s of single support): from the default warm start ("auto": each
    mode's standing torques and the inertia-scaled gains) the rollout keeps the base within 5 cm of its standing
    height and breaks no fall rule; Solo12's [10, 0.3] about the double-support torques let it sink through the
    ground."""
    text = (EXAMPLES / "talos_legs_walk4.toml").read_text()
    assert "warm_start_gains" not in tomllib.loads(text)["solver"]  # the default

    def rollout(text):
        config = parse_config(text, base_dir=EXAMPLES, source="walk4.toml")
        return config, _warm_start_rollout(config, config.nominal_problem)

    config, xs = rollout(text)
    z0 = xs[0, 2]
    assert np.all(np.isfinite(xs)) and np.abs(xs[:, 2] - xs[15, 2]).max() < 0.05 and abs(xs[-1, 2] - z0) < 0.1
    assert not config.falls(xs[None])[0]
    fixed = text.replace('warm_start = "pd"', 'warm_start = "pd"\nwarm_start_gains = [10.0, 0.3]', 1)
    config, xs = rollout(fixed)
    assert config.falls(xs[None])[0] and xs[-1, 2] < 0.0


def _short_trot() -> str:
    """The trot on a shorter horizon, with few iterations: for the plan's bookkeeping, not its numbers."""
    text = TROT.replace("horizon = 70 ", "horizon = 40 ").replace("max_iter = 100", "max_iter = 3")
    text = text.replace("step = 10 ", "step = 5 ").replace("step = 30 ", "step = 15 ")
    return text.replace("[evaluation]\n", "[evaluation]\nlower_bound = false\nrefine_rounds = 0\n")


@pytest.mark.slow
def test_plan_over_the_leaves_reports_every_combination_of_vertices(tmp_path, capsys):
    """Slow (marked slow, run in CI; some 20 s beside another job): a whole plan of a short two-impact trot through
    the command line, both solves and the verification over the leaves' combinations."""
    from rh_ddp.cli import main
    from rh_ddp.plan import format_plan_report, load_plan_results

    cfg = tmp_path / "trot.toml"
    cfg.write_text(_short_trot())
    out = tmp_path / "trot.npz"
    # 3 iterations do not converge, and this trot pulls on the ground: a plan written, not converged (exit 3)
    assert main(["plan", str(cfg), "--out", str(out), "--json"]) == 3
    report = json.loads(capsys.readouterr().out)
    p = report["problem"]
    assert p["reset_steps"] == [5, 15] and p["leaves"] == 16 and p["grid_points"] == 81
    assert p["constraints"] == 3
    config = parse_config(_short_trot(), base_dir=EXAMPLES, source="trot.toml")
    grid = np.array(report["grid"]["d"])
    assert grid.shape == (81, 4)
    results, _ = load_plan_results(out)
    for method, result in results.items():  # each worst case is the grid's, recomputed from the saved policy
        ev = evaluate(config.problem, result.policy, grid)
        assert report["results"][method]["worst_cost"] == pytest.approx(float(ev.costs.max()), rel=1e-9)
    from rh_ddp.plan import show
    shown = show(out)  # show rebuilds the schedule from the stored config and rolls out d = 0 and every leaf
    assert len(shown["cases"]) == 17 and len(shown["vertex_costs"]["rh-ddp"]) == 16
    text = format_plan_report(report)
    assert re.search(r"impacts at m = 5, 15, .*16 combinations of vertices", text), text


@pytest.mark.slow
def test_auto_returns_the_adaptive_policy_where_one_trajectory_breaks_the_touchdowns_it_holds():
    """examples/talos_legs_walk.toml: the tree solve converges and one trajectory with gains does as well as the
    adaptive policy on cost (6.48785 both), but holds the touchdowns' soles on the ground only to 1.25e-4 m on the
    leaves, above the 1e-4 tolerance; the adaptive policy holds them (7.2e-5), so policy "auto" returns it and the
    solve is converged (with one trajectory it would be constraints-violated). Two solves: about 10 s."""
    from rh_ddp.constraints import AugmentedLagrangian, ConstraintOptions
    from rh_ddp.plan import solve_config
    from rh_ddp.rollout import simulate

    config = parse_config(WALK, base_dir=EXAMPLES, source="talos_legs_walk.toml")
    rh = solve_config(config)["rh-ddp"]
    assert rh.status.value == "converged", rh.message
    assert rh.adaptive_policy is not None
    assert "one trajectory with gains holds the constraints only to 0.000125 on the leaves" in rh.message
    held = AugmentedLagrangian(config.problem)  # (its violation: max |g| over the step constraints)
    leaves = config.problem.scenario_vertices()
    assert held.violation(simulate(config.problem, rh.policy, leaves)[0]) <= ConstraintOptions.tol
    assert held.violation(simulate(config.problem, rh.trajectory_policy, leaves)[0]) > ConstraintOptions.tol
