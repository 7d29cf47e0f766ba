r"""Point contacts solved on selected world rows (:class:`PointContactRows`): planar contacts and redundant ones.

Planar contacts (``contact_type="planar_xz"``): for a robot moving in the world x–z plane (the two-link walker)
the y row of a 3-D point contact is zero and Pinocchio's 3-D contact systems are singular; Pinocchio has no 2-D
contact model. A planar contact keeps rows x and z of the point's LOCAL_WORLD_ALIGNED Jacobian, the anchor is a
world (x, z) point, λ the world (x, z) force. The KKT system is then solved from Pinocchio quantities
(``pin.forwardDynamics`` with the stacked rows, ``pin.crba``) and differentiated analytically by the
implicit-function theorem on its residuals (RNEA derivatives with λ as external forces, LOCAL frame velocity and
acceleration derivatives rotated to world axes; :class:`PointContactRows`), for any fixed- or floating-base model
and any frames; the impact and the "keep"/"energy" projections (:mod:`rh_ddp.legged.impact`) likewise.

Redundant point contacts: where the stacked 3-D contact Jacobian is rank-deficient, Pinocchio's contact dynamics
and impulse (undamped) return NaN. Solo8's legs cannot move sideways, so its four feet's sideways velocities
depend on three base coordinates (rank 11 of 12), and on two when the feet are coplanar under a level base, which
is every flat-ground touchdown (rank 10: the base's roll is free to first order). Such sets are solved the planar
way on an independent subset of their world rows with the same null space, chosen at each configuration
(:class:`PointContactRows`): the impact stops the feet in every direction and loses energy, the dynamics hold
them, and the Jacobians are exact wherever the rank does not change. Redundant 6-D contacts are refused with the
rank. An independent set at a singular posture (a leg stretched straight) is not treated: a rollout that returns
NaN there is reported with the contacts named (``explain_non_finite``).

Which contacts are solved this way is decided once, when a model is built
(:func:`rh_ddp.legged.backends.contact_backend`).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import pinocchio as pin

from .contacts import XZ_AXES, greedy_independent_rows
from .model import LOCAL, LWA, frame_id, mass_matrix


def solve_or_nan(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A⁻¹B, or NaN where A is exactly singular (a KKT system at a kinematic singularity): the rollout then reports
    the node, as it does for any non-finite model output."""
    from scipy.linalg.lapack import dgesv  # here: importing scipy.linalg costs 0.3 s, a lookup after that 1 µs
    x, info = dgesv(A, B)[2:]  # LAPACK's LU solve, as np.linalg.solve, at a fraction of its call overhead
    return x if info == 0 else np.full(B.shape, np.nan)


class PointContactRows:
    r"""Point contacts that constrain some world axes of each contact point, with their redundant rows dropped:
    ``axes`` ⊆ (0, 1, 2) = (x, y, z) are the candidate rows of each frame's world position p(q), i.e. of its
    LOCAL_WORLD_ALIGNED point Jacobian, and at every configuration the rows kept (``rows``, per frame) are an
    independent subset spanning the same row space (:func:`greedy_independent_rows`): the same null space, so the
    same constrained motion, with nonsingular KKT systems. Two uses:

    - planar contacts (``contact_type="planar_xz"``, axes x and z): a robot moving in the world x–z plane (the y
      row of a 3-D contact is zero there and makes Pinocchio's 3-D contact systems singular);
    - 3-D point contacts whose stacked Jacobian is rank-deficient, where Pinocchio's contact dynamics and impulse
      (no damping) return NaN. Solo8: legs that cannot move sideways leave the four feet's sideways velocities
      three base coordinates (rank 11 of 12), and with the feet coplanar under a level base, at every flat-ground
      touchdown, two (rank 10): there the base's roll is free to first order.

    The kept rows are chosen afresh at each configuration, so where the rank changes (Solo8's level posture) the
    models are not differentiable; their Jacobians are then those of the rows kept there (exact on either side).

    Any Pinocchio model, fixed or floating base, any frames; q-derivatives in tangent coordinates.

    The KKT systems are assembled from Pinocchio quantities (frame Jacobians and classical accelerations,
    ``pin.forwardDynamics`` for the forward solve, the mass matrix that ``computeRNEADerivatives`` leaves) and
    solved densely; their derivatives follow by the implicit-function theorem on the residuals (as
    ``tests/reference_walker.py`` does for the walker's two feet), with

    - ∂(RNEA − Jᵀλ): ``pin.computeRNEADerivatives`` with each λ_i as an external force on its frame's parent joint
      in that joint's frame (Pinocchio holds it constant there), plus the term that keeps λ_i fixed in world axes
      while the joint rotates, J_jointᵀ [[F]× J_ω; [r]×[F]× J_ω] for F = Rᵀλ_i and r the point in the joint frame;
    - ∂ of the point's world velocity and classical acceleration: ``pin.getFrameAccelerationDerivatives`` in the
      LOCAL frame (which also gives the velocity's q-partial, and the LOCAL frame Jacobian as ∂a/∂v̇ = ∂ν/∂v),
      c = a + ω × ν, rotated to world axes (∂(R y)/∂q = R (∂y/∂q − [y]× J_ω)). Pinocchio 4.1's
      LOCAL_WORLD_ALIGNED variants are not the plain partials of the world-aligned point velocity, hence the LOCAL
      route.

    Speed (issue 16): this runs at every node of every rollout and backward pass, on robots with a handful of
    joints, so the cost is the number of Python-level calls, not the arithmetic. One
    ``computeRNEADerivatives`` call leaves in ``data`` everything the derivatives read (the kinematics at
    (q, v, v̇), their derivatives, the joint Jacobians and the symmetric mass matrix), so nothing else is
    recomputed; the external forces live in one vector per instance; the right-hand sides are filled in place;
    the small dense solves call LAPACK's ``dgesv`` directly (what ``np.linalg.solve`` calls, without its
    overhead).
    """

    def __init__(self, model: pin.Model, frames: Sequence[str], axes: Sequence[int] = tuple(XZ_AXES),
                 adaptive: bool = True):
        self.model, self.data = model, model.createData()
        self.gravity_data = model.createData()
        self.frames = list(frames)
        self.fids = [frame_id(model, f) for f in self.frames]
        self.axes = list(axes)
        self.adaptive = adaptive  # choose the rows at each configuration (else keep every candidate row)
        self._parents = [model.frames[f].parentJoint for f in self.fids]
        # [r]× of each point r in its parent joint's frame
        self._point_skews = [pin.skew(model.frames[f].placement.translation) for f in self.fids]
        self._fext = pin.StdVec_Force()
        for _ in range(model.njoints):
            self._fext.append(pin.Force.Zero())
        self._local_forces = np.zeros((len(self.fids), 3))
        self._zero, self._eye = np.zeros(model.nv), np.eye(model.nv)
        self._set_rows([list(self.axes) for _ in self.fids])

    def _set_rows(self, rows) -> None:
        self.rows = rows
        self.nc = sum(len(r) for r in rows)
        self.offsets = np.cumsum([0] + [len(r) for r in rows])
        self._flat = np.array([3 * i + a for i, r in enumerate(rows) for a in r], dtype=int)
        # each frame's kept rows as a slice (a sorted subset of (0, 1, 2) is an arithmetic progression): basic
        # indexing, a fraction of the cost of a list index
        self._slices = [slice(r[0], r[-1] + 1, r[1] - r[0] if len(r) > 1 else 1) if r else slice(0, 0) for r in rows]
        self._blocks = [(f, sl, int(lo), int(hi)) for f, sl, lo, hi in
                        zip(self.fids, self._slices, self.offsets[:-1], self.offsets[1:]) if hi > lo]

    def select(self, points) -> np.ndarray:
        """The kept rows of world points (n_frames, 3), stacked: (n_c,)."""
        return np.asarray(points, dtype=float).reshape(-1)[self._flat]

    def full_forces(self, lam) -> np.ndarray:
        """(n_frames, 3): the stacked forces λ (n_c,) as world force vectors, zero along the dropped rows."""
        out = np.zeros(3 * len(self.fids))
        out[self._flat] = lam
        return out.reshape(-1, 3)

    # kinematics: each reads what the last Pinocchio call left in data
    def _kept_jacobian(self) -> np.ndarray:
        """Choose the rows kept at the configuration in data (after the joint Jacobians) and return their stacked
        world Jacobian (n_c, nv)."""
        model, data = self.model, self.data
        full = [pin.getFrameJacobian(model, data, f, LWA) for f in self.fids]
        if self.adaptive:
            self._set_rows(greedy_independent_rows([J[:3] for J in full], self.axes))
        J = np.empty((self.nc, model.nv))
        for Jf, sl, lo, hi in zip(full, self._slices, self.offsets[:-1], self.offsets[1:]):
            J[lo:hi] = Jf[sl]
        return J

    def jacobian(self, q) -> np.ndarray:
        """(n_c, nv): the kept rows of the stacked world point Jacobians (chosen at q); leaves q's kinematics in data."""
        pin.computeJointJacobians(self.model, self.data, q)
        return self._kept_jacobian()

    def _point_derivatives(self):
        """(vel_dq, acc_dq, acc_dv), each (n_c, nv): ∂ of the kept rows of the world point velocities J v and
        classical accelerations J a + J̇ v, from data after ``computeRNEADerivatives`` or
        ``computeForwardKinematicsDerivatives`` at (q, v, a)."""
        model, data = self.model, self.data
        out = np.empty((3, self.nc, model.nv))
        for f, rows, lo, hi in self._blocks:
            rotation = pin.updateFramePlacement(model, data, f).rotation[rows]  # (reading data.oMf costs more)
            v_dq, a_dq, a_dv, J_local = pin.getFrameAccelerationDerivatives(model, data, f, LOCAL)
            twist = pin.getFrameVelocity(model, data, f, LOCAL)
            skew_nu, skew_omega = pin.skew(twist.linear), pin.skew(twist.angular)
            classical = pin.getFrameAcceleration(model, data, f, LOCAL).linear + skew_omega @ twist.linear
            J_angular = J_local[3:]
            c_dq = a_dq[:3] + skew_omega @ v_dq[:3] - skew_nu @ v_dq[3:]
            c_dv = a_dv[:3] + skew_omega @ J_local[:3] - skew_nu @ J_angular  # ∂ν/∂v = J_local
            out[0, lo:hi] = rotation @ (v_dq[:3] - skew_nu @ J_angular)
            out[1, lo:hi] = rotation @ (c_dq - pin.skew(classical) @ J_angular)
            out[2, lo:hi] = rotation @ c_dv
        return out[0], out[1], out[2]

    def _external_forces(self, lam):
        """The stacked world forces λ (kept rows) as Pinocchio external forces on the parent joints, in their
        frames at the placements in data (held in one vector per instance)."""
        data, fext = self.data, self._fext
        for joint in self._parents:
            fext[joint] = pin.Force.Zero()
        for i, (joint, skew_r, world_force) in enumerate(zip(self._parents, self._point_skews,
                                                             self.full_forces(lam))):
            F = self._local_forces[i] = data.oMi[joint].rotation.T @ world_force
            fext[joint] = fext[joint] + pin.Force(F, skew_r @ F)
        return fext

    def _rotation_term(self) -> np.ndarray:
        """The −∂(Jᵀλ)/∂q that Pinocchio's RNEA derivatives miss for the forces of the last
        :meth:`_external_forces`, Σ_i J_jointᵀ ∂f_i,local/∂q (nv, nv), from the joint Jacobians in data."""
        model, data = self.model, self.data
        term = np.zeros((model.nv, model.nv))
        for joint, skew_r, F in zip(self._parents, self._point_skews, self._local_forces):
            J_local = pin.getJointJacobian(model, data, joint, LOCAL)
            dF = pin.skew(F) @ J_local[3:]  # ∂(Rᵀλ)/∂q_k = −ω_k × F = [F]× ω_k
            term += J_local[:3].T @ dF + J_local[3:].T @ (skew_r @ dF)
        return term

    def _kkt(self, M, J) -> np.ndarray:
        nv, nc = self.model.nv, self.nc
        kkt = np.zeros((nv + nc, nv + nc))
        kkt[:nv, :nv], kkt[:nv, nv:], kkt[nv:, :nv] = M, -J.T, J
        return kkt

    # dynamics: M v̇ − Jᵀλ = τ − h, J v̇ = −γ
    def forward(self, q, v, tau, Kp: float, Kd: float, anchors):
        """(v̇, λ, J) with γ = J̇ v + K_d J v + K_p (p − anchors) on the kept rows (``anchors``: world points
        (n_frames, 3); no position term when None); ``pin.forwardDynamics`` on them (``pin.aba`` without any).
        Leaves q's placements in data."""
        model, data = self.model, self.data
        pin.forwardKinematics(model, data, q, v, self._zero)
        pin.computeJointJacobians(model, data)  # at the placements just computed
        J = self._kept_jacobian()
        if not self.nc:
            return pin.aba(model, data, q, v, tau).copy(), np.zeros(0), J
        gamma = Kd * (J @ v)
        target = None if anchors is None else self.select(anchors)
        for f, rows, lo, hi in self._blocks:
            gamma[lo:hi] += pin.getFrameClassicalAcceleration(model, data, f, LWA).linear[rows]
            if target is not None:
                gamma[lo:hi] += Kp * (pin.updateFramePlacement(model, data, f).translation[rows] - target[lo:hi])
        a = pin.forwardDynamics(model, data, q, v, tau, J, gamma).copy()
        return a, data.lambda_c.copy(), J

    def forward_derivatives(self, q, v, tau, Kp: float, Kd: float, anchors, forces: bool = False):
        """(v̇, λ, ∂v̇/∂q, ∂v̇/∂v, ∂v̇/∂τ) by the implicit-function theorem on the KKT residuals
        R1 = RNEA(q, v, v̇) − Jᵀλ − τ and R2 = a_c(q, v, v̇) + K_d J v + K_p (p − a); with ``forces``, λ's
        derivatives (∂λ/∂q, ∂λ/∂v, ∂λ/∂τ) instead of v̇'s (the other rows of the same solve)."""
        model, data, nv, = self.model, self.data, self.model.nv
        a, lam, J = self.forward(q, v, tau, Kp, Kd, anchors)
        nc = self.nc
        fext = self._external_forces(lam)
        dtau_dq, dtau_dv, M = pin.computeRNEADerivatives(model, data, q, v, a, fext)
        kkt = self._kkt(M, J)
        rhs = np.zeros((nv + nc, 3 * nv))
        rhs[:nv, :nv] = self._rotation_term() - dtau_dq
        rhs[:nv, nv:2 * nv] = -dtau_dv
        rhs[:nv, 2 * nv:] = self._eye
        vel_dq, acc_dq, acc_dv = self._point_derivatives()
        R2_q = acc_dq + Kd * vel_dq + (Kp * J if anchors is not None else 0.0)
        rhs[nv:, :nv] = -R2_q
        rhs[nv:, nv:2 * nv] = -(acc_dv + Kd * J)
        sol = solve_or_nan(kkt, rhs)[nv:] if forces else solve_or_nan(kkt, rhs)[:nv]
        return a, lam, sol[:, :nv], sol[:, nv:2 * nv], sol[:, 2 * nv:]

    # rigid impact: M (v̂ − v⁻) − JᵀΛ = 0, J v̂ = 0
    def impulse(self, q, v, derivatives: bool = True):
        """(v̂, ∂v̂/∂q at fixed v⁻ (None without ``derivatives``), Π = ∂v̂/∂v⁻, Λ)."""
        model, data, nv = self.model, self.data, self.model.nv
        J = self.jacobian(q)
        M = mass_matrix(model, data, q)
        kkt = self._kkt(M, J)
        rhs = np.zeros((nv + self.nc, nv + 1))
        rhs[:nv, 0], rhs[:nv, 1:] = M @ v, M
        sol = solve_or_nan(kkt, rhs)
        v_hat, impulse, Pi = sol[:nv, 0], sol[nv:, 0], sol[:nv, 1:]
        if not derivatives:
            return v_hat, None, Pi, impulse
        fext = self._external_forces(impulse)
        dtau_dq = pin.computeRNEADerivatives(model, data, q, self._zero, v_hat - v, fext)[0]
        dgravity_dq = pin.computeGeneralizedGravityDerivatives(model, self.gravity_data, q)
        S1_q = dtau_dq - dgravity_dq - self._rotation_term()
        pin.computeForwardKinematicsDerivatives(model, data, q, v_hat, self._zero)  # ∂(J(q) v̂)/∂q at fixed v̂
        S2_q = self._point_derivatives()[0]
        v_hat_q = solve_or_nan(kkt, -np.vstack([S1_q, S2_q]))[:nv]
        return v_hat, v_hat_q, Pi, impulse
