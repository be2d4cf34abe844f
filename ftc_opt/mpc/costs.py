"""Cost terms of the MPC: each a residual vector and its Jacobian (Gauss-Newton).

Every term is a weighted sum of squares ‖√w r(x_k, u_k)‖² of a residual r, so the objective is
f = ‖R(w)‖² with R the stacked residuals of every term at every stage, its gradient
∇f = 2 J_Rᵀ R and its Hessian approximated by Gauss-Newton, 2 J_Rᵀ J_R (positive
semi-definite, exact at zero residual, no second derivatives of the dynamics). A term gives its
rows and their exact Jacobian blocks at one stage; the transcription
(:mod:`ftc_opt.mpc.transcription`) stacks them.

Three kinds of term:

* ``"node"``: at the nodes k = 1 … N, a function of the state x_k = (q_k, q̇_k);
* ``"step"``: at the steps k = 0 … N−1, a function of x_k and the control u_k;
* ``"terminal"``: once, at the last node x_N.

The terms of the project's problem (weights w of :class:`~ftc_opt.mpc.problem.MpcWeights`;
c_k = 1 for k < N and c_N = ``terminal``)::

    name              kind      residual (squared and summed)                   unit of w
    gfs               node      √w c_k Lᵀ ẍ_f(q_k, c_q q̇_k, ẍ*_k), W_𝓕 = L Lᵀ   1/(m/s²)²
    tracking          node      √w c_k (x(q_k) − x_d,k)                         1/m²
    velocity          node      √w D q̇_k, D diagonal (:class:`VelocityCost`)     1/(rad/s)²
    torque            step      √w Γ_k                                          1/(N m)²
    acceleration      step      √w q̈_k                                          1/(rad/s²)²
    static_terminal   terminal  √w Lᵀ ẍ_f(q_N, 0, 0): the end posture at rest   1/(m/s²)²

so that ‖Lᵀ ẍ_f‖² = ẍ_fᵀ W_𝓕 ẍ_f = 𝓕 (the GFS of :class:`~ftc_opt.indices.GfsIndex`,
(m/s²)²), with the task acceleration reference of the rest of the project at every node,
ẍ*_k = k_p (x_d,k − x(q_k)) + k_v (ẋ_d,k − J(q_k) q̇_k) + ẍ_d,k. In the inverse-dynamics
form the control is u_k = q̈_k and Γ_k = A(q_k) q̈_k + h(q_k, q̇_k) is an expression; in the
forward form u_k = Γ_k and q̈_k = A(q_k)⁻¹ (Γ_k − h(q_k, q̇_k)).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..model.selection import JointSelection
from .stage import StageFunctions

Array = NDArray[np.float64]
StageKind = Literal["node", "step", "terminal"]


@dataclass(frozen=True)
class Rows:
    """A term's rows at one stage: the weighted residual and its Jacobian blocks.

    ``dx`` is ∂/∂x of the stage's state (x_k of a node or a step, x_N of the terminal term),
    ``du`` ∂/∂u_k (step terms only); both None when the Jacobian was not asked for.
    """

    value: Any  # casadi.MX column
    dx: Any = None
    du: Any = None


@dataclass
class CostContext:
    """The symbols and stage evaluations a term reads while the transcription stacks it.

    Node values are those of the nodes 1 … N (column i is node i + 1); step values those of the
    steps 0 … N−1. Jacobian entries are None when ``with_jac`` is False.
    """

    k: int  # joints
    N: int  # steps
    inverse: bool  # controls q̈ (torque an expression) rather than Γ
    with_jac: bool
    X: list[Any]  # states x_0 … x_N (MX, 2k each)
    U: list[Any]  # controls u_0 … u_{N−1} (MX, k each)
    ref: Any  # (9, N+1) reference samples [x_d; ẋ_d; ẍ_d] (MX)
    c_q: Any  # multiplier of q̇ in the running 𝓕 (1 "predicted", 0 "rest")
    c_N: Any  # multiplier of the node terms at the last node
    e_f: Any  # (3, N) Lᵀ ẍ_f at the nodes 1 … N
    x_hand: Any  # (3, N) hand positions
    de_f: Any  # (3, N·2k) ∂(Lᵀ ẍ_f)/∂x per node, evaluated at (q, c_q q̇)
    dx_hand: Any  # (3, N·2k)
    y: Any  # (k, N) step output: Γ (inverse form) or q̈ (forward form)
    dy_x: Any  # (k, N·2k)
    dy_u: Any  # (k, N·k)
    stage: StageFunctions

    def node_scale(self, i: int) -> Any:
        """c_k of the node i + 1: c_N at the last node, 1 elsewhere."""
        return self.c_N if i == self.N - 1 else 1.0

    def node_block(self, jac: Any, i: int) -> Any:
        """Columns of node i + 1 (0-based i) in a mapped node Jacobian."""
        nx = 2 * self.k
        return jac[:, i * nx : (i + 1) * nx]

    def step_torque(self, i: int) -> tuple[Any, Any, Any]:
        """(Γ_i, ∂Γ_i/∂x_i, ∂Γ_i/∂u_i) of step i (Jacobians None without ``with_jac``)."""
        return self._step_quantity(i, self.inverse)

    def step_acceleration(self, i: int) -> tuple[Any, Any, Any]:
        """(q̈_i, ∂q̈_i/∂x_i, ∂q̈_i/∂u_i) of step i."""
        return self._step_quantity(i, not self.inverse)

    def _step_quantity(self, i: int, from_output: bool) -> tuple[Any, Any, Any]:
        k, nx = self.k, 2 * self.k
        if from_output:  # the stage function's output y
            if not self.with_jac:
                return self.y[:, i], None, None
            return (
                self.y[:, i],
                self.dy_x[:, i * nx : (i + 1) * nx],
                self.dy_u[:, i * k : (i + 1) * k],
            )
        if not self.with_jac:  # the control itself
            return self.U[i], None, None
        return self.U[i], ca.MX(k, nx), ca.DM.eye(k)


class CostTerm(ABC):
    """A sum-of-squares term of the objective (see the module docstring).

    Its parameters in the NLP's parameter vector are √w followed by :meth:`extra_size` values
    (:meth:`extra_values` at each solve), read by :meth:`rows` from ``par``.
    """

    kind: ClassVar[StageKind]
    unit: ClassVar[str]  # unit of the weight w

    def size(self, k: int) -> int:
        """Rows of the residual at one stage."""
        return 3

    def extra_size(self, k: int) -> int:
        """Parameters after √w."""
        return 0

    def extra_values(self, k: int, actuation: JointSelection | None) -> list[float]:
        """Values of the parameters after √w at a solve with this actuation."""
        return []

    @abstractmethod
    def rows(self, ctx: CostContext, i: int, par: Any) -> Rows:
        """The weighted rows at stage i (node i + 1, step i, or the last node)."""


class GfsCost(CostTerm):
    """√w c_k Lᵀ ẍ_f(q_k, c_q q̇_k, ẍ*_k): the predicted GFS at the nodes 1 … N."""

    kind = "node"
    unit = "1/(m/s^2)^2"

    def rows(self, ctx: CostContext, i: int, par: Any) -> Rows:
        w = par[0] * ctx.node_scale(i)
        value = w * ctx.e_f[:, i]
        if not ctx.with_jac:
            return Rows(value)
        k = ctx.k
        d = ctx.node_block(ctx.de_f, i)
        d = ca.horzcat(d[:, :k], ctx.c_q * d[:, k:])  # chain rule of the evaluation at c_q q̇
        return Rows(value, w * d)


class TrackingCost(CostTerm):
    """√w c_k (x(q_k) − x_d,k): hand position error at the nodes 1 … N."""

    kind = "node"
    unit = "1/m^2"

    def rows(self, ctx: CostContext, i: int, par: Any) -> Rows:
        w = par[0] * ctx.node_scale(i)
        value = w * (ctx.x_hand[:, i] - ctx.ref[0:3, i + 1])
        if not ctx.with_jac:
            return Rows(value)
        return Rows(value, w * ctx.node_block(ctx.dx_hand, i))


@dataclass(frozen=True)
class VelocityCost(CostTerm):
    """√w D q̇_k at the nodes 1 … N, D = diag(d) with d_j = √``failed`` on the joints failed at
    the solve (a free-swinging joint has no state bound, so it is steered through this cost)
    and 1 elsewhere."""

    failed: float = 10.0  # multiplier of w on the failed joints, -

    kind: ClassVar[StageKind] = "node"
    unit: ClassVar[str] = "1/(rad/s)^2"

    def size(self, k: int) -> int:
        return k

    def extra_size(self, k: int) -> int:
        return k

    def extra_values(self, k: int, actuation: JointSelection | None) -> list[float]:
        mult = np.ones(k)
        if actuation is not None:
            mult[list(actuation.failed)] = math.sqrt(self.failed)
        return [float(v) for v in mult]

    def rows(self, ctx: CostContext, i: int, par: Any) -> Rows:
        k = ctx.k
        D = ca.diag(par[0] * par[1 : 1 + k])
        value = ca.mtimes(D, ctx.X[i + 1][k:])
        if not ctx.with_jac:
            return Rows(value)
        sel_qd = ca.horzcat(ca.DM(k, k), ca.DM.eye(k))  # q̇ = [0 I] x
        return Rows(value, ca.mtimes(D, sel_qd))


class TorqueCost(CostTerm):
    """√w Γ_k at the steps 0 … N−1."""

    kind = "step"
    unit = "1/(N m)^2"

    def size(self, k: int) -> int:
        return k

    def rows(self, ctx: CostContext, i: int, par: Any) -> Rows:
        tau, dx, du = ctx.step_torque(i)
        return _scaled(par[0], tau, dx, du, ctx.with_jac)


class AccelerationCost(CostTerm):
    """√w q̈_k at the steps 0 … N−1."""

    kind = "step"
    unit = "1/(rad/s^2)^2"

    def size(self, k: int) -> int:
        return k

    def rows(self, ctx: CostContext, i: int, par: Any) -> Rows:
        a, dx, du = ctx.step_acceleration(i)
        return _scaled(par[0], a, dx, du, ctx.with_jac)


def _scaled(s: Any, v: Any, dx: Any, du: Any, with_jac: bool) -> Rows:
    """√w (v, ∂v/∂x, ∂v/∂u), keeping structural zeros of the Jacobian blocks."""
    if not with_jac:
        return Rows(s * v)
    dx = dx if isinstance(dx, ca.MX) and dx.nnz() == 0 else s * dx
    return Rows(s * v, dx, s * du)


class StaticTerminalGfsCost(CostTerm):
    """√w Lᵀ ẍ_f(q_N, 0, 0): the end posture judged at rest, for no task acceleration."""

    kind = "terminal"
    unit = "1/(m/s^2)^2"

    def rows(self, ctx: CostContext, i: int, par: Any) -> Rows:
        k = ctx.k
        x_rest = ca.vertcat(ctx.X[ctx.N][:k], ca.DM.zeros(k))
        zeros9, zeros2 = ca.DM.zeros(9), ca.DM.zeros(2)
        s = par[0]
        if not ctx.with_jac:
            e, _ = ctx.stage.node(x_rest, zeros9, zeros2)
            return Rows(s * e)
        e, _, de, _ = ctx.stage.node_jac(x_rest, zeros9, zeros2)
        return Rows(s * e, s * ca.horzcat(de[:, :k], ca.MX(3, k)))
