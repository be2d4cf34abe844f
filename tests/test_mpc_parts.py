"""The MPC's parts alone: the problem description, every cost term's and the transcription's
derivatives against finite differences, the decision-vector layout and warm-start shift, the
solver registry's status words, the stage-function cache, and the Gauss-Newton SQP on small
problems with known solutions.

Small horizons on CasADi's virtual machine (``mode="vm"``): nothing is compiled.
"""

from __future__ import annotations

import functools
import gc

import casadi as ca
import numpy as np
import pytest
from conftest import dynamics, robot

from ftc_opt.errors import MpcConfigError, UnknownNameError
from ftc_opt.indices import GfsIndex
from ftc_opt.model.selection import JointSelection
from ftc_opt.model.symbolic import SymbolicDynamics
from ftc_opt.mpc import (
    DecisionLayout,
    GaussNewtonSqp,
    GfsMPC,
    MpcStatus,
    MpcWeights,
    MultipleShooting,
    OptimalControlProblem,
    VelocityCost,
    WarmStart,
    available_solvers,
    gfs_problem,
)
from ftc_opt.mpc.controller import _Plan
from ftc_opt.mpc.layout import held_index, interpolate, shift_blocks
from ftc_opt.mpc.solvers import SolverSpec, solver_spec
from ftc_opt.mpc.stage import _CACHE, stage_functions

ROBOT = "humanoid_arm"
ANTICIPATED = (3,)
N = 3
# order-one weights, so that finite differences of every term are equally accurate
WEIGHTS = MpcWeights(
    gfs=1.0,
    tracking=4.0,
    velocity=2.0,
    torque=0.5,
    acceleration=0.3,
    terminal=3.0,
    failed_velocity=9.0,
    static_terminal=1.5,
)


@functools.cache
def transcription(formulation: str = "inverse") -> MultipleShooting:
    r = robot(ROBOT)
    gfs = GfsIndex(r, list(ANTICIPATED), mode="vm", dynamics=dynamics(ROBOT))
    ocp = gfs_problem(r, gfs, dynamics(ROBOT), N, 0.05, WEIGHTS, formulation=formulation)  # type: ignore[arg-type]
    stage = stage_functions(r, dynamics(ROBOT), gfs, formulation, "vm")  # type: ignore[arg-type]
    return MultipleShooting(ocp, stage)


def _point(tr: MultipleShooting, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A random decision vector near the home posture and its parameters (a failed joint)."""
    r = robot(ROBOT)
    rng = np.random.default_rng(seed)
    X = np.hstack(
        [r.home + 0.2 * rng.standard_normal((N + 1, r.nq)), rng.normal(0, 0.5, (N + 1, r.nq))]
    )
    U = rng.normal(0.0, 2.0 if tr.ocp.formulation == "inverse" else 5.0, (N, r.nq))
    w = tr.layout.pack(X, U)
    ref = np.hstack([rng.normal(0.3, 0.1, (N + 1, 3)), rng.normal(0, 0.1, (N + 1, 6))])
    return w, tr.parameters(ref, JointSelection(r.nq, (1,)))


def _fd_jacobian(fun, w: np.ndarray, h: float = 1e-6) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Central differences of a vector function of w."""
    cols = []
    for j in range(w.size):
        e = np.zeros_like(w)
        e[j] = h
        cols.append((fun(w + e) - fun(w - e)) / (2 * h))
    return np.stack(cols, axis=1)


def _dense(v: object) -> np.ndarray:
    return np.asarray(ca.DM(v).full(), dtype=float)


# ---------------------------------------------------------------------- the description
def test_problem_is_an_inspectable_description() -> None:
    tr = transcription()
    ocp = tr.ocp
    assert (ocp.N, ocp.dt, ocp.k) == (N, 0.05, robot(ROBOT).nq)
    assert list(ocp.costs) == [
        "gfs", "tracking", "velocity", "torque", "acceleration", "static_terminal",
    ]  # fmt: skip
    assert ocp.weight("tracking") == 4.0 and ocp.terminal == 3.0
    kinds = {name: c.term.kind for name, c in ocp.costs.items()}
    assert kinds == {
        "gfs": "node", "tracking": "node", "velocity": "node",
        "torque": "step", "acceleration": "step", "static_terminal": "terminal",
    }  # fmt: skip
    assert isinstance(ocp.costs["velocity"].term, VelocityCost)
    assert ocp.costs["velocity"].term.failed == 9.0
    assert ocp.anticipated.failed == ANTICIPATED
    assert ocp.constraints.limit_margin == 0.02 and ocp.constraints.fail_from is None
    with pytest.raises(MpcConfigError, match="already"):
        ocp.add_cost("gfs", ocp.costs["gfs"].term, 1.0)
    with pytest.raises(MpcConfigError):
        ocp.add_cost("other", ocp.costs["gfs"].term, -1.0)
    with pytest.raises(UnknownNameError):
        ocp.weight("jerk")
    with pytest.raises(MpcConfigError):
        OptimalControlProblem(ocp.robot, ocp.gfs, ocp.dynamics, 1, 0.05)
    with pytest.raises(UnknownNameError):
        OptimalControlProblem(ocp.robot, ocp.gfs, ocp.dynamics, N, 0.05, formulation="x")  # type: ignore[arg-type]


def test_gfs_mpc_composes_the_parts() -> None:
    r = robot(ROBOT)
    m = GfsMPC(r, list(ANTICIPATED), N=N, solver="ipopt", mode="vm", dynamics=dynamics(ROBOT))
    assert isinstance(m.problem, OptimalControlProblem)
    assert m.transcription.layout is m.layout
    assert m.solver == SolverSpec("ipopt", "ipopt")
    assert m.nw == m.layout.nw == (N + 1) * 2 * r.nq + N * r.nq
    assert m.np_ == m.transcription.np_ == 9 * (N + 1) + 4 + 6 + r.nq


# ---------------------------------------------------------------------- derivatives
@pytest.mark.parametrize("formulation", ["inverse", "forward"])
def test_every_cost_term_jacobian_matches_finite_differences(formulation: str) -> None:
    tr = transcription(formulation)
    w, p = _point(tr)
    for name in tr.ocp.costs:
        fun = tr.term_function(name)
        R, JR = (_dense(v) for v in fun(w, p))
        fd = _fd_jacobian(lambda v: _dense(fun(v, p)[0]).ravel(), w)
        assert np.abs(R).max() > 0.0, name
        scale = 1.0 + np.abs(fd).max()
        np.testing.assert_allclose(JR, fd, atol=2e-6 * scale, err_msg=name)


@pytest.mark.parametrize("formulation", ["inverse", "forward"])
def test_transcription_derivatives_match_finite_differences(formulation: str) -> None:
    tr = transcription(formulation)
    nlp = tr.nlp
    w, p = _point(tr, 1)
    H, grad, g, Jg, f = (_dense(v) for v in nlp.qp_data(w, p))
    R, JR = (_dense(v) for v in nlp.residual(w, p))
    # f = ‖R‖², ∇f = 2 J_Rᵀ R, H = 2 J_Rᵀ J_R (Gauss-Newton)
    assert f.item() == pytest.approx(float(R.ravel() @ R.ravel()), rel=1e-12)
    assert _dense(nlp.f(w, p)).item() == pytest.approx(f.item(), rel=1e-12)
    np.testing.assert_allclose(H, 2.0 * JR.T @ JR, rtol=1e-12, atol=1e-9)
    fd_grad = _fd_jacobian(lambda v: _dense(nlp.f(v, p)).ravel(), w)
    np.testing.assert_allclose(
        grad.ravel(), fd_grad.ravel(), atol=1e-5 * (1 + np.abs(fd_grad).max())
    )
    fd_g = _fd_jacobian(lambda v: _dense(nlp.g(v, p)).ravel(), w)
    np.testing.assert_allclose(Jg, fd_g, atol=2e-6 * (1 + np.abs(fd_g).max()))
    np.testing.assert_allclose(g.ravel(), _dense(nlp.g(w, p)).ravel(), rtol=1e-14)
    # the solvers' derivative: CasADi differentiates f and g through the custom Jacobians
    jac_f = ca.Function("jf", [nlp.w, nlp.p], [ca.jacobian(nlp.f(nlp.w, nlp.p), nlp.w)])
    np.testing.assert_allclose(_dense(jac_f(w, p)).ravel(), grad.ravel(), rtol=1e-12, atol=1e-12)
    # semi-implicit Euler defects, zero on a rolled-out trajectory
    X, U = tr.layout.unpack(w)
    k = tr.ocp.k
    if formulation == "inverse":
        for i in range(N):
            X[i + 1, k:] = X[i, k:] + tr.ocp.dt * U[i]
            X[i + 1, :k] = X[i, :k] + tr.ocp.dt * X[i + 1, k:]
        w2 = tr.layout.pack(X, U)
        gaps = _dense(nlp.g(w2, p)).reshape(N, -1)[:, : 2 * k]
        assert np.abs(gaps).max() < 1e-12


def test_defect_sign_flips_only_the_gap_constraints() -> None:
    base = transcription()
    flipped = MultipleShooting(base.ocp, base.stage, defect_sign=-1.0)
    w, p = _point(base, 2)
    g1 = _dense(base.nlp.g(w, p)).reshape(N, -1)
    g2 = _dense(flipped.nlp.g(w, p)).reshape(N, -1)
    nx = base.layout.nx
    np.testing.assert_array_equal(g2[:, :nx], -g1[:, :nx])
    np.testing.assert_array_equal(g2[:, nx:], g1[:, nx:])


# ---------------------------------------------------------------------- layout and warm start
def _toy_w(layout: DecisionLayout) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    X = np.arange((layout.N + 1) * layout.nx, dtype=float).reshape(layout.N + 1, layout.nx)
    U = 100.0 + np.arange(layout.N * layout.nu, dtype=float).reshape(layout.N, layout.nu)
    return X, U, layout.pack(X, U)


def test_layout_pack_unpack_and_offsets() -> None:
    lay = DecisionLayout(4, 2, 1)
    X, U, w = _toy_w(lay)
    assert lay.nw == 5 * 2 + 4 * 1 == w.size
    np.testing.assert_array_equal(w[lay.ix(2) : lay.ix(2) + 2], X[2])
    np.testing.assert_array_equal(w[lay.iu(3) : lay.iu(3) + 1], U[3])
    X2, U2 = lay.unpack(w)
    np.testing.assert_array_equal(X2, X)
    np.testing.assert_array_equal(U2, U)


def test_warm_start_shift() -> None:
    lay = DecisionLayout(4, 2, 1)
    X, U, w = _toy_w(lay)
    # a whole step: every node moves one forward, the last state and control are repeated
    X1, U1 = lay.unpack(lay.shift(w, 1.0))
    np.testing.assert_array_equal(X1, np.vstack([X[1:], X[-1:]]))
    np.testing.assert_array_equal(U1, np.vstack([U[1:], U[-1:]]))
    # half a step: states at the midpoints, controls of the step each new node falls in
    Xh, Uh = lay.unpack(lay.shift(w, 0.5))
    np.testing.assert_array_equal(Xh[:-1], 0.5 * (X[:-1] + X[1:]))
    np.testing.assert_array_equal(Xh[-1], X[-1])
    np.testing.assert_array_equal(Uh, U)
    # zero shift: unchanged
    np.testing.assert_array_equal(lay.shift(w, 0.0), w)
    # the warm-start memory: shifted by elapsed / Δt, multipliers by whole steps
    dt = 0.05
    ws = WarmStart(lay, dt)
    assert ws.shifted(0.0) is None
    lam_g = np.repeat(np.arange(4.0), 3)  # 4 steps, 3 constraints each
    lam_x = np.arange(float(lay.nw))
    ws.store(w, lam_g, lam_x, t=1.0)
    assert ws.elapsed(1.0 + 2 * dt) == pytest.approx(2 * dt) and ws.elapsed(None) == dt
    out = ws.shifted(2 * dt)
    assert out is not None
    w2, lg2, lx2 = out
    np.testing.assert_array_equal(w2, lay.shift(w, 2 * dt / dt))
    np.testing.assert_array_equal(lg2, np.repeat([2.0, 3.0, 3.0, 3.0], 3))
    np.testing.assert_array_equal(lx2, lam_x)
    assert ws.shifted(4 * dt) is None and ws.shifted(-dt) is None  # no overlap
    np.testing.assert_array_equal(shift_blocks(lam_g, 4, 0), lam_g)
    ws.clear()
    assert ws.w is None and ws.t is None


def test_plan_reads_the_trajectory_as_the_warm_start_does() -> None:
    lay = DecisionLayout(4, 2, 1)
    X, U, _ = _toy_w(lay)
    plan = _Plan(t0=1.0, dt=0.05, q=X[:, :1], qd=X[:, 1:], qdd=U, tau=-U)
    for s in (0.0, 0.3, 1.0, 2.75, 3.999, 4.0, 7.0):
        q, qd, qdd, tau = plan.sample(1.0 + 0.05 * s)
        sv = np.array([min(s, 4.0)])
        np.testing.assert_allclose(q, interpolate(X, sv)[0, :1], rtol=1e-12)
        np.testing.assert_allclose(qd, interpolate(X, sv)[0, 1:], rtol=1e-12)
        np.testing.assert_array_equal(qdd, U[held_index(sv, 4)[0]])
        np.testing.assert_array_equal(tau, -qdd)
    q, *_ = plan.sample(0.0)  # before the plan: its start
    np.testing.assert_array_equal(q, X[0, :1])


# ---------------------------------------------------------------------- solver registry
def test_solver_status_words_map_to_the_enum() -> None:
    ipopt = SolverSpec("ipopt", "ipopt")
    assert ipopt.status({"success": True, "return_status": "Solve_Succeeded"}) is MpcStatus.SOLVED
    assert ipopt.status({"success": True, "return_status": "Solved_To_Acceptable_Level"}) is (
        MpcStatus.SOLVED
    )
    words = {
        "Maximum_Iterations_Exceeded": MpcStatus.MAX_ITER,
        "Infeasible_Problem_Detected": MpcStatus.INFEASIBLE,
        "Search_Direction_Becomes_Too_Small": MpcStatus.SMALL_STEP,
        "Restoration_Failed": MpcStatus.FAILED,
    }
    for word, code in words.items():
        assert ipopt.status({"success": False, "return_status": word}) is code, word
    sqp = SolverSpec("sqp-qrqp", "sqp", "qrqp")
    assert sqp.status({"success": False, "return_status": "QP_Failed"}) is MpcStatus.QP_FAILED
    assert sqp.is_sqp and not ipopt.is_sqp
    gn = SolverSpec("gn-qrqp", "gn", "qrqp")
    assert gn.status({"code": MpcStatus.SMALL_STEP, "success": False}) is MpcStatus.SMALL_STEP
    assert SolverSpec("fatrop", "fatrop").defect_sign == -1.0 and sqp.defect_sign == 1.0
    with pytest.raises(UnknownNameError):
        solver_spec("snopt")
    with pytest.raises(MpcConfigError, match="SQP"):
        solver_spec("ipopt", rti=True)
    assert solver_spec("ipopt") == ipopt


def test_stage_functions_are_cached_per_live_dynamics() -> None:
    r = robot(ROBOT)
    dyn = SymbolicDynamics(r)
    gfs = GfsIndex(r, list(ANTICIPATED), mode="vm", dynamics=dyn)
    a = stage_functions(r, dyn, gfs, "inverse", "vm")
    assert stage_functions(r, dyn, gfs, "inverse", "vm") is a
    assert dyn in _CACHE
    n = len(_CACHE)
    del dyn, gfs
    gc.collect()
    assert len(_CACHE) == n - 1  # the entry went with its dynamics


# ---------------------------------------------------------------------- Gauss-Newton SQP alone
def _qp_solver() -> str:
    for qp in ("qrqp", "osqp", "proxqp", "daqp"):
        if f"gn-{qp}" in available_solvers():
            return qp
    pytest.skip("no general QP plugin loads here")


def _least_squares_sqp(R: ca.MX, g: ca.MX, w: ca.MX, p: ca.MX, **kw: object) -> GaussNewtonSqp:
    """A GaussNewtonSqp of min ‖R(w)‖² s.t. bounds on g(w), with exact J_R and ∂g/∂w."""
    JR, Jg = ca.jacobian(R, w), ca.jacobian(g, w)
    qp_data = ca.Function(
        "qp_data", [w, p], [2 * ca.mtimes(JR.T, JR), 2 * ca.mtimes(JR.T, R), g, Jg, ca.sumsqr(R)]
    )
    f_fun = ca.Function("f", [w, p], [ca.sumsqr(R)])
    g_fun = ca.Function("g", [w, p], [g])
    sizes = (w.numel(), p.numel(), g.numel())
    return GaussNewtonSqp(qp_data, f_fun, g_fun, sizes, _qp_solver(), {}, **kw)  # type: ignore[arg-type]


def test_gauss_newton_sqp_solves_a_constrained_least_squares_problem() -> None:
    # Rosenbrock as residuals, r = (1 − w0, 10 (w1 − w0²)), on the circle w0² + w1² = 2:
    # the unconstrained minimiser (1, 1) lies on the circle, so it is the solution (zero
    # residual: Gauss-Newton converges quadratically there).
    w = ca.MX.sym("w", 2)
    p = ca.MX.sym("p", 1)
    R = ca.vertcat(1 - w[0], 10 * (w[1] - w[0] ** 2))
    g = ca.sumsqr(w)
    sqp = _least_squares_sqp(R, g, w, p, max_iter=50, tol=1e-12, tol_step=1e-12)
    sol = sqp([1.3, 0.4], [0.0], [-5, -5], [5, 5], [2.0], [2.0])
    st = sqp.stats()
    assert st["code"] is MpcStatus.SOLVED and st["success"], st
    np.testing.assert_allclose(sol["x"], [1.0, 1.0], atol=1e-7)
    assert st["iter_count"] < 50
    # a bound that excludes (1, 1): the solution moves to the bound w1 ≤ 0.9 on the circle
    sol = sqp([1.3, 0.4], [0.0], [-5, -5], [5, 0.9], [2.0], [2.0])
    np.testing.assert_allclose(sol["x"], [np.sqrt(2 - 0.81), 0.9], atol=1e-6)
    # a real-time iteration takes exactly one step and reports the iteration limit
    rti = _least_squares_sqp(R, g, w, p, max_iter=1, rti=True)
    rti([1.3, 0.4], [0.0], [-5, -5], [5, 5], [2.0], [2.0])
    assert rti.stats()["iter_count"] == 1 and rti.stats()["code"] is MpcStatus.MAX_ITER


def test_gauss_newton_sqp_solves_a_linear_least_squares_problem_in_one_step() -> None:
    # min ‖A w − b‖² s.t. Σ w = 1: one Gauss-Newton step is exact (KKT system solved directly)
    rng = np.random.default_rng(3)
    A, b = rng.normal(size=(5, 3)), rng.normal(size=5)
    w = ca.MX.sym("w", 3)
    p = ca.MX.sym("p", 1)
    sqp = _least_squares_sqp(ca.mtimes(ca.DM(A), w) - ca.DM(b), ca.sum1(w), w, p, levenberg=0.0)
    sol = sqp(np.zeros(3), [0.0], -10 * np.ones(3), 10 * np.ones(3), [1.0], [1.0])
    K = np.block([[2 * A.T @ A, np.ones((3, 1))], [np.ones((1, 3)), np.zeros((1, 1))]])
    exact = np.linalg.solve(K, np.concatenate([2 * A.T @ b, [1.0]]))[:3]
    np.testing.assert_allclose(sol["x"], exact, atol=1e-7)
    assert sqp.stats()["code"] is MpcStatus.SOLVED and sqp.stats()["iter_count"] <= 3
