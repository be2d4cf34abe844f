"""Limits of the hierarchical QP: boxes on the joint accelerations q̈.

A :class:`Limit` returns, at each tick, a box ``lb ≤ q̈ ≤ ub`` for the first (task) level and
optionally a tighter box for the levels below it (self-motion keeps further from the limits than
the task may go); the solver intersects the boxes of every limit and, below the first level,
widens them just enough to contain the first level's solution so that its optimum stays
feasible. Torque limits and the zero torque of failed joints are not limits of this kind: the
solver builds them in (``HierarchicalQP.torque_scale``).

Limits here: :class:`JointLimit` (position and velocity limits as viable acceleration bounds),
:class:`SelfMotionSpeedLimit` (how fast the levels below the task may move each joint) and
:class:`FailedJointSpeedLimit` (a speed barrier on the failed joints, above the task).
"""

from __future__ import annotations

import hashlib
import math
from abc import ABC, abstractmethod
from collections.abc import Iterable, Sequence
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ...compiled import FastFunction
from ...errors import ShapeError
from ...model.robot import RobotModel
from ...model.selection import JointSelection
from .tasks import TickContext

Array = NDArray[np.float64]


class _NumpyOps:
    sqrt = staticmethod(np.sqrt)
    fmax = staticmethod(np.maximum)
    fmin = staticmethod(np.minimum)


class _CasadiOps:
    sqrt = staticmethod(ca.sqrt)
    fmax = staticmethod(ca.fmax)
    fmin = staticmethod(ca.fmin)


def _limit_bounds(
    q: Any,
    qd: Any,
    q_min: Any,
    q_max: Any,
    v_max: Any,
    a_brake: Any,
    dt: float,
    margin: float,
    ops: Any,
) -> tuple[Any, Any]:
    """The formula of :func:`joint_limit_acceleration_bounds`, for NumPy or CasADi operands."""
    inv_dt = 1.0 / dt
    d_hi = (q_max - margin) - q
    d_lo = q - (q_min + margin)
    adt = a_brake * dt
    v_hi = 0.5 * (-adt + ops.sqrt(ops.fmax(adt * adt + 8.0 * a_brake * d_hi - 4.0 * adt * qd, 0.0)))
    v_lo = 0.5 * (-adt + ops.sqrt(ops.fmax(adt * adt + 8.0 * a_brake * d_lo + 4.0 * adt * qd, 0.0)))
    # Already past a bound (d < 0), the position term asks to stop where it is, not to jump
    # back within one step (which would demand accelerations of order d/dt²).
    ub = ops.fmin((v_max - qd) * inv_dt, 2.0 * inv_dt * inv_dt * (ops.fmax(d_hi, 0.0) - qd * dt))
    ub = ops.fmin(ub, (ops.fmax(v_hi, 0.0) - qd) * inv_dt)
    lb = ops.fmax((-v_max - qd) * inv_dt, -2.0 * inv_dt * inv_dt * (ops.fmax(d_lo, 0.0) + qd * dt))
    lb = ops.fmax(lb, (-ops.fmax(v_lo, 0.0) - qd) * inv_dt)
    return lb, ub


def joint_limit_acceleration_bounds(
    q: Array,
    qd: Array,
    q_min: Array,
    q_max: Array,
    v_max: Array,
    a_brake: Array,
    dt: float,
    margin: float = 0.0,
) -> tuple[Array, Array]:
    """Acceleration bounds (rad/s^2) keeping q within limits and |q̇| ≤ v_max, able to stop.

    With one step of constant q̈ = u (length dt) followed by braking at a_brake = a:

    * velocity:  (−v_max − q̇)/dt ≤ u ≤ (v_max − q̇)/dt
    * position:  q + q̇ dt + ½ u dt² stays inside [q_min + m, q_max − m]
    * viability: the velocity after the step, v = q̇ + u dt, can be braked to 0 before the limit
      from the position after the step, q + ½ (q̇ + v) dt: v² ≤ 2 a (D − ½ (q̇ + v) dt) with
      D = q_max − m − q, i.e. v ≤ v* = ½ (−a dt + √(a² dt² + 8 a D − 4 a dt q̇)); symmetric
      at the lower limit.

    Past a bound (D < 0) the position term asks the joint to stop where it is. The controller
    evaluates the same formula compiled (:class:`HierarchicalQP` builds it with CasADi).
    """
    lb, ub = _limit_bounds(q, qd, q_min, q_max, v_max, a_brake, dt, margin, _NumpyOps)
    return np.asarray(lb, dtype=np.float64), np.asarray(ub, dtype=np.float64)


def _bounds_function(
    robot: RobotModel, a_brake: Array, dt: float, margins: tuple[float, float]
) -> ca.Function:
    """(q, q̇) -> (lb, ub) of the task level and of the self-motion levels, symbolic."""
    k = robot.nq
    q = ca.SX.sym("q", k)
    qd = ca.SX.sym("qd", k)
    lim = [ca.DM(v) for v in (robot.q_min, robot.q_max, robot.v_max, a_brake)]
    outs = []
    for m in margins:
        lb, ub = _limit_bounds(q, qd, lim[0], lim[1], lim[2], lim[3], dt, m, _CasadiOps)
        outs += [lb, ub]
    # The name must be a function of the content only: it becomes the C symbol and part of the
    # cache file name, so a salted hash() would give every process (PYTHONHASHSEED) its own.
    digest = hashlib.sha256(robot.name.encode())
    for v in (robot.q_min, robot.q_max, robot.v_max, a_brake, (dt, *margins)):
        digest.update(np.ascontiguousarray(v, dtype="<f8").tobytes())
    return ca.Function(f"limit_bounds_{robot.name}_{digest.hexdigest()[:12]}", [q, qd], outs)


def _compiled_bounds(
    robot: RobotModel, a_brake: Array, dt: float, margins: tuple[float, float]
) -> FastFunction:
    """:func:`_bounds_function`, compiled."""
    return FastFunction(_bounds_function(robot, a_brake, dt, margins))


class Limit(ABC):
    """A box on q̈ (see the module docstring)."""

    name: str = "limit"

    @abstractmethod
    def bounds(self, ctx: TickContext) -> tuple[Array, Array]:
        """(lb, ub) on q̈ (rad/s²) for the first level; buffers valid until the next call."""

    def lower_level_bounds(self, ctx: TickContext) -> tuple[Array, Array] | None:
        """A tighter (lb, ub) for the levels below the first, or None (the same box). Called
        after :meth:`bounds` at the same tick."""
        return None


class JointLimit(Limit):
    """Position and velocity limits as viable acceleration bounds
    (:func:`joint_limit_acceleration_bounds`), with ``margin`` (rad) for the task level and the
    wider ``self_motion_margin`` for the levels below; compiled once (both margins in one call).

    With ``actuated_only`` the failed joints get no box: a free joint cannot be braked by its own
    torque, only through the inertial coupling, so a hard bound on its acceleration makes the
    actuated joints lurch to enforce it (and the hand with them) or makes the level infeasible.
    Its stop is physical; steer it ahead of time with a task instead
    (:class:`~.tasks.FailedJointTask` reads :attr:`last_bounds`).
    """

    name = "joint_limits"

    def __init__(
        self,
        robot: RobotModel,
        dt: float = 0.002,
        brake_acceleration: float | Array = 20.0,
        margin: float = 0.02,
        self_motion_margin: float = 0.25,
        actuated_only: bool = False,
    ) -> None:
        self.dt = float(dt)
        self.actuated_only = bool(actuated_only)
        self.margin = float(margin)
        self.self_motion_margin = max(float(self_motion_margin), self.margin)
        self.a_brake = np.broadcast_to(np.asarray(brake_acceleration, float), (robot.nq,)).copy()
        self._fun = _compiled_bounds(
            robot, self.a_brake, self.dt, (self.margin, self.self_motion_margin)
        )
        self._q, self._qd = self._fun.inputs
        self._lb, self._ub, self._lb_sm, self._ub_sm = self._fun.outputs
        k = robot.nq
        self.last_bounds = (np.zeros(k), np.zeros(k))
        """The task-level bounds of every joint at the last tick (failed ones included)."""
        self._out = [np.zeros(k) for _ in range(4)]

    def bounds(self, ctx: TickContext) -> tuple[Array, Array]:
        self._q[:] = ctx.state.q
        self._qd[:] = ctx.state.qd
        self._fun.evaluate()
        self.last_bounds[0][:] = self._lb
        self.last_bounds[1][:] = self._ub
        return self._free_failed(ctx, self._lb, self._ub, 0)

    def lower_level_bounds(self, ctx: TickContext) -> tuple[Array, Array] | None:
        if self.self_motion_margin <= self.margin:
            return None
        return self._free_failed(ctx, self._lb_sm, self._ub_sm, 2)

    def _free_failed(
        self, ctx: TickContext, lb: Array, ub: Array, slot: int
    ) -> tuple[Array, Array]:
        # a locked joint's acceleration is fixed (q̈ = 0) by the solver's equalities: no box
        act = ctx.actuation
        F = act.failed if self.actuated_only else act.locked
        if not F:
            return lb, ub
        lo, hi = self._out[slot], self._out[slot + 1]
        lo[:], hi[:] = lb, ub
        lo[list(F)], hi[list(F)] = -np.inf, np.inf
        return lo, hi


class SelfMotionSpeedLimit(Limit):
    """Speed limits on the self-motion: the levels below the first keep |q̇_j + q̈_j Δt| ≤ v_j.

    A joint that fails free-swinging keeps the velocity it had and can then be braked only through
    the inertial coupling, so the null-space motion (the GFS level's posture change above all)
    must not drive a joint that may fail to a speed it could not lose. ``speed`` (rad/s, one
    value or one per joint; ``inf`` for none) bounds every joint; the ``anticipated`` joints and
    the currently failed (free) and degraded (torque scale < 1) ones get the lower
    ``failure_speed``. A joint already faster than its bound (the task level may move it so)
    must slow down by at least
    min(a_dec, (|q̇_j| − v_j)/Δt), with a_dec = ``deceleration`` (rad/s²), rather than reach its
    bound within one step:

        ub_j = max((v_j − q̇_j)/Δt, −a_dec),   lb_j = min((−v_j − q̇_j)/Δt, a_dec).

    The first level is not bounded (its box is ±∞): the task keeps its priority, and the solver
    widens the lower levels' box to contain its solution. Locked joints get no box (their q̈ = 0
    is an equality of the solver).
    """

    name = "self_motion_speed"

    def __init__(
        self,
        robot: RobotModel,
        speed: float | ArrayLike = np.inf,
        anticipated: Iterable[int] = (),
        failure_speed: float = np.inf,
        dt: float = 0.002,
        deceleration: float = 20.0,
    ) -> None:
        k = robot.nq
        v = np.array(np.broadcast_to(speed, (k,)) if np.ndim(speed) == 0 else speed, dtype=float)
        if v.shape != (k,):
            raise ShapeError(f"self-motion speed must be one value or {k} values, got {v.shape}")
        self.anticipated = tuple(int(i) for i in anticipated)
        for name, value in (("speed", v), ("failure_speed", np.array([failure_speed]))):
            if np.any(np.isnan(value)) or np.any(value <= 0.0):
                raise ShapeError(f"self-motion {name} must be > 0 rad/s (inf: none), got {value}")
        if not np.isfinite(dt) or dt <= 0.0 or not np.isfinite(deceleration) or deceleration <= 0:
            raise ShapeError(
                f"dt and deceleration must be finite and > 0, got dt={dt}, "
                f"deceleration={deceleration}"
            )
        if any(not 0 <= i < k for i in self.anticipated):
            raise ShapeError(f"anticipated joints {self.anticipated} out of range 0..{k - 1}")
        self.speed = v.astype(float)
        self.failure_speed = float(failure_speed)
        self.dt = float(dt)
        self.deceleration = float(deceleration)
        self._v = self.speed.copy()
        self._v[list(self.anticipated)] = np.minimum(self._v[list(self.anticipated)], failure_speed)
        self._v_now = self._v.copy()
        self._inf = (np.full(k, -np.inf), np.full(k, np.inf))
        self._lb, self._ub = np.zeros(k), np.zeros(k)

    def bounds(self, ctx: TickContext) -> tuple[Array, Array]:
        return self._inf

    def speeds(self, act: JointSelection) -> Array:
        """v_j of every joint under ``act`` (rad/s): ``speed``, at most ``failure_speed`` on the
        anticipated, failed and degraded joints. The array is this limit's own buffer, valid
        until the next call: read it, copy it, never write into it."""
        v = self._v
        if act.failed or act.scale:
            v = self._v_now
            v[:] = self._v
            if act.failed:
                v[list(act.failed)] = np.minimum(v[list(act.failed)], self.failure_speed)
            if act.scale:
                weak = act.torque_scale < 1.0
                v[weak] = np.minimum(v[weak], self.failure_speed)
        return v

    def lower_level_bounds(self, ctx: TickContext) -> tuple[Array, Array] | None:
        act = ctx.actuation
        v = self.speeds(act)
        qd = ctx.state.qd
        inv_dt = 1.0 / self.dt
        np.maximum((v - qd) * inv_dt, -self.deceleration, out=self._ub)
        np.minimum((-v - qd) * inv_dt, self.deceleration, out=self._lb)
        if act.locked:
            self._lb[list(act.locked)] = -np.inf
            self._ub[list(act.locked)] = np.inf
        return self._lb, self._ub


class FailedJointSpeedLimit(Limit):
    """A speed barrier on the free-swinging and degraded joints, at every level, the first too:

        −γ (v + q̇_j) ≤ q̈_j ≤ γ (v − q̇_j)

    for every free-swinging joint and every joint whose torque scale is below 1, with v =
    ``speed`` (rad/s) and γ = ``rate`` (1/s); other joints get no box. It is a control barrier
    function on h = v − |q̇_j| (ḣ ≥ −γ h): the joint may approach v at a rate that falls as it
    gets closer, and one already faster than v must slow down in proportion to the excess. A free
    joint is braked only through the inertial coupling (A_F q̈ + h_F = 0 ties its q̈ to the
    others'), so at the first level the barrier outranks the hand task: the hand gives way
    before the failed joint reaches the speed at which the arm is lost (the halting rule's
    3 rad/s, :mod:`ftc_opt.sim.halting`). When the barrier cannot hold within the torque limits,
    the solver widens the box by the smallest slack (``SOLVED_WITH_LIMIT_SLACK``). Locked joints
    get no box (their q̈ = 0 is an equality of the solver).
    """

    name = "failed_joint_speed"

    def __init__(self, robot: RobotModel, speed: float, rate: float) -> None:
        for label, value in (("speed", speed), ("rate", rate)):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ShapeError(f"failed-joint {label} must be a number, got {value!r}")
            if not (math.isfinite(value) and value > 0.0):
                raise ShapeError(f"failed-joint {label} must be finite and > 0, got {value!r}")
        k = robot.nq
        self.speed = float(speed)
        self.rate = float(rate)
        self._inf = (np.full(k, -np.inf), np.full(k, np.inf))
        self._lb, self._ub = np.zeros(k), np.zeros(k)

    def bounds(self, ctx: TickContext) -> tuple[Array, Array]:
        act = ctx.actuation
        ix = act.index
        if not (ix.free.size or act.scale):
            return self._inf
        watched = act.torque_scale < 1.0  # failed (0) and degraded
        watched[ix.locked] = False
        qd = ctx.state.qd[watched]
        self._lb[:], self._ub[:] = self._inf
        self._ub[watched] = self.rate * (self.speed - qd)
        self._lb[watched] = -self.rate * (self.speed + qd)
        return self._lb, self._ub


def first_level_box(
    limits: Sequence[Limit], ctx: TickContext, lb: Array, ub: Array
) -> tuple[Array, Array]:
    """The intersection of every limit's box for the first level, written into (lb, ub) and
    returned (±inf without limits)."""
    lb[:] = -np.inf
    ub[:] = np.inf
    for lim in limits:
        lo, hi = lim.bounds(ctx)
        np.maximum(lb, lo, out=lb)
        np.minimum(ub, hi, out=ub)
    return lb, ub


def lower_level_box(
    limits: Sequence[Limit],
    ctx: TickContext,
    lb: Array,
    ub: Array,
    qdd_top: Array,
    out: tuple[Array, Array],
) -> tuple[Array, Array]:
    """The levels' box below the first, written into ``out``: the first level's box (lb, ub)
    within the limits' tighter boxes, widened to contain the first level's solution
    ``qdd_top`` (so that its optimum stays feasible)."""
    lo, hi = out
    lo[:], hi[:] = lb, ub
    for lim in limits:
        box = lim.lower_level_bounds(ctx)
        if box is not None:
            np.maximum(lo, box[0], out=lo)
            np.minimum(hi, box[1], out=hi)
    np.minimum(lo, qdd_top, out=lo)
    np.maximum(hi, qdd_top, out=hi)
    return lo, hi
