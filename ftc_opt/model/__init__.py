"""The arm: its models, its per-tick state, its symbolic dynamics and joint selections.

* :mod:`.robot`: :class:`RobotModel` (a reduced Pinocchio model and a MuJoCo model of the same
  arm from one URDF or MJCF) and :func:`load_robot` for the shipped robots.
* :mod:`.paths`: where model files are (shipped models, ``package://`` URIs).
* :mod:`.mujoco_build`: the MuJoCo model with torque motors built from the same source.
* :mod:`.state`: :class:`RobotState`, the numeric dynamics terms of one tick.
* :mod:`.symbolic`: :class:`SymbolicDynamics`, the CasADi mirror of the dynamics.
* :mod:`.selection`: :class:`JointSelection`, which joints act, are locked or are weakened.
"""

from .robot import ROBOTS_DIR, JointInfo, RobotModel, available_robots, load_robot
from .selection import JointSelection
from .state import RobotState
from .symbolic import SymbolicDynamics

__all__ = [
    "ROBOTS_DIR",
    "JointInfo",
    "JointSelection",
    "RobotModel",
    "RobotState",
    "SymbolicDynamics",
    "available_robots",
    "load_robot",
]
