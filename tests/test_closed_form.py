"""The closed-form equality-constrained QP (ftc_opt.control.hqp.closed_form) against NumPy's
Cholesky and a direct solve of the KKT system, on random problems."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from ftc_opt.control.hqp.closed_form import all_true, box_qp, cholesky, cholesky_solve, equality_qp

N, M = 6, 4


def _function() -> ca.Function:
    H, g = ca.SX.sym("H", N, N), ca.SX.sym("g", N)
    E, b, pad = ca.SX.sym("E", M, N), ca.SX.sym("b", M), ca.SX.sym("pad", M)
    z, lam, res = equality_qp(H, g, E, b, pad)
    return ca.Function("eq_qp", [H, g, E, b, pad], [z, lam, res])


def test_cholesky_and_its_solve_are_numpys() -> None:
    rng = np.random.default_rng(0)
    X = rng.standard_normal((N, N))
    H = X @ X.T + 0.1 * np.eye(N)
    B = rng.standard_normal((N, 3))
    Hs, Bs = ca.SX.sym("H", N, N), ca.SX.sym("B", N, 3)
    f = ca.Function("f", [Hs, Bs], [cholesky(Hs), cholesky_solve(cholesky(Hs), Bs)])
    L, Xs = (np.array(o) for o in f(H, B))
    np.testing.assert_allclose(L, np.linalg.cholesky(H), atol=1e-12)
    np.testing.assert_allclose(Xs, np.linalg.solve(H, B), atol=1e-10)


@pytest.mark.parametrize("active", [(), (0,), (1, 3), (0, 1, 2, 3)])
def test_equality_qp_solves_the_kkt_system_of_its_active_rows(active: tuple[int, ...]) -> None:
    """Rows switched off (pad 1, zero row) have no effect and a zero multiplier; the others
    hold, with the multipliers of the KKT system solved directly."""
    f = _function()
    rng = np.random.default_rng(len(active))
    on = np.zeros(M)
    on[list(active)] = 1.0
    for _ in range(5):
        X = rng.standard_normal((N, N))
        H = X @ X.T + 1e-3 * np.eye(N)
        g, E, b = rng.standard_normal(N), rng.standard_normal((M, N)), rng.standard_normal(M)
        E, b = E * on[:, None], b * on
        z, lam, res = (np.array(o).ravel() for o in f(H, g, E, b, 1.0 - on))
        Ea = E[on > 0]
        n_a = Ea.shape[0]
        K = np.block([[H, Ea.T], [Ea, np.zeros((n_a, n_a))]])
        sol = np.linalg.solve(K, np.concatenate([-g, b[on > 0]]))
        np.testing.assert_allclose(z, sol[:N], atol=1e-9)
        np.testing.assert_allclose(lam[on > 0], sol[N:], atol=1e-9)
        np.testing.assert_array_equal(lam[on == 0], 0.0)
        assert res[0] < 1e-10


def test_dependent_rows_give_nan_not_a_wrong_answer() -> None:
    """Two equal active rows make S singular: the solution is NaN, which every feasibility
    test reads as "no", rather than a finite point that violates a row."""
    f = _function()
    rng = np.random.default_rng(5)
    X = rng.standard_normal((N, N))
    H = X @ X.T + np.eye(N)
    E = np.zeros((M, N))
    E[0] = E[1] = rng.standard_normal(N)
    z, _, res = (np.array(o).ravel() for o in f(H, rng.standard_normal(N), E, np.zeros(M),
                                               np.array([0.0, 0.0, 1.0, 1.0])))  # fmt: skip
    assert not np.isfinite(z).all() or not res[0] <= 1e-7


def test_all_true() -> None:
    x = ca.SX.sym("x", 3)
    f = ca.Function("f", [x], [all_true(x <= 1.0)])
    assert float(f([0.0, 1.0, -2.0])) == 1.0
    assert float(f([0.0, 1.5, -2.0])) == 0.0
    assert float(f([0.0, np.nan, -2.0])) == 0.0


def test_box_qp_is_the_box_constrained_optimum_when_it_says_so() -> None:
    """On random problems with one equality row and bounds that cut the unconstrained optimum,
    a result flagged ok is DAQP's optimum of the box-constrained QP (none is flagged ok that
    is not). These problems cut hard: about half are flagged ok within two rounds, nearly all
    of them with bounds held (so the rounds are exercised)."""
    import qpsolvers

    H, g = ca.SX.sym("H", N, N), ca.SX.sym("g", N)
    E, b, pad = ca.SX.sym("E", M, N), ca.SX.sym("b", M), ca.SX.sym("pad", M)
    lb, ub = ca.SX.sym("lb", N), ca.SX.sym("ub", N)
    z, res, ok = box_qp(H, g, E, b, pad, lb, ub, 2, 1e-9)
    f = ca.Function("box_qp", [H, g, E, b, pad, lb, ub], [z, res, ok])
    rng = np.random.default_rng(7)
    on = np.array([1.0, 0.0, 0.0, 0.0])
    flagged = held = 0
    for _ in range(60):
        X = rng.standard_normal((N, N))
        Hn = X @ X.T + 0.1 * np.eye(N)
        gn = rng.standard_normal(N) * 3
        En, bn = rng.standard_normal((M, N)) * on[:, None], rng.standard_normal(M) * on
        lo, hi = -np.abs(rng.standard_normal(N)), np.abs(rng.standard_normal(N))
        lo[0], hi[1] = -np.inf, np.inf  # unbounded sides are allowed
        zz, rr, oo = (np.array(o).ravel() for o in f(Hn, gn, En, bn, 1.0 - on, lo, hi))
        best = qpsolvers.solve_qp(Hn, gn, A=En[:1], b=bn[:1], lb=np.maximum(lo, -1e9),
                                  ub=np.minimum(hi, 1e9), solver="daqp")  # fmt: skip
        assert best is not None
        if oo[0] == 1.0:
            flagged += 1
            held += bool(np.any((zz == lo) | (zz == hi)))
            np.testing.assert_allclose(zz, best, atol=1e-7)
            assert rr[0] <= 1e-9
    assert flagged >= 20 and held >= 10
