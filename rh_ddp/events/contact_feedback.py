r"""Event-triggered legged policies whose feedback does not act on motions the plan's contacts forbid: the rule of
:mod:`rh_ddp.legged.contact_feedback` (every stance gain's velocity part projected off the contacts' velocity,
K_v (I − P), P = J⁺J the projection a plastic impact removes) applied to the laws of a
:class:`rh_ddp.events.policy.BranchedEventPolicy`: the trunk's periods on the feet a step holds before its touchdown
(none for a landing from free flight), and every branch's periods on the feet of the stance.

In the events layer's stance modes the feet are held rigidly (:class:`rh_ddp.events.multibody.StanceDynamics`), so
no rollout of the solve or of the evaluation over the grounds exercises the part of a gain that answers a held
foot's velocity; a robot's feet and MuJoCo's soft contacts do move (they sink for a few milliseconds after each
contact, and a step's held feet keep sinking as the swing loads them), and that part then acts. Measured on the
zoo's Solo12 trot over ±2 cm (docs/design-terrain.md, "The trot in MuJoCo"): with the gains as solved MuJoCo falls on
4 of 11 grounds, commands up to 180 N·m against a 2.7 N·m bound; projected, no falls and at most 1.7 N·m. On the
Solo12 terrain landing it takes MuJoCo's worst cost from 15.0 to 10.3, the model's being 10.55. The plan's own
rollouts hardly move a held foot, so in the model the policy changes little (the evaluation over the grounds judges
the policy as stored). As in :mod:`rh_ddp.legged.contact_feedback`, only the velocity part: the position part is
also the law's answer to a ground that is not where the plan put it.
"""

from __future__ import annotations

import numpy as np

from ..legged.contact_feedback import off_contact_velocity
from .policy import BranchedEventPolicy, FeedbackLaw


def held_contacts(mode) -> tuple[list, str]:
    """(the frames a mode holds, their contact type): none for a flight mode."""
    contacts = getattr(mode, "contacts", None)
    return ([], "3d") if contacts is None else (list(contacts.contact_frames), contacts.contact_type)


def without_contact_velocity_feedback(law: FeedbackLaw, model, frames, contact_type: str) -> FeedbackLaw:
    """``law`` with K_v (I − P(x̄_k)) for K_v at every period k (P at the period's reference configuration); ``law``
    itself when ``frames`` is empty."""
    if not frames:
        return law
    Ks = np.array([off_contact_velocity(model, law.xs[k][:model.nv], law.Ks[k], frames, contact_type)
                   for k in range(law.steps)]).reshape(np.shape(law.Ks))
    return FeedbackLaw(law.xs, law.us, Ks)


def contact_consistent(problem, policy: BranchedEventPolicy) -> BranchedEventPolicy:
    """``policy`` (planned on the legged :class:`rh_ddp.events.problem.TouchdownProblem` ``problem``) with its trunk
    projected off the feet its flight mode holds and each branch off the feet its stance mode holds (module
    docstring)."""
    model = problem.foot.model
    trunk = without_contact_velocity_feedback(policy.pre, model, *held_contacts(problem.flight))
    frames, kind = held_contacts(problem.stance)
    return BranchedEventPolicy(policy.grounds, trunk,
                               [without_contact_velocity_feedback(b, model, frames, kind) for b in policy.posts])
