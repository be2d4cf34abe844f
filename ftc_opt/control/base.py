"""The controller interface shared by every method (paper baselines, HQP, MPC).

A controller maps (state, hand reference, which joints are actuated now) to joint torques:

    tau = controller.compute(state, reference, actuation, t)

``actuation`` is the :class:`~ftc_opt.model.selection.JointSelection` whose ``failed`` joints have
no torque *now* (oracle knowledge from the failure schedule, as in the paper's experiments). The
returned torque must be exactly 0 on those joints. After each call ``xdd_star`` holds the task
acceleration reference ẍ* the controller used (m/s^2), which episodes log and use to evaluate 𝓕;
``anticipated`` is the selection whose failure the controller guards against (or None).

A controller whose :attr:`Controller.takes_torque_demand` is True also honours
``set_torque_demand(joint, torque)`` (a torque asked of one actuated joint within the hand
task's null space, :meth:`~ftc_opt.control.hqp.HierarchicalQP.set_torque_demand`): the active
fault probe of :mod:`ftc_opt.detection` drives it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..model.robot import RobotModel
from ..model.selection import JointSelection
from ..model.state import RobotState
from ..trajectories import TaskReference


@dataclass(frozen=True)
class TaskGains:
    """PD gains of the hand task, ẍ* = k_p (x_d − x) + k_v (ẋ_d − ẋ) + ẍ_d (1/s^2, 1/s)."""

    kp: float = 400.0
    kv: float = 40.0


class Controller(ABC):
    """Base class of every controller; see the module docstring for the contract."""

    name: str = "controller"

    @property
    def takes_torque_demand(self) -> bool:
        """Whether ``set_torque_demand`` acts on this controller's command (False here)."""
        return False

    def __init__(self, robot: RobotModel, gains: TaskGains | None = None) -> None:
        self.robot = robot
        self.k = robot.nq
        self.gains = gains or TaskGains()
        self.xdd_star = np.zeros(3)
        self.tau = np.zeros(self.k)
        self.anticipated: JointSelection | None = None

    def reset(self, q0: NDArray[np.float64]) -> None:
        """Forget any internal state (warm starts, filters) before an episode starting at q0."""
        self.xdd_star[:] = 0.0
        self.tau[:] = 0.0

    def task_acceleration(self, st: RobotState, ref: TaskReference) -> NDArray[np.float64]:
        """ẍ* = k_p (x_d − x) + k_v (ẋ_d − ẋ) + ẍ_d, written into ``self.xdd_star``."""
        g = self.gains
        np.multiply(g.kp, ref.x - st.x, out=self.xdd_star)
        self.xdd_star += g.kv * (ref.xd - st.xd)
        self.xdd_star += ref.xdd
        return self.xdd_star

    @abstractmethod
    def compute(
        self, st: RobotState, ref: TaskReference, actuation: JointSelection, t: float
    ) -> NDArray[np.float64]:
        """Joint torques (N m), exactly 0 on ``actuation.failed``."""
