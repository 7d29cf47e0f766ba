"""``rh-ddp demo walker --u-max U`` (issue 15): the walker's torque limit. The flag's validation (a positive number,
not with the steps scenario, whose scenario-tree solver has no control bounds), that the limit reaches every control
node of the problem, and that the paper task meets 15 N·m (the unlimited plans ask up to 20.6 N·m): HS-DDP's
limited plan converges, holds |u_j| <= 15 in every closed-loop rollout at the vertices and does not fall. (RH-DDP's
limited solve takes minutes; the README's table is what the full demo prints.)"""

import numpy as np
import pytest

from rh_ddp import SolverOptions, evaluate, solve
from rh_ddp import cli
from rh_ddp.demos import walker_demo
from rh_ddp.errors import OptionError

LIMIT = 15.0  # N·m, the README's


@pytest.fixture
def no_run(monkeypatch):
    def refuse(**kwargs):
        raise AssertionError(f"the demo ran with {kwargs}")

    monkeypatch.setattr(walker_demo, "run", refuse)


@pytest.mark.parametrize("args, message", [
    (["--u-max", "0"], "argument --u-max"),
    (["--u-max", "-3"], "argument --u-max"),
    (["--u-max", "nan"], "argument --u-max"),
    (["--scenario", "steps", "--u-max", "15"], "--u-max is not supported with --scenario steps"),
])
def test_a_bad_torque_limit_is_one_line_and_exit_2_before_any_work(no_run, tmp_path, capsys, args, message):
    assert cli.main(["demo", "walker", "--out", str(tmp_path / "o"), *args]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "Traceback" not in captured.err
    assert captured.err.count("\n") == 1 and message in captured.err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("kwargs", [dict(u_max=0.0), dict(u_max=-1.0), dict(u_max=float("inf")),
                                    dict(u_max="fifteen"), dict(scenario="steps", u_max=15.0)])
def test_the_demo_refuses_the_same_before_any_work(tmp_path, kwargs):
    with pytest.raises(OptionError):
        walker_demo.run(out_dir=tmp_path / "o", **kwargs)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("scenario", ["paper", "swing"])
def test_the_limit_bounds_every_control_node(scenario):
    problem = walker_demo.make_walker(scenario, u_max=LIMIT)
    stages = [node for node in problem.nodes if node.has_control]
    assert stages and all(node.control_bounds is not None for node in stages)
    for node in stages:
        np.testing.assert_array_equal(node.control_bounds.lower, -LIMIT)
        np.testing.assert_array_equal(node.control_bounds.upper, LIMIT)
    assert walker_demo.make_walker(scenario).u_bounds is None


def test_the_paper_task_meets_the_limit():
    problem = walker_demo.make_walker("paper", u_max=LIMIT)
    hs = solve(problem.nominal(), options=SolverOptions(max_iter=200))
    assert hs.status.value == "converged"
    unlimited = walker_demo.make_walker("paper")
    free = solve(unlimited.nominal(), options=SolverOptions(max_iter=200))
    vertices = problem.disturbance_set.vertices
    # the limit binds: the unlimited plan's feedback asks more under the disturbances
    assert np.abs(evaluate(unlimited, free.policy, vertices).us).max() > LIMIT
    closed = evaluate(problem, hs.policy, vertices)
    assert np.abs(closed.us).max() <= LIMIT * (1 + 1e-12)
    assert np.abs(closed.us).max() >= LIMIT * (1 - 1e-9)  # and it is used to the full
    assert not np.any(walker_demo._walker().falls(closed.xs))
