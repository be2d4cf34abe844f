"""Transcription of an :class:`~ftc_opt.mpc.problem.OptimalControlProblem` into an NLP.

Multiple shooting over the decision vector of :mod:`ftc_opt.mpc.layout`, in the
inverse-dynamics parametrisation by default: the controls are u_k = q̈_k and the torque is the
expression Γ_k = A(q_k) q̈_k + h(q_k, q̇_k), so the dynamics defects

    d_k = F(x_k, u_k) − x_{k+1},   F(x, u) = (q + Δt q̇ + Δt² q̈, q̇ + Δt q̈)   (semi-implicit Euler)

are linear (constant Jacobian: every SQP step is exact on the dynamics) and the torque limits
and the failed joints' zero torque are k path constraints g_k = Γ_k per step. The forward form
(u_k = Γ_k, q̈_k = A(q_k)⁻¹ (Γ_k − h)) is the same discrete-time model, without path
constraints. Constraints g = (d_0, g_0, d_1, g_1, …) (σ d_k: the sign σ is the solver's, see
:mod:`ftc_opt.mpc.solvers`).

The objective is f(w, p) = ‖R(w, p)‖², R the stacked residuals of the cost terms
(:mod:`ftc_opt.mpc.costs`): at every step k the node terms of x_{k+1} then the step terms of
(x_k, u_k), the terminal terms last. The stage functions (:mod:`ftc_opt.mpc.stage`) give exact
dense Jacobians, assembled in a CasADi MX graph into the block Jacobians J_R and ∂g/∂w, so no
solver differentiates the dynamics itself: ∇f = 2 J_Rᵀ R (``custom_jacobian``), and second
derivatives are Gauss-Newton, ∇²f ≈ H = 2 J_Rᵀ J_R, with no constraint curvature.

Parameters: the reference samples, the objective's gains of ẍ* and c_q, c_N, and per cost √w
and its extra values form the parameter vector p (:meth:`MultipleShooting.parameters`); the
initial state and the actuation enter through the bounds (:mod:`ftc_opt.mpc.bounds`), so one
NLP serves every call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..model.selection import JointSelection
from .costs import CostContext, Rows
from .layout import DecisionLayout
from .problem import OptimalControlProblem
from .result import MpcResult
from .stage import StageFunctions

Array = NDArray[np.float64]


@dataclass(frozen=True)
class NlpFunctions:
    """The NLP min f(w, p) s.t. lbg ≤ g(w, p) ≤ ubg, lbw ≤ w ≤ ubw, as CasADi functions."""

    w: Any  # MX symbol of the decision vector
    p: Any  # MX symbol of the parameters
    f: ca.Function  # (w, p) -> f, with ∇f = 2 J_Rᵀ R and Gauss-Newton second derivatives
    g: ca.Function  # (w, p) -> g, with the block Jacobian ∂g/∂w
    H: Any  # MX expression of the Gauss-Newton Hessian 2 J_Rᵀ J_R in (w, p)
    qp_data: ca.Function  # (w, p) -> (H, ∇f, g, ∂g/∂w, f): one SQP linearisation
    residual: ca.Function  # (w, p) -> (R, J_R)
    readout: ca.Function  # (w, p, gains) -> (gfs, x, tau, qdd, g, f) along the horizon
    N: int
    nx: int
    nu: int
    n_path: int  # path constraints per step

    @property
    def nw(self) -> int:
        return int(self.w.numel())

    @property
    def np_(self) -> int:
        return int(self.p.numel())

    @property
    def ng(self) -> int:
        return self.N * (self.nx + self.n_path)


class MultipleShooting:
    """The transcription of ``ocp`` (module docstring), with defect sign ``defect_sign``."""

    def __init__(
        self, ocp: OptimalControlProblem, stage: StageFunctions, defect_sign: float = 1.0
    ) -> None:
        self.ocp = ocp
        self.stage = stage
        self.defect_sign = float(defect_sign)
        k, N = ocp.k, ocp.N
        self.layout = DecisionLayout(N, 2 * k, k)
        self.n_path = k if ocp.formulation == "inverse" else 0
        self.n_ref = 9 * (N + 1)
        # p = (reference, gains of ẍ* in the objective, c_q, c_N, per cost: √w, extras)
        self.cost_slices: dict[str, slice] = {}
        o = self.n_ref + 4
        for name, c in ocp.costs.items():
            n = 1 + c.term.extra_size(k)
            self.cost_slices[name] = slice(o, o + n)
            o += n
        self.np_ = o
        self.nlp = self._build()

    # ------------------------------------------------------------------ parameters
    def parameters(self, ref: Array, actuation: JointSelection | None = None) -> Array:
        """p for (N+1, 9) reference samples at a solve with this actuation (None: full).

        ``gfs_state="rest"`` sets the objective's gains and c_q to 0."""
        ocp = self.ocp
        if ocp.gfs_state == "predicted":
            head = [ocp.gains.kp, ocp.gains.kv, 1.0]
        else:
            head = [0.0, 0.0, 0.0]
        vals: list[float] = [*head, ocp.terminal]
        for c in ocp.costs.values():
            vals += [math.sqrt(c.weight), *c.term.extra_values(ocp.k, actuation)]
        return np.concatenate([ref.ravel(order="C"), np.asarray(vals, dtype=float)])

    # ------------------------------------------------------------------ the MX graph
    def _context(self, w: Any, p: Any, with_jac: bool) -> CostContext:
        ocp, st = self.ocp, self.stage
        k, N = ocp.k, ocp.N
        X, U = self.layout.symbols(w)
        REF = ca.reshape(p[: self.n_ref], 9, N + 1)
        gains = p[self.n_ref : self.n_ref + 2]
        c_q = p[self.n_ref + 2]  # 1: 𝓕 at the predicted q̇; 0: at rest ("rest" mode)
        c_N = p[self.n_ref + 3]
        Xn = ca.horzcat(*X[1:])
        Xs = ca.horzcat(*X[:-1])
        Us = ca.horzcat(*U)
        G2 = ca.repmat(gains, 1, N)
        Xn_node = ca.vertcat(Xn[:k, :], c_q * Xn[k:, :])
        DEF = DXH = DYx = DYu = None
        if with_jac:
            EF, XH, DEF, DXH = st.node_jac.map(N, "serial")(Xn_node, REF[:, 1:], G2)
            Y, DYx, DYu = st.step_jac.map(N, "serial")(Xs, Us)
        else:
            EF, XH = st.node.map(N, "serial")(Xn_node, REF[:, 1:], G2)
            Y = st.step.map(N, "serial")(Xs, Us)
        return CostContext(
            k, N, ocp.formulation == "inverse", with_jac, X, U, REF, c_q, c_N,
            EF, XH, DEF, DXH, Y, DYx, DYu, st,
        )  # fmt: skip

    def assemble(
        self, w: Any, p: Any, with_jac: bool, costs: tuple[str, ...] | None = None
    ) -> tuple[Any, ...]:
        """(R, g) or, ``with_jac``, (R, g, J_R, ∂g/∂w) as MX expressions of (w, p); ``costs``
        restricts R to the named terms."""
        ocp = self.ocp
        k, N, dt = ocp.k, ocp.N, ocp.dt
        nx, nu = self.layout.nx, self.layout.nu
        ctx = self._context(w, p, with_jac)
        X, U = ctx.X, ctx.U
        names = tuple(ocp.costs) if costs is None else costs
        terms = [(ocp.costs[n].term, p[self.cost_slices[n]]) for n in names]
        node = [(t, par) for t, par in terms if t.kind == "node"]
        step = [(t, par) for t, par in terms if t.kind == "step"]
        terminal = [(t, par) for t, par in terms if t.kind == "terminal"]

        I_k = ca.DM.eye(k)
        Z_k = ca.DM(k, k)
        Fx_lin = ca.blockcat([[I_k, dt * I_k], [Z_k, I_k]])  # ∂(x_{k+1})/∂x_k at q̈ fixed
        Fu_lin = ca.vertcat(dt * dt * I_k, dt * I_k)  # ∂(x_{k+1})/∂q̈_k
        inverse = ctx.inverse
        sgn = self.defect_sign
        R_rows: list[Any] = []
        g_rows: list[Any] = []
        JR_rows: list[Any] = []
        Jg_rows: list[Any] = []
        nb = 2 * N + 1  # column blocks x_0, u_0, …, x_N

        def row(blocks: dict[int, Any], nrows: int) -> Any:
            cols = []
            for b in range(nb):
                size = nx if b % 2 == 0 else nu
                cols.append(blocks[b] if b in blocks else ca.MX(nrows, size))
            return ca.horzcat(*cols)

        for i in range(N):
            node_rows: list[Rows] = [t.rows(ctx, i, par) for t, par in node]
            step_rows: list[Rows] = [t.rows(ctx, i, par) for t, par in step]
            R_rows += [r.value for r in node_rows] + [r.value for r in step_rows]
            xk, uk, xn = X[i], U[i], X[i + 1]
            y = ctx.y[:, i]
            a = uk if inverse else y
            q_next = xk[:k] + dt * xk[k:] + dt * dt * a
            qd_next = xk[k:] + dt * a
            g_rows.append(sgn * (ca.vertcat(q_next, qd_next) - xn))
            if inverse:
                g_rows.append(y)  # Γ_k
            if not with_jac:
                continue
            if node_rows:
                blk = ca.vertcat(*(r.dx for r in node_rows))
                JR_rows.append(row({2 * i + 2: blk}, blk.size1()))
            if step_rows:
                bx = ca.vertcat(*(r.dx for r in step_rows))
                bu = ca.vertcat(*(r.du for r in step_rows))
                JR_rows.append(row({2 * i: bx, 2 * i + 1: bu}, bx.size1()))
            dYx = ctx.dy_x[:, i * nx : (i + 1) * nx]
            dYu = ctx.dy_u[:, i * nu : (i + 1) * nu]
            gx: Any
            gu: Any
            if inverse:
                gx, gu = Fx_lin, Fu_lin
            else:
                gx = Fx_lin + ca.vertcat(dt * dt * dYx, dt * dYx)
                gu = ca.vertcat(dt * dt * dYu, dt * dYu)
            Jg_rows.append(
                row({2 * i: sgn * gx, 2 * i + 1: sgn * gu, 2 * i + 2: -sgn * ca.DM.eye(nx)}, nx)
            )
            if inverse:
                Jg_rows.append(row({2 * i: dYx, 2 * i + 1: dYu}, k))
        for t, par in terminal:
            r = t.rows(ctx, N, par)
            if with_jac:
                JR_rows.append(row({2 * N: r.dx}, r.dx.size1()))
            R_rows.append(r.value)
        R = ca.vertcat(*R_rows)
        g = ca.vertcat(*g_rows)
        if not with_jac:
            return R, g
        return R, g, ca.vertcat(*JR_rows), ca.vertcat(*Jg_rows)

    def _build(self) -> NlpFunctions:
        """Residual R(w, p), constraints g(w, p), their block Jacobians, and the NLP functions."""
        nw, np_, ng = self.layout.nw, self.np_, self.ocp.N * (self.layout.nx + self.n_path)
        w = ca.MX.sym("w", nw)
        p = ca.MX.sym("p", np_)
        R, g = self.assemble(w, p, False)
        Rj, gj, JR, Jg = self.assemble(w, p, True)
        f = ca.sumsqr(R)
        grad = 2.0 * ca.mtimes(JR.T, Rj)
        H = 2.0 * ca.mtimes(JR.T, JR)
        f_out = ca.MX.sym("f_out")
        g_out = ca.MX.sym("g_out", ng)
        fopts = {"never_inline": True, "jac_penalty": 0}
        # Second derivatives, for solvers that differentiate twice (fatrop): Gauss-Newton, i.e.
        # ∂(∇f)/∂w = 2 J_Rᵀ J_R and no constraint curvature (exact for the inverse form's defects).
        jw_f, jp_f = ca.MX.sym("jw", 1, nw), ca.MX.sym("jp", 1, np_)
        jjf = ca.Function(
            "jac_jac_mpc_f",
            [w, p, f_out, jw_f, jp_f],
            [H, ca.MX(nw, np_), ca.MX(nw, 1), ca.MX(np_, nw), ca.MX(np_, np_), ca.MX(np_, 1)],
        )
        jw_g, jp_g = ca.MX.sym("jw", ng, nw), ca.MX.sym("jp", ng, np_)
        jjg = ca.Function(
            "jac_jac_mpc_g",
            [w, p, g_out, jw_g, jp_g],
            [
                ca.MX(ng * nw, nw),
                ca.MX(ng * nw, np_),
                ca.MX(ng * nw, ng),
                ca.MX(ng * np_, nw),
                ca.MX(ng * np_, np_),
                ca.MX(ng * np_, ng),
            ],
        )
        jf = ca.Function(
            "jac_mpc_f",
            [w, p, f_out],
            [grad.T, ca.MX(1, np_)],
            ["w", "p", "out"],
            ["jw", "jp"],
            {**fopts, "custom_jacobian": jjf},
        )
        jg = ca.Function(
            "jac_mpc_g",
            [w, p, g_out],
            [Jg, ca.MX(ng, np_)],
            ["w", "p", "out"],
            ["jw", "jp"],
            {**fopts, "custom_jacobian": jjg},
        )
        f_fun = ca.Function("mpc_f", [w, p], [f], {**fopts, "custom_jacobian": jf})
        g_fun = ca.Function("mpc_g", [w, p], [g], {**fopts, "custom_jacobian": jg})
        qp_data = ca.Function("mpc_qp_data", [w, p], [H, grad, gj, Jg, ca.sumsqr(Rj)])
        residual = ca.Function("mpc_residual", [w, p], [Rj, JR])
        return NlpFunctions(
            w, p, f_fun, g_fun, H, qp_data, residual, self._readout(w, p, g, f),
            self.ocp.N, self.layout.nx, self.layout.nu, self.n_path,
        )  # fmt: skip

    def _readout(self, w: Any, p: Any, g: Any, f: Any) -> ca.Function:
        """𝓕 and hand position at every node (at the predicted q̇ and the true gains of ẍ*,
        whatever the objective uses), torque and acceleration of every step, g and f."""
        st, N = self.stage, self.ocp.N
        X, U = self.layout.symbols(w)
        REF = ca.reshape(p[: self.n_ref], 9, N + 1)
        Xall = ca.horzcat(*X)
        Xs = ca.horzcat(*X[:-1])
        Us = ca.horzcat(*U)
        true_gains = ca.MX.sym("gains", 2)
        EFa, XHa = st.node.map(N + 1, "serial")(Xall, REF, ca.repmat(true_gains, 1, N + 1))
        Y = st.step.map(N, "serial")(Xs, Us)
        inverse = self.ocp.formulation == "inverse"
        tau_all = Y if inverse else Us
        a_all = Us if inverse else Y
        return ca.Function(
            "mpc_readout",
            [w, p, true_gains],
            [ca.sum1(EFa * EFa), XHa, tau_all, a_all, g, f],
            ["w", "p", "gains"],
            ["gfs", "x", "tau", "qdd", "g", "f"],
        )

    def term_function(self, name: str) -> ca.Function:
        """(w, p) -> (R_name, J_R,name): the rows of one cost term at every stage, for tests."""
        w, p = self.nlp.w, self.nlp.p
        R, _, JR, _ = self.assemble(w, p, True, (name,))
        return ca.Function(f"mpc_term_{name}", [w, p], [R, JR])


def read_out(
    tr: MultipleShooting,
    w: Array,
    p: Array,
    gains: Array,
    bounds: tuple[Array, Array, Array, Array],
    objective: float,
) -> MpcResult:
    """The trajectories of an iterate w as an :class:`MpcResult` (𝓕 at the true ``gains`` of
    ẍ*, the objective re-evaluated at w unless NaN, the largest dynamics defect and bound
    violation); the solver's fields (``found``, ``status``, …) and the node times are left for
    the caller to fill."""
    lbw, ubw, lbg, ubg = bounds
    k, N, nx = tr.ocp.k, tr.ocp.N, tr.layout.nx
    gfs, xh, tau, qdd, g, f_ro = (np.asarray(v, dtype=float) for v in tr.nlp.readout(w, p, gains))
    if not math.isnan(objective):  # the objective at the returned iterate, for every solver
        objective = float(f_ro.reshape(-1)[0])
    X = tr.layout.states(w)
    g = g.ravel()
    gaps = g.reshape(N, nx + tr.n_path)[:, :nx]
    viol = max(
        float(np.max(np.maximum(lbg - g, g - ubg), initial=0.0)),
        float(np.max(np.maximum(lbw - w, w - ubw), initial=0.0)),
    )
    return MpcResult(
        found=False,
        status="",
        iterations=0,
        solve_ms=0.0,
        q=X[:, :k].copy(),
        qd=X[:, k:].copy(),
        qdd=qdd.T.copy(),
        tau=tau.T.copy(),
        gfs=gfs.ravel().copy(),
        x=xh.T.copy(),
        objective=objective,
        max_defect=float(np.abs(gaps).max()),
        constraint_violation=viol,
        t=np.zeros(N + 1),
    )
