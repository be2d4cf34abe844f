"""The physical-limit problem on the 3-joint arm of tests/data/arm3.xml, against Pinocchio's
inverse dynamics and a MuJoCo replay of the plan."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from ftc_opt.control.base import Controller
from ftc_opt.feasibility import COULOMB_SMOOTHING, LimitError, node_actuation, physical_limit
from ftc_opt.model.robot import RobotModel
from ftc_opt.model.selection import JointSelection
from ftc_opt.model.state import RobotState
from ftc_opt.sim.friction import JointFriction
from ftc_opt.simulation import FailureEvent, FailureSchedule, hand_position, run_episode
from ftc_opt.trajectories import Regulation, TaskReference

ARM = Path(__file__).parent / "data" / "arm3.xml"
DT = 0.02
N = 40  # 0.8 s


def arm() -> RobotModel:
    return RobotModel.from_mjcf(ARM, "tool")


def hold_reference(r: RobotModel) -> np.ndarray:
    return np.tile(hand_position(r, np.zeros(3)), (N + 1, 1))


class OpenLoop(Controller):
    """The plan's node torques, linear between nodes, zero on the failed joints."""

    def __init__(self, robot: RobotModel, t: np.ndarray, tau: np.ndarray) -> None:
        super().__init__(robot)
        self.t_nodes, self.tau_nodes = t, tau

    def compute(
        self, st: RobotState, ref: TaskReference, actuation: JointSelection, t: float
    ) -> np.ndarray:
        tau = np.array([np.interp(t, self.t_nodes, self.tau_nodes[:, j]) for j in range(self.k)])
        tau[list(actuation.failed)] = 0.0
        return tau


def elbow_held_by_friction(r: RobotModel) -> FailureSchedule:
    """The elbow (gravity torque 0.39 N m) fails at t = 0 with 1 N m of Coulomb friction: a free
    elbow without it cannot be survived (two joints left for a 3-D hand position)."""
    return FailureSchedule.single(r, "j3", 0.0, friction=JointFriction(0.2, 1.0))


def test_a_plan_obeys_the_dynamics_the_failure_and_the_limits() -> None:
    r = arm()
    sched = elbow_held_by_friction(r)
    res = physical_limit(r, np.zeros(3), np.zeros(3), hold_reference(r), sched, 0.0, DT)
    assert res.success and res.survivable, res.status
    assert res.watched == (2,)
    data = r.model.createData()
    D = r.damping + np.array([0.0, 0.0, 0.2])
    F = np.array([0.0, 0.0, 1.0])
    for i in range(N + 1):  # Γ = RNEA(q, q̇, q̈) + D q̇ + F tanh(q̇/v_s), zero at the free joint
        qd = res.qd[i]
        tau = pin.rnea(r.model, data, res.q[i], qd, res.qdd[i]) + D * qd
        tau += F * np.tanh(qd / COULOMB_SMOOTHING)
        np.testing.assert_allclose(res.tau[i, :2], tau[:2], atol=1e-6)
        assert abs(tau[2]) < 1e-6 and res.tau[i, 2] == 0.0
    assert np.all(np.abs(res.tau) <= r.tau_max + 1e-6)
    assert np.all((res.q >= r.q_min - 1e-8) & (res.q <= r.q_max + 1e-8))
    # Hermite step on q, trapezoid on q̇
    dq = res.q[1:] - res.q[:-1] - DT / 2 * (res.qd[1:] + res.qd[:-1])
    np.testing.assert_allclose(dq, -(DT**2) / 12 * (res.qdd[1:] - res.qdd[:-1]), atol=1e-7)
    np.testing.assert_allclose(
        res.qd[1:] - res.qd[:-1], DT / 2 * (res.qdd[1:] + res.qdd[:-1]), atol=1e-7
    )
    # the hand error it reports is the forward kinematics' (Pinocchio)
    x = np.array([hand_position(r, q) for q in res.q])
    np.testing.assert_allclose(res.error_m, np.linalg.norm(x - hold_reference(r), axis=1))
    assert res.max_error_m < 0.01  # the friction holds the elbow (it creeps)
    free = physical_limit(
        r,
        np.zeros(3),
        np.zeros(3),
        hold_reference(r),
        FailureSchedule.single(r, "j3", 0.0),
        0.0,
        DT,
    )
    assert not free.survivable and free.max_error_m > 0.1


def test_plan_replayed_in_mujoco_follows_it() -> None:
    r = arm()
    sched = elbow_held_by_friction(r)
    res = physical_limit(r, np.zeros(3), np.zeros(3), hold_reference(r), sched, 0.0, DT)
    ref = Regulation(hand_position(r, np.zeros(3)))
    rep = run_episode(r, OpenLoop(r, res.t, res.tau), ref, sched, 0.3, anticipated=())
    assert rep.completed, rep.halt
    q_plan = np.array([np.interp(rep.t, res.t, res.q[:, j]) for j in range(3)]).T
    assert np.abs(rep.q - q_plan).max() < 0.01  # rad, open loop over 0.3 s
    assert abs(rep.error.max() - res.error_m[res.t <= 0.3].max()) < 0.005


def test_a_falling_shoulder_is_not_survivable_unless_its_friction_holds_it() -> None:
    r = arm()
    ref = hold_reference(r)
    free = physical_limit(
        r, np.zeros(3), np.zeros(3), ref, FailureSchedule.single(r, "j2", 0.0), 0.0, DT
    )
    assert not free.survivable and free.max_error_m > 0.1  # link2 and link3 fall, 2.4 N m
    sched = FailureSchedule.single(r, "j2", 0.0, friction=JointFriction(frictionloss=3.0))
    held = physical_limit(r, np.zeros(3), np.zeros(3), ref, sched, 0.0, DT)
    assert held.survivable and held.max_error_m < 0.02  # Coulomb friction above the load
    assert held.settings["failed_frictionloss_max"] == [0.0, 3.0, 0.0]


def test_recovery_within_the_horizon_gives_the_joint_its_torque_back() -> None:
    r = arm()
    sched = FailureSchedule(
        r, (FailureEvent("j2", 0.0, 0.1), FailureEvent("j3", 0.3, mode="locked"))
    )
    act = node_actuation(r, sched, np.array([0.0, 0.1, 0.3]))
    np.testing.assert_array_equal(act.gain, [[1, 0, 1], [1, 1, 1], [1, 1, 0]])
    np.testing.assert_array_equal(act.locked[2], [False, False, True])
    res = physical_limit(r, np.zeros(3), np.zeros(3), hold_reference(r), sched, 0.0, DT)
    assert res.survivable  # 0.1 s free: the shoulder has not fallen far when it recovers
    assert np.all(res.tau[res.t < 0.1 - 1e-9, 1] == 0.0)
    assert np.abs(res.tau[res.t > 0.1 + 1e-9, 1]).max() > 1.0
    locked = res.t >= 0.3 + DT - 1e-9
    assert np.all(res.qd[locked, 2] == 0.0)


def test_bad_settings_are_refused() -> None:
    r = arm()
    sched = FailureSchedule.single(r, "j3", 0.0)
    with pytest.raises(LimitError, match="x_ref"):
        physical_limit(r, np.zeros(3), np.zeros(3), np.zeros((2, 3)), sched, 0.0)
    with pytest.raises(LimitError, match="dt"):
        physical_limit(r, np.zeros(3), np.zeros(3), hold_reference(r), sched, 0.0, -0.1)
    with pytest.raises(LimitError, match="frictionloss"):
        physical_limit(
            r, np.zeros(3), np.zeros(3), hold_reference(r), sched, 0.0, frictionloss=[0, -1, 0]
        )
