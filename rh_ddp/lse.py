r"""Log-sum-exp, softmax, and the worst-case quadratic over-approximation at a reset (paper §3.3, §4.1).

For y in R^v, eq. (12)–(13):

.. math::  \mathrm{LSE}_\alpha(y) = \tfrac1\alpha \log \textstyle\sum_i e^{\alpha y_i}, \qquad
           \mathrm{LSE}_\alpha(y) - \tfrac{\log v}{\alpha} \le \max_i y_i < \mathrm{LSE}_\alpha(y)

For quadratics :math:`h_i(\delta x) = \tfrac12 \delta x^\top A \delta x + B_i \delta x + C_i` with a shared A,
eq. (14) gives, at δx = 0 (DH(0) = B, rows B_i; s = softmax(αC)):

.. math::  \nabla \mathrm{LSE} = B^\top s, \qquad
           \nabla^2 \mathrm{LSE} = \alpha B^\top(\mathrm{diag}\, s - s s^\top) B + A =: M + A

and the quadratic of eqs. (22)–(23),

.. math::  q(\delta x) = \mathrm{LSE}_\alpha(C) + V_x^{-\top}\delta x + \tfrac12 \delta x^\top (A + M + \beta I)\delta x,

is made an over-approximation of every h_i by β. Two rules for β:

* ``paper``: eq. (24), :math:`\beta = \max_i \|V_x^- - B_i^\top\|^2 / (2 g_i)` with gaps
  :math:`g_i = \mathrm{LSE}_\alpha(C) - C_i`.
* ``tight``: the exact condition (docs/design.md). With :math:`r_i = V_x^- - B_i^\top`,
  :math:`q - h_i = g_i + r_i^\top \delta x + \tfrac12 \delta x^\top (M + \beta I) \delta x`, so q ≥ h_i everywhere iff
  :math:`r_i \in \mathrm{range}(M + \beta I)` and :math:`r_i^\top (M+\beta I)^+ r_i \le 2 g_i`. We take the smallest
  such β ≥ 0. Because M ⪰ 0, :math:`r_i^\top (M+\beta I)^{-1} r_i \le \|r_i\|^2/\beta`, so tight β ≤ paper β.

Everything is computed shifted by max C (αC can be in the thousands) and the gaps in the log domain: when the
softmax saturates, both the numerator of eq. (24) and g_i underflow, and that term's limit is 0.

:func:`worst_case_value` (and :func:`lse_gaps`) run compiled, :func:`rh_ddp.kernels.worst_case_kernel`: the
package's one implementation of eqs. (22)–(24), the tight β's bisection included (a numpy version is kept in
``tests/reference_kernels.py`` as the tests' oracle). :mod:`rh_ddp.kernels`, and numba with it, is imported on the
first call, not by ``import rh_ddp``. :func:`log_sum_exp`, :func:`softmax` and :func:`lse_quadratic` are plain
numpy.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

BETA_RULES = ("tight", "paper")


@cache
def _kernels():
    """:mod:`rh_ddp.kernels`, imported by the first call (numba with it) and then kept: the worst-case update runs
    once a backward pass, and an import statement in it would cost as much as its kernel."""
    from . import kernels

    return kernels


def log_sum_exp(y: np.ndarray, alpha: float) -> float:
    """LSE_α(y), eq. (12), stable for any α·y."""
    y = np.asarray(y, dtype=float)
    y_max = y.max()
    return float(y_max + np.log(np.exp(alpha * (y - y_max)).sum()) / alpha)


def softmax(y: np.ndarray, alpha: float) -> np.ndarray:
    """SM_α(y)_i = exp(α y_i) / Σ_j exp(α y_j), stable for any α·y."""
    z = alpha * (np.asarray(y, dtype=float) - np.max(y))
    e = np.exp(z)
    return e / e.sum()


def lse_gaps(C: np.ndarray, alpha: float) -> np.ndarray:
    """g_i = LSE_α(C) - C_i = (1/α) log Σ_j exp(α (C_j - C_i)), in the log domain (≥ 0, exact near 0)."""
    return _kernels().lse_gaps(np.ascontiguousarray(C, dtype=float), float(alpha))


def lse_quadratic(A, B, C, x, alpha: float):
    """LSE_α(H)(x), its gradient and Hessian for h_i(x) = ½x'Ax + B_i x + C_i (eq. 14), at any x.

    Returns (value, gradient (nx,), Hessian (nx, nx)); used by tests and by the surrogate at δx = 0.
    """
    A, B, C, x = (np.asarray(a, dtype=float) for a in (A, B, C, x))
    H = 0.5 * x @ A @ x + B @ x + C
    DH = x @ A + B  # rows: h_i_x(x)'
    s = softmax(H, alpha)
    grad = DH.T @ s
    hess = alpha * DH.T @ (np.diag(s) - np.outer(s, s)) @ DH + A
    return log_sum_exp(H, alpha), grad, hess


@dataclass
class WorstCaseQuadratic:
    """The quadratic of eq. (22): value offset ``lse0`` = LSE_α(C), gradient ``V_x``, Hessian ``V_xx``, and the
    quantities behind it (softmax weights ``s``, ``beta``, gaps)."""

    lse0: float
    V_x: np.ndarray
    V_xx: np.ndarray
    s: np.ndarray
    beta: float
    gaps: np.ndarray


def worst_case_value(A: np.ndarray, B: np.ndarray, C: np.ndarray, alpha: float, beta_rule: str = "tight"
                     ) -> WorstCaseQuadratic:
    """Eqs. (22)–(24): the quadratic over-approximation of max_i h_i about δx = 0, with β by ``beta_rule``.

    A (nx, nx) shared Hessian, B (v, nx) rows B_i, C (v,) constants, as in eq. (18). One compiled call,
    :func:`rh_ddp.kernels.worst_case_kernel`.
    """
    if beta_rule not in BETA_RULES:
        raise ValueError(f"beta_rule must be one of {BETA_RULES}, got {beta_rule!r}.")
    f64 = np.ascontiguousarray
    lse0, V_x, V_xx, s, beta, gaps = _kernels().worst_case_kernel(f64(A, dtype=float), f64(B, dtype=float),
                                                                  f64(C, dtype=float), float(alpha),
                                                                  beta_rule == "paper")
    return WorstCaseQuadratic(float(lse0), V_x, V_xx, s, float(beta), gaps)
