"""The NLP solvers of the MPC: names, availability, options, and how their outcomes read.

Every solver (:data:`SOLVERS`; probe with :func:`available_solvers`) solves the NLP of
:class:`~ftc_opt.mpc.transcription.NlpFunctions` with the Gauss-Newton Hessian H = 2 J_Rᵀ J_R
(positive semi-definite, no constraint curvature: the SQP subproblems are convex QPs with no
convexification). Each family keeps its quirks here:

* ``"ipopt"`` (interior point, the reference): the Hessian as its upper triangle
  (``hess_lag``), adaptive μ from 1e-3, warm-start options; default ``tol`` 1e-8, 200
  iterations.
* ``"fatrop"`` (structure-exploiting interior point): the OCP structure given by hand (N, nx,
  nu, ng per stage) and the gap-closing constraints as x_{k+1} − F(x_k, u_k), the negative of
  the others' (``defect_sign = −1``); second derivatives from the NLP functions'
  ``custom_jacobian``; default ``tol`` 1e-8, 200 iterations.
* ``"sqp-<qp>"``: CasADi's ``sqpmethod`` with QP solver ``<qp>``, Hessian H + μ I;
  ``tol`` is ``tol_du`` (stationarity, default 1e-4; primal 1e-8), 30 iterations; with
  ``rti`` one iteration and no line search.
* ``"gn-<qp>"``: :class:`~ftc_opt.mpc.gauss_newton.GaussNewtonSqp`, one evaluation of all
  derivatives per iteration; default ``tol`` 1e-6 (relative merit decrease), 30 iterations.

``hpipm`` exploits the OCP structure with a Riccati recursion (given N, nx, nu, ng per stage)
and is 7-100 times faster than the general QP solvers here (``qrqp``, ``osqp``, ``proxqp``,
``qpoases``, ``daqp``, ``highs``). Each solver's own return status maps to a
:class:`~ftc_opt.mpc.result.MpcStatus` (:meth:`SolverSpec.status`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

import casadi as ca
import numpy as np

from ..errors import MpcConfigError, UnknownNameError
from .gauss_newton import GaussNewtonSqp
from .result import MpcStatus
from .transcription import NlpFunctions

QP_SOLVERS: tuple[str, ...] = ("hpipm", "qrqp", "osqp", "proxqp", "qpoases", "daqp", "highs")
"""QP solvers of the CasADi wheel usable inside ``sqpmethod`` (``"sqp-<name>"``)."""

SOLVERS: tuple[str, ...] = (
    "ipopt",
    "fatrop",
    *(f"sqp-{q}" for q in QP_SOLVERS),
    *(f"gn-{q}" for q in QP_SOLVERS),
)
"""Every solver name :class:`~ftc_opt.mpc.GfsMPC` accepts: ``ipopt``, ``fatrop``, ``sqp-<qp>``
(CasADi's ``sqpmethod`` with QP solver ``<qp>``) and ``gn-<qp>`` (the lean Gauss-Newton SQP,
:class:`~ftc_opt.mpc.gauss_newton.GaussNewtonSqp`, with QP solver ``<qp>``)."""

Family = Literal["ipopt", "fatrop", "sqp", "gn"]
NlpSolver = Callable[..., dict[str, Any]]  # a ca.Function nlpsol or a GaussNewtonSqp


# ---------------------------------------------------------------------- QP plugin options
def qp_options(name: str) -> dict[str, Any]:
    """Quiet, real-time friendly options of a CasADi QP plugin."""
    if name == "qrqp":
        return {"print_iter": False, "print_header": False, "print_info": False}
    if name == "osqp":
        return {
            "osqp": {
                "verbose": False,
                "eps_abs": 1e-7,
                "eps_rel": 1e-7,
                "max_iter": 20000,
                "polish": True,
            },
            "warm_start_primal": True,
        }
    if name == "proxqp":
        return {"proxqp": {"verbose": False, "eps_abs": 1e-9}}
    if name == "qpoases":
        return {"printLevel": "none", "sparse": True}
    if name == "daqp":
        return {}
    if name == "highs":
        return {"highs": {"output_flag": False}}
    if name == "hpipm":
        res = 1e-9
        return {
            "hpipm": {
                "mode": "speed",
                "iter_max": 100,
                "res_g_max": res,
                "res_b_max": res,
                "res_d_max": res,
                "res_m_max": res,
            }
        }
    return {}


def ocp_structure(N: int, nx: int, nu: int, n_path: int) -> dict[str, Any]:
    """The stage sizes structure-exploiting solvers (HPIPM, fatrop) are given."""
    return {"N": N, "nx": [nx] * (N + 1), "nu": [nu] * N + [0], "ng": [n_path] * N + [0]}


# ---------------------------------------------------------------------- availability
_AVAILABLE: dict[str, bool] = {}


def _qp_loads(name: str) -> bool:
    """True when CasADi's conic plugin ``name`` loads and solves a one-step OCP-shaped QP."""
    # one-step OCP: w = (x0, u0, x1), x1 = x0 + u0, x0 = 0.5 fixed by its bounds; minimise
    # ½‖w‖² + Σ w, whose solution is (0.5, −1.25, −0.75)
    H = ca.DM.eye(3)
    A = ca.DM([[1.0, 1.0, -1.0]])
    try:
        opts: dict[str, Any] = qp_options(name)
        if name == "hpipm":
            opts.update({"N": 1, "nx": [1, 1], "nu": [1, 0], "ng": [0, 0]})
        qp = ca.conic("probe", name, {"h": H.sparsity(), "a": A.sparsity()}, opts)
        r = qp(
            h=H,
            g=ca.DM([1.0, 1.0, 1.0]),
            a=A,
            lba=0.0,
            uba=0.0,
            lbx=ca.DM([0.5, -10.0, -10.0]),
            ubx=ca.DM([0.5, 10.0, 10.0]),
        )
        return bool(np.allclose(np.asarray(r["x"]).ravel(), [0.5, -1.25, -0.75], atol=1e-3))
    except Exception:  # a plugin that fails in any way is unavailable
        return False


def solver_available(name: str) -> bool:
    """True when the CasADi plugins of solver ``name`` (one of :data:`SOLVERS`) load here."""
    if name not in SOLVERS:
        raise UnknownNameError("solver", name, SOLVERS)
    if name not in _AVAILABLE:
        if name.startswith("sqp-"):
            _AVAILABLE[name] = bool(ca.has_nlpsol("sqpmethod")) and _qp_loads(name[4:])
        elif name.startswith("gn-"):
            _AVAILABLE[name] = _qp_loads(name[3:])
        else:
            _AVAILABLE[name] = bool(ca.has_nlpsol(name))
    return _AVAILABLE[name]


def available_solvers() -> list[str]:
    """The solver names of :data:`SOLVERS` whose CasADi plugins load here (probed once each;
    loading qpOASES prints its licence banner)."""
    return [s for s in SOLVERS if solver_available(s)]


# ---------------------------------------------------------------------- the registry
@dataclass(frozen=True)
class SolverSettings:
    """Settings every solver reads (None: the family's default)."""

    tol: float | None = None
    max_iter: int | None = None
    rti: bool = False  # one SQP iteration per call (SQP families only)
    levenberg: float = 1e-6  # μ of the Levenberg-Marquardt term μ I of the SQP subproblems

    def validate(self) -> SolverSettings:
        """Raises MpcConfigError on a bad setting; returns self."""
        if self.max_iter is not None and self.max_iter < 1:
            raise MpcConfigError(f"max_iter must be >= 1, got {self.max_iter}")
        if self.tol is not None and not (math.isfinite(self.tol) and self.tol > 0.0):
            raise MpcConfigError(f"tol must be > 0, got {self.tol}")
        if not (math.isfinite(self.levenberg) and self.levenberg >= 0.0):
            raise MpcConfigError(f"levenberg must be >= 0, got {self.levenberg}")
        return self


_IPOPT_STATUS: Mapping[str, MpcStatus] = {
    "Maximum_Iterations_Exceeded": MpcStatus.MAX_ITER,
    "Search_Direction_Becomes_Too_Small": MpcStatus.SMALL_STEP,
    "Infeasible_Problem_Detected": MpcStatus.INFEASIBLE,
    "Invalid_Number_Detected": MpcStatus.NOT_FINITE,
}
_SQPMETHOD_STATUS: Mapping[str, MpcStatus] = {
    "Maximum_Iterations_Exceeded": MpcStatus.MAX_ITER,
    "Search_Direction_Becomes_Too_Small": MpcStatus.SMALL_STEP,
}
_FATROP_STATUS: Mapping[str, MpcStatus] = {}


@dataclass(frozen=True)
class SolverSpec:
    """One solver of :data:`SOLVERS`: its family, QP solver, quirks and status words."""

    name: str
    family: Family
    qp: str | None = None

    @property
    def is_sqp(self) -> bool:
        """Whether it iterates on QPs (and so can do real-time iterations)."""
        return self.family in ("sqp", "gn")

    @property
    def defect_sign(self) -> float:
        """σ of the gap-closing constraints σ (F(x_k, u_k) − x_{k+1}): −1 for fatrop."""
        return -1.0 if self.family == "fatrop" else 1.0

    def status(self, stats: Mapping[str, Any]) -> MpcStatus:
        """The :class:`MpcStatus` of a solver's ``stats()``: SOLVED exactly when the solver
        reports ``success``; otherwise its ``return_status`` word by this family's table
        (a failed QP, an infeasible problem, else FAILED)."""
        if self.family == "gn":
            return MpcStatus(stats.get("code", MpcStatus.FAILED))
        if bool(stats.get("success", False)):
            return MpcStatus.SOLVED
        word = str(stats.get("return_status", "unknown"))
        table = {"ipopt": _IPOPT_STATUS, "fatrop": _FATROP_STATUS}.get(
            self.family, _SQPMETHOD_STATUS
        )
        if word in table:
            return table[word]
        if word.startswith("QP_Failed"):
            return MpcStatus.QP_FAILED
        if "Infeasible" in word:
            return MpcStatus.INFEASIBLE
        return MpcStatus.FAILED

    def build(
        self, nlp: NlpFunctions, settings: SolverSettings, extra: dict[str, Any]
    ) -> NlpSolver:
        """The solver of ``nlp``, ``extra`` merged into its options last."""
        w, p = nlp.w, nlp.p
        s = settings
        lam_f = ca.MX.sym("lam_f")
        lam_g = ca.MX.sym("lam_g", nlp.ng)
        problem = {"x": w, "p": p, "f": nlp.f(w, p), "g": nlp.g(w, p)}
        common: dict[str, Any] = {"print_time": False, "error_on_fail": False}
        structure = ocp_structure(nlp.N, nlp.nx, nlp.nu, nlp.n_path)
        if self.family == "ipopt":
            hess_triu = ca.Function("mpc_hess_triu", [w, p, lam_f, lam_g], [ca.triu(lam_f * nlp.H)])
            opts: dict[str, Any] = {
                **common,
                "hess_lag": hess_triu,
                "ipopt.print_level": 0,
                "ipopt.sb": "yes",
                "ipopt.tol": s.tol or 1e-8,
                "ipopt.max_iter": s.max_iter or 200,
                "ipopt.mu_strategy": "adaptive",
                "ipopt.warm_start_init_point": "yes",
                "ipopt.warm_start_bound_push": 1e-8,
                "ipopt.warm_start_mult_bound_push": 1e-8,
                "ipopt.mu_init": 1e-3,
            }
            return ca.nlpsol("mpc", "ipopt", problem, {**opts, **extra})
        if self.family == "fatrop":
            opts = {
                **common,
                "structure_detection": "manual",
                **structure,
                "fatrop": {
                    "print_level": 0,
                    "tol": s.tol or 1e-8,
                    "max_iter": s.max_iter or 200,
                },
            }
            return ca.nlpsol("mpc", "fatrop", problem, {**opts, **extra})
        assert self.qp is not None
        qp_opts = qp_options(self.qp)
        if self.qp == "hpipm":
            qp_opts.update(structure)
        max_iter = 1 if s.rti else (s.max_iter or 30)
        if self.family == "gn":
            return GaussNewtonSqp(
                nlp.qp_data,
                nlp.f,
                nlp.g,
                (nlp.nw, nlp.np_, nlp.ng),
                self.qp,
                {**qp_opts, **extra},
                max_iter=max_iter,
                tol=s.tol or 1e-6,
                levenberg=s.levenberg,
                rti=s.rti,
            )
        H_lm = nlp.H + s.levenberg * ca.DM.eye(nlp.nw)
        hess_full = ca.Function("mpc_hess", [w, p, lam_f, lam_g], [lam_f * H_lm])
        opts = {
            **common,
            "hess_lag": hess_full,
            "qpsol": self.qp,
            "qpsol_options": {**qp_opts, "error_on_fail": False},
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "tol_du": s.tol or 1e-4,
            "tol_pr": 1e-8,
            "max_iter": max_iter,
            "min_step_size": 1e-12,
            "calc_lam_p": False,
        }
        if s.rti:
            opts["max_iter_ls"] = 0
        return ca.nlpsol("mpc", "sqpmethod", problem, {**opts, **extra})


def solver_spec(name: str, rti: bool = False) -> SolverSpec:
    """The :class:`SolverSpec` of an available solver.

    Raises:
        UnknownNameError: ``name`` not in :data:`SOLVERS`, or its plugins do not load here
            (the message lists the available ones).
        MpcConfigError: ``rti`` with a solver that is not an SQP.
    """
    if name not in SOLVERS:
        raise UnknownNameError("solver", name, SOLVERS)
    if not solver_available(name):
        raise UnknownNameError("solver", name, available_solvers())
    if name in ("ipopt", "fatrop"):
        spec = SolverSpec(name, name)  # type: ignore[arg-type]
    else:
        family, qp = name.split("-", 1)
        spec = SolverSpec(name, family, qp)  # type: ignore[arg-type]
    if rti and not spec.is_sqp:
        sqp = [s for s in SOLVERS if s.startswith(("sqp-", "gn-"))]
        raise MpcConfigError(f"rti=True needs an SQP solver, not {name!r}; valid: {', '.join(sqp)}")
    return spec


def build_solver(
    spec: SolverSpec,
    nlp: NlpFunctions,
    settings: SolverSettings,
    solver_options: dict[str, Any] | None,
) -> NlpSolver:
    """:meth:`SolverSpec.build` with ``solver_options`` checked and a CasADi rejection of them
    reported as :class:`~ftc_opt.errors.MpcConfigError`."""
    if solver_options is not None and not (
        isinstance(solver_options, dict) and all(isinstance(key, str) for key in solver_options)
    ):
        raise MpcConfigError(
            f"solver_options must be a dict of option names to values, got {solver_options!r}"
        )
    try:
        return spec.build(nlp, settings, solver_options or {})
    except RuntimeError as exc:  # CasADi rejects an unknown option or a mistyped value
        if not solver_options:
            raise
        detail = " ".join(line.strip() for line in str(exc).splitlines()[:6] if line.strip())
        raise MpcConfigError(
            f"solver_options {solver_options!r} rejected by the {spec.name!r} solver: {detail} "
            f"(valid nlpsol options: casadi.nlpsol_options(); plugin options are prefixed, "
            f"e.g. 'ipopt.max_iter')"
        ) from exc
