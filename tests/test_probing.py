"""Active fault probing: the HQP's torque demand against Pinocchio's forward dynamics, the
probe's schedule and its null-space authority against a least-norm solve, and a silent free
failure found by the probe on a short episode; the HQP's held model of a still free joint
against Pinocchio's forward dynamics."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import dynamics, gfs, random_states, robot

from ftc_opt.app.methods import make_controller
from ftc_opt.control.base import Controller
from ftc_opt.control.hqp import (
    HandTask,
    HeldJoints,
    HierarchicalQP,
    HqpSettings,
    HqpStatus,
    gfs_hqp,
)
from ftc_opt.detection import ActiveProbe, IsolationSettings, JointMode, ObservedController
from ftc_opt.detection.sensing import EncoderSensor, SensorModel
from ftc_opt.errors import DetectionConfigError, ShapeError
from ftc_opt.model.selection import JointSelection
from ftc_opt.model.state import RobotState
from ftc_opt.mpc import MpcController
from ftc_opt.simulation import FailureEvent, FailureSchedule, hand_position, run_episode
from ftc_opt.trajectories import Regulation

ROBOT = "panda"


def _hand_acceleration(r, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """ẍ of the hand under τ, from Pinocchio's ABA (independent of the HQP's algebra)."""
    d = r.model.createData()
    qdd = pin.aba(r.model, d, q, qd, tau)
    pin.forwardKinematics(r.model, d, q, qd, qdd)
    pin.updateFramePlacements(r.model, d)
    frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    return np.asarray(pin.getFrameClassicalAcceleration(r.model, d, r.ee_frame_id, frame).linear)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_torque_demand_is_met_without_moving_the_hand(sign: float) -> None:
    r = robot(ROBOT)
    st = RobotState(r)
    full = JointSelection.full(r.nq)
    plain = gfs_hqp(r, [3], gfs_index=gfs(ROBOT, (3,)))
    probed = gfs_hqp(r, [3], gfs_index=gfs(ROBOT, (3,)))
    n_met = 0
    for q, qd, xdd in random_states(ROBOT, 6, seed=3):
        qd = 0.2 * qd
        st.update(q, qd)
        base = plain.solve(st, xdd, full)
        assert base.found and base.demand_met is None
        for j in (0, 1, 2):
            p = sign * (abs(float(base.tau[j])) + 1.0)  # Γ_j ≥ p (p > 0) or ≤ p (p < 0)
            probed.set_torque_demand(j, p)
            res = probed.solve(st, xdd, full)
            assert res.found
            if not res.demand_met:
                continue  # solved again without it: the command is the plain one
            n_met += 1
            assert sign * (res.tau[j] - p) >= -1e-6
            # the hand's acceleration is the plain solution's, through MuJoCo-independent ABA
            x_base = _hand_acceleration(r, q, qd, base.tau)
            x_probe = _hand_acceleration(r, q, qd, res.tau)
            assert np.allclose(x_probe, x_base, atol=1e-5 * (1.0 + np.abs(x_base).max()))
    assert n_met >= 12


def test_torque_demand_on_a_failed_joint_is_ignored_and_cleared_by_reset() -> None:
    r = robot(ROBOT)
    st = RobotState(r)
    act = JointSelection(r.nq, (1,))
    plain = gfs_hqp(r, [1], gfs_index=gfs(ROBOT, (1,)))
    probed = gfs_hqp(r, [1], gfs_index=gfs(ROBOT, (1,)))
    q, qd, xdd = next(random_states(ROBOT, 1, seed=5))
    st.update(q, 0.1 * qd)
    probed.set_torque_demand(1, 5.0)
    res = probed.solve(st, xdd, act)
    assert res.demand_met is None
    assert np.array_equal(res.tau, plain.solve(st, xdd, act).tau)
    probed.set_torque_demand(2, 5.0)
    probed.reset(r.home)
    st.update(q, 0.1 * qd)
    assert probed.solve(st, xdd, JointSelection.full(r.nq)).demand_met is None


@pytest.mark.parametrize(
    ("joint", "torque"),
    [
        (True, 1.0),
        (7, 1.0),
        (-1, 1.0),
        (1.0, 1.0),
        (0, float("nan")),
        (0, None),
        (0, "1"),
        (0, True),
    ],
)
def test_torque_demand_is_validated(joint: object, torque: float) -> None:
    hqp = gfs_hqp(robot(ROBOT), [1], gfs_index=gfs(ROBOT, (1,)))
    with pytest.raises(ShapeError, match="demanded"):
        hqp.set_torque_demand(joint, torque)  # type: ignore[arg-type]


def test_probe_amplitude_and_authority() -> None:
    r = robot(ROBOT)
    s = IsolationSettings(active_probe=1.2)
    probe = ActiveProbe(r, s, 0.002)
    for j in range(r.nq):
        rest = s.threshold_floor + s.threshold_per_tau_max * r.tau_max[j]
        assert probe.amplitude[j] == pytest.approx(1.2 * rest / (1.0 - s.threshold_relative))
    st = RobotState(r)
    for q, qd, _ in random_states(ROBOT, 3, seed=2):
        st.update(q, qd)
        auth = probe.authority(st)
        for j in range(r.nq):
            # least-norm q̈ with J q̈ = 0 (the hand unmoved) and A_j q̈ = 1 N m
            M = np.vstack([st.J, st.A[j]])
            qdd = np.linalg.lstsq(M, np.array([0.0, 0.0, 0.0, 1.0]), rcond=None)[0]
            assert np.allclose(M @ qdd, [0, 0, 0, 1], atol=1e-9)
            assert 1.0 / auth[j] == pytest.approx(np.linalg.norm(qdd), rel=1e-6)


def test_probe_takes_unexcited_joints_in_turn_and_stops_at_a_detection() -> None:
    r = robot(ROBOT)
    s = IsolationSettings(
        active_probe=1.0, active_probe_period=0.008, active_probe_acceleration=1e9
    )
    probe = ActiveProbe(r, s, 0.002)
    assert probe.ticks == 4
    st = RobotState(r).update(r.home, np.zeros(r.nq))
    tau = np.zeros(r.nq)
    tau[1] = -2.0 * probe.amplitude[1]  # excited by its command: skipped
    tau[2] = -0.5 * probe.amplitude[2]  # a negative command: its probe starts negative
    seen = [probe.demand(True, tau, st) for _ in range(8)]
    p0, p2 = probe.amplitude[0], probe.amplitude[2]
    assert seen == [(0, p0), (0, p0), (0, -p0), (0, -p0), (2, -p2), (2, -p2), (2, p2), (2, p2)]
    assert probe.demand(False, tau, st) is None  # a joint detected: no probe
    assert probe.demand(True, tau, st) == (3, probe.amplitude[3])  # a new probe, next joint
    expensive = IsolationSettings(active_probe=1.0, active_probe_acceleration=1e-6)
    assert ActiveProbe(r, expensive, 0.002).demand(True, np.zeros(r.nq), st) is None


def test_probe_settings_are_validated() -> None:
    r = robot(ROBOT)
    with pytest.raises(DetectionConfigError, match="active_probe"):
        ActiveProbe(r, IsolationSettings(active_probe=0.0), 0.002)  # off
    with pytest.raises(DetectionConfigError, match="active_probe_period"):
        ActiveProbe(r, IsolationSettings(active_probe=1.0, active_probe_period=0.002), 0.002)
    with pytest.raises(DetectionConfigError, match="threshold_relative"):
        ActiveProbe(r, IsolationSettings(active_probe=1.0, threshold_relative=1.0), 0.002)
    osf = ObservedController(
        make_controller(r, "osf_damping", []), IsolationSettings(active_probe=1.0)
    )
    assert osf.probing is None  # no torque demands: not probed

    class Claims(Controller):  # says it takes demands, has no set_torque_demand
        @property
        def takes_torque_demand(self) -> bool:
            return True

        def compute(self, st: RobotState, ref: object, act: object, t: float) -> np.ndarray:
            return np.zeros(self.k)

    with pytest.raises(DetectionConfigError, match="set_torque_demand"):
        ObservedController(Claims(r), IsolationSettings(active_probe=1.0))
    hand_only = HierarchicalQP(r, [[HandTask()]])  # no level below the hand: nothing to demand
    assert not hand_only.takes_torque_demand
    assert ObservedController(hand_only, IsolationSettings(active_probe=1.0)).probing is None
    assert gfs_hqp(r, [1], gfs_index=gfs(ROBOT, (1,))).takes_torque_demand


@pytest.mark.parametrize(("mode", "probed"), [("hqp", True), ("alone", False)])
def test_mpc_is_probed_only_where_its_hqp_makes_the_command(mode: str, probed: bool) -> None:
    r = robot("humanoid_arm")
    mpc = MpcController(
        r, [r.joint_names[3]], mode=mode, N=4, solver="gn-hpipm",  # type: ignore[arg-type]
        compile_mode="vm", dynamics=dynamics("humanoid_arm"),
    )  # fmt: skip
    assert mpc.takes_torque_demand is probed
    ctl = ObservedController(mpc, IsolationSettings(active_probe=1.0))
    assert (ctl.probing is not None) is probed


def _silent_failure(active_probe: float) -> ObservedController:
    """The Panda's base joint (a vertical axis: no gravity torque) fails free while the hand
    holds still, so that its command stays far below the detection threshold."""
    r = robot(ROBOT)
    sensing = SensorModel()
    settings = IsolationSettings(active_probe=active_probe)
    hqp = gfs_hqp(r, [0], gfs_index=gfs(ROBOT, (0,)))
    ctl = ObservedController(hqp, settings, sensor=sensing)
    run_episode(
        r,
        ctl,
        Regulation(hand_position(r, r.home)),
        FailureSchedule(r, (FailureEvent("panda_joint1", 0.3, None, "free"),)),
        1.0,
        sensor=EncoderSensor(sensing),
        progress=False,
    )
    return ctl


def test_probe_finds_a_free_failure_its_command_never_excites() -> None:
    silent = _silent_failure(0.0)
    assert not silent.isolator.decisions  # never detected without the probe
    probed = _silent_failure(1.2)
    decisions = probed.isolator.decisions
    assert decisions and {d.joint for d in decisions} == {0}
    assert decisions[-1].mode is JointMode.FREE
    assert 0.3 < decisions[0].t < 1.0  # within the episode (it is never found without)


def test_held_free_joint_stays_still_within_its_friction_band() -> None:
    """A still free joint modelled held: q̈_j = 0 (the free model's q̈_j is not), and the torque
    its friction must then supply, A_j q̈ + h_j with Pinocchio's A and b + g, within ±f; the
    band holds at the hand level too, so the hand task is met no better than with the free
    model."""
    r = robot(ROBOT)
    f = 0.5
    index = gfs(ROBOT, (2,))
    free = gfs_hqp(r, [2], gfs_index=index)
    hqp = gfs_hqp(r, [2], HqpSettings(held_speed=0.05, held_friction=f), gfs_index=index)
    act = JointSelection(r.nq, (2,))
    st = RobotState(r)
    n_held = 0
    for q, qd, xdd in random_states(ROBOT, 8, seed=11):
        qd = 0.1 * qd
        qd[2] = 0.01  # still: held
        st.update(q, qd)
        base = free.solve(st, 0.2 * xdd, act)
        res = hqp.solve(st, 0.2 * xdd, act)
        assert res.found and base.found and res.tau[2] == 0.0
        if abs(res.qdd[2]) > 1e-7:
            continue  # the held model failed at this state: solved with the free one
        n_held += 1
        assert abs(base.qdd[2]) > 1e-6  # the free model lets it swing
        friction = float(st.A[2] @ res.qdd + st.h[2])
        assert abs(friction) <= f + 1e-6
        assert res.levels[0].residual >= base.levels[0].residual - 1e-6  # solver tolerance
    assert n_held >= 4
    st.update(q, np.where(np.arange(r.nq) == 2, 0.2, qd))  # moving: free again
    res = hqp.solve(st, np.zeros(3), act)
    assert res.found
    assert float(st.A[2] @ res.qdd + st.h[2]) == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("held_speed", [0.0, 0.05])
def test_torque_demand_after_a_failed_joint_and_held_rows(held_speed: float) -> None:
    """The demand's torque row is the joint's own when a failed joint comes before it in the
    rows, with or without a held joint's band rows after them."""
    r = robot(ROBOT)
    settings = HqpSettings(held_speed=held_speed, held_friction=0.5)
    plain = gfs_hqp(r, [0], settings, gfs_index=gfs(ROBOT, (0,)))
    probed = gfs_hqp(r, [0], settings, gfs_index=gfs(ROBOT, (0,)))
    act = JointSelection(r.nq, (0,))
    st = RobotState(r)
    n_met = 0
    for q, qd, xdd in random_states(ROBOT, 6, seed=7):
        qd = 0.1 * qd
        qd[0] = 0.01
        st.update(q, qd)
        base = plain.solve(st, 0.2 * xdd, act)
        for j in (2, 5):
            p = abs(float(base.tau[j])) + 1.0
            probed.set_torque_demand(j, p)
            res = probed.solve(st, 0.2 * xdd, act)
            assert res.found
            if not res.demand_met:
                continue  # solved without it
            n_met += 1
            assert res.tau[j] >= p - 1e-6 and res.tau[0] == 0.0
    assert n_met >= 6


def test_held_joints_model_and_validation() -> None:
    r = robot(ROBOT)
    st = RobotState(r).update(r.home, np.array([0.0, 0.01, 0.3, 0.0, 0.0, 0.0, 0.0]))
    act = JointSelection(r.nq, (1, 2, 4)).with_modes(locked=(4,))
    held = HeldJoints(0.05, 0.5)
    model, joints = held.model(act, st)
    assert joints == (1,) and model.locked == (1, 4) and model.failed == act.failed
    assert held.model(act, st)[0] is model  # cached
    assert HeldJoints().model(act, st) == (act, ())  # off
    rows = (np.zeros((1, r.nq)), np.zeros(1), np.zeros(1))
    held.band_rows(st, (1,), rows)
    assert np.array_equal(rows[0][0], st.A[1])
    assert rows[1][0] == pytest.approx(-0.5 - st.h[1]) and rows[2][0] == pytest.approx(
        0.5 - st.h[1]
    )
    for bad in ((-1.0, 0.5), (0.05, float("inf")), (True, 0.5)):
        with pytest.raises(ShapeError, match="held"):
            HeldJoints(*bad)  # type: ignore[arg-type]


@pytest.mark.parametrize("budget", [800, 30])
def test_tick_iterations_count_every_solve(monkeypatch: pytest.MonkeyPatch, budget: int) -> None:
    """``HqpResult.iterations`` against the solver's own count of every solve of the tick,
    kept or not: relaxations, the demand's retry and, with a small budget, the held model's
    failed attempt, the free one after it and the task fallback."""
    from ftc_opt.qp import backends

    solves: list[int] = []
    original = backends.ProxsuiteBackend.solve

    def counted(self: backends.ProxsuiteBackend, *args: object, **kw: object) -> object:
        sol = original(self, *args, **kw)  # type: ignore[arg-type]
        solves.append(sol.iterations)
        return sol

    monkeypatch.setattr(backends.ProxsuiteBackend, "solve", counted)
    r = robot(ROBOT)
    settings = HqpSettings(held_speed=0.05, held_friction=0.5, iteration_budget=budget)
    hqp = gfs_hqp(r, [2], settings, gfs_index=gfs(ROBOT, (2,)))
    act = JointSelection(r.nq, (2,))
    st = RobotState(r)
    discarded = 0
    seen: set[HqpStatus] = set()
    for i, (q, qd, xdd) in enumerate(random_states(ROBOT, 8, seed=11)):
        qd = 0.1 * qd
        qd[2] = 0.01
        st.update(q, qd)
        if i % 2:
            hqp.set_torque_demand(5, 10.0)  # beyond reach: retried without it
        else:
            hqp.set_torque_demand(None)
        solves.clear()
        res = hqp.solve(st, 0.2 * xdd, act)
        assert res.iterations == sum(solves)
        discarded += res.iterations > sum(lv.iterations for lv in res.levels)
        seen.add(res.status)
    assert discarded >= 1  # the case the levels alone would miss
    if budget == 30:
        assert HqpStatus.TASK_FALLBACK in seen
