"""The contact backends: how a set of contacts is solved, chosen once when a model is built
(:func:`contact_backend`), with the same methods on every path.

- :class:`PinocchioContacts`: Pinocchio's rigid constraint models (``pin.constraintDynamics``,
  ``pin.impulseDynamics`` and their derivatives), for independent 3-D point contacts, 6-D contacts and free flight;
- :class:`RowContacts`: the KKT systems on selected world rows (:class:`~rh_ddp.legged.point_rows.PointContactRows`),
  for planar contacts and redundant point contacts.

Either may also hand out the optional compiled node (:mod:`rh_ddp.compiled`) that runs the same step and Jacobians
in one call: :class:`~rh_ddp.legged.dynamics.ContactDynamics` takes it where there is one. A backend keeps Pinocchio
``Data`` as scratch space, as the models do.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import pinocchio as pin

from .. import compiled
from .contacts import (CONTACT_ROWS, PLANAR_XZ, XZ_AXES, anchor_point, check_flat_contact_rank, constraint_set,
                       contact_reference_frame, point_contacts_redundant, singular_contacts_clause)
from .model import LOCAL, LWA, frame_id
from .point_rows import PointContactRows


class PinocchioContacts:
    """Contacts at ``frames`` as Pinocchio's rigid constraint models, in ``reference_frame`` axes, anchored at
    ``anchors`` (None: identity placements, which K_p = 0 makes irrelevant); ``data``: the Pinocchio data the
    solves run in (the owner's, which reads the forces and placements they leave)."""

    #: No row-selected contacts on this path.
    rows = None

    def __init__(self, model: pin.Model, data, frames: Sequence[str], contact_type: str, reference_frame, anchors,
                 kp: float, kd: float):
        self.model, self.data = model, data
        self.frames, self.contact_type, self.reference_frame = list(frames), contact_type, reference_frame
        self.cms, self.cds = constraint_set(model, self.frames, contact_type, reference_frame, anchors, kp, kd)
        pin.initConstraintDynamics(model, data, self.cms, self.cds)

    def compiled_node(self, B: np.ndarray, dt: float, semi_implicit: bool):
        """The compiled step and Jacobians of a mode on these contacts (:func:`rh_ddp.compiled.contact_node`), or
        None."""
        return compiled.contact_node(self.model, self.cms, B, dt, semi_implicit)

    def forward(self, q, v, tau) -> tuple[np.ndarray, np.ndarray]:
        """(v̇, λ): accelerations and the stacked forces in ``reference_frame`` axes."""
        a = pin.constraintDynamics(self.model, self.data, q, v, tau, self.cms, self.cds)
        return a.copy(), self.data.lambda_c.copy()

    def acceleration_derivatives(self, q, v, tau):
        """(v̇, ∂v̇/∂q (tangent), ∂v̇/∂v, ∂v̇/∂τ)."""
        a, _ = self.forward(q, v, tau)
        a_q, a_v, a_tau = (m.copy() for m in pin.computeConstraintDynamicsDerivatives(
            self.model, self.data, self.cms, self.cds)[:3])
        return a, a_q, a_v, a_tau

    def force_derivatives(self, q, v, tau):
        """(λ, ∂λ/∂q, ∂λ/∂v, ∂λ/∂τ): the stacked forces in the contact models' axes and their derivatives."""
        self.forward(q, v, tau)
        _, _, _, f_q, f_v, f_tau = (m.copy() for m in pin.computeConstraintDynamicsDerivatives(
            self.model, self.data, self.cms, self.cds))
        return self.data.lambda_c.copy(), f_q, f_v, f_tau

    def world_forces(self, q, lam) -> np.ndarray:
        """The stacked forces λ (of :meth:`forward` at q) per contact in world axes, (n, rows per contact)."""
        lam = lam.reshape(len(self.frames), CONTACT_ROWS[self.contact_type]).copy()
        if self.reference_frame == LOCAL:  # rotate each contact's force (and torque) from its frame to world axes
            pin.framesForwardKinematics(self.model, self.data, q)
            for i, f in enumerate(self.frames):
                rotation = self.data.oMf[frame_id(self.model, f)].rotation
                lam[i] = (lam[i].reshape(-1, 3) @ rotation.T).ravel()
        return lam

    def forces_along(self, node, X, U) -> np.ndarray | None:
        """The world forces (N, n·r) at the rows of X, U from the compiled ``node``, or None where it does not give
        them (6-D contacts, forces in LOCAL axes) or a row needs the per-node path."""
        if self.contact_type == "6d" or self.reference_frame != LWA:
            return None
        return node.forces_along(X, U, len(self.frames) * CONTACT_ROWS[self.contact_type])

    def velocity(self, q, v) -> np.ndarray:
        """Π v alone: the post-impact velocity of a rigid impact onto the contacts (restitution 0), without the
        derivatives :meth:`impulse` computes (a third of its time)."""
        pin.initConstraintDynamics(self.model, self.data, self.cms, self.cds)
        return pin.impulseDynamics(self.model, self.data, q, v, self.cms, self.cds, 0.0).copy()

    def impulse(self, q, v, derivatives: bool = True):
        """(Π v, ∂(Π v)/∂q at fixed v, Π) of a rigid impact onto the contacts (restitution 0)."""
        # Pinocchio 4.1: computeImpulseDynamicsDerivatives reads state that a previous impulse call leaves in
        # data (a second call at the same (q, v) gives a different, wrong ∂v̂/∂q); re-initialising the constraint
        # workspace first (about 1 µs) makes every call match finite differences.
        model, data = self.model, self.data
        pin.initConstraintDynamics(model, data, self.cms, self.cds)
        out = pin.impulseDynamics(model, data, q, v, self.cms, self.cds, 0.0).copy()
        pin.computeImpulseDynamicsDerivatives(model, data, self.cms, self.cds, 0.0)
        return out, data.ddq_dq.copy(), np.eye(model.nv) + data.ddq_dv

    def explain_non_finite(self, q) -> str | None:
        """The contacts named if they are singular at q (:func:`~rh_ddp.legged.contacts.singular_contacts_clause`)."""
        return singular_contacts_clause(self.model, self.frames, self.contact_type, q)


class RowContacts:
    """Contacts solved on the world rows of ``rows`` (:class:`~rh_ddp.legged.point_rows.PointContactRows`), with
    the Baumgarte gains K_p, K_d and the anchors (placements or planar points; None: velocity level)."""

    def __init__(self, rows: PointContactRows, contact_type: str, anchors, kp: float, kd: float):
        self.rows, self.contact_type = rows, contact_type
        self.kp, self.kd = kp, kd
        self.anchor_points = None if anchors is None else np.array(
            [anchor_point(a, contact_type) for a in anchors]).reshape(-1, 3)

    def compiled_node(self, B: np.ndarray, dt: float, semi_implicit: bool):
        """The compiled node of fixed rows (independent planar contacts), or None: rows chosen per call (Solo8's
        redundant feet) stay on the Python path."""
        rows = self.rows
        if rows.adaptive or not rows.nc:
            return None
        return compiled.rows_node(rows.model, rows.fids, rows.axes, self.anchor_points, self.kp, self.kd, B, dt,
                                  semi_implicit)

    def forward(self, q, v, tau) -> tuple[np.ndarray, np.ndarray]:
        """(v̇, λ): accelerations and the forces along the kept world rows."""
        a, lam = self.rows.forward(q, v, tau, self.kp, self.kd, self.anchor_points)[:2]
        return a, lam

    def acceleration_derivatives(self, q, v, tau):
        """(v̇, ∂v̇/∂q (tangent), ∂v̇/∂v, ∂v̇/∂τ)."""
        a, _, a_q, a_v, a_tau = self.rows.forward_derivatives(q, v, tau, self.kp, self.kd, self.anchor_points)
        return a, a_q, a_v, a_tau

    def _spread(self, n: int, columns: int) -> np.ndarray:
        """The (n·r, columns) map from the kept rows to each contact's world force (zero along a dropped redundant
        row; planar: x and z)."""
        expand = np.stack([self.rows.full_forces(e).ravel() for e in np.eye(columns)], axis=1).reshape(n, 3, -1)
        if self.contact_type == PLANAR_XZ:
            expand = expand[:, XZ_AXES]
        return expand.reshape(-1, columns)

    def force_derivatives(self, q, v, tau):
        """(f, ∂f/∂q, ∂f/∂v, ∂f/∂τ): the world forces per contact, stacked, and their derivatives (the
        implicit-function theorem on the KKT system's force rows)."""
        _, lam, l_q, l_v, l_tau = self.rows.forward_derivatives(q, v, tau, self.kp, self.kd, self.anchor_points,
                                                                forces=True)
        expand = self._spread(len(self.rows.fids), lam.size)
        return expand @ lam, expand @ l_q, expand @ l_v, expand @ l_tau

    def world_forces(self, q, lam) -> np.ndarray:
        """The kept rows' forces λ per contact in world axes: (n, 3), or (n, 2) for planar contacts."""
        full = self.rows.full_forces(lam)
        return full[:, XZ_AXES] if self.contact_type == PLANAR_XZ else full

    def forces_along(self, node, X, U) -> np.ndarray | None:
        """The world forces (N, n·r) at the rows of X, U from the compiled ``node`` (fixed rows), or None where a
        row needs the per-node path."""
        rows, n = self.rows, len(self.rows.fids)
        lam = node.forces_along(X, U, rows.nc)
        if lam is None:
            return None
        full = np.zeros((len(X), n, 3))
        full[:, :, rows.axes] = lam.reshape(len(X), n, len(rows.axes))
        return (full[:, :, XZ_AXES] if self.contact_type == PLANAR_XZ else full).reshape(len(X), -1)

    def velocity(self, q, v) -> np.ndarray:
        """Π v alone (:meth:`impulse`'s first output)."""
        return self.impulse(q, v, derivatives=False)[0]

    def impulse(self, q, v, derivatives: bool = True):
        """(Π v, ∂(Π v)/∂q at fixed v (None without ``derivatives``), Π)."""
        return self.rows.impulse(q, v, derivatives)[:3]

    def explain_non_finite(self, q) -> str | None:
        """None: the rows solved are independent by construction."""
        return None


def contact_backend(model: pin.Model, data, frames: Sequence[str], contact_type: str, reference_frame, anchors,
                    kp: float, kd: float) -> PinocchioContacts | RowContacts:
    """The backend for contacts at ``frames``: rows for planar contacts and for point contacts whose stacked
    Jacobian is rank-deficient (their independent rows), Pinocchio's own contact models where they apply
    (independent 3-D point contacts, 6-D contacts, which must be independent). ``reference_frame``: the axes of
    Pinocchio's models, None for the default (:func:`~rh_ddp.legged.contacts.contact_reference_frame`)."""
    if contact_type != "6d":
        axes = list(XZ_AXES) if contact_type == PLANAR_XZ else [0, 1, 2]
        redundant = point_contacts_redundant(model, frames, axes)
        if contact_type == PLANAR_XZ:  # independent planar contacts keep both rows (and skip choosing them)
            return RowContacts(PointContactRows(model, frames, axes, adaptive=redundant), contact_type, anchors,
                               kp, kd)
        if redundant:
            return RowContacts(PointContactRows(model, frames, axes), contact_type, anchors, kp, kd)
    else:
        check_flat_contact_rank(model, frames)
    return PinocchioContacts(model, data, frames, contact_type, contact_reference_frame(contact_type, reference_frame),
                             anchors, kp, kd)
