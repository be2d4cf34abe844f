"""The project's GFS controller as a preset of the hierarchical QP: :class:`HqpSettings` and
:func:`gfs_hqp` (``hqp_gfs``)."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ...errors import ShapeError
from ...indices import GfsIndex
from ...model.robot import RobotModel
from ..base import TaskGains
from .limits import FailedJointSpeedLimit, JointLimit, Limit, SelfMotionSpeedLimit
from .problems import HeldJoints
from .solver import HierarchicalQP
from .tasks import (
    FailedJointTask,
    GfsTask,
    HandTask,
    JointDampingTask,
    PassiveJointDampingTask,
    Task,
)


@dataclass(frozen=True)
class HqpSettings:
    """Parameters of :func:`gfs_hqp` (units in comments).

    The defaults were chosen once, for both robots, on the ``tuning`` fault campaign by the rule
    of ``experiments/tune_hqp_campaign.py`` (results/tuning/hqp_campaign/chosen.json: the
    preview time, 0.2 s, and no hard box on the failed joints, whose stop is physical;
    results/tuning/hqp_campaign_speed/chosen.json: the self-motion keeps
    the anticipated, failed and degraded joints under 1 rad/s, :class:`SelfMotionSpeedLimit`;
    results/tuning/hqp_campaign_unboxed/chosen.json: two levels, no separate damping level);
    results are reported on the ``standard`` campaign, which has its own seed.

    The levels are hand > GFS: the GFS level minimises ‖G q̈ − c‖² + μ‖q̈ + K_d q̇‖², so its μ
    term (weight ``gfs_levenberg`` ‖G‖²_F) settles the null space the GFS leaves. With
    ``regularisation_level`` a third level, ‖q̈ + K_d q̇ − K_p (q_ref − q)‖² + ε‖Γ‖² (``damping``,
    ``posture_gain``, ``torque_regularisation``), settles it instead, with the GFS level's rows
    kept; ``posture_gain`` and ``torque_regularisation`` act only then, or without the GFS
    level (``gfs_level`` False: hand > damping).
    """

    task: TaskGains = field(default_factory=TaskGains)
    preview_time: float = 0.2  # T_p of the GFS Gauss-Newton step, s
    gfs_reduction: float = 1.0  # α: the GFS level asks ẍ_f⁺ = (1 − α) ẍ_f over the preview, -
    gfs_levenberg: float = 1e-2  # μ of the GFS level, relative to ‖G‖²_F, -
    damping: float = 5.0  # K_d of the GFS level's μ term (and of the damping level), 1/s
    posture_gain: float = 0.0  # K_p of the damping level (if any), 1/s²
    task_levenberg: float = 1e-10  # μ of the hand level's uniqueness damping, -
    torque_regularisation: float = 1e-6  # ε of the damping level (if any), (rad/s²)²/(N m)²
    limit_dt: float = 0.002  # step of the joint-limit bounds, s (the control period)
    brake_acceleration: float = 20.0  # a_brake of the joint-limit bounds, rad/s²
    limit_margin: float = 0.02  # position margin of the hand level's bounds, rad
    self_motion_margin: float = 0.25  # wider margin for the levels below the hand, rad
    gfs_level: bool = True  # False: no GFS level (hand + damping only)
    regularisation_level: bool = False  # True: a third, joint-damping level (one QP more)
    passive_damping: float = 0.0  # K_f of an optional level on failed joints, 1/s; 0: off
    passive_weight: float = 0.0  # w_f: the GFS level's μ term weighs failed joints (1 + w_f), -
    failed_joint_damping: float = 0.0  # K_d of the failed-joint steering level, 1/s
    failed_joint_stiffness: float = 0.0  # K_p of that level, 1/s²; both 0: no such level
    failed_joint_preview: float = 0.2  # preview step of that level's viability bounds, s
    failed_joint_speed: float = 2.5  # speed those bounds keep the failed joints under, rad/s
    failed_joint_brake: float = 5.0  # deceleration those bounds assume, rad/s²
    failed_joint_box: bool = False  # True: a hard limit box on failed joints too
    self_motion_speed: float = float("inf")  # v of SelfMotionSpeedLimit on every joint, rad/s
    anticipated_speed: float = 1.0  # its bound on anticipated, failed and degraded joints, rad/s
    iteration_budget: int = 800  # proxsuite inner iterations shared by one tick's solves
    speed_barrier: float = float("inf")  # v of FailedJointSpeedLimit, rad/s; inf: none
    speed_barrier_rate: float = 10.0  # its γ, 1/s, with γ limit_dt < 1 (hqp_gfs only: the
    # inner HQP of mpc_gfs has its own limits)
    held_speed: float = 0.0  # a free joint slower than this is modelled held (HeldJoints), rad/s
    held_friction: float = 0.0  # the friction band of a held joint's coupling torque, N m (both
    # hqp_gfs only: the inner HQP of mpc_gfs models free joints as free)

    def __post_init__(self) -> None:
        b = self.iteration_budget
        if isinstance(b, bool) or not isinstance(b, int) or b < 1:
            raise ShapeError(f"HqpSettings.iteration_budget must be an int ≥ 1, got {b!r}")
        for name in ("held_speed", "held_friction"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v < float("inf"):
                raise ShapeError(f"HqpSettings.{name} must be finite and ≥ 0 (0: off), got {v!r}")
        for name in ("self_motion_speed", "anticipated_speed", "speed_barrier"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
                raise ShapeError(f"HqpSettings.{name} must be > 0 rad/s (inf: no bound), got {v!r}")
        r = self.speed_barrier_rate
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not 0 < r < float("inf"):
            raise ShapeError(f"HqpSettings.speed_barrier_rate must be finite, > 0 (1/s), got {r!r}")
        if r * self.limit_dt >= 1.0:
            raise ShapeError(
                f"HqpSettings.speed_barrier_rate × limit_dt must be < 1 (a stable barrier), got "
                f"{r!r} × {self.limit_dt!r}"
            )


def gfs_hqp(
    robot: RobotModel,
    anticipated: Iterable[str | int],
    settings: HqpSettings | None = None,
    *,
    weight: ArrayLike | None = None,
    backend: str = "proxsuite",
    gfs_index: GfsIndex | None = None,
) -> HierarchicalQP:
    """The ``hqp_gfs`` controller: levels hand > [failed-joint steering] > [passive] > GFS
    [> damping] (see HqpSettings)."""
    s = settings or HqpSettings()
    index = gfs_index or GfsIndex(robot, list(anticipated), weight=weight)
    limit = JointLimit(
        robot,
        s.limit_dt,
        s.brake_acceleration,
        s.limit_margin,
        s.self_motion_margin,
        actuated_only=not s.failed_joint_box,
    )
    levels: list[list[Task]] = [[HandTask(s.task_levenberg, s.damping)]]
    if s.failed_joint_damping > 0.0 or s.failed_joint_stiffness > 0.0:
        levels.append(
            [
                FailedJointTask(
                    robot,
                    s.failed_joint_damping,
                    s.failed_joint_stiffness,
                    s.failed_joint_preview,
                    s.failed_joint_speed,
                    s.failed_joint_brake,
                    s.limit_margin,
                )
            ]
        )
    if s.passive_damping > 0.0:
        levels.append([PassiveJointDampingTask(robot.nq, s.passive_damping)])
    if s.gfs_level:
        levels.append(
            [
                GfsTask(
                    index,
                    s.preview_time,
                    s.gfs_reduction,
                    s.gfs_levenberg,
                    s.damping,
                    s.passive_weight,
                )
            ]
        )
    if s.regularisation_level or not s.gfs_level:
        levels.append(
            [JointDampingTask(robot.nq, s.damping, s.posture_gain, s.torque_regularisation)]
        )
    limits: list[Limit] = [limit]
    if np.isfinite(s.self_motion_speed) or np.isfinite(s.anticipated_speed):
        limits.append(
            SelfMotionSpeedLimit(
                robot,
                s.self_motion_speed,
                index.selection.failed,
                s.anticipated_speed,
                s.limit_dt,
                s.brake_acceleration,
            )
        )
    if np.isfinite(s.speed_barrier):
        limits.append(FailedJointSpeedLimit(robot, s.speed_barrier, s.speed_barrier_rate))
    ctrl = HierarchicalQP(
        robot,
        levels,
        limits,
        gains=s.task,
        backend=backend,
        name="hqp_gfs",
        iteration_budget=s.iteration_budget,
        held=HeldJoints(s.held_speed, s.held_friction),
    )
    ctrl.anticipated = index.selection
    return ctrl
