"""``SolverOptions.robust_model``: one uncertain reset planned by the scenario tree's minimax SQP (the epigraph form)
instead of the paper's log-sum-exp, where it applies; what plans choose by default, and what a result file keeps.

The epigraph form holds the max over the vertices exactly (a QP over their weights, each vertex's value expanded
along its own rollout), so it needs no α and no β; the log-sum-exp expands every vertex about the worst one's
trajectory. References are independent: the exact minimax of ``lq_reference`` (convex duality, no solver code).
"""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from rh_ddp import (ControlBounds, HybridProblem, LinearStateConstraint, SolverOptions, double_integrator_problem,
                    evaluate, solve)
from rh_ddp.config import ConfigError, parse_config
from rh_ddp.errors import OptionError
from rh_ddp.solvers.options import IgnoredOptionWarning
from rh_ddp.io import load_results, save_results
from rh_ddp.problem import StepConstraint
from rh_ddp.scenario_tree import ScenarioTree, TreeLagrangian
from rh_ddp.solver import uses_epigraph

from lq_reference import exact_minimax
from test_solver_linear import F_DI, G_DI, Q_DI, QF_DI, R_DI

EPIGRAPH = SolverOptions(robust_model="epigraph", tol=1e-12)


@pytest.mark.parametrize("x0", [(-0.4162, -1.2591), (0.3, 0.8), (-1.0, 0.0)])
@pytest.mark.slow
def test_the_epigraph_reaches_the_exact_one_reset_minimax_in_few_iterations(x0):
    exact, _ = exact_minimax(F_DI, G_DI, Q_DI, R_DI, QF_DI, x0, 1000, 800, np.eye(2), offsets=([0.0, 0.0], [0.0, 1.0]))
    problem = double_integrator_problem(x0)
    result = solve(problem, options=EPIGRAPH)
    assert result.converged, result.message
    assert result.worst_cost == pytest.approx(exact, rel=1e-8)
    # the two vertices balanced at the minimax, and the one policy's closed loop is what the solver reports
    assert np.ptp(result.vertex_costs) <= 1e-6 * exact
    assert evaluate(problem, result.policy, result.vertices).worst_cost == pytest.approx(result.worst_cost, rel=1e-12)
    # the gains follow the vertices' weights of the last QP (uniform at the start), so a few steps, not one; the
    # paper's RH-DDP takes 14 at its default tolerance (1e-9, α up to 1e4)
    assert result.iterations <= 8
    assert math.isinf(result.alpha) and all(math.isinf(h.alpha) and h.beta == 0.0 for h in result.history)


def test_the_default_is_the_epigraph_and_lse_the_papers_rh_ddp_one_flag_away():
    assert SolverOptions().robust_model == "epigraph" and SolverOptions().policy == "auto"
    assert uses_epigraph(double_integrator_problem(), SolverOptions())
    result = solve(double_integrator_problem(), options=SolverOptions(robust_model="lse", max_iter=200))
    assert result.worst_cost == pytest.approx(321.0192611730248, rel=1e-12) and result.iterations == 14
    assert math.isfinite(result.alpha)


def test_which_problems_the_epigraph_plans():
    free = double_integrator_problem()
    bounded = free.with_control_bounds(ControlBounds.symmetric(0.5))
    two = double_integrator_problem(reset_steps=(400, 800))
    lse, epi, default = SolverOptions(robust_model="lse"), SolverOptions(robust_model="epigraph"), SolverOptions()
    assert not uses_epigraph(free, lse) and uses_epigraph(free, epi) and uses_epigraph(free, default)
    assert uses_epigraph(bounded, default) and not uses_epigraph(bounded, lse)  # the tree holds bounds (Box-DDP)
    with pytest.warns(IgnoredOptionWarning, match="robust_model"):  # several resets: always the tree, lse said
        assert all(uses_epigraph(two, o) for o in (lse, epi, default))
    assert not uses_epigraph(free.nominal(), epi)                                  # D = {0}: plain DDP


@settings(max_examples=3, deadline=None)
@given(px=st.floats(-1.0, 1.0), vx=st.floats(-1.5, 1.5), U=st.floats(0.4, 1.0))
@pytest.mark.slow
def test_the_epigraph_with_control_bounds_reaches_the_exact_box_constrained_minimax(px, vx, U):
    """|u_k| <= U on the double integrator: the epigraph's closed-loop worst case over a 41-point grid is the exact
    box-constrained minimax (tests/box_lq_reference.py, computed without the solver) to 1e-8, one trajectory with
    gains and the adaptive policy alike, every control within U (the log-sum-exp comes within 1 %,
    tests/test_control_limits.py).

    Slow (marked slow, run in CI): two tight-tolerance epigraph solves (one trajectory, adaptive) under control
    bounds, each checked on a 41-point grid against the exact reference; a coarser grid would no longer pin the
    worst case to 1e-8."""
    import box_lq_reference as exact

    x0 = (px, vx)
    p = double_integrator_problem(x0, u_max=U)
    hs = solve(p.nominal())
    minimax = exact.minimax_optimum(x0, U)
    grid = p.disturbance_set.grid(41)
    for policy in ("trajectory", "adaptive"):
        rh = solve(p, warm_start=hs, options=SolverOptions(robust_model="epigraph", policy=policy))
        ev = evaluate(p, rh.policy, grid)
        assert rh.status.value == "converged", rh.message
        assert minimax * (1 - 1e-9) <= ev.worst_cost <= minimax * (1 + 1e-8), (policy, ev.worst_cost, minimax)
        assert np.abs(ev.us).max() <= U


def test_the_epigraph_with_control_bounds_at_the_issues_example():
    """The issue's numbers: the default x0 with U = 0.5, minimax 327.631, in a few iterations."""
    p = double_integrator_problem(u_max=0.5)
    rh = solve(p, warm_start=solve(p.nominal()), options=SolverOptions())
    assert rh.worst_cost == pytest.approx(327.631193168636, rel=1e-9) and rh.iterations <= 10


def test_a_bad_robust_model_is_refused_naming_the_choices():
    with pytest.raises(OptionError, match=r"robust_model must be one of epigraph, lse, got 'max'"):
        SolverOptions(robust_model="max")
    with pytest.raises(OptionError, match=r"robust_model must be one of epigraph, lse, got 'auto'"):
        SolverOptions(robust_model="auto")  # the retired name is translated for configs only (from_mapping)


def _solo_config(extra: str = "") -> str:
    from pathlib import Path

    text = (Path(__file__).parents[1] / "examples" / "solo12_landing.toml").read_text()
    return text.replace("[evaluation]", "[solver.rh]\n" + extra + "\n[evaluation]")


def test_plans_take_the_api_s_defaults_and_the_config_names_a_bad_value():
    config = parse_config(_solo_config())
    for options in (config.rh_options, config.hs_options):  # the API's defaults, no plan-only ones
        assert (options.robust_model, options.policy) == (SolverOptions().robust_model, SolverOptions().policy)
    assert parse_config(_solo_config('robust_model = "lse"\n')).rh_options.robust_model == "lse"
    with pytest.raises(ConfigError, match=r"\[solver.rh\] robust_model must be one of epigraph, lse"):
        parse_config(_solo_config('robust_model = "minimax"\n'))


def test_a_warm_start_s_multipliers_seed_every_branch():
    p = double_integrator_problem(reset_steps=(400, 800))
    c = LinearStateConstraint([[1.0, 0.0]], [0.0])
    problem = HybridProblem(p.x0, p.nodes, p.terminal_cost, [StepConstraint(400, c), StepConstraint(p.horizon, c)])
    tree = ScenarioTree(problem)
    al = TreeLagrangian(problem, tree)
    assert [lam.shape for lam in al.lams] == [(1, 1), (4, 1)]
    al.resume([np.array([2.0]), np.array([3.0])], 1e4)  # a nominal plan's: one λ for every branch
    assert al.lams[0].tolist() == [[2.0]] and al.lams[1].tolist() == [[3.0]] * 4 and al.rho == 1e4
    al.resume([np.array([1.0])], 1.0)  # another problem's constraints: left out
    assert al.lams[0].tolist() == [[2.0]] and al.rho == 1e4


def test_an_epigraph_result_round_trips_through_a_result_file(tmp_path):
    p = double_integrator_problem()
    problem = HybridProblem(p.x0, p.nodes, p.terminal_cost, [StepConstraint(800, LinearStateConstraint([[1.0, 0.0]],
                                                                                                   [0.0]))])
    result = solve(problem, options=SolverOptions(robust_model="epigraph"))
    assert result.multipliers is not None and result.multipliers[0].ndim == 2  # one row a branch
    path = save_results(tmp_path / "r.npz", {"rh-ddp": result})
    back = load_results(path)[0]["rh-ddp"]
    assert math.isinf(back.alpha) and back.worst_cost == result.worst_cost
    assert all(np.array_equal(a, b) for a, b in zip(back.multipliers, result.multipliers))
    # and it warm-starts a solve that resumes at once
    again = solve(problem, warm_start=back, options=SolverOptions(robust_model="epigraph"))
    assert again.worst_cost <= result.worst_cost * (1 + 1e-9) and again.iterations <= 2


@pytest.mark.slow
def test_one_trajectory_from_the_epigraph_holds_between_the_vertices_too():
    """The paper's walker as a plan config: the four vertices' offsets after the impact are nearly affinely
    dependent (a box of two disturbances), so the exact gain fit through them asked for gains of 2e5 and threw a
    disturbance between the vertices far off (d = (0, -0.2): 165.5 against 28.085 at the vertices). The compression
    keeps the truncation that does best on points inside D as well."""
    from rh_ddp.plan import solve_config

    import dataclasses

    config = parse_config((Path(__file__).parents[1] / "examples" / "two_link_walker.toml").read_text(),
                          base_dir=Path(__file__).parents[1] / "examples")
    config = dataclasses.replace(config, rh_options=dataclasses.replace(config.rh_options, robust_model="epigraph"))
    assert uses_epigraph(config.problem, config.rh_options)
    rh = solve_config(config)["rh-ddp"]
    assert rh.converged, rh.message
    grid = evaluate(config.problem, rh.policy, config.problem.disturbance_set.grid(5))
    assert grid.worst_cost <= rh.worst_cost * (1 + 1e-9)  # the worst case is at a vertex, as for the LSE's policy
    assert rh.worst_cost == pytest.approx(28.085153764882094, rel=1e-6)  # the paper RH-DDP's golden worst case
    assert np.abs(rh.Ks).max() < 1e4


def _weighted_minimax(x0, w):
    """min over policies of (1 − w) max_d J + w J(d = 0) on the double integrator, exactly: the max over λ of the
    three-branch LQ weighted ((1 − w)λ, (1 − w)(1 − λ), w) (offsets 0.5 + d at d = −0.5, +0.5, 0)."""
    from scipy.optimize import minimize_scalar

    from lq_reference import branch_lq

    offsets = ([0.0, 0.0], [0.0, 1.0], [0.0, 0.5])
    res = minimize_scalar(lambda lam: -branch_lq(F_DI, G_DI, Q_DI, R_DI, QF_DI, x0, 1000, 800, np.eye(2), offsets,
                                                 ((1 - w) * lam, (1 - w) * (1 - lam), w))[0],
                          bounds=(0.0, 1.0), method="bounded", options=dict(xatol=1e-10))
    return -float(res.fun)


@pytest.mark.parametrize("x0, w", [((-0.4162, -1.2591), 0.9), ((0.3, 0.8), 0.5), ((-1.0, 0.0), 0.97)])
@pytest.mark.slow
def test_the_nominal_weight_reaches_the_exact_weighted_minimax(x0, w):
    """Slow (marked slow, run in CI): an epigraph solve to tol 1e-12 and the exact weighted minimax per case."""
    problem = double_integrator_problem(x0)
    # the exact weighted minimax is over one trajectory with linear feedback: the policy named ("auto" may adapt)
    result = solve(problem, options=SolverOptions(robust_model="epigraph", nominal_weight=w, tol=1e-12,
                                                  policy="trajectory"))
    assert result.converged, result.message
    nominal = evaluate(problem, result.policy, np.zeros((1, 1))).costs[0]
    objective = (1 - w) * result.worst_cost + w * nominal
    assert objective == pytest.approx(_weighted_minimax(x0, w), rel=1e-7)
    assert result.vertices.shape == (2, 1)  # the worst case is still over the vertices alone
    assert f"nominal cost {nominal:.6g}" in result.message


def test_the_nominal_weight_trades_worst_case_for_nominal_cost():
    problem = double_integrator_problem()
    plans = [solve(problem, options=SolverOptions(robust_model="epigraph", nominal_weight=w)) for w in (0.0, 0.95)]
    nominal = [evaluate(problem, r.policy, np.zeros((1, 1))).costs[0] for r in plans]
    assert plans[1].worst_cost > plans[0].worst_cost and nominal[1] < nominal[0]


def test_the_nominal_weight_is_refused_where_it_cannot_act():
    with pytest.raises(OptionError, match=r"nominal_weight must be a number in \[0, 1\)"):
        SolverOptions(nominal_weight=1.0)
    with pytest.raises(OptionError, match="nominal_weight needs the epigraph form"):
        solve(double_integrator_problem(), options=SolverOptions(robust_model="lse", nominal_weight=0.5))
    with pytest.raises(OptionError, match="nominal_weight needs the epigraph form"):
        bounded = double_integrator_problem().with_control_bounds(ControlBounds.symmetric(0.5))
        solve(bounded, options=SolverOptions(robust_model="lse", nominal_weight=0.5))


def test_one_trajectory_never_ends_worse_than_its_warm_start():
    """If no compression of the tree policy does better than the warm start on the check scenarios, the warm start
    comes back, with a failed status that says why (Bolt with nominal_weight 0.9: 36.6 against 24.9)."""
    import dataclasses

    from rh_ddp.rollout import Policy
    from rh_ddp.scenario_tree import ScenarioTreeSolver
    from rh_ddp.solver import warm_policy

    problem = double_integrator_problem()
    solver = ScenarioTreeSolver(problem, SolverOptions(policy="trajectory"))  # one trajectory asked for
    warm, _ = warm_policy(problem, solve(problem.nominal()))
    # a compression that throws the tree policy away: every gain and control zero
    def thrown_away(it, Ks):
        policy = Policy(it.X[it.w], np.zeros_like(it.U[it.w]), np.zeros_like(Ks[it.w]))
        return solver.check_objective(policy), policy

    solver.compress = thrown_away
    result = solver.solve(warm)
    assert result.status.value == "failed" and "cannot follow the tree policy" in result.message
    assert np.array_equal(result.us, warm.us) or result.worst_cost == pytest.approx(
        evaluate(problem, warm, result.vertices).worst_cost, rel=1e-12)


def test_retired_solver_keys_of_a_config_are_translated_with_one_warning_naming_file_and_key():
    """``robust_model = "auto"`` (the epigraph's earlier name) and ``backend = "numba"`` (its one legal value) are read
    as before, each with one FutureWarning naming the file and the key; any other backend is refused."""
    plain = parse_config(_solo_config(), source="solo.toml")
    with pytest.warns(FutureWarning) as said:
        old = parse_config(_solo_config('robust_model = "auto"\nbackend = "numba"\n'), source="solo.toml")
    messages = [str(w.message) for w in said]
    assert len(messages) == 2 and all(m.startswith("solo.toml: [solver.rh] ") for m in messages)
    assert any('robust_model = "auto"' in m for m in messages) and any("backend" in m for m in messages)
    assert old.rh_options == plain.rh_options
    for bad in ('"numpy"', '"torch"', "3"):  # (the retired keys are not in test_config_errors' table of fields)
        with pytest.raises(ConfigError, match=r"solo.toml: \[solver.rh\] backend is retired.*remove it\.$"):
            parse_config(_solo_config(f"backend = {bad}\n"), source="solo.toml")
    with pytest.raises(TypeError):
        SolverOptions(backend="numba")  # the API has no such field any more


def test_the_command_line_says_a_retired_key_in_one_line_naming_file_and_key(tmp_path, capsys):
    """``rh-ddp plan`` shows the translation as one line, without the package's source location (here the config
    is refused afterwards, at a bad [limits] key, so that nothing is solved)."""
    from rh_ddp import cli

    config = tmp_path / "old.toml"
    config.write_text(_solo_config('robust_model = "auto"\n') + "\n[limits]\nfriction = -1\n")
    assert cli.main(["plan", str(config), "--out", str(tmp_path / "r.npz")]) == 2
    said = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert said == [f'rh-ddp: warning: {config}: [solver.rh] robust_model = "auto" is retired: it meant "epigraph", '
                    f'the default now; leave it out (or set "lse" for the paper\'s log-sum-exp).']
    assert not (tmp_path / "r.npz").exists()


def test_an_option_the_chosen_solver_does_not_read_is_said_once_and_nothing_else_changes():
    """The log-sum-exp's own options (α's annealing, β) set where the epigraph plans the problem, and
    ``robust_model = "lse"`` on a problem with several uncertain resets (the tree's), get an IgnoredOptionWarning
    that names them; the log-sum-exp, and HS-DDP (no uncertain reset), read theirs without a word, and a solve with
    an ignored option gives the same plan as one without."""
    import warnings

    from rh_ddp.solvers.options import ignored_options

    one, two = double_integrator_problem(), double_integrator_problem(reset_steps=(400, 800))
    tuned = SolverOptions(alpha0=5.0, beta_rule="paper", adaptive_beta=True, max_iter=4)
    assert ignored_options(tuned, 1) == ["alpha0", "beta_rule", "adaptive_beta"]
    assert ignored_options(dataclasses.replace(tuned, robust_model="lse"), 1) == []
    assert ignored_options(tuned, 0) == [] and ignored_options(SolverOptions(), 2) == []
    assert ignored_options(SolverOptions(robust_model="lse"), 2) == ["robust_model"]
    with pytest.warns(IgnoredOptionWarning, match=r'^alpha0, beta_rule, adaptive_beta: options of robust_model "lse"'):
        said = solve(one, options=tuned)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plain = solve(one, options=SolverOptions(max_iter=4))
        solve(one, options=dataclasses.replace(tuned, robust_model="lse"))
        solve(one.nominal(), options=tuned)
    np.testing.assert_array_equal(said.us, plain.us)
    with pytest.warns(IgnoredOptionWarning, match=r'robust_model "lse" .* plans one uncertain reset; this problem has 2'):
        assert uses_epigraph(two, SolverOptions(robust_model="lse"))


def test_a_config_says_which_of_its_solver_options_the_solver_does_not_read_naming_the_file():
    """A config's [solver.rh] adaptive_beta under the epigraph (the default): one warning naming the file (which the
    command line prints as one line, as every warning), and the options the solves get are the defaults, so that
    they do not say it again; under robust_model "lse" the option is read without a word."""
    import warnings

    with pytest.warns(IgnoredOptionWarning) as said:
        config = parse_config(_solo_config("adaptive_beta = true\n"), source="solo.toml")
    assert [str(w.message).split(": ")[:2] for w in said] == [["solo.toml", "[solver.rh] adaptive_beta"]]
    assert config.rh_options == parse_config(_solo_config(), source="solo.toml").rh_options
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        lse = parse_config(_solo_config('robust_model = "lse"\nadaptive_beta = true\n'), source="solo.toml")
    assert lse.rh_options.adaptive_beta and lse.rh_options.robust_model == "lse"


def test_the_ignored_options_warning_names_the_tables_that_set_them():
    from rh_ddp.config.solver_options import setting_tables

    assert setting_tables({"solver": {"rh": {"adaptive_beta": True}}}, ["adaptive_beta"]) == "[solver.rh]"
    assert setting_tables({"solver": {"adaptive_beta": True}}, ["adaptive_beta"]) == "[solver]"
    assert setting_tables({"solver": {"beta": 1.0, "rh": {"adaptive_beta": True}}},
                          ["adaptive_beta", "beta"]) == "[solver] and [solver.rh]"
    assert setting_tables(None, ["beta"]) == "[solver] or [solver.rh]"


def most_exact_fit(candidates) -> int:
    """The compression rule before :func:`rh_ddp.solvers.epigraph.least_changed`: of the fits that tie, the first tried
    (the most exact). Tests that need a minimax whose stored gains act where the model does not ask them to
    (monkeypatch ``rh_ddp.solvers.epigraph.least_changed`` with it) use it to make one."""
    best = min(value for value, _ in candidates)
    return next(i for i, (value, _) in enumerate(candidates) if value <= best + 1e-9 * abs(best))


@pytest.mark.parametrize("candidates, kept", [
    ([(7.655731, 749.0), (7.655731, 705.0), (7.655731, 228.0), (7.655731, 0.0)], 3),  # a tie: the least change
    ([(7.6, 749.0), (7.7, 0.0)], 0),                               # a better objective wins whatever it changes
    ([(7.655731, 749.0), (7.655731 * (1 + 0.5e-9), 0.0)], 1),      # within the tie's tolerance
    ([(7.655731, 749.0), (7.655731 * (1 + 2e-9), 0.0)], 0),        # beyond it
    ([(5.0, 3.0), (5.0, 3.0), (5.0, 4.0)], 0),                     # equal changes: the first tried (more exact)
    ([(math.inf, 1.0), (math.inf, 0.0)], 1),                       # every rollout diverges: still the least change
])
def test_the_compression_kept_is_the_least_change_of_the_worst_leafs_gains_among_ties(candidates, kept):
    """ScenarioTreeSolver.compress: of the fits whose check objectives tie (the worst case at the worst leaf, which
    no gain changes), the one nearest the worst leaf's own gains (ANYmal's landing: the exact fit through every
    branch, 749 away, cost 13.23 in MuJoCo; the worst leaf's own gains, 0 away, 8.56; the same 7.655731 in the
    plan's model)."""
    from rh_ddp.solvers.epigraph import least_changed

    assert least_changed(candidates) == kept
