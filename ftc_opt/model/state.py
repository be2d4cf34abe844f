"""Per-tick numeric dynamics, computed once with Pinocchio and cached for every consumer.

Symbols follow the paper: A (k x k joint-space inertia with armature), b (Coriolis and
centrifugal torques), g (gravity torques), so that b + g is Pinocchio's ``nonLinearEffects``;
J (3 x k translational Jacobian of the end-effector point, world-aligned axes), J̇q̇ (classical
acceleration of that point at q̈ = 0, m/s^2), x (position, m) and ẋ = J q̇ (m/s).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .._validate import as_vector
from .robot import RobotModel

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class RobotState:
    """Dynamics terms of one robot at one state (q, q̇), refreshed by :meth:`update`.

    Arrays returned by the properties are owned by this object and overwritten at the next
    :meth:`update`; copy them to keep them. ``A_inv`` is computed lazily, once per update.
    """

    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot
        self._model = robot.model
        self._data = robot.model.createData()
        k = robot.nq
        self.k = k
        self._fid = robot.ee_frame_id
        self._zero = np.zeros(k)
        self.q = np.zeros(k)
        self.qd = np.zeros(k)
        self.A = np.zeros((k, k))
        self.b = np.zeros(k)
        self.g = np.zeros(k)
        self.h = np.zeros(k)  # b + g
        self.J = np.zeros((3, k))
        self.Jdqd = np.zeros(3)
        self.x = np.zeros(3)
        self.xd = np.zeros(3)
        self._A_inv = np.zeros((k, k))
        self._A_inv_valid = False
        self.tick = -1
        self.tau_measured: NDArray[np.float64] | None = None
        """Joint torques measured by torque sensors at this tick (N m), set by whoever feeds
        the state (the episode runner, when its sensor measures torque); None without them."""
        # Pinocchio fills the upper triangle of M and M⁻¹: the strict lower one is copied from it
        self._lower = np.tril(np.ones((k, k), dtype=bool), -1)

    def update(self, q: ArrayLike, qd: ArrayLike) -> RobotState:
        """Recompute every term at (q, q̇); raises ShapeError / NonFiniteError on bad input."""
        q_ = as_vector(q, self.k, "q")
        qd_ = as_vector(qd, self.k, "qd")
        m, d = self._model, self._data
        self.q[:] = q_
        self.qd[:] = qd_
        pin.crba(m, d, q_)
        A = d.M
        self.A[:] = A
        np.copyto(self.A, A.T, where=self._lower)
        self.h[:] = pin.nonLinearEffects(m, d, q_, qd_)
        self.g[:] = pin.computeGeneralizedGravity(m, d, q_)
        np.subtract(self.h, self.g, out=self.b)
        pin.forwardKinematics(m, d, q_, qd_, self._zero)
        self.x[:] = pin.updateFramePlacement(m, d, self._fid).translation
        self.Jdqd[:] = pin.getFrameClassicalAcceleration(m, d, self._fid, _LWA).linear
        pin.computeJointJacobians(m, d)  # from the placements forwardKinematics computed
        self.J[:] = pin.getFrameJacobian(m, d, self._fid, _LWA)[:3]
        np.dot(self.J, qd_, out=self.xd)
        self._A_inv_valid = False
        self.tick += 1
        return self

    @property
    def A_inv(self) -> NDArray[np.float64]:
        """A⁻¹ (from Pinocchio's ABA-based ``computeMinverse``), cached for this tick."""
        if not self._A_inv_valid:
            Minv = pin.computeMinverse(self._model, self._data, self.q)
            self._A_inv[:] = Minv
            np.copyto(self._A_inv, Minv.T, where=self._lower)
            self._A_inv_valid = True
        return self._A_inv
