"""The stored policy's stance gains leave out the stance contacts' velocity by default ([solver] feedback =
"contact-consistent", rh_ddp.legged.contact_feedback), and keep it with "as-solved"; only that part of the gains
changes."""

from __future__ import annotations

import numpy as np
import pytest

from rh_ddp.config import parse_config
from rh_ddp.legged.contact_feedback import contact_consistent, contact_velocity_gains, stance_nodes
from rh_ddp.plan import limits_of, solve_config, verify_and_refine

from test_cli import planar_walker_config

CONFIG = planar_walker_config(30, "[evaluation]\ngrid = 3\n[solver]\nmax_iter = 15\n")


def _stored(feedback: str):
    """(config, the results as the plan stores them, their verifications) under ``[solver] feedback``."""
    config = parse_config(CONFIG.replace("[solver]\n", f'[solver]\nfeedback = "{feedback}"\n'))
    results = solve_config(config)
    found, _ = verify_and_refine(config, results, limits_of(config), config.problem.disturbance_set.grid(3))
    return config, results, found


@pytest.fixture(scope="module")
def plans():
    return {feedback: _stored(feedback) for feedback in ("contact-consistent", "as-solved", "auto")}


def test_the_default_stance_gains_do_not_act_on_the_stance_feet_velocity(plans):
    config, results, found = plans["contact-consistent"]
    assert config.feedback == "contact-consistent" and found["rh-ddp"].feedback == "contact-consistent"
    assert parse_config(CONFIG).feedback == "auto"  # the default
    for result in results.values():
        gains = contact_velocity_gains(config.problem, result.policy)
        assert len(gains["steps"]) == len(list(stance_nodes(config.problem))) > 0
        assert np.max(gains["on_contacts"]) < 1e-9 * max(1.0, np.max(gains["on_motion"]))
    _, solved, _ = plans["as-solved"]
    raw = contact_velocity_gains(config.problem, solved["rh-ddp"].policy)
    assert np.max(raw["on_contacts"]) > 1e-3  # the solver's own gains do act there


def test_only_the_contacts_part_changes_and_projecting_twice_changes_nothing(plans):
    """K_v (I − P): on every velocity the stance contacts allow (J's null space) the law is the solver's, on the
    contacts' own velocity it is zero; the references and the position gains are untouched."""
    from rh_ddp.legged.contact_feedback import contact_velocity_maps

    config, results, found = plans["as-solved"]
    assert found["rh-ddp"].feedback == "as-solved"
    problem = config.problem
    result = results["rh-ddp"]
    once = contact_consistent(problem, result)
    twice = contact_consistent(problem, once)
    np.testing.assert_allclose(twice.Ks, once.Ks, atol=1e-9 * np.max(np.abs(once.Ks)))
    np.testing.assert_array_equal(once.xs, result.xs)
    np.testing.assert_array_equal(once.us, result.us)
    nv = problem.state.nv
    model = problem.state.model
    stance = {k for k, _, _ in stance_nodes(problem)}
    for k in range(problem.horizon):
        K0, K1 = result.Ks[k], once.Ks[k]
        np.testing.assert_array_equal(K1[:, :nv], K0[:, :nv])
        if k not in stance:
            np.testing.assert_array_equal(K1, K0)
    for k, frames, kind in stance_nodes(problem):
        J_plus, N, _ = contact_velocity_maps(model, result.xs[k][:problem.state.nq], frames, kind)
        np.testing.assert_allclose(once.Ks[k][:, nv:] @ N, result.Ks[k][:, nv:] @ N, atol=1e-9)
        np.testing.assert_allclose(once.Ks[k][:, nv:] @ J_plus, 0.0, atol=1e-9)


def test_the_projected_result_reports_what_its_own_policy_does(plans):
    """The stored result's closed-loop fields are its stored policy's: every vertex's cost and rollout, the worst
    vertex and its cost, the constraint violation, evaluated again after the projection (they were the solver's
    policy's: the Solo12 landing's plan reported 5.97 at a vertex where its stored policy costs 10.9)."""
    from rh_ddp.constraints import AugmentedLagrangian
    from rh_ddp.rollout import evaluate

    config, results, _ = plans["as-solved"]
    for method, problem in (("rh-ddp", config.problem), ("hs-ddp", config.nominal_problem)):
        result = results[method]
        once = contact_consistent(problem, result)
        ev = evaluate(problem, once.policy, once.vertices)
        np.testing.assert_array_equal(once.vertex_costs, ev.costs)
        np.testing.assert_array_equal(once.vertex_xs, ev.xs)
        assert once.worst_vertex == int(np.argmax(ev.costs)) and once.worst_cost == ev.costs.max()
        expected = AugmentedLagrangian(problem).violation(ev.xs) if problem.constraints else 0.0
        assert once.constraint_violation == expected
    # the projection changed what the walker's stance law does, so the fields did change
    rh = results["rh-ddp"]
    assert not np.array_equal(contact_consistent(config.problem, rh).vertex_costs, rh.vertex_costs)


def test_auto_keeps_the_gains_that_verify_better_and_says_why(monkeypatch):
    """A short walker step (n = 10, 3 iterations): its disturbance scales the post-impact velocities with the stance
    foot on the ground, so the plan's own model moves the foot, and RH-DDP's gains on that motion are what hold it
    (without them its worst case is thousands of times higher): "auto" keeps them and says why, and the verification
    it reports is the stored policy's; "contact-consistent" would store the worse one. The minimax's tree policy is
    compressed by the most exact fit here (the rule before least_changed), whose gains act on that motion; the
    default compression's, nearest the worst leaf's own, do not, and both feedbacks then verify the same (the test
    after this one)."""
    from rh_ddp.solvers import epigraph

    from test_robust_model import most_exact_fit

    monkeypatch.setattr(epigraph, "least_changed", most_exact_fit)
    # the minimax alone (no nominal tie-break, which would solve each feedback's plan again): the same plan, three
    # feedbacks
    tiny = planar_walker_config(10, "[evaluation]\ngrid = 2\n[solver]\nmax_iter = 3\nnominal_tie_break = false\n")
    found = {}
    for feedback in ("auto", "contact-consistent", "as-solved"):
        config = parse_config(tiny.replace("[solver]\n", f'[solver]\nfeedback = "{feedback}"\n'))
        results = solve_config(config)
        found[feedback], _ = verify_and_refine(config, results, limits_of(config),
                                               config.problem.disturbance_set.grid(2))
    auto, consistent, solved = (found[f]["rh-ddp"] for f in ("auto", "contact-consistent", "as-solved"))
    assert consistent.worst_cost()["cost"] > 10 * solved.worst_cost()["cost"]
    assert auto.feedback.startswith("as-solved (the contact-consistent gains verified worse: worst cost"), auto.feedback
    assert auto.worst_cost()["cost"] == solved.worst_cost()["cost"]



def test_the_default_compression_keeps_gains_the_contact_projection_does_not_break():
    """The same short walker step with the default compression (of fits that tie, the gains nearest the worst leaf's
    own: rh_ddp.solvers.epigraph.least_changed): its stored gains do not act on the stance foot's motion, so taking
    their part on the contacts' velocity off changes nothing the verification sees (with the most exact fit the
    projection made the worst case thousands of times higher, the test before this one)."""
    tiny = planar_walker_config(10, "[evaluation]\ngrid = 2\n[solver]\nmax_iter = 3\nnominal_tie_break = false\n")
    found = {}
    for feedback in ("contact-consistent", "as-solved"):
        config = parse_config(tiny.replace("[solver]\n", f'[solver]\nfeedback = "{feedback}"\n'))
        found[feedback], _ = verify_and_refine(config, solve_config(config), limits_of(config),
                                               config.problem.disturbance_set.grid(2))
    consistent, solved = (found[f]["rh-ddp"].worst_cost()["cost"] for f in ("contact-consistent", "as-solved"))
    assert np.isfinite(solved) and consistent == pytest.approx(solved, rel=1e-6)

def test_an_unknown_feedback_is_one_sentence_naming_the_key():
    from rh_ddp.errors import RhDdpError

    with pytest.raises(RhDdpError, match=r"\[solver\] feedback"):
        parse_config(CONFIG.replace("[solver]\n", '[solver]\nfeedback = "stiff"\n'))


def test_the_feedback_choice_names_the_limits_the_projected_gains_break_where_the_solvers_hold():
    """"auto" keeps the solver's gains when the projected ones break a limit they hold; its reason names which, with
    both worst values (a limit that holds under both, or that both break, is not named)."""
    from rh_ddp.closed_loop_limits import Limit
    from rh_ddp.plan import broken_anew
    from rh_ddp.verify import Verification

    def limit(name, label, bound, upper):
        return Limit(name, label, bound, upper, 1e-3, "test", lambda r: None)

    limits = [limit("max_friction_ratio", "friction", 1.0, True), limit("min_normal_force", "normal force", 0.0, False),
              limit("max_torque_ratio", "torque", 1.0, True)]
    ds = np.zeros((2, 1))

    def found(friction, normal, torque):
        return Verification(limits, ds, np.ones(2), values={"max_friction_ratio": np.array([0.5, friction]),
                                                            "min_normal_force": np.array([3.0, normal]),
                                                            "max_torque_ratio": np.array([0.2, torque])},
                            steps={n: np.zeros(2, dtype=int) for n in ("max_friction_ratio", "min_normal_force",
                                                                        "max_torque_ratio")})

    projected, solved = found(1.54, -0.5, 0.9), found(0.97, -0.5, 0.8)
    assert broken_anew(projected, solved) == ["friction 1.54 against 0.97"]
    assert broken_anew(solved, projected) == []
    assert broken_anew(found(1.54, -0.5, 0.9), found(1.03, -0.5, 0.8)) == []  # both break it
    assert broken_anew(found(0.9, 1.0, 1.2), found(0.8, 2.0, 0.7)) == ["torque 1.2 against 0.7"]


def test_auto_keeps_the_projected_gains_within_ten_percent_and_no_limit_newly_broken():
    """projection_kept's rule at its edges: up to FEEDBACK_COST_TOLERANCE higher in the worst case, no more falls,
    no limit broken that the solver's gains hold; the solver's gains otherwise."""
    from rh_ddp.closed_loop_limits import Limit
    from rh_ddp.plan import FEEDBACK_COST_TOLERANCE, projection_kept
    from rh_ddp.verify import Verification

    limits = [Limit("max_torque_ratio", "torque", 1.0, True, 1e-3, "test", lambda r: None)]
    ds = np.zeros((2, 1))

    def found(worst, torque=0.5, falls=(False, False)):
        return Verification(limits, ds, np.array([1.0, worst]), values={"max_torque_ratio": np.array([0.2, torque])},
                            steps={"max_torque_ratio": np.zeros(2, dtype=int)}, fell=np.array(falls))

    solved = found(10.0)
    assert projection_kept(found(10.0 * (1 + FEEDBACK_COST_TOLERANCE) - 1e-9), solved)
    assert not projection_kept(found(10.0 * (1 + FEEDBACK_COST_TOLERANCE) + 1e-9), solved)
    assert projection_kept(found(3.0), solved)
    assert not projection_kept(found(3.0, torque=1.2), found(10.0, torque=0.9))  # broken where the solver's hold
    assert projection_kept(found(3.0, torque=1.2), found(10.0, torque=1.1))      # both break it: the cost decides
    assert projection_kept(found(3.0, torque=0.9), found(10.0, torque=0.5))      # closer, still held
    assert not projection_kept(found(3.0, falls=(False, True)), solved)
