"""Tasks of the hierarchical QP: least-squares terms over the joint accelerations q̈.

A task returns, for the current tick, :class:`TaskTerms` ``(C, d, μ, r, ε)`` meaning

    minimise ‖C q̈ − d‖² + μ ‖W_μ (q̈ − r)‖² + ε ‖A q̈ + h‖²,

where only ``C q̈ = C q̈*`` is kept as a constraint for the levels below: the μ term is a
Levenberg-Marquardt damping that makes the level's solution unique, and the ε term regularises the
joint torques Γ = A q̈ + h (A inertia, h = b + g); neither is a task of its own. Several tasks in
one level are stacked (their rows and their μ and ε terms add up).

Tasks here: :class:`HandTask` (operational-space acceleration), :class:`GfsTask` (Gauss-Newton
step on the failure-induced hand acceleration ẍ_f of the GFS), :class:`JointDampingTask`
(damping towards a posture, with torque regularisation), :class:`JointTrajectoryTask` (track a
joint plan, e.g. the MPC's) and :class:`PassiveJointDampingTask` (damp the failed joints
through the coupling).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..._validate import as_vector
from ...errors import ShapeError
from ...indices import GfsIndex
from ...model.selection import JointSelection
from ...model.state import RobotState

Array = NDArray[np.float64]


@dataclass
class TickContext:
    """What a task or a limit may read at one tick: the state, the task acceleration reference
    ẍ* (m/s²), the actuation (failed joints) and the time (s)."""

    state: RobotState
    xdd_star: Array
    actuation: JointSelection
    t: float


@dataclass
class TaskTerms:
    """‖C q̈ − d‖² + μ ‖diag(w) (q̈ − r)‖² + ε ‖A q̈ + h‖² (w = 1 when ``mu_weights`` is None)."""

    C: Array
    d: Array
    mu: float = 0.0
    r: Array | None = None
    mu_weights: Array | None = None
    eps_tau: float = 0.0


class Task(ABC):
    """A least-squares objective over q̈ (see the module docstring)."""

    name: str = "task"

    @abstractmethod
    def terms(self, ctx: TickContext) -> TaskTerms:
        """The terms at this tick; arrays may be reused buffers (valid until the next call)."""

    def reset(self, q0: Array) -> None:  # noqa: B027 (optional hook, stateless by default)
        """Forget any state before an episode starting at q0 (rad)."""


class HandTask(Task):
    """Hand acceleration: ‖J q̈ − (ẍ* − J̇q̇)‖², with a vanishing damping μ ‖q̈ + K_d q̇‖² that
    makes the least-squares solution unique (the least-effort one) in exact arithmetic. At the
    solver's tolerance a μ of 10⁻¹⁰ leaves the solution's null-space part unresolved: it
    depends on the solver's warm start, and so does the command where the level below widens
    its box to contain that solution and the widening binds (tests/test_hqp_compiled.py)."""

    name = "hand"

    def __init__(self, levenberg: float = 1e-10, damping: float = 5.0) -> None:
        self.levenberg = float(levenberg)
        self.damping = float(damping)

    def terms(self, ctx: TickContext) -> TaskTerms:
        st = ctx.state
        return TaskTerms(st.J, ctx.xdd_star - st.Jdqd, mu=self.levenberg, r=-self.damping * st.qd)


def _sqrt_psd(W: Array) -> Array:
    """R with W = R Rᵀ for a symmetric PSD W, so that ‖Rᵀ e‖² = eᵀ W e."""
    w, V = np.linalg.eigh(W)
    return np.asarray(V * np.sqrt(np.maximum(w, 0.0)), dtype=np.float64)


class GfsTask(Task):
    """Gauss-Newton step on the GFS residual ẍ_f (m/s²) over a preview time T_p (s).

    With q̈ constant over T_p, ẍ_f⁺ ≈ ẍ_f + D_q (q̇ T_p + ½ q̈ T_p²) + D_q̇ q̈ T_p; the task asks
    ẍ_f⁺ = (1 − α) ẍ_f, i.e. G q̈ = −(α ẍ_f + T_p D_q q̇) with G = ½ T_p² D_q + T_p D_q̇, weighted
    by W_𝓕^½, plus the damping μ ‖G‖²_F ‖diag(w) (q̈ + K_d q̇)‖² (μ relative, Levenberg-
    Marquardt). w = 1 + w_f on the free-swinging joints (``passive_weight``), 1 elsewhere. For a
    residual linear in q and α = 1 this is the second-order system ë = −(2/T_p²) e − (2/T_p) ė.
    """

    name = "gfs"

    def __init__(
        self,
        index: GfsIndex,
        preview_time: float = 0.35,
        reduction: float = 1.0,
        levenberg: float = 1e-2,
        damping: float = 5.0,
        passive_weight: float = 0.0,
    ) -> None:
        if not (preview_time > 0 and 0 <= reduction <= 1 and levenberg >= 0):
            raise ShapeError(
                f"GfsTask needs preview_time > 0, reduction in [0, 1], levenberg ≥ 0; got "
                f"{preview_time}, {reduction}, {levenberg}"
            )
        self.index = index
        self.preview_time = float(preview_time)
        self.reduction = float(reduction)
        self.levenberg = float(levenberg)
        self.damping = float(damping)
        self.passive_weight = float(passive_weight)
        W = index.W
        self._W_half = None if np.array_equal(W, np.eye(3)) else _sqrt_psd(W)
        self._w = np.ones(index.k)
        m, k = index.residual_size, index.k
        # buffers of terms(), column-major like the Jacobians they are made of (the layout picks
        # the BLAS kernels of the level's Hessian, and so the bits of the result)
        self._G, self._G2 = np.zeros((m, k), order="F"), np.zeros((m, k), order="F")
        self._c, self._c2, self._r_mu = np.zeros(m), np.zeros(m), np.zeros(k)

    def terms(self, ctx: TickContext) -> TaskTerms:
        st = ctx.state
        r, Dq, Dqd, _ = self.index.residual_and_jacobians(st.q, st.qd, ctx.xdd_star)
        T = self.preview_time
        G, c = self._G, self._c
        np.multiply(0.5 * T * T, Dq, out=G)  # G = ½ T² D_q + T D_q̇
        G += np.multiply(T, Dqd, out=self._G2)
        np.multiply(self.reduction, r, out=c)  # c = −(α r + T D_q q̇)
        c += np.multiply(T, np.matmul(Dq, st.qd, out=self._c2), out=self._c2)
        np.negative(c, out=c)
        if self._W_half is not None:
            G, c = self._W_half.T @ G, self._W_half.T @ c
        mu = self.levenberg * max(float(np.vdot(G, G)), 1e-12)
        w = None
        if ctx.actuation.free and self.passive_weight > 0.0:
            w = self._w
            w[:] = 1.0
            w[list(ctx.actuation.free)] = np.sqrt(1.0 + self.passive_weight)
        np.multiply(-self.damping, st.qd, out=self._r_mu)
        return TaskTerms(G, c, mu=mu, r=self._r_mu, mu_weights=w)


class JointDampingTask(Task):
    """q̈ = −K_d q̇ + K_p (q_ref − q) for every joint, plus ε ‖Γ‖² (torque regularisation).

    ``q_ref`` is the posture at :meth:`reset` (the start posture) unless set.
    """

    name = "damping"

    def __init__(
        self, k: int, damping: float = 5.0, posture_gain: float = 0.0, torque_reg: float = 1e-6
    ) -> None:
        self.k = k
        self.damping = float(damping)
        self.posture_gain = float(posture_gain)
        self.torque_reg = float(torque_reg)
        self.q_ref = np.zeros(k)
        self._eye = np.eye(k)
        self._d = np.zeros(k)

    def reset(self, q0: Array) -> None:
        self.q_ref[:] = q0

    def terms(self, ctx: TickContext) -> TaskTerms:
        st = ctx.state
        np.multiply(-self.damping, st.qd, out=self._d)
        if self.posture_gain:
            self._d += self.posture_gain * (self.q_ref - st.q)
        return TaskTerms(self._eye, self._d, eps_tau=self.torque_reg)


class JointTrajectoryTask(Task):
    """Track a joint plan: q̈ = q̈_p + K_d (q̇_p − q̇) + K_p (q_p − q), plus ε ‖Γ‖².

    The plan point (q_p, q̇_p, q̈_p) is given by :meth:`set_target` before each tick (e.g. by an
    MPC); without one (after :meth:`reset` or :meth:`clear`) the task damps the motion
    (q̈ = −K_d q̇), holding the posture.
    """

    name = "joint_trajectory"

    def __init__(
        self, k: int, stiffness: float = 100.0, damping: float = 20.0, torque_reg: float = 1e-6
    ) -> None:
        if not (stiffness > 0 and damping >= 0):
            raise ShapeError(f"stiffness must be > 0 and damping ≥ 0, got {stiffness}, {damping}")
        self.k = k
        self.stiffness = float(stiffness)
        self.damping = float(damping)
        self.torque_reg = float(torque_reg)
        self._eye = np.eye(k)
        self._d = np.zeros(k)
        self._q = np.zeros(k)
        self._qd = np.zeros(k)
        self._qdd = np.zeros(k)
        self.active = False

    def set_target(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike) -> None:
        self._q[:] = as_vector(q, self.k, "q")
        self._qd[:] = as_vector(qd, self.k, "qd")
        self._qdd[:] = as_vector(qdd, self.k, "qdd")
        self.active = True

    def clear(self) -> None:
        self.active = False

    def reset(self, q0: Array) -> None:
        self.clear()

    def terms(self, ctx: TickContext) -> TaskTerms:
        st = ctx.state
        d = self._d
        if self.active:
            np.subtract(self._qd, st.qd, out=d)
            d *= self.damping
            d += self.stiffness * (self._q - st.q)
            d += self._qdd
        else:
            np.multiply(-self.damping, st.qd, out=d)
        return TaskTerms(self._eye, d, eps_tau=self.torque_reg)


class FailedJointTask(Task):
    """Steer the free-swinging joints (failed, not locked) through the coupling:
    q̈_F = clip(K_p (q_F,0 − q_F) − K_d q̇_F, lb_F, ub_F).

    q_F,0 is each joint's position at the first tick it is failed (held until it recovers); with
    K_p = 0 the target only damps the swing. ``(lb, ub)`` keep the joint's *predicted* motion
    viable: the bounds of :func:`~.limits.joint_limit_acceleration_bounds` with the step
    ``preview_time`` (s) instead of the control period, the speed limit ``preview_speed``
    (rad/s, below the halting rule's 3 rad/s) and the deceleration ``preview_brake`` (rad/s²)
    that the coupling can plausibly give, so that braking starts while it is still gentle. As a
    least-squares level below the hand it acts only in the hand's null space, as far as the
    inertial coupling allows. No rows without a failure.
    """

    name = "failed_joints"

    def __init__(
        self,
        robot: Any,
        damping: float,
        stiffness: float = 0.0,
        preview_time: float = 0.2,
        preview_speed: float = 2.5,
        preview_brake: float = 5.0,
        margin: float = 0.02,
    ) -> None:
        if damping < 0 or stiffness < 0:
            raise ShapeError(f"damping and stiffness must be ≥ 0, got {damping}, {stiffness}")
        if not (preview_time > 0 and preview_speed > 0 and preview_brake > 0):
            raise ShapeError(
                "preview_time, preview_speed and preview_brake must be positive, got "
                f"{preview_time}, {preview_speed}, {preview_brake}"
            )
        k = robot.nq
        self.robot = robot
        self.k = k
        self.damping = float(damping)
        self.stiffness = float(stiffness)
        self.preview_time = float(preview_time)
        self.preview_speed = float(preview_speed)
        self.preview_brake = float(preview_brake)
        self.margin = float(margin)
        self._eye = np.eye(k)
        self._hold = np.zeros(k)
        self._was_failed = np.zeros(k, dtype=bool)

    def reset(self, q0: Array) -> None:
        self._was_failed[:] = False

    def preview_bounds(self, ctx: TickContext, F: list[int]) -> tuple[Array, Array]:
        """(lb, ub) of the failed joints' accelerations (rad/s²), see the class docstring."""
        from .limits import joint_limit_acceleration_bounds

        r, st = self.robot, ctx.state
        n = len(F)
        return joint_limit_acceleration_bounds(
            st.q[F],
            st.qd[F],
            r.q_min[F],
            r.q_max[F],
            np.full(n, self.preview_speed),
            np.full(n, self.preview_brake),
            self.preview_time,
            self.margin,
        )

    def terms(self, ctx: TickContext) -> TaskTerms:
        st = ctx.state
        F = list(ctx.actuation.free)
        now = np.zeros(self.k, dtype=bool)
        now[F] = True
        new = now & ~self._was_failed
        self._hold[new] = st.q[new]
        self._was_failed[:] = now
        target = self.stiffness * (self._hold[F] - st.q[F]) - self.damping * st.qd[F]
        if F:
            lb, ub = self.preview_bounds(ctx, F)
            target = np.minimum(np.maximum(target, lb), ub)
        return TaskTerms(self._eye[F], target)


class PassiveJointDampingTask(Task):
    """Damp the free-swinging joints through the coupling: q̈_F = −K_f q̇_F (no rows without a
    free-swinging joint)."""

    name = "passive"

    def __init__(self, k: int, damping: float) -> None:
        self.k = k
        self.damping = float(damping)
        self._eye = np.eye(k)

    def terms(self, ctx: TickContext) -> TaskTerms:
        F = list(ctx.actuation.free)
        return TaskTerms(self._eye[F], -self.damping * ctx.state.qd[F])
