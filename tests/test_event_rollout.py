"""The event-triggered closed-loop rollout of one scenario (rh_ddp.events.rollout): the flight law until the guard
fires, early or late, then the stance law from the touchdown; its cost's exact gradient (eq. (T8) of
docs/design-terrain.md) in every policy parameter and x0 against central differences through the whole rollout,
including a perturbation that moves the touchdown fraction τ but not its period."""

import numpy as np
import pytest

from rh_ddp.events.hopper import GRAVITY, hopper_landing
from rh_ddp.events.policy import EventPolicy, FeedbackLaw
from rh_ddp.events.rollout import continued_rollout, event_rollout, policy_gradient, rollout_gradient

BLOCKS = ("pre_us", "pre_Ks", "pre_xs", "post_us", "post_Ks", "post_xs")


def landing_policy(problem, seed=0):
    """A closed-loop policy with nonzero gains everywhere: a light leg-length feedback in flight about a drifting
    reference, a PD landing law in stance."""
    rng = np.random.default_rng(seed)
    N, M = problem.pre_steps, problem.post_steps
    pre_xs = problem.x0 + 0.01 * rng.standard_normal((N, 4))
    pre_Ks = np.tile([[-20.0, 20.0, -1.0, 1.0]], (N, 1, 1)) + 0.5 * rng.standard_normal((N, 1, 4))
    pre_us = 0.3 * rng.standard_normal((N, 1))
    post_xs = np.tile([0.25, 0.0, 0.0, 0.0], (M, 1)) + 0.01 * rng.standard_normal((M, 4))
    post_Ks = np.tile([[-300.0, 300.0, -30.0, 0.0]], (M, 1, 1)) + rng.standard_normal((M, 1, 4))
    post_us = GRAVITY + 0.3 * rng.standard_normal((M, 1))
    return EventPolicy(FeedbackLaw(pre_xs, pre_us, pre_Ks), FeedbackLaw(post_xs, post_us, post_Ks))


def perturbed(policy, block, direction, eps):
    laws = {"pre": policy.pre, "post": policy.post}
    phase, name = block.split("_")
    law = laws[phase]
    new = FeedbackLaw(law.xs.copy(), law.us.copy(), law.Ks.copy())
    setattr(new, name, getattr(new, name) + eps * direction)
    laws[phase] = new
    return EventPolicy(laws["pre"], laws["post"])


@pytest.mark.parametrize("ground", [-0.02, 0.0, 0.013])
def test_cost_gradient_matches_central_differences_through_the_touchdown(ground):
    problem = hopper_landing()
    policy = landing_policy(problem)
    roll, grad = rollout_gradient(problem, policy, ground)
    rng = np.random.default_rng(1)
    eps = 1e-7
    for block in BLOCKS:
        analytic_full = getattr(grad, block)
        for _ in range(2):
            direction = rng.standard_normal(analytic_full.shape)
            plus = event_rollout(problem, perturbed(policy, block, direction, eps), ground)
            minus = event_rollout(problem, perturbed(policy, block, direction, -eps), ground)
            assert plus.touchdown_index == minus.touchdown_index == roll.touchdown_index
            fd = (plus.cost - minus.cost) / (2 * eps)
            analytic = float(np.sum(analytic_full * direction))
            assert analytic == pytest.approx(fd, rel=1e-5, abs=1e-6 * (1 + abs(fd))), block
    for i in range(4):
        e = np.zeros(4)
        e[i] = eps
        fd = (event_rollout(problem, policy, ground, problem.x0 + e).cost
              - event_rollout(problem, policy, ground, problem.x0 - e).cost) / (2 * eps)
        assert grad.x0[i] == pytest.approx(fd, rel=1e-5, abs=1e-6 * (1 + abs(fd)))


def test_gradient_is_exact_where_a_perturbation_moves_tau_but_not_the_period(monkeypatch):
    """Lowering the start by 3 mm moves the touchdown fraction a lot but keeps its period: the cost along that
    path is smooth and the gradient predicts it (a fixed-τ derivative would not)."""
    problem = hopper_landing()
    policy = landing_policy(problem, seed=3)
    ground = 0.0
    roll, grad = rollout_gradient(problem, policy, ground)
    direction = np.array([-1.0, -1.0, 0.0, 0.0])  # the whole robot lower
    s = 3e-3
    moved = event_rollout(problem, policy, ground, problem.x0 + s * direction)
    assert moved.touchdown_index == roll.touchdown_index
    assert abs(moved.touchdown.tau - roll.touchdown.tau) > 0.05
    # along the path, central differences at a few points against the analytic directional derivative
    for t in (0.0, 0.5 * s, s):
        x0 = problem.x0 + t * direction
        r, g = rollout_gradient(problem, policy, ground, x0)
        fd = (event_rollout(problem, policy, ground, x0 + 1e-7 * direction).cost
              - event_rollout(problem, policy, ground, x0 - 1e-7 * direction).cost) / 2e-7
        assert r.touchdown_index == roll.touchdown_index
        assert float(g.x0 @ direction) == pytest.approx(fd, rel=1e-5)
    # the fixed-τ derivative (τ's gradients dropped from eq. (T5)) is visibly wrong along the same path
    import rh_ddp.events.touchdown as touchdown
    monkeypatch.setattr(touchdown, "touchdown_fraction_gradients", lambda g_x, jac, dt: (0 * g_x, np.zeros(1)))
    _, fixed_tau = rollout_gradient(problem, policy, ground)
    fd = (event_rollout(problem, policy, ground, problem.x0 + 1e-7 * direction).cost
          - event_rollout(problem, policy, ground, problem.x0 - 1e-7 * direction).cost) / 2e-7
    assert abs(float(fixed_tau.x0 @ direction) - fd) > 1e-2 * abs(fd)


def test_touchdown_is_detected_early_or_late_and_the_stance_law_starts_there():
    problem = hopper_landing()
    policy = landing_policy(problem)
    high, low = event_rollout(problem, policy, 0.02), event_rollout(problem, policy, -0.02)
    assert high.touchdown_index < low.touchdown_index
    for roll in (high, low):
        k = roll.touchdown_index
        for i in range(k + 1):
            assert np.allclose(roll.us_pre[i], policy.pre.control(i, roll.xs_pre[i]))
        # the flight periods before k end above the ground, the touchdown period's flight step below it
        assert all(problem.guard(roll.ground).value(x) > 0 for x in roll.xs_pre)
        assert problem.guard(roll.ground).value(problem.flight_step(roll.xs_pre[k], roll.us_pre[k])) <= 0
        assert np.allclose(roll.us_post[0], policy.post.control(0, roll.touchdown.x_plus))
        assert roll.xs_post[-1][1] == pytest.approx(roll.ground, abs=1e-12)  # the foot stays on its ground


def test_no_touchdown_within_the_flight_law_is_an_infinite_cost():
    problem = hopper_landing(pre_steps=5)
    policy = landing_policy(hopper_landing())
    policy = EventPolicy(FeedbackLaw(policy.pre.xs[:5], policy.pre.us[:5], policy.pre.Ks[:5]), policy.post)
    roll = event_rollout(problem, policy, -0.02)
    assert roll.touchdown_index is None and roll.cost == np.inf and roll.touchdown is None
    # the flight it made, one state a control (x_0 … x_4 under u_0 … u_4), and no stance
    nx, nu = problem.nx, problem.nu
    assert roll.xs_pre.shape == (5, nx) and roll.us_pre.shape == (5, nu) and roll.clamped_pre.shape == (5, nu)
    assert np.array_equal(roll.xs_pre[0], problem.x0)
    x = problem.x0
    for k in range(4):
        x = problem.flight_step(x, roll.us_pre[k])
        assert np.array_equal(roll.xs_pre[k + 1], x)
    assert roll.xs_post.shape == (0, nx) and roll.us_post.shape == (0, nu) and roll.clamped_post.shape == (0, nu)
    with pytest.raises(ValueError, match="does not reach the ground"):
        rollout_gradient(problem, policy, -0.02)


def test_cost_is_continuous_where_the_touchdown_moves_to_the_next_period():
    """Switching at the contact, with the touchdown period costed for its fraction τ, makes the cost continuous in
    the ground height where the touchdown crosses a period boundary (τ → 1 in one period, τ → 0 in the next)."""
    problem = hopper_landing()
    policy = landing_policy(problem)
    lo, hi = -0.02, 0.02
    k_lo = event_rollout(problem, policy, lo).touchdown_index
    assert event_rollout(problem, policy, hi).touchdown_index < k_lo
    for _ in range(60):  # bisect the ground height where the touchdown period changes
        mid = 0.5 * (lo + hi)
        if event_rollout(problem, policy, mid).touchdown_index == k_lo:
            lo = mid
        else:
            hi = mid
    late, early = event_rollout(problem, policy, lo), event_rollout(problem, policy, hi)
    assert late.touchdown_index == early.touchdown_index + 1
    assert late.touchdown.tau < 1e-6 and early.touchdown.tau > 1 - 1e-6
    assert late.cost == pytest.approx(early.cost, rel=1e-8)
    assert np.allclose(late.xs_post[-1], early.xs_post[-1], atol=1e-8)


def test_an_initial_error_grows_as_the_rollouts_of_the_perturbed_starts_say():
    """rh_ddp.events.rollout.perturbation_growth on the hopper: one seeded direction's factor is the ratio of the
    event-triggered rollouts' own pre-impact and final states, recomputed here; the same call gives the same
    numbers; an error big enough to move the touchdown to another period is +inf (its states differ by a period's
    motion), and a policy that never touches down has no factors."""
    from rh_ddp.events.rollout import perturbation_growth
    from rh_ddp.rollout import PERTURBATION_SEED

    problem = hopper_landing()
    policy = landing_policy(problem)
    growth = perturbation_growth(problem, policy, 0.0, directions=1)
    delta = np.random.default_rng(PERTURBATION_SEED).standard_normal(problem.nx)
    delta *= 1e-6 / np.linalg.norm(delta)
    base, moved = event_rollout(problem, policy, 0.0), event_rollout(problem, policy, 0.0, x0=problem.x0 + delta)
    assert moved.touchdown_index == base.touchdown_index
    assert growth["at_first_touchdown"] == pytest.approx(
        np.linalg.norm(moved.touchdown.x_minus - base.touchdown.x_minus) / 1e-6, rel=1e-9)
    assert growth["at_end"] == pytest.approx(np.linalg.norm(moved.xs_post[-1] - base.xs_post[-1]) / 1e-6, rel=1e-9)
    assert 0 < growth["at_first_touchdown"] < np.inf and growth["size"] == 1e-6 and growth["directions"] == 1
    assert perturbation_growth(problem, policy, 0.0) == perturbation_growth(problem, policy, 0.0)
    far = perturbation_growth(problem, policy, 0.0, size=0.05)  # 5 cm: another touchdown period
    assert far["at_first_touchdown"] == np.inf and far["at_end"] == np.inf
    short = hopper_landing(pre_steps=5)
    cut = EventPolicy(FeedbackLaw(policy.pre.xs[:5], policy.pre.us[:5], policy.pre.Ks[:5]), policy.post)
    assert perturbation_growth(short, cut, -0.02)["at_first_touchdown"] is None


def _boundary_ground(problem, policy, lo=-0.02, hi=0.02):
    """The ground height, bisected, where the policy's touchdown moves from one period to the previous one."""
    k_lo = event_rollout(problem, policy, lo).touchdown_index
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if event_rollout(problem, policy, mid).touchdown_index == k_lo:
            lo = mid
        else:
            hi = mid
    return lo, hi


def test_a_cost_piece_continued_past_a_period_boundary_meets_the_cost_there():
    """Eq. (T17) of rh_ddp.solvers.event_tree: the rollout with its touchdown held in a neighbouring period (τ
    continued past that period's end) is, on the boundary, the same contact at the same cost; held in its own period
    it is the event-triggered rollout itself; and off the boundary it is a smooth continuation, not the cost."""
    problem = hopper_landing()
    policy = landing_policy(problem)
    lo, hi = _boundary_ground(problem, policy)
    late, early = event_rollout(problem, policy, lo), event_rollout(problem, policy, hi)
    k = late.touchdown_index
    back = continued_rollout(problem, policy, lo, k - 1, 1.0)   # the late contact held one period earlier
    on = continued_rollout(problem, policy, hi, k, 0.0)          # the early contact held one period later
    assert back.touchdown_index == k - 1 and 1.0 <= back.touchdown.tau < 1.0 + 1e-6
    assert on.touchdown_index == k and -1e-6 < on.touchdown.tau <= 0.0
    for piece, roll in ((back, late), (on, early)):
        assert piece.cost == pytest.approx(roll.cost, rel=1e-8)
        assert np.allclose(piece.touchdown.x_minus, roll.touchdown.x_minus, atol=1e-8)
    same = continued_rollout(problem, policy, 0.0, event_rollout(problem, policy, 0.0).touchdown_index, 0.5)
    real = event_rollout(problem, policy, 0.0)
    assert same.cost == pytest.approx(real.cost, rel=1e-12)
    assert same.touchdown.tau == pytest.approx(real.touchdown.tau, abs=1e-13)
    with pytest.raises(ValueError, match="not a flight period"):
        continued_rollout(problem, policy, 0.0, problem.pre_steps, 0.0)


@pytest.mark.parametrize("side", [+1, -1])
def test_the_gradient_of_a_continued_cost_piece_matches_central_differences(side):
    """policy_gradient (T8) along a continued rollout, its touchdown a few hundredths of a period past the end of
    the period it is held in (from the boundary's other side), against central differences of that piece."""
    problem = hopper_landing()
    policy = landing_policy(problem)
    lo, hi = _boundary_ground(problem, policy)
    # a ground whose real touchdown is 2.5 % of a period from the boundary (a lower ground: later), held across it
    ground = lo - 0.0006 if side < 0 else hi + 0.0006
    real = event_rollout(problem, policy, ground)
    period, tau0 = (real.touchdown_index + 1, 0.0) if side > 0 else (real.touchdown_index - 1, 1.0)
    piece = continued_rollout(problem, policy, ground, period, tau0)
    assert (piece.touchdown.tau < 0.0) if side > 0 else (piece.touchdown.tau > 1.0)
    grad = policy_gradient(problem, policy, piece)
    rng = np.random.default_rng(2)
    eps = 1e-7
    for block in BLOCKS:
        direction = rng.standard_normal(getattr(grad, block).shape)
        plus = continued_rollout(problem, perturbed(policy, block, direction, eps), ground, period, tau0)
        minus = continued_rollout(problem, perturbed(policy, block, direction, -eps), ground, period, tau0)
        fd = (plus.cost - minus.cost) / (2 * eps)
        analytic = float(np.sum(getattr(grad, block) * direction))
        assert analytic == pytest.approx(fd, rel=1e-5, abs=1e-6 * (1 + abs(fd))), block
