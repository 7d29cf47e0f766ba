"""rh_ddp.pre_impact_cost: the pre-impact state costed on the node before each impact ([costs] pre_impact_weight),
its gradient against central finite differences on the manifold (Solo12, a floating base, an off-nominal state
and control), its value, and the problem wrapper."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from rh_ddp.costs import QuadraticRunningCost
from rh_ddp.errors import ShapeError
from rh_ddp.legged import ContactDynamics, MultibodyState, load_robot
from rh_ddp.numdiff import tangent_central_difference
from rh_ddp.pre_impact_cost import PreImpactStateCost, with_pre_impact_cost

FEET = ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]


class _Scalar:
    def difference(self, a, b):
        return np.asarray(b) - np.asarray(a)


@pytest.fixture(scope="module")
def solo():
    return load_robot("solo12")


def _cost(solo, dyn):
    state = MultibodyState(solo.model)
    x_ref = np.concatenate([solo.reference("standing"), np.zeros(solo.model.nv)])
    rng = np.random.default_rng(7)
    Q = np.diag(rng.uniform(0.1, 2.0, 2 * solo.model.nv))
    u_ref = rng.standard_normal(12)
    return QuadraticRunningCost(Q, 0.3 * np.eye(12), x_ref, u_ref, state=state), u_ref


@pytest.mark.parametrize("frames", [(), FEET[:2]])
def test_the_pre_impact_cost_gradient_matches_finite_differences(solo, frames, contact_path):
    dyn = ContactDynamics(solo.model, list(frames), dt=0.01)
    base, u_ref = _cost(solo, dyn)
    cost = PreImpactStateCost(base, dyn, 0.7)
    rng = np.random.default_rng(3)
    x = np.concatenate([pin.integrate(solo.model, solo.reference("standing"), 0.2 * rng.standard_normal(18)),
                        2.0 * rng.standard_normal(18)])
    u = 2.0 * rng.standard_normal(12)
    # the value: the node's own cost plus c times its state part at the next state
    x1 = dyn.step(x, u)
    assert cost.value(x, u) == pytest.approx(base.value(x, u) + 0.7 * base.value(x1, u_ref), rel=1e-12)
    l_x, l_u, l_xx, l_uu, l_ux = (a[0] for a in cost.derivatives(x[None], u[None]))
    state = MultibodyState(solo.model)
    fd_x = tangent_central_difference(lambda y: np.atleast_1d(cost.value(y, u)), x, _Scalar(), state, 1e-6)[0]
    fd_u = tangent_central_difference(lambda w: np.atleast_1d(cost.value(x, w)), u, _Scalar(), None, 1e-6)[0]
    scale = max(1.0, np.abs(fd_x).max(), np.abs(fd_u).max())
    assert np.abs(l_x - fd_x).max() / scale < 1e-5 and np.abs(l_u - fd_u).max() / scale < 1e-5
    # the Gauss–Newton blocks added are the next state's Hessian through the dynamics' Jacobians
    f_x, f_u = dyn.jacobians(x, u)
    _, _, H, _, _ = base.derivatives(x1[None], u_ref[None])
    b_x, b_u, b_xx, b_uu, b_ux = (a[0] for a in base.derivatives(x[None], u[None]))
    np.testing.assert_allclose(l_uu - b_uu, 0.7 * f_u.T @ H[0] @ f_u, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(l_ux - b_ux, 0.7 * f_u.T @ H[0] @ f_x, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(l_xx - b_xx, 0.7 * f_x.T @ H[0] @ f_x, rtol=1e-10, atol=1e-10)
    # a penalty continuation leaves it alone; a weight that is not positive is refused
    assert cost.scaled(10.0).weight == 0.7
    with pytest.raises(ShapeError, match="pre-impact"):
        PreImpactStateCost(base, dyn, 0.0)


def test_the_wrapper_costs_the_node_before_each_impact_only():
    from pathlib import Path

    from rh_ddp.config import parse_config

    text = (Path(__file__).resolve().parents[1] / "examples" / "solo12_trot.toml").read_text()
    plain = parse_config(text).problem
    costed = parse_config(text.replace("[costs]\n", "[costs]\npre_impact_weight = 0.5\n")).problem
    assert with_pre_impact_cost(plain, 0.0) is plain

    def pre_impact(cost):
        while cost is not None:
            if isinstance(cost, PreImpactStateCost):
                return cost
            cost = getattr(cost, "base", None)

    found = {k for k, node in enumerate(costed.nodes) if node.has_control and pre_impact(node.cost) is not None}
    assert found == {m - 1 for m in costed.reset_steps}
    assert {pre_impact(costed.nodes[k].cost).weight for k in found} == {0.5}
    assert not any(node.has_control and pre_impact(node.cost) for node in plain.nodes)


def test_the_mujoco_benchmark_sets_the_pre_impact_weight_in_a_copy_of_the_config():
    from benchmark_loader import load_benchmark
    from rh_ddp.config.sections import CostsSection

    replay = load_benchmark("mujoco_replay")
    with_pre_impact_weight = replay.with_pre_impact_weight

    text = '[robot]\nname = "solo12"\n[costs]\npre_impact_weight = 0.25\nstate_weights = 1.0\n'
    for source, expected in ((text, 2.0), ('[robot]\nname = "solo12"\n', 2.0)):
        import tomllib

        doc = tomllib.loads(with_pre_impact_weight(source, expected))
        assert doc["costs"]["pre_impact_weight"] == expected
        assert CostsSection.read(doc, "x.toml")[0].pre_impact_weight == expected
    assert tomllib.loads(with_pre_impact_weight(text, 2.0))["costs"]["state_weights"] == 1.0


def test_the_mujoco_benchmark_replays_the_configs_it_is_given_instead_of_the_readmes(tmp_path, capsys):
    """``python -m benchmarks.mujoco_replay CONFIG ...`` (docs/zoo.md's robots beyond the zoo): only those configs,
    each a row; one that cannot be planned is a row with the reason."""
    from benchmark_loader import load_benchmark

    replay = load_benchmark("mujoco_replay")
    bad = tmp_path / "not_a_robot.toml"
    bad.write_text('[robot]\nname = "no_such_robot_here"\n')
    assert replay.main([str(bad)]) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith(("not_a_robot", "solo12", "anymal", "talos"))]
    assert len(rows) == 1 and rows[0].startswith("not_a_robot") and "not replayed" in rows[0]
