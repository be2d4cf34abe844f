"""The episode runner: a controller drives the MuJoCo arm while joints fail and recover.

An *episode* starts at rest at q₀, runs a :class:`~ftc_opt.control.base.Controller` at
``control_rate`` (500 Hz by default) against a hand reference, and steps MuJoCo physics at
``physics_dt`` (≤ 1 ms) between control ticks, holding the torque (zero-order hold). A
:class:`~ftc_opt.sim.schedule.FailureSchedule` says which joints have no torque when (free,
locked or degraded, :mod:`ftc_opt.sim.schedule`).

For free and locked failures the controller is told (oracle timing, as in the paper) that the
joint is failed: ``actuation.failed`` of the selection passed to ``compute``. A degraded
actuator is not announced: no controller models a torque gain below one, so it is a disturbance
they must reject. The simulator follows the schedule at physics-step resolution; the controller
learns about a change at its next tick.

Every physics step is split as ``mj_step1`` (positions and velocities), follow the schedule,
check the halting rule (:mod:`ftc_opt.sim.halting`) on the true state, then ``mj_step2``
(forces and integration); at a control tick the controller runs and its torque is applied
between the check and ``mj_step2``. The final state is checked too. The loop never raises: a
halt, whatever its cause (including any exception from the controller or from MuJoCo), is
recorded as ``{"t", "cause"}`` with ``"exception": {"type", "message"}`` when an exception ended
the episode, and the log is trimmed there.

The plant may differ from the controller's model (``plant``: a MuJoCo model with the same joint
layout, e.g. perturbed masses or added friction), and the controller may see the state through a
:class:`Sensor` (noise, quantisation) while the halting rule reads the true state.

Every episode runs on a private copy of ``robot.mj_model`` (the timestep may differ, equality
targets are written, and MuJoCo's auto-reset on divergence is disabled so that a blow-up is seen
as a non-finite state instead of a silent reset to the start posture).
"""

from __future__ import annotations

import copy
import gc
import math
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any, Protocol

import mujoco
import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .._validate import as_vector
from ..control.base import Controller
from ..errors import ModelError, SelectionError, SimulationError
from ..indices import GfsIndex
from ..model.robot import RobotModel
from ..model.state import RobotState
from ..trajectories import TaskReference, Trajectory
from ._checks import real
from .brakes import LockMethod, check_lock_method, make_brake
from .friction import FrictionSwitch
from .halting import HaltCause, HaltRule, halt_record
from .log import EpisodeResult, TickLog
from .schedule import FailureSchedule, Segment

__all__ = ["MAX_PHYSICS_DT", "Sensor", "hand_position", "run_episode"]

MAX_PHYSICS_DT = 1e-3
"""Coarsest physics step allowed (s)."""


class Sensor(Protocol):
    """What the controller sees of the joint state (the halting rule reads the true state)."""

    def reset(self) -> None:
        """Forget any state (filters, noise streams) before an episode."""

    def measure(
        self,
        q: NDArray[np.float64],
        qd: NDArray[np.float64],
        q_out: NDArray[np.float64],
        qd_out: NDArray[np.float64],
    ) -> None:
        """Write the measured position (rad) and velocity (rad/s) of the true (q, q̇)."""


def _torque_sensor(sensor: Sensor | None) -> Any:
    """``sensor`` when it also senses joint torque: it has ``measures_torque`` true and a
    ``measure_torque(tau_drive, tau_out)`` method (e.g. an
    :class:`~ftc_opt.detection.EncoderSensor` with torque sensors); else None."""
    if sensor is None or not getattr(sensor, "measures_torque", False):
        return None
    if not callable(getattr(sensor, "measure_torque", None)):
        raise SimulationError(
            f"{type(sensor).__name__} says it measures torque but has no measure_torque method"
        )
    return sensor


def hand_position(robot: RobotModel, q: ArrayLike) -> NDArray[np.float64]:
    """World position (m) of the end-effector point at configuration q (rad or m); a new array.

    Use it to start a trajectory at the hand position of the episode's q₀.
    """
    q_ = as_vector(q, robot.nq, "q")
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q_)
    pin.updateFramePlacement(robot.model, data, robot.ee_frame_id)
    return np.array(data.oMf[robot.ee_frame_id].translation, dtype=float)


def _check_mujoco_layout(robot: RobotModel, m: mujoco.MjModel) -> None:
    """The runner indexes MuJoCo's qpos/qvel/ctrl directly by joint index: check that holds."""
    k = robot.nq
    ok = (
        m.nq == k
        and m.nv == k
        and m.nu == k
        and np.array_equal(m.jnt_qposadr, np.arange(k))
        and np.array_equal(m.jnt_dofadr, np.arange(k))
        and np.array_equal(m.actuator_trnid[:, 0], np.arange(k))
        and np.all(m.actuator_gear[:, 0] == 1.0)
    )
    if not ok:
        raise ModelError(
            f"{robot.name}: the MuJoCo model must have exactly the {k} arm joints (one DoF each, "
            "in the Pinocchio order) and one unit-gear motor per joint in the same order"
        )


def _resolve_gfs(
    robot: RobotModel,
    schedule: FailureSchedule,
    anticipated: Iterable[str | int] | None,
    gfs_index: GfsIndex | None,
) -> GfsIndex | None:
    if gfs_index is not None:
        if gfs_index.robot is not robot and gfs_index.robot.joint_names != robot.joint_names:
            raise SelectionError("gfs_index was built for another robot")
        if anticipated is not None:
            want = tuple(sorted(robot.joint_indices(list(anticipated))))
            if want != gfs_index.selection.failed:
                raise SelectionError(
                    f"anticipated joints {want} differ from those of gfs_index "
                    f"{gfs_index.selection.failed}"
                )
        return gfs_index
    joints = schedule.failing_joints if anticipated is None else list(anticipated)
    if not joints:
        return None
    return GfsIndex(robot, joints)


def _sub_steps(dt: float, control_rate: float) -> int:
    """Physics steps per control period; :class:`SimulationError` unless a whole number."""
    ratio = 1.0 / (control_rate * dt)
    n_sub = round(ratio)
    if n_sub < 1 or abs(ratio - n_sub) > 1e-6 * ratio:
        raise SimulationError(
            f"the control period 1/{control_rate} s is not a whole number of physics steps of "
            f"{dt} s"
        )
    return n_sub


def _check_start(robot: RobotModel, q_start: NDArray[np.float64]) -> None:
    """q₀ within the position limits (else the episode would halt at t = 0)."""
    outside = [j for j in range(robot.nq) if not robot.q_min[j] <= q_start[j] <= robot.q_max[j]]
    if outside:
        bad = ", ".join(
            f"{robot.joint_names[j]} = {q_start[j]:.6g} not in "
            f"[{robot.q_min[j]:.6g}, {robot.q_max[j]:.6g}]"
            for j in outside
        )
        raise SimulationError(f"q0 is outside the joint limits of {robot.name}: {bad}")


def _check_schedule(robot: RobotModel, schedule: FailureSchedule, duration: float) -> None:
    if schedule.robot is not robot and schedule.robot.joint_names != robot.joint_names:
        raise SimulationError("the failure schedule was built for another robot")
    for ev in schedule.events:
        if ev.t_fail >= duration:
            raise SimulationError(
                f"a failure of {ev.joints} at t_fail = {ev.t_fail} s never happens in an "
                f"episode of duration {duration} s: t_fail must be in [0, {duration}) s"
            )


class _Plant:
    """The simulated arm: private MuJoCo model and data, the schedule followed at every
    physics step, torque application, brake and halting rule."""

    def __init__(
        self,
        robot: RobotModel,
        model: mujoco.MjModel,
        dt: float,
        q_start: NDArray[np.float64],
        schedule: FailureSchedule,
        lock_method: str,
        trajectory: Trajectory,
        ref: TaskReference,
    ) -> None:
        m = copy.copy(model)
        _check_mujoco_layout(robot, m)
        if m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4:
            raise SimulationError("the RK4 integrator cannot be split into mj_step1/mj_step2")
        m.opt.timestep = dt
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
        d = mujoco.MjData(m)
        d.qpos[:] = q_start
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        self.m, self.d = m, d
        self.schedule = schedule
        self.applied = np.zeros(robot.nq)  # the torque written to ctrl
        self.tau: NDArray[np.float64] = np.zeros(robot.nq)  # the command held (N m)
        self._tau_max = robot.tau_max
        self._neg_tau_max = -robot.tau_max
        self.brake = make_brake(lock_method, robot, m, d, self.applied)
        self.rule = HaltRule(robot, d, trajectory, ref)
        self.seg_i = -1
        self.seg: Segment = schedule.segment(0)
        # the back-driven actuators' friction, switched with the schedule (None: frictionless)
        self.friction = FrictionSwitch(m, robot.nq) if schedule.has_friction else None

    def begin_step(self, t: float) -> HaltCause | None:
        """Plant friction of the schedule at time t (s), ``mj_step1``, follow the schedule,
        then the halting rule."""
        si = self.schedule.segment_index(t)
        if si != self.seg_i and self.friction is not None:  # before mj_step1, which uses it
            seg = self.schedule.segment(si)
            self.friction.set(seg.damping, seg.frictionloss)
        mujoco.mj_step1(self.m, self.d)
        if si != self.seg_i:  # failure or recovery: the simulator follows at once
            self.seg_i, self.seg = si, self.schedule.segment(si)
            self.brake.set_locked(self.seg.locked)
            self.apply(self.tau)
        return self.rule.check(self.seg.watched, t)

    def apply(self, cmd: NDArray[np.float64]) -> None:
        """Hold ``cmd``: clip to ±τ_max, scale by the actuators' gains (0 on failed joints),
        write to ctrl."""
        self.tau = cmd
        applied = self.applied
        np.minimum(np.maximum(cmd, self._neg_tau_max, out=applied), self._tau_max, out=applied)
        np.multiply(applied, self.seg.gain, out=applied)
        self.d.ctrl[:] = applied

    def end_step(self) -> None:
        """Brake torque, then ``mj_step2``."""
        self.brake.before_step2()
        mujoco.mj_step2(self.m, self.d)


def _progress_bar(show: bool, n_ticks: int, control_rate: float, label: str) -> Any:
    if not show:
        return None
    from tqdm import tqdm

    return tqdm(
        total=n_ticks,
        unit="s",
        unit_scale=1.0 / control_rate,  # counts ticks, shows simulated seconds
        desc=label,
        file=sys.stderr,
        bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} s [{elapsed}<{remaining}]",
    )


def run_episode(
    robot: RobotModel,
    controller: Controller,
    trajectory: Trajectory,
    schedule: FailureSchedule | None,
    duration: float,
    *,
    anticipated: Iterable[str | int] | None = None,
    gfs_index: GfsIndex | None = None,
    physics_dt: float | None = None,
    control_rate: float = 500.0,
    q0: ArrayLike | None = None,
    lock_method: LockMethod = "exact",
    progress: bool | None = None,
    log_path: str | Path | None = None,
    plant: mujoco.MjModel | None = None,
    sensor: Sensor | None = None,
    pause_gc: bool = True,
) -> EpisodeResult:
    """Simulate one episode and return its log (see the module docstring for the rules).

    Args:
        robot: the arm (its MuJoCo model is copied, never modified).
        controller: called once per control tick; ``reset(q0)`` is called first.
        trajectory: hand reference; build it from :func:`hand_position` at ``q0``.
        schedule: failures (None: no failure); every failure must start before ``duration``.
        duration: simulated time (s); ticks at t = i / control_rate for t < duration.
        anticipated: joints (names or indices) whose 𝓕 is logged; default the schedule's failing
            joints; an empty sequence logs no 𝓕.
        gfs_index: a prebuilt :class:`~ftc_opt.indices.GfsIndex` to log 𝓕 with (its joints are the
            anticipated ones); built here otherwise.
        physics_dt: MuJoCo step (s), ≤ 1 ms; default ``robot.mj_model.opt.timestep``. The control
            period must be a whole number of physics steps.
        control_rate: control frequency (Hz).
        q0: start configuration (rad or m), at rest, within the joint limits; default
            ``robot.home``.
        lock_method: ``"exact"`` (constraint torque) or ``"equality"`` (MuJoCo equality
            constraints, which the model must provide) for ``mode="locked"`` events.
        progress: show a tqdm bar on stderr; None: only when ``duration`` > 5 s.
        log_path: if given, the log is also written there with :meth:`EpisodeResult.save_log`.
        plant: the MuJoCo model simulated instead of ``robot.mj_model`` (copied, never
            modified): same joints and motors in the same order, other inertias, friction or
            damping allowed; the controller keeps its own model. The friction of the
            schedule's free-swinging events (``FailureEvent.friction``) is added to this
            plant's joints while they hold.
        sensor: what the controller sees of (q, q̇); None: the exact state. Logs and the
            halting rule use the true state. A sensor that also measures joint torque
            (``measures_torque``) is given, at every tick, the torque each drive applied to its
            link during the last physics step (the actuator's force, plus the brake's on a
            locked joint), and its reading is the tick's ``RobotState.tau_measured``.
        pause_gc: pause Python's cyclic garbage collector during the loop (collected once
            before it), as a real-time loop would, so that no collection lands in a timed tick.

    Raises (before the loop only): :class:`~ftc_opt.errors.ArgumentTypeError` for a time or
    rate that is not a number; :class:`SimulationError` for invalid rates or durations, a
    failure at or after ``duration``, or a ``q0`` outside the joint limits;
    :class:`~ftc_opt.errors.ModelError` for a MuJoCo model the runner cannot index directly;
    :class:`~ftc_opt.errors.SelectionError` / ``UnknownJointError`` for bad anticipated joints;
    ``ShapeError`` / ``NonFiniteError`` for a bad ``q0``.
    """
    # --- settings, checked before anything runs
    k = robot.nq
    duration = real(duration, "duration", "s")
    control_rate = real(control_rate, "control_rate", "Hz")
    dt = real(robot.mj_model.opt.timestep if physics_dt is None else physics_dt, "physics_dt", "s")
    if not (0.0 < dt <= MAX_PHYSICS_DT * (1 + 1e-9)):
        raise SimulationError(f"physics_dt must be in (0, {MAX_PHYSICS_DT}] s, got {dt}")
    if not (math.isfinite(control_rate) and control_rate > 0):
        raise SimulationError(f"control_rate must be positive (Hz), got {control_rate}")
    n_sub = _sub_steps(dt, control_rate)
    if not (math.isfinite(duration) and duration > 0):
        raise SimulationError(f"duration must be positive (s), got {duration}")
    n_ticks = max(1, math.ceil(duration * control_rate - 1e-6))
    schedule = schedule if schedule is not None else FailureSchedule.none(robot)
    _check_schedule(robot, schedule, duration)
    q_start = as_vector(robot.home if q0 is None else q0, k, "q0").copy()
    _check_start(robot, q_start)
    check_lock_method(lock_method)
    gfs = _resolve_gfs(robot, schedule, anticipated, gfs_index)

    # --- plant, buffers, log
    st = RobotState(robot)
    ref = TaskReference()
    sim = _Plant(
        robot,
        robot.mj_model if plant is None else plant,
        dt,
        q_start,
        schedule,
        lock_method,
        trajectory,
        ref,
    )
    d = sim.d
    qpos, qvel = d.qpos, d.qvel
    ee_pos = d.site_xpos[robot.ee_site_id]
    act_force = d.actuator_force
    q = np.zeros(k)
    qd = np.zeros(k)
    torque_sensor = _torque_sensor(sensor)
    if torque_sensor is not None and lock_method != "exact":
        raise SimulationError(
            f"a torque-sensing sensor needs lock_method='exact' (the brake torque it reads is "
            f"the exact brake's), got lock_method={lock_method!r}"
        )
    drive = np.zeros(k)
    if torque_sensor is not None:
        st.tau_measured = np.zeros(k)
    log = TickLog(n_ticks, k)
    cols = log.columns
    L_t, L_q, L_qd, L_tau, L_app = (cols[c] for c in ("t", "q", "qd", "tau_cmd", "tau_applied"))
    L_x, L_xd, L_xdd, L_gfs = (cols[c] for c in ("x", "x_d", "xdd_star", "gfs"))
    L_failed, L_locked, L_us = (cols[c] for c in ("failed", "locked", "tick_us"))
    L_cpu, L_brake = cols["tick_cpu_us"], cols["brake_torque"]
    brake_now = np.zeros(k)

    show = duration > 5.0 if progress is None else bool(progress)
    label = f"{robot.name}/{getattr(controller, 'name', 'controller')}"
    bar = _progress_bar(show, n_ticks, control_rate, label)
    bar_every = max(1, n_ticks // 100)

    halt: dict[str, Any] | None = None
    n_logged = 0
    perf = time.perf_counter_ns
    cpu = time.thread_time_ns
    gfs_ns = 0
    wall0 = perf()
    try:
        if sensor is not None:
            sensor.reset()
        controller.reset(q_start.copy())
    except Exception as exc:
        halt = halt_record(0.0, HaltCause.CONTROLLER_ERROR, exc)

    # --- the loop: one iteration per physics step, a control tick every n_sub steps. Python's
    # cyclic garbage collector is paused meanwhile (a collection of a large heap takes ~10 ms,
    # which would land inside some tick); reference counting still frees what the loop drops.
    paused = pause_gc and gc.isenabled()
    if paused:
        gc.collect()
        gc.disable()
    try:
        n_steps = n_ticks * n_sub
        for s in range(0 if halt is None else n_steps + 1, n_steps + 1):
            t = s * dt
            try:
                cause = sim.begin_step(t)
            except Exception as exc:
                halt = halt_record(t, HaltCause.SIMULATOR_ERROR, exc)
                break
            if cause is not None:
                halt = halt_record(t, cause)
                break
            if s == n_steps:  # the final state is checked, not stepped
                break
            i, sub = divmod(s, n_sub)
            if sub == 0:  # --- control tick (the controller sees the sensed state)
                if sensor is None:
                    np.copyto(q, qpos)
                    np.copyto(qd, qvel)
                seg = sim.seg
                t0 = perf()
                c0 = cpu()
                try:
                    if sensor is not None:
                        sensor.measure(qpos, qvel, q, qd)
                    if torque_sensor is not None:
                        torque_sensor.measure_torque(drive, st.tau_measured)
                    st.update(q, qd)
                    cmd = controller.compute(st, ref, seg.failed, t)
                    c1 = cpu()
                    t1 = perf()
                    if type(cmd) is not np.ndarray:
                        cmd = np.asarray(cmd, dtype=float)
                    if cmd.shape != (k,):
                        raise SimulationError(f"command has shape {cmd.shape}, not ({k},)")
                except Exception as exc:
                    halt = halt_record(t, HaltCause.CONTROLLER_ERROR, exc)
                    break
                if not math.isfinite(float(cmd.sum())):
                    halt = halt_record(t, HaltCause.NON_FINITE)
                    break
                L_t[i] = t
                L_q[i] = qpos
                L_qd[i] = qvel
                L_tau[i] = cmd
                L_x[i] = st.x if sensor is None else ee_pos  # bit-equal when q is exact
                L_xd[i] = ref.x
                L_xdd[i] = controller.xdd_star
                L_failed[i] = seg.failed_mask
                L_locked[i] = seg.locked_mask
                L_brake[i] = 0.0  # the period's mean, accumulated step by step below
                braked = False  # whether a brake held in this period yet (else the mean is 0)
                L_us[i] = (t1 - t0) * 1e-3
                L_cpu[i] = (c1 - c0) * 1e-3
            try:
                if sub == 0:
                    if gfs is not None:
                        g0 = perf()
                        L_gfs[i] = gfs.value_and_gradient(L_q[i], L_qd[i], controller.xdd_star)[0]
                        gfs_ns += perf() - g0
                    n_logged = i + 1
                    sim.apply(cmd)  # zero-order hold until the next tick
                sim.end_step()
                if sub == 0:
                    L_app[i] = act_force
                # the brakes' mean torque over the period's steps so far (their momentum)
                braked = braked or bool(sim.brake.locked)
                if braked:
                    sim.brake.torque(brake_now)
                    brake_now -= L_brake[i]
                    brake_now /= sub + 1
                    L_brake[i] += brake_now
                if torque_sensor is not None and sub == n_sub - 1:
                    # what the drives applied in the period's last step (read before the next
                    # step: a failure or recovery there changes the brake at once)
                    np.add(act_force, d.qfrc_applied, out=drive)
            except Exception as exc:
                halt = halt_record(t, HaltCause.SIMULATOR_ERROR, exc)
                break
            if bar is not None and sub == n_sub - 1 and (i + 1) % bar_every == 0:
                bar.update(bar_every)
    finally:
        if paused:
            gc.enable()
    wall = (perf() - wall0) * 1e-9
    if bar is not None:
        bar.update(n_logged - bar.n)
        bar.close()

    result = EpisodeResult(
        **log.trimmed(n_logged),
        completed=halt is None,
        halt=halt,
        robot_name=robot.name,
        joint_names=tuple(robot.joint_names),
        q_min=robot.q_min.copy(),
        q_max=robot.q_max.copy(),
        tau_max=robot.tau_max.copy(),
        phase_bounds=schedule.phase_bounds(),
        anticipated=(
            tuple(robot.joint_names[j] for j in gfs.selection.failed) if gfs is not None else ()
        ),
        control_rate=float(control_rate),
        physics_dt=dt,
        duration=float(duration),
        wall_time_s=wall,
        gfs_time_s=gfs_ns * 1e-9,
    )
    if log_path is not None:
        result.save_log(log_path)
    return result
