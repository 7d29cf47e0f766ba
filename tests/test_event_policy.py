"""The branched event-triggered policy (rh_ddp.events.policy.BranchedEventPolicy): on a planned ground its own
stance law, between two planned grounds the linear interpolation of theirs, beyond the planned range the nearest;
malformed input refused in one sentence."""

import numpy as np
import pytest

from rh_ddp.events.policy import BranchedEventPolicy, FeedbackLaw


def law(value, steps=3, nx=4, nu=1):
    return FeedbackLaw(np.full((steps, nx), value), np.full((steps, nu), 2 * value), np.full((steps, nu, nx), -value))


def test_stance_law_by_the_measured_ground():
    trunk = law(0.0)
    policy = BranchedEventPolicy([-0.02, 0.0, 0.02], trunk, [law(1.0), law(2.0), law(4.0)])
    for ground, value in ((-0.02, 1.0), (-0.01, 1.5), (0.0, 2.0), (0.005, 2.5), (0.02, 4.0), (-0.5, 1.0), (0.5, 4.0)):
        post = policy.post_law(ground)
        assert np.allclose(post.xs, value) and np.allclose(post.us, 2 * value) and np.allclose(post.Ks, -value)
    assert policy.scenario(2).post is policy.posts[2] and policy.scenario(2).pre is trunk


def test_malformed_policies_are_refused():
    with pytest.raises(ValueError, match="one stance law per ground"):
        BranchedEventPolicy([0.0, 0.01], law(0.0), [law(1.0)])
    with pytest.raises(ValueError, match="strictly increasing"):
        BranchedEventPolicy([0.01, 0.0], law(0.0), [law(1.0), law(2.0)])
    with pytest.raises(ValueError, match="do not agree"):
        FeedbackLaw(np.zeros((3, 4)), np.zeros((2, 1)), np.zeros((3, 1, 4)))
