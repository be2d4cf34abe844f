"""Episodes: failure schedules, torque cut-off and brakes in MuJoCo, halting, metrics, logs."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import gfs, robot

from ftc_opt.control.base import Controller
from ftc_opt.errors import (
    FtcError,
    ModelError,
    NonFiniteError,
    RenderError,
    SelectionError,
    SimulationError,
    UnknownJointError,
    UnknownNameError,
)
from ftc_opt.model.robot import RobotModel
from ftc_opt.model.selection import JointSelection
from ftc_opt.model.state import RobotState
from ftc_opt.simulation import (
    EpisodeResult,
    FailureEvent,
    FailureSchedule,
    hand_position,
    render_episode,
    run_episode,
)
from ftc_opt.trajectories import Regulation, TaskReference

TC = 1.0 / 500.0  # control period (s)


class JointPD(Controller):
    """Gravity compensation plus joint PD around q₀, zero on the failed joints (the contract).

    τ = diag(A) (k_p (q₀ − q) − k_d q̇) + g: gains scaled by each joint's inertia (1/s², 1/s) so
    that the light wrist joints stay stable at 500 Hz.

    ``extra`` (N m, k-vector or callable of t) is added on every joint before zeroing;
    ``obey=False`` skips the zeroing, to check that the simulator cuts the torque itself.
    """

    name = "joint_pd"

    def __init__(
        self, robot: RobotModel, kp: float = 400.0, kd: float = 40.0, extra=None, obey=True
    ) -> None:
        super().__init__(robot)
        self.kp, self.kd = kp, kd
        self.q_ref = robot.home.copy()
        self.extra = extra
        self.obey = obey

    def reset(self, q0: np.ndarray) -> None:
        super().reset(q0)
        self.q_ref[:] = q0

    def compute(
        self, st: RobotState, ref: TaskReference, actuation: JointSelection, t: float
    ) -> np.ndarray:
        tau = self.tau
        np.subtract(self.q_ref, st.q, out=tau)
        tau *= self.kp
        tau -= self.kd * st.qd
        tau *= np.diagonal(st.A)
        tau += st.g
        if self.extra is not None:
            tau += self.extra(t) if callable(self.extra) else self.extra
        if self.obey:
            tau[list(actuation.failed)] = 0.0
        return tau


class NaNAfter(JointPD):
    def __init__(self, robot: RobotModel, t_bad: float) -> None:
        super().__init__(robot)
        self.t_bad = t_bad

    def compute(self, st, ref, actuation, t):
        tau = super().compute(st, ref, actuation, t)
        if t >= self.t_bad - 1e-9:
            tau[0] = np.nan
        return tau


class RaisesAfter(JointPD):
    def __init__(self, robot: RobotModel, t_bad: float) -> None:
        super().__init__(robot)
        self.t_bad = t_bad

    def compute(self, st, ref, actuation, t):
        if t >= self.t_bad - 1e-9:
            raise NonFiniteError("solver diverged")
        return super().compute(st, ref, actuation, t)


def humanoid_q0() -> tuple[RobotModel, np.ndarray]:
    """The humanoid arm with the shoulder abducted (shoulder_roll 0.4 rad), elbow bent."""
    r = robot("humanoid_arm")
    q0 = np.zeros(r.nq)
    q0[r.joint_index("shoulder_pitch")] = -0.2
    q0[r.joint_index("shoulder_roll")] = 0.4
    q0[r.joint_index("elbow_pitch")] = -1.2
    return r, q0


def regulate(r: RobotModel, q0: np.ndarray) -> Regulation:
    return Regulation(hand_position(r, q0))


# ---------------------------------------------------------------------- schedules
def test_schedule_returns_cached_selections_and_bounds() -> None:
    r = robot("panda")
    sched = FailureSchedule(
        r,
        (
            FailureEvent("panda_joint2", 1.0, 3.0),
            FailureEvent([3, "panda_joint6"], 2.0, 4.0, mode="locked"),
        ),
    )
    assert sched.failed_at(0.5).failed == ()
    assert sched.failed_at(1.0).failed == (1,)
    assert sched.failed_at(1.5) is sched.failed_at(1.9)  # same object between changes
    assert sched.failed_at(2.5).failed == (1, 3, 5)
    assert sched.locked_at(2.5) == (3, 5)
    assert sched.failed_at(3.0).failed == (3, 5)
    assert sched.failed_at(4.0).failed == ()
    assert sched.locked_at(4.0) == ()
    assert sched.failing_joints == (1, 3, 5)
    assert sched.phase_bounds() == (1.0, 4.0)
    assert FailureSchedule.single(r, 1, 0.5).phase_bounds() == (0.5, None)
    assert FailureSchedule.none(r).phase_bounds() == (None, None)
    assert sched.failed_at(0.999999999999).failed == (1,)  # within 1 ns of the event


def test_schedule_rejects_bad_input() -> None:
    r = robot("panda")
    with pytest.raises(UnknownJointError, match="panda_joint1"):
        FailureSchedule.single(r, "elbow", 1.0)
    with pytest.raises(UnknownJointError):
        FailureSchedule.single(r, 7, 1.0)
    with pytest.raises(SimulationError, match="t_recover"):
        FailureEvent("panda_joint2", 1.0, 1.0)
    with pytest.raises(SimulationError):
        FailureEvent("panda_joint2", 2.0, 1.0)
    with pytest.raises(UnknownNameError, match="free, locked") as err:
        FailureEvent("panda_joint2", 1.0, mode="broken")
    assert isinstance(err.value, FtcError)
    everything = [FailureEvent(list(range(4)), 1.0, 3.0), FailureEvent([4, 5, 6], 2.0)]
    with pytest.raises(SelectionError, match="every joint"):
        FailureSchedule(r, tuple(everything))
    # the same joints at disjoint times are fine
    FailureSchedule(r, (FailureEvent(list(range(4)), 1.0, 2.0), FailureEvent([4, 5, 6], 2.0)))


def test_episode_settings_are_validated() -> None:
    r = robot("panda")
    c = JointPD(r)
    traj = regulate(r, r.home)
    with pytest.raises(SimulationError, match="physics_dt"):
        run_episode(r, c, traj, None, 0.1, physics_dt=0.002)
    with pytest.raises(SimulationError, match="whole number"):
        run_episode(r, c, traj, None, 0.1, physics_dt=0.0007)
    with pytest.raises(SimulationError, match="duration"):
        run_episode(r, c, traj, None, 0.0)
    with pytest.raises(ModelError, match="equality"):
        run_episode(
            r,
            c,
            traj,
            FailureSchedule.single(r, 1, 0.0, mode="locked"),
            0.01,
            lock_method="equality",
        )


# ---------------------------------------------------------------------- torque cut-off
def test_failed_joint_gets_no_torque_until_recovery() -> None:
    r, q0 = humanoid_q0()
    j = r.joint_index("elbow_pitch")
    c = JointPD(r, extra=np.full(r.nq, 2.0), obey=False)  # commands torque on the failed joint
    sched = FailureSchedule.single(r, "elbow_pitch", 0.1, 0.2)
    res = run_episode(r, c, regulate(r, q0), sched, 0.3, q0=q0, gfs_index=gfs(r.name, (j,)))
    assert res.completed, res.halt
    during = res.failed[:, j]
    assert during.sum() == 50 and np.all(res.t[during] >= 0.1 - 1e-12)
    assert np.all(np.abs(res.tau_cmd[during, j]) > 0.5)  # the controller kept commanding...
    assert np.all(res.tau_applied[during, j] == 0.0)  # ...and MuJoCo's actuator applied exactly 0
    assert np.all(res.tau_applied[~during][:, j] != 0.0)  # torque again after recovery
    clipped = np.clip(res.tau_cmd, -r.tau_max, r.tau_max)
    np.testing.assert_allclose(res.tau_applied[~during], clipped[~during], rtol=0, atol=1e-12)
    ph = res.metrics()["phases"]
    assert ph["failure"]["failed_joint_max_abs_torque"] > 0.5  # commanded, not applied
    assert ph["pre"]["failed_joint_max_abs_torque"] is None
    # the logged GFS is that of the anticipated joint at (q, q̇, ẍ*)
    ev = gfs(r.name, (j,)).evaluate(res.q[7], res.qd[7], res.xdd_star[7])
    assert res.gfs[7] == pytest.approx(ev.value, rel=1e-12)
    assert res.anticipated == ("elbow_pitch",)


def test_free_swinging_shoulder_roll_is_a_pendulum() -> None:
    r, q0 = humanoid_q0()
    j = r.joint_index("shoulder_roll")
    c = JointPD(r)
    sched = FailureSchedule.single(r, "shoulder_roll", 0.1)
    res = run_episode(r, c, regulate(r, q0), sched, 0.2, q0=q0, anticipated=())
    assert res.completed, res.halt
    i = int(np.flatnonzero(res.failed[:, j])[0])
    assert res.t[i] == pytest.approx(0.1)
    assert np.abs(res.qd[i]).max() < 1e-9  # at rest (exact gravity compensation) until then
    # Pinocchio's ABA with the torques MuJoCo applied (zero at the failed joint) and damping
    data = r.model.createData()
    tau = res.tau_applied[i] - r.damping * res.qd[i]
    assert res.tau_applied[i, j] == 0.0
    qdd = pin.aba(r.model, data, res.q[i], res.qd[i], tau)
    qdd_sim = (res.qd[i + 1] - res.qd[i]) / TC
    assert abs(qdd[j]) > 5.0  # a real swing, not numerical noise
    np.testing.assert_allclose(qdd_sim, qdd, rtol=1e-2, atol=1e-2 * abs(qdd[j]))
    # it falls towards hanging (shoulder roll back to 0) and keeps accelerating like a pendulum
    assert qdd[j] < 0 and np.all(np.diff(res.q[i:, j]) < 0)
    assert res.q[-1, j] < q0[j] - 0.01


# ---------------------------------------------------------------------- braking
def test_locked_joint_stays_still_while_locked() -> None:
    r, q0 = humanoid_q0()
    j = r.joint_index("shoulder_roll")
    wiggle = np.zeros(r.nq)

    def extra(t: float) -> np.ndarray:
        wiggle[:] = 8.0 * math.sin(30.0 * t)
        return wiggle

    c = JointPD(r, extra=extra)
    sched = FailureSchedule.single(r, "shoulder_roll", 0.1, 0.3, mode="locked")
    res = run_episode(r, c, regulate(r, q0), sched, 0.4, q0=q0, anticipated=())
    assert res.completed, res.halt
    rows = np.flatnonzero(res.locked[:, j])
    assert len(rows) == 100 and np.all(res.failed[rows, j])
    held = rows[1:]  # the first locked tick shows the state at the brake's engagement
    assert np.abs(res.qd[held, j]).max() < 1e-9
    assert np.ptp(res.q[held, j]) < 1e-12
    assert np.all(res.tau_applied[rows, j] == 0.0)
    assert np.abs(res.qd[held][:, [0, 3]]).max() > 0.05  # the other joints did move
    after = np.flatnonzero(res.t >= 0.3 - 1e-9)
    assert np.abs(res.qd[after, j]).max() > 1e-3  # released: it moves again


ARM3 = """<mujoco model="arm3">
  <compiler angle="radian"/>
  <worldbody>
    <body name="l1" pos="0 0 0.5">
      <joint name="j1" axis="0 0 1" range="-2 2" actuatorfrcrange="-50 50" damping="0.1"
             armature="0.05"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.04" mass="2"/>
      <body name="l2" pos="0.3 0 0">
        <joint name="j2" axis="0 1 0" range="-2 2" actuatorfrcrange="-50 50" damping="0.1"
               armature="0.05"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.035" mass="1.5"/>
        <body name="l3" pos="0.3 0 0">
          <joint name="j3" axis="0 1 0" range="-2 2" actuatorfrcrange="-30 30" damping="0.1"
                 armature="0.03"/>
          <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.03" mass="1"/>
          <site name="tip" pos="0.2 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
  <equality>
    <joint joint1="j1" active="false" solref="0.002 1"/>
    <joint joint1="j2" active="false" solref="0.002 1"/>
    <joint joint1="j3" active="false" solref="0.002 1"/>
  </equality>
</mujoco>
"""


def test_equality_lock_agrees_with_exact_lock(tmp_path: Path) -> None:
    path = tmp_path / "arm3.xml"
    path.write_text(ARM3)
    r = RobotModel.from_mjcf(path, "tip").with_home([0.3, -0.4, 0.6])
    c = JointPD(r, extra=lambda t: np.full(3, 5.0 * math.sin(20.0 * t)))
    sched = FailureSchedule.single(r, "j2", 0.1, 0.4, mode="locked")
    runs = {
        lm: run_episode(r, c, regulate(r, r.home), sched, 0.6, anticipated=(), lock_method=lm)
        for lm in ("exact", "equality")
    }
    ex, eq = runs["exact"], runs["equality"]
    assert ex.completed and eq.completed
    held = np.flatnonzero(ex.locked[:, 1])[1:]
    assert np.ptp(ex.q[held, 1]) < 1e-12
    assert np.ptp(eq.q[held, 1]) < 1e-3  # MuJoCo's equality is soft (solref 2 ms)
    assert np.abs(eq.qd[held[10:], 1]).max() < 2e-3  # ...and settles within ~20 ms
    assert np.abs(ex.q - eq.q).max() < 1e-3  # both brakes give the same motion
    assert np.abs(ex.q - ex.q[0]).max() > 1e-2  # and there was motion to brake against
    # the logged brake torque: MuJoCo's equality constraint force, once settled, is the exact
    # brake's λ; nothing on the other joints or while released
    lam, lam_eq = ex.brake_torque[held[10:], 1], eq.brake_torque[held[10:], 1]
    assert np.abs(lam).min() > 3.0  # a real load
    np.testing.assert_allclose(lam_eq, lam, atol=0.01 * np.abs(lam).max())
    for res in (ex, eq):
        assert res.brake_torque is not None
        assert np.all(res.brake_torque[:, [0, 2]] == 0.0)
        assert np.all(res.brake_torque[~res.locked[:, 1], 1] == 0.0)


def test_brake_torque_is_the_mean_over_the_control_period(monkeypatch) -> None:
    """Four physics steps per period: each logged row is the mean of the brake's λ over its
    period's four steps (recorded at every step), the stopping impulse included."""
    from ftc_opt.sim import brakes

    r, q0 = humanoid_q0()
    steps: list[np.ndarray] = []
    before_step2 = brakes._ExactBrake.before_step2

    def record(self):  # type: ignore[no-untyped-def]
        before_step2(self)  # every physics step: λ on the locked joints, 0 elsewhere
        out = np.zeros(r.nq)
        brakes._ExactBrake.torque(self, out)
        steps.append(out)

    monkeypatch.setattr(brakes._ExactBrake, "before_step2", record)
    c = JointPD(r, extra=lambda t: np.full(r.nq, 8.0 * math.sin(30.0 * t)))
    sched = FailureSchedule.single(r, "shoulder_roll", 0.1005, 0.2, mode="locked")
    res = run_episode(r, c, regulate(r, q0), sched, 0.3, q0=q0, anticipated=(), physics_dt=0.0005)
    assert res.completed and res.brake_torque is not None
    per_step = np.array(steps).reshape(res.n_ticks, 4, r.nq)
    np.testing.assert_allclose(res.brake_torque, per_step.mean(axis=1), rtol=0, atol=1e-12)
    j = r.joint_index("shoulder_roll")
    engage = np.flatnonzero(res.t <= 0.1005)[-1]  # the period the brake engaged in
    assert abs(res.brake_torque[engage, j]) > 3 * abs(res.brake_torque[engage + 5, j])


# ---------------------------------------------------------------------- halting rule
class SeesGc(JointPD):
    """Records whether Python's cyclic garbage collector is on at each tick."""

    def __init__(self, robot: RobotModel) -> None:
        super().__init__(robot)
        self.gc_on: list[bool] = []

    def compute(self, st, ref, actuation, t):
        import gc

        self.gc_on.append(gc.isenabled())
        return super().compute(st, ref, actuation, t)


def test_garbage_collector_is_paused_in_the_loop_and_restored() -> None:
    import gc

    r, q0 = humanoid_q0()
    assert gc.isenabled()
    ctl = SeesGc(r)
    run_episode(r, ctl, regulate(r, q0), None, 0.02, q0=q0)
    assert ctl.gc_on and not any(ctl.gc_on) and gc.isenabled()
    ctl = SeesGc(r)
    run_episode(r, ctl, regulate(r, q0), None, 0.02, q0=q0, pause_gc=False)
    assert all(ctl.gc_on) and gc.isenabled()
    gc.disable()
    try:  # a caller that had it off keeps it off
        run_episode(r, SeesGc(r), regulate(r, q0), None, 0.02, q0=q0)
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_halt_tracking_error() -> None:
    r = robot("panda")
    far = Regulation(hand_position(r, r.home) + np.array([0.2, 0.0, 0.0]))
    res = run_episode(r, JointPD(r), far, None, 0.1)
    assert not res.completed
    assert res.halt == {"t": 0.0, "cause": "tracking_error"}
    assert res.n_ticks == 0
    assert all(v is None for v in res.metrics()["phases"].values())


def test_halt_failed_joint_speed() -> None:
    # panda joint 7 turns the hand about the axis through the TCP: spinning it does not move the
    # hand, so the failed joint's speed is the only rule that can trip.
    r = robot("panda")
    sched = FailureSchedule.single(r, "panda_joint7", 0.3)

    class FreeWrist(JointPD):  # no PD on joint 7, so the spin builds up
        def compute(self, st, ref, actuation, t):
            tau = super().compute(st, ref, actuation, t)
            tau[6] = 0.0 if 6 in actuation.failed else 2.0
            return tau

    res = run_episode(r, FreeWrist(r), regulate(r, r.home), sched, 0.5, anticipated=())
    assert res.halt is not None and res.halt["cause"] == "failed_joint_speed", res.halt
    assert res.halt["t"] == pytest.approx(0.3)
    assert abs(res.qd[-1, 6]) > 3.0 - 0.2


def test_halt_joint_limit() -> None:
    """A joint pushed past its limit (limit springs removed from the plant) halts once it is
    more than 0.05 rad past; the excursions before that count as violations."""
    import copy

    r = robot("panda")

    class PushWrist(JointPD):
        def compute(self, st, ref, actuation, t):
            tau = super().compute(st, ref, actuation, t)
            tau[6] = 5.0
            return tau

    plant = copy.copy(r.mj_model)
    plant.jnt_limited[6] = 0
    q0 = r.home.copy()
    q0[6] = r.q_max[6] - 0.01
    res = run_episode(r, PushWrist(r), regulate(r, q0), None, 0.5, q0=q0, plant=plant)
    assert res.halt is not None and res.halt["cause"] == "joint_limit", res.halt
    assert 0.0 < res.halt["t"] < 0.5
    lv = res.metrics()["phases"]["pre"]["limit_violations"]["joint"]
    assert lv["count"] > 0 and 0.0 < lv["worst_excess_rad"] <= 0.05


def test_halt_non_finite_command() -> None:
    r = robot("panda")
    res = run_episode(r, NaNAfter(r, 0.05), regulate(r, r.home), None, 0.2)
    assert res.halt == {"t": pytest.approx(0.05), "cause": "non_finite"}
    assert res.n_ticks == 25  # the NaN tick is not logged: its command never ran
    assert np.isfinite(res.tau_cmd).all()


def test_halt_controller_error() -> None:
    r = robot("panda")
    res = run_episode(r, RaisesAfter(r, 0.04), regulate(r, r.home), None, 0.2)
    assert res.halt is not None
    assert res.halt["cause"] == "controller_error"
    assert res.halt["exception"]["message"] == "solver diverged"
    assert res.halt["t"] == pytest.approx(0.04)


# ---------------------------------------------------------------------- metrics and files
def synthetic() -> EpisodeResult:
    """10 ticks of 0.1 s, two joints; joint 1 failed at t = 0.3 .. 0.5, recovered from 0.6."""
    n, k = 10, 2
    t = np.arange(n) * 0.1
    x = np.zeros((n, 3))
    x_d = np.zeros((n, 3))
    x_d[:, 0] = [0.001, 0.002, 0.002, 0.003, 0.004, 0.0, 0.001, 0.001, 0.002, 0.002]
    failed = np.zeros((n, k), dtype=bool)
    failed[3:6, 1] = True
    qd = np.zeros((n, k))
    qd[:, 1] = [5, 5, 5, 0.5, -1.5, 1.0, 9, 9, 9, 9]
    qd[:, 0] = 7.0  # never failed: must not count
    tau = np.zeros((n, k))
    tau[:, 0] = [0, 0, 12.0, 0, 0, 0, 0, 0, 0, 11.0]  # limit 10: excess 2 (pre), 1 (post)
    tau[4, 1] = -0.25
    q = np.zeros((n, k))
    q[8, 0] = 1.3  # limit 1: excess 0.3 (post)
    gfs = np.arange(n, dtype=float)
    return EpisodeResult(
        t=t,
        q=q,
        qd=qd,
        tau_cmd=tau,
        tau_applied=np.where(failed, 0.0, tau),
        x=x,
        x_d=x_d,
        xdd_star=np.zeros((n, 3)),
        gfs=gfs,
        failed=failed,
        locked=np.zeros((n, k), dtype=bool),
        tick_us=np.array([1, 2, 3, 4, 5, 6, 7, 8, 9, 100], dtype=float),
        completed=True,
        halt=None,
        robot_name="toy",
        joint_names=("a", "b"),
        q_min=np.array([-1.0, -1.0]),
        q_max=np.array([1.0, 1.0]),
        tau_max=np.array([10.0, 10.0]),
        phase_bounds=(0.3, 0.6),
        anticipated=("b",),
        control_rate=10.0,
        physics_dt=0.001,
        duration=1.0,
    )


def test_phase_metrics_equal_hand_computation() -> None:
    met = synthetic().metrics()
    pre, fail, post = (met["phases"][p] for p in ("pre", "failure", "post"))
    assert pre["rms_error_mm"] == pytest.approx(math.sqrt((1 + 4 + 4) / 3))
    assert pre["max_error_mm"] == pytest.approx(2.0)
    assert fail["rms_error_mm"] == pytest.approx(math.sqrt((9 + 16 + 0) / 3))
    assert post["max_error_mm"] == pytest.approx(2.0)
    assert (pre["gfs_mean"], pre["gfs_max"]) == (1.0, 2.0)
    assert (fail["gfs_mean"], fail["gfs_max"]) == (4.0, 5.0)
    assert (post["gfs_mean"], post["gfs_max"]) == (7.5, 9.0)
    assert pre["failed_joint_max_speed"] is None and post["failed_joint_max_speed"] is None
    assert fail["failed_joint_max_speed"] == 1.5
    assert fail["failed_joint_max_abs_torque"] == 0.25
    assert pre["limit_violations"] == {
        "torque": {"count": 1, "worst_excess": pytest.approx(2.0)},
        "joint": {"count": 0, "worst_excess_rad": 0.0},
    }
    assert fail["limit_violations"]["torque"]["count"] == 0
    assert post["limit_violations"] == {
        "torque": {"count": 1, "worst_excess": pytest.approx(1.0)},
        "joint": {"count": 1, "worst_excess_rad": pytest.approx(0.3)},
    }
    assert met["tick_us"]["median"] == 5.5
    assert met["tick_us"]["p99"] == pytest.approx(9 + 0.91 * 91)


def test_phase_that_never_ran_is_null() -> None:
    res = synthetic()
    res.phase_bounds = (0.3, None)
    assert res.metrics()["phases"]["post"] is None
    res.phase_bounds = (None, None)
    ph = res.metrics()["phases"]
    assert ph["failure"] is None and ph["post"] is None
    assert ph["pre"]["failed_joint_max_speed"] == 1.5  # the mask, not the phase, says "failed"


def test_to_json_layout() -> None:
    doc = synthetic().to_json("fast_motion", "toy", "osf_gfs")
    assert list(doc) == [
        "experiment",
        "robot",
        "method",
        "completed",
        "halt",
        "phases",
        "tick_us",
        "machine",
    ]
    assert (doc["experiment"], doc["robot"], doc["method"]) == ("fast_motion", "toy", "osf_gfs")
    assert set(doc["phases"]) == {"pre", "failure", "post"}
    for ph in doc["phases"].values():
        assert set(ph) == {
            "rms_error_mm",
            "max_error_mm",
            "gfs_mean",
            "gfs_max",
            "failed_joint_max_speed",
            "failed_joint_max_abs_torque",
            "limit_violations",
        }
        assert set(ph["limit_violations"]) == {"torque", "joint"}
        assert set(ph["limit_violations"]["torque"]) == {"count", "worst_excess"}
        assert set(ph["limit_violations"]["joint"]) == {"count", "worst_excess_rad"}
    assert set(doc["tick_us"]) == {"median", "p99", "max", "cpu_max"}
    assert isinstance(doc["machine"], str) and "cores" in doc["machine"]
    json.dumps(doc, allow_nan=False)


def test_log_round_trip(tmp_path: Path) -> None:
    r = robot("panda")
    sched = FailureSchedule.single(r, "panda_joint2", 0.02, 0.04)
    res = run_episode(
        r,
        JointPD(r),
        regulate(r, r.home),
        sched,
        0.06,
        gfs_index=gfs(r.name, (1,)),
        log_path=tmp_path / "ep",
    )
    back = EpisodeResult.load_log(tmp_path / "ep.npz")
    for name in ("t", "q", "qd", "tau_cmd", "tau_applied", "x", "x_d", "xdd_star", "gfs"):
        np.testing.assert_array_equal(getattr(back, name), getattr(res, name))
    for name in ("failed", "locked", "tick_us", "tick_cpu_us", "brake_torque"):
        np.testing.assert_array_equal(getattr(back, name), getattr(res, name))
    for name in ("q_min", "q_max", "tau_max"):
        np.testing.assert_array_equal(getattr(back, name), getattr(res, name))
    # the thread's CPU time is measured inside the wall-time interval of the same tick
    assert res.tick_cpu_us is not None and (res.tick_cpu_us <= res.tick_us).all()
    assert (res.tick_cpu_us > 0).all()
    assert back.failed.dtype == bool
    assert (back.completed, back.halt, back.phase_bounds) == (True, None, (0.02, 0.04))
    assert back.joint_names == res.joint_names and back.anticipated == ("panda_joint2",)
    assert back.metrics() == res.metrics()
    assert np.isfinite(res.gfs).all()


def test_hand_position_matches_mujoco_site() -> None:
    import mujoco

    r = robot("panda")
    d = mujoco.MjData(r.mj_model)
    d.qpos[:] = r.home
    mujoco.mj_forward(r.mj_model, d)
    np.testing.assert_allclose(hand_position(r, r.home), d.site_xpos[r.ee_site_id], atol=1e-12)


def test_render_three_frames(tmp_path: Path) -> None:
    pytest.importorskip("imageio")
    pytest.importorskip("imageio_ffmpeg")
    r = robot("panda")
    sched = FailureSchedule.single(r, "panda_joint4", 0.04)
    res = run_episode(r, JointPD(r), regulate(r, r.home), sched, 0.1, anticipated=())
    try:
        out = render_episode(r, res, tmp_path / "ep.mp4", fps=30, width=160, height=120)
    except RenderError as exc:
        if "EGL" in str(exc) or "OpenGL" in str(exc):
            pytest.skip(f"no headless OpenGL here: {exc}")
        raise
    assert out.stat().st_size > 0
    import imageio.v2 as imageio

    with imageio.get_reader(str(out)) as reader:
        assert reader.count_frames() == 3
    assert [p.name for p in tmp_path.iterdir()] == ["ep.mp4"]  # encoded aside, then renamed


def test_halt_on_badly_shaped_command_and_progress_bar(capsys: pytest.CaptureFixture[str]) -> None:
    r = robot("panda")

    class Short(JointPD):
        def compute(self, st, ref, actuation, t):
            return super().compute(st, ref, actuation, t)[:3]

    res = run_episode(r, Short(r), regulate(r, r.home), None, 0.02, progress=True)
    assert res.halt is not None and res.halt["t"] == 0.0
    assert res.halt["cause"] == "controller_error"
    assert res.halt["exception"]["message"] == "command has shape (3,), not (7,)"
    res = run_episode(r, JointPD(r), regulate(r, r.home), None, 0.02, progress=True)
    assert res.completed and res.n_ticks == 10
    assert "panda/joint_pd" in capsys.readouterr().err


def test_log_without_cpu_times_round_trips(tmp_path: Path) -> None:
    """A log built without per-tick CPU times (older code, hand-made results) saves and loads,
    with the column as NaN and no CPU maximum in its metrics."""
    res = synthetic()
    assert res.tick_cpu_us is None
    back = EpisodeResult.load_log(res.save_log(tmp_path / "old"))
    assert back.tick_cpu_us is not None and back.tick_cpu_us.shape == res.t.shape
    assert np.isnan(back.tick_cpu_us).all()
    assert back.brake_torque is not None and back.brake_torque.shape == res.q.shape
    assert np.isnan(back.brake_torque).all()  # not recorded, not "no brake torque"
    assert back.metrics()["tick_us"]["cpu_max"] is None
    np.testing.assert_array_equal(back.tick_us, res.tick_us)
