"""The solver under bad numerics, and result files: failures are reported, never NaN; saves are atomic and exact."""

import math
import os

import numpy as np
import pytest

from rh_ddp import (HybridProblem, LinearDynamics, QuadraticRunningCost, QuadraticTerminalCost,
                    SolverOptions, SolverStatus, double_integrator_problem, solve)
from rh_ddp.io import ResultFileError, load_result, save_result

from test_model_failures import NaNAfter  # the double integrator that returns NaN past a position


class WrongGradientCost(QuadraticRunningCost):
    """A user cost whose gradient has the wrong sign: every DDP step is an ascent direction."""

    def derivatives(self, xs, us):
        l_x, l_u, l_xx, l_uu, l_ux = super().derivatives(xs, us)
        return -l_x, -l_u, l_xx, l_uu, l_ux


class WrongGradientTerminal(QuadraticTerminalCost):
    def derivatives(self, x):
        l_x, l_xx = super().derivatives(x)
        return -l_x, l_xx


class ConcaveControlCost(QuadraticRunningCost):
    """A user cost that bypasses validation with a negative-definite l_uu."""

    def derivatives(self, xs, us):
        l_x, l_u, l_xx, l_uu, l_ux = super().derivatives(xs, us)
        return l_x, l_u, l_xx, -np.broadcast_to(np.eye(l_uu.shape[1]) * 1e3, l_uu.shape), l_ux


def _finite(result):
    return all(np.all(np.isfinite(a)) for a in (result.xs, result.us, result.Ks, result.kappas))


def _lq(dynamics, cost=None, n=40):
    return HybridProblem.from_schedule(np.array([-2.0, 0.0]), dynamics, cost or QuadraticRunningCost(np.eye(2) * 0.1, [[0.01]]),
                         QuadraticTerminalCost(np.eye(2) * 100.0), n)


def test_nan_from_user_dynamics_is_survived():
    # the optimum drives the position to 0; NaN past -1.5 forbids most of the full Newton step
    result = solve(_lq(NaNAfter(-1.5)))
    assert _finite(result) and math.isfinite(result.worst_cost)
    assert np.all(result.xs[:, 0] <= -1.5)
    assert result.status in (SolverStatus.CONVERGED, SolverStatus.FAILED)
    if result.status is SolverStatus.FAILED:
        assert "NaN" in result.message


def test_nan_in_the_initial_rollout_fails_with_a_status():
    result = solve(_lq(NaNAfter(-3.0)))
    assert result.status is SolverStatus.FAILED and "NaN" in result.message
    assert not math.isnan(result.worst_cost)


def test_q_uu_that_stays_indefinite():
    cost = ConcaveControlCost(np.eye(2) * 0.1, [[0.01]])
    result = solve(_lq(LinearDynamics([[1.0, 0.1], [0.0, 1.0]], [[0.0], [0.1]]), cost),
                   options=SolverOptions(reg_max=1e2))
    assert result.status is SolverStatus.FAILED and "indefinite" in result.message
    assert _finite(result) and result.iterations == 0


def test_line_search_that_never_succeeds_keeps_the_last_good_iterate():
    problem = HybridProblem.from_schedule(np.array([-2.0, 0.0]), LinearDynamics([[1.0, 0.1], [0.0, 1.0]], [[0.0], [0.1]]),
                            WrongGradientCost(np.eye(2) * 0.1, [[0.01]]), WrongGradientTerminal(np.eye(2) * 100.0), 40)
    result = solve(problem, options=SolverOptions(reg_max=1e3))
    assert result.status is SolverStatus.FAILED and "line search" in result.message
    assert _finite(result)
    assert np.array_equal(result.us, np.zeros_like(result.us))  # no step was ever accepted


def test_result_file_round_trips_bit_for_bit(tmp_path):
    result = solve(double_integrator_problem())
    path = save_result(tmp_path / "r.npz", result, metadata={"problem": "double-integrator", "x0": [1.0, 2.0]})
    back, meta = load_result(path)
    for name in ("xs", "us", "Ks", "kappas", "vertices", "vertex_costs", "vertex_xs"):
        a, b = getattr(result, name), getattr(back, name)
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), name
    assert back.worst_cost == result.worst_cost and back.status is result.status
    assert back.history == result.history
    assert meta == {"problem": "double-integrator", "x0": [1.0, 2.0]}
    with np.load(path, allow_pickle=False) as data:  # readable without pickles
        assert "xs" in data.files
    umask = os.umask(0)
    os.umask(umask)
    assert os.stat(path).st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's private 0600


def test_existing_file_is_not_overwritten_without_force(tmp_path):
    result = solve(double_integrator_problem(robust=False))
    path = tmp_path / "r.npz"
    path.write_bytes(b"precious")
    with pytest.raises(ResultFileError, match="already exists"):
        save_result(path, result)
    assert path.read_bytes() == b"precious"
    save_result(path, result, force=True)
    assert load_result(path)[0].worst_cost == result.worst_cost


def test_interrupted_write_leaves_no_file(tmp_path, monkeypatch):
    result = solve(double_integrator_problem(robust=False))

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez", boom)
    with pytest.raises(KeyboardInterrupt):
        save_result(tmp_path / "r.npz", result)
    assert os.listdir(tmp_path) == []


def test_loading_garbage_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_text("not a zip")
    with pytest.raises(ResultFileError, match="not an rh-ddp result file"):
        load_result(bad)
    with pytest.raises(ResultFileError, match="does not exist"):
        load_result(tmp_path / "missing.npz")


def test_nonlinear_floating_base_solve_is_bit_identical_run_after_run():
    from rh_ddp.robots import solo12_landing as solo

    results = []
    for _ in range(2):
        problem = solo.make_problem(robust=True)
        hs = solve(problem.nominal(),
                   warm_start=solo.warm_start(problem), options=SolverOptions(max_iter=20))
        results.append(solve(problem, warm_start=hs, options=SolverOptions(max_iter=10, adaptive_beta=True, robust_model="lse")))
    a, b = results
    for name in ("xs", "us", "Ks", "vertex_costs", "vertex_xs"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name
    assert a.history == b.history


def test_several_results_in_one_file_round_trip_with_their_multipliers(tmp_path):
    from rh_ddp import LinearStateConstraint, StepConstraint
    from rh_ddp.io import load_results, save_results

    base = double_integrator_problem()
    problem = type(base)(base.x0, base.nodes, base.terminal_cost,
                         [StepConstraint(800, LinearStateConstraint([[1.0, 0.0]], [-0.9]))])
    rh = solve(problem)
    hs = solve(problem.nominal())
    path = save_results(tmp_path / "both.npz", {"hs-ddp": hs, "rh-ddp": rh}, {"k": 1}, primary="rh-ddp")
    back, meta = load_results(path)
    assert meta == {"k": 1} and set(back) == {"hs-ddp", "rh-ddp"}
    for name, original in (("hs-ddp", hs), ("rh-ddp", rh)):
        assert back[name].us.tobytes() == original.us.tobytes()
        assert [m.tobytes() for m in back[name].multipliers] == [m.tobytes() for m in original.multipliers]
        assert back[name].penalty == original.penalty
    assert load_result(path)[0].us.tobytes() == rh.us.tobytes()  # the primary under the plain names
