"""A lean Gauss-Newton SQP with the call interface of a CasADi nlpsol (solvers ``gn-<qp>``).

Compared with CasADi's ``sqpmethod``, one call of a CasADi function per iteration evaluates all
the derivatives of the linearisation (each stage function once; ``sqpmethod`` evaluates the
stage Jacobians three times), and the Hessian is the Gauss-Newton one given by that function.
"""

from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from .result import MpcStatus


class GaussNewtonSqp:
    """Lean Gauss-Newton SQP for the MPC's NLP, with the call interface of a CasADi nlpsol.

    At the iterate w, one call of a CasADi function evaluates (H, ∇f, g, ∂g/∂w) (each stage
    function once), then the CasADi QP plugin ``qp`` solves the subproblem

        minimise_d  ½ dᵀ (H + μ I) d + ∇fᵀ d
        subject to  lbg − g ≤ (∂g/∂w) d ≤ ubg − g,   lbw − w ≤ d ≤ ubw − w.

    A backtracking line search on the ℓ1 merit φ(w) = f(w) + ν ‖viol g(w)‖₁ (ν ≥ 1.1 ‖λ‖∞)
    globalises the iteration. It stops when a full step (α = 1) decreases φ by at most
    ``tol`` (1 + |φ|) (Gauss-Newton converges linearly here, and the objective settles long before
    the step does) or when ‖α d‖∞ ≤ ``tol_step``, with the constraints met to ``tol_pr``. With
    ``rti`` it does one iteration per call (one QP and its line search): the real-time
    iteration, which keeps the merit decreasing from call to call. ``stats()`` reports
    ``return_status`` (``Solve_Succeeded``, ``Maximum_Iterations_Exceeded``, ``QP_Failed (…)``,
    ``Search_Direction_Becomes_Too_Small``) and its :class:`~ftc_opt.mpc.result.MpcStatus`
    ``code`` (``SOLVED``, ``MAX_ITER``, ``QP_FAILED``, ``SMALL_STEP``), ``iter_count``,
    ``success`` and the QP time.
    """

    def __init__(
        self,
        qp_data: ca.Function,
        f_fun: ca.Function,
        g_fun: ca.Function,
        sizes: tuple[int, int, int],
        qp: str,
        qp_options: dict[str, Any],
        max_iter: int = 30,
        tol: float = 1e-6,
        levenberg: float = 1e-6,
        rti: bool = False,
        max_backtracks: int = 10,
        tol_step: float = 1e-8,
        tol_pr: float = 1e-6,
    ) -> None:
        nw, np_, ng = sizes
        self.nw, self.ng = nw, ng
        self.max_iter = int(max_iter)
        self.tol_f = float(tol)
        self.tol_step = float(tol_step)
        self.tol_pr = float(tol_pr)
        self.rti = bool(rti)
        self.max_backtracks = int(max_backtracks)
        w = ca.MX.sym("w", nw)
        p = ca.MX.sym("p", np_)
        lbw, ubw = ca.MX.sym("lbw", nw), ca.MX.sym("ubw", nw)
        lbg, ubg = ca.MX.sym("lbg", ng), ca.MX.sym("ubg", ng)
        H, grad, g, Jg, f = qp_data(w, p)
        Hr = H + levenberg * ca.DM.eye(nw)
        opts = {**qp_options, "error_on_fail": False}
        self.qp = ca.conic("gn_qp", qp, {"h": Hr.sparsity(), "a": Jg.sparsity()}, opts)
        viol = ca.sum1(ca.fmax(0, lbg - g) + ca.fmax(0, g - ubg))
        self._data = ca.Function(
            "gn_data",
            [w, p, lbw, ubw, lbg, ubg],
            [Hr, grad, Jg, lbg - g, ubg - g, lbw - w, ubw - w, f, viol],
        )
        gv = g_fun(w, p)
        self._merit = ca.Function(
            "gn_merit",
            [w, p, lbg, ubg],
            [f_fun(w, p), ca.sum1(ca.fmax(0, lbg - gv) + ca.fmax(0, gv - ubg))],
        )
        self._stats: dict[str, Any] = {}
        self._nu = 1.0

    def stats(self) -> dict[str, Any]:
        """``return_status``, ``code``, ``iter_count``, ``success`` and timings of the last call."""
        return self._stats

    def __call__(
        self,
        x0: ArrayLike,
        p: ArrayLike,
        lbx: ArrayLike,
        ubx: ArrayLike,
        lbg: ArrayLike,
        ubg: ArrayLike,
        lam_g0: ArrayLike | None = None,
        lam_x0: ArrayLike | None = None,
    ) -> dict[str, Any]:
        w = np.array(x0, dtype=float).ravel()
        pp, lbx_, ubx_ = (ca.DM(np.asarray(v, dtype=float)) for v in (p, lbx, ubx))
        lbg_, ubg_ = (ca.DM(np.asarray(v, dtype=float)) for v in (lbg, ubg))
        lam_g = np.zeros(self.ng) if lam_g0 is None else np.asarray(lam_g0, dtype=float)
        lam_x = np.zeros(self.nw) if lam_x0 is None else np.asarray(lam_x0, dtype=float)
        status = "Maximum_Iterations_Exceeded"
        code = MpcStatus.MAX_ITER
        it = 0
        f = float("nan")
        t_qp = 0.0
        n_ls = 0
        for iteration in range(1, self.max_iter + 1):
            it = iteration
            Hr, grad, Jg, lba, uba, lbd, ubd, f_, viol_ = self._data(w, pp, lbx_, ubx_, lbg_, ubg_)
            t0 = time.perf_counter()
            sol = self.qp(h=Hr, g=grad, a=Jg, lba=lba, uba=uba, lbx=lbd, ubx=ubd)
            t_qp += time.perf_counter() - t0
            qst = self.qp.stats()
            if not qst.get("success", False):
                status = f"QP_Failed ({qst.get('return_status', 'unknown')})"
                code = MpcStatus.QP_FAILED
                break
            d = np.asarray(sol["x"], dtype=float).ravel()
            lam_g = np.asarray(sol["lam_a"], dtype=float).ravel()
            lam_x = np.asarray(sol["lam_x"], dtype=float).ravel()
            f, viol = float(f_), float(viol_)
            slope = float(np.dot(np.asarray(grad, dtype=float).ravel(), d))
            if not np.all(np.isfinite(d)):
                status = "QP_Failed (non-finite step)"
                code = MpcStatus.QP_FAILED
                break
            # ℓ1 merit line search (also in RTI: one QP, then backtracking on the merit)
            self._nu = max(self._nu, 1.1 * float(np.abs(lam_g).max(initial=0.0)))
            phi0 = f + self._nu * viol
            dphi = slope - self._nu * viol
            alpha = 1.0
            accepted = False
            phi_t = vt = float("nan")
            for _ in range(self.max_backtracks):
                n_ls += 1
                ft_, vt_ = self._merit(w + alpha * d, pp, lbg_, ubg_)
                vt = float(vt_)
                phi_t = float(ft_) + self._nu * vt
                if phi_t <= phi0 + 1e-4 * alpha * min(dphi, 0.0):
                    accepted = True
                    break
                alpha *= 0.5
            step = alpha * d
            w = w + step
            small_step = float(np.abs(step).max()) <= self.tol_step
            small_decrease = alpha == 1.0 and (phi0 - phi_t) <= self.tol_f * (1.0 + abs(phi0))
            if accepted and vt <= self.tol_pr and (small_step or small_decrease):
                status = "Solve_Succeeded"
                code = MpcStatus.SOLVED
                break
            if not accepted:
                status = "Search_Direction_Becomes_Too_Small"
                code = MpcStatus.SMALL_STEP
                break
            if self.rti:
                break
        self._stats = {
            "return_status": status,
            "success": code is MpcStatus.SOLVED,
            "code": code,
            "iter_count": it,
            "t_wall_QP": t_qp,
            "n_call_linesearch": n_ls,
        }
        return {"x": w, "f": f, "lam_g": lam_g, "lam_x": lam_x}  # f: at the last linearisation
