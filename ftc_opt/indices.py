"""Failure-susceptibility indices: the GFS 𝓕 (paper eqs. [12]-[13]) and the FS f_g ([14]-[15]).

Every index here is a weighted sum of squares of a residual vector r(q, q̇, ẍ*),

    value = rᵀ W r,        ∂value/∂q = 2 (∂r/∂q)ᵀ W r,

evaluated two independent ways:

* :meth:`QuadraticIndex.numeric`: NumPy on a :class:`~ftc_opt.model.state.RobotState` (Pinocchio),
  following the paper's formulas literally (full-size matrices, S̄̌ᵀ and all);
* :meth:`QuadraticIndex.evaluate` / :meth:`QuadraticIndex.value_and_gradient`: the CasADi
  expression with exact derivatives, compiled to C where a compiler exists, called through the
  buffer interface (the path controllers use).

The symbolic residuals use the identity A⁻¹(I − Šᵀ S̄̌ᵀ) = F̌ᵀ (F̌ A F̌ᵀ)⁻¹ F̌, where F̌ selects the
anticipated joints (a Schur complement of A⁻¹), so only an α x α block of A is inverted.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import as_matrix, as_vector
from .compiled import FastFunction, Mode
from .errors import ModelError, SelectionError, ShapeError
from .model.robot import RobotModel
from .model.selection import JointSelection
from .model.state import RobotState
from .model.symbolic import SymbolicDynamics


def chol_solve(A: ca.SX, B: ca.SX) -> ca.SX:
    """Solve A X = B for symmetric positive-definite SX ``A`` by unrolled Cholesky."""
    n = A.shape[0]
    L = [[ca.SX(0)] * n for _ in range(n)]
    for j in range(n):
        s = A[j, j] - sum((L[j][m] * L[j][m] for m in range(j)), ca.SX(0))
        L[j][j] = ca.sqrt(s)
        for i in range(j + 1, n):
            L[i][j] = (A[i, j] - sum((L[i][m] * L[j][m] for m in range(j)), ca.SX(0))) / L[j][j]
    cols = []
    for c in range(B.shape[1]):
        y = [ca.SX(0)] * n
        for i in range(n):
            y[i] = (B[i, c] - sum((L[i][m] * y[m] for m in range(i)), ca.SX(0))) / L[i][i]
        xs = [ca.SX(0)] * n
        for i in reversed(range(n)):
            xs[i] = (y[i] - sum((L[m][i] * xs[m] for m in range(i + 1, n)), ca.SX(0))) / L[i][i]
        cols.append(ca.vertcat(*xs))
    return ca.horzcat(*cols)


SINGULAR_DAMPING = 1e-3
"""Relative damping δ of :func:`damped_inverse` (a fraction of the mean eigenvalue)."""


def damped_inverse(X: NDArray[np.float64]) -> NDArray[np.float64]:
    """(X + δ I)⁻¹ for a symmetric positive semi-definite X, δ = SINGULAR_DAMPING · tr(X) / n
    (at least the smallest normal float): finite where X is singular."""
    n = X.shape[0]
    delta = SINGULAR_DAMPING * max(float(np.trace(X)) / n, np.finfo(float).tiny)
    return np.asarray(np.linalg.inv(X + delta * np.eye(n)), dtype=np.float64)


def _psd(W: NDArray[np.float64], name: str) -> NDArray[np.float64]:
    if not np.allclose(W, W.T, atol=1e-12):
        raise ShapeError(f"{name} must be symmetric")
    if np.linalg.eigvalsh(W).min() < -1e-12:
        raise ShapeError(f"{name} must be positive semi-definite")
    return W


@dataclass(frozen=True)
class IndexEvaluation:
    """An index and its exact derivatives at one (q, q̇, ẍ*); arrays are copies."""

    value: float
    residual: NDArray[np.float64]
    grad_q: NDArray[np.float64]
    grad_qd: NDArray[np.float64]
    dr_dq: NDArray[np.float64]
    dr_dqd: NDArray[np.float64]
    dr_dxdd: NDArray[np.float64]
    status: str = "ok"  # "ok", or why a fallback was used (see GfsIndex.evaluate)


class QuadraticIndex:
    """Base of the indices: value = rᵀ W r for a residual r(q, q̇, ẍ*) (see module docstring)."""

    kind = "index"

    def __init__(
        self,
        robot: RobotModel,
        anticipated: Iterable[str | int],
        weight: ArrayLike | None,
        residual_size: int,
        mode: Mode = "auto",
        dynamics: SymbolicDynamics | None = None,
    ) -> None:
        self.robot = robot
        self.k = robot.nq
        self.selection = JointSelection.of(robot, list(anticipated))
        if not self.selection.failed:
            raise SelectionError(
                f"{self.kind} needs at least one anticipated joint; "
                f"valid: {list(robot.joint_names)}"
            )
        m = residual_size
        self.residual_size = m
        W = np.eye(m) if weight is None else as_matrix(weight, (m, m), "weight")
        self.W = _psd(W, "weight")
        self.dynamics = dynamics or SymbolicDynamics(robot)
        dyn = self.dynamics
        xdd = ca.SX.sym("xdd", 3)
        r = self.residual_expression(dyn.q, dyn.qd, xdd)
        outs = [
            r,
            ca.jacobian(r, dyn.q),
            ca.jacobian(r, dyn.qd),
            ca.jacobian(r, xdd),
        ]
        fail = "_".join(str(i) for i in self.selection.failed)
        name = re.sub(r"\W", "_", f"{self.kind}_{robot.name}_{fail}")
        fun = ca.Function(
            name,
            [dyn.q, dyn.qd, xdd],
            [ca.densify(o) for o in outs],
            ["q", "qd", "xdd"],
            ["r", "dr_dq", "dr_dqd", "dr_dxdd"],
        )
        self._fast = FastFunction(fun, mode)
        self._in_q, self._in_qd, self._in_xdd = self._fast.inputs
        self._r, self._drq, self._drqd, self._drx = self._fast.outputs
        self._Wr = np.zeros(m)
        self._grad = np.zeros(self.k)

    @property
    def compiled(self) -> bool:
        """True when the derivatives run as compiled C, False on CasADi's virtual machine."""
        return self._fast.compiled

    def residual_function(self) -> FastFunction:
        """The function (q, q̇, ẍ*) ↦ (r, ∂r/∂q, ∂r/∂q̇, ∂r/∂ẍ*) of
        :meth:`residual_and_jacobians`, with buffers of its own
        (:meth:`~ftc_opt.compiled.FastFunction.clone`):
        for a caller that shares its inputs with its own arrays."""
        return self._fast.clone()

    # -------------------------------------------------------------- to be provided
    def residual_expression(self, q: ca.SX, qd: ca.SX, xdd: ca.SX) -> ca.SX:
        """Residual r as a CasADi expression of (q, q̇, ẍ*)."""
        raise NotImplementedError

    def numeric_residual(
        self, st: RobotState, xdd_star: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Residual r from a Pinocchio state, by the paper's formulas."""
        raise NotImplementedError

    # -------------------------------------------------------------- evaluation
    def symbolic(self, q: ca.SX, qd: ca.SX, xdd: ca.SX) -> ca.SX:
        """The index value rᵀ W r as an expression (for optimal control problems)."""
        r = self.residual_expression(q, qd, xdd)
        return ca.mtimes([r.T, ca.DM(self.W), r])

    def numeric(self, st: RobotState, xdd_star: ArrayLike = (0.0, 0.0, 0.0)) -> float:
        """Index value from the numeric (Pinocchio) path at the state's (q, q̇)."""
        r = self.numeric_residual(st, as_vector(xdd_star, 3, "xdd_star"))
        return float(r @ self.W @ r)

    def value_and_gradient(
        self, q: NDArray[np.float64], qd: NDArray[np.float64], xdd_star: NDArray[np.float64]
    ) -> tuple[float, NDArray[np.float64]]:
        """Hot path: value and exact ∂value/∂q (q̇, ẍ* held fixed), compiled.

        Inputs are not validated (validate once outside the loop); the returned gradient array
        is reused by the next call.
        """
        self._in_q[:] = q
        self._in_qd[:] = qd
        self._in_xdd[:] = xdd_star
        self._fast.evaluate()
        np.dot(self.W, self._r, out=self._Wr)
        np.dot(self._drq.T, self._Wr, out=self._grad)
        self._grad *= 2.0
        return float(self._r @ self._Wr), self._grad

    def evaluate(
        self, q: ArrayLike, qd: ArrayLike, xdd_star: ArrayLike = (0.0, 0.0, 0.0)
    ) -> IndexEvaluation:
        """Validated evaluation with every exact derivative, returned as copies."""
        q_ = as_vector(q, self.k, "q")
        qd_ = as_vector(qd, self.k, "qd")
        x_ = as_vector(xdd_star, 3, "xdd_star")
        value, grad = self.value_and_gradient(q_, qd_, x_)
        Wr = self.W @ self._r
        return IndexEvaluation(
            value=value,
            residual=self._r.copy(),
            grad_q=grad.copy(),
            grad_qd=2.0 * self._drqd.T @ Wr,
            dr_dq=self._drq.copy(),
            dr_dqd=self._drqd.copy(),
            dr_dxdd=self._drx.copy(),
        )

    def residual_and_jacobians(
        self, q: NDArray[np.float64], qd: NDArray[np.float64], xdd_star: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Hot path for Gauss-Newton users: (r, ∂r/∂q, ∂r/∂q̇, ∂r/∂ẍ*), buffers reused."""
        self._in_q[:] = q
        self._in_qd[:] = qd
        self._in_xdd[:] = xdd_star
        self._fast.evaluate()
        return self._r, self._drq, self._drqd, self._drx

    def fd_gradient(
        self,
        st: RobotState,
        q: NDArray[np.float64],
        qd: NDArray[np.float64],
        xdd_star: NDArray[np.float64],
        eps: float = 1e-6,
    ) -> tuple[float, NDArray[np.float64]]:
        """The paper's way: value and a forward-difference ∂value/∂q from k + 1 numeric evaluations.

        ``st`` is a scratch state (it is left at q, q̇ on return).
        """
        q = np.array(q, dtype=float)
        st.update(q, qd)
        f0 = self.numeric(st, xdd_star)
        grad = np.empty(self.k)
        for i in range(self.k):
            q[i] += eps
            st.update(q, qd)
            grad[i] = (self.numeric(st, xdd_star) - f0) / eps
            q[i] -= eps
        st.update(q, qd)
        return f0, grad


def _task_terms(dyn: SymbolicDynamics, q: ca.SX, qd: ca.SX) -> dict[str, ca.SX]:
    if q is dyn.q and qd is dyn.qd:
        return {"A": dyn.A, "h": dyn.h, "g": dyn.g, "J": dyn.J, "Jdqd": dyn.Jdqd}
    return dyn.terms(q, qd)


class GfsIndex(QuadraticIndex):
    """Generalized failure-susceptibility 𝓕 = ẍ_fᵀ W_𝓕 ẍ_f (paper eqs. [12]-[13]).

    ẍ_f = ẍ_f1 + ẍ_f2 (m/s^2) with q̈* = J̄ (ẍ* − J̇q̇), J̄ = A⁻¹ Jᵀ Λ, Λ = (J A⁻¹ Jᵀ)⁻¹,
    ẍ_f1 = J (I − Šᵀ Š) q̈*, ẍ_f2 = −J A⁻¹ (I − Šᵀ S̄̌ᵀ)(b + g), for the anticipated joints
    outside Š. ``weight`` is W_𝓕 (3 x 3, PSD, default identity); 𝓕 is in (m/s^2)^2.

    The 3-D hand task needs at least 3 joints (else Λ never exists: :class:`ModelError` at
    construction). Where the hand Jacobian J loses rank (a fully stretched or folded arm) Λ does
    not exist either: the compiled path returns NaN there, and :meth:`evaluate` falls back to
    the damped inverse (J A⁻¹ Jᵀ + δ I)⁻¹, δ = :data:`SINGULAR_DAMPING` · tr(J A⁻¹ Jᵀ) / 3, with
    central-difference derivatives, and says so in ``status``.
    """

    kind = "gfs"

    def __init__(
        self,
        robot: RobotModel,
        anticipated: Iterable[str | int],
        weight: ArrayLike | None = None,
        mode: Mode = "auto",
        dynamics: SymbolicDynamics | None = None,
    ) -> None:
        if robot.nq < 3:
            raise ModelError(
                f"the GFS needs at least 3 joints for the 3-D hand task (J A⁻¹ Jᵀ is 3 x 3 and "
                f"must be invertible); {robot.name} has {robot.nq}: {list(robot.joint_names)}"
            )
        super().__init__(robot, anticipated, weight, 3, mode, dynamics)

    def evaluate(
        self, q: ArrayLike, qd: ArrayLike, xdd_star: ArrayLike = (0.0, 0.0, 0.0)
    ) -> IndexEvaluation:
        """As :meth:`QuadraticIndex.evaluate`; at a singular hand Jacobian (NaN from the compiled
        path) the damped fallback of the class docstring, with ``status`` saying so."""
        ev = super().evaluate(q, qd, xdd_star)
        if math.isfinite(ev.value):
            return ev
        return self._damped_evaluation(
            as_vector(q, self.k, "q"), as_vector(qd, self.k, "qd"), as_vector(xdd_star, 3, "xdd")
        )

    def _damped_evaluation(
        self, q: NDArray[np.float64], qd: NDArray[np.float64], xdd: NDArray[np.float64]
    ) -> IndexEvaluation:
        st = RobotState(self.robot)

        def residual(*args: NDArray[np.float64]) -> NDArray[np.float64]:
            q_, qd_, x_ = args
            st.update(q_, qd_)
            return self.numeric_residual(st, x_, damped=True)

        r = residual(q, qd, xdd)
        h = 1e-6

        def jac(which: int, n: int) -> NDArray[np.float64]:
            out = np.zeros((3, n))
            for i in range(n):
                args_p = [q.copy(), qd.copy(), xdd.copy()]
                args_m = [q.copy(), qd.copy(), xdd.copy()]
                args_p[which][i] += h
                args_m[which][i] -= h
                out[:, i] = (residual(*args_p) - residual(*args_m)) / (2 * h)
            return out

        dr_dq, dr_dqd, dr_dxdd = jac(0, self.k), jac(1, self.k), jac(2, 3)
        Wr = self.W @ r
        st.update(q, qd)
        sv = np.linalg.svd(st.J, compute_uv=False)
        return IndexEvaluation(
            value=float(r @ Wr),
            residual=r,
            grad_q=2.0 * dr_dq.T @ Wr,
            grad_qd=2.0 * dr_dqd.T @ Wr,
            dr_dq=dr_dq,
            dr_dqd=dr_dqd,
            dr_dxdd=dr_dxdd,
            status=(
                f"singular: the hand Jacobian has singular values {np.round(sv, 9).tolist()} at "
                f"q = {np.round(q, 6).tolist()}; 𝓕 from the damped inverse of J A⁻¹ Jᵀ "
                f"(δ = {SINGULAR_DAMPING:g} x its mean eigenvalue), derivatives by central "
                "differences"
            ),
        )

    def residual_expression(self, q: ca.SX, qd: ca.SX, xdd: ca.SX) -> ca.SX:
        t = _task_terms(self.dynamics, q, qd)
        A, h, J, Jdqd = t["A"], t["h"], t["J"], t["Jdqd"]
        F = list(self.selection.failed)
        AinvJT = chol_solve(A, J.T)  # k x 3
        Lam_rhs = chol_solve(ca.mtimes(J, AinvJT), xdd - Jdqd)  # Λ (ẍ* − J̇q̇)
        qdd_star = ca.mtimes(AinvJT, Lam_rhs)
        JF = J[:, F]
        AFF = A[F, F]
        hF = h[F]
        uF = chol_solve(AFF, ca.reshape(hF, len(F), 1)) if len(F) > 1 else hF / AFF
        return ca.mtimes(JF, qdd_star[F] - uF)

    def numeric_residual(
        self, st: RobotState, xdd_star: NDArray[np.float64], damped: bool = False
    ) -> NDArray[np.float64]:
        """ẍ_f by the paper's formulas; ``damped``: Λ from the damped inverse (class docstring)."""
        Ainv = st.A_inv
        J = st.J
        Lam = damped_inverse(J @ Ainv @ J.T) if damped else np.linalg.inv(J @ Ainv @ J.T)
        Jbar = Ainv @ J.T @ Lam
        qdd_star = Jbar @ (xdd_star - st.Jdqd)
        Sc = self.selection.S
        eye = np.eye(self.k)
        xf1 = J @ (eye - Sc.T @ Sc) @ qdd_star
        SbarT = np.linalg.inv(Sc @ Ainv @ Sc.T) @ Sc @ Ainv
        xf2 = -J @ Ainv @ (eye - Sc.T @ SbarT) @ st.h
        return xf1 + xf2


class FsIndex(QuadraticIndex):
    """Failure-susceptibility (paper eqs. [14]-[15]).

    Joint space (default): f_g = gᵀ W_f g with W_f = diag(w) on the anticipated joints; the
    residual is g restricted to them and ``weight`` is that α x α diagonal block (N m)^2.
    Task space (``task_space=True``): g_f = −J A⁻¹ (I − Šᵀ S̄̌ᵀ) g (m/s^2), f_g = g_fᵀ W g_f.
    """

    kind = "fs"

    def __init__(
        self,
        robot: RobotModel,
        anticipated: Iterable[str | int],
        weight: ArrayLike | None = None,
        task_space: bool = False,
        mode: Mode = "auto",
        dynamics: SymbolicDynamics | None = None,
    ) -> None:
        self.task_space = task_space
        if task_space:
            self.kind = "fs_task"
        n_ant = len(JointSelection.of(robot, list(anticipated)).failed)
        super().__init__(robot, anticipated, weight, 3 if task_space else n_ant, mode, dynamics)

    def residual_expression(self, q: ca.SX, qd: ca.SX, xdd: ca.SX) -> ca.SX:
        t = _task_terms(self.dynamics, q, qd)
        F = list(self.selection.failed)
        g = t["g"]
        if not self.task_space:
            return g[F]
        A, J = t["A"], t["J"]
        AFF = A[F, F]
        gF = g[F]
        uF = chol_solve(AFF, ca.reshape(gF, len(F), 1)) if len(F) > 1 else gF / AFF
        return -ca.mtimes(J[:, F], uF)

    def numeric_residual(
        self, st: RobotState, xdd_star: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        F = list(self.selection.failed)
        if not self.task_space:
            return st.g[F].copy()
        Ainv = st.A_inv
        Sc = self.selection.S
        SbarT = np.linalg.inv(Sc @ Ainv @ Sc.T) @ Sc @ Ainv
        return -st.J @ Ainv @ (np.eye(self.k) - Sc.T @ SbarT) @ st.g
