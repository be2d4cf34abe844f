"""Hierarchical QP control: tasks (:mod:`.tasks`), limits (:mod:`.limits`) and the lexicographic
solver (:mod:`.solver`), composed like an IK library composes tasks and limits.

``HierarchicalQP(robot, levels=[[task, ...], ...], limits=[...])`` keeps the dynamics and the
zero torque of the failed joints built in. :func:`gfs_hqp` is the project's GFS controller
(``hqp_gfs``): hand task > GFS Gauss-Newton reduction (with a joint-damping regularisation),
within viable joint-limit acceleration bounds and a speed limit on the self-motion.
"""

from __future__ import annotations

from .compiled_gfs import CompiledGfsHqp, check_supported
from .limits import (
    FailedJointSpeedLimit,
    JointLimit,
    Limit,
    SelfMotionSpeedLimit,
    joint_limit_acceleration_bounds,
)
from .preset import HqpSettings, gfs_hqp
from .problems import HeldJoints, TorqueDemand
from .solver import HierarchicalQP, HqpResult, HqpStatus, LevelResult
from .tasks import (
    FailedJointTask,
    GfsTask,
    HandTask,
    JointDampingTask,
    JointTrajectoryTask,
    PassiveJointDampingTask,
    Task,
    TaskTerms,
    TickContext,
)

__all__ = [
    "CompiledGfsHqp",
    "FailedJointSpeedLimit",
    "FailedJointTask",
    "GfsTask",
    "HandTask",
    "HeldJoints",
    "HierarchicalQP",
    "HqpResult",
    "HqpSettings",
    "HqpStatus",
    "JointDampingTask",
    "JointLimit",
    "JointTrajectoryTask",
    "LevelResult",
    "Limit",
    "PassiveJointDampingTask",
    "SelfMotionSpeedLimit",
    "Task",
    "TaskTerms",
    "TickContext",
    "TorqueDemand",
    "check_supported",
    "gfs_hqp",
    "joint_limit_acceleration_bounds",
]
