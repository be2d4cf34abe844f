"""The hierarchical QP controller: tasks by priority, limits, failed joints at zero torque.

Decision variables: the joint accelerations q̈ ∈ Rᵏ only; the torques are Γ = A q̈ + h (A the
joint-space inertia, h = b + g). Constraints of every level, never relaxed:

* failed joints     A_F q̈ + h_F = 0 (zero torque) on the free-swinging joints F, q̈_L = 0 on
                    the locked ones L (braked: their torque is the brake's, unknown and unused)
* torque limits     −s τ_max − h ≤ A q̈ ≤ s τ_max − h on the actuated joints, with a per-joint
                    scale s ∈ [0, 1]: the product of :meth:`HierarchicalQP.set_torque_scale` and
                    the actuation's ``scale`` (a degraded actuator delivers s of its command, so
                    the command is Γ / s, within ±τ_max)
* limits            lb ≤ q̈ ≤ ub, the intersection of every :class:`~.limits.Limit`'s box; if
                    the box conflicts with the constraints above it is widened by the smallest
                    slack (one extra QP, reported as ``limit_slack``).
* torque demand     optionally (:meth:`HierarchicalQP.set_torque_demand`), on the levels below
                    the first only, Γ_j ≥ p (p > 0) or Γ_j ≤ p (p < 0) on one actuated joint j:
                    an active fault probe, met by the hand task's null space. A level that
                    cannot meet it is solved again without it (``HqpResult.demand_met`` False).

Levels are solved lexicographically: level j minimises the sum of its tasks' least-squares terms
(:mod:`.tasks`) subject to the constraints and to C_i q̈ = C_i q̈* for every level i above it
(the optimal image of a least-squares level is unique, so this is exactly its optimal set), with
q̈* the latest solution, so that the kept equalities are consistent with each other.

Every tick ends in bounded time: the solves of one tick share an iteration budget (proxsuite inner
iterations; no time limits, which would make results depend on the machine), and a failed or
unaffordable solve falls back (:class:`HqpStatus`):

* a level below the first fails: the solution of the levels above it is kept
  (``LOWER_LEVEL_FALLBACK``, with the level's name in ``fallback_level``);
* the first level fails even with relaxed limits: q̈ minimises ‖q̈ + K_d q̇‖² subject to the
  failed-joint and torque constraints only (``TASK_FALLBACK``): the arm is braked, within its
  torques, with exact zero torque at the failed joints;
* that fails too: Γ = clip(h) on the actuated joints, 0 on the failed ones (``SAFE_TORQUE``).
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..._validate import as_vector
from ...errors import ShapeError
from ...model.robot import RobotModel
from ...model.selection import JointSelection
from ...model.state import RobotState
from ...qp import QpBackend, QpProblem, QpSolution, QpStatus, make_backend
from ...trajectories import TaskReference
from ..base import Controller, TaskGains
from .limits import Limit, first_level_box, lower_level_box
from .problems import (
    HeldJoints,
    TorqueDemand,
    flat_level_problem,
    level_qp,
    relaxation_qp,
    torque_rows,
)
from .tasks import GfsTask, Task, TaskTerms, TickContext

Array = NDArray[np.float64]
_sum = np.add.reduce  # ndarray.sum without its Python-level wrapper (the same reduction)


def _box_has_nan(lb: Array, ub: Array) -> bool:
    """True when the box holds a NaN (it may hold ±inf)."""
    return math.isnan(float(_sum(lb))) or math.isnan(float(_sum(ub)))


def _finite(p: QpProblem) -> bool:
    """True when every number of the problem data is finite (the box may hold ±inf, not NaN).

    A NaN or an infinity anywhere in H, g, A, b or C makes its sum non-finite, so one sum per
    block decides (cheaper than elementwise tests in the 500 Hz loop).
    """
    total = float(p.H.sum()) + float(p.g.sum()) + float(p.A.sum()) + float(p.b.sum())
    total += float(p.C.sum()) + float(p.l.sum()) + float(p.u.sum())
    if not math.isfinite(total):
        return False
    return not _box_has_nan(p.lb, p.ub)


def joint_command(
    st: RobotState, z: Array | None, actuation: JointSelection, tau_lim: Array
) -> tuple[Array, Array]:
    """(q̈, τ) of a tick's solution z: Γ = A q̈ + h, 0 on the failed joints, within ±τ_lim and
    divided by the actuated joints' torque scale (a degraded actuator delivers s of its command);
    without a solution (``SAFE_TORQUE``) q̈ = 0 and Γ = h on the actuated joints."""
    U = actuation.index.actuated
    tau = np.zeros(st.k)
    if z is None:
        qdd = np.zeros(st.k)
        tau[U] = st.h[U]
    else:
        qdd = z.copy()
        tau[:] = st.A @ qdd + st.h
    if not math.isfinite(float(tau.sum())):  # only with a non-finite state (SAFE_TORQUE)
        tau[~np.isfinite(tau)] = 0.0
    tau[actuation.index.failed] = 0.0
    # clip(τ, −τ_lim, τ_lim) as min(max(τ, −τ_lim), τ_lim): np.clip's own overhead is several
    # times that of the two ufuncs on a k-vector
    np.maximum(tau, np.negative(tau_lim), out=tau)
    np.minimum(tau, tau_lim, out=tau)
    if actuation.scale:
        tau[U] /= actuation.torque_scale[U]
    return qdd, tau


def _outer_limit(backend: QpBackend, iterations: int) -> int:
    """Outer iterations for a proxsuite solve of about ``iterations`` inner ones: n = ⌊iterations
    / m⌋ (at least 1) with m = ``max_iter_in``. Proxsuite counts up to m + 1 inner iterations
    per outer one, so a solve uses at most n (m + 1), i.e. iterations (1 + 1/m), or m + 1."""
    inner = int(getattr(backend, "max_iter_in", 1))
    return max(1, iterations // max(1, inner))


def relaxed_box(
    ctx: TickContext, lb: Array, ub: Array, tau_lim: Array, backend: QpBackend, iterations: int
) -> tuple[Array, Array, float, int]:
    """The smallest widening of the box [lb, ub] compatible with the failed-joint and torque
    constraints (:func:`~.problems.relaxation_qp`, solved within ``iterations`` inner
    iterations): the widened box, the slack ‖q̈ − p‖∞ (rad/s², inf if the QP fails) and the
    iterations used."""
    k = ctx.state.k
    lo, hi = np.minimum(lb, ub), np.maximum(lb, ub)
    prob = relaxation_qp(ctx.state, ctx.actuation, lb, ub, tau_lim)
    sol = backend.solve(prob, _outer_limit(backend, iterations))
    if not sol.found:
        return lo, hi, math.inf, sol.iterations
    qdd = sol.z[:k]
    slack = float(np.abs(qdd - sol.z[k:]).max())
    return np.minimum(lo, qdd) - 1e-6, np.maximum(hi, qdd) + 1e-6, slack, sol.iterations


class HqpStatus(enum.Enum):
    """Outcome of one HQP tick (see the module docstring)."""

    SOLVED = "solved"
    SOLVED_WITH_LIMIT_SLACK = "solved_with_limit_slack"
    LOWER_LEVEL_FALLBACK = "lower_level_fallback"
    TASK_FALLBACK = "task_fallback"
    SAFE_TORQUE = "safe_torque"


@dataclass(slots=True)
class LevelResult:
    """One level's solve: its name, the QP outcome, the residual ‖C q̈ − d‖ of its stacked
    least-squares rows at the solution (NaN if not solved), iterations and wall time (µs).
    ``closed_form`` is True when the level was solved without a QP solver, by a closed form
    that meets its KKT conditions (:class:`~.compiled_gfs.CompiledGfsHqp`): 0 iterations, its
    time in the assembly's."""

    name: str
    found: bool
    code: QpStatus
    residual: float
    iterations: int
    solve_us: float
    closed_form: bool = False


@dataclass
class HqpResult:
    """Outcome of one tick; ``found`` is True when every level was solved."""

    found: bool
    status: HqpStatus
    fallback_level: str | None
    qdd: Array
    tau: Array
    levels: list[LevelResult]
    limit_slack: float  # ‖widening of the limit box‖∞, rad/s² (0 when it was feasible)
    total_us: float
    demand_met: bool | None = None  # the torque demand held at every level (None: no demand)
    iterations: int = 0  # every solver iteration of the tick (proxsuite inner iterations; 0
    # with qpsolvers backends): those in ``levels`` and those of solves whose result was not kept
    # (limit relaxations, a level retried without the demand or damped, the held model's attempt)


class HierarchicalQP(Controller):
    """Strict-priority QP controller over q̈ (see the module docstring).

    Args:
        robot: the arm.
        levels: task lists, highest priority first (e.g. ``[[HandTask()], [GfsTask(index)],
            [JointDampingTask(k)]]``).
        limits: boxes on q̈ (e.g. ``[JointLimit(robot)]``).
        gains: PD gains of ẍ* = k_p (x_d − x) + k_v (ẋ_d − ẋ) + ẍ_d (the hand reference).
        backend: ``"proxsuite"`` or a qpsolvers name; each level keeps its own instance (warm
            starts).
        fallback_damping: K_d (1/s) of the task fallback ‖q̈ + K_d q̇‖².
        iteration_budget: solver iterations (proxsuite inner iterations) shared by the levels of
            one tick and the limit relaxation; a level that finds the budget spent is not
            solved (the levels above it are kept). The task fallback has its own
            ``fallback_iterations``.
        retry_damping: μ of the damped least squares the first level is retried with once when
            its solver reaches its iteration limit (a near-singular Hessian), before falling
            back.
        held: still free joints modelled as held by their gearbox (:class:`~.problems.HeldJoints`);
            a tick whose levels fail with that model is solved again with the free one.
    """

    name = "hqp"

    def __init__(
        self,
        robot: RobotModel,
        levels: Sequence[Sequence[Task]],
        limits: Sequence[Limit] = (),
        *,
        gains: TaskGains | None = None,
        backend: str = "proxsuite",
        fallback_damping: float = 5.0,
        iteration_budget: int = 800,
        fallback_iterations: int = 150,
        retry_damping: float = 1e-5,
        held: HeldJoints | None = None,
        name: str | None = None,
    ) -> None:
        super().__init__(robot, gains)
        if not levels or any(not lv for lv in levels):
            raise ShapeError("HierarchicalQP needs at least one level, each with a task")
        for lv in levels:
            for task in lv:
                if not isinstance(task, Task):
                    raise ShapeError(f"levels hold Task objects, got {type(task).__name__}")
        for lim in limits:
            if not isinstance(lim, Limit):
                raise ShapeError(f"limits hold Limit objects, got {type(lim).__name__}")
        self.levels = [list(lv) for lv in levels]
        self.level_names = ["+".join(t.name for t in lv) for lv in self.levels]
        self.limits = list(limits)
        if name is not None:
            self.name = name
        self.backend_name = backend
        make_backend(backend)  # validate the name now, not in the loop
        self.fallback_damping = float(fallback_damping)
        if iteration_budget < 1 or fallback_iterations < 1:
            raise ShapeError(
                f"iteration budgets must be ≥ 1, got {iteration_budget}, {fallback_iterations}"
            )
        self.iteration_budget = int(iteration_budget)
        self.retry_damping = float(retry_damping)
        self.fallback_iterations = int(fallback_iterations)
        self._remaining = self.iteration_budget
        k = self.k
        gfs = [t for lv in self.levels for t in lv if isinstance(t, GfsTask)]
        self.anticipated = gfs[0].index.selection if gfs else None
        self.torque_scale = np.ones(k)
        self._tau_lim = robot.tau_max.copy()
        self._tau_lim_base = robot.tau_max.copy()
        self._lb, self._ub, self._lb_low, self._ub_low = (np.zeros(k) for _ in range(4))
        self._eye = np.eye(k)
        self._scratch = RobotState(robot)  # the state of warm_up's throwaway tick
        self.last_result: HqpResult | None = None
        self._rows: tuple[Array, Array, Array] | None = None  # this tick's torque rows
        self.held = held or HeldJoints()
        """Still free joints modelled as held (:class:`~.problems.HeldJoints`; off by default)."""
        self.demand = TorqueDemand(k)
        """The torque demand of :meth:`set_torque_demand` (none by default)."""
        self._new_backends()

    def _new_backends(self) -> None:
        n = len(self.levels) + 2
        self._backends: list[QpBackend] = [make_backend(self.backend_name) for _ in range(n)]
        # per (level, equalities, torque rows): the level's QP over one flat buffer (its sum
        # tells whether the data are finite), and the tick's torque rows per row count
        self._problems: dict[tuple[int, int, int], tuple[QpProblem, Array]] = {}
        self._torque_rows: dict[int, tuple[Array, Array, Array]] = {}

    # ------------------------------------------------------------------ configuration
    def set_torque_scale(self, scale: ArrayLike) -> None:
        """Per-joint torque-limit scale in [0, 1] (a partially degraded actuator)."""
        s = as_vector(scale, self.k, "torque scale")
        if np.any(s < 0) or np.any(s > 1):
            raise ShapeError(f"torque scale must lie in [0, 1], got {s}")
        self.torque_scale[:] = s
        self._tau_lim_base[:] = s * self.robot.tau_max
        self._tau_lim[:] = self._tau_lim_base

    @property
    def takes_torque_demand(self) -> bool:  # with a level below the first: set_torque_demand
        return len(self.levels) > 1

    def set_torque_demand(self, joint: int | None, torque: float = 0.0) -> None:
        """From the next tick on, the levels below the first keep Γ_j ≥ ``torque`` (N m) if it
        is positive, Γ_j ≤ ``torque`` if negative, on ``joint`` while actuated; None: no demand
        (the default, and after :meth:`reset`). An active fault probe (:class:`TorqueDemand`)."""
        self.demand.set(joint, torque)

    def reset(self, q0: Array) -> None:
        """Forget the episode before one starting at q0 (rad): tasks, warm starts, last result,
        torque demand; one throwaway tick at (q0, q̇ = 0) first (:meth:`warm_up`)."""
        super().reset(q0)
        self.demand.set(None)
        q = as_vector(q0, self.k, "q0")
        self.warm_up(q)
        for lv in self.levels:
            for task in lv:
                task.reset(q)
        self._new_backends()
        self.last_result = None

    def warm_up(self, q0: Array) -> None:
        """One throwaway tick at (q0, q̇ = 0, ẍ* = 0), all joints actuated, on a scratch state:
        an episode's first tick then does not pay for the code's first use (2-6 ms without it).
        :meth:`reset` calls it, then resets the tasks and solvers (nothing reaches the episode)."""
        for lv in self.levels:
            for task in lv:
                task.reset(q0)
        self._scratch.update(q0, np.zeros(self.k))
        self.solve(self._scratch, np.zeros(3), JointSelection.full(self.k))

    # ------------------------------------------------------------------ problem building
    def limit_box(self, ctx: TickContext) -> tuple[Array, Array]:
        """Intersection of every limit's box for the first level (±inf without limits)."""
        return first_level_box(self.limits, ctx, self._lb, self._ub)

    def level_terms(self, ctx: TickContext, level: int) -> list[TaskTerms]:
        """The terms of every task of one level at this tick."""
        return [task.terms(ctx) for task in self.levels[level]]

    def level_problem(
        self,
        ctx: TickContext,
        terms: Sequence[TaskTerms],
        kept: Sequence[tuple[Array, Array]],
        lb: Array,
        ub: Array,
        out: QpProblem | None = None,
    ) -> QpProblem:
        """The QP of one level over q̈ (:func:`~.problems.level_qp` with this controller's
        torque limits). Written into ``out`` when given."""
        return level_qp(ctx.state, ctx.actuation, terms, kept, lb, ub, self._tau_lim, out)

    def limit_relaxation(
        self, ctx: TickContext, lb: Array, ub: Array
    ) -> tuple[Array, Array, float]:
        """Smallest widening of the box compatible with the failed-joint and torque constraints
        (:func:`relaxed_box`), from this tick's remaining iteration budget."""
        lo, hi, slack, used = relaxed_box(
            ctx, lb, ub, self._tau_lim, self._backends[-1], self._remaining
        )
        self._remaining -= used
        return lo, hi, slack

    # ------------------------------------------------------------------ solving
    def _solve_level(
        self,
        i: int,
        ctx: TickContext,
        terms: Sequence[TaskTerms],
        kept: Sequence[tuple[Array, Array]],
        lb: Array,
        ub: Array,
        demand_row: int = -1,
    ) -> tuple[QpProblem, QpSolution]:
        n_eq = len(ctx.actuation.failed) + sum(C.shape[0] for C, _ in kept)
        assert self._rows is not None  # set by _solve before its levels
        n_u = self._rows[0].shape[0]  # torque rows, and held joints' band rows
        key = (i, n_eq, n_u)
        entry = self._problems.get(key)
        if entry is None:
            entry = self._problems[key] = flat_level_problem(self.k, n_eq, n_u)
        prob, buf = entry
        level_qp(ctx.state, ctx.actuation, terms, kept, lb, ub, self._tau_lim, prob, self._rows)
        if demand_row >= 0:
            self.demand.apply(prob, demand_row, ctx.state)
        # a NaN reference or state: no solver is asked (bounded tick)
        if not math.isfinite(float(_sum(buf))) or _box_has_nan(lb, ub):
            return prob, QpSolution(False, "not finite", np.zeros(self.k), code=QpStatus.NOT_FINITE)
        if self._remaining <= 0:
            return prob, QpSolution(False, "budget spent", np.zeros(self.k), code=QpStatus.MAX_ITER)
        backend = self._backends[i]
        budget = self._remaining // 2 if demand_row >= 0 else self._remaining  # leave a retry
        sol = backend.solve(prob, _outer_limit(backend, max(1, budget)))
        self._remaining -= sol.iterations
        return prob, sol

    def _fallback(self, ctx: TickContext) -> tuple[Array | None, LevelResult]:
        """q̈ minimising ‖q̈ + K_d q̇‖² under the failed-joint and torque constraints only."""
        k = self.k
        free = np.full(k, np.inf)
        term = TaskTerms(self._eye, -self.fallback_damping * ctx.state.qd)
        prob = self.level_problem(ctx, [term], [], -free, free)
        if _finite(prob):
            backend = self._backends[-2]
            sol = backend.solve(prob, _outer_limit(backend, self.fallback_iterations))
        else:
            sol = QpSolution(False, "not finite", np.zeros(k), code=QpStatus.NOT_FINITE)
        res = LevelResult("fallback", sol.found, sol.code, math.nan, sol.iterations, sol.solve_us)
        return (sol.z.copy() if sol.found else None), res

    def solve(
        self, st: RobotState, xdd_star: Array, actuation: JointSelection, budget: int | None = None
    ) -> HqpResult:
        """Solve every level at the current state; never raises (see the module docstring).
        ``budget``: this tick's iteration budget (default ``iteration_budget``, at least 1)."""
        t0 = time.perf_counter_ns()
        total = self.iteration_budget if budget is None else max(1, int(budget))
        self._remaining = total  # shared by every solve of the tick
        model, held = self.held.model(actuation, st)
        res = self._solve(st, xdd_star, model, held, t0)
        if held and not res.found:  # the held model failed: the free one (no fallback before)
            res = self._solve(st, xdd_star, actuation, (), t0)
        fallback = sum(lv.iterations for lv in res.levels if lv.name == "fallback")
        res.iterations = total - self._remaining + fallback
        return res

    def _solve(
        self, st: RobotState, xdd_star: Array, actuation: JointSelection, held: tuple[int, ...],
        t0: int,
    ) -> HqpResult:  # fmt: skip
        ctx = TickContext(st, xdd_star, actuation, 0.0)
        if actuation.scale:
            np.multiply(self._tau_lim_base, actuation.torque_scale, out=self._tau_lim)
        else:
            self._tau_lim[:] = self._tau_lim_base
        k = self.k
        n_u, n_in = len(actuation.actuated), len(actuation.actuated) + len(held)
        rows = self._torque_rows.get(n_in)
        if rows is None:
            rows = self._torque_rows[n_in] = (np.zeros((n_in, k)), np.zeros(n_in), np.zeros(n_in))
        torque_rows(st, actuation, self._tau_lim, (rows[0][:n_u], rows[1][:n_u], rows[2][:n_u]))
        if held:
            self.held.band_rows(st, held, (rows[0][n_u:], rows[1][n_u:], rows[2][n_u:]))
        self._rows = rows
        lb, ub = self.limit_box(ctx)
        slack = 0.0
        if (lb > ub).any():
            lb, ub, slack = self.limit_relaxation(ctx, lb, ub)
        kept: list[tuple[Array, Array]] = []
        results: list[LevelResult] = []
        z: Array | None = None
        status = HqpStatus.SOLVED
        fallback_level: str | None = None
        demand_row = self.demand.row(actuation)
        demand_met: bool | None = None  # True once a level below the first has met it
        for i in range(len(self.levels)):
            terms = self.level_terms(ctx, i)
            row = demand_row if i > 0 else -1
            _, sol = self._solve_level(i, ctx, terms, kept, lb, ub, row)
            if row >= 0:
                demand_met = sol.found and demand_met is not False
            if not sol.found and row >= 0 and self._remaining > 0:  # again without the demand
                _, sol = self._solve_level(i, ctx, terms, kept, lb, ub)
            if not sol.found and i == 0 and slack == 0.0 and sol.code is not QpStatus.NOT_FINITE:
                lb, ub, slack = self.limit_relaxation(ctx, lb, ub)
                _, sol = self._solve_level(i, ctx, terms, kept, lb, ub)
            if not sol.found and i == 0 and sol.code is QpStatus.MAX_ITER:
                # a near-singular JᵀJ + μ₁ I can stall the solver: retry once, damped
                damped = [*terms, TaskTerms(np.zeros((0, k)), np.zeros(0), mu=self.retry_damping)]
                _, sol = self._solve_level(i, ctx, damped, kept, lb, ub)
            name = self.level_names[i]
            if not sol.found:
                results.append(
                    LevelResult(name, False, sol.code, math.nan, sol.iterations, sol.solve_us)
                )
                fallback_level = name
                status = HqpStatus.TASK_FALLBACK if i == 0 else HqpStatus.LOWER_LEVEL_FALLBACK
                break
            z = sol.z
            C = np.vstack([tt.C for tt in terms]) if len(terms) > 1 else terms[0].C
            d = np.concatenate([tt.d for tt in terms]) if len(terms) > 1 else terms[0].d
            achieved = C @ z
            err = achieved - d
            results.append(
                LevelResult(
                    name, True, sol.code, math.sqrt(float(err @ err)), sol.iterations, sol.solve_us
                )
            )
            # Every kept optimum is re-evaluated at the newest solution: z satisfies the levels
            # above to the solver's tolerance, so C_j z is their optimal image too, and the
            # equalities handed down stay mutually consistent (with several failed joints the
            # kept rows can outnumber the variables, and right-hand sides taken from different
            # solutions would contradict each other at the tolerance).
            kept = [(Cj, Cj @ z) for Cj, _ in kept]
            kept.append((C.copy(), achieved))
            if i == 0 and slack == 0.0 and len(self.levels) > 1:
                lb, ub = lower_level_box(self.limits, ctx, lb, ub, z, (self._lb_low, self._ub_low))
        if z is None and not held:
            z, fb = self._fallback(ctx)
            results.append(fb)
        if z is None:
            status = HqpStatus.SAFE_TORQUE
        qdd, tau = joint_command(st, z, actuation, self._tau_lim)
        if status is HqpStatus.SOLVED and slack > 0.0:
            status = HqpStatus.SOLVED_WITH_LIMIT_SLACK
        res = HqpResult(
            found=status in (HqpStatus.SOLVED, HqpStatus.SOLVED_WITH_LIMIT_SLACK),
            status=status,
            fallback_level=fallback_level,
            qdd=qdd,
            tau=tau,
            levels=results,
            limit_slack=slack,
            total_us=(time.perf_counter_ns() - t0) / 1e3,
            demand_met=demand_met,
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
