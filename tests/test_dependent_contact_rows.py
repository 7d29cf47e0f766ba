"""Contacts whose stacked Jacobian has dependent rows (Solo8's four feet: legs that cannot move sideways leave the
feet's sideways velocities two or three base coordinates): the least-energy inverse J⁺, the projection P = J⁺J and
the constrained inverse inertia are those of J's own rank (rh_ddp.legged.contacts.independent_rows), not of a
pseudo-inverse of J M⁻¹ Jᵀ that keeps its rounding-level singular values.

Found from outside: on a Solo8 landing nobody here tuned, `rh-ddp simulate` reported RH-DDP's contact-consistent
stance gains acting on the feet's velocity with 7.9e5 N·m per m/s and on their displacement with 3.3e8 N·m per m
(HS-DDP's: 3e-14 and 184), and the stored projection had removed a direction of rounding noise from the gains. The
two configurations below are stance nodes of that plan, where J's two smallest singular values were 2.8e-8 and
1e-16 and the old inverse's entries 7.6e6 and 8.5e6."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.linalg import orth

from rh_ddp.legged.contact_feedback import contact_jacobian, contact_velocity_maps, off_contact_velocity
from rh_ddp.legged.contacts import RANK_TOL, independent_rows, least_energy_inverse

FEET = ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]
PLAN_STANCE = [
    [0.04334039017163721, -5.6658848872254434e-08, 0.22828097701079436, -1.228305161600886e-07,
     0.0016346272527843163, 8.126964789680625e-08, 0.9999986639959689, 0.8321157936898679, -1.641442674523259,
     0.8321153529151084, -1.6414419575131465, -0.7829160569457276, 1.6310596902403367, -0.782916672102444,
     1.631059031027493],
    [0.042910579247748735, -6.141668337042346e-08, 0.2286467220315624, -1.1192258814662655e-07,
     0.0014915967521343502, 8.12966553439158e-08, 0.9999988875689363, 0.8286232010179465, -1.6378298852442494,
     0.8286227886723815, -1.6378292225959394, -0.7833121160001032, 1.6284499786476743, -0.7833127541064481,
     1.6284493711343193],
]


@pytest.fixture(scope="module")
def solo8():
    example_robot_data = pytest.importorskip("example_robot_data")
    return example_robot_data.load("solo8").model


def _configurations(model):
    """The plan's two stance nodes, the standing posture on a level base, and postures that break the feet's
    coplanarity (rank 11) or keep it (rank 10)."""
    rng = np.random.default_rng(8)
    q0 = np.asarray(PLAN_STANCE[0])
    out = [np.asarray(q) for q in PLAN_STANCE]
    for t in range(6):
        dq = np.zeros(model.nv)
        if t % 2:   # every joint its own: generic
            dq[6:] = 0.2 * rng.standard_normal(model.nv - 6)
            dq[:6] = 0.05 * rng.standard_normal(6)
        else:       # the same angles on every leg, the base moved and yawed only: the feet stay coplanar
            dq[6:] = np.tile(0.2 * rng.standard_normal(2), 4)
            dq[[0, 1, 2, 5]] = 0.05 * rng.standard_normal(4)
        out.append(pin.integrate(model, q0, dq))
    return out


def _mass_and_jacobian(model, q):
    data = model.createData()
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    return M, contact_jacobian(model, data, q, FEET, "3d")


def _oracle_projection(M, J):
    """The M-orthogonal projection onto the motions J sees, from an orthonormal basis of J's row space (scipy's
    orth, cut at the same relative singular value): P = M⁻¹B(BᵀM⁻¹B)⁻¹Bᵀ, B = orth(Jᵀ)."""
    B = orth(J.T, rcond=RANK_TOL)
    MiB = np.linalg.solve(M, B)
    return MiB @ np.linalg.solve(B.T @ MiB, B.T)


def test_the_ranks_are_the_robots_own(solo8):
    ranks = [np.linalg.matrix_rank(independent_rows(_mass_and_jacobian(solo8, q)[1])[0])
             for q in _configurations(solo8)]
    assert ranks[:2] == [10, 10]          # the plan's nodes: feet on a flat ground
    assert set(ranks[2::2]) == {10} and set(ranks[3::2]) == {11}
    A, T = independent_rows(np.eye(3))
    assert A.shape == (3, 3) and np.array_equal(T, np.eye(3))   # independent rows: A itself


def test_the_least_energy_inverse_is_bounded_and_its_projection_is_the_row_spaces(solo8):
    for q in _configurations(solo8):
        M, J = _mass_and_jacobian(solo8, q)
        J_plus = least_energy_inverse(M, J)
        assert np.abs(J_plus).max() < 100.0            # the old inverse: 7.6e6 at the plan's first node
        P = J_plus @ J
        np.testing.assert_allclose(P, _oracle_projection(M, J), atol=1e-9)
        np.testing.assert_allclose(P @ P, P, atol=1e-9)
        np.testing.assert_allclose(M @ P, (M @ P).T, atol=1e-9)    # M-orthogonal
        np.testing.assert_allclose(J_plus @ J @ J_plus, J_plus, atol=1e-9)
        _, _, P_maps = contact_velocity_maps(solo8, q, FEET, "3d")
        np.testing.assert_allclose(P_maps, P, atol=1e-12)


def test_projected_gains_do_not_act_on_the_contacts_velocity_and_keep_the_rest(solo8):
    """K_v (I − P) on a gain of rh-ddp's size: nothing on the contacts' least-energy velocities J⁺, the solver's
    law on every velocity the contacts allow (J's null space, scipy's null_space)."""
    from scipy.linalg import null_space

    rng = np.random.default_rng(3)
    nv = solo8.nv
    for q in _configurations(solo8):
        M, J = _mass_and_jacobian(solo8, q)
        K = rng.standard_normal((8, 2 * nv)) * 20.0
        out = off_contact_velocity(solo8, q, K, FEET, "3d")
        Kv = out[:, nv:]
        assert np.abs(Kv @ least_energy_inverse(M, J)).max() < 1e-9 * np.abs(K).max()
        N = null_space(J, rcond=RANK_TOL)
        np.testing.assert_allclose(Kv @ N, K[:, nv:] @ N, atol=1e-9 * np.abs(K).max())
        np.testing.assert_array_equal(out[:, :nv], K[:, :nv])


def test_the_joints_inverse_inertia_under_dependent_contacts(solo8):
    """W = Bᵀ M_c⁻¹ B with M_c⁻¹ = (I − P) M⁻¹ (rh_ddp.legged.tasks.joint_inverse_inertia, the PD warm start's
    metric): symmetric, positive semi-definite, and the oracle's."""
    from rh_ddp.legged.dynamics import ContactDynamics
    from rh_ddp.legged.tasks import joint_inverse_inertia

    mode = ContactDynamics(solo8, FEET, dt=0.01)
    B = mode.B
    for q in _configurations(solo8):
        M, J = _mass_and_jacobian(solo8, q)
        W = joint_inverse_inertia(mode, q, B)
        expected = B.T @ (np.eye(solo8.nv) - _oracle_projection(M, J)) @ np.linalg.inv(M) @ B
        np.testing.assert_allclose(W, 0.5 * (expected + expected.T), atol=1e-8)
        assert np.linalg.eigvalsh(W).min() > -1e-9
