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
conditions hold with zero multipliers on the inequalities). Bounds on z are handled by
guessing the active ones (:func:`box_qp`): held bounds are equality rows whose multipliers must
have the sign of an active bound. :class:`~.compiled_gfs.CompiledGfsHqp` uses this to skip the
QP solver on most ticks. The KKT residual ‖(H z + g + Eᵀ λ, E z − b)‖∞ is returned so that a
caller can hold the closed form to the same tolerance as its QP solver (rounding grows with the
condition of H and S).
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


def _solve_rows(
    H: ca.SX, g: ca.SX, z_bar: ca.SX, W: ca.SX, E: ca.SX, b: ca.SX, pad: ca.SX
) -> tuple[ca.SX, ca.SX, ca.SX]:
    """(z, λ, residual) from z̄ = −H⁻¹g and W = H⁻¹Eᵀ (module docstring)."""
    S = ca.mtimes(E, W) + ca.diag(pad)
    lam = cholesky_solve(cholesky(S), ca.mtimes(E, z_bar) - b)
    z = z_bar - ca.mtimes(W, lam)
    return z, lam, _residual(H, g, E, b, z, lam)


def _residual(H: ca.SX, g: ca.SX, E: ca.SX, b: ca.SX, z: ca.SX, lam: ca.SX) -> ca.SX:
    """‖(H z + g + Eᵀλ, E z − b)‖∞."""
    dual = ca.mtimes(H, z) + g + ca.mtimes(E.T, lam)
    primal = ca.mtimes(E, z) - b
    return ca.fmax(ca.mmax(ca.fabs(dual)), ca.mmax(ca.fabs(primal)) if E.shape[0] else 0.0)


def equality_qp(H: ca.SX, g: ca.SX, E: ca.SX, b: ca.SX, pad: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """(z, λ, residual) of ``min ½ zᵀHz + gᵀz s.t. E z = b`` (module docstring): E is m × n,
    ``pad`` (m) is 1 on rows switched off (whose E row and b entry must be 0) and 0 on the
    others; ``residual`` is the KKT residual's ∞-norm."""
    Y = cholesky_solve(cholesky(H), ca.horzcat(-g, E.T))
    return _solve_rows(H, g, Y[:, 0], Y[:, 1:], E, b, pad)


def box_qp(
    H: ca.SX,
    g: ca.SX,
    E: ca.SX,
    b: ca.SX,
    pad: ca.SX,
    lb: ca.SX,
    ub: ca.SX,
    rounds: int,
    tolerance: float,
) -> tuple[ca.SX, ca.SX, ca.SX]:
    """(z, residual, ok) for ``min ½ zᵀHz + gᵀz s.t. E z = b, lb ≤ z ≤ ub`` by guessing which
    bounds are active (E, b, pad as :func:`equality_qp`; ±∞ bounds allowed).

    Round 0 takes no bound active. Each of the ``rounds`` further rounds holds at their bound
    the variables that the previous round put past one, keeps the bounds it held whose
    multiplier has the sign of an active bound (μ ≥ 0 on an upper bound, ≤ 0 on a lower one)
    and releases the others. A round is the QP's optimum when its KKT residual is within
    ``tolerance``, every variable is within its bounds and every held bound's multiplier has
    the right sign: these are the KKT conditions of the box-constrained problem, which are
    sufficient since it is convex. ``z`` is the first such round's solution and ``ok`` = 1,
    or, when no round is, the last round's and ``ok`` = 0 (the caller then needs a QP solver).
    """
    n, m = H.shape[0], E.shape[0]
    Y = cholesky_solve(cholesky(H), ca.horzcat(-g, E.T, ca.DM.eye(n)))
    z_bar, W_E, H_inv = Y[:, 0], Y[:, 1 : 1 + m], Y[:, 1 + m :]
    up, lo = ca.SX.zeros(n), ca.SX.zeros(n)
    found: list[tuple[ca.SX, ca.SX, ca.SX]] = []
    for r in range(rounds + 1):
        if r == 0:
            z, lam, res = _solve_rows(H, g, z_bar, W_E, E, b, pad)
            mu = ca.SX.zeros(n)
        else:
            held = up + lo
            bound = ca.if_else(up > 0.5, ub, ca.if_else(lo > 0.5, lb, 0.0))
            E_r, b_r = ca.vertcat(E, ca.diag(held)), ca.vertcat(b, bound)
            W = ca.horzcat(W_E, ca.mtimes(H_inv, ca.diag(held)))
            z, lam, _ = _solve_rows(H, g, z_bar, W, E_r, b_r, ca.vertcat(pad, 1.0 - held))
            z = ca.if_else(held > 0.5, bound, z)  # exactly at the bounds it holds
            mu = lam[m:]
            res = _residual(H, g, E_r, b_r, z, lam)
        signs = ca.if_else(up > 0.5, mu >= 0, 1.0) * ca.if_else(lo > 0.5, mu <= 0, 1.0)
        ok = all_true(ca.vertcat(res <= tolerance, lb <= z, z <= ub, signs))
        found.append((ok, z, res))
        up = ca.if_else(up > 0.5, mu >= 0, z > ub)
        lo = ca.if_else(lo > 0.5, mu <= 0, z < lb)
    ok, z, res = found[-1]
    for ok_r, z_r, res_r in reversed(found[:-1]):
        z, res = ca.if_else(ok_r > 0.5, z_r, z), ca.if_else(ok_r > 0.5, res_r, res)
        ok = ca.fmax(ok, ok_r)
    return z, res, ok


def all_true(flags: ca.SX) -> ca.SX:
    """1 when every entry of a 0/1 vector is 1, else 0 (NaN comparisons are 0 already)."""
    out = ca.SX(1)
    for i in range(flags.numel()):
        out = out * flags[i]
    return out
