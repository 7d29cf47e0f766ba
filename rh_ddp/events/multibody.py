r"""Multibody modes, guard and reset for the events layer: a floating-base legged robot through Pinocchio, in a
Euclidean parametrisation of its base (docs/design-terrain.md, "The legged robot").

**Why Euclidean.** The events layer (:mod:`rh_ddp.events.mode`, :mod:`~rh_ddp.events.touchdown`, the rollouts and
:class:`~rh_ddp.solvers.event_tree.EventTreeSolver`) works on x = (q, v) in R^{2 nv} with q̇ = v, the semi-implicit
step q' = q + h v'. Rather than carry a Lie group through it, the free-flyer is replaced by the chain of six
one-degree-of-freedom joints PX, PY, PZ, RZ, RY, RX (:func:`euclidean_floating_base`): the same rigid bodies, the
same inertias, the base orientation R = R_z(ψ) R_y(θ) R_x(φ) in Z–Y–X Euler angles and v the rates of the six
coordinates. Every joint is then a vector space (:func:`rh_ddp.legged.state.is_vector_space`), Pinocchio's
``integrate`` is + and every Jacobian it returns is the plain one, so (T1)–(T15) hold unchanged. The chart is
singular at θ = ±π/2 (gimbal lock), far outside a landing whose fall rule stops at a tilt of 0.6 rad. (Pinocchio's
composite joint would hold the same chain in one joint, but its ABA derivatives are wrong: checked against central
differences while this was built.) :class:`EulerBaseChart` maps states to and from the free-flyer model, for the
configs' references and their fall rule.

**The modes.** Flight: no contact, v̇ = ABA(q, v, B u) (``pin.aba``), its Jacobians from
``pin.computeABADerivatives`` and ∂v̇/∂u = M⁻¹ B (:class:`FlightDynamics`). Stance: the feet that touched down held,
by :class:`rh_ddp.legged.dynamics.ContactDynamics` at the velocity level (anchors None: the feet stay wherever they
touched down, whatever the ground's height; the Baumgarte damping kept), its acceleration and derivatives
(:class:`StanceDynamics`). Guard: the lowest of the touching-down feet, z of its frame from
``framesForwardKinematics``, its gradient the z row of the frame's LOCAL_WORLD_ALIGNED Jacobian
(:class:`LowestFootHeight`). Reset: the rigid, plastic impact onto those feet,
:class:`rh_ddp.legged.impact.ImpactReset` and its P_x (:class:`RigidImpact`).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import pinocchio as pin

from ..legged.contacts import BAUMGARTE_OMEGA
from ..legged.disturbances import VelocityDisturbance
from ..legged.dynamics import ContactDynamics
from ..legged.impact import ImpactReset
from ..legged.model import LWA, actuation_matrix, frame_id
from .guard import FootHeight
from .mode import Mode
from .reset import Reset

#: The base chain that replaces the free-flyer: (name, joint) from the world to the trunk.
BASE_CHAIN = (("base_x", pin.JointModelPX), ("base_y", pin.JointModelPY), ("base_z", pin.JointModelPZ),
              ("base_yaw", pin.JointModelRZ), ("base_pitch", pin.JointModelRY), ("base_roll", pin.JointModelRX))


def euclidean_floating_base(urdf: str, package_dirs: Sequence[str] = ()) -> pin.Model:
    """The robot of ``urdf`` with its base on the six-joint chain :data:`BASE_CHAIN` instead of a free-flyer:
    q = (x, y, z, ψ, θ, φ, joints), nq = nv."""
    chain = pin.Model()
    parent = 0
    for name, joint in BASE_CHAIN:
        parent = chain.addJoint(parent, joint(), pin.SE3.Identity(), name)
    chain.addFrame(pin.Frame("base_chain_end", parent, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    fixed = pin.buildModelFromUrdf(str(urdf), list(package_dirs)) if package_dirs else pin.buildModelFromUrdf(str(urdf))
    # the fixed-base model's universe body (the trunk) is merged into the chain's last joint
    return pin.appendModel(chain, fixed, chain.getFrameId("base_chain_end"), pin.SE3.Identity())


class EulerBaseChart:
    """States of a free-flyer model ``free`` and of its :func:`euclidean_floating_base` twin ``euclidean``:
    the configuration (position, quaternion ↔ Z–Y–X angles, joints) and the velocity (the base's LOCAL twist ↔
    the chain's rates, through the chain's LOCAL Jacobian at the trunk)."""

    def __init__(self, free: pin.Model, euclidean: pin.Model):
        if free.nv != euclidean.nv or free.nq != euclidean.nq + 1:
            raise ValueError(f"the free-flyer model (nq {free.nq}, nv {free.nv}) and the Euclidean one (nq "
                             f"{euclidean.nq}, nv {euclidean.nv}) are not twins.")
        self.free, self.euclidean = free, euclidean
        self.data = euclidean.createData()
        self.trunk_joint = len(BASE_CHAIN)
        self.nv = euclidean.nv

    def _base_twist_map(self, q_e: np.ndarray) -> np.ndarray:
        """(6, 6): the base rates ↦ the trunk's LOCAL twist (linear, angular)."""
        J = pin.computeJointJacobian(self.euclidean, self.data, q_e, self.trunk_joint)
        return J[:, :6]

    def from_free_flyer(self, x: np.ndarray) -> np.ndarray:
        """A free-flyer state (nq + nv) as a Euclidean one (2 nv)."""
        x = np.asarray(x, dtype=float)
        nq = self.free.nq
        q, v = x[:nq], x[nq:]
        R = pin.Quaternion(q[6], q[3], q[4], q[5]).normalized().toRotationMatrix()
        roll, pitch, yaw = pin.rpy.matrixToRpy(R)
        q_e = np.concatenate([q[:3], [yaw, pitch, roll], q[7:]])
        v_e = v.copy()
        v_e[:6] = np.linalg.solve(self._base_twist_map(q_e), v[:6])
        return np.concatenate([q_e, v_e])

    def to_free_flyer(self, x: np.ndarray) -> np.ndarray:
        """A Euclidean state (2 nv) as a free-flyer one (nq + nv)."""
        x = np.asarray(x, dtype=float)
        nv = self.nv
        q_e, v_e = x[:nv], x[nv:]
        R = pin.rpy.rpyToMatrix(q_e[5], q_e[4], q_e[3])
        quat = pin.Quaternion(R).coeffs()  # x, y, z, w: Pinocchio's order
        v = v_e.copy()
        v[:6] = self._base_twist_map(q_e) @ v_e[:6]
        return np.concatenate([q_e[:3], quat, q_e[6:], v])

    def trajectory_to_free_flyer(self, xs: np.ndarray) -> np.ndarray:
        """Rows of Euclidean states as free-flyer ones (a non-finite row stays non-finite)."""
        xs = np.asarray(xs, dtype=float)
        out = np.full((len(xs), self.free.nq + self.free.nv), np.nan)
        for i, x in enumerate(xs):
            if np.all(np.isfinite(x)):
                out[i] = self.to_free_flyer(x)
        return out


class VectorSpaceChart:
    """The chart of a robot whose Pinocchio model is already a vector space (``nq == nv``, every joint one of
    :func:`rh_ddp.legged.state.is_vector_space`'s: the planar two-link walker's sliders and hinges): the events
    layer's state is the model's own, so every map of :class:`EulerBaseChart` is the identity."""

    def __init__(self, model: pin.Model):
        if model.nq != model.nv:
            raise ValueError(f"the model's configuration ({model.nq}) and velocity ({model.nv}) sizes differ: it is "
                             f"not a vector space (a free-flyer takes EulerBaseChart).")
        self.free = self.euclidean = model
        self.nv = model.nv

    def from_free_flyer(self, x: np.ndarray) -> np.ndarray:
        return np.array(x, dtype=float)

    def to_free_flyer(self, x: np.ndarray) -> np.ndarray:
        return np.array(x, dtype=float)

    def trajectory_to_free_flyer(self, xs: np.ndarray) -> np.ndarray:
        return np.array(xs, dtype=float)


def legs_actuation(model: pin.Model) -> np.ndarray:
    """B (nv, nv − 6): every joint after the base chain actuated, the base's six coordinates not."""
    return np.eye(model.nv)[:, len(BASE_CHAIN):]


class FlightDynamics(Mode):
    """No contact: v̇ = ABA(q, v, B u), with ∂v̇/∂(q, v) from ``pin.computeABADerivatives`` and ∂v̇/∂u = M⁻¹B.
    ``actuation`` as for :func:`rh_ddp.legged.model.actuation_matrix`, by default :func:`legs_actuation`."""

    def __init__(self, model: pin.Model, actuation=None):
        self.model, self.data = model, model.createData()
        self.B = legs_actuation(model) if actuation is None else actuation_matrix(model, actuation)
        self.nv, self.nu = model.nv, self.B.shape[1]

    def acceleration(self, x, u):
        nv = self.nv
        return pin.aba(self.model, self.data, x[:nv], x[nv:], self.B @ u).copy()

    def acceleration_jacobians(self, x, u):
        nv = self.nv
        a_q, a_v, Minv = pin.computeABADerivatives(self.model, self.data, x[:nv], x[nv:], self.B @ u)
        Minv = np.triu(Minv) + np.triu(Minv, 1).T  # Pinocchio fills the upper triangle only
        return np.hstack([a_q, a_v]), Minv @ self.B


class StanceDynamics(Mode):
    """The feet ``contact_frames`` held, at the velocity level (they stay where they touched down): the
    acceleration and derivatives of :class:`rh_ddp.legged.dynamics.ContactDynamics` (``anchors=None``, the
    Baumgarte damping 2 ω on the feet's velocity; ``actuation`` by default :func:`legs_actuation`).
    ``contact_forces(x, u)``: the feet's forces in world axes."""

    def __init__(self, model: pin.Model, contact_frames: Sequence[str], *, dt: float, actuation=None,
                 baumgarte_omega: float = BAUMGARTE_OMEGA, contact_type: str = "3d"):
        actuation = legs_actuation(model) if actuation is None else actuation
        self.contacts = ContactDynamics(model, contact_frames, anchors=None, dt=dt, actuation=actuation,
                                        baumgarte_omega=baumgarte_omega, contact_type=contact_type)
        self.nv, self.nu = model.nv, self.contacts.nu

    def acceleration(self, x, u):
        nv = self.nv
        return self.contacts.acceleration(x[:nv], x[nv:], u)[0].copy()

    def acceleration_jacobians(self, x, u):
        nv = self.nv
        _, a_q, a_v, a_u = self.contacts.acceleration_derivatives(x[:nv], x[nv:], u)
        return np.hstack([a_q, a_v]), a_u

    def contact_forces(self, x, u) -> np.ndarray:
        return self.contacts.contact_forces(x, u)


class LowestFootHeight(FootHeight):
    """The height of the lowest of ``frames`` (the feet that touch down): min_i z_i(q), its gradient the z row of
    that frame's LOCAL_WORLD_ALIGNED Jacobian (zero in v). Where two feet are equally low the gradient is the
    first's (the minimum has a kink there)."""

    def __init__(self, model: pin.Model, frames: Sequence[str]):
        if not frames:
            raise ValueError("the touchdown guard needs at least one foot frame.")
        self.model, self.data = model, model.createData()
        self.frames = list(frames)
        self.fids = [frame_id(model, f) for f in self.frames]
        self.nv = model.nv

    def heights(self, x) -> np.ndarray:
        """Every foot's z at x."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(x[:self.nv], dtype=float))
        return np.array([self.data.oMf[f].translation[2] for f in self.fids])

    def value(self, x) -> float:
        return float(self.heights(x).min())

    def gradient(self, x) -> np.ndarray:
        q = np.asarray(x[:self.nv], dtype=float)
        lowest = self.fids[int(np.argmin(self.heights(x)))]
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        g = np.zeros(2 * self.nv)
        g[:self.nv] = pin.getFrameJacobian(self.model, self.data, lowest, LWA)[2]
        return g


class ImpactAt(Reset):
    """An :class:`rh_ddp.legged.impact.ImpactReset` (its rigid impact, any relabelling, its disturbance map and
    projection) at one fixed disturbance ``d``: x⁺ = R(x⁻, d), R_x its Jacobian in x⁻. The events layer's
    touchdown takes the ground's height as its uncertainty, so the reset's own disturbance is held at ``d``
    (e.g. the walker's heel strike at d = 0, its 0.8 factors kept: ``rh_ddp.robots.two_link_walker_terrain``)."""

    def __init__(self, impact: ImpactReset, d):
        self.impact = impact
        self._d = np.array(d, dtype=float).reshape(-1)

    def apply(self, x):
        return self.impact.apply(np.asarray(x, dtype=float), self._d)

    def jacobian(self, x):
        return self.impact.jacobians(np.asarray(x, dtype=float), self._d)[0]

    def relabelling_matrix(self) -> np.ndarray | None:
        """The impact's relabelling as its matrix (:func:`rh_ddp.legged.linear_relabelling`'s blkdiag(R, R)), None
        without one."""
        relabel = self.impact.relabel
        if relabel is None:
            return None
        nx = self.impact.nx
        L = np.asarray(relabel.jacobian(np.zeros(nx)), dtype=float)
        probe = np.linspace(-1.0, 1.0, nx) + 0.1
        if not np.allclose(np.asarray(relabel.apply(probe), dtype=float), L @ probe, atol=1e-12, rtol=0.0):
            raise ValueError("the impact relabels the state by a map that is not linear: a controller measuring the "
                             "physical state cannot rename its coordinates by one matrix.")
        return L


class RigidImpact(ImpactAt):
    """The plastic impact onto ``contact_frames``: q kept, v⁺ = Π(q) v⁻ (:class:`rh_ddp.legged.impact.ImpactReset`
    with no disturbance, projection "energy": after the impact the velocity already meets the contacts), R_x = P_x."""

    def __init__(self, model: pin.Model, contact_frames: Sequence[str], contact_type: str = "3d"):
        no_disturbance = VelocityDisturbance([[0]], "offset", [0.0])
        super().__init__(ImpactReset(model, contact_frames, no_disturbance, projection="energy",
                                     contact_type=contact_type), np.zeros(1))


class LevelFeetCost:
    """w Σ_i (z_i − z̄)² at the pre-impact state, z̄ the mean of the feet's heights: zero when the feet that impact
    together are level, so that they all meet the ground at the first one's contact (the config's
    ``touchdown_constraint``, the feet on the ground at x_m, as a penalty: every foot in the impact set reaches the
    ground at once only if it is level with the lowest). Gradient 2w Σ (z_i − z̄) J_i, Gauss–Newton Hessian
    2w Σ (J_i − J̄)ᵀ (J_i − J̄), with J_i the z rows of the feet's LOCAL_WORLD_ALIGNED Jacobians."""

    def __init__(self, model: pin.Model, frames: Sequence[str], weight: float):
        if not weight >= 0:
            raise ValueError(f"the level-feet weight must be non-negative, got {weight!r}.")
        self.feet = LowestFootHeight(model, frames)
        self.weight = float(weight)

    def value(self, x) -> float:
        z = self.feet.heights(x)
        return self.weight * float(np.sum((z - z.mean()) ** 2))

    def derivatives(self, x) -> tuple[np.ndarray, np.ndarray]:
        feet, nv = self.feet, self.feet.nv
        z = feet.heights(x)
        pin.computeJointJacobians(feet.model, feet.data, np.asarray(x[:nv], dtype=float))
        pin.updateFramePlacements(feet.model, feet.data)
        J = np.array([pin.getFrameJacobian(feet.model, feet.data, f, LWA)[2] for f in feet.fids])
        Jc = J - J.mean(axis=0)
        g, H = np.zeros(2 * nv), np.zeros((2 * nv, 2 * nv))
        g[:nv] = 2.0 * self.weight * (z - z.mean()) @ Jc
        H[:nv, :nv] = 2.0 * self.weight * Jc.T @ Jc
        return g, H
