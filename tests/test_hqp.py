"""Hierarchical QP: every level against an independent lexicographic solve, constraints, limits,
task terms against Pinocchio and finite differences, fallbacks and bounded ticks.

The reference (:func:`reference_hqp`) re-implements the levels of the ``hqp_gfs`` preset (two by
default, three with ``regularisation_level``) from their definition alone: Γ = A q̈ + b + g
eliminated, each level a QP over q̈ solved by DAQP called directly (an active-set solver; the
library's default is proxsuite).
Each level's optimal image is unique (the task level is strictly convex in J q̈, the GFS level
in q̈ through its Levenberg-Marquardt term, the last level in q̈), so the whole chain is unique and
the library must reproduce it.
"""

from __future__ import annotations

import warnings
from ctypes import c_int
from dataclasses import dataclass, replace

import daqp
import numpy as np
import pinocchio as pin
import pytest
from conftest import SHIPPED, dynamics, gfs, random_states, robot

from ftc_opt.control.hqp import (
    FailedJointSpeedLimit,
    HandTask,
    HierarchicalQP,
    HqpSettings,
    HqpStatus,
    JointDampingTask,
    JointLimit,
    JointTrajectoryTask,
    PassiveJointDampingTask,
    SelfMotionSpeedLimit,
    TaskTerms,
    TickContext,
    gfs_hqp,
    joint_limit_acceleration_bounds,
)
from ftc_opt.errors import ShapeError
from ftc_opt.indices import GfsIndex
from ftc_opt.model.selection import JointSelection
from ftc_opt.model.state import RobotState
from ftc_opt.qp import ProxsuiteBackend, available_backends
from ftc_opt.simulation import hand_position, run_episode
from ftc_opt.trajectories import Regulation

K = 7
ANTICIPATED = (3,)  # q4, the elbow
SETTINGS = HqpSettings()
# The levels below the task use a wider margin, "widened where needed to contain the task
# level's solution": that box depends on which of the (many) level-1 minimisers the solver
# returned, so the exact lexicographic comparison switches it off.
# The reference has no self-motion speed limit either (SelfMotionSpeedLimit has its own tests).
LEX = HqpSettings(self_motion_margin=SETTINGS.limit_margin, anticipated_speed=float("inf"))
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
TOL_PROX = 5e-5
"""Residual tolerance of a proxsuite level against the exact reference: its absolute tolerance
(1e-7 on the KKT residuals) over a smallest singular value of J of order 0.01."""


def make_hqp(
    name: str, backend: str = "proxsuite", settings: HqpSettings | None = None
) -> HierarchicalQP:
    return gfs_hqp(
        robot(name),
        list(ANTICIPATED),
        settings,
        backend=backend,
        gfs_index=gfs(name, ANTICIPATED),
    )


def ctx(st: RobotState, xdd: np.ndarray, act: JointSelection) -> TickContext:
    return TickContext(st, xdd, act, 0.0)


def acceleration_box(
    st: RobotState,
    s: HqpSettings = SETTINGS,
    margin: float | None = None,
    failed: tuple[int, ...] = (),
) -> tuple[np.ndarray, np.ndarray]:
    """The joint-limit box on q̈; the ``failed`` joints are free in it unless
    ``s.failed_joint_box`` (their stop is physical)."""
    r = st.robot
    a_brake = np.full(K, s.brake_acceleration)
    m = s.limit_margin if margin is None else margin
    lo, hi = joint_limit_acceleration_bounds(
        st.q, st.qd, r.q_min, r.q_max, r.v_max, a_brake, s.limit_dt, m
    )
    if failed and not s.failed_joint_box:
        lo[list(failed)], hi[list(failed)] = -np.inf, np.inf
    return lo, hi


# ---------------------------------------------------------------------- independent reference
def _daqp_level(
    st: RobotState,
    P: np.ndarray,
    f: np.ndarray,
    kept: list[tuple[np.ndarray, np.ndarray]],
    acc: tuple[np.ndarray, np.ndarray],
    tau: tuple[np.ndarray, np.ndarray],
    failed: tuple[int, ...],
    prox: float = 0.0,
) -> np.ndarray | None:
    """argmin ½ q̈ᵀ P q̈ + fᵀ q̈ over q̈ (Γ = A q̈ + h eliminated), by DAQP.

    Box ``acc`` on q̈; box ``tau`` on the actuated rows of A q̈ + h; A_i q̈ + h_i = 0 on the
    failed rows; the kept optima C q̈ = y of the levels above within 1e-9 relative, or 1e-7 if
    that fails (an exact equality on a face of the polytope is lost to round-off by an
    active-set solver).
    """
    A, h = st.A, st.h
    act = [i for i in range(K) if i not in failed]
    for band in (1e-9, 1e-7):
        rows, up, lo = [A[act]], [tau[1][act] - h[act]], [tau[0][act] - h[act]]
        sense = [np.zeros(len(act))]
        for i in failed:
            rows.append(A[[i]])
            up.append(-h[[i]])
            lo.append(-h[[i]])
            sense.append(np.full(1, 5))  # DAQP: active + immutable = equality
        for C, y in kept:
            tol = band * (1.0 + np.abs(y))
            rows.append(C)
            up.append(y + tol)
            lo.append(y - tol)
            sense.append(np.zeros(len(y)))
        x, _, flag, _ = daqp.solve(
            P,
            f,
            np.vstack(rows),
            np.concatenate([acc[1], *up]),
            np.concatenate([acc[0], *lo]),
            np.concatenate([np.zeros(K), *sense]).astype(c_int),
            eps_prox=prox,
            primal_tol=1e-10,
            dual_tol=1e-10,
            iter_limit=5000,
        )
        if flag == 1:
            return np.asarray(x)
    return None


@dataclass
class Reference:
    r_task: float  # ‖J q̈ − (ẍ* − J̇q̇)‖ at the optimum of level 1
    r_gfs: float  # ‖G q̈ − c‖ at the optimum of level 2
    qdd: np.ndarray
    tau: np.ndarray
    widened: bool  # the self-motion box had to be widened to contain this level-1 solution


def reference_hqp(
    st: RobotState,
    xdd: np.ndarray,
    failed: tuple[int, ...],
    scale: np.ndarray,
    index: GfsIndex,
    s: HqpSettings = SETTINGS,
) -> Reference | None:
    """The levels of the spec, solved one after the other; None if level 1 is infeasible."""
    r = st.robot
    acc = acceleration_box(st, s, failed=failed)
    tau = (-scale * r.tau_max, scale * r.tau_max)
    # 1. hand task ‖J q̈ − (ẍ* − J̇q̇)‖² + μ₁ ‖q̈ + K_d q̇‖² (μ₁ makes the optimum unique)
    J, d1 = st.J, xdd - st.Jdqd
    mu1 = s.task_levenberg  # 1e-10 by default: the exact least-squares task
    P1, f1 = J.T @ J + mu1 * np.eye(K), -J.T @ d1 + mu1 * s.damping * st.qd
    x1 = _daqp_level(st, P1, f1, [], acc, tau, failed)
    if x1 is None:
        return None
    kept = [(J, J @ x1)]
    # below the task: the box of the wider self-motion margin, inside the task's box, widened
    # where needed to contain the task's solution
    widened = False
    if s.self_motion_margin > s.limit_margin:
        lo, hi = acceleration_box(st, s, margin=s.self_motion_margin, failed=failed)
        lo, hi = np.maximum(lo, acc[0]), np.minimum(hi, acc[1])
        widened = bool(np.any(x1 < lo - 1e-9) or np.any(x1 > hi + 1e-9))
        acc = (np.minimum(lo, x1), np.maximum(hi, x1))
    # 2. Gauss-Newton on ẍ_f: ‖ẍ_f + D_q (q̇ T + ½ q̈ T²) + D_q̇ q̈ T − (1 − α) ẍ_f‖² plus
    #    μ ‖q̈ + K_d q̇‖², μ = gfs_levenberg ‖G‖²_F (the setting is documented as relative)
    ev = index.evaluate(st.q, st.qd, xdd)
    T, alpha = s.preview_time, s.gfs_reduction
    G = 0.5 * T * T * ev.dr_dq + T * ev.dr_dqd
    c = -(alpha * ev.residual + T * ev.dr_dq @ st.qd)
    mu = s.gfs_levenberg * float(np.sum(G * G))
    P2 = G.T @ G + mu * np.eye(K)
    x2 = _daqp_level(st, P2, -G.T @ c + mu * s.damping * st.qd, kept, acc, tau, failed)
    assert x2 is not None
    if not s.regularisation_level:  # two levels: the GFS level's μ term settles the rest
        res1, res2 = float(np.linalg.norm(J @ x1 - d1)), float(np.linalg.norm(G @ x2 - c))
        return Reference(res1, res2, x2, st.A @ x2 + st.h, widened)
    kept.append((G, G @ x2))
    # 3. ‖q̈ + K_d q̇ − K_p (q_ref − q)‖² + ε ‖Γ‖², Γ = A q̈ + h
    eps, A, h = s.torque_regularisation, st.A, st.h
    d3 = -s.damping * st.qd + s.posture_gain * (r.home - st.q)
    x3 = _daqp_level(st, np.eye(K) + eps * A.T @ A, -d3 + eps * A.T @ h, kept, acc, tau, failed)
    assert x3 is not None
    return Reference(
        float(np.linalg.norm(J @ x1 - d1)),
        float(np.linalg.norm(G @ x2 - c)),
        x3,
        A @ x3 + h,
        widened,
    )


def near_home(name: str, n: int, seed: int):
    """Moderate states: q near home, small q̇ and ẍ*."""
    r = robot(name)
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = np.clip(r.home + rng.normal(0.0, 0.2, K), r.q_min + 0.1, r.q_max - 0.1)
        yield q, rng.normal(0.0, 0.3, K), rng.normal(0.0, 1.0, 3)


# ---------------------------------------------------------------------- levels
CASES = {  # failed joints, torque scale, factor on ẍ*, a limit box on the failed joints, levels
    "full": ((), 1.0, 1.0, False, 2),
    "failed": ((1,), 1.0, 1.0, False, 2),
    "failed_boxed": ((1,), 1.0, 1.0, True, 2),
    "degraded": ((), 0.2, 10.0, False, 2),
    "failed_degraded": ((1,), 0.2, 10.0, False, 2),
    "full_three_levels": ((), 1.0, 1.0, False, 3),
    "failed_degraded_three_levels": ((1,), 0.2, 10.0, False, 3),
}


@pytest.mark.parametrize("case", CASES)
def test_levels_equal_an_independent_lexicographic_solve(shipped: str, case: str) -> None:
    """Level 1 is as good as alone, level 2 as good as with level 1 kept, and the command is the
    unique lexicographic optimum."""
    failed, s, gain, box, n_levels = CASES[case]
    lex = replace(LEX, failed_joint_box=box, regularisation_level=n_levels == 3)
    scale = np.full(K, s)
    assert not lex.self_motion_margin > lex.limit_margin
    st = RobotState(robot(shipped))
    act = JointSelection(K, failed)
    n = n_gfs = n_final = n_lossy = n_box = 0
    for q, qd, xdd in random_states(shipped, 10, seed=31):
        st.update(q, qd)
        xdd = gain * xdd
        hqp = make_hqp(shipped, settings=lex)
        hqp.set_torque_scale(scale)
        res = hqp.solve(st, xdd, act)
        ref = reference_hqp(st, xdd, failed, scale, gfs(shipped, ANTICIPATED), lex)
        if ref is None:
            continue  # the joint-limit bounds need relaxing (tested separately)
        if failed and not box:  # the box matters on these states: the cases differ
            boxed = reference_hqp(
                st,
                xdd,
                failed,
                scale,
                gfs(shipped, ANTICIPATED),
                replace(lex, failed_joint_box=True),
            )
            n_box += boxed is None or not np.allclose(boxed.qdd, ref.qdd, atol=1e-3)
        n += 1
        n_lossy += ref.r_task > 0.1
        levels = res.levels
        assert len(levels) == n_levels or not res.found
        assert levels[0].name == "hand" and levels[0].found
        assert levels[0].residual == pytest.approx(ref.r_task, abs=TOL_PROX * (1 + ref.r_task))
        # level 1 alone: its QpProblem from level_problem, a fresh backend
        c = ctx(st, xdd, act)
        lb, ub = (a.copy() for a in hqp.limit_box(c))
        task = hqp.level_terms(c, 0)
        alone = ProxsuiteBackend().solve(hqp.level_problem(c, task, [], lb, ub))
        assert alone.found
        r_alone = float(np.linalg.norm(task[0].C @ alone.z - task[0].d))
        assert r_alone == pytest.approx(ref.r_task, abs=TOL_PROX * (1 + ref.r_task))
        if len(levels) > 1 and levels[1].found:
            assert levels[1].name == "gfs"
            assert levels[1].residual == pytest.approx(ref.r_gfs, abs=1e-5 * (1 + ref.r_gfs))
            n_gfs += 1
        if res.found:
            np.testing.assert_allclose(res.qdd, ref.qdd, atol=2e-3 * (1 + np.abs(ref.qdd).max()))
            np.testing.assert_allclose(res.tau, ref.tau, atol=2e-4 * (1 + np.abs(ref.tau).max()))
            n_final += 1
    assert n >= 8
    assert n_gfs >= n // 3 and n_final >= 1  # not vacuous (see the xfail tests)
    # the box binds on some Panda states (on humanoid_arm's, joint 1 stays far from its limits)
    assert n_box >= 1 or not failed or box or shipped != "panda"
    if s < 1.0:
        assert n_lossy >= n // 2  # the torque limits really do cost task accuracy here


def test_the_preset_has_two_levels_by_default() -> None:
    """hqp_gfs is hand > GFS (chosen on the tuning campaign); the damping level is an option."""
    r = robot("panda")
    index = gfs("panda", ANTICIPATED)
    assert gfs_hqp(r, list(ANTICIPATED), gfs_index=index).level_names == ["hand", "gfs"]
    three = gfs_hqp(r, list(ANTICIPATED), HqpSettings(regularisation_level=True), gfs_index=index)
    assert three.level_names == ["hand", "gfs", "damping"]


def test_level_objectives_follow_the_spec(shipped: str) -> None:
    """Task terms: hand (J, ẍ* − J̇q̇) from Pinocchio; damping (I, −K_d q̇ + K_p Δq);
    level_problem: ½q̈ᵀHq̈ + gᵀq̈ = ½(‖Cq̈ − d‖² + μ‖q̈ − r‖² + ε‖Aq̈ + h‖²) + const, the equality
    rows are the failed joints' zero torque and the kept optima, the inequality rows the
    torques of the actuated joints."""
    r = robot(shipped)
    model, data, fid = r.model, r.model.createData(), r.ee_frame_id
    settings = HqpSettings(posture_gain=3.0, regularisation_level=True)
    hqp = make_hqp(shipped, settings=settings)
    hqp.reset(r.home)
    st = RobotState(r)
    rng = np.random.default_rng(61)
    for failed in ((), (1,)):
        act = JointSelection(K, failed)
        for q, qd, xdd in random_states(shipped, 3, seed=61):
            st.update(q, qd)
            c = ctx(st, xdd, act)
            (task,), (gfs_level,), (reg,) = (hqp.level_terms(c, i) for i in range(3))
            J = pin.computeFrameJacobian(model, data, q, fid, _LWA)[:3]
            pin.forwardKinematics(model, data, q, qd, np.zeros(K))
            jdqd = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).linear
            np.testing.assert_allclose(task.C, J, atol=1e-12)
            np.testing.assert_allclose(task.d, xdd - jdqd, atol=1e-12)
            np.testing.assert_allclose(reg.C, np.eye(K))
            np.testing.assert_allclose(reg.d, -settings.damping * qd + 3.0 * (r.home - q))
            assert reg.eps_tau == settings.torque_regularisation
            lb, ub = (a.copy() for a in hqp.limit_box(c))
            y = rng.normal(size=3)
            kept = [(task.C, y)]
            rnea = pin.rnea
            for level in (gfs_level, reg):
                prob = hqp.level_problem(c, [level], kept, lb, ub)
                prob.validate()

                def objective(z: np.ndarray, level=level) -> float:
                    tau = rnea(model, data, q, qd, z)  # Γ = A q̈ + h, independently
                    val = np.sum((level.C @ z - level.d) ** 2) + level.eps_tau * tau @ tau
                    if level.mu:
                        val += level.mu * np.sum((z - level.r) ** 2)
                    return 0.5 * float(val)

                z1, z2 = rng.normal(size=K), rng.normal(size=K)
                lhs = prob.objective(z1) - prob.objective(z2)
                rhs = objective(z1) - objective(z2)
                assert lhs == pytest.approx(rhs, rel=1e-8, abs=1e-8)
                tau = rnea(model, data, q, qd, z1)
                F, U = list(failed), [i for i in range(K) if i not in failed]
                expected = np.concatenate([tau[F], task.C @ z1 - y])
                np.testing.assert_allclose(prob.A @ z1 - prob.b, expected, atol=1e-9)
                np.testing.assert_allclose(prob.C @ z1 - prob.l, tau[U] + r.tau_max[U], atol=1e-9)
                np.testing.assert_allclose(prob.u - prob.C @ z1, r.tau_max[U] - tau[U], atol=1e-9)


def test_gfs_level_is_the_first_order_preview(shipped: str) -> None:
    """C q̈ − d of level 2 is ẍ_f⁺ − (1 − α) ẍ_f, with ẍ_f⁺ the GFS residual at
    (q + q̇T + ½q̈T², q̇ + q̈T) to first order in T, ẍ_f from the numeric (Pinocchio) path of the
    index; W_𝓕 enters as ‖C q̈ − d‖² = eᵀ W e."""
    r = robot(shipped)
    index = gfs(shipped, ANTICIPATED)
    W = np.array([[1.0, 0.3, 0.0], [0.3, 2.0, 0.1], [0.0, 0.1, 0.5]])
    weighted = GfsIndex(r, list(ANTICIPATED), weight=W, mode="vm", dynamics=dynamics(shipped))
    st, st2 = RobotState(r), RobotState(r)
    rng = np.random.default_rng(41)
    for q, qd, xdd in random_states(shipped, 4, seed=41):
        qdd = rng.normal(0.0, 5.0, K)
        errors = []
        for T in (5e-4, 2.5e-4):
            settings = HqpSettings(preview_time=T)
            hqp = gfs_hqp(r, list(ANTICIPATED), settings, gfs_index=index)
            st.update(q, qd)
            assert hqp.level_names[1] == "gfs"
            (level,) = hqp.level_terms(ctx(st, xdd, JointSelection.full(K)), 1)
            now = index.numeric_residual(st, xdd)
            predicted = level.C @ qdd - level.d + (1.0 - settings.gfs_reduction) * now
            st2.update(q + qd * T + 0.5 * qdd * T * T, qd + qdd * T)
            later = index.numeric_residual(st2, xdd)
            errors.append(float(np.linalg.norm(predicted - later)))
            assert errors[-1] < 0.05 * np.linalg.norm(later - now)
            hqp_w = gfs_hqp(r, list(ANTICIPATED), settings, gfs_index=weighted)
            (level_w,) = hqp_w.level_terms(ctx(st, xdd, JointSelection.full(K)), 1)
            e = level_w.C @ qdd - level_w.d
            unweighted = level.C @ qdd - level.d
            assert e @ e == pytest.approx(unweighted @ W @ unweighted, rel=1e-9)
        assert errors[1] < 0.35 * errors[0]  # second order: halving T quarters the error


# ---------------------------------------------------------------------- constraints
@pytest.mark.parametrize("failed", [(), (1,), (1, 3)])
def test_command_meets_failure_dynamics_and_limits(shipped: str, failed: tuple[int, ...]) -> None:
    """Γ exactly 0 on failed joints, RNEA(q, q̇, q̈) = Γ, |Γ| ≤ s τ_max with degraded joints 1, 5,
    q̈ inside the joint-limit acceleration bounds."""
    r = robot(shipped)
    st, data = RobotState(r), r.model.createData()
    scale = np.ones(K)
    scale[0], scale[4] = 0.2, 0.5
    hqp = make_hqp(shipped)
    hqp.set_torque_scale(scale)
    act, F = JointSelection(K, failed), list(failed)
    limit = scale * r.tau_max
    saturated = unsolved = 0
    for q, qd, xdd in random_states(shipped, 12, seed=51):
        st.update(q, qd)
        res = hqp.solve(st, 5.0 * xdd, act)
        assert np.all(res.tau[F] == 0.0)
        assert np.all(np.abs(res.tau) <= limit)
        if not res.levels[0].found:
            unsolved += 1  # gravity-torque fallback, q̈ = 0 (see the xfail tests)
            continue
        rnea = pin.rnea(r.model, data, q, qd, res.qdd)
        np.testing.assert_allclose(rnea, res.tau, atol=1e-6 * (1 + np.abs(res.tau).max()))
        if res.limit_slack == 0.0:
            lb, ub = acceleration_box(st, failed=F)
            tol = 1e-6 * (1 + np.abs(res.qdd).max())
            assert np.all(res.qdd >= lb - tol) and np.all(res.qdd <= ub + tol)
        saturated += abs(abs(res.tau[0]) - limit[0]) < 1e-6 * limit[0]
    assert saturated >= 2  # the degraded limit of joint 1 was binding
    assert unsolved <= 2


def test_torque_scale_is_validated() -> None:
    hqp = make_hqp("panda")
    for bad in (np.full(K, 1.5), np.full(K, -0.1), np.ones(K - 1)):
        with pytest.raises(ShapeError):
            hqp.set_torque_scale(bad)
    np.testing.assert_array_equal(hqp.torque_scale, np.ones(K))


# ---------------------------------------------------------------------- joint-limit bounds
DT, A_BRAKE, MARGIN = SETTINGS.limit_dt, SETTINGS.brake_acceleration, SETTINGS.limit_margin


def _one_step_then_brake(q, qd, qdd, a_brake=A_BRAKE, dt=DT):
    """Constant q̈ for dt (exact integration), then constant deceleration a_brake to rest:
    position and velocity after the step, highest and lowest position reached."""
    q1 = q + qd * dt + 0.5 * qdd * dt * dt
    v1 = qd + qdd * dt
    peak = q1 + np.maximum(v1, 0.0) ** 2 / (2 * a_brake)
    trough = q1 - np.maximum(-v1, 0.0) ** 2 / (2 * a_brake)
    return q1, v1, peak, trough


def _states(n: int, seed: int, margin: float):
    rng = np.random.default_rng(seed)
    q_min, q_max, v_max = np.full(n, -1.0), np.full(n, 1.0), np.full(n, 2.0)
    q = rng.uniform(q_min + margin, q_max - margin)
    qd = rng.uniform(-v_max, v_max)
    return q, qd, q_min, q_max, v_max


def test_joint_limit_bounds_are_safe_and_active() -> None:
    """Brute force over 5000 admissible states (inside the margin, |q̇| ≤ v_max), HQP settings."""
    q, qd, q_min, q_max, v_max = _states(5000, 71, MARGIN)
    a_brake = np.full(q.size, A_BRAKE)
    lb, ub = joint_limit_acceleration_bounds(q, qd, q_min, q_max, v_max, a_brake, DT, MARGIN)
    assert np.all(lb <= ub)
    for a, side in ((ub, 1.0), (lb, -1.0)):
        q1, v1, peak, trough = _one_step_then_brake(q, qd, a)
        assert np.all(np.abs(v1) <= v_max + 1e-9)
        assert np.all(q1 <= q_max - MARGIN + 1e-12) and np.all(q1 >= q_min + MARGIN - 1e-12)
        assert np.all(peak <= q_max) and np.all(trough >= q_min)  # the hard limits, never
        # the bound is where a constraint becomes active, so any larger |q̈| breaks one: the
        # velocity, the position after the step, or the stop (which the bound computes from
        # q + q̇ dt, i.e. up to the ½ q̈ dt² of the step itself: see the xfail test below)
        stop = peak if side > 0 else trough
        edge = q_max - MARGIN if side > 0 else q_min + MARGIN
        active = (
            (np.abs(np.abs(v1) - v_max) < 1e-9)
            | (np.abs(q1 - edge) < 1e-12)
            | (np.abs(stop - edge) <= 0.5 * np.abs(a) * DT * DT + 1e-12)
        )
        assert np.all(active)
        q1, v1, peak, trough = _one_step_then_brake(q, qd, a + side * 1e-3 * np.maximum(1, abs(a)))
        broken = (np.abs(v1) > v_max) | (q1 > q_max - MARGIN) | (q1 < q_min + MARGIN)
        broken |= (peak > q_max - MARGIN) if side > 0 else (trough < q_min + MARGIN)
        assert broken.mean() > 0.95


def _largest_safe_acceleration(q, qd, q_max, v_max, margin, dt=DT, a_brake=A_BRAKE):
    """Bisection on the brute-force simulation (peak is increasing in q̈)."""
    lo, hi = np.full(q.size, -1e5), np.full(q.size, 1e5)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        _q1, v1, peak, _ = _one_step_then_brake(q, qd, mid, a_brake, dt)
        ok = (peak <= q_max - margin) & (v1 <= v_max)
        lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
    return lo


@pytest.mark.parametrize("margin", [0.0, MARGIN])
def test_joint_limit_bounds_equal_the_largest_safe_acceleration(margin: float) -> None:
    q, qd, q_min, q_max, v_max = _states(5000, 72, margin)
    a_brake = np.full(q.size, A_BRAKE)
    _, ub = joint_limit_acceleration_bounds(q, qd, q_min, q_max, v_max, a_brake, DT, margin)
    _, _, peak, _ = _one_step_then_brake(q, qd, ub)
    assert np.all(peak <= q_max - margin + 1e-12)
    best = _largest_safe_acceleration(q, qd, q_max, v_max, margin)
    np.testing.assert_allclose(ub, best, rtol=1e-6, atol=1e-6)


# ---------------------------------------------------------------------- infeasibility
def _independent_slack(st: RobotState, scale: np.ndarray, failed: tuple[int, ...]) -> float:
    """‖q̈ − p‖∞ at min ‖q̈ − p‖² over torque-feasible q̈ and p in the acceleration box."""
    r = st.robot
    A, h = st.A, st.h
    lo, hi = acceleration_box(st, failed=failed)
    act = [i for i in range(K) if i not in failed]
    Z = np.zeros((K, K))
    rows = [np.hstack([A[act], Z[act]]), np.hstack([Z, np.eye(K)])]
    up = [scale[act] * r.tau_max[act] - h[act], np.maximum(lo, hi)]
    low = [-scale[act] * r.tau_max[act] - h[act], np.minimum(lo, hi)]
    sense = [np.zeros(len(act)), np.zeros(K)]
    for i in failed:
        rows.append(np.hstack([A[[i]], Z[[i]]]))
        up.append(-h[[i]])
        low.append(-h[[i]])
        sense.append(np.full(1, 5))
    eye = np.eye(K)
    P = np.block([[eye, -eye], [-eye, eye]])
    x, _, flag, _ = daqp.solve(
        P,
        np.zeros(2 * K),
        np.vstack(rows),
        np.concatenate(up),
        np.concatenate(low),
        np.concatenate(sense).astype(c_int),
        eps_prox=1e-6,
        primal_tol=1e-10,
        dual_tol=1e-10,
    )
    assert flag == 1
    return float(np.abs(x[:K] - x[K:]).max())


def _racing_to_the_limit(name: str) -> RobotState:
    """Joint 1 6 cm below its upper limit at 0.9 v_max towards it."""
    r = robot(name)
    q, qd = r.home.copy(), np.zeros(K)
    q[0], qd[0] = r.q_max[0] - 0.06, 0.9 * r.v_max[0]
    return RobotState(r).update(q, qd)


@pytest.mark.parametrize("failed", [(), (1,)])
def test_unmeetable_limit_bounds_return_slack_without_raising(
    shipped: str, failed: tuple[int, ...]
) -> None:
    r = robot(shipped)
    st = _racing_to_the_limit(shipped)
    scale = np.full(K, 0.05)
    hqp = make_hqp(shipped)
    hqp.set_torque_scale(scale)
    res = hqp.solve(st, np.zeros(3), JointSelection(K, failed))
    assert isinstance(res.status, HqpStatus)
    assert res.limit_slack > 0.0 or not res.found
    assert res.status is HqpStatus.SOLVED_WITH_LIMIT_SLACK or not res.found
    slack = _independent_slack(st, scale, failed)
    assert slack > 1.0  # the bounds really cannot be met
    assert res.limit_slack == pytest.approx(slack, rel=1e-3)
    assert np.all(np.isfinite(res.tau)) and np.all(np.isfinite(res.qdd))
    assert np.all(res.tau[list(failed)] == 0.0)
    assert np.all(np.abs(res.tau) <= scale * r.tau_max)


def test_every_level_is_solved_when_feasible() -> None:
    unsolved = []
    for name in SHIPPED:
        st = RobotState(robot(name))
        for q, qd, xdd in random_states(name, 5, seed=1):
            st.update(q, qd)
            hqp = make_hqp(name)
            act = JointSelection(K, (1,))
            res = hqp.solve(st, xdd, act)
            if res.found:
                continue
            # evidence: the solution of the level above is feasible for the failed level
            c = ctx(st, xdd, act)
            lb, ub = (a.copy() for a in hqp.limit_box(c))
            kept, z = [], None
            for i, lname in enumerate(hqp.level_names):
                (level,) = hqp.level_terms(c, i)
                prob = hqp.level_problem(c, [level], kept, lb, ub)
                sol = ProxsuiteBackend().solve(prob)
                if not sol.found:
                    unsolved.append((name, lname, sol.status, prob.violation(z)))
                    break
                z = sol.z
                kept.append((level.C, level.C @ z))
    assert not unsolved, unsolved


def test_unmeetable_limit_bounds_brake_at_full_torque(shipped: str) -> None:
    """With the bounds relaxed, every level is solvable and joint 1 brakes at its torque limit;
    today the task level fails after relaxation on the Panda and the fallback (gravity torque)
    does not brake at all."""
    r = robot(shipped)
    st = _racing_to_the_limit(shipped)
    scale = np.full(K, 0.05)
    hqp = make_hqp(shipped)
    hqp.set_torque_scale(scale)
    res = hqp.solve(st, np.zeros(3), JointSelection(K, (1,)))
    assert res.tau[0] <= -0.99 * scale[0] * r.tau_max[0]
    assert res.found, res.status


# ---------------------------------------------------------------------- backends
# level-residual tolerance per backend: the qpsolvers proxqp backend runs at qpsolvers' default
# precision (see test_qp.py's accuracy test)
RESIDUAL_TOL = {"proxsuite": TOL_PROX, "daqp": 1e-6, "osqp": 1e-4, "proxqp": 1e-3}


@pytest.mark.parametrize("backend", available_backends())
def test_backends_agree_with_the_reference(shipped: str, backend: str) -> None:
    """Default settings, moderate states, every installed backend: the same command."""
    st = RobotState(robot(shipped))
    rtol = RESIDUAL_TOL.get(backend, 1e-3)
    n_full = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # osqp: dense-to-sparse conversion
        for failed in ((), (1,)):
            act = JointSelection(K, failed)
            for q, qd, xdd in near_home(shipped, 6, seed=81):
                st.update(q, qd)
                res = make_hqp(shipped, backend).solve(st, xdd, act)
                ref = reference_hqp(st, xdd, failed, np.ones(K), gfs(shipped, ANTICIPATED))
                assert ref is not None
                assert res.levels[0].found, res.status
                assert np.all(res.tau[list(failed)] == 0.0)
                tol = rtol * (1 + ref.r_task)
                assert res.levels[0].residual == pytest.approx(ref.r_task, abs=tol)
                if ref.widened:
                    continue  # the box below depends on the level-1 minimiser returned
                if len(res.levels) > 1 and res.levels[1].found:
                    tol = rtol * (1 + ref.r_gfs)
                    assert res.levels[1].residual == pytest.approx(ref.r_gfs, abs=tol)
                if res.found:
                    n_full += 1
                    tol = 5e-3 * (1 + np.abs(ref.qdd).max())
                    np.testing.assert_allclose(res.qdd, ref.qdd, atol=tol)
                    tol = 5e-4 * (1 + np.abs(ref.tau).max())
                    np.testing.assert_allclose(res.tau, ref.tau, atol=tol)
    assert n_full >= 4  # not vacuous: full stacks compared on both failure cases


# ---------------------------------------------------------------------- closed loop


def _regulate(settings: HqpSettings, duration: float = 2.0):
    r = robot("panda")
    index = gfs("panda", ANTICIPATED)
    x0 = hand_position(r, r.home)
    hqp = make_hqp("panda", settings=settings)
    log = run_episode(r, hqp, Regulation(x0), None, duration, gfs_index=index, progress=False)
    assert log.completed, log.halt
    st = RobotState(r)

    def gfs_at(i: int) -> float:  # the numeric (Pinocchio) path, not the compiled one
        st.update(log.q[i], log.qd[i])
        return index.numeric(st, log.xdd_star[i])

    hand_drift = float(np.linalg.norm(log.x - x0, axis=1).max())
    return hand_drift, gfs_at(0), gfs_at(-1)


@pytest.mark.parametrize(
    ("settings", "duration"),
    [
        pytest.param(HqpSettings(preview_time=0.25), 2.0, id="preview_0.25"),
        # The defaults (chosen on the tuning campaign) within 4 s.
        pytest.param(SETTINGS, 4.0, id="defaults"),
    ],
)
def test_closed_loop_regulation_holds_the_hand_and_lowers_gfs(
    settings: HqpSettings, duration: float
) -> None:
    """Panda in MuJoCo, no failure, at home, q4 anticipated: hand within 1 mm, 𝓕 down 10x."""
    drift, f0, f1 = _regulate(settings, duration)
    assert drift < 1e-3
    assert f0 > 1.0
    assert f1 < 0.1 * f0


def test_closed_loop_without_the_gfs_level_leaves_gfs() -> None:
    """Control experiment: same task and damping without level 2, 𝓕 does not fall."""
    drift, f0, f1 = _regulate(HqpSettings(preview_time=0.25, gfs_level=False))
    assert drift < 1e-3
    assert f1 > 0.5 * f0


# ---------------------------------------------------------------------- composition
def test_joint_limit_box_is_the_bounds_formula(shipped: str) -> None:
    """JointLimit (compiled) gives joint_limit_acceleration_bounds at both margins."""
    r = robot(shipped)
    lim = JointLimit(r, DT, A_BRAKE, MARGIN, 0.25)
    st = RobotState(r)
    for q, qd, xdd in random_states(shipped, 5, seed=5):
        st.update(q, qd)
        c = ctx(st, xdd, JointSelection.full(K))
        lb, ub = (a.copy() for a in lim.bounds(c))
        lo, hi = lim.lower_level_bounds(c)
        a = np.full(K, A_BRAKE)
        args = (q, qd, r.q_min, r.q_max, r.v_max, a, DT)
        np.testing.assert_allclose((lb, ub), joint_limit_acceleration_bounds(*args, MARGIN))
        np.testing.assert_allclose((lo, hi), joint_limit_acceleration_bounds(*args, 0.25))


class _Qd:
    """The only part of a state SelfMotionSpeedLimit reads."""

    def __init__(self, qd: np.ndarray) -> None:
        self.qd = qd


def test_self_motion_speed_box_keeps_the_next_speed_within_its_bound() -> None:
    """Brute force over 2000 velocities: any q̈ in the box gives |q̇ + q̈ Δt| ≤ v when |q̇| ≤ v,
    and makes a faster joint slow down by at least min(a_dec, (|q̇| − v)/Δt); anticipated and
    degraded joints get the failure speed, locked ones no box, the task level none."""
    r = robot("panda")
    v, v_f, a_dec = 2.0, 0.5, 20.0
    lim = SelfMotionSpeedLimit(r, v, anticipated=(2,), failure_speed=v_f, dt=DT, deceleration=a_dec)
    rng = np.random.default_rng(3)
    scale = tuple(0.4 if i == 5 else 1.0 for i in range(K))
    act = JointSelection(K, (0, 1), locked=(1,), scale=scale)
    bound = np.array([v, v, v_f, v, v, v_f, v])
    bound[0] = v_f  # failed free-swinging
    for _ in range(2000):
        qd = rng.uniform(-3.0, 3.0, K) * bound
        c = TickContext(_Qd(qd), np.zeros(3), act, 0.0)  # type: ignore[arg-type]
        lo0, hi0 = lim.bounds(c)
        assert np.all(np.isneginf(lo0)) and np.all(np.isposinf(hi0))
        lb, ub = lim.lower_level_bounds(c)
        assert np.isneginf(lb[1]) and np.isposinf(ub[1])  # locked
        for i in (0, 2, 3, 4, 5, 6):
            assert lb[i] <= ub[i]
            for a in np.linspace(lb[i], ub[i], 7):
                nxt = qd[i] + a * DT
                if abs(qd[i]) <= bound[i]:
                    assert abs(nxt) <= bound[i] + 1e-12
                else:  # too fast: never faster
                    assert abs(nxt) <= abs(qd[i]) + 1e-12
                    assert np.sign(nxt) == np.sign(qd[i]) or abs(nxt) <= bound[i] + 1e-12
            if abs(qd[i]) <= bound[i]:  # the box is the whole admissible set, not a part
                assert qd[i] + ub[i] * DT == pytest.approx(bound[i])
                assert qd[i] + lb[i] * DT == pytest.approx(-bound[i])
            else:
                edge = ub[i] if qd[i] > 0 else lb[i]
                assert abs(edge) == pytest.approx(min(a_dec, (abs(qd[i]) - bound[i]) / DT))
    with pytest.raises(ShapeError):
        SelfMotionSpeedLimit(r, 0.0)
    with pytest.raises(ShapeError):
        SelfMotionSpeedLimit(r, [1.0, 2.0])
    with pytest.raises(ShapeError):
        SelfMotionSpeedLimit(r, 1.0, anticipated=(9,))
    with pytest.raises(ShapeError, match="anticipated_speed"):
        HqpSettings(anticipated_speed=-1.0)


def test_failed_joint_speed_barrier_follows_its_closed_form() -> None:
    """Under q̈ = ub(q̇) the speed obeys q̇' = γ (v − q̇): q̇(t) = v − (v − q̇₀) e^{−γt}, approached
    from below without crossing v, and decayed from above; boxes on free and degraded joints
    only, at every level (the first too)."""
    r = robot("panda")
    v, gamma = 2.5, 10.0
    lim = FailedJointSpeedLimit(r, v, gamma)
    scale = tuple(0.4 if i == 5 else 1.0 for i in range(K))
    act = JointSelection(K, (0, 1), locked=(1,), scale=scale)
    qd = np.zeros(K)
    c = TickContext(_Qd(qd), np.zeros(3), act, 0.0)  # type: ignore[arg-type]
    lb, ub = lim.bounds(c)
    boxed = np.isfinite(lb) & np.isfinite(ub)
    assert boxed.tolist() == [True, False, False, False, False, True, False]  # free, degraded
    assert lim.lower_level_bounds(c) is None  # the same box below the first level
    healthy = TickContext(_Qd(qd), np.zeros(3), JointSelection.full(K), 0.0)  # type: ignore[arg-type]
    assert not np.isfinite(lim.bounds(healthy)[1]).any()
    h = 1e-4  # integrate q̇' = ub(q̇) (and lb for a negative swing) finely
    for q0_dot, side in ((0.3, 1), (-0.3, -1), (4.0, 1), (-4.0, -1)):
        qd[:] = q0_dot
        path = []
        for _ in range(3000):  # 0.3 s
            lo, hi = lim.bounds(c)
            qd[0] += h * (hi[0] if side > 0 else lo[0])
            path.append(qd[0])
        t = h * np.arange(1, 3001)
        exact = side * v - (side * v - q0_dot) * np.exp(-gamma * t)
        np.testing.assert_allclose(path, exact, atol=1e-3 * v)
        if abs(q0_dot) < v:
            assert max(abs(p) for p in path) < v
    for bad in (0.0, -1.0, float("inf"), float("nan")):
        with pytest.raises(ShapeError, match="failed-joint speed"):
            FailedJointSpeedLimit(r, bad, gamma)
    with pytest.raises(ShapeError, match="speed_barrier_rate"):
        HqpSettings(speed_barrier_rate=0.0)


def test_failed_joint_speed_barrier_outranks_the_hand(shipped: str) -> None:
    """Every joint degraded and just below the barrier: the first level's q̈ respects the barrier
    on all of them (or reports the slack it needed), and the hand, which the level alone serves
    exactly, gives way where the barrier leaves it too little (in some of the states)."""
    r = robot(shipped)
    st = RobotState(r)
    lim = FailedJointSpeedLimit(r, 1.0, 10.0)
    hqp = HierarchicalQP(r, [[HandTask()]], [lim])
    alone = HierarchicalQP(r, [[HandTask()]], [])
    act = JointSelection(K, (), scale=(0.9,) * K)
    gave_way = 0
    for q, _, xdd in random_states(shipped, 6, seed=23):
        qd = np.full(K, 0.99)  # 0.01 rad/s below the barrier: q̈ ≤ 0.1 rad/s² on every joint
        st.update(q, qd)
        res, top = hqp.solve(st, xdd, act), alone.solve(st, xdd, act)
        assert res.found and top.found
        lb, ub = lim.bounds(ctx(st, xdd, act))
        assert np.all(res.qdd <= ub + 1e-6 + res.limit_slack)
        assert np.all(res.qdd >= lb - 1e-6 - res.limit_slack)
        assert res.levels[0].residual >= top.levels[0].residual - 1e-6
        gave_way += res.levels[0].residual > top.levels[0].residual + 1e-3
    assert gave_way > 0


def test_gfs_hqp_adds_the_speed_barrier_only_when_asked() -> None:
    r = robot("panda")
    kinds = [type(lim) for lim in gfs_hqp(r, [1], HqpSettings()).limits]
    assert FailedJointSpeedLimit not in kinds
    ctrl = gfs_hqp(r, [1], HqpSettings(speed_barrier=2.5, speed_barrier_rate=20.0))
    (barrier,) = [lim for lim in ctrl.limits if isinstance(lim, FailedJointSpeedLimit)]
    assert (barrier.speed, barrier.rate) == (2.5, 20.0)
    with pytest.raises(ShapeError, match="limit_dt must be < 1"):
        HqpSettings(speed_barrier=2.5, speed_barrier_rate=600.0)


def test_the_speed_limit_binds_the_self_motion_and_not_the_task(shipped: str) -> None:
    """hand > a fast joint plan, within SelfMotionSpeedLimit: the hand rows equal those of the
    hand level alone, and every joint ends inside the speed box widened to contain the hand
    level's own solution (the solver's rule); the box binds on some joint in every state."""
    r = robot(shipped)
    st = RobotState(r)
    v, v_f = 1.0, 0.3
    # a long step (50 ms): the box (of order v/Δt) binds before the torque limits do
    lim = SelfMotionSpeedLimit(r, v, anticipated=(3,), failure_speed=v_f, dt=0.05)
    plan = JointTrajectoryTask(K, stiffness=1e-9, damping=1.0, torque_reg=0.0)
    hqp = HierarchicalQP(r, [[HandTask()], [plan]], [lim])
    alone = HierarchicalQP(r, [[HandTask()]], [])
    act = JointSelection.full(K)
    rng = np.random.default_rng(11)
    for q, _, xdd in random_states(shipped, 6, seed=17):
        qd = rng.uniform(-0.5, 0.5, K) * np.where(np.arange(K) == 3, v_f, v)
        st.update(q, qd)
        plan.set_target(q, qd + rng.choice([-50.0, 50.0], K), np.zeros(K))
        res, top = hqp.solve(st, xdd, act), alone.solve(st, xdd, act)
        assert res.found and top.found
        np.testing.assert_allclose(st.J @ res.qdd, st.J @ top.qdd, atol=1e-6)
        lb, ub = lim.lower_level_bounds(ctx(st, xdd, act))
        lo, hi = np.minimum(lb, top.qdd), np.maximum(ub, top.qdd)
        assert np.all(res.qdd >= lo - 1e-4) and np.all(res.qdd <= hi + 1e-4)
        assert np.any(np.isclose(res.qdd, lb, atol=1e-3) | np.isclose(res.qdd, ub, atol=1e-3))


def test_trajectory_and_passive_tasks_follow_their_laws() -> None:
    r = robot("panda")
    st = RobotState(r).update(r.home + 0.1, np.linspace(-0.5, 0.5, K))
    c = ctx(st, np.zeros(3), JointSelection(K, (1, 4)))
    task = JointTrajectoryTask(K, stiffness=100.0, damping=20.0)
    held = task.terms(c)
    np.testing.assert_allclose(held.d, -20.0 * st.qd)  # no plan yet: damp
    qp_, qdp, qddp = r.home, np.full(K, 0.2), np.full(K, -1.0)
    task.set_target(qp_, qdp, qddp)
    t = task.terms(c)
    np.testing.assert_allclose(t.C, np.eye(K))
    np.testing.assert_allclose(t.d, qddp + 20.0 * (qdp - st.qd) + 100.0 * (qp_ - st.q))
    task.reset(r.home)
    np.testing.assert_allclose(task.terms(c).d, -20.0 * st.qd)
    p = PassiveJointDampingTask(K, 3.0).terms(c)
    np.testing.assert_allclose(p.C, np.eye(K)[[1, 4]])
    np.testing.assert_allclose(p.d, -3.0 * st.qd[[1, 4]])
    assert PassiveJointDampingTask(K, 3.0).terms(
        ctx(st, np.zeros(3), JointSelection.full(K))
    ).C.shape == (0, K)


def test_a_composed_stack_tracks_a_joint_plan_within_the_hand_task() -> None:
    """hand > joint trajectory: the hand rows are met exactly, the joint plan in the null space
    as well as possible (least squares on I q̈ with J q̈ kept), against a closed form."""
    r = robot("humanoid_arm")
    st = RobotState(r).update(r.home, np.zeros(K))
    plan = JointTrajectoryTask(K, torque_reg=0.0)
    hqp = HierarchicalQP(r, [[HandTask(0.0)], [plan]], [])
    plan.set_target(r.home + 0.05, np.zeros(K), np.zeros(K))
    xdd = np.array([0.2, -0.1, 0.05])
    res = hqp.solve(st, xdd, JointSelection.full(K))
    assert res.found and res.status is HqpStatus.SOLVED
    J, d1 = st.J, xdd - st.Jdqd
    target = plan.terms(ctx(st, xdd, JointSelection.full(K))).d
    # min ‖q̈ − target‖² s.t. J q̈ = d1 (the torques are far from their limits here)
    Jp = np.linalg.pinv(J)
    expected = target + Jp @ (d1 - J @ target)
    np.testing.assert_allclose(res.qdd, expected, atol=1e-5)
    np.testing.assert_allclose(J @ res.qdd, d1, atol=1e-6)
    tau = pin.rnea(r.model, r.model.createData(), st.q, st.qd, res.qdd)
    np.testing.assert_allclose(res.tau, tau, atol=1e-6)


def test_levels_and_limits_are_validated() -> None:
    r = robot("panda")
    with pytest.raises(ShapeError):
        HierarchicalQP(r, [])
    with pytest.raises(ShapeError):
        HierarchicalQP(r, [[HandTask()], []])
    with pytest.raises(ShapeError):
        HierarchicalQP(r, [["hand"]])  # type: ignore[list-item]
    with pytest.raises(ShapeError):
        HierarchicalQP(r, [[HandTask()]], ["joint_limits"])  # type: ignore[list-item]


# ---------------------------------------------------------------------- bounded ticks
class _Unsolvable(HandTask):
    """A task whose terms are not finite (as a NaN reference would make them)."""

    name = "broken"

    def terms(self, c: TickContext) -> TaskTerms:
        t = super().terms(c)
        return TaskTerms(t.C, np.full(3, np.nan))


def test_a_failing_lower_level_keeps_the_levels_above() -> None:
    r = robot("panda")
    st = RobotState(r).update(r.home, np.zeros(K))
    act = JointSelection(K, (1,))
    hqp = HierarchicalQP(r, [[HandTask()], [_Unsolvable()], [JointDampingTask(K)]], [JointLimit(r)])
    xdd = np.array([0.3, 0.0, -0.2])
    res = hqp.solve(st, xdd, act)
    assert res.status is HqpStatus.LOWER_LEVEL_FALLBACK and res.fallback_level == "broken"
    assert [lv.found for lv in res.levels] == [True, False]
    only_hand = HierarchicalQP(r, [[HandTask()]], [JointLimit(r)]).solve(st, xdd, act)
    np.testing.assert_allclose(res.qdd, only_hand.qdd, atol=1e-6)
    assert res.tau[1] == 0.0


def test_a_failing_task_level_brakes_within_the_torques(shipped: str) -> None:
    """NaN task acceleration: the tick ends at once (no solver iterations), with the braking
    fallback: zero torque at the failed joint, torques within limits, q̈ from the dynamics."""
    r = robot(shipped)
    st = RobotState(r).update(r.home, np.linspace(-0.3, 0.3, K))
    act = JointSelection(K, (1,))
    hqp = make_hqp(shipped)
    res = hqp.solve(st, np.full(3, np.nan), act)
    assert res.status is HqpStatus.TASK_FALLBACK and res.fallback_level == "hand"
    assert res.levels[0].iterations == 0
    # the fallback is min ‖q̈ + K_d q̇‖² s.t. A_F q̈ + h_F = 0 (the torque rows are not active
    # here): a closed form
    A, h, F = st.A, st.h, [1]
    target = -hqp.fallback_damping * st.qd
    AF = A[F]
    expected = target - AF.T @ np.linalg.solve(AF @ AF.T, AF @ target + h[F])
    if np.all(np.abs(A @ expected + h) < r.tau_max):
        np.testing.assert_allclose(res.qdd, expected, atol=1e-5 * (1 + np.abs(expected).max()))
    assert res.tau[1] == 0.0 and np.all(np.abs(res.tau) <= r.tau_max)
    assert np.all(np.isfinite(res.tau))
    tau = pin.rnea(r.model, r.model.createData(), st.q, st.qd, res.qdd)
    np.testing.assert_allclose(res.tau, tau, atol=1e-5 * (1 + np.abs(tau).max()))


def test_every_solve_is_bounded_in_iterations(shipped: str) -> None:
    """Random states far from home with large task accelerations: every level's solver stops
    within its iteration limit and every tick returns a finite command."""
    r = robot(shipped)
    hqp = make_hqp(shipped)
    backend = hqp._backends[0]
    # proxsuite counts up to m + 1 inner iterations per outer one (m = max_iter_in): the tick's
    # budget times (1 + 1/m), plus one outer iteration for each limit relaxation that starts
    # once it is spent (at most two per tick without the held model)
    m = backend.max_iter_in  # type: ignore[attr-defined]
    limit = hqp.iteration_budget * (m + 1) / m + 2 * (m + 1)
    st = RobotState(r)
    rng = np.random.default_rng(3)
    for _ in range(30):
        st.update(r.random_configuration(rng), rng.normal(0, 3.0, K))
        res = hqp.solve(st, rng.normal(0, 50.0, 3), JointSelection(K, (int(rng.integers(K)),)))
        fallback = sum(lv.iterations for lv in res.levels if lv.name == "fallback")
        assert res.iterations - fallback <= limit  # every solve of the tick, kept or not
        assert fallback <= hqp.fallback_iterations * (m + 1) / m
        assert np.all(np.isfinite(res.tau))


def test_failed_joint_task_holds_where_the_joint_failed_within_its_preview_bounds() -> None:
    from ftc_opt.control.hqp import FailedJointTask

    r = robot("humanoid_arm")
    T, v, a = 0.2, 2.5, 5.0
    task = FailedJointTask(r, damping=20.0, stiffness=100.0, preview_time=T, preview_speed=v,
                           preview_brake=a, margin=MARGIN)  # fmt: skip
    task.reset(r.home)
    st = RobotState(r)
    healthy, failed = JointSelection.full(K), JointSelection(K, (3,))
    q = r.home.copy()
    st.update(q, np.zeros(K))
    assert task.terms(ctx(st, np.zeros(3), healthy)).C.shape == (0, K)
    q[3] += 0.01  # moves before the failure: not where it is held
    st.update(q, np.zeros(K))
    t = task.terms(ctx(st, np.zeros(3), failed))
    np.testing.assert_allclose(t.C, np.eye(K)[[3]])
    np.testing.assert_allclose(t.d, [0.0])  # latched at the first failed tick

    def bounds(qj: float, vj: float) -> tuple[float, float]:
        lb, ub = joint_limit_acceleration_bounds(
            np.array([qj]), np.array([vj]), r.q_min[[3]], r.q_max[[3]], np.array([v]),
            np.array([a]), T, MARGIN,
        )  # fmt: skip
        return float(lb[0]), float(ub[0])

    for dq, vj in ((0.05, 0.4), (-0.2, -1.0), (0.0, 2.4)):
        q2 = q.copy()
        q2[3] += dq
        qd = np.zeros(K)
        qd[3] = vj
        st.update(q2, qd)
        lo, hi = bounds(q2[3], vj)
        expected = np.clip(100.0 * (q[3] - q2[3]) - 20.0 * vj, lo, hi)
        np.testing.assert_allclose(task.terms(ctx(st, np.zeros(3), failed)).d, [expected])
    # failed near its upper limit while moving towards it: a light damping target (−q̇) brakes
    # less than the preview needs, so the target is the preview's braking bound
    task = FailedJointTask(r, damping=1.0, preview_time=T, preview_speed=v, preview_brake=a,
                           margin=MARGIN)  # fmt: skip
    task.reset(r.home)
    q3 = r.home.copy()
    q3[3] = r.q_max[3] - 0.1
    qd3 = np.zeros(K)
    qd3[3] = 1.0
    st.update(q3, qd3)
    lo, hi = bounds(q3[3], 1.0)
    assert hi < -1.0
    np.testing.assert_allclose(task.terms(ctx(st, np.zeros(3), failed)).d, [hi])
    # and the limit box leaves the failed joint free when asked to
    lim = JointLimit(r, DT, A_BRAKE, MARGIN, 0.25, actuated_only=True)
    box = lim.bounds(ctx(st, np.zeros(3), failed))
    assert np.isinf(box[0][3]) and np.isinf(box[1][3])
    assert np.isfinite(lim.last_bounds[1][3])


def test_reset_forgets_the_previous_episode_and_its_warm_up(shipped: str) -> None:
    """After reset(q0) a used controller commands, bit for bit, what a fresh one does: the
    warm-up tick and an earlier episode (warm starts, a failed joint's hold, the last result)
    leave nothing behind."""
    r = robot(shipped)
    states = list(near_home(shipped, 12, seed=17))
    failed = JointSelection(K, (1,))

    def episode(hqp: HierarchicalQP) -> list[bytes]:
        hqp.reset(r.home)
        assert hqp.last_result is None
        st, out = RobotState(r), []
        for i, (q, qd, xdd) in enumerate(states):
            st.update(q, qd)
            act = failed if i >= 6 else JointSelection(K, ())
            out.append(hqp.solve(st, xdd, act).tau.tobytes())
        return out

    settings = HqpSettings(failed_joint_damping=5.0)
    fresh = episode(make_hqp(shipped, settings=settings))
    used = make_hqp(shipped, settings=settings)
    episode(used)
    used.reset(r.random_configuration(np.random.default_rng(4)))
    assert episode(used) == fresh
    cold = make_hqp(shipped, settings=settings)  # no warm-up at all
    cold.warm_up = lambda q0: None  # type: ignore[method-assign]
    assert episode(cold) == fresh


def test_tick_bench_gives_every_variant_the_whole_path_in_turns() -> None:
    """``ftc-opt bench hqp``'s measurement (not its speed): every variant runs every tick of the
    path (the first 50 left out of the statistics), the default has two levels and the
    three-level variant three, the compiled one two, every tick solved; bad rounds or lengths
    are refused."""
    from ftc_opt.app.bench import bench_hqp_tick

    data = bench_hqp_tick(
        robots=("panda",), backends=("proxsuite",), n=110, rounds=3, assembly_mode="vm"
    )
    entry = data["panda"]
    assert data["rounds"] == 3
    compiled = ("proxsuite_compiled", "proxsuite_compiled_qp")
    assert set(entry) == {"proxsuite", "proxsuite_3levels", *compiled, "components"}
    for key, levels in (("proxsuite", 2), ("proxsuite_3levels", 3), *((c, 2) for c in compiled)):
        e = entry[key]
        assert e["n"] == 60 and e["levels"] == levels and e["success_rate"] == 1.0
        assert 0.0 < e["median_us"] <= e["p99_us"]
        assert 0.0 < e["cpu_median_us"] <= e["cpu_p99_us"]
        assert ("closed_form_rate" in e) is (key in compiled)
    # near the home posture no inequality binds: closed forms there, proxsuite without them
    assert entry["proxsuite_compiled"]["closed_form_rate"] > 0.5
    assert entry["proxsuite_compiled_qp"]["closed_form_rate"] == 0.0
    assert entry["proxsuite_compiled_qp"]["iterations_median"] > 0
    assert entry["proxsuite_compiled"]["iterations_median"] == 0
    import gc

    assert gc.isenabled()  # paused only while timing
    for bad in ({"rounds": 0}, {"rounds": True}, {"n": 40}):
        with pytest.raises(ShapeError):
            bench_hqp_tick(robots=("panda",), backends=("proxsuite",), **bad)  # type: ignore[arg-type]


def test_bench_table_shows_cpu_columns_only_for_files_that_have_them() -> None:
    from ftc_opt.app.report import bench_table

    wall = {"median_us": 10.0, "p99_us": 30.0, "n": 5}
    tick = {**wall, "cpu_median_us": 9.0, "cpu_p99_us": 20.0}
    old = bench_table({"machine": "m", "panda": {"proxsuite": wall}}, "hqp_tick")
    assert "CPU" not in old and "| panda | proxsuite | 10.0 µs | 30.0 µs |" in old
    new = bench_table(
        {"machine": "m", "panda": {"proxsuite": tick, "components": {"terms": wall}}}, "hqp_tick"
    )
    assert "| panda | proxsuite | 10.0 µs | 30.0 µs | 9.0 µs | 20.0 µs |" in new
    assert "| panda | component: terms | 10.0 µs | 30.0 µs | – | – |" in new
