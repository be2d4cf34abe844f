"""The halting rule: when an episode stops, and how the stop is recorded.

After every physics step the runner checks, on the true MuJoCo state:

* a non-finite joint position or velocity (:attr:`HaltCause.NON_FINITE`);
* the hand (MuJoCo site ``ee``) more than :data:`HALT_TRACKING_ERROR` = 0.10 m from its
  reference at that instant (:attr:`HaltCause.TRACKING_ERROR`);
* a failed or degraded joint faster than :data:`HALT_FAILED_JOINT_SPEED` = 3 rad/s
  (:attr:`HaltCause.FAILED_JOINT_SPEED`; free, locked and degraded joints are watched);
* any joint more than :data:`HALT_JOINT_LIMIT_MARGIN` = 0.05 rad past a position limit
  (:attr:`HaltCause.JOINT_LIMIT`),

in that order. A non-finite command halts with ``NON_FINITE`` too, an exception raised by the
controller with ``CONTROLLER_ERROR`` and one raised by MuJoCo (or the 𝓕 logging) with
``SIMULATOR_ERROR``. A halt is recorded as ``{"t", "cause"}`` (:func:`halt_record`), with
``"exception": {"type", "message"}`` when an exception ended the episode.
"""

from __future__ import annotations

import enum
import math
from typing import Any

import mujoco
import numpy as np

from ..model.robot import RobotModel
from ..trajectories import TaskReference, Trajectory

__all__ = [
    "HALT_FAILED_JOINT_SPEED",
    "HALT_JOINT_LIMIT_MARGIN",
    "HALT_TRACKING_ERROR",
    "HaltCause",
    "HaltRule",
    "halt_record",
]

HALT_TRACKING_ERROR = 0.10
"""Halting threshold on the hand-to-reference distance (m)."""
HALT_FAILED_JOINT_SPEED = 3.0
"""Halting threshold on the speed of a failed joint (rad/s, or m/s for a prismatic joint)."""
HALT_JOINT_LIMIT_MARGIN = 0.05
"""Halting threshold on the excursion past a position limit (rad or m)."""


class HaltCause(enum.StrEnum):
    """Why an episode halted (the value is what result files store in ``halt["cause"]``)."""

    TRACKING_ERROR = "tracking_error"  # hand more than 0.10 m from its reference
    FAILED_JOINT_SPEED = "failed_joint_speed"  # a failed or degraded joint faster than 3 rad/s
    JOINT_LIMIT = "joint_limit"  # a joint more than 0.05 rad past a position limit
    NON_FINITE = "non_finite"  # state or command not finite
    CONTROLLER_ERROR = "controller_error"  # the controller raised or returned a bad command
    SIMULATOR_ERROR = "simulator_error"  # the simulator (or the 𝓕 logging) raised


def halt_record(t: float, cause: HaltCause, exc: BaseException | None = None) -> dict[str, Any]:
    """The ``halt`` entry of a log: ``{"t", "cause"}`` plus ``"exception"`` if one ended it."""
    out: dict[str, Any] = {"t": round(t, 9), "cause": cause.value}
    if exc is not None:
        out["exception"] = {"type": type(exc).__name__, "message": str(exc)[:500]}
    return out


class HaltRule:
    """The rule of the module docstring on live MuJoCo data (no allocation per check).

    Reads ``d.qpos``, ``d.qvel`` and the hand site of ``d`` in place; the reference at time t is
    sampled into ``ref`` (the runner's reference buffer, which the controller then reads).
    """

    def __init__(
        self,
        robot: RobotModel,
        d: mujoco.MjData,
        trajectory: Trajectory,
        ref: TaskReference,
    ) -> None:
        lo, hi = robot.q_min, robot.q_max
        bounded = np.isfinite(lo) & np.isfinite(hi)
        self._mid = np.where(bounded, 0.5 * (lo + hi), 0.0)
        self._thr = np.where(bounded, 0.5 * (hi - lo) + HALT_JOINT_LIMIT_MARGIN, np.inf)
        self._buf_k = np.zeros(robot.nq)
        self._buf_3 = np.zeros(3)
        self._qpos, self._qvel = d.qpos, d.qvel
        self._ee_pos = d.site_xpos[robot.ee_site_id]
        self._track2 = HALT_TRACKING_ERROR**2
        self._trajectory = trajectory
        self._ref = ref

    def check(self, watched: tuple[int, ...], t: float) -> HaltCause | None:
        """The first cause that holds now (after ``mj_step1``), or None; ``watched`` are the
        joints under the failed-joint speed rule."""
        qpos, qvel, buf_k, buf_3 = self._qpos, self._qvel, self._buf_k, self._buf_3
        np.subtract(qpos, self._mid, out=buf_k)
        np.abs(buf_k, out=buf_k)
        np.subtract(buf_k, self._thr, out=buf_k)
        past = buf_k.max()  # NaN if qpos is not finite
        vv = float(np.dot(qvel, qvel))  # inf or NaN if qvel is not finite (or absurdly large)
        if not (math.isfinite(past) and math.isfinite(vv)):
            return HaltCause.NON_FINITE
        self._trajectory.sample(t, self._ref)
        np.subtract(self._ee_pos, self._ref.x, out=buf_3)
        if not float(np.dot(buf_3, buf_3)) <= self._track2:
            return HaltCause.TRACKING_ERROR
        for j in watched:
            if abs(qvel[j]) > HALT_FAILED_JOINT_SPEED:
                return HaltCause.FAILED_JOINT_SPEED
        if past > 0.0:
            return HaltCause.JOINT_LIMIT
        return None
