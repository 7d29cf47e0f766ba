r"""The impact reset (:class:`ImpactReset`, eqs. (1b), (35)) and the touchdown condition
(:class:`ContactHeightConstraint`).

A rigid, plastic impact: q is unchanged and, with J the contact Jacobian of every frame in contact *after* the
impact (the impacting frames and those already down),

.. math:: \begin{bmatrix} M & -J^\top \\ J & 0 \end{bmatrix}
          \begin{bmatrix} \hat v \\ Λ \end{bmatrix} = \begin{bmatrix} M v^- \\ 0 \end{bmatrix},
          \qquad \hat v = Π(q)\, v^-, \quad Π = I - M^{-1} J^\top (J M^{-1} J^\top)^{-1} J

``pin.impulseDynamics`` (restitution 0) and ``pin.computeImpulseDynamicsDerivatives``. (Pinocchio 4.1 leaves
∂v̂/∂q in ``data.ddq_dq`` and ∂(v̂ − v⁻)/∂v⁻ = Π − I in ``data.ddq_dv``: the velocity *jump*'s derivative; and
its impulse derivatives are only right after ``pin.initConstraintDynamics``, so that is called before each impact.) Π is
the projection onto null(J) that is orthogonal in the kinetic-energy metric M, so ½ v̂ᵀMv̂ ≤ ½ v⁻ᵀMv⁻.

Then an optional relabelling (a user map x ↦ R(x) with its tangent Jacobian, for symmetric robots whose "stance"
leg changes name), then the disturbance w = S(x, d) on the velocity (:class:`VelocityDisturbance`: selected
coordinates scaled by (nominal + d_j) and/or offset by d_j; or :class:`DisturbanceFunction`, a user map with its
Jacobians), then a projection back onto the active contact constraints J⁺ w = 0 so the planted feet do not move:

- ``projection="keep"`` (default): the velocity closest to w in the kinetic-energy metric among those with
  J⁺ v = 0 *and the disturbed coordinates unchanged* (K = their selection matrix):

  .. math:: v^+ = \arg\min_v \tfrac12 (v - w)^\top M (v - w) \ \text{s.t.}\ J^+ v = 0,\ K v = K w

  This is what the two-link walker's "re-solve v_z and θ̇1 from J_st v⁺ = 0 with (v_x, θ̇2) fixed" generalises
  to: there [J⁺; K] is square and the minimiser is that re-solve, whatever the metric. A disturbance of the
  base's velocity thus stays what it says (the legs adjust), instead of being mostly undone by a re-impact.
- ``projection="energy"``: the plain M-metric projection v⁺ = Π⁺ w, i.e. a second rigid impact.

The "keep" solution is computed with the impulse projection only: v⁺ = Π⁺(w + M⁻¹Kᵀμ), with μ from the small
system G μ = K (I − Π⁺) w, G = K Π⁺ M⁻¹ Kᵀ (the KKT conditions of the minimisation). Its derivatives, with
E = ∂Π⁺y/∂q|_{y = w + M⁻¹Kᵀμ} + Π⁺ ∂(M⁻¹Kᵀμ)/∂q|_μ and T = Π⁺M⁻¹KᵀG⁻¹K:

.. math:: \partial v^+/\partial q = (I - T) E, \qquad \partial v^+/\partial w = Π^+ + T (I - Π^+)

(K ∂v⁺/∂w = K and K ∂v⁺/∂q = 0, as the constraint K v⁺ = K w demands), where
∂(M⁻¹f)/∂q = −M⁻¹ ∂(M a)/∂q|_{a = M⁻¹f} and ∂(M a)/∂q is RNEA(q, 0, a)'s q-derivative minus the gravity's.
For planar contacts, and for the "keep" projection onto independent 3-D point contacts (whose result does not
depend on the axes their forces are written in; a plain 3-D impact stays with Pinocchio's impulse dynamics, which
are faster), the compiled node (:class:`rh_ddp.compiled.ImpactNode`) solves the minimisation's own KKT system
instead, in one call,

.. math:: \begin{bmatrix} M & -J^\top & -K^\top \\ J & 0 & 0 \\ K & 0 & 0 \end{bmatrix}
          \begin{bmatrix} v^+ \\ λ \\ μ \end{bmatrix} = \begin{bmatrix} M w \\ 0 \\ K w \end{bmatrix}

(K empty: the impact itself), with ∂v⁺/∂w from the same factors and ∂v⁺/∂q by the implicit-function theorem on its
residuals: the same numbers to rounding (tests/test_compiled_node.py), at a fraction of the Python path's calls.
The chain through impact, relabelling, disturbance and projection gives P_x (ndx, ndx) and P_d (ndx, nd).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import pinocchio as pin

from .. import compiled
from ..errors import ProblemDefinitionError
from ..problem import ResetModel, StateConstraint, as_finite_array
from .backends import contact_backend
from .contacts import CONTACT_ROWS
from .disturbances import Relabelling
from .model import LWA, frame_id, mass_matrix
from .point_rows import solve_or_nan
from .state import MultibodyState


class _ImpulseProjector:
    """v ↦ Π(q) v (rigid impact onto the given contacts) and the "keep" variant, with derivatives."""

    def __init__(self, model, frames, contact_type, reference_frame, kept=()):
        self.model, self.data = model, model.createData()
        self.aux = model.createData()
        self.frames = list(frames)
        self.kept = list(kept)
        # how the impact is solved, chosen once (rh_ddp.legged.backends); no anchors, no Baumgarte terms
        self.backend = contact_backend(model, self.data, self.frames, contact_type, reference_frame, None, 0.0, 0.0)
        self.node = self._compiled_node(contact_type)

    def _compiled_node(self, contact_type):
        """The impact and its projection in one compiled call (:class:`rh_ddp.compiled.ImpactNode`, the same numbers
        to rounding) where the contacts are points on fixed rows: independent 3-D point contacts (whose impact
        does not depend on the axes their forces are written in) and planar ones; None otherwise (6-D contacts,
        redundant point contacts whose rows are chosen at each configuration) or without the compiled node."""
        if not self.frames:
            return None
        rows = self.backend.rows
        if rows is not None:
            return None if rows.adaptive or not rows.nc else compiled.impact_node(self.model, rows.fids, rows.axes,
                                                                                 self.kept)
        if contact_type != "3d" or not self.kept:  # Pinocchio's own impulse dynamics are faster than the node's KKT
            return None                            # solve; the "keep" projection's Python algebra is not
        return compiled.impact_node(self.model, [frame_id(self.model, f) for f in self.frames], [0, 1, 2], self.kept)

    @property
    def _rows(self):
        """The row-selected contacts the backend solves, or None on Pinocchio's path (for the tests)."""
        return self.backend.rows

    def impulse(self, q, v, derivatives: bool = True):
        """(Π v, ∂(Π v)/∂q at fixed v, Π); ``derivatives=False`` may skip ∂(Π v)/∂q (row-selected contacts do)."""
        nv = self.model.nv
        if not self.frames:
            return v.copy(), np.zeros((nv, nv)), np.eye(nv)
        if self.node is not None and not self.kept:
            out = self.node.project(q, v, derivatives)
            if out is not None:
                return out
        return self.backend.impulse(q, v, derivatives)

    def velocity(self, q, v) -> np.ndarray:
        """Π(q) v alone, without the derivatives."""
        if not self.frames:
            return v.copy()
        if self.node is not None and not self.kept:
            out = self.node.velocity(q, v)
            if out is not None:
                return out
        return self.backend.velocity(q, v)

    def project(self, q, w, derivatives: bool = True):
        """(v⁺, ∂v⁺/∂q, ∂v⁺/∂w) of the projection (module docstring), (v⁺, None, None) without ``derivatives``;
        plain Π if nothing is kept."""
        if not derivatives and (not self.kept or not self.frames):
            return self.velocity(q, w), None, None
        if not self.kept or not self.frames:
            return self.impulse(q, w, derivatives=derivatives)
        if self.node is not None:  # the same minimiser from its KKT system, in one compiled call
            out = self.node.project(q, w) if derivatives else self.node.velocity(q, w)
            if out is not None:
                return out if derivatives else (out, None, None)
        nv = self.model.nv
        K = np.eye(nv)[self.kept]
        M = mass_matrix(self.model, self.aux, q)
        Minv_Kt = solve_or_nan(M, K.T)
        Pw, _, Pi = self.impulse(q, w, derivatives=False)
        G = K @ Pi @ Minv_Kt
        mu = solve_or_nan(G, K @ (w - Pw))
        shift = Minv_Kt @ mu
        if not derivatives:  # Π is linear in the velocity: Π (w + shift) = Π w + Π shift, no second impact
            return Pw + Pi @ shift, None, None
        v_plus, Pi_q_y, _ = self.impulse(q, w + shift, derivatives=True)
        # ∂(M⁻¹ f)/∂q at f = Kᵀμ fixed: −M⁻¹ ∂(M a)/∂q, a = M⁻¹Kᵀμ; ∂(M a)/∂q = ∂RNEA(q, 0, a)/∂q − ∂g/∂q.
        dMa = pin.computeRNEADerivatives(self.model, self.aux, q, np.zeros(nv), shift)[0].copy()
        dMa -= pin.computeGeneralizedGravityDerivatives(self.model, self.aux, q)
        shift_q = -solve_or_nan(M, dMa)
        E = Pi_q_y + Pi @ shift_q
        T = Pi @ Minv_Kt @ solve_or_nan(G, K)
        I = np.eye(nv)
        return v_plus, (I - T) @ E, Pi + T @ (I - Pi)


class ImpactReset(ResetModel):
    """Rigid impact (eq. (35)) onto ``contact_frames`` (every frame in contact just after the impact), an optional
    relabelling, the velocity disturbance and its projection onto the post-reset contacts (module docstring).

    ``projection_frames``: the contacts v⁺ must satisfy, in the labelling after the relabelling (default
    ``contact_frames``; with a relabelling give them). ``projection``: "keep" or "energy". ``contact_type`` and
    ``reference_frame`` as for :class:`ContactDynamics` (redundant point contacts are handled the same way).
    """

    def __init__(self, model: pin.Model, contact_frames: Sequence[str], disturbance, *,
                 relabel: Relabelling | None = None, projection_frames: Sequence[str] | None = None,
                 projection: str = "keep", contact_type: str = "3d", reference_frame=None):
        if contact_type not in CONTACT_ROWS:
            raise ProblemDefinitionError(f"contact_type must be '3d', '6d' or 'planar_xz', got {contact_type!r}.")
        if projection not in ("keep", "energy"):
            raise ProblemDefinitionError(f"projection must be 'keep' or 'energy', got {projection!r}.")
        self.model = model
        self.state = MultibodyState(model)
        self.nx = self.state.nx
        self.contact_frames = list(contact_frames)
        for f in self.contact_frames:
            frame_id(model, f)
        if not self.contact_frames:
            raise ProblemDefinitionError("an impact needs at least one frame in contact after it.")
        if relabel is not None and projection_frames is None:
            raise ProblemDefinitionError("with a relabelling, give projection_frames (the contacts after it).")
        self.projection_frames = list(self.contact_frames if projection_frames is None else projection_frames)
        for f in self.projection_frames:
            frame_id(model, f)
        self.relabel = relabel
        self.disturbance = disturbance
        disturbance.check(model.nv)
        self.nd = int(disturbance.nd)
        kept = list(disturbance.kept_coordinates) if projection == "keep" else []
        self.projection, self.contact_type = projection, contact_type
        self._impact = _ImpulseProjector(model, self.contact_frames, contact_type, reference_frame)
        self._project = _ImpulseProjector(model, self.projection_frames, contact_type, reference_frame, kept)

    def explain_non_finite(self, x, d) -> str | None:
        """Why apply(x, d) may have returned NaN (for :func:`rh_ddp.rollout.first_non_finite`): the impact's or the
        projection's contacts singular at x, else None."""
        q = np.asarray(x, dtype=float)[:self.state.nq]
        for projector in (self._impact, self._project):
            clause = projector.backend.explain_non_finite(q)
            if clause:
                return clause
        return None

    def impact_velocity(self, q, v_minus) -> np.ndarray:
        """v̂ = Π(q) v⁻, the post-impact velocity before relabelling and disturbance."""
        return self._impact.velocity(q, v_minus)

    def apply(self, x, d):
        q, v = self.state.split(x)
        d = as_finite_array(d, (self.nd,), "d")
        x_hat = np.concatenate([q, self.impact_velocity(q, v)])
        x_r = x_hat if self.relabel is None else as_finite_array(self.relabel.apply(x_hat), (self.nx,),
                                                                   "the relabelled state")
        nq = self.state.nq
        w = self.disturbance.apply(x_r, d, nq)
        v_plus = self._project.project(x_r[:nq], w, derivatives=False)[0]
        return np.concatenate([x_r[:nq], v_plus])

    def jacobians(self, x, d):
        q, v = self.state.split(x)
        d = as_finite_array(d, (self.nd,), "d")
        nq, nv = self.state.nq, self.state.nv
        v_hat, vhat_q, vhat_v = self._impact.impulse(q, v)
        x_hat = np.concatenate([q, v_hat])
        Xhat_x = np.block([[np.eye(nv), np.zeros((nv, nv))], [vhat_q, vhat_v]])
        if self.relabel is None:
            x_r, R = x_hat, np.eye(2 * nv)
        else:
            x_r = as_finite_array(self.relabel.apply(x_hat), (self.nx,), "the relabelled state")
            R = as_finite_array(self.relabel.jacobian(x_hat), (2 * nv, 2 * nv), "the relabelling Jacobian")
        w = self.disturbance.apply(x_r, d, nq)
        w_x, w_d = self.disturbance.jacobians(x_r, d, nq)
        _, vp_q, vp_w = self._project.project(x_r[:nq], w)
        Xr_x = R @ Xhat_x
        P_x = np.vstack([Xr_x[:nv], vp_q @ Xr_x[:nv] + vp_w @ w_x @ Xr_x])
        P_d = np.vstack([np.zeros((nv, self.nd)), vp_w @ w_d])
        return P_x, P_d


class ContactHeightConstraint(StateConstraint):
    """g(x) = z of each frame − ground height (one row per frame): the touchdown condition at x_m; and, for each
    frame of ``level`` (the flat soles, 6-D contacts), two more rows: the x and y world components of the frame's z
    axis, zero when the sole lies flat on the (horizontal) ground (``[contacts] level_soles``). A flat contact holds
    its sole at the orientation it touches down with, so without those rows a plan may land a sole on its edge and
    hold it there (measured: the zoo's TALOS legs landing 1.4–1.6°, iCub's 3.7°, where a real sole, and MuJoCo's,
    rolls flat onto the ground).
    Its Jacobian is in tangent coordinates, (ng, ndx): [rows z of the frames' world-aligned Jacobians, 0], and for a
    level frame with z axis a, ∂a = ω × a = −[a]× J_ω δq (J_ω the frame's world-aligned angular rows), rows x, y."""

    def __init__(self, model: pin.Model, frames: Sequence[str], ground_height: float = 0.0,
                 level: Sequence[str] = ()):
        self.model, self.data = model, model.createData()
        self.state = MultibodyState(model)
        self.frames = list(frames)
        self.fids = [frame_id(model, f) for f in self.frames]
        unknown = [f for f in level if f not in self.frames]
        if unknown:
            raise ProblemDefinitionError(f"level frames {unknown} are not among the touchdown frames {self.frames}.")
        self.level = [f for f in self.frames if f in set(level)]
        self.level_fids = [frame_id(model, f) for f in self.level]
        self.ground_height = float(ground_height)
        self.ng = len(self.fids) + 2 * len(self.level_fids)

    def value(self, x):
        q, _ = self.state.split(x)
        pin.framesForwardKinematics(self.model, self.data, q)
        heights = [self.data.oMf[f].translation[2] - self.ground_height for f in self.fids]
        tilts = [self.data.oMf[f].rotation[:2, 2] for f in self.level_fids]
        return np.concatenate([np.asarray(heights, dtype=float)] + tilts) if tilts else np.asarray(heights, float)

    def jacobian(self, x):
        q, _ = self.state.split(x)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        G = np.zeros((self.ng, self.state.ndx))
        for i, f in enumerate(self.fids):
            G[i, :self.state.nv] = pin.getFrameJacobian(self.model, self.data, f, LWA)[2]
        for j, f in enumerate(self.level_fids):
            a = self.data.oMf[f].rotation[:, 2]
            J_w = pin.getFrameJacobian(self.model, self.data, f, LWA)[3:]
            row = len(self.fids) + 2 * j
            G[row:row + 2, :self.state.nv] = (-pin.skew(a) @ J_w)[:2]
        return G
