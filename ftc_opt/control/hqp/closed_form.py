"""Equality-constrained QPs in closed form, as CasADi expressions (for compiled assemblies).

For a level ``minimise ½ zᵀ H z + gᵀ z  s.t.  E z = b`` with H symmetric positive definite,
the KKT conditions H z + g + Eᵀ λ = 0, E z = b give, with H = L Lᵀ (Cholesky),

    z̄ = −H⁻¹ g,   W = H⁻¹ Eᵀ,   S = E W + diag(p),   S λ = E z̄ − b,   z = z̄ − W λ.

Rows that are switched off have E_j = 0, b_j = 0 and a pad p_j = 1, which makes λ_j = 0: one
expression then serves every set of active equality rows up to a fixed number (the failed
joints' rows of a hierarchical QP, say). S is positive definite when the active rows of E are
linearly independent; otherwise its Cholesky factor takes the square root of a non-positive
number and the solution is NaN, which every feasibility test below reads as "no".

When such a z also satisfies a QP's inequalities, it is that QP's optimum (convexity: the KKT
conditions hold with zero multipliers on the inequalities), which is what
:class:`~.compiled_gfs.CompiledGfsHqp` uses to skip the QP solver on most ticks. The KKT
residual ‖(H z + g + Eᵀ λ, E z − b)‖∞ is returned so that a caller can hold the closed form to
the same tolerance as its QP solver (rounding grows with the condition of H and S).
"""

from __future__ import annotations

import casadi as ca


def cholesky(H: ca.SX) -> ca.SX:
    """Lower-triangular L with L Lᵀ = H (H symmetric; only its lower triangle is read). A
    matrix that is not positive definite gives NaN entries (the square root of a negative)."""
    n = H.shape[0]
    L = ca.SX.zeros(n, n)
    for j in range(n):
        s = H[j, j] - sum((L[j, i] * L[j, i] for i in range(j)), ca.SX(0))
        L[j, j] = ca.sqrt(s)
        for r in range(j + 1, n):
            t = H[r, j] - sum((L[r, i] * L[j, i] for i in range(j)), ca.SX(0))
            L[r, j] = t / L[j, j]
    return L


def cholesky_solve(L: ca.SX, B: ca.SX) -> ca.SX:
    """X with L Lᵀ X = B, by forward then backward substitution (B: n × m)."""
    n, m = B.shape
    Y = ca.SX.zeros(n, m)
    for i in range(n):
        Y[i, :] = (B[i, :] - ca.mtimes(L[i, :i], Y[:i, :])) / L[i, i] if i else B[i, :] / L[i, i]
    X = ca.SX.zeros(n, m)
    for i in reversed(range(n)):
        rest = ca.mtimes(L[i + 1 :, i].T, X[i + 1 :, :]) if i < n - 1 else ca.SX.zeros(1, m)
        X[i, :] = (Y[i, :] - rest) / L[i, i]
    return X


def equality_qp(H: ca.SX, g: ca.SX, E: ca.SX, b: ca.SX, pad: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """(z, λ, residual) of ``min ½ zᵀHz + gᵀz s.t. E z = b`` (module docstring): E is m × n,
    ``pad`` (m) is 1 on rows switched off (whose E row and b entry must be 0) and 0 on the
    others; ``residual`` is the KKT residual's ∞-norm."""
    n, m = H.shape[0], E.shape[0]
    L = cholesky(H)
    Y = cholesky_solve(L, ca.horzcat(-g, E.T))
    z_bar, W = Y[:, 0], Y[:, 1:]
    S = ca.mtimes(E, W) + ca.diag(pad)
    lam = cholesky_solve(cholesky(S), ca.mtimes(E, z_bar) - b)
    z = z_bar - ca.mtimes(W, lam)
    dual = ca.mtimes(H, z) + g + ca.mtimes(E.T, lam)
    primal = ca.mtimes(E, z) - b
    residual = ca.fmax(ca.mmax(ca.fabs(dual)), ca.mmax(ca.fabs(primal)) if m else 0.0)
    assert z.shape == (n, 1)
    return z, lam, residual


def all_true(flags: ca.SX) -> ca.SX:
    """1 when every entry of a 0/1 vector is 1, else 0 (NaN comparisons are 0 already)."""
    out = ca.SX(1)
    for i in range(flags.numel()):
        out = out * flags[i]
    return out
