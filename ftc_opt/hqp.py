"""Hierarchical QP controller that minimises the GFS: the project's core.

Decision variables z = (q̈, Γ) ∈ R^{2k}. Constraints shared by every level (never relaxed):

* dynamics          A q̈ − Γ = −(b + g)
* failed joints     Γ_i = 0 exactly (box [0, 0]) for i in the actuation selection's failed set
* torque limits     |Γ_i| ≤ s_i τ_max,i, with a per-joint scale s_i ∈ [0, 1] for partially
                    degraded actuators (:meth:`HierarchicalQP.set_torque_scale`)
* joint limits      q̈_min ≤ q̈ ≤ q̈_max: position and velocity limits turned into acceleration
                    bounds that can still stop in time (:func:`joint_limit_acceleration_bounds`);
                    if they conflict with the constraints above they are relaxed by the smallest
                    slack (an extra QP) and the slack is reported. The levels below the task use
                    a wider position margin (self-motion keeps away from the limits), widened
                    where needed to contain the task level's solution.

Levels, solved lexicographically (each keeps the optimal image C_j q̈ = C_j q̈_j* of the levels
above as an equality; for a least-squares level that image is unique, so this is exactly its
optimal set):

1. hand task        minimise ‖J q̈ − (ẍ* − J̇q̇)‖²
2. GFS reduction    Gauss-Newton step on ẍ_f: with constant q̈ over a preview time T_p,
                    ẍ_f⁺ ≈ ẍ_f + D_q (q̇ T_p + ½ q̈ T_p²) + D_q̇ q̈ T_p; minimise
                    ‖W^½ (ẍ_f⁺ − (1 − α) ẍ_f)‖² + μ ‖q̈ + K_d q̇‖², where α is the fraction of
                    ẍ_f removed per preview and μ (relative to ‖G‖²_F) a Levenberg-Marquardt
                    damping. For a residual linear in q and α = 1 this gives the task-space
                    dynamics ë = −(2/T_p²) e − (2/T_p) ė (damping ratio 1/√2).
3. regularisation   minimise ‖q̈ + K_d q̇ − K_p (q_ref − q)‖² + ε ‖Γ‖²

Each level's problem is built (:meth:`HierarchicalQP.build_levels`,
:meth:`HierarchicalQP.level_problem`) separately from its solve so that tests can inspect it.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import as_vector
from .compiled import FastFunction
from .control import Controller, TaskGains
from .errors import ShapeError
from .indices import GfsIndex
from .qp import QpBackend, QpProblem, make_backend
from .robot import RobotModel
from .selection import JointSelection
from .state import RobotState
from .trajectories import TaskReference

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


def _sqrt_psd(W: Array) -> Array:
    """R with W = R Rᵀ for a symmetric PSD W, so that ‖Rᵀ e‖² = eᵀ W e."""
    w, V = np.linalg.eigh(W)
    return np.asarray(V * np.sqrt(np.maximum(w, 0.0)), dtype=np.float64)


@dataclass(frozen=True)
class HqpSettings:
    """Parameters of :class:`HierarchicalQP` (units in comments)."""

    task: TaskGains = field(default_factory=TaskGains)
    preview_time: float = 0.35  # T_p of the GFS Gauss-Newton step, s
    gfs_reduction: float = 1.0  # α: level 2 asks ẍ_f⁺ = (1 − α) ẍ_f over the preview, -
    gfs_levenberg: float = 1e-2  # μ: level 2 adds μ ‖q̈ + K_d q̇‖² (Levenberg-Marquardt), -
    damping: float = 5.0  # K_d of level 3 (and of level 2's damping term), 1/s
    posture_gain: float = 0.0  # K_p of level 3, 1/s^2
    task_levenberg: float = 1e-10  # μ₁ of level 1's uniqueness term, -
    torque_regularisation: float = 1e-6  # ε of level 3, (rad/s^2)^2 per (N m)^2
    limit_dt: float = 0.002  # step of the joint-limit bounds, s (the control period)
    brake_acceleration: float = 20.0  # a_brake, rad/s^2
    limit_margin: float = 0.02  # m of the position bounds of the hand task, rad
    self_motion_margin: float = 0.25  # wider margin for the levels below the task, rad
    gfs_level: bool = True  # False: skip level 2 (task + regularisation only)
    regularisation_level: bool = True  # False: rely on level 2's damping term (one QP less)
    passive_damping: float = 0.0  # K_f of an optional level 1b on failed joints, 1/s; 0: off
    passive_weight: float = 0.0  # w: level 2's damping term weighs failed joints (1 + w), -


@dataclass(frozen=True)
class LevelResult:
    """One level's outcome: solver status, residual of its objective, slack, effort."""

    name: str
    found: bool
    status: str
    residual: float  # ‖C z − d‖ of the level's least-squares objective at the solution
    iterations: int
    solve_us: float


@dataclass
class HqpResult:
    """Outcome of one HQP tick. ``found`` is True when every level was solved."""

    found: bool
    status: str
    qdd: Array
    tau: Array
    levels: list[LevelResult]
    limit_slack: float  # ‖relaxation of the joint-limit bounds‖∞, rad/s^2 (0 when feasible)
    total_us: float


@dataclass
class Level:
    """One least-squares level over q̈: minimise ‖C q̈ − d‖² + μ ‖q̈ − r‖² + ε ‖Γ‖².

    Only ``C q̈ = C q̈*`` is kept as a constraint for the levels below (the μ term is a
    Levenberg-Marquardt damping of this level, not a task of its own).
    """

    name: str
    C: Array  # (m x k) rows over q̈
    d: Array  # (m,)
    mu: float = 0.0  # μ, weight of the damping term
    r: Array | None = None  # target q̈ of the damping term
    mu_extra: Array | None = None  # extra per-joint weights of the damping term (× μ)
    eps_tau: float = 0.0  # ε, torque regularisation


class HierarchicalQP(Controller):
    """Strict-priority QP controller: hand task > GFS reduction > posture/damping.

    Args:
        robot: the arm.
        anticipated: failure-anticipated joints of the GFS (names or indices), i.e. Š.
        weight: W_𝓕 (3 x 3 PSD), default identity.
        settings: :class:`HqpSettings`.
        backend: ``"proxsuite"`` (default) or a qpsolvers name, or a :class:`QpBackend` factory
            result per level (pass a name; each level gets its own persistent instance).
        gfs_index: reuse a compiled :class:`GfsIndex` (must match ``anticipated``).
    """

    name = "hqp_gfs"

    def __init__(
        self,
        robot: RobotModel,
        anticipated: Iterable[str | int],
        weight: ArrayLike | None = None,
        settings: HqpSettings | None = None,
        backend: str = "proxsuite",
        gfs_index: GfsIndex | None = None,
    ) -> None:
        self.settings = settings or HqpSettings()
        super().__init__(robot, self.settings.task)
        k = self.k
        self.gfs = gfs_index or GfsIndex(robot, list(anticipated), weight=weight)
        self.anticipated = self.gfs.selection
        W = self.gfs.W
        self._W_half = None if np.array_equal(W, np.eye(3)) else _sqrt_psd(W)
        self.backend_name = backend
        self._backends: list[QpBackend] = [make_backend(backend) for _ in range(5)]
        self.torque_scale = np.ones(k)
        self._tau_lim = robot.tau_max.copy()  # torque_scale * tau_max
        self._lb_sm = np.zeros(2 * k)
        self._ub_sm = np.zeros(2 * k)
        self.q_ref = robot.home.copy()
        self._a_brake = np.full(k, self.settings.brake_acceleration)
        sets = self.settings
        self._bounds_fun = _compiled_bounds(
            robot,
            self._a_brake,
            sets.limit_dt,
            (sets.limit_margin, max(sets.self_motion_margin, sets.limit_margin)),
        )
        self._bq, self._bqd = self._bounds_fun.inputs
        self._lb_task, self._ub_task, self._lo_sm, self._hi_sm = self._bounds_fun.outputs
        n = 2 * k
        self._n = n
        self._eye_k = np.eye(k)
        self._lb = np.zeros(n)
        self._ub = np.zeros(n)
        self.last_result: HqpResult | None = None
        self._problems: dict[tuple[int, int], QpProblem] = {}

    # ------------------------------------------------------------------ configuration
    def set_torque_scale(self, scale: ArrayLike) -> None:
        """Per-joint torque-limit scale in [0, 1] (a partially degraded actuator)."""
        s = as_vector(scale, self.k, "torque scale")
        if np.any(s < 0) or np.any(s > 1):
            raise ShapeError(f"torque scale must lie in [0, 1], got {s}")
        self.torque_scale[:] = s
        self._tau_lim[:] = s * self.robot.tau_max

    def reset(self, q0: Array) -> None:
        super().reset(q0)
        self.q_ref = np.array(q0, dtype=float)
        self._backends = [make_backend(self.backend_name) for _ in range(5)]
        self._problems = {}

    # ------------------------------------------------------------------ problem building
    def bounds(self, st: RobotState, actuation: JointSelection) -> tuple[Array, Array]:
        """Box bounds on z = (q̈, Γ): joint-limit accelerations and (scaled) torque limits.

        Also evaluates the self-motion bounds (wider margin) used below the task level.
        """
        k = self.k
        self._bq[:] = st.q
        self._bqd[:] = st.qd
        self._bounds_fun.evaluate()
        self._lb[:k], self._ub[:k] = self._lb_task, self._ub_task
        self._lb[k:], self._ub[k:] = -self._tau_lim, self._tau_lim
        for i in actuation.failed:
            self._lb[k + i] = self._ub[k + i] = 0.0
        return self._lb, self._ub

    def _self_motion_bounds(
        self, st: RobotState, lb: Array, ub: Array, qdd_task: Array
    ) -> tuple[Array, Array]:
        """Bounds of the levels below the task: acceleration bounds with the wider self-motion
        margin (computed by :meth:`bounds`), widened where needed to contain the task level's
        solution so that the kept task optimum stays feasible: the task may use the whole
        range, self-motion may not."""
        k = self.k
        lo = np.maximum(self._lo_sm, lb[:k])
        hi = np.minimum(self._hi_sm, ub[:k])
        np.minimum(lo, qdd_task, out=self._lb_sm[:k])
        np.maximum(hi, qdd_task, out=self._ub_sm[:k])
        self._lb_sm[k:], self._ub_sm[k:] = lb[k:], ub[k:]
        return self._lb_sm, self._ub_sm

    def build_levels(
        self, st: RobotState, xdd_star: Array, actuation: JointSelection | None = None
    ) -> list[Level]:
        """The least-squares objectives of the levels (see the module docstring)."""
        k, s = self.k, self.settings
        # A vanishing damping term makes level 1's solution unique (the least-effort task
        # solution), so the self-motion bounds built around it do not depend on the solver.
        levels = [
            Level("task", st.J, xdd_star - st.Jdqd, mu=s.task_levenberg, r=-s.damping * st.qd)
        ]
        if actuation is not None and actuation.failed and s.passive_damping > 0.0:
            F = list(actuation.failed)
            levels.append(Level("passive", self._eye_k[F], -s.passive_damping * st.qd[F]))
        if s.gfs_level:
            r, Dq, Dqd, _ = self.gfs.residual_and_jacobians(st.q, st.qd, xdd_star)
            T = s.preview_time
            G = 0.5 * T * T * Dq + T * Dqd
            c = -(s.gfs_reduction * r + T * (Dq @ st.qd))
            if self._W_half is not None:
                G, c = self._W_half.T @ G, self._W_half.T @ c
            mu = s.gfs_levenberg * max(float(np.vdot(G, G)), 1e-12)
            extra = None
            if actuation is not None and actuation.failed and s.passive_weight > 0.0:
                extra = np.zeros(k)
                extra[list(actuation.failed)] = s.passive_weight
            levels.append(Level("gfs", G, c, mu=mu, r=-s.damping * st.qd, mu_extra=extra))
        if s.regularisation_level or not s.gfs_level:
            d3 = -s.damping * st.qd
            if s.posture_gain:
                d3 += s.posture_gain * (self.q_ref - st.q)
            levels.append(Level("regularisation", self._eye_k, d3, eps_tau=s.torque_regularisation))
        return levels

    def level_problem(
        self,
        st: RobotState,
        level: Level,
        kept: Sequence[tuple[Array, Array]],
        lb: Array,
        ub: Array,
        out: QpProblem | None = None,
    ) -> QpProblem:
        """QP of one level over z = (q̈, Γ): its objective, the dynamics A q̈ − Γ = −h, the kept
        optima C_j q̈ = C_j q̈_j* of the levels above, and the box bounds.

        With ``out`` (a problem of the right shape) the data are written in place.
        """
        k, n = self.k, self._n
        n_eq = k + sum(C.shape[0] for C, _ in kept)
        if out is None:
            out = QpProblem(
                H=np.zeros((n, n)),
                g=np.zeros(n),
                A=np.zeros((n_eq, n)),
                b=np.zeros(n_eq),
                C=np.zeros((0, n)),
                l=np.zeros(0),
                u=np.zeros(0),
                lb=np.zeros(n),
                ub=np.zeros(n),
            )
            out.A[:k, k:] = -self._eye_k
        H, g = out.H, out.g
        C = level.C
        H[:k, :k] = C.T @ C
        g[:k] = C.T @ level.d
        np.negative(g, out=g)
        if level.mu > 0.0 and level.r is not None:
            diag = H.reshape(-1)[:: n + 1]  # a view of H's diagonal
            diag[:k] += level.mu if level.mu_extra is None else level.mu * (1.0 + level.mu_extra)
            w = level.mu if level.mu_extra is None else level.mu * (1.0 + level.mu_extra)
            g[:k] -= w * level.r
        H[k:, k:] = level.eps_tau * self._eye_k
        out.A[:k, :k] = st.A
        np.negative(st.h, out=out.b[:k])
        row = k
        for C, d in kept:
            m = C.shape[0]
            out.A[row : row + m, :k] = C
            out.b[row : row + m] = d
            row += m
        out.lb[:] = lb
        out.ub[:] = ub
        return out

    def limit_relaxation(self, st: RobotState, lb: Array, ub: Array) -> tuple[Array, Array, float]:
        """Smallest relaxation of the acceleration bounds compatible with dynamics and torques.

        Solves  min ‖q̈ − p‖²  over (q̈, Γ, p) with A q̈ − Γ = −h, Γ in its box and p in the
        acceleration box (an inverted box, lb > ub, is first swapped), then widens the bounds
        just enough to contain q̈. Returns the new bounds and the slack ‖q̈ − p‖∞ (rad/s^2).
        """
        k, n = self.k, self._n
        lo = np.minimum(lb[:k], ub[:k])
        hi = np.maximum(lb[:k], ub[:k])
        H = np.zeros((3 * k, 3 * k))
        H[:k, :k] = self._eye_k
        H[:k, 2 * k :] = -self._eye_k
        H[2 * k :, :k] = -self._eye_k
        H[2 * k :, 2 * k :] = self._eye_k
        H[k : 2 * k, k : 2 * k] = 1e-9 * self._eye_k
        A = np.zeros((k, 3 * k))
        A[:, :k] = st.A
        A[:, k : 2 * k] = -self._eye_k
        big = 1e10
        prob = QpProblem(
            H=H + 1e-12 * np.eye(3 * k),
            g=np.zeros(3 * k),
            A=A,
            b=-st.h,
            C=np.zeros((0, 3 * k)),
            l=np.zeros(0),
            u=np.zeros(0),
            lb=np.concatenate([np.full(k, -big), lb[k:n], lo]),
            ub=np.concatenate([np.full(k, big), ub[k:n], hi]),
        )
        sol = self._backends[-1].solve(prob)
        lb2, ub2 = lb.copy(), ub.copy()
        if not sol.found:
            return lb2, ub2, float("inf")
        qdd = sol.z[:k]
        slack = float(np.abs(qdd - sol.z[2 * k :]).max())
        lb2[:k] = np.minimum(lo, qdd) - 1e-9
        ub2[:k] = np.maximum(hi, qdd) + 1e-9
        return lb2, ub2, slack

    # ------------------------------------------------------------------ solving
    def solve(self, st: RobotState, xdd_star: Array, actuation: JointSelection) -> HqpResult:
        """Solve every level at the current state; never raises on infeasibility."""
        t0 = time.perf_counter_ns()
        k = self.k
        lb, ub = self.bounds(st, actuation)
        slack = 0.0
        if np.any(lb[:k] > ub[:k]):
            lb, ub, slack = self.limit_relaxation(st, lb, ub)
        levels = self.build_levels(st, xdd_star, actuation)
        kept: list[tuple[Array, Array]] = []
        results: list[LevelResult] = []
        z: Array | None = None
        status = "solved"
        for i, level in enumerate(levels):
            key = (i, k + sum(C.shape[0] for C, _ in kept))
            prob = self.level_problem(st, level, kept, lb, ub, self._problems.get(key))
            self._problems[key] = prob
            sol = self._backends[i].solve(prob)
            if not sol.found and i == 0 and slack == 0.0:
                # Joint-limit bounds may be infeasible with the torque box: relax and retry.
                lb, ub, slack = self.limit_relaxation(st, lb, ub)
                prob = self.level_problem(st, level, kept, lb, ub, prob)
                sol = self._backends[i].solve(prob)
            if not sol.found:
                results.append(
                    LevelResult(level.name, False, sol.status, np.nan, sol.iterations, sol.solve_us)
                )
                status = f"level '{level.name}' not solved ({sol.status})"
                break
            z = sol.z
            achieved = level.C @ z[:k]
            err = achieved - level.d
            residual = math.sqrt(float(err @ err))
            results.append(
                LevelResult(level.name, True, sol.status, residual, sol.iterations, sol.solve_us)
            )
            kept.append((level.C, achieved))
            if (
                i == 0
                and slack == 0.0
                and self.settings.self_motion_margin > self.settings.limit_margin
            ):
                lb, ub = self._self_motion_bounds(st, lb, ub, z[:k])
        found = z is not None and len(results) == len(levels) and all(r.found for r in results)
        if z is None:
            qdd = np.zeros(k)
            tau = np.zeros(k)
            tau[list(actuation.actuated)] = st.h[list(actuation.actuated)]
            status = status if status != "solved" else "no level solved"
        else:
            qdd, tau = z[:k].copy(), z[k:].copy()
        tau[list(actuation.failed)] = 0.0
        np.clip(tau, -self._tau_lim, self._tau_lim, out=tau)
        res = HqpResult(
            found=found,
            status=status
            if not found
            else ("solved" if slack == 0.0 else "solved with limit slack"),
            qdd=qdd,
            tau=tau,
            levels=results,
            limit_slack=slack,
            total_us=(time.perf_counter_ns() - t0) / 1e3,
        )
        self.last_result = res
        return res

    def compute(
        self, st: RobotState, ref: TaskReference, actuation: JointSelection, t: float
    ) -> NDArray[np.float64]:
        xdd = self.task_acceleration(st, ref)
        res = self.solve(st, xdd, actuation)
        self.tau[:] = res.tau
        return self.tau
