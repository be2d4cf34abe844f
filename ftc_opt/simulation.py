"""Simulating episodes: a controller drives the MuJoCo arm while joints fail and recover.

An *episode* (``scenarios.md``) starts at rest at q₀, runs a :class:`~ftc_opt.control.Controller`
at ``control_rate`` (500 Hz by default) against a hand reference, and steps MuJoCo physics at
``physics_dt`` (≤ 1 ms) between control ticks, holding the torque (zero-order hold). A
:class:`FailureSchedule` says which joints have no torque when:

* ``mode="free"``: the joint swings free: the simulator applies zero torque there whatever the
  controller commands; at recovery torque is applied again.
* ``mode="locked"``: the joint is braked: zero torque and its velocity held at exactly zero (see
  *Locking* below).
* ``mode="degraded"``: the actuator delivers only a fraction ``scale`` ∈ [0, 1) of the torque it
  is commanded (after the ±τ_max clip), e.g. a partially demagnetised motor or a lost phase.

In the first two modes the controller is told (oracle timing, as in the paper) that the joint is
failed: ``actuation.failed`` of the selection passed to ``compute``. A degraded actuator is not
announced: no controller models a torque gain below one, so it is a disturbance they must reject.
The simulator follows the schedule at physics-step resolution; the controller learns about a
change at its next tick.

After every physics step the halting rule of ``scenarios.md`` is checked: the hand (MuJoCo site
``ee``) more than 0.10 m from its reference at that instant, a failed joint faster than 3 rad/s,
any joint more than 0.05 rad past its position limit, or a non-finite state (the speed check
covers free, locked and degraded joints). A non-finite command or any exception raised by the
controller or by the simulator halts too. The loop never raises; a halt is recorded as
``{"t", "cause"}`` (a :class:`HaltCause` value), with ``"exception": {"type", "message"}`` when an
exception ended the episode, and the log is trimmed there.

The plant may differ from the controller's model (``plant``: a MuJoCo model with the same joint
layout, e.g. perturbed masses or added friction), and the controller may see the state through a
:class:`Sensor` (noise, quantisation) while the halting rule reads the true state.

Locking. ``lock_method="exact"`` (default) applies, through ``MjData.qfrc_applied`` between
``mj_step1`` and ``mj_step2``, the joint-space constraint torque λ that makes the velocity of the
locked joints exactly zero after the step, given MuJoCo's own mass matrix and its
implicit-damping integration (v⁺ = v + h (M + h D)⁻¹ f for the Euler and implicitfast
integrators): a hard brake that stops the joint within one physics step and then holds its
position to round-off, with the other joints moving as in the model with that joint welded.
``lock_method="equality"`` uses MuJoCo joint equality constraints instead (activated through
``MjData.eq_active``, target set to the position at engagement); it needs the MjModel to carry one
inactive one-joint equality per arm joint, which :class:`~ftc_opt.robot.RobotModel` does not add
today, and MuJoCo enforces it softly (``solref``).

Every episode runs on a private copy of ``robot.mj_model`` (the timestep may differ, equality
targets are written, and MuJoCo's auto-reset on divergence is disabled so that a blow-up is seen
as a non-finite state instead of a silent reset to the start posture).
"""

from __future__ import annotations

import bisect
import copy
import enum
import json
import math
import os
import sys
import time
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol

import mujoco
import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from ._validate import as_vector
from .control import Controller
from .errors import (
    ModelError,
    RenderError,
    SelectionError,
    SimulationError,
    UnknownNameError,
)
from .indices import GfsIndex
from .machine import git_commit, machine_description
from .robot import RobotModel
from .selection import JointSelection
from .state import RobotState
from .trajectories import TaskReference, Trajectory

__all__ = [
    "FAILURE_MODES",
    "PHASES",
    "EpisodeResult",
    "FailureEvent",
    "FailureSchedule",
    "HaltCause",
    "RenderError",
    "Sensor",
    "SimulationError",
    "hand_position",
    "render_episode",
    "run_episode",
]

FAILURE_MODES: tuple[str, ...] = ("free", "locked", "degraded")
"""Valid ``FailureEvent.mode`` values."""


class HaltCause(enum.StrEnum):
    """Why an episode halted (the value is what result files store in ``halt["cause"]``)."""

    TRACKING_ERROR = "tracking_error"  # hand more than 0.10 m from its reference
    FAILED_JOINT_SPEED = "failed_joint_speed"  # a failed or degraded joint faster than 3 rad/s
    JOINT_LIMIT = "joint_limit"  # a joint more than 0.05 rad past a position limit
    NON_FINITE = "non_finite"  # state or command not finite
    CONTROLLER_ERROR = "controller_error"  # the controller raised or returned a bad command
    SIMULATOR_ERROR = "simulator_error"  # the simulator (or the 𝓕 logging) raised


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


PHASES: tuple[str, ...] = ("pre", "failure", "post")
"""Metric phases: before the first failure, from it to the last recovery, after that."""

HALT_TRACKING_ERROR = 0.10
"""Halting threshold on the hand-to-reference distance (m)."""
HALT_FAILED_JOINT_SPEED = 3.0
"""Halting threshold on the speed of a failed joint (rad/s, or m/s for a prismatic joint)."""
HALT_JOINT_LIMIT_MARGIN = 0.05
"""Halting threshold on the excursion past a position limit (rad or m)."""
MAX_PHYSICS_DT = 1e-3
"""Coarsest physics step allowed (s)."""
TIME_EPS = 1e-9
"""Times closer than this (s) to a failure or recovery time count as at it."""

LockMethod = Literal["exact", "equality"]


# ---------------------------------------------------------------------- failure schedules
@dataclass(frozen=True)
class FailureEvent:
    """One failure of a set of joints, from ``t_fail`` until ``t_recover`` (s; None: never).

    ``joints`` are names or indices (one, or a sequence), resolved against the robot by
    :class:`FailureSchedule`. ``mode`` is ``"free"`` (free-swinging), ``"locked"`` (braked) or
    ``"degraded"`` (only the fraction ``scale`` ∈ [0, 1) of the commanded torque acts). The
    failure holds for t_fail ≤ t < t_recover.
    """

    joints: str | int | Sequence[str | int]
    t_fail: float
    t_recover: float | None = None
    mode: str = "free"
    scale: float = 0.0

    def __post_init__(self) -> None:
        joints = self.joints
        if isinstance(joints, (str, int, np.integer)):
            joints = (joints,)
        joints = tuple(joints)
        if not joints:
            raise SelectionError("a FailureEvent needs at least one joint")
        object.__setattr__(self, "joints", joints)
        if not math.isfinite(self.t_fail):
            raise SimulationError(f"t_fail must be finite, got {self.t_fail}")
        object.__setattr__(self, "t_fail", float(self.t_fail))
        if self.t_recover is not None:
            if not (math.isfinite(self.t_recover) and self.t_recover > self.t_fail):
                raise SimulationError(
                    f"t_recover must be finite and later than t_fail = {self.t_fail} s, "
                    f"got {self.t_recover}"
                )
            object.__setattr__(self, "t_recover", float(self.t_recover))
        if self.mode not in FAILURE_MODES:
            raise UnknownNameError("failure mode", self.mode, FAILURE_MODES)
        if not isinstance(self.scale, (int, float, np.floating)) or not 0.0 <= self.scale < 1.0:
            raise SimulationError(f"scale must be a number in [0, 1), got {self.scale!r}")
        if self.mode != "degraded" and self.scale != 0.0:
            raise SimulationError(f"scale {self.scale} is only meaningful with mode='degraded'")
        object.__setattr__(self, "scale", float(self.scale))

    def active(self, t: float) -> bool:
        """True when the event holds at time t (s)."""
        return self.t_fail <= t + TIME_EPS and (
            self.t_recover is None or t + TIME_EPS < self.t_recover
        )


@dataclass(frozen=True)
class _Segment:
    """A time interval over which the failed and locked joints do not change."""

    start: float  # s (-inf for the first)
    failed: JointSelection
    locked: tuple[int, ...]
    failed_mask: NDArray[np.bool_]
    locked_mask: NDArray[np.bool_]
    gain: NDArray[np.float64]  # fraction of the clipped command each actuator delivers
    watched: tuple[int, ...]  # joints under the failed-joint speed rule (failed or degraded)


@dataclass(frozen=True)
class FailureSchedule:
    """Which joints have no torque (failed) and which are braked (locked) at each time.

    Events may overlap; a joint is failed while any of its free or locked events holds, and
    locked while any of its ``locked`` events holds (a brake wins over free swinging); a degraded
    event scales the joint's torque by its ``scale`` (the smallest when several overlap).
    The schedule is split into constant segments at construction, so :meth:`failed_at` is a
    bisection that returns the same :class:`~ftc_opt.selection.JointSelection` object until the
    next change (no allocation).

    Raises at construction: :class:`~ftc_opt.errors.UnknownJointError` (listing the valid names)
    for a joint not in the robot, :class:`~ftc_opt.errors.SelectionError` if at some time every
    joint would be failed.
    """

    robot: RobotModel = field(repr=False, compare=False)
    events: tuple[FailureEvent, ...] = ()
    _breaks: tuple[float, ...] = field(init=False, repr=False, compare=False)
    _segments: tuple[_Segment, ...] = field(init=False, repr=False, compare=False)
    _indices: tuple[tuple[int, ...], ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        robot = self.robot
        events = tuple(self.events)
        object.__setattr__(self, "events", events)
        for ev in events:
            if not isinstance(ev, FailureEvent):
                raise SimulationError(f"events must be FailureEvent, got {type(ev).__name__}")
        joints = tuple(robot.joint_indices(list(ev.joints)) for ev in events)  # type: ignore[arg-type]
        object.__setattr__(self, "_indices", joints)
        k = robot.nq
        breaks = sorted(
            {ev.t_fail for ev in events}
            | {ev.t_recover for ev in events if ev.t_recover is not None}
        )
        interned: dict[tuple[int, ...], JointSelection] = {(): JointSelection(k, ())}
        segments = []
        for start in (-math.inf, *breaks):
            failed: set[int] = set()
            locked: set[int] = set()
            gain = np.ones(k)
            for ev, idx in zip(events, joints, strict=True):
                if math.isfinite(start) and ev.active(start):
                    if ev.mode == "degraded":
                        for j in idx:
                            gain[j] = min(gain[j], ev.scale)
                        continue
                    failed.update(idx)
                    if ev.mode == "locked":
                        locked.update(idx)
            gain[list(failed)] = 0.0
            watched = tuple(sorted(failed | {int(j) for j in np.flatnonzero(gain < 1.0)}))
            key = tuple(sorted(failed))
            if len(key) >= k:
                raise SelectionError(
                    f"from t = {start} s every joint of {robot.name} would be failed "
                    f"({[robot.joint_names[i] for i in key]}); at least one must keep torque"
                )
            if key not in interned:
                interned[key] = JointSelection(k, key, tuple(robot.joint_names[i] for i in key))
            fm = np.zeros(k, dtype=bool)
            fm[list(key)] = True
            lk = tuple(sorted(locked))
            lm = np.zeros(k, dtype=bool)
            lm[list(lk)] = True
            fm.flags.writeable = False
            lm.flags.writeable = False
            gain.flags.writeable = False
            segments.append(_Segment(start, interned[key], lk, fm, lm, gain, watched))
        object.__setattr__(self, "_breaks", tuple(breaks))
        object.__setattr__(self, "_segments", tuple(segments))

    # ------------------------------------------------------------------ constructors
    @classmethod
    def none(cls, robot: RobotModel) -> FailureSchedule:
        """No failure at all."""
        return cls(robot, ())

    @classmethod
    def single(
        cls,
        robot: RobotModel,
        joints: str | int | Sequence[str | int],
        t_fail: float,
        t_recover: float | None = None,
        mode: str = "free",
        scale: float = 0.0,
    ) -> FailureSchedule:
        """One event: ``joints`` fail at ``t_fail`` (s) and recover at ``t_recover`` (s)."""
        return cls(robot, (FailureEvent(joints, t_fail, t_recover, mode, scale),))

    # ------------------------------------------------------------------ queries
    def segment_index(self, t: float) -> int:
        """Index of the constant segment holding time t (s); changes exactly at events."""
        return bisect.bisect_right(self._breaks, t + TIME_EPS)

    def failed_at(self, t: float) -> JointSelection:
        """The joints with no torque at time t (s), free or locked; the same object between
        changes."""
        return self._segments[bisect.bisect_right(self._breaks, t + TIME_EPS)].failed

    def locked_at(self, t: float) -> tuple[int, ...]:
        """Indices of the braked joints at time t (s), ascending (a subset of the failed ones)."""
        return self._segments[bisect.bisect_right(self._breaks, t + TIME_EPS)].locked

    def phase_bounds(self) -> tuple[float | None, float | None]:
        """(first failure time, last recovery time) in s.

        The first is None without events; the second is None when some event never recovers
        (so no ``post`` phase exists) or without events.
        """
        if not self.events:
            return None, None
        t_first = min(ev.t_fail for ev in self.events)
        recs = [ev.t_recover for ev in self.events]
        t_last = None if any(r is None for r in recs) else max(r for r in recs if r is not None)
        return t_first, t_last

    @property
    def failing_joints(self) -> tuple[int, ...]:
        """Indices of every joint that fails at some time, ascending."""
        return tuple(sorted({i for idx in self._indices for i in idx}))

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Sorted times (s) at which the failed or locked set may change."""
        return self._breaks

    def _segment(self, i: int) -> _Segment:
        return self._segments[i]


# ---------------------------------------------------------------------- helpers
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


class _ExactBrake:
    """Holds the locked joints with the constraint torque that zeroes their velocity each step.

    With semi-implicit Euler as MuJoCo integrates (Euler with implicit damping, implicitfast),
    v⁺ = v + h M̃⁻¹ (f + Eλ) with M̃ = M + h D; choosing
    λ = (Eᵀ M̃⁻¹ E)⁻¹ (−v_L / h − Eᵀ M̃⁻¹ f) makes v⁺_L = 0, and λ is the exact reaction of a
    rigid brake under the discrete dynamics.
    """

    def __init__(self, m: mujoco.MjModel, d: mujoco.MjData, applied: NDArray[np.float64]) -> None:
        self.m, self.d = m, d
        nv = m.nv
        self.h = float(m.opt.timestep)
        implicit_damping = m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST or (
            m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
            and not m.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
        )
        self.hD = self.h * m.dof_damping.copy() if implicit_damping else np.zeros(nv)
        self.M = np.zeros((nv, nv))
        self._M_diag = self.M.reshape(-1)[:: nv + 1]  # a view of the diagonal
        self.f = np.zeros(nv)
        self.y = np.zeros(nv)  # M̃⁻¹ f
        self.cols = np.zeros((nv, nv))  # row c: M̃⁻¹ e_j for the c-th locked joint j
        self.unit = np.eye(nv)
        self.applied = applied  # the torque written to ctrl (already clipped like ctrlrange)
        self.locked: tuple[int, ...] = ()
        self._G = np.zeros((0, 0))
        self._r = np.zeros(0)
        self._lam = np.zeros(0)

    def set_locked(self, locked: tuple[int, ...]) -> None:
        self.locked = locked
        n = len(locked)
        self._G = np.zeros((n, n))
        self._r = np.zeros(n)
        self._lam = np.zeros(n)
        self.d.qfrc_applied[:] = 0.0

    def before_step2(self) -> None:
        L = self.locked
        if not L:
            return
        m, d, M = self.m, self.d, self.M
        mujoco.mj_fullM(m, d, M)
        np.add(self._M_diag, self.hD, out=self._M_diag)
        mujoco.mju_cholFactor(M, 0.0)
        f = self.f
        np.subtract(d.qfrc_passive, d.qfrc_bias, out=f)
        f += self.applied
        mujoco.mju_cholSolve(self.y, M, f)
        inv_h = 1.0 / self.h
        qvel, y, frc = d.qvel, self.y, d.qfrc_applied
        if len(L) == 1:
            j = L[0]
            col = self.cols[0]
            mujoco.mju_cholSolve(col, M, self.unit[j])
            frc[j] = (-qvel[j] * inv_h - y[j]) / col[j]
            return
        G, r, lam = self._G, self._r, self._lam
        for a, j in enumerate(L):
            col = self.cols[a]
            mujoco.mju_cholSolve(col, M, self.unit[j])
            for b, i in enumerate(L):
                G[b, a] = col[i]  # (M̃⁻¹)_LL, symmetric positive definite
            r[a] = -qvel[j] * inv_h - y[j]
        mujoco.mju_cholFactor(G, 0.0)
        mujoco.mju_cholSolve(lam, G, r)
        for a, j in enumerate(L):
            frc[j] = lam[a]


class _EqualityBrake:
    """Locks joints by activating one-joint MuJoCo equality constraints (``eq_type`` joint)."""

    def __init__(self, robot: RobotModel, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        self.m, self.d = m, d
        self.eq_of: dict[int, int] = {}
        for e in range(m.neq):
            if (
                m.eq_type[e] == mujoco.mjtEq.mjEQ_JOINT
                and m.eq_obj2id[e] < 0
                and not m.eq_active0[e]
                and m.eq_obj1id[e] not in self.eq_of
            ):
                self.eq_of[int(m.eq_obj1id[e])] = e
        missing = [robot.joint_names[j] for j in range(robot.nq) if j not in self.eq_of]
        if missing:
            raise ModelError(
                f"lock_method='equality' needs an inactive one-joint equality constraint per arm "
                f"joint in {robot.name}'s MjModel; missing for {missing} (use lock_method='exact')"
            )
        for e in self.eq_of.values():
            d.eq_active[e] = 0
        self.locked: tuple[int, ...] = ()

    def set_locked(self, locked: tuple[int, ...]) -> None:
        m, d = self.m, self.d
        for j in self.locked:
            if j not in locked:
                d.eq_active[self.eq_of[j]] = 0
        for j in locked:
            if j not in self.locked:
                e = self.eq_of[j]
                # joint equality: q1 − q1₀ = c₀ (+ higher terms of q2, absent here)
                m.eq_data[e, :] = 0.0
                m.eq_data[e, 0] = d.qpos[j] - m.qpos0[j]
                d.eq_active[e] = 1
        self.locked = locked

    def before_step2(self) -> None:
        return


# ---------------------------------------------------------------------- results
def _finite_or_none(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _jsonable(obj: Any) -> Any:
    """Recursively turn numpy scalars into Python ones and non-finite floats into None."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return _finite_or_none(float(obj))
    return obj


_LOG_ARRAYS: tuple[str, ...] = (
    "t",
    "q",
    "qd",
    "tau_cmd",
    "tau_applied",
    "x",
    "x_d",
    "xdd_star",
    "gfs",
    "failed",
    "locked",
    "tick_us",
)


@dataclass
class EpisodeResult:
    """The log of one episode (one row per executed control tick) and its scoring.

    Arrays (n ticks; k joints): ``t`` (s), ``q`` (rad), ``qd`` (rad/s) at the tick;
    ``tau_cmd`` (N m) the controller's command; ``tau_applied`` (N m) what MuJoCo's actuators
    applied (``MjData.actuator_force``: clipped to ±tau_max, zero on failed joints); ``x``, ``x_d``
    (m) hand position and reference; ``xdd_star`` (m/s^2) the controller's ẍ*; ``gfs``
    ((m/s^2)^2) 𝓕 of the anticipated joints at (q, q̇, ẍ*), NaN when none is logged; ``failed``,
    ``locked`` (bool, n x k) the controller's view of the schedule at the tick; ``tick_us`` (µs)
    the wall time of ``controller.compute``. A tick whose command was not applied (halt before
    or during the call) is not logged.
    """

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    tau_cmd: NDArray[np.float64]
    tau_applied: NDArray[np.float64]
    x: NDArray[np.float64]
    x_d: NDArray[np.float64]
    xdd_star: NDArray[np.float64]
    gfs: NDArray[np.float64]
    failed: NDArray[np.bool_]
    locked: NDArray[np.bool_]
    tick_us: NDArray[np.float64]
    completed: bool
    halt: dict[str, Any] | None
    robot_name: str
    joint_names: tuple[str, ...]
    q_min: NDArray[np.float64]
    q_max: NDArray[np.float64]
    tau_max: NDArray[np.float64]
    phase_bounds: tuple[float | None, float | None]
    anticipated: tuple[str, ...]
    control_rate: float
    physics_dt: float
    duration: float
    wall_time_s: float = math.nan
    gfs_time_s: float = 0.0

    # ------------------------------------------------------------------ derived
    @property
    def n_ticks(self) -> int:
        """Number of logged control ticks."""
        return len(self.t)

    @property
    def error(self) -> NDArray[np.float64]:
        """Hand tracking error ‖x − x_d‖ per tick (m)."""
        return np.linalg.norm(self.x - self.x_d, axis=1)

    @property
    def runner_us_per_tick(self) -> float:
        """Wall time per tick spent outside ``controller.compute`` (µs), GFS logging included."""
        if self.n_ticks == 0:
            return math.nan
        return (self.wall_time_s * 1e6 - float(self.tick_us.sum())) / self.n_ticks

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        sim = self.n_ticks / self.control_rate
        return sim / self.wall_time_s if self.wall_time_s > 0 else math.nan

    def phase_masks(self) -> dict[str, NDArray[np.bool_]]:
        """Boolean tick masks of the phases pre / failure / post."""
        t_fail, t_rec = self.phase_bounds
        t = self.t + TIME_EPS
        pre = np.ones_like(t, dtype=bool) if t_fail is None else t < t_fail
        post = np.zeros_like(pre) if t_rec is None else t >= t_rec
        return {"pre": pre, "failure": ~pre & ~post, "post": post}

    def _phase_metrics(self, sel: NDArray[np.bool_]) -> dict[str, Any] | None:
        if not sel.any():
            return None
        err = self.error[sel]
        gfs = self.gfs[sel]
        fmask = self.failed[sel]
        tau = self.tau_cmd[sel]
        q = self.q[sel]
        has_gfs = bool(np.isfinite(gfs).any())
        over_tau = np.abs(tau) - self.tau_max
        over_q = np.maximum(q - self.q_max, self.q_min - q)
        n_tau = int(np.count_nonzero(over_tau > 0))
        n_q = int(np.count_nonzero(over_q > 0))
        return {
            "rms_error_mm": 1e3 * float(np.sqrt(np.mean(err**2))),
            "max_error_mm": 1e3 * float(err.max()),
            "gfs_mean": float(np.nanmean(gfs)) if has_gfs else None,
            "gfs_max": float(np.nanmax(gfs)) if has_gfs else None,
            "failed_joint_max_speed": (
                float(np.abs(self.qd[sel][fmask]).max()) if fmask.any() else None
            ),
            "failed_joint_max_abs_torque": float(np.abs(tau[fmask]).max()) if fmask.any() else None,
            "limit_violations": {
                "torque": {
                    "count": n_tau,
                    "worst_excess": float(over_tau.max()) if n_tau else 0.0,
                },
                "joint": {
                    "count": n_q,
                    "worst_excess_rad": float(over_q.max()) if n_q else 0.0,
                },
            },
        }

    def metrics(self) -> dict[str, Any]:
        """Scoring of ``scenarios.md``: ``completed``, ``halt``, ``phases`` and ``tick_us``.

        Per phase (None if no tick ran in it): tracking error RMS and maximum (mm); 𝓕 mean and
        maximum ((m/s^2)^2, None without anticipated joints); maximum speed (rad/s) and maximum
        |commanded torque| (N m) of the joints failed at each tick (None if no joint was failed in
        the phase); limit violations counted over (tick, joint) samples: torque when
        |τ_cmd| > tau_max (worst excess in N m), joint when q is outside [q_min, q_max] (worst
        excess in rad; 0.0 when none). ``tick_us``: median, 99th percentile and maximum of the
        controller time per tick (µs).
        """
        masks = self.phase_masks()
        tick = (
            {
                "median": float(np.median(self.tick_us)),
                "p99": float(np.percentile(self.tick_us, 99)),
                "max": float(np.max(self.tick_us)),
            }
            if self.n_ticks
            else {"median": None, "p99": None, "max": None}
        )
        return _jsonable(
            {
                "completed": self.completed,
                "halt": self.halt,
                "phases": {p: self._phase_metrics(masks[p]) for p in PHASES},
                "tick_us": tick,
            }
        )

    def to_json(self, experiment: str, robot: str | RobotModel, method: str) -> dict[str, Any]:
        """The result-file dictionary of ``scenarios.md`` (keys in its order), JSON-ready."""
        met = self.metrics()
        return {
            "experiment": experiment,
            "robot": robot if isinstance(robot, str) else robot.name,
            "method": method,
            "completed": met["completed"],
            "halt": met["halt"],
            "phases": met["phases"],
            "tick_us": met["tick_us"],
            "machine": machine_description(),
            "commit": git_commit(),
        }

    # ------------------------------------------------------------------ persistence
    def _meta(self) -> dict[str, Any]:
        return _jsonable(
            {
                "completed": self.completed,
                "halt": self.halt,
                "robot_name": self.robot_name,
                "joint_names": list(self.joint_names),
                "phase_bounds": list(self.phase_bounds),
                "anticipated": list(self.anticipated),
                "control_rate": self.control_rate,
                "physics_dt": self.physics_dt,
                "duration": self.duration,
                "wall_time_s": self.wall_time_s,
                "gfs_time_s": self.gfs_time_s,
            }
        )

    def save_log(self, path: str | Path) -> Path:
        """Write the log to a compressed ``.npz`` (suffix added if missing); returns the path."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {name: getattr(self, name) for name in _LOG_ARRAYS}
        np.savez_compressed(
            path,
            q_min=self.q_min,
            q_max=self.q_max,
            tau_max=self.tau_max,
            meta=np.array(json.dumps(self._meta())),
            **arrays,
        )
        return path

    @classmethod
    def load_log(cls, path: str | Path) -> EpisodeResult:
        """Read a log written by :meth:`save_log`."""
        with np.load(Path(path), allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            arrays = {name: z[name] for name in _LOG_ARRAYS}
            limits = {name: z[name] for name in ("q_min", "q_max", "tau_max")}
        pb = meta["phase_bounds"]
        wall = meta["wall_time_s"]
        return cls(
            **arrays,
            **limits,
            completed=bool(meta["completed"]),
            halt=meta["halt"],
            robot_name=meta["robot_name"],
            joint_names=tuple(meta["joint_names"]),
            phase_bounds=(pb[0], pb[1]),
            anticipated=tuple(meta["anticipated"]),
            control_rate=float(meta["control_rate"]),
            physics_dt=float(meta["physics_dt"]),
            duration=float(meta["duration"]),
            wall_time_s=math.nan if wall is None else float(wall),
            gfs_time_s=float(meta["gfs_time_s"] or 0.0),
        )


# ---------------------------------------------------------------------- the runner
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
) -> EpisodeResult:
    """Simulate one episode and return its log (see the module docstring for the rules).

    Args:
        robot: the arm (its MuJoCo model is copied, never modified).
        controller: called once per control tick; ``reset(q0)`` is called first.
        trajectory: hand reference; build it from :func:`hand_position` at ``q0``.
        schedule: failures (None: no failure).
        duration: simulated time (s); ticks at t = i / control_rate for t < duration.
        anticipated: joints (names or indices) whose 𝓕 is logged; default the schedule's failing
            joints; an empty sequence logs no 𝓕.
        gfs_index: a prebuilt :class:`~ftc_opt.indices.GfsIndex` to log 𝓕 with (its joints are the
            anticipated ones); built here otherwise.
        physics_dt: MuJoCo step (s), ≤ 1 ms; default ``robot.mj_model.opt.timestep``. The control
            period must be a whole number of physics steps.
        control_rate: control frequency (Hz).
        q0: start configuration (rad or m), at rest; default ``robot.home``.
        lock_method: ``"exact"`` (constraint torque) or ``"equality"`` (MuJoCo equality
            constraints, which the model must provide) for ``mode="locked"`` events.
        progress: show a tqdm bar on stderr; None: only when ``duration`` > 5 s.
        log_path: if given, the log is also written there with :meth:`EpisodeResult.save_log`.
        plant: the MuJoCo model simulated instead of ``robot.mj_model`` (copied, never
            modified): same joints and motors in the same order, other inertias, friction or
            damping allowed; the controller keeps its own model.
        sensor: what the controller sees of (q, q̇); None: the exact state. Logs and the
            halting rule use the true state.

    Raises (before the loop only): :class:`SimulationError` for invalid rates or durations,
    :class:`~ftc_opt.errors.ModelError` for a MuJoCo model the runner cannot index directly,
    :class:`~ftc_opt.errors.SelectionError` / ``UnknownJointError`` for bad anticipated joints,
    ``ShapeError`` / ``NonFiniteError`` for a bad ``q0``.
    """
    k = robot.nq
    schedule = schedule if schedule is not None else FailureSchedule.none(robot)
    if schedule.robot is not robot and schedule.robot.joint_names != robot.joint_names:
        raise SimulationError("the failure schedule was built for another robot")
    dt = float(robot.mj_model.opt.timestep if physics_dt is None else physics_dt)
    if not (0.0 < dt <= MAX_PHYSICS_DT * (1 + 1e-9)):
        raise SimulationError(f"physics_dt must be in (0, {MAX_PHYSICS_DT}] s, got {dt}")
    if not (math.isfinite(control_rate) and control_rate > 0):
        raise SimulationError(f"control_rate must be positive (Hz), got {control_rate}")
    ratio = 1.0 / (control_rate * dt)
    n_sub = round(ratio)
    if n_sub < 1 or abs(ratio - n_sub) > 1e-6 * ratio:
        raise SimulationError(
            f"the control period 1/{control_rate} s is not a whole number of physics steps of "
            f"{dt} s"
        )
    if not (math.isfinite(duration) and duration > 0):
        raise SimulationError(f"duration must be positive (s), got {duration}")
    n_ticks = max(1, math.ceil(duration * control_rate - 1e-6))
    q_start = as_vector(robot.home if q0 is None else q0, k, "q0").copy()
    if lock_method not in ("exact", "equality"):
        raise UnknownNameError("lock method", lock_method, ("exact", "equality"))
    gfs = _resolve_gfs(robot, schedule, anticipated, gfs_index)

    # --- private MuJoCo model and data
    m = copy.copy(robot.mj_model if plant is None else plant)
    _check_mujoco_layout(robot, m)
    if m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4:
        raise SimulationError("the RK4 integrator cannot be split into mj_step1/mj_step2")
    m.opt.timestep = dt
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
    d = mujoco.MjData(m)
    d.qpos[:] = q_start
    d.qvel[:] = 0.0
    mujoco.mj_forward(m, d)

    # --- preallocated buffers and logs
    st = RobotState(robot)
    ref = TaskReference()
    q = np.zeros(k)
    qd = np.zeros(k)
    applied = np.zeros(k)
    tau_max = robot.tau_max
    neg_tau_max = -tau_max
    brake: _ExactBrake | _EqualityBrake = (
        _ExactBrake(m, d, applied) if lock_method == "exact" else _EqualityBrake(robot, m, d)
    )
    lo, hi = robot.q_min, robot.q_max
    finite = np.isfinite(lo) & np.isfinite(hi)
    mid = np.where(finite, 0.5 * (lo + hi), 0.0)
    thr = np.where(finite, 0.5 * (hi - lo) + HALT_JOINT_LIMIT_MARGIN, np.inf)
    buf_k = np.zeros(k)
    buf_3 = np.zeros(3)
    qpos, qvel, ctrl = d.qpos, d.qvel, d.ctrl
    ee_pos = d.site_xpos[robot.ee_site_id]
    act_force = d.actuator_force
    track2 = HALT_TRACKING_ERROR**2

    L_t = np.zeros(n_ticks)
    L_q = np.zeros((n_ticks, k))
    L_qd = np.zeros((n_ticks, k))
    L_tau = np.zeros((n_ticks, k))
    L_app = np.zeros((n_ticks, k))
    L_x = np.zeros((n_ticks, 3))
    L_xd = np.zeros((n_ticks, 3))
    L_xdd = np.zeros((n_ticks, 3))
    L_gfs = np.full(n_ticks, np.nan)
    L_failed = np.zeros((n_ticks, k), dtype=bool)
    L_locked = np.zeros((n_ticks, k), dtype=bool)
    L_us = np.zeros(n_ticks)

    def halt_cause(watched: tuple[int, ...], t: float) -> HaltCause | None:
        """Halting rule at the current true MuJoCo state (after mj_step1), reference at t."""
        np.subtract(qpos, mid, out=buf_k)
        np.abs(buf_k, out=buf_k)
        np.subtract(buf_k, thr, out=buf_k)
        past = buf_k.max()  # NaN if qpos is not finite
        vv = float(np.dot(qvel, qvel))  # inf or NaN if qvel is not finite (or absurdly large)
        if not (math.isfinite(past) and math.isfinite(vv)):
            return HaltCause.NON_FINITE
        trajectory.sample(t, ref)
        np.subtract(ee_pos, ref.x, out=buf_3)
        if not float(np.dot(buf_3, buf_3)) <= track2:
            return HaltCause.TRACKING_ERROR
        for j in watched:
            if abs(qvel[j]) > HALT_FAILED_JOINT_SPEED:
                return HaltCause.FAILED_JOINT_SPEED
        if past > 0.0:
            return HaltCause.JOINT_LIMIT
        return None

    def stop(t: float, cause: HaltCause, exc: BaseException | None = None) -> dict[str, Any]:
        out: dict[str, Any] = {"t": round(t, 9), "cause": cause.value}
        if exc is not None:
            out["exception"] = {"type": type(exc).__name__, "message": str(exc)[:500]}
        return out

    show = duration > 5.0 if progress is None else bool(progress)
    bar = None
    if show:
        from tqdm import tqdm

        bar = tqdm(
            total=n_ticks,
            unit="s",
            unit_scale=1.0 / control_rate,  # counts ticks, shows simulated seconds
            desc=f"{robot.name}/{getattr(controller, 'name', 'controller')}",
            file=sys.stderr,
            bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} s [{elapsed}<{remaining}]",
        )
    bar_every = max(1, n_ticks // 100)

    halt: dict[str, Any] | None = None
    n_logged = 0
    seg_i = -1
    seg = schedule._segment(0)
    perf = time.perf_counter_ns
    gfs_ns = 0
    wall0 = perf()
    step = 0
    tau: NDArray[np.float64] = np.zeros(k)

    def physics_step(t: float) -> dict[str, Any] | None:
        """mj_step1, follow the schedule, check the halting rule, mj_step2 (unless halted)."""
        nonlocal seg_i, seg
        mujoco.mj_step1(m, d)
        si = schedule.segment_index(t)
        if si != seg_i:  # failure or recovery: the simulator follows at once
            seg_i, seg = si, schedule._segment(si)
            brake.set_locked(seg.locked)
            apply(tau)
        cause = halt_cause(seg.watched, t)
        if cause is not None:
            return stop(t, cause)
        brake.before_step2()
        mujoco.mj_step2(m, d)
        return None

    def apply(cmd: NDArray[np.float64]) -> None:
        """Clip to ±τ_max, scale by the actuators' gains (0 on failed joints), write to ctrl."""
        np.minimum(np.maximum(cmd, neg_tau_max, out=applied), tau_max, out=applied)
        np.multiply(applied, seg.gain, out=applied)
        ctrl[:] = applied

    try:
        if sensor is not None:
            sensor.reset()
        controller.reset(q_start.copy())
    except Exception as exc:
        halt = stop(0.0, HaltCause.CONTROLLER_ERROR, exc)
    i = 0
    while halt is None and i < n_ticks:
        t = step * dt
        try:
            mujoco.mj_step1(m, d)
            si = schedule.segment_index(t)
            if si != seg_i:
                seg_i, seg = si, schedule._segment(si)
                brake.set_locked(seg.locked)
            cause = halt_cause(seg.watched, t)
        except Exception as exc:
            halt = stop(t, HaltCause.SIMULATOR_ERROR, exc)
            break
        if cause is not None:
            halt = stop(t, cause)
            break
        # --- control tick (the controller sees the sensed state)
        if sensor is None:
            np.copyto(q, qpos)
            np.copyto(qd, qvel)
        failed = seg.failed
        t0 = perf()
        try:
            if sensor is not None:
                sensor.measure(qpos, qvel, q, qd)
            st.update(q, qd)
            cmd = controller.compute(st, ref, failed, t)
            t1 = perf()
            if type(cmd) is not np.ndarray:
                cmd = np.asarray(cmd, dtype=float)
            if cmd.shape != (k,):
                raise SimulationError(f"command has shape {cmd.shape}, not ({k},)")
        except Exception as exc:
            halt = stop(t, HaltCause.CONTROLLER_ERROR, exc)
            break
        if not math.isfinite(float(cmd.sum())):
            halt = stop(t, HaltCause.NON_FINITE)
            break
        tau = cmd
        # --- log the tick
        L_t[i] = t
        L_q[i] = qpos
        L_qd[i] = qvel
        L_tau[i] = tau
        L_x[i] = st.x if sensor is None else ee_pos  # bit-equal when q is exact
        L_xd[i] = ref.x
        L_xdd[i] = controller.xdd_star
        L_failed[i] = seg.failed_mask
        L_locked[i] = seg.locked_mask
        L_us[i] = (t1 - t0) * 1e-3
        try:
            if gfs is not None:
                g0 = perf()
                L_gfs[i] = gfs.value_and_gradient(L_q[i], L_qd[i], controller.xdd_star)[0]
                gfs_ns += perf() - g0
            n_logged = i + 1
            # --- apply and integrate (zero-order hold)
            apply(tau)
            brake.before_step2()
            mujoco.mj_step2(m, d)
            step += 1
            L_app[i] = act_force
            for _ in range(n_sub - 1):
                halt = physics_step(step * dt)
                if halt is not None:
                    break
                step += 1
        except Exception as exc:
            halt = stop(step * dt, HaltCause.SIMULATOR_ERROR, exc)
        if halt is not None:
            break
        i += 1
        if bar is not None and i % bar_every == 0:
            bar.update(bar_every)
    if halt is None:  # check the final state too
        t = step * dt
        try:
            mujoco.mj_step1(m, d)
            seg = schedule._segment(schedule.segment_index(t))
            cause = halt_cause(seg.watched, t)
            if cause is not None:
                halt = stop(t, cause)
        except Exception as exc:
            halt = stop(t, HaltCause.SIMULATOR_ERROR, exc)
    wall = (perf() - wall0) * 1e-9
    if bar is not None:
        bar.update(n_logged - bar.n)
        bar.close()

    n = n_logged
    result = EpisodeResult(
        t=L_t[:n].copy(),
        q=L_q[:n].copy(),
        qd=L_qd[:n].copy(),
        tau_cmd=L_tau[:n].copy(),
        tau_applied=L_app[:n].copy(),
        x=L_x[:n].copy(),
        x_d=L_xd[:n].copy(),
        xdd_star=L_xdd[:n].copy(),
        gfs=L_gfs[:n].copy(),
        failed=L_failed[:n].copy(),
        locked=L_locked[:n].copy(),
        tick_us=L_us[:n].copy(),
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


# ---------------------------------------------------------------------- rendering
@contextmanager
def _egl_context_class() -> Iterator[None]:
    """Make ``mujoco.Renderer`` create an EGL context even if mujoco was imported before
    ``MUJOCO_GL=egl`` was set (mujoco reads the variable once, at import)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    if os.environ["MUJOCO_GL"].strip().lower() != "egl":
        yield
        return
    try:
        from mujoco.egl import GLContext as EglContext
        from mujoco.rendering.classic import gl_context
    except Exception as exc:  # pragma: no cover - depends on the system's libEGL
        raise RenderError(f"MuJoCo's EGL backend cannot be loaded: {exc}") from exc
    old = getattr(gl_context, "GLContext", None)
    gl_context.GLContext = EglContext  # type: ignore[attr-defined]
    try:
        yield
    finally:
        gl_context.GLContext = old  # type: ignore[attr-defined]


def _camera(
    m: mujoco.MjModel,
    d: mujoco.MjData,
    log: EpisodeResult,
    azimuth: float | None,
    elevation: float,
    distance: float | None,
    lookat: ArrayLike | None,
) -> mujoco.MjvCamera:
    """A free camera looking at the arm and the hand path, from the side the hand reaches to."""
    d.qpos[:] = log.q[0]
    mujoco.mj_forward(m, d)
    base = d.xpos[m.jnt_bodyid[0]].copy()
    hand = np.vstack([log.x, log.x_d]) if log.n_ticks else base[None]
    pts = np.vstack([d.xpos[1:], hand])
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = centre if lookat is None else as_vector(lookat, 3, "lookat")
    radius = float(np.max(np.linalg.norm(pts - cam.lookat, axis=1))) + 0.05
    half_fov = math.radians(0.5 * float(m.vis.global_.fovy))
    cam.distance = 1.15 * radius / math.tan(half_fov) if distance is None else float(distance)
    if azimuth is None:
        reach = hand.mean(axis=0) - base
        phi = (
            math.degrees(math.atan2(reach[1], reach[0])) if np.linalg.norm(reach[:2]) > 1e-3 else 0
        )
        azimuth = phi + 45.0 + 180.0  # camera 45° off the reach direction, looking back at it
    cam.azimuth = azimuth
    cam.elevation = elevation
    return cam


def render_episode(
    robot: RobotModel,
    log: EpisodeResult | str | Path,
    path: str | Path,
    fps: float = 30.0,
    width: int = 640,
    height: int = 480,
    *,
    azimuth: float | None = None,
    elevation: float = -20.0,
    distance: float | None = None,
    lookat: ArrayLike | None = None,
    show_reference: bool = True,
) -> Path:
    """Render a logged episode to an MP4 (H.264) headlessly with MuJoCo's EGL renderer.

    Frames are taken at t = 0, 1/fps, ... up to the last logged tick, each showing the logged q
    of the latest tick at or before that time (the MuJoCo model is not simulated again). The hand
    reference x_d is drawn as a green sphere; the link moved by a failed joint is tinted red
    (blue when the joint is locked). Shadows and reflections are off; a 640 x 480 frame takes
    about 10-15 ms to render on a 2-core CPU, plus encoding. The camera (azimuth and elevation
    in degrees, distance in m, lookat in world coordinates) frames the arm and the hand path
    unless given.

    Needs ``imageio`` and ``imageio-ffmpeg``; raises :class:`RenderError` if either is missing or
    no EGL context can be created. Returns the path written.
    """
    result = log if isinstance(log, EpisodeResult) else EpisodeResult.load_log(log)
    if result.n_ticks == 0:
        raise SimulationError("the log has no tick to render")
    if tuple(result.joint_names) != tuple(robot.joint_names):
        raise SimulationError(f"the log is of {result.robot_name}, not of {robot.name}")
    if not (fps > 0 and width > 0 and height > 0):
        raise SimulationError("fps, width and height must be positive")
    try:
        import imageio.v2 as imageio
    except ImportError as exc:
        raise RenderError(
            "rendering needs imageio and imageio-ffmpeg (pip install imageio imageio-ffmpeg)"
        ) from exc
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    m = copy.copy(robot.mj_model)
    m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), width)
    m.vis.global_.offheight = max(int(m.vis.global_.offheight), height)
    m.vis.headlight.ambient[:] = 0.35
    m.vis.headlight.diffuse[:] = 0.75
    d = mujoco.MjData(m)
    cam = _camera(m, d, result, azimuth, elevation, distance, lookat)
    try:
        with _egl_context_class():
            renderer = mujoco.Renderer(m, height, width)
    except RenderError:
        raise
    except Exception as exc:
        raise RenderError(f"cannot create a headless OpenGL (EGL) context: {exc}") from exc
    scene = renderer.scene
    scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
    frame_t = np.arange(0.0, result.t[-1] + 1e-9, 1.0 / fps)
    rows = np.clip(np.searchsorted(result.t, frame_t + 1e-9, side="right") - 1, 0, None)
    eye = np.eye(3).ravel()
    green = np.array([0.1, 0.85, 0.2, 0.8], dtype=np.float32)
    red = np.array([0.9, 0.15, 0.1, 1.0], dtype=np.float32)
    blue = np.array([0.2, 0.35, 0.95, 1.0], dtype=np.float32)
    try:
        writer = imageio.get_writer(
            str(path),
            format="FFMPEG",  # type: ignore[arg-type]
            mode="I",
            fps=fps,
            codec="libx264",
            pixelformat="yuv420p",
            macro_block_size=2,
            ffmpeg_log_level="error",
        )
    except Exception as exc:
        renderer.close()
        raise RenderError(
            f"cannot open an FFMPEG writer (pip install imageio-ffmpeg): {exc}"
        ) from exc
    try:
        for r in rows:
            d.qpos[:] = result.q[r]
            mujoco.mj_forward(m, d)
            renderer.update_scene(d, cam)
            failed_bodies = {
                int(m.jnt_bodyid[j]): blue if result.locked[r, j] else red
                for j in np.flatnonzero(result.failed[r])
            }
            if failed_bodies:  # tint the links that failed joints move
                for g in range(scene.ngeom):
                    sg = scene.geoms[g]
                    if sg.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                        tint = failed_bodies.get(int(m.geom_bodyid[sg.objid]))
                        if tint is not None:
                            sg.rgba[:] = tint
            if show_reference and scene.ngeom < scene.maxgeom:
                mujoco.mjv_initGeom(
                    scene.geoms[scene.ngeom],
                    int(mujoco.mjtGeom.mjGEOM_SPHERE),
                    np.array([0.025, 0.0, 0.0]),
                    np.asarray(result.x_d[r], dtype=np.float64),
                    eye,
                    green,
                )
                scene.ngeom += 1
            writer.append_data(renderer.render())
    finally:
        writer.close()
        renderer.close()
    return path
