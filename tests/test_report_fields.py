"""Every field of a plan's report recomputed independently from the stored policies and the problem their stored
config builds (issue 36.1-2): at every grid point and every point the verification tried, not only where a bug
would show."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rh_ddp.config import parse_config
from rh_ddp.contact_forces import forces_along
from rh_ddp.plan import load_plan_results, plan
from rh_ddp.rollout import evaluate, simulate

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TORQUE = 1.5  # N·m: binds in the trot, so that the torque ratio is a limit in force


def _edit(text: str, old: str, new: str) -> str:
    assert text.count(old) == 1, old
    return text.replace(old, new)


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    """A short Solo12 trot (the robot's limits, a lower torque limit), planned; its report, and what its result
    file holds rebuilt: the config, both results."""
    text = (EXAMPLES / "solo12_trot.toml").read_text()
    text = _edit(text, "horizon = 70", "horizon = 36")
    text = _edit(text, "max_iter = 100", "max_iter = 10")
    text = _edit(text, "grid = 3 ", "lower_bound = false\nrefine_rounds = 0\ngrid = 3 ")
    text = _edit(text, "[solver]", f"[limits]\ntorque = {TORQUE}\n\n[solver]")
    folder = tmp_path_factory.mktemp("fields")
    (folder / "trot.toml").write_text(text)
    report = plan(folder / "trot.toml", folder / "r.npz")
    results, metadata = load_plan_results(folder / "r.npz")
    config = parse_config(metadata["config"]["text"], base_dir=metadata["config"]["dir"])
    return report, results, config


METHODS = ("hs-ddp", "rh-ddp")


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.slow
def test_the_costs_at_every_grid_point_the_worst_and_the_nominal(stored, method):
    """Slow (marked slow, run in CI): its first case pays for the module's Solo12 trot plan, which every test of this
    file reads."""
    report, results, config = stored
    r, policy, problem = report["results"][method], results[method].policy, config.problem
    grid = problem.disturbance_set.grid(config.grid_points)
    np.testing.assert_array_equal(report["grid"]["d"], grid)
    costs = np.array([evaluate(problem, policy, d[None]).costs[0] for d in grid])  # one rollout at a time
    np.testing.assert_allclose(report["grid"][method], costs, rtol=1e-10)  # (batched against one at a time: rounding)
    assert r["worst_cost"] == pytest.approx(costs.max(), rel=1e-10)
    assert r["worst_d"] == grid[np.argmax(costs)].tolist()
    assert np.any(np.all(grid == 0, axis=1))  # d = 0 is on this grid: the nominal cost is its cost, not a neighbour's
    nominal = evaluate(problem, policy, np.zeros((1, problem.nd))).costs[0]
    assert r["nominal_cost"] == pytest.approx(nominal, rel=1e-12)
    # each solve's own scenarios, costed on the problem it solved (HS-DDP's: d = 0, its forces held by a barrier)
    solved = config.nominal_problem if method == "hs-ddp" else problem
    vertices = results[method].vertices
    np.testing.assert_allclose(r["vertex_costs"], evaluate(solved, policy, vertices).costs, rtol=1e-9)
    if "falls" in r:
        ev = evaluate(problem, policy, grid)
        assert r["falls"] == sum(bool(config.falls(ev.xs[i:i + 1])[0]) for i in range(len(grid)))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.slow
def test_every_limit_and_the_verified_worst_over_every_point_tried(stored, method):
    report, results, config = stored
    r, policy, problem = report["results"][method], results[method].policy, config.problem
    tried = np.array(report["verification"][method]["d"])
    assert r["verified_worst"]["points_tried"] == len(tried) > len(report["grid"]["d"])
    ev = evaluate(problem, policy, tried)
    np.testing.assert_allclose(report["verification"][method]["costs"], ev.costs, rtol=1e-12)
    assert r["verified_worst"]["cost"] == pytest.approx(ev.costs.max(), rel=1e-12)
    assert r["verified_worst"]["d"] == tried[np.argmax(ev.costs)].tolist()
    assert r["verified_worst"]["cost"] >= r["worst_cost"]  # the grid is among the points tried

    # torque: |u_j| / limit over every rollout, step and joint, one by one
    ratio = max(abs(u) / TORQUE for rollout in ev.us for step in rollout for u in step if np.isfinite(u))
    assert r["limits"]["max_torque_ratio"] == pytest.approx(ratio, rel=1e-12)
    # contact forces: every contact of every node of every rollout
    forces, in_contact = forces_along(problem, ev.xs, ev.us)
    normal, friction = np.inf, 0.0
    for i, k, j in zip(*np.nonzero(in_contact)):
        f = forces[i, k, j]
        normal = min(normal, f[2])
        if f[2] > 0:
            friction = max(friction, np.hypot(f[0], f[1]) / (config.friction * f[2]))
    assert r["limits"]["min_normal_force"] == pytest.approx(normal, rel=1e-12)
    assert r["limits"]["max_friction_ratio"] == pytest.approx(friction, rel=1e-12)
    # joint speeds: every actuated velocity coordinate at every state of every rollout
    speeds = config.joint_speed_limits
    nq = problem.nx - len(speeds)
    speed = max(abs(x[nq + j]) / speeds[j] for rollout in ev.xs for x in rollout for j in range(len(speeds))
                if np.isfinite(speeds[j]) and np.isfinite(x[nq + j]))
    assert r["limits"]["max_joint_speed_ratio"] == pytest.approx(speed, rel=1e-12)
    # touchdown: the speed of every foot in contact after each impact, at the state just before it, by Pinocchio
    import pinocchio as pin

    touchdown = 0.0
    for seg in problem.reset_segments:
        model, data = seg.node.reset.model, seg.node.reset.model.createData()
        for x in ev.xs[:, seg.lo]:
            pin.forwardKinematics(model, data, x[:model.nq], x[model.nq:])
            for frame in seg.node.reset.contact_frames:
                v = pin.getFrameVelocity(model, data, model.getFrameId(frame), pin.LOCAL_WORLD_ALIGNED).linear
                touchdown = max(touchdown, np.linalg.norm(v))
    assert r["limits"]["max_touchdown_speed"] == pytest.approx(touchdown, rel=1e-12)
    assert r["limits"]["limits_in_force"] == ["max_torque_ratio", "min_normal_force", "max_friction_ratio",
                                              "max_joint_speed_ratio", "max_touchdown_speed"]
    # the status follows what was found
    weight = 9.81 * sum(config.problem.nodes[0].dynamics.model.inertias[i].mass
                        for i in range(config.problem.nodes[0].dynamics.model.njoints))
    holds = (normal >= -1e-4 * weight and friction <= 1.001 and ratio <= 1.001 and speed <= 1.001
             and touchdown <= 1.001 * config.max_touchdown_speed)
    assert (r["status"] == "converged") == (holds and results[method].converged and r["verified_worst"]["falls"] == 0)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.slow
def test_the_growth_of_an_initial_state_error(stored, method):
    report, results, config = stored
    g, policy, problem = report["results"][method]["perturbation_growth"], results[method].policy, config.problem
    state, zero = problem.state, np.zeros((1, problem.nd))
    X = simulate(problem, policy, zero)[0][0]
    rng = np.random.default_rng(0)
    at_m, at_n = 0.0, 0.0
    for _ in range(g["directions"]):
        delta = rng.standard_normal(problem.ndx)
        delta *= g["size"] / np.linalg.norm(delta)
        Xp = simulate(problem.with_x0(state.integrate(problem.x0, delta)), policy, zero)[0][0]
        m = problem.reset_steps[0]
        at_m = max(at_m, np.linalg.norm(state.difference(X[m], Xp[m])) / g["size"])
        at_n = max(at_n, np.linalg.norm(state.difference(X[-1], Xp[-1])) / g["size"])
    assert g["at_first_touchdown"] == pytest.approx(at_m, rel=1e-9) and g["at_end"] == pytest.approx(at_n, rel=1e-9)
    assert g["at_first_touchdown"] > 0


def _independent_limits(config, problem, ev) -> dict[str, np.ndarray]:
    """Each limit's value in every rollout of ``ev``, one rollout at a time, from the formulas of
    rh_ddp.closed_loop_limits' docstring (not its code)."""
    import pinocchio as pin

    g = len(ev.costs)
    speeds = config.joint_speed_limits
    nq = problem.nx - len(speeds)
    forces, in_contact = forces_along(problem, ev.xs, ev.us)
    out = {name: np.zeros(g) for name in ("max_torque_ratio", "max_friction_ratio", "max_joint_speed_ratio",
                                          "max_touchdown_speed")}
    out["min_normal_force"] = np.full(g, np.inf)
    for i in range(g):
        out["max_torque_ratio"][i] = max((abs(u) / TORQUE for step in ev.us[i] for u in step if np.isfinite(u)),
                                         default=0.0)
        for k, j in zip(*np.nonzero(in_contact[i])):
            f = forces[i, k, j]
            out["min_normal_force"][i] = min(out["min_normal_force"][i], f[2])
            if f[2] > 0:
                out["max_friction_ratio"][i] = max(out["max_friction_ratio"][i],
                                                   np.hypot(f[0], f[1]) / (config.friction * f[2]))
        out["max_joint_speed_ratio"][i] = max((abs(x[nq + j]) / speeds[j] for x in ev.xs[i]
                                               for j in range(len(speeds))
                                               if np.isfinite(speeds[j]) and np.isfinite(x[nq + j])), default=0.0)
        for seg in problem.reset_segments:
            model, data = seg.node.reset.model, seg.node.reset.model.createData()
            x = ev.xs[i, seg.lo]
            pin.forwardKinematics(model, data, x[:model.nq], x[model.nq:])
            for frame in seg.node.reset.contact_frames:
                v = pin.getFrameVelocity(model, data, model.getFrameId(frame), pin.LOCAL_WORLD_ALIGNED).linear
                out["max_touchdown_speed"][i] = max(out["max_touchdown_speed"][i], np.linalg.norm(v))
    return out


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.slow
def test_every_limit_is_measured_in_every_rollout_not_only_where_the_worst_is(stored, method):
    """Each limit's measure, rollout by rollout, over the grid and every point the verification tried: a measure that
    left out a rollout (the last, say) would still give the right worst wherever the worst is elsewhere; here every
    rollout's value is compared. The grid's largest control (``max_control``) likewise."""
    from rh_ddp.closed_loop_limits import Rollouts
    from rh_ddp.plan import limits_of

    report, results, config = stored
    r, policy, problem = report["results"][method], results[method].policy, config.problem
    tried = np.array(report["verification"][method]["d"])
    ev = evaluate(problem, policy, tried)
    want = _independent_limits(config, problem, ev)
    limits = limits_of(config)
    assert [limit.name for limit in limits] == r["limits"]["limits_in_force"]
    for limit in limits:
        values, steps = limit.measure(Rollouts(problem, ev.ds, ev.xs, ev.us))
        assert values.shape == (len(tried),), limit.name
        np.testing.assert_allclose(values, want[limit.name], rtol=1e-12, atol=1e-12, err_msg=limit.name)
    grid = np.array(report["grid"]["d"])
    grid_us = evaluate(problem, policy, grid).us
    assert r["max_control"] == pytest.approx(max(abs(u) for rollout in grid_us for step in rollout for u in step
                                                 if np.isfinite(u)), rel=1e-12)


@pytest.mark.parametrize("where", [0, 3, 6])
def test_the_worst_of_a_verification_is_found_at_any_point_tried_the_last_included(where):
    """Verification's worst cost, worst value of each limit and violations, with the worst at the first, a middle
    and the last point tried."""
    from rh_ddp.closed_loop_limits import Limit
    from rh_ddp.verify import Verification

    upper = Limit("max_torque_ratio", "torque", 1.0, True, 1e-3, "a test", lambda r: None)
    lower = Limit("min_normal_force", "normal force", 0.0, False, 1e-3, "a test", lambda r: None)
    ds = np.linspace(-1.0, 1.0, 7)[:, None]
    costs, ratio, force = np.ones(7), np.full(7, 0.5), np.full(7, 2.0)
    costs[where], ratio[where], force[where] = 9.0, 1.5, -1.0
    steps = np.arange(7) + 10
    found = Verification([upper, lower], ds, costs, {upper.name: ratio, lower.name: force},
                         {upper.name: steps, lower.name: steps}, np.zeros(7, dtype=bool))
    assert found.worst_cost() == {"cost": 9.0, "d": ds[where].tolist(), "points_tried": 7}
    for limit, value in ((upper, 1.5), (lower, -1.0)):
        worst, d, step = found.worst_of(limit)
        assert (worst, d.tolist(), step) == (value, ds[where].tolist(), where + 10)
    assert [(v[0].name, v[1]) for v in found.violations()] == [("min_normal_force", -1.0), ("max_torque_ratio", 1.5)]
