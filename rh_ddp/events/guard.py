"""The guard of a touchdown: g(x) = foot height(x) − ground height, positive in flight, zero at contact.

The foot's height is an interface (:class:`FootHeight`: its value and gradient), the ground height a number per
scenario, so that one robot gives a guard for every ground offset of the uncertainty interval. A multibody foot
height would be a frame's z from Pinocchio's ``framesForwardKinematics``, its gradient the frame Jacobian's z row;
the point-mass hopper's is one state component (:class:`StateComponentHeight`).
"""

from __future__ import annotations

import numpy as np


class FootHeight:
    """The height of the contact point above z = 0: ``value(x)`` (a float) and ``gradient(x)`` (nx,)."""

    def value(self, x: np.ndarray) -> float:
        raise NotImplementedError

    def gradient(self, x: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class StateComponentHeight(FootHeight):
    """The foot height is the state's component ``index`` (a point foot whose z is a coordinate)."""

    def __init__(self, index: int, nx: int):
        if not 0 <= index < nx:
            raise ValueError(f"the foot height's state index {index} is outside the state of size {nx}.")
        self.index, self.nx = int(index), int(nx)

    def value(self, x: np.ndarray) -> float:
        return float(x[self.index])

    def gradient(self, x: np.ndarray) -> np.ndarray:
        g = np.zeros(self.nx)
        g[self.index] = 1.0
        return g


class GroundGuard:
    """g(x) = foot.value(x) − ground: the touchdown guard of a ground at height ``ground``."""

    def __init__(self, foot: FootHeight, ground: float):
        self.foot, self.ground = foot, float(ground)

    def value(self, x: np.ndarray) -> float:
        return self.foot.value(x) - self.ground

    def gradient(self, x: np.ndarray) -> np.ndarray:
        return self.foot.gradient(x)
