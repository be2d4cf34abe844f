"""The physical limit of a failure: is there any torque sequence that survives it?

An offline optimal-control problem with full knowledge of the plant and of the failure schedule
(CasADi + IPOPT on :class:`~ftc_opt.model.symbolic.SymbolicDynamics`). From the state (q₀, q̇₀)
at the instant t₀ of a failure, over N steps of ``dt`` (nodes t_i = t₀ + i dt, i = 0 … N)::

    minimise   s + w_a Σ_i ‖q̈_i‖² dt / N
    subject to q_0 = q₀, q̇_0 = q̇₀
               q_{i+1} = q_i + dt/2 (q̇_i + q̇_{i+1}) − dt²/12 (q̈_{i+1} − q̈_i)   (Hermite, cubic q)
               q̇_{i+1} = q̇_i + dt/2 (q̈_i + q̈_{i+1})                         (trapezoidal)
               Γ_i = A(q_i) q̈_i + h(q_i, q̇_i) + D q̇_i + F tanh(q̇_i / v_s)   (plant dynamics)
               Γ_i,j = 0 on the free-swinging joints of node i, |Γ_i,j| ≤ σ_j τ_max,j on a
               joint degraded to σ_j, |Γ_i,j| ≤ τ_max,j on the healthy ones; a locked joint has
               q̇_i,j = q̈_i,j = 0 (its brake torque is free)
               q_min ≤ q_i ≤ q_max (every joint: a free joint must not reach its stop either),
               |q̇_i,j| ≤ v_max,j on actuated joints, |q̇_i,j| ≤ ``speed_limit`` on the failed
               and degraded ones
               ‖x(q_i) − x_d(t_i)‖² ≤ s                                         (i = 1 … N)

so s is the square of the largest hand error over the horizon, minimised. D and F are the plant's
joint damping and Coulomb friction (MuJoCo ``dof_damping`` and ``dof_frictionloss``) plus, at the
nodes where a failure with friction holds, its back-driven actuator's (Coulomb friction smoothed
by tanh with v_s = 0.02 rad/s), so
the problem is the plant MuJoCo simulates, up to the time step. The failure schedule may change
within the horizon (recovery, a second failure): node i takes the segment at t_i.

The failure is *survivable* when IPOPT converges and the plan keeps the largest hand error below
``hand_limit`` (the halting rule's 0.10 m) with the failed joints under ``speed_limit``. IPOPT is
a local method: "no plan found" (the plan's error above the limit, or no convergence) is not a
proof that none exists; a plan found is a proof of survivability up to the discretisation, which
the caller checks by replaying it in MuJoCo (``experiments/physical_limit.py``).
"""

from __future__ import annotations

import math
import time
import weakref
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import as_vector
from .errors import FtcError
from .model.robot import RobotModel
from .model.symbolic import SymbolicDynamics
from .sim.schedule import FailureSchedule

__all__ = ["LimitError", "LimitResult", "NodeActuation", "node_actuation", "physical_limit"]

Array = NDArray[np.float64]

COULOMB_SMOOTHING = 0.02
"""v_s (rad/s) of the tanh that smooths Coulomb friction in the problem."""


class LimitError(FtcError, ValueError):
    """Invalid settings of a physical-limit problem (horizon, step, reference, limits)."""


@dataclass(frozen=True)
class LimitResult:
    """Outcome of :func:`physical_limit` (arrays over the N + 1 nodes; SI units)."""

    survivable: bool
    success: bool  # IPOPT converged (Solve_Succeeded or Solved_To_Acceptable_Level)
    status: str
    iterations: int
    wall_s: float
    max_error_m: float  # largest ‖x(q_i) − x_d(t_i)‖ of the plan
    max_failed_speed: float  # largest |q̇| of a joint while failed or degraded (rad/s)
    t: Array
    q: Array
    qd: Array
    qdd: Array
    tau: Array  # Γ_i (N m), 0 on the free joints; the brake's torque on locked ones
    error_m: Array  # hand error per node (m)
    failed_speed: Array  # per node, the largest |q̇| of the joints failed or degraded there
    watched: tuple[int, ...]  # joints failed or degraded at some node
    settings: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """JSON-ready scalars (no arrays)."""
        return {
            "survivable": self.survivable,
            "success": self.success,
            "status": self.status,
            "iterations": self.iterations,
            "wall_s": self.wall_s,
            "max_error_m": self.max_error_m,
            "max_failed_speed": self.max_failed_speed,
            **self.settings,
        }


@dataclass(frozen=True)
class NodeActuation:
    """Per node (rows) and joint (columns): torque fraction (0 free or locked, σ degraded,
    1 healthy), locked, watched (failed or degraded), and the failed joints' added damping
    (N m s/rad) and Coulomb friction (N m) of :class:`~ftc_opt.sim.friction.JointFriction`."""

    gain: Array
    locked: NDArray[np.bool_]
    watched: NDArray[np.bool_]
    damping: Array
    frictionloss: Array


def node_actuation(robot: RobotModel, schedule: FailureSchedule, times: ArrayLike) -> NodeActuation:
    """The schedule's segment at every node time (see :class:`NodeActuation`)."""
    t = np.asarray(times, dtype=float)
    k = robot.nq
    out = NodeActuation(
        np.ones((t.size, k)),
        np.zeros((t.size, k), dtype=bool),
        np.zeros((t.size, k), dtype=bool),
        np.zeros((t.size, k)),
        np.zeros((t.size, k)),
    )
    for i, ti in enumerate(t):
        seg = schedule.segment(schedule.segment_index(float(ti)))
        out.gain[i] = seg.gain
        out.locked[i] = seg.locked_mask
        out.watched[i, list(seg.watched)] = True
        out.damping[i] = seg.damping
        out.frictionloss[i] = seg.frictionloss
    return out


def _positive(value: float, name: str, unit: str) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise LimitError(f"{name} must be positive ({unit}), got {value!r}")
    return v


_SOLVERS: weakref.WeakKeyDictionary[
    SymbolicDynamics, dict[tuple[Any, ...], tuple[ca.Function, ca.Function]]
] = weakref.WeakKeyDictionary()
"""Built solvers per symbolic model (dropped with it), then per problem size and options."""


def _solver(
    dyn: SymbolicDynamics,
    k: int,
    n: int,
    dt: float,
    accel_weight: float,
    max_iter: int,
    tol: float,
    jit: bool,
) -> tuple[ca.Function, ca.Function]:
    """The IPOPT solver of the problem with N = n steps (reference, damping and friction are
    parameters, the rest bounds), and the mapped node function; built once per process."""
    key = (k, n, dt, accel_weight, max_iter, tol, jit)
    built = _SOLVERS.setdefault(dyn, {})
    if key in built:
        return built[key]
    qs, vs, us = ca.SX.sym("q", k), ca.SX.sym("v", k), ca.SX.sym("u", k)
    ds, fs = ca.SX.sym("d", k), ca.SX.sym("f", k)
    terms = dyn.terms(qs, vs)
    tau_expr = (
        ca.mtimes(terms["A"], us) + terms["h"] + ds * vs + fs * ca.tanh(vs / COULOMB_SMOOTHING)
    )
    node = ca.Function("limit_node", [qs, vs, us, ds, fs], [tau_expr, terms["x"]])
    nodes = node.map(n + 1)
    Q = ca.MX.sym("Q", k, n + 1)
    V = ca.MX.sym("V", k, n + 1)
    U = ca.MX.sym("U", k, n + 1)
    s = ca.MX.sym("s")
    P = ca.MX.sym("P", 3 * n + 2 * k * (n + 1))
    R = ca.reshape(P[: 3 * n], 3, n)
    Dn = ca.reshape(P[3 * n : 3 * n + k * (n + 1)], k, n + 1)
    Fn = ca.reshape(P[3 * n + k * (n + 1) :], k, n + 1)
    TAU, X = nodes(Q, V, U, Dn, Fn)
    h = dt
    dq = Q[:, 1:] - Q[:, :-1] - h / 2 * (V[:, 1:] + V[:, :-1]) + h * h / 12 * (U[:, 1:] - U[:, :-1])
    dv = V[:, 1:] - V[:, :-1] - h / 2 * (U[:, 1:] + U[:, :-1])
    E = X[:, 1:] - R
    err2 = ca.sum1(E * E)  # 1 × N
    g = ca.vertcat(ca.vec(dq), ca.vec(dv), ca.vec(TAU), err2.T - s)
    w = ca.vertcat(ca.vec(Q), ca.vec(V), ca.vec(U), s)
    f = s + accel_weight * ca.sumsqr(U) * dt / n
    opts: dict[str, Any] = {
        "print_time": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.max_iter": max_iter,
        "ipopt.tol": tol,
        "ipopt.acceptable_tol": 1e-5,
        "ipopt.mu_strategy": "adaptive",
        "ipopt.nlp_scaling_method": "gradient-based",
    }
    if jit:
        opts.update({"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O1"]}})
    solver = ca.nlpsol("physical_limit", "ipopt", {"x": w, "p": P, "f": f, "g": g}, opts)
    built[key] = (solver, nodes)
    return solver, nodes


def physical_limit(
    robot: RobotModel,
    q0: ArrayLike,
    qd0: ArrayLike,
    x_ref: ArrayLike,
    schedule: FailureSchedule,
    t0: float,
    dt: float = 0.02,
    *,
    damping: ArrayLike | None = None,
    frictionloss: ArrayLike | None = None,
    hand_limit: float = 0.10,
    speed_limit: float = 3.0,
    speed_margin: float = 0.98,
    accel_weight: float = 1e-8,
    dynamics: SymbolicDynamics | None = None,
    guess: tuple[ArrayLike, ArrayLike] | None = None,
    max_iter: int = 1000,
    tol: float = 1e-7,
    jit: bool = False,
) -> LimitResult:
    """Solve the problem of the module docstring.

    Args:
        robot: the arm whose inertias the problem models: the plant's (for a campaign plant
            with perturbed inertias, :func:`ftc_opt.campaign.plant.plant_robot`).
        q0, qd0: state at ``t0`` (rad, rad/s).
        x_ref: (N + 1, 3) hand reference at the nodes t₀ + i dt (m); N = len − 1 steps.
        schedule: the failures; node i is constrained by the segment at t_i.
        t0: time of node 0 (s).
        dt: step (s).
        damping, frictionloss: the plant's joint damping (N m s/rad) and Coulomb friction (N m)
            per joint; default the robot's damping and no Coulomb friction.
        hand_limit: the halting rule's hand distance (m).
        speed_limit: the halting rule's failed-joint speed (rad/s), imposed as
            ``speed_margin`` × it.
        accel_weight: w_a of the regulariser (s⁴/rad² per m²: tiny; it only picks one plan among
            equally good ones).
        dynamics: a prebuilt :class:`SymbolicDynamics` of ``robot``.
        guess: initial (q, q̇) trajectories, (N + 1, k) each; default q₀ held, q̇ = 0.
        max_iter, tol: IPOPT settings.
        jit: compile the problem's functions to C (CasADi ``jit``, about a minute once per
            robot, horizon and step in a process; evaluations several times faster).

    Raises :class:`LimitError` for a bad step, horizon or reference shape, and ``ShapeError`` /
    ``NonFiniteError`` for a bad state.
    """
    k = robot.nq
    q0_ = as_vector(q0, k, "q0").copy()
    qd0_ = as_vector(qd0, k, "qd0").copy()
    dt = _positive(dt, "dt", "s")
    hand_limit = _positive(hand_limit, "hand_limit", "m")
    speed_limit = _positive(speed_limit, "speed_limit", "rad/s")
    ref = np.asarray(x_ref, dtype=float)
    if ref.ndim != 2 or ref.shape[1] != 3 or ref.shape[0] < 3 or not np.all(np.isfinite(ref)):
        raise LimitError(
            f"x_ref must be a finite (N + 1, 3) array with N ≥ 2 steps, got shape {ref.shape}"
        )
    n = ref.shape[0] - 1
    t = t0 + dt * np.arange(n + 1)
    D = robot.damping.copy() if damping is None else as_vector(damping, k, "damping").copy()
    F = np.zeros(k) if frictionloss is None else as_vector(frictionloss, k, "frictionloss").copy()
    if np.any(D < 0) or np.any(F < 0):
        raise LimitError(f"damping and frictionloss must be ≥ 0, got {D} and {F}")
    act = node_actuation(robot, schedule, t)
    gain, locked, watched = act.gain, act.locked, act.watched
    Dn = (D[None, :] + act.damping).T  # k × (N + 1)
    Fn = (F[None, :] + act.frictionloss).T
    dyn = dynamics if dynamics is not None else SymbolicDynamics(robot)
    solver, nodes = _solver(dyn, k, n, dt, float(accel_weight), int(max_iter), float(tol), jit)
    p = np.concatenate([ref[1:].T.ravel("F"), Dn.ravel("F"), Fn.ravel("F")])

    # --- bounds
    big = 1e19
    qlo = np.where(np.isfinite(robot.q_min), robot.q_min, -big)
    qhi = np.where(np.isfinite(robot.q_max), robot.q_max, big)
    lq = np.tile(qlo[:, None], (1, n + 1))
    uq = np.tile(qhi[:, None], (1, n + 1))
    lq[:, 0] = uq[:, 0] = q0_
    vcap = np.where(watched, speed_margin * speed_limit, robot.v_max[None, :]).T  # k × (N+1)
    lv, uv = -vcap.copy(), vcap.copy()
    lv[:, 0] = uv[:, 0] = qd0_
    lu = np.full((k, n + 1), -big)
    uu = np.full((k, n + 1), big)
    lk = locked.T
    lv[lk & (np.arange(n + 1)[None, :] > 0)] = 0.0
    uv[lk & (np.arange(n + 1)[None, :] > 0)] = 0.0
    lu[lk], uu[lk] = 0.0, 0.0
    tcap = (gain * robot.tau_max[None, :]).T
    ltau, utau = -tcap, tcap.copy()
    ltau[lk], utau[lk] = -big, big  # the brake's torque
    lbx = np.concatenate([lq.ravel("F"), lv.ravel("F"), lu.ravel("F"), [0.0]])
    ubx = np.concatenate([uq.ravel("F"), uv.ravel("F"), uu.ravel("F"), [big]])
    lbg = np.concatenate([np.zeros(2 * k * n), ltau.ravel("F"), np.full(n, -big)])
    ubg = np.concatenate([np.zeros(2 * k * n), utau.ravel("F"), np.zeros(n)])

    # --- initial guess
    if guess is None:
        gq = np.tile(q0_, (n + 1, 1))
        gv = np.zeros((n + 1, k))
        gv[0] = qd0_
    else:
        gq = np.asarray(guess[0], dtype=float).reshape(n + 1, k)
        gv = np.asarray(guess[1], dtype=float).reshape(n + 1, k)
    gq = np.clip(gq, qlo, qhi)
    gu = np.zeros((n + 1, k))
    gu[1:] = np.diff(gv, axis=0) / dt
    x_init = np.concatenate([gq.T.ravel("F"), gv.T.ravel("F"), gu.T.ravel("F"), [hand_limit**2]])

    w0 = time.perf_counter()
    sol = solver(x0=x_init, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    wall = time.perf_counter() - w0
    stats = solver.stats()
    wv = np.asarray(sol["x"]).ravel()
    nq = k * (n + 1)
    q = wv[:nq].reshape(n + 1, k)
    qd = wv[nq : 2 * nq].reshape(n + 1, k)
    qdd = wv[2 * nq : 3 * nq].reshape(n + 1, k)
    tau_num, x_num = nodes(q.T, qd.T, qdd.T, ca.DM(Dn), ca.DM(Fn))
    tau = np.asarray(tau_num).T
    tau[(gain == 0.0) & ~locked] = 0.0  # free joints: zero within the solver's tolerance
    xh = np.asarray(x_num).T
    err = np.linalg.norm(xh - ref, axis=1)
    cols = sorted({int(j) for j in np.flatnonzero(watched.any(axis=0))})
    speed_nodes = np.where(watched, np.abs(qd), 0.0).max(axis=1)
    failed_speed = float(speed_nodes.max())
    status = str(stats["return_status"])
    success = status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    # the plan's own constraint violations (dynamics defects, torque bounds), checked here
    g_val = np.asarray(sol["g"]).ravel()
    viol = float(np.max(np.maximum(lbg - g_val, 0.0) + np.maximum(g_val - ubg, 0.0)))
    max_err = float(err[1:].max())
    return LimitResult(
        survivable=bool(
            success and max_err < hand_limit and failed_speed < speed_limit and viol < 1e-4
        ),
        success=success,
        status=status,
        iterations=int(stats["iter_count"]),
        wall_s=wall,
        max_error_m=max_err,
        max_failed_speed=failed_speed,
        t=t,
        q=q,
        qd=qd,
        qdd=qdd,
        tau=tau,
        error_m=err,
        failed_speed=speed_nodes,
        watched=tuple(cols),
        settings={
            "dt": dt,
            "n_steps": n,
            "horizon_s": dt * n,
            "hand_limit_m": hand_limit,
            "speed_limit": speed_limit,
            "speed_margin": speed_margin,
            "constraint_violation": viol,
            "damping": [float(x) for x in D],
            "frictionloss": [float(x) for x in F],
            "failed_damping_max": [float(x) for x in act.damping.max(axis=0)],
            "failed_frictionloss_max": [float(x) for x in act.frictionloss.max(axis=0)],
            "coulomb_smoothing": COULOMB_SMOOTHING,
        },
    )
