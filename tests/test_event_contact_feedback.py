"""The events layer's contact-consistent feedback (rh_ddp.events.contact_feedback): every gain's velocity part
projected off the held feet's velocity, on the trunk of a step (its stance pair held before the touchdown) and on
every branch (all four feet), nothing on a landing's free-flight trunk; the velocities the contacts allow keep the
solver's gains; and solve_grounds returns the projected policy."""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

pytest.importorskip("example_robot_data")

from rh_ddp.config import load_config  # noqa: E402
from rh_ddp.events.contact_feedback import contact_consistent, held_contacts  # noqa: E402
from rh_ddp.events.legged_landing import landing_from_config  # noqa: E402
from rh_ddp.events.policy import BranchedEventPolicy, FeedbackLaw  # noqa: E402
from rh_ddp.legged.contact_feedback import contact_jacobian  # noqa: E402

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(scope="module", params=["zoo/solo12_trot.toml", "solo12_landing.toml"])
def landing(request):
    return request.param, landing_from_config(load_config(EXAMPLES / request.param), post_steps=3)


def _random_policy(L, rng, grounds=2):
    p = L.problem
    nx, nu = p.nx, p.nu

    def law(n):
        xs = np.tile(p.x0, (n, 1))
        xs[:, :nx // 2] += rng.normal(scale=0.05, size=(n, nx // 2))  # other configurations than x0's
        return FeedbackLaw(xs, rng.normal(size=(n, nu)), rng.normal(size=(n, nu, nx)))

    return BranchedEventPolicy(L.ground + np.linspace(-0.01, 0.01, grounds), law(p.pre_steps),
                               [law(p.post_steps) for _ in range(grounds)])


def _check_projected(model, before: FeedbackLaw, after: FeedbackLaw, frames, kind):
    nv = model.nv
    data = model.createData()
    for k in range(before.steps):
        np.testing.assert_array_equal(after.Ks[k][:, :nv], before.Ks[k][:, :nv])  # positions untouched
        q = before.xs[k][:nv]
        J = contact_jacobian(model, data, q, frames, kind)
        M = pin.crba(model, model.createData(), q)
        M = np.triu(M) + np.triu(M, 1).T
        # a velocity that moves the held feet at the rate r with least kinetic energy: the projected law ignores it
        MiJt = np.linalg.solve(M, J.T)
        least_energy = MiJt @ np.linalg.solve(J @ MiJt, np.ones(J.shape[0]))
        assert np.abs(after.Ks[k][:, nv:] @ least_energy).max() < 1e-9 * max(1.0, np.abs(before.Ks[k]).max())
        # a velocity the contacts allow (J v = 0): the solver's gains
        _, _, Vt = np.linalg.svd(J)
        allowed = Vt[J.shape[0]:].T @ np.linspace(1.0, 2.0, nv - J.shape[0])
        np.testing.assert_allclose(after.Ks[k][:, nv:] @ allowed, before.Ks[k][:, nv:] @ allowed, rtol=1e-9,
                                   atol=1e-9 * np.abs(before.Ks[k]).max())


def test_the_trunk_of_a_step_and_every_branch_ignore_the_held_feet_velocity(landing):
    name, L = landing
    p = L.problem
    policy = _random_policy(L, np.random.default_rng(3))
    given = [law.Ks.copy() for law in [policy.pre] + policy.posts]
    out = contact_consistent(p, policy)
    for law, Ks in zip([policy.pre] + policy.posts, given):  # a new policy: the one given is left as it was
        np.testing.assert_array_equal(law.Ks, Ks)
    model = p.foot.model
    held, kind = held_contacts(p.flight)
    if name.startswith("zoo/solo12_trot"):
        assert held == ["FR_FOOT", "HL_FOOT"]
        _check_projected(model, policy.pre, out.pre, held, kind)
    else:
        assert held == []  # a landing's trunk is free flight: nothing held, nothing projected
        np.testing.assert_array_equal(out.pre.Ks, policy.pre.Ks)
    frames, kind = held_contacts(p.stance)
    assert len(frames) == 4
    for a, b in zip(policy.posts, out.posts):
        _check_projected(model, a, b, frames, kind)
        np.testing.assert_array_equal(b.us, a.us)
        np.testing.assert_array_equal(b.xs, a.xs)
    again = contact_consistent(p, out)  # a projection: twice is once
    for a, b in zip([out.pre] + out.posts, [again.pre] + again.posts):
        np.testing.assert_allclose(b.Ks, a.Ks, rtol=0, atol=1e-9 * np.abs(a.Ks).max())


def test_solve_grounds_returns_the_contact_consistent_policy():
    from rh_ddp.events.solo12_terrain import pd_warm_start, solve_grounds
    L = landing_from_config(load_config(EXAMPLES / "zoo" / "solo12_trot.toml"), post_steps=3)
    result = solve_grounds(L, [-0.005, 0.005], pd_warm_start(L, 2), 2)
    projected = contact_consistent(L.problem, result.policy)
    for a, b in zip([result.policy.pre] + result.policy.posts, [projected.pre] + projected.posts):
        np.testing.assert_allclose(b.Ks, a.Ks, rtol=0, atol=1e-9 * max(1.0, np.abs(a.Ks).max()))
    assert np.abs(result.policy.posts[0].Ks).max() > 1.0  # gains there to project
