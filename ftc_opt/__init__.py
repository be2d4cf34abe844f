"""ftc_opt: optimisation-centric fault-tolerant control of torque-controlled redundant arms.

The public API, by subpackage: :mod:`ftc_opt.model` (the arm, its state, its symbolic
dynamics, joint selections), :mod:`ftc_opt.indices` (GFS and FS), :mod:`ftc_opt.qp` (QP
problems and backends), :mod:`ftc_opt.control` (the controller interface, the paper's
operational-space controllers, the hierarchical QP), :mod:`ftc_opt.mpc` (the MPC on the
predicted GFS), :mod:`ftc_opt.detection` (failure detection and isolation), :mod:`ftc_opt.sim`
(MuJoCo episodes), :mod:`ftc_opt.trajectories` (hand references) and :mod:`ftc_opt.errors`.
The application (experiments, campaigns, report, CLI) is :mod:`ftc_opt.app`, which the library
never imports.
"""

# Before anything imports numpy: OpenBLAS's kernels pinned, so results do not depend on the CPU.
from . import _blas as _blas  # isort: skip

# Before anything imports mujoco: with an unknown MUJOCO_GL, only rendering fails.
from . import _mujoco_gl as _gl  # noqa: F401  # isort: skip

# proxsuite must be imported through ftc_opt.qp before anything else imports it (directly or via
# qpsolvers): ftc_opt.qp selects proxsuite's placement-independent build, without which QP
# solves are not bit-reproducible (see ftc_opt.qp).
from . import qp as _qp  # noqa: F401  # isort: skip
from .control import (
    CompiledGfsHqp,
    Controller,
    HierarchicalQP,
    HqpSettings,
    HqpStatus,
    OsfController,
    TaskGains,
    gfs_hqp,
)
from .detection import EncoderSensor, FaultIsolator, MomentumObserver, ObservedController
from .errors import FtcError
from .indices import FsIndex, GfsIndex
from .model import (
    JointSelection,
    RobotModel,
    RobotState,
    SymbolicDynamics,
    available_robots,
    load_robot,
)
from .qp import QpProblem, QpSolution, QpStatus, make_backend
from .sim import EpisodeResult, FailureEvent, FailureSchedule, HaltCause, run_episode
from .trajectories import Circle, CosineTravel, QuinticSegments, Regulation, Trajectory

__all__ = [
    "Circle",
    "CompiledGfsHqp",
    "Controller",
    "CosineTravel",
    "EncoderSensor",
    "EpisodeResult",
    "FailureEvent",
    "FailureSchedule",
    "FaultIsolator",
    "FsIndex",
    "FtcError",
    "GfsIndex",
    "HaltCause",
    "HierarchicalQP",
    "HqpSettings",
    "HqpStatus",
    "JointSelection",
    "MomentumObserver",
    "ObservedController",
    "OsfController",
    "QpProblem",
    "QpSolution",
    "QpStatus",
    "QuinticSegments",
    "Regulation",
    "RobotModel",
    "RobotState",
    "SymbolicDynamics",
    "TaskGains",
    "Trajectory",
    "available_robots",
    "gfs_hqp",
    "load_robot",
    "make_backend",
    "run_episode",
]
