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
_F64 = np.dtype(np.float64)


class RobotState:
    """Dynamics terms of one robot at one state (q, q̇), refreshed by :meth:`update`.

    Arrays returned by the properties are owned by this object and overwritten at the next
    :meth:`update`; copy them to keep them. ``g``, ``b`` and ``A_inv`` are computed lazily, at
    their first reading after an update (most controllers need only h = b + g).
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
        self._b = np.zeros(k)
        self._g = np.zeros(k)
        self._g_valid = False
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
        # Pinocchio fills the upper triangle of M and M⁻¹: A[i, j] = M[min(i, j), max(i, j)],
        # read from the matrix's flattened transpose (its column-major buffer) in one take
        i, j = np.indices((k, k))
        self._upper_of = np.minimum(i, j) + k * np.maximum(i, j)
        self._shape = (k,)
        self._finite = np.zeros(k, dtype=bool)

    def update(self, q: ArrayLike, qd: ArrayLike) -> RobotState:
        """Recompute every term at (q, q̇); raises ShapeError / NonFiniteError on bad input."""
        q_, qd_ = self._vector(q, "q"), self._vector(qd, "qd")
        m, d = self._model, self._data
        self.q[:] = q_
        self.qd[:] = qd_
        pin.crba(m, d, q_)
        self._symmetric(d.M, self.A)
        self.h[:] = pin.nonLinearEffects(m, d, q_, qd_)
        pin.forwardKinematics(m, d, q_, qd_, self._zero)
        self.x[:] = pin.updateFramePlacement(m, d, self._fid).translation
        self.Jdqd[:] = pin.getFrameClassicalAcceleration(m, d, self._fid, _LWA).linear
        pin.computeJointJacobians(m, d)  # from the placements forwardKinematics computed
        self.J[:] = pin.getFrameJacobian(m, d, self._fid, _LWA)[:3]
        np.dot(self.J, qd_, out=self.xd)
        self._g_valid = False
        self._A_inv_valid = False
        self.tick += 1
        return self

    def _vector(self, value: ArrayLike, name: str) -> NDArray[np.float64]:
        """``value`` checked as :func:`~ftc_opt._validate.as_vector` does, with a shorter path
        for a float64 vector of the right shape (its finite entries counted into a buffer)."""
        if (
            type(value) is np.ndarray
            and value.dtype is _F64
            and value.shape == self._shape
            and np.count_nonzero(np.isfinite(value, out=self._finite)) == self.k
        ):
            return value
        return as_vector(value, self.k, name)

    def _symmetric(self, upper: NDArray[np.float64], out: NDArray[np.float64]) -> None:
        """``out`` = the symmetric matrix whose upper triangle is ``upper``'s (Pinocchio's M or
        M⁻¹, a view of its column-major buffer, which ``upper.T`` flattens without a copy)."""
        np.take(upper.T.reshape(-1), self._upper_of, out=out)

    def _gravity(self) -> None:
        """g(q) and b = h − g, once per update."""
        self._g[:] = pin.computeGeneralizedGravity(self._model, self._data, self.q)
        np.subtract(self.h, self._g, out=self._b)
        self._g_valid = True

    @property
    def g(self) -> NDArray[np.float64]:
        """Gravity torques g(q) (N m; Pinocchio's ``computeGeneralizedGravity``)."""
        if not self._g_valid:
            self._gravity()
        return self._g

    @property
    def b(self) -> NDArray[np.float64]:
        """Coriolis and centrifugal torques b(q, q̇) = h − g (N m)."""
        if not self._g_valid:
            self._gravity()
        return self._b

    @property
    def A_inv(self) -> NDArray[np.float64]:
        """A⁻¹ (from Pinocchio's ABA-based ``computeMinverse``), cached for this tick."""
        if not self._A_inv_valid:
            self._symmetric(pin.computeMinverse(self._model, self._data, self.q), self._A_inv)
            self._A_inv_valid = True
        return self._A_inv
