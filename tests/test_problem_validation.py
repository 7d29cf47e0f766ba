"""Construction-time validation of problems, disturbance sets, costs and options: one clear error each."""

import numpy as np
import pytest

from rh_ddp import (AffineReset, DisturbanceSet, DisturbanceSetError, HybridProblem, LinearDynamics, OptionError,
                    ProblemDefinitionError, QuadraticRunningCost, QuadraticTerminalCost, ResetEvent, RhDdpError,
                    ShapeError, SolverOptions, double_integrator_problem, solve)


def make(x0=(0.0, 0.0), m=5, n=10, vertices=((-1.0,), (1.0,)), R=((1.0,),), reset=None):
    return HybridProblem.from_schedule(np.array(x0), LinearDynamics(np.eye(2), [[0.0], [1.0]]),
                         QuadraticRunningCost(np.eye(2), R), QuadraticTerminalCost(np.eye(2)), n,
                         [ResetEvent(m, reset or AffineReset(np.eye(2), [[0.0], [1.0]]), DisturbanceSet(vertices))])


def test_valid_problem_builds():
    p = make()
    assert p.nx == 2 and p.nu == 1 and p.disturbance_set.num_vertices == 2


@pytest.mark.parametrize("kwargs, error, words", [
    (dict(x0=(0.0, 0.0, 0.0)), ShapeError, "x0"),
    (dict(x0=(0.0, np.nan)), ShapeError, "NaN"),
    (dict(m=10), ProblemDefinitionError, "0 <= m < n"),
    (dict(m=-1), ProblemDefinitionError, "0 <= m < n"),
    (dict(vertices=((0.5,), (1.0,))), DisturbanceSetError, "does not contain 0"),
    (dict(vertices=((-1.0, 0.0), (1.0, 0.0))), DisturbanceSetError, "dimension"),
    (dict(R=((0.0,),)), ProblemDefinitionError, "positive definite"),
    (dict(R=((1.0, 0.0), (0.0, 1.0))), ProblemDefinitionError, "running cost"),
])
def test_invalid_problems_raise_one_clear_error(kwargs, error, words):
    with pytest.raises(error, match=words) as info:
        make(**kwargs)
    assert isinstance(info.value, RhDdpError)
    assert "\n" not in str(info.value)


def test_disturbance_polytope_membership():
    tri = DisturbanceSet([[-1.0, -1.0], [2.0, -1.0], [-1.0, 2.0]])
    assert tri.contains([0.0, 0.0]) and not tri.contains([1.0, 1.0])
    with pytest.raises(DisturbanceSetError):
        DisturbanceSet([[0.5, 0.5], [1.0, 0.5], [0.5, 1.0]])
    box = DisturbanceSet.box([-0.2, -0.2], [0.2, 0.2])
    assert box.num_vertices == 4
    g = box.grid(21)
    assert g.shape == (441, 2)
    for vtx in box.vertices:
        assert np.any(np.all(np.isclose(g, vtx), axis=1))
    with pytest.raises(DisturbanceSetError, match="does not contain 0"):
        DisturbanceSet.box([0.1], [0.3])


def test_a_box_of_zero_width_on_an_axis_holds_one_grid_value_there():
    """An impact planned as it comes (lower = upper = 0 in a schedule of several) is one scenario and one value on
    every grid: the grid over the product of the impacts' boxes has num points on each other axis only."""
    planned = DisturbanceSet.box([0.0, 0.0], [0.0, 0.0])
    uncertain = DisturbanceSet.box([-0.1, -0.2], [0.1, 0.2])
    D = DisturbanceSet.product([planned, uncertain, planned])
    assert planned.num_vertices == 1 and D.num_vertices == 4
    g = D.grid(3)
    assert g.shape == (9, 6)
    assert np.all(g[:, [0, 1, 4, 5]] == 0.0)
    assert sorted(set(g[:, 2])) == [-0.1, 0.0, 0.1] and sorted(set(g[:, 3])) == [-0.2, 0.0, 0.2]
    for vtx in D.vertices:
        assert np.any(np.all(np.isclose(g, vtx), axis=1))


def test_options_are_validated():
    with pytest.raises(OptionError, match="beta_rule"):
        SolverOptions(beta_rule="loose")
    with pytest.raises(OptionError, match="alpha0"):
        SolverOptions(alpha0=-1.0)
    with pytest.raises(OptionError, match="unknown solver option"):
        SolverOptions.from_mapping({"alpha": 1.0})


def test_warm_start_shape_is_checked():
    with pytest.raises(ShapeError, match="warm-start controls"):
        solve(double_integrator_problem(), warm_start=np.zeros((10, 1)))


def test_same_input_same_output_bit_for_bit():
    a = solve(double_integrator_problem())
    b = solve(double_integrator_problem())
    assert np.array_equal(a.us, b.us) and np.array_equal(a.Ks, b.Ks) and a.worst_cost == b.worst_cost
