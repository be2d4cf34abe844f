"""Friction of a back-driven actuator at a failed joint, against closed forms and Pinocchio.

The arm is tests/data/arm3.xml: j1 turns about the vertical (no gravity torque, no coupling to
j2 and j3 at q = 0 with diagonal inertias), j2 and j3 about horizontal axes. A test controller
spins j1 up with a constant torque until it fails and holds j2, j3 with gravity compensation
and a stiff PD.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from ftc_opt.control.base import Controller
from ftc_opt.errors import SimulationError, UnknownJointError
from ftc_opt.model.robot import RobotModel, load_robot
from ftc_opt.model.selection import JointSelection
from ftc_opt.model.state import RobotState
from ftc_opt.sim.friction import (
    BACKDRIVE_TORQUE_FRACTION,
    FrictionSwitch,
    JointFriction,
    backdrive_friction,
)
from ftc_opt.simulation import (
    EpisodeResult,
    FailureEvent,
    FailureSchedule,
    hand_position,
    run_episode,
)
from ftc_opt.trajectories import Regulation, TaskReference

ARM = Path(__file__).parent / "data" / "arm3.xml"
TAU0 = 0.1  # N m spinning j1 up before its failure (slowly: the hand must stay within 0.1 m)


def arm() -> RobotModel:
    return RobotModel.from_mjcf(ARM, "tool")


class SpinAndHold(Controller):
    """j1: TAU0 before ``t_off`` and 0 after; j2, j3: g + diag(A)(k_p (q0 − q) − k_d q̇)."""

    name = "spin_and_hold"

    def __init__(self, robot: RobotModel, t_off: float, hold: tuple[int, ...] = (1, 2)) -> None:
        super().__init__(robot)
        self.t_off = t_off
        self.hold = list(hold)
        self.q0 = np.zeros(robot.nq)

    def reset(self, q0: np.ndarray) -> None:
        super().reset(q0)
        self.q0[:] = q0

    def compute(
        self, st: RobotState, ref: TaskReference, actuation: JointSelection, t: float
    ) -> np.ndarray:
        tau = np.zeros(self.k)
        h = self.hold
        tau[h] = st.g[h] + np.diagonal(st.A)[h] * (
            2500.0 * (self.q0[h] - st.q[h]) - 100.0 * st.qd[h]
        )
        if t < self.t_off - 1e-9:
            tau[0] = TAU0
        tau[list(actuation.failed)] = 0.0
        return tau


def spin_episode(
    friction: JointFriction | None, t_fail: float = 0.3, t_recover: float | None = None
) -> tuple[RobotModel, EpisodeResult]:
    r = arm()
    sched = FailureSchedule.single(r, "j1", t_fail, t_recover, friction=friction)
    ref = Regulation(hand_position(r, np.zeros(3)))
    res = run_episode(r, SpinAndHold(r, t_fail), ref, sched, 1.2, anticipated=())
    return r, res


def inertia_j1(r: RobotModel) -> float:
    return float(pin.crba(r.model, r.model.createData(), np.zeros(3))[0, 0])


def test_viscous_friction_at_the_failed_joint_decays_like_the_closed_form() -> None:
    extra = 0.5
    r, res = spin_episode(JointFriction(damping=extra))
    assert res.completed, res.halt
    c = float(r.damping[0]) + extra  # the plant's own damping and the actuator's
    inertia = inertia_j1(r)
    i0 = int(np.flatnonzero(res.t >= 0.3 - 1e-9)[0])
    w0 = res.qd[i0, 0]
    assert w0 > 0.15  # spun up
    t = res.t[i0:] - res.t[i0]
    expect = w0 * np.exp(-c * t / inertia)
    np.testing.assert_allclose(res.qd[i0:, 0], expect, rtol=1e-2, atol=2e-3 * w0)
    # without the actuator's friction the joint decays by the plant's damping alone
    _, free = spin_episode(None)
    np.testing.assert_allclose(
        free.qd[i0:, 0], w0 * np.exp(-float(r.damping[0]) * t / inertia), rtol=1e-2
    )


def test_coulomb_friction_slows_linearly_with_damping_then_sticks() -> None:
    F = 0.03
    r, res = spin_episode(JointFriction(frictionloss=F))
    assert res.completed, res.halt
    c, inertia = float(r.damping[0]), inertia_j1(r)
    i0 = int(np.flatnonzero(res.t >= 0.3 - 1e-9)[0])
    w0 = res.qd[i0, 0]
    t = res.t[i0:] - res.t[i0]
    # I ω̇ = −c ω − F while sliding: ω = (ω0 + F/c) e^{−ct/I} − F/c until t* = I/c ln(1 + cω0/F)
    t_stop = inertia / c * math.log(1.0 + c * w0 / F)
    assert 0.2 < t_stop < 0.8
    sliding = t < 0.8 * t_stop
    expect = (w0 + F / c) * np.exp(-c * t / inertia) - F / c
    np.testing.assert_allclose(res.qd[i0:, 0][sliding], expect[sliding], atol=0.01 * w0)
    # then it sticks: no reversal, and it stays where it stopped
    stuck = t > t_stop + 0.1
    assert np.all(np.abs(res.qd[i0:, 0][stuck]) < 1e-3)
    q_stuck = res.q[i0:, 0][stuck]
    assert q_stuck.max() - q_stuck.min() < 2e-4


def test_coulomb_friction_holds_a_joint_below_it_and_brakes_one_above_it() -> None:
    r = arm()
    data = r.model.createData()
    g2 = float(pin.computeGeneralizedGravity(r.model, data, np.zeros(3))[1])
    assert g2 == pytest.approx(-2.40345, rel=1e-4)  # holding torque: it falls towards q2 > 0

    def fall(F: float) -> EpisodeResult:
        ctrl = SpinAndHold(r, 0.0, hold=(0, 1, 2))  # held (j2 until it fails), no spin
        sched = FailureSchedule.single(r, "j2", 0.1, friction=JointFriction(frictionloss=F))
        ref = Regulation(hand_position(r, np.zeros(3)))
        return run_episode(r, ctrl, ref, sched, 0.5, anticipated=())

    held = fall(3.0)  # friction above the gravity torque: the joint sticks
    assert held.completed, held.halt
    # MuJoCo's friction loss is a soft constraint: a load below it creeps at a small constant
    # speed (here ~0.02 rad/s, against > 1 rad/s of the frictionless fall below)
    assert np.abs(held.qd[:, 1]).max() < 0.03
    assert np.abs(held.q[:, 1]).max() < 0.012
    slips = fall(1.5)  # below it: it falls, braked by exactly F
    i = int(np.flatnonzero(slips.t >= 0.1 - 1e-9)[0]) + 5
    tau = slips.tau_applied[i] - r.damping * slips.qd[i]
    tau[1] += 1.5 * -np.sign(slips.qd[i, 1])  # Coulomb friction opposes the motion
    qdd = pin.aba(r.model, data, slips.q[i], slips.qd[i], tau)
    qdd_sim = (slips.qd[i + 1] - slips.qd[i]) * 500.0
    assert slips.qd[i, 1] > 0.01  # falling
    assert qdd_sim[1] == pytest.approx(qdd[1], rel=0.03)
    # and the frictionless fall is faster
    qdd_free = pin.aba(r.model, data, slips.q[i], slips.qd[i], tau - np.array([0, tau[1], 0]))
    assert qdd_free[1] > qdd[1] + 5.0


def test_recovery_restores_the_healthy_plant() -> None:
    r, res = spin_episode(JointFriction(damping=0.5, frictionloss=0.005), 0.3, t_recover=0.5)
    assert res.completed, res.halt
    c0, inertia = float(r.damping[0]), inertia_j1(r)
    i1 = int(np.flatnonzero(res.t >= 0.6 - 1e-9)[0])
    w1 = res.qd[i1, 0]
    assert w1 > 0.02
    t = res.t[i1:] - res.t[i1]
    # after recovery (the controller keeps j1 at zero torque) only the plant's damping acts
    np.testing.assert_allclose(res.qd[i1:, 0], w1 * np.exp(-c0 * t / inertia), rtol=1e-2)
    # the switch writes healthy + extra, and healthy back
    m = r.mj_model.__copy__()
    sw = FrictionSwitch(m, 3)
    sw.set(np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.5, 0.0]))
    np.testing.assert_array_equal(m.dof_damping, r.damping + np.array([1.0, 0.0, 0.0]))
    np.testing.assert_array_equal(m.dof_frictionloss, [0.0, 0.5, 0.0])
    sw.set(np.zeros(3), np.zeros(3))
    np.testing.assert_array_equal(m.dof_damping, r.damping)
    np.testing.assert_array_equal(m.dof_frictionloss, np.zeros(3))


def test_zero_friction_is_bit_identical_to_none_and_the_robot_model_is_untouched() -> None:
    r, a = spin_episode(None, 0.3, 0.6)
    _, b = spin_episode(JointFriction(), 0.3, 0.6)
    for name in ("q", "qd", "tau_cmd", "tau_applied", "x"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    _, c = spin_episode(JointFriction(damping=1.0), 0.3, 0.6)
    assert not np.array_equal(a.qd, c.qd)
    assert np.all(r.mj_model.dof_frictionloss == 0.0)


def test_schedule_sums_friction_of_free_events_and_skips_locked_joints() -> None:
    r = arm()
    f1, f2 = JointFriction(0.2, 0.1), JointFriction(0.3, 0.4)
    sched = FailureSchedule(
        r,
        (
            FailureEvent("j1", 1.0, 3.0, friction=f1),
            FailureEvent("j1", 2.0, friction=f2),
            FailureEvent("j2", 1.0, friction=f2),
            FailureEvent("j2", 1.5, 2.5, mode="locked"),
        ),
    )
    assert sched.has_friction
    assert not FailureSchedule.single(r, "j1", 1.0).has_friction
    seg = sched.segment(sched.segment_index(0.5))
    assert not seg.damping.any() and not seg.frictionloss.any()
    seg = sched.segment(sched.segment_index(1.2))
    np.testing.assert_allclose(seg.damping, [0.2, 0.3, 0.0])
    seg = sched.segment(sched.segment_index(2.2))  # j1 twice; j2 braked
    np.testing.assert_allclose(seg.damping, [0.5, 0.0, 0.0])
    np.testing.assert_allclose(seg.frictionloss, [0.5, 0.0, 0.0])
    seg = sched.segment(sched.segment_index(3.5))
    np.testing.assert_allclose(seg.frictionloss, [0.4, 0.4, 0.0])
    rec = sched.friction_record()
    assert rec[0] == {"joints": ["j1"], "t_fail": 1.0, "t_recover": 3.0, **f1.to_dict()}
    assert len(rec) == 3


def test_bad_friction_is_refused_with_the_value() -> None:
    with pytest.raises(SimulationError, match=r"damping.*-0\.1"):
        JointFriction(damping=-0.1)
    with pytest.raises(SimulationError, match=r"frictionloss.*nan"):
        JointFriction(frictionloss=float("nan"))
    with pytest.raises(SimulationError, match="frictionloss must be a number"):
        JointFriction(frictionloss="1")  # type: ignore[arg-type]
    with pytest.raises(SimulationError, match=r"mode='free'.*'locked'"):
        FailureEvent("j1", 1.0, mode="locked", friction=JointFriction(1.0))
    with pytest.raises(SimulationError, match="JointFriction or None"):
        FailureEvent("j1", 1.0, friction=(1.0, 0.0))  # type: ignore[arg-type]


def test_backdrive_friction_scales_the_catalogue_torque_by_the_joint_limit() -> None:
    assert BACKDRIVE_TORQUE_FRACTION == pytest.approx(3.3 / 108)
    r = load_robot("humanoid_arm")
    f = backdrive_friction(r, "shoulder_roll")
    assert f.frictionloss == pytest.approx(147.0 * 3.3 / 108) and f.damping == 0.0
    half = backdrive_friction(r, 6, level=0.5, damping=0.2)
    assert half.frictionloss == pytest.approx(0.5 * 20.0 * 3.3 / 108) and half.damping == 0.2
    with pytest.raises(UnknownJointError):
        backdrive_friction(r, "elbow")
    with pytest.raises(SimulationError, match="level"):
        backdrive_friction(r, 0, level=-1.0)


# ---------------------------------------------------------------------- campaigns, experiments
def test_campaign_presets_draw_failed_joint_friction_and_nothing_else_moves() -> None:
    import dataclasses

    from ftc_opt.app.campaign.episode import build_schedule
    from ftc_opt.campaign.distribution import BACKDRIVE_DAMPING, PRESETS, Scenario
    from ftc_opt.campaign.sampling import sample_scenario

    r = load_robot("panda")
    std = PRESETS["standard"]
    assert std.backdrive_level == (0.0, 1.0) and std.backdrive_damping == BACKDRIVE_DAMPING
    bare = dataclasses.replace(std, backdrive_level=(0.0, 0.0), backdrive_damping=(0.0, 0.0))
    n_free = 0
    for i in range(40):
        s, b = sample_scenario(std, r, i), sample_scenario(bare, r, i)
        assert (s.q0, s.motion, s.plant, s.sensor) == (b.q0, b.motion, b.plant, b.sensor)
        sched = build_schedule(r, s)
        for f, g, ev in zip(s.failures, b.failures, sched.events, strict=True):
            assert (f.joint, f.mode, f.t_fail, f.t_recover, f.scale) == (
                g.joint,
                g.mode,
                g.t_fail,
                g.t_recover,
                g.scale,
            )
            assert g.damping == g.frictionloss == 0.0
            if f.mode == "free":
                n_free += 1
                cap = BACKDRIVE_TORQUE_FRACTION * r.tau_max[r.joint_index(f.joint)]
                assert 0.0 <= f.frictionloss <= cap and 0.0 <= f.damping <= 0.5
                assert ev.friction == JointFriction(f.damping, f.frictionloss)
            else:
                assert f.damping == f.frictionloss == 0.0 and ev.friction is None
        if not any(f.mode == "free" for f in s.failures):
            assert s.id == b.id  # no friction drawn: the scenario of before
        else:
            assert s.id != b.id
        assert "damping" not in b.to_dict()["failures"][0]
        back = Scenario.from_dict(s.to_dict())
        assert back == s and back.id == s.id
    assert n_free > 10


def test_experiment_results_name_the_plant_friction(tmp_path: Path) -> None:
    from ftc_opt.app.experiments import failed_joint_friction, friction_folder, plant_friction

    r = load_robot("humanoid_arm")
    assert friction_folder(tmp_path, 0.0) == tmp_path
    assert friction_folder(tmp_path, 1.0) == tmp_path / "backdrive_1"
    assert friction_folder(tmp_path, 0.5, 0.2) == tmp_path / "backdrive_0.5_d0.2"
    assert failed_joint_friction(r, 1, 0.0) is None
    fr = failed_joint_friction(r, 1, 1.0, 0.2)
    assert fr == JointFriction(0.2, 147.0 * BACKDRIVE_TORQUE_FRACTION)
    rec = plant_friction(r, FailureSchedule.single(r, 1, 6.0, 20.0, friction=fr))
    assert rec["joint_damping"] == [0.3, 0.3, 0.3, 0.3, 0.1, 0.1, 0.1]
    assert rec["joint_frictionloss"] == [0.0] * 7
    assert rec["failed_joint_friction"] == [
        {"joints": ["shoulder_roll"], "t_fail": 6.0, "t_recover": 20.0, **fr.to_dict()}
    ]
