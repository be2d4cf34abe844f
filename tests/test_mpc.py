"""GfsMPC: constraints at the solution, 𝓕 reduction, solver agreement, bad input, controller.

Small problems (N = 4-5) on CasADi's virtual machine (``mode="vm"``), so nothing is compiled and
the file runs in well under a minute on a cold cache.
"""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin
import pytest
from conftest import dynamics, robot

from ftc_opt.errors import FtcError, ShapeError, UnknownNameError
from ftc_opt.indices import GfsIndex
from ftc_opt.model.selection import JointSelection
from ftc_opt.model.state import RobotState
from ftc_opt.mpc import (
    SOLVERS,
    GfsMPC,
    MpcConfigError,
    MpcController,
    MpcResult,
    MpcStatus,
    available_solvers,
)
from ftc_opt.simulation import FailureSchedule, hand_position, run_episode
from ftc_opt.trajectories import Regulation, TaskReference

ROBOT = "humanoid_arm"
ANTICIPATED = (3,)  # elbow pitch q4
FAILED = (1,)  # shoulder roll q2, free-swinging during the solve
N = 5
FAST = "gn-hpipm"


@functools.cache
def mpc(solver: str = "ipopt", n: int = N, formulation: str = "inverse", **kw: object) -> GfsMPC:
    tol = 1e-10 if solver.startswith("gn-") else None
    return GfsMPC(
        robot(ROBOT),
        list(ANTICIPATED),
        N=n,
        dt=0.05,
        solver=solver,
        mode="vm",
        formulation=formulation,  # type: ignore[arg-type]
        dynamics=dynamics(ROBOT),
        **{"tol": tol, "max_iter": 200, **kw},  # type: ignore[arg-type]
    )


def _reference(m: GfsMPC) -> np.ndarray:
    r = robot(ROBOT)
    return np.tile(hand_position(r, r.home), (m.N + 1, 1))


@functools.cache
def solved(solver: str = "ipopt", failed: tuple[int, ...] = FAILED) -> MpcResult:
    m = mpc(solver)
    m.reset()
    r = robot(ROBOT)
    return m.solve(r.home, np.zeros(r.nq), _reference(m), JointSelection(r.nq, failed))


def test_solvers_available() -> None:
    avail = available_solvers()
    assert "ipopt" in avail
    assert FAST in avail, f"{FAST} missing; available: {avail}"
    assert set(avail) <= set(SOLVERS)


@pytest.mark.parametrize("solver", ["ipopt", FAST])
def test_constraints_hold_at_the_solution(solver: str) -> None:
    r = robot(ROBOT)
    m = mpc(solver)
    res = solved(solver)
    assert res.found, res.status
    assert res.code is MpcStatus.SOLVED
    k = r.nq
    assert res.q.shape == (N + 1, k) and res.tau.shape == (N, k) and res.gfs.shape == (N + 1,)
    # torque limits and zero torque at the failed joint
    assert np.all(np.abs(res.tau) <= r.tau_max + 1e-6)
    assert np.abs(res.tau[:, list(FAILED)]).max() <= 1e-5
    # joint limits (with the margin) and velocity limits on the actuated joints, nodes 1..N
    act = [j for j in range(k) if j not in FAILED]
    q, qd = res.q[1:, act], res.qd[1:, act]
    assert np.all(q >= r.q_min[act] + m.limit_margin - 1e-7)
    assert np.all(q <= r.q_max[act] - m.limit_margin + 1e-7)
    assert np.all(np.abs(qd) <= r.v_max[act] + 1e-7)
    # multiple-shooting defects: semi-implicit Euler, checked here from the returned arrays
    assert res.max_defect <= 1e-8
    np.testing.assert_allclose(res.qd[1:], res.qd[:-1] + m.dt * res.qdd, atol=1e-8)
    np.testing.assert_allclose(res.q[1:], res.q[:-1] + m.dt * res.qd[1:], atol=1e-8)
    # the torque is the full rigid-body dynamics A q̈ + b + g, checked against Pinocchio
    model = r.model
    data = model.createData()
    for i in range(N):
        tau_pin = pin.rnea(model, data, res.q[i], res.qd[i], res.qdd[i])
        np.testing.assert_allclose(res.tau[i], tau_pin, atol=1e-6)
    # hand position read-out and the predicted 𝓕 agree with the numeric path
    gfs = GfsIndex(r, list(ANTICIPATED), mode="vm", dynamics=dynamics(ROBOT))
    st = RobotState(r)
    ref = _reference(m)
    for i in range(N + 1):
        st.update(res.q[i], res.qd[i])
        np.testing.assert_allclose(res.x[i], st.x, atol=1e-9)
        xdd = m.gains.kp * (ref[i] - st.x) + m.gains.kv * (0.0 - st.xd)
        assert res.gfs[i] == pytest.approx(gfs.numeric(st, xdd), rel=1e-7, abs=1e-10)


def test_predicted_gfs_falls_below_the_initial_guess() -> None:
    r = robot(ROBOT)
    m = mpc("ipopt")
    ref = _reference(m)
    m.reset()
    res = m.solve(r.home, np.zeros(r.nq), ref)  # full actuation: plain GFS reduction
    hold = m.hold_guess(r.home, np.zeros(r.nq))
    gfs_hold = m.predicted_gfs(hold, ref)
    assert res.found, res.status
    assert res.objective < m.objective(hold, ref)
    assert res.gfs[1:].sum() < 0.5 * gfs_hold[1:].sum()
    assert res.gfs[-1] < gfs_hold[-1]


@pytest.mark.parametrize("solver", [FAST, "sqp-hpipm"])
def test_fast_solver_matches_ipopt(solver: str) -> None:
    ref_res = solved("ipopt")
    res = solved(solver)
    assert res.found and ref_res.found, (res.status, ref_res.status)
    assert res.objective == pytest.approx(ref_res.objective, rel=1e-6)
    np.testing.assert_allclose(res.q, ref_res.q, atol=1e-4)
    np.testing.assert_allclose(res.qd, ref_res.qd, atol=1e-3)
    np.testing.assert_allclose(res.tau, ref_res.tau, atol=1e-2)


def test_forward_formulation_is_the_same_problem() -> None:
    r = robot(ROBOT)
    inv = mpc("ipopt", 4)
    fwd = mpc("ipopt", 4, "forward")
    ref = np.tile(hand_position(r, r.home), (5, 1))
    inv.reset()
    fwd.reset()
    a = inv.solve(r.home, np.zeros(r.nq), ref, initial_guess=None)
    b = fwd.solve(r.home, np.zeros(r.nq), ref)
    assert a.found and b.found, (a.status, b.status)
    assert b.objective == pytest.approx(a.objective, rel=1e-5)
    np.testing.assert_allclose(b.q, a.q, atol=1e-4)
    np.testing.assert_allclose(b.tau, a.tau, atol=1e-2)


def test_what_if_it_fails_now() -> None:
    r = robot(ROBOT)
    m = mpc(FAST)
    m.reset()
    res = m.solve(r.home, np.zeros(r.nq), _reference(m), None, fail_from=2)
    j = ANTICIPATED[0]
    assert res.usable, res.status
    assert np.abs(res.tau[2:, j]).max() <= 1e-5
    assert np.abs(res.tau[:2, j]).max() > 1e-2  # still actuated before the anticipated failure


def test_warm_start_by_shifting_and_rti() -> None:
    r = robot(ROBOT)
    m = mpc(FAST, tol=1e-6)  # the default tolerance, as a controller runs it
    ref = _reference(m)
    m.reset()
    first = m.solve(r.home, np.zeros(r.nq), ref, t=0.0)
    again = m.solve(first.q[1], first.qd[1], ref, t=m.dt)
    assert again.found and again.iterations < first.iterations
    rti = mpc(FAST, rti=True)
    rti.reset()
    one = rti.solve(r.home, np.zeros(r.nq), ref, t=0.0)
    assert one.iterations == 1 and one.usable, one.status
    guess = rti.rollout_guess(r.home, np.zeros(r.nq), JointSelection.full(r.nq))
    assert one.objective < rti.objective(guess, ref)


def test_solver_failure_is_reported_not_raised() -> None:
    r = robot(ROBOT)
    m = mpc("ipopt", max_iter=1)
    m.reset()
    res = m.solve(r.home, np.zeros(r.nq), _reference(m), FAILED)
    assert not res.found
    assert isinstance(res.status, str) and res.status
    assert res.code is MpcStatus.MAX_ITER, res.status
    assert res.q.shape == (N + 1, r.nq)


def test_reference_inputs() -> None:
    r = robot(ROBOT)
    m = mpc("ipopt")
    x0 = hand_position(r, r.home)
    a = m.reference_samples(Regulation(x0), 1.0)
    b = m.reference_samples(np.tile(x0, (N + 1, 1)))
    c = m.reference_samples(TaskReference(x0.copy(), np.zeros(3), np.zeros(3)))
    np.testing.assert_allclose(a, b)
    np.testing.assert_allclose(a, c)
    moving = m.reference_samples(TaskReference(x0.copy(), np.array([0.1, 0, 0]), np.zeros(3)))
    np.testing.assert_allclose(moving[-1, 0], x0[0] + 0.1 * N * m.dt)


def test_bad_input_raises_the_right_error() -> None:
    r = robot(ROBOT)
    with pytest.raises(UnknownNameError) as e:
        GfsMPC(r, [3], solver="snopt", mode="vm")
    assert "ipopt" in str(e.value) and FAST in str(e.value)
    for bad_n in (1, 0, 51, 10.5, True):
        with pytest.raises(MpcConfigError):
            GfsMPC(r, [3], N=bad_n, mode="vm")  # type: ignore[arg-type]
    for bad_dt in (0.0, -0.05, 1.0, float("nan")):
        with pytest.raises(MpcConfigError):
            GfsMPC(r, [3], dt=bad_dt, mode="vm")
    with pytest.raises(MpcConfigError, match="SQP"):
        GfsMPC(r, [3], solver="ipopt", rti=True, mode="vm")
    with pytest.raises(UnknownNameError):
        GfsMPC(r, [3], formulation="implicit", mode="vm")  # type: ignore[arg-type]
    with pytest.raises(FtcError):
        GfsMPC(r, ["no_such_joint"], mode="vm")
    m = mpc("ipopt")
    ref = _reference(m)
    with pytest.raises(ShapeError):
        m.solve(np.zeros(6), np.zeros(7), ref)
    with pytest.raises(ShapeError):
        m.solve(r.home, np.zeros(7), np.zeros((N, 3)))
    with pytest.raises(FtcError):
        m.solve(r.home * np.nan, np.zeros(7), ref)
    with pytest.raises(MpcConfigError):
        m.solve(r.home, np.zeros(7), ref, fail_from=N)
    with pytest.raises(ShapeError):
        m.solve(r.home, np.zeros(7), ref, JointSelection.full(6))


def test_controller_short_episode() -> None:
    r = robot(ROBOT)
    joint = r.joint_names[FAILED[0]]
    ctl = MpcController(
        r,
        [joint],
        mode="hqp",
        solve_every=10,
        N=N,
        solver=FAST,
        rti=True,
        compile_mode="vm",
        dynamics=dynamics(ROBOT),
    )
    assert ctl.name == "mpc_gfs"
    x0 = hand_position(r, r.home)
    sched = FailureSchedule.single(r, [joint], 0.1, 0.3)
    res = run_episode(r, ctl, Regulation(x0), sched, 0.4, anticipated=[joint], progress=False)
    assert res.completed, res.halt
    assert ctl.n_solves == 20
    failed = res.failed[:, FAILED[0]]
    assert failed.any()
    assert np.all(res.tau_cmd[failed, FAILED[0]] == 0.0)
    assert np.max(res.error) < 0.01
