"""Log-sum-exp (eqs. 12–14), and the worst-case quadratic over-approximation with both beta rules (eqs. 22–24).

Every property is checked on the package's implementation: ``rh_ddp.lse.worst_case_value`` runs the compiled
kernel of rh_ddp.kernels (its numpy oracle, tests/reference_kernels.py, is compared with it in test_fast_path.py).
"""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rh_ddp.kernels import beta_paper
from rh_ddp.lse import lse_gaps, lse_quadratic, log_sum_exp, softmax, worst_case_value
from rh_ddp.numdiff import central_difference


@given(st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=20), st.floats(1e-3, 1e4))
def test_lse_bounds_eq13(y, alpha):
    y = np.array(y)
    lse = log_sum_exp(y, alpha)
    # LSE - log(v)/alpha <= max y <= LSE (equality on the right only in floating point saturation)
    assert lse - math.log(len(y)) / alpha <= y.max() + 1e-9 * (1 + abs(y.max()))
    assert y.max() <= lse + 1e-12 * (1 + abs(lse))
    # and LSE is eq. (12) itself, not merely something in the band (max y is in it): LSE - max y is
    # log(Σ exp(α(y_i - max y)))/α, summed here exactly (math.fsum) in the stable form
    top = float(y.max())
    gap = math.log(math.fsum(math.exp(alpha * (yi - top)) for yi in y)) / alpha
    assert lse - top == pytest.approx(gap, rel=1e-9, abs=1e-12 * (1 + abs(top)))


@pytest.mark.parametrize("alpha", [0.01, 1.0, 30.0])
def test_lse_bounds_are_reached_and_strict_eq13(alpha):
    """The upper end of the band, max y + log(v)/α, is reached when the v values are equal; where they differ,
    max y < LSE < max y + log(v)/α strictly (so neither max(y) nor the upper bound passes for LSE)."""
    for v in (1, 2, 5):
        assert log_sum_exp(np.full(v, 2.5), alpha) == pytest.approx(2.5 + math.log(v) / alpha, rel=1e-13)
    y = np.array([1.0, 0.6, -0.3])
    lse = log_sum_exp(y, alpha)
    assert y.max() + 1e-9 < lse < y.max() + math.log(len(y)) / alpha - 1e-9
    assert lse == pytest.approx(1.0 + math.log1p(math.exp(-0.4 * alpha) + math.exp(-1.3 * alpha)) / alpha,
                                rel=1e-13)


def test_lse_stable_for_huge_alpha_times_c():
    C = np.array([3000.0, 2999.0, -5000.0])
    alpha = 10.0  # alpha*C = 30000: exp would overflow by far
    assert math.isclose(log_sum_exp(C, alpha), 3000.0 + math.log1p(math.exp(-10.0)) / alpha, rel_tol=1e-14)
    s = softmax(C, alpha)
    assert np.all(np.isfinite(s)) and math.isclose(s.sum(), 1.0, rel_tol=1e-14)
    gaps = lse_gaps(C, alpha)
    assert np.all(np.isfinite(gaps)) and np.all(gaps >= 0)
    assert math.isclose(gaps[0], math.log1p(math.exp(-10.0)) / alpha, rel_tol=1e-12)


def test_beta_finite_when_softmax_saturates():
    rng = np.random.default_rng(0)
    nx = 4
    A = np.eye(nx) * 3.0
    B = rng.normal(size=(3, nx))
    C = np.array([0.0, -800.0, -900.0])
    for alpha in (1.0, 10.0, 1e3):  # alpha*gap up to 9e5: s = (1, 0, 0) exactly
        for rule in ("paper", "tight"):
            wc = worst_case_value(A, B, C, alpha, rule)
            assert np.isfinite(wc.beta) and np.all(np.isfinite(wc.V_xx)) and np.all(np.isfinite(wc.V_x))
            assert np.allclose(wc.V_x, B[0])


def test_lse_gradient_and_hessian_eq14_against_finite_differences():
    rng = np.random.default_rng(1)
    for v, nx, alpha in [(2, 2, 1.0), (5, 3, 0.3), (8, 6, 2.0)]:
        L = rng.normal(size=(nx, nx))
        A = L @ L.T + np.eye(nx)
        B, C, x = rng.normal(size=(v, nx)), rng.normal(size=v), rng.normal(size=nx)
        value, grad, hess = lse_quadratic(A, B, C, x, alpha)
        grad_fd = central_difference(lambda z: np.array([lse_quadratic(A, B, C, z, alpha)[0]]), x, 1e-5)[0]
        hess_fd = central_difference(lambda z: lse_quadratic(A, B, C, z, alpha)[1], x, 1e-5)
        assert np.allclose(grad, grad_fd, rtol=1e-7, atol=1e-7)
        assert np.allclose(hess, hess_fd, rtol=1e-6, atol=1e-6)
        H = 0.5 * x @ A @ x + B @ x + C
        assert math.isclose(value, log_sum_exp(H, alpha))


@st.composite
def quadratic_families(draw):
    """v quadratics h_i = ½x'Ax + B_i x + C_i with a shared A > 0, on random scales."""
    v = draw(st.integers(2, 16))
    nx = draw(st.integers(1, 8))
    seed = draw(st.integers(0, 2**31 - 1))
    scale_B = draw(st.sampled_from([1e-3, 1.0, 1e2]))
    scale_C = draw(st.sampled_from([1e-3, 1.0, 1e2, 1e4]))
    alpha = draw(st.sampled_from([1e-3, 0.1, 1.0, 10.0, 1e3]))
    rng = np.random.default_rng(seed)
    L = rng.normal(size=(nx, nx))
    A = L @ L.T + 1e-2 * np.eye(nx)
    B = scale_B * rng.normal(size=(v, nx))
    C = scale_C * rng.normal(size=v)
    return A, B, C, alpha


def _min_gap(wc, A, B, C):
    """min over dx and i of q(dx) - h_i(dx), and the size of the values compared there.

    q - h_i = g_i + r_i'dx + ½dx'(V_xx - A)dx is minimised in closed form. The minimiser can lie far out (at
    |dx| ~ |r|/β), where q and h_i are huge; a difference below the rounding of those values is no violation,
    so the second output, max(|q|, |h_i|) at the minimiser, sets the tolerance.
    """
    H = wc.V_xx - A
    worst, size = math.inf, 0.0
    for i in range(len(C)):
        gap0 = wc.lse0 - C[i]
        r = wc.V_x - B[i]
        if np.linalg.matrix_rank(H) < len(r):
            # on a singular H the minimum is -inf unless r lies in its range
            sol, *_ = np.linalg.lstsq(H, r, rcond=None)
            if np.linalg.norm(H @ sol - r) > 1e-8 * (1 + np.linalg.norm(r)):
                return -math.inf, 0.0
        else:
            sol = np.linalg.solve(H, r)
        gap = gap0 - 0.5 * r @ sol
        if gap < worst:
            dx = -sol
            q = wc.lse0 + wc.V_x @ dx + 0.5 * dx @ wc.V_xx @ dx
            h = 0.5 * dx @ A @ dx + B[i] @ dx + C[i]
            worst, size = gap, max(abs(q), abs(h), 0.5 * abs(dx) @ np.abs(A) @ abs(dx))
    return worst, size


@given(quadratic_families())
def test_property_both_beta_rules_over_approximate_every_h_i(family):
    A, B, C, alpha = family
    for rule in ("tight", "paper"):
        wc = worst_case_value(A, B, C, alpha, rule)
        # Relative to the size of the numbers involved: V_xx - A loses digits when A dwarfs the LSE curvature.
        scale = 1.0 + np.abs(C).max() + np.abs(B).max() ** 2 + wc.gaps.max() * 100
        assert np.isfinite(wc.beta) and wc.beta >= 0
        gap, size = _min_gap(wc, A, B, C)
        assert gap >= -1e-7 * scale - 1e-13 * size, rule
        # and on random points, directly
        rng = np.random.default_rng(0)
        for dx in rng.normal(size=(20, A.shape[0])) * rng.choice([1e-3, 1.0, 1e3], size=(20, 1)):
            q = wc.lse0 + wc.V_x @ dx + 0.5 * dx @ wc.V_xx @ dx
            h = 0.5 * dx @ A @ dx + B @ dx + C
            assert q >= h.max() - 1e-7 * (scale + abs(q)), rule


@given(quadratic_families())
def test_property_tight_beta_never_exceeds_paper_beta(family):
    A, B, C, alpha = family
    tight = worst_case_value(A, B, C, alpha, "tight").beta
    paper = worst_case_value(A, B, C, alpha, "paper").beta
    assert tight <= paper * (1 + 1e-9) + 1e-300


def test_tight_beta_is_the_smallest():
    # With a smaller beta than the tight one, some h_i pokes above q.
    rng = np.random.default_rng(3)
    A = np.eye(3)
    B = rng.normal(size=(4, 3)) * 5
    C = np.array([0.0, -0.1, -3.0, -6.0])
    wc = worst_case_value(A, B, C, 5.0, "tight")
    assert wc.beta > 0
    shrunk = type(wc)(wc.lse0, wc.V_x, wc.V_xx - 0.01 * wc.beta * np.eye(3), wc.s, 0.99 * wc.beta, wc.gaps)
    assert _min_gap(shrunk, A, B, C)[0] < 0
    assert _min_gap(wc, A, B, C)[0] >= -1e-9


def test_paper_beta_formula_eq24():
    r = np.array([[1.0, 2.0], [0.0, 0.0], [3.0, 0.0]])
    gaps = np.array([0.5, 0.0, 2.0])
    # term 0: 5/1 = 5; term 1: 0/0 -> 0 (saturated limit); term 2: 9/4
    assert beta_paper(r, gaps) == pytest.approx(5.0)
