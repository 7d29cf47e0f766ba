"""An event-triggered plan of rh_ddp.events executed in MuJoCo (rh_ddp.sim.event_policy): the chart mapping, the
flight and the first stance periods against the plan's own event-triggered rollout, the switch at MuJoCo's detected
contact with the post-impact law indexed from there, a wrong joint map refused, and the entry point's bad input."""

import dataclasses

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from rh_ddp.config import load_config  # noqa: E402
from rh_ddp.events.legged_landing import landing_from_config  # noqa: E402
from rh_ddp.events.policy import BranchedEventPolicy, FeedbackLaw  # noqa: E402
from rh_ddp.events.rollout import event_rollout  # noqa: E402
from rh_ddp.sim.event_policy import EventPolicyRunner, EventSimRun, run_cost, sim_to_model_gap  # noqa: E402
from rh_ddp.sim.model import SimModelError  # noqa: E402
from rh_ddp.sim.replay import sim_model_of  # noqa: E402
from rh_ddp.sim.run import SimRun  # noqa: E402

#: MuJoCo (0.5 ms steps) against the plan's 10 ms semi-implicit steps through the zero-torque flight: the plan's
#: integrator's own error (measured 5.6e-3 in the chart state's norm), as tests/test_sim_run.py's FLIGHT_TOL.
FLIGHT_TOL = 1e-2
#: Over the first five stance periods after each one's own contact, with the same stance controls: the base
#: position (m) and orientation (rad) and the joints (rad). MuJoCo's soft ground (20 ms time constant) stops the feet
#: over several milliseconds where the plan's rigid plastic impact stops them at once, so the legs flex further (the
#: joints part by up to 0.07 rad) while the base follows within 3 mm and 7 mrad.
BASE_POSITION_TOL, BASE_ANGLE_TOL, JOINT_TOL = 5e-3, 1.5e-2, 0.1
FIRST_STANCE_PERIODS = 5


@pytest.fixture(scope="module")
def solo():
    config = load_config("examples/solo12_landing.toml")
    landing = landing_from_config(config)
    sim = sim_model_of(config, config.problem)
    return config, landing, sim


def _pd_policy(landing) -> BranchedEventPolicy:
    pre, post = landing.pd_laws()
    return BranchedEventPolicy(np.array([landing.ground]), pre, [post])


def _feed_forward_policy(landing) -> BranchedEventPolicy:
    """A cheap plan: the PD warm start's own event-triggered controls on the nominal ground, replayed without
    feedback (zero torque in flight, then the stance torques the PD law gave in the plan's model)."""
    pd = _pd_policy(landing)
    # the PD law's own torques, unclamped (the landing's problem now projects every rollout onto its torque box;
    # the replays below clip them as the motors do)
    roll = event_rollout(landing.problem.with_control_bounds(None), pd, landing.ground)
    return BranchedEventPolicy(pd.grounds, pd.pre, [FeedbackLaw.open_loop(roll.us_post, landing.problem.nx)])


def test_the_chart_round_trips_against_the_events_layers_state(solo):
    config, landing, sim = solo
    runner = EventPolicyRunner(sim, landing, _pd_policy(landing))
    p = landing.problem
    rng = np.random.default_rng(3)
    data = mujoco.MjData(sim.mj_model)
    sensors = runner.sensors
    for x in [p.x0] + [p.x0 + np.concatenate([0.3 * rng.standard_normal(p.nx // 2), rng.standard_normal(p.nx // 2)])
                       for _ in range(4)]:
        runner.place(data, x)
        np.testing.assert_allclose(runner.measure(data), x, atol=1e-12)
        # the feet MuJoCo's sensors see are where the events layer's guard puts them
        z = data.sensordata[sensors.position[:, 2]]
        np.testing.assert_allclose(np.sort(z), np.sort(p.foot.heights(x)), atol=1e-12)
        assert abs(runner.impacting_heights(data.sensordata, 0).min() - p.foot.value(x)) < 1e-12
    assert runner.check_chart(samples=4, seed=1) < 1e-10


@pytest.mark.parametrize("pair", [("FL_KFE", "HR_KFE"), ("FL_HFE", "FR_HFE")])
def test_a_wrong_joint_map_is_caught(solo, pair):
    config, landing, sim = solo
    wrong = dataclasses.replace(sim, joint_map=sim.joint_map.swapped(*pair))
    with pytest.raises(SimModelError, match="joint map or the chart is wrong"):
        EventPolicyRunner(wrong, landing, _pd_policy(landing))


def test_the_cost_and_the_gap_are_the_plans_own_on_the_plans_rollout(solo):
    """run_cost is eq. (T7) as event_rollout computes it, and the gap of a rollout to itself is zero: a run made
    of the plan's own rollout costs what the plan says."""
    config, landing, sim = solo
    p, policy = landing.problem, _pd_policy(landing)
    for h in (-0.015, 0.0, 0.02):
        roll = event_rollout(p, policy, landing.ground + h)
        step = roll.touchdown
        same = EventSimRun(landing.ground + h, roll.xs_pre, roll.us_pre, roll.touchdown_index, step.tau, step.x_minus,
                           landing.ground + h, roll.xs_post, roll.us_post, np.vstack([roll.us_pre, roll.us_post]),
                           SimRun(np.zeros((0, 1)), np.zeros((0, 1)), np.zeros((0, 1))))
        assert run_cost(p, same) == pytest.approx(roll.cost, rel=1e-12)
        assert run_cost(p, same, plan_impact=True) == pytest.approx(roll.cost, rel=1e-12)
        gap = sim_to_model_gap(same, roll)
        assert gap.flight == gap.stance == gap.stance_after == 0.0


def test_flight_and_first_stance_periods_follow_the_plans_rollout_at_zero_offset(solo):
    config, landing, sim = solo
    p, policy = landing.problem, _feed_forward_policy(landing)
    run = EventPolicyRunner(sim, landing, policy).run(0.0)
    roll = event_rollout(p, policy, landing.ground, u_limit=landing.torque_limit)
    gap = sim_to_model_gap(run, roll)
    assert gap.flight < FLIGHT_TOL
    # the plan's semi-implicit flight falls g dt^2 k / 2 further than the exact one by period k (6 mm by 12): its
    # feet reach the ground about half a period before MuJoCo's
    assert 0.0 < run.touchdown_time - roll.touchdown_time < 1.0
    nb = 6
    for j in range(FIRST_STANCE_PERIODS + 1):
        d = run.xs_post[j, :p.nx // 2] - roll.xs_post[j, :p.nx // 2]
        assert np.abs(d[:3]).max() < BASE_POSITION_TOL
        assert np.abs(d[3:nb]).max() < BASE_ANGLE_TOL
        assert np.abs(d[nb:]).max() < JOINT_TOL


def _check_switch_at_the_contact(sim, landing, policy, run):
    """The switch happened at MuJoCo's contact: its time is the detected sub-step's (not a period boundary), the
    ground was measured there, and the stance law applied from there is the post law of that measured ground from
    its index 0, one control a period counted from the contact."""
    p = landing.problem
    k, tau = run.touchdown_index, run.touchdown_fraction
    assert 0.0 < tau <= 1.0
    assert run.measures.touchdown_times[0] == pytest.approx((k + tau) * p.dt, abs=1e-12)
    # measured within the foot's travel over one sub-step (twice its speed at the contact, as it decelerates)
    travel = 2.0 * run.measures.touchdown_speed * sim.dt / sim.substeps
    assert -travel <= run.measured_ground - run.ground <= 1e-9
    post = policy.post_law(run.measured_ground)
    flight = len(run.xs_pre)
    assert len(run.us_post) >= 1
    for j in range(min(3, len(run.us_post))):  # (a run that diverged stops early)
        np.testing.assert_allclose(run.us_commanded[flight + j], post.control(j, run.xs_post[j]), atol=1e-12)
    # y_0 is MuJoCo's state at the contact: its lowest foot at the ground (within two sub-steps' travel)
    assert abs(p.foot.value(run.xs_post[0]) - run.ground) < 2.0 * travel


def test_the_switch_comes_at_the_detected_contact_earlier_on_raised_ground(solo):
    config, landing, sim = solo
    policy = _feed_forward_policy(landing)
    runner = EventPolicyRunner(sim, landing, policy)
    nominal, raised = runner.run(0.0), runner.run(0.02)
    assert raised.touchdown_time < nominal.touchdown_time - 1.0  # 2 cm higher: more than a period earlier
    for run in (nominal, raised):
        _check_switch_at_the_contact(sim, landing, policy, run)
        assert 0.0 < run.touchdown_fraction < 1.0  # inside a control period, not at its end
    # the stance periods restart at the contact: both runs hold exactly N+ stance periods after their own
    assert len(raised.us_post) == len(nominal.us_post) == landing.problem.post_steps


def test_a_branched_policy_switches_to_the_law_of_the_measured_ground(solo):
    """Two branches planned for -2 and +2 cm with different feed-forwards: a run on +1 cm follows their
    interpolation at the ground it measured."""
    config, landing, sim = solo
    p = landing.problem
    ff = _feed_forward_policy(landing)
    low, high = ff.posts[0], FeedbackLaw(ff.posts[0].xs, 1.1 * ff.posts[0].us, ff.posts[0].Ks)
    policy = BranchedEventPolicy(landing.ground + np.array([-0.02, 0.02]), ff.pre, [low, high])
    run = EventPolicyRunner(sim, landing, policy).run(0.01)
    _check_switch_at_the_contact(sim, landing, policy, run)
    t = (run.measured_ground - (landing.ground - 0.02)) / 0.04
    assert 0.7 < t < 0.75
    np.testing.assert_allclose(run.us_commanded[len(run.xs_pre)], (1 + 0.1 * t) * low.us[0], atol=1e-12)
    assert p.post_steps == len(run.us_post)


@pytest.mark.slow
def test_the_nominal_plan_switches_at_the_detected_contact_on_raised_and_lowered_ground(solo):
    """The comb-tree solver's nominal Solo12 plan (its touchdown planned in period 11): on ground 2 cm higher MuJoCo's
    contact, and the switch, come before the planned period, on 2 cm lower after it."""
    from rh_ddp.events.solo12_terrain import pd_warm_start, solve_grounds

    config, landing, sim = solo
    result = solve_grounds(landing, [0.0], pd_warm_start(landing), 100)
    policy = result.policy
    planned = result.touchdown_indices[0] + result.touchdown_fractions[0]
    runner = EventPolicyRunner(sim, landing, policy)
    raised, lowered = runner.run(0.02), runner.run(-0.02)
    assert raised.touchdown_time < planned < lowered.touchdown_time
    for run in (raised, lowered):
        _check_switch_at_the_contact(sim, landing, policy, run)


@pytest.mark.parametrize("args, words", [(["--offset", "0.2"], "--offset"), (["--planned", "1"], "--planned"),
                                         (["--evaluate", "0"], "--evaluate"),
                                         (["--level-feet-weight", "-1"], "--level-feet-weight"),
                                         (["--config", "no/such.toml"], "no/such.toml")])
def test_the_entry_point_refuses_bad_input_in_one_sentence(args, words, capsys):
    from rh_ddp.events.mujoco_replay import main

    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and "Traceback" not in err and len(err.splitlines()) == 1


def test_the_entry_point_prints_one_json_object_with_every_offset(capsys):
    import json

    from rh_ddp.events.mujoco_replay import main

    assert main(["--planned", "2", "--evaluate", "3", "--max-iter", "1", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["offsets"] == pytest.approx([-0.02, 0.0, 0.02])
    # the two event-triggered plans, then the config's own fixed-step plans run by contact (rh_ddp.events.fixed_step)
    assert list(report["plans"]) == ["nominal", "RH-terrain (2 grounds)", "HS-DDP, fixed step",
                                     "RH-DDP, fixed step (the config's velocity D)"]
    for name, block in report["plans"].items():
        rows, summary = block["rows"], block["summary"]
        assert [r["offset"] for r in rows] == pytest.approx(report["offsets"])
        assert summary["falls"] == sum(r["fell"] for r in rows)
        if block["solve"].get("fixed_step"):  # solved with the config's own options
            assert block["solve"]["status"] == "converged"
        else:  # one iteration in each of the two solves, without the contact-force limits and then with them
            assert block["solve"]["status"] == "max-iterations" and block["solve"]["iterations"] == 2
        assert all(r["touchdown_time"] is not None for r in rows)


def test_a_wrong_motor_map_is_caught(solo):
    """Two motors exchanged: the feet are where they should be, the torques are not."""
    config, landing, sim = solo
    dofs = np.array(sim.actuator_dofs, copy=True)
    dofs[[0, 4]] = dofs[[4, 0]]
    with pytest.raises(SimModelError, match="motors' map or the model is wrong"):
        EventPolicyRunner(dataclasses.replace(sim, actuator_dofs=dofs), landing, _pd_policy(landing))
