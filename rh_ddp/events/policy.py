"""The policies executed through a touchdown: a time-indexed affine feedback law, and the event-triggered policy
made of two of them, one before the touchdown (indexed by the clock) and one after (indexed from the touchdown),
switched when the guard fires (docs/design-terrain.md, "Non-anticipativity")."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class FeedbackLaw:
    """u_k = us[k] + Ks[k] (x − xs[k]) for k = 0 … T − 1: references xs (T, nx), feed-forwards us (T, nu), gains
    Ks (T, nu, nx)."""

    xs: np.ndarray
    us: np.ndarray
    Ks: np.ndarray

    def __post_init__(self):
        self.xs, self.us, self.Ks = (np.array(a, dtype=float) for a in (self.xs, self.us, self.Ks))
        T = len(self.us)
        if self.xs.shape[0] != T or self.Ks.shape[:2] != (T, self.us.shape[1]) or self.Ks.shape[2] != self.xs.shape[1]:
            raise ValueError(f"a feedback law's xs {self.xs.shape}, us {self.us.shape} and Ks {self.Ks.shape} do not "
                             f"agree.")

    @property
    def steps(self) -> int:
        return len(self.us)

    def control(self, k: int, x: np.ndarray) -> np.ndarray:
        return self.us[k] + self.Ks[k] @ (x - self.xs[k])

    @classmethod
    def open_loop(cls, us, nx: int) -> "FeedbackLaw":
        """Feed-forwards alone (zero gains, zero references)."""
        us = np.atleast_2d(np.array(us, dtype=float))
        return cls(np.zeros((len(us), nx)), us, np.zeros((len(us), us.shape[1], nx)))


@dataclass
class EventPolicy:
    """The flight law ``pre`` (clock-indexed, from x0) until the touchdown is detected, then the stance law
    ``post`` (indexed from the first state after the touchdown period)."""

    pre: FeedbackLaw
    post: FeedbackLaw

    def post_law(self, ground: float) -> FeedbackLaw:
        """The stance law after a touchdown on ``ground`` (one law here; a branched policy chooses by it)."""
        return self.post


@dataclass
class BranchedEventPolicy:
    """One flight law ``pre`` shared by every ground until its touchdown, and a stance law per planned ground
    (``grounds`` increasing, ``posts`` in the same order): after a touchdown on a measured ground h, the stance law
    is the linear interpolation in h of the two planned laws that bracket it (references, feed-forwards and gains),
    the nearest one beyond the planned range. On a planned ground it is that ground's own law."""

    grounds: np.ndarray
    pre: FeedbackLaw
    posts: list

    def __post_init__(self):
        self.grounds = np.asarray(self.grounds, dtype=float)
        if len(self.grounds) != len(self.posts) or np.any(np.diff(self.grounds) <= 0):
            raise ValueError("a branched policy needs one stance law per ground, the grounds strictly increasing.")

    def post_law(self, ground: float) -> FeedbackLaw:
        g = self.grounds
        if ground <= g[0]:
            return self.posts[0]
        if ground >= g[-1]:
            return self.posts[-1]
        i = int(np.searchsorted(g, ground)) - 1
        t = (ground - g[i]) / (g[i + 1] - g[i])
        a, b = self.posts[i], self.posts[i + 1]
        return FeedbackLaw((1 - t) * a.xs + t * b.xs, (1 - t) * a.us + t * b.us, (1 - t) * a.Ks + t * b.Ks)

    def scenario(self, s: int) -> EventPolicy:
        """The policy planned ground ``s`` follows: the shared flight law and its own stance law."""
        return EventPolicy(self.pre, self.posts[s])

