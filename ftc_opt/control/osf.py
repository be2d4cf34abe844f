"""The paper's controllers: operational-space formulation (OSF) with self-motion torques.

Before a failure (all joints actuated), the paper's eq. [16]:

    Γ = Jᵀ Λ (ẍ* − J̇q̇) + Nᵀ Γ_f + b + g,                       Nᵀ = I − Jᵀ J̄ᵀ

During a free-swinging failure of the joints outside S, [17]:

    Γ = Sᵀ { M_a# Λ (ẍ* − J̇q̇) + N_aᵀ S Γ_f + S̄ᵀ (b + g) }

so Γ is exactly zero on the failed joints. (The paper writes Λ ẍ*; subtracting J̇q̇ makes the
closed loop ẍ = ẍ* exactly under full actuation, consistent with q̈* = J̄ (ẍ* − J̇q̇) in the GFS.)
The controller switches between the two forms whenever the actuation selection changes.

Locked (braked) joints do not move: both forms are then those of the reduced arm, with the
constrained inverse inertia Ā⁻¹ (:func:`~ftc_opt.control.operational.constrained_inverse_inertia`)
in place of A⁻¹ and zero torque commanded at the locked joints (the brake carries theirs). A
degraded actuator that delivers a fraction s of its command is commanded Γ / s.

Self-motion torque Γ_f (one :class:`SelfMotion` per method):

* :class:`NoSelfMotion` (``osf``): Γ_f = 0
* :class:`NullSpaceDamping` (``osf_damping``): Γ_f = −k_d q̇
* :class:`IndexGradient` with an FS index (``osf_fs``): Γ_f = −k ∂f_g/∂q − d q̇
* :class:`IndexGradient` with the GFS (``osf_gfs``): Γ_f = −k_𝓕 ∂𝓕/∂q − d q̇, the gradient either
  exact (compiled CasADi) or by forward differences with Pinocchio as in the paper; q̇ and ẍ*
  are held fixed while differentiating in q.

Singular postures. Where the hand Jacobian loses rank (a fully stretched arm) Λ = (J A⁻¹ Jᵀ)⁻¹
does not exist; there the controller uses the damped inverse (J A⁻¹ Jᵀ + δ I)⁻¹ (and the same for
M_a W⁻¹ M_aᵀ under failure; δ of :func:`~ftc_opt.indices.damped_inverse`) instead of failing,
and an index whose value or gradient is not finite contributes no gradient torque. Either case
is reported in ``status`` (``"ok"`` otherwise) and counted in ``singular_ticks``. The 3-D hand
task needs at least 3 joints (:class:`~ftc_opt.errors.ModelError` at construction).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ..errors import ModelError, UnknownNameError
from ..indices import QuadraticIndex, damped_inverse
from ..model.robot import RobotModel
from ..model.selection import JointSelection
from ..model.state import RobotState
from ..trajectories import TaskReference
from .base import Controller, TaskGains
from .operational import OperationalSpace, UnderactuatedSpace, constrained_inverse_inertia


class SelfMotion:
    """Self-motion torque Γ_f (N m, k-vector) projected into the task's null space."""

    name = "none"

    def torque(self, st: RobotState, xdd_star: NDArray[np.float64]) -> NDArray[np.float64]:
        raise NotImplementedError


class NoSelfMotion(SelfMotion):
    """Γ_f = 0."""

    name = "none"

    def __init__(self, k: int) -> None:
        self._zero = np.zeros(k)

    def torque(self, st: RobotState, xdd_star: NDArray[np.float64]) -> NDArray[np.float64]:
        return self._zero


class NullSpaceDamping(SelfMotion):
    """Γ_f = −k_d q̇ (k_d in N m s/rad)."""

    name = "damping"

    def __init__(self, kd: float) -> None:
        self.kd = float(kd)

    def torque(self, st: RobotState, xdd_star: NDArray[np.float64]) -> NDArray[np.float64]:
        return -self.kd * st.qd


class IndexGradient(SelfMotion):
    """Γ_f = −k ∂index/∂q (q̇, ẍ* fixed) − d q̇, gradient exact or by forward differences.

    ``gain`` k has units N m per index unit per rad; ``damping`` d is N m s/rad. ``max_torque``
    clips ‖Γ_f‖∞ (N m) so that a steep index far from its optimum cannot saturate the joints.
    """

    def __init__(
        self,
        index: QuadraticIndex,
        gain: float,
        damping: float = 0.0,
        gradient: Literal["exact", "fd"] = "exact",
        fd_step: float = 1e-6,
        max_torque: float = np.inf,
    ) -> None:
        if gradient not in ("exact", "fd"):
            raise UnknownNameError("gradient", gradient, ["exact", "fd"])
        self.index = index
        self.gain = float(gain)
        self.damping = float(damping)
        self.gradient = gradient
        self.fd_step = fd_step
        self.max_torque = float(max_torque)
        self.name = f"{index.kind}_{gradient}"
        self._scratch = RobotState(index.robot)
        self._out = np.zeros(index.k)
        self.value = 0.0
        self.finite = True  # False when the last index value or gradient was not finite

    def torque(self, st: RobotState, xdd_star: NDArray[np.float64]) -> NDArray[np.float64]:
        if self.gradient == "exact":
            value, grad = self.index.value_and_gradient(st.q, st.qd, xdd_star)
        else:
            value, grad = self.index.fd_gradient(self._scratch, st.q, st.qd, xdd_star, self.fd_step)
        self.value = value
        self.finite = math.isfinite(value) and math.isfinite(float(grad.sum()))
        if not self.finite:  # singular posture: no gradient torque, damping only
            self._out[:] = 0.0
            self._out -= self.damping * st.qd
            return self._out
        np.multiply(-self.gain, grad, out=self._out)
        if np.isfinite(self.max_torque):
            np.clip(self._out, -self.max_torque, self.max_torque, out=self._out)
        self._out -= self.damping * st.qd
        return self._out


def damped_spaces(
    st: RobotState, actuation: JointSelection, Ainv: NDArray[np.float64] | None = None
) -> tuple[OperationalSpace, UnderactuatedSpace | None]:
    """:class:`OperationalSpace` and (under failure) :class:`UnderactuatedSpace` with the damped
    inverse of :func:`~ftc_opt.indices.damped_inverse` for Λ and (M_a W⁻¹ M_aᵀ)⁻¹: finite where
    the hand Jacobian is singular. ``Ainv`` replaces A⁻¹ (locked joints)."""
    Ainv = st.A_inv if Ainv is None else Ainv
    AinvJT = Ainv @ st.J.T
    Lam = damped_inverse(st.J @ AinvJT)
    Jbar = AinvJT @ Lam
    mu = np.asarray(Jbar.T @ st.b - Lam @ st.Jdqd, dtype=np.float64)
    NT = np.eye(st.k) - st.J.T @ Jbar.T
    osf = OperationalSpace(Lam, Jbar, mu, Jbar.T @ st.g, NT)
    if not actuation.failed:
        return osf, None
    S = actuation.S
    W = S @ Ainv @ S.T
    Winv = np.linalg.inv(W)  # W is a principal block of A⁻¹: always invertible
    SbarT = Winv @ S @ Ainv
    Ma = Jbar.T @ S.T
    Ma_pinv = Winv @ Ma.T @ damped_inverse(Ma @ Winv @ Ma.T)
    NaT = np.eye(S.shape[0]) - Ma_pinv @ Ma
    return osf, UnderactuatedSpace(S, W, SbarT, S.T @ SbarT, Ma, Ma_pinv, NaT)


class OsfController(Controller):
    """[16] under full actuation and [17] under failure, with a chosen self-motion torque."""

    def __init__(
        self,
        robot: RobotModel,
        self_motion: SelfMotion | None = None,
        gains: TaskGains | None = None,
        name: str = "osf",
    ) -> None:
        if robot.nq < 3:
            raise ModelError(
                f"the operational-space controller needs at least 3 joints for the 3-D hand "
                f"task; {robot.name} has {robot.nq}: {list(robot.joint_names)}"
            )
        super().__init__(robot, gains)
        self.self_motion = self_motion or NoSelfMotion(robot.nq)
        self.name = name
        self.status = "ok"
        self.singular_ticks = 0
        if isinstance(self.self_motion, IndexGradient):
            self.anticipated = self.self_motion.index.selection
        self._a = np.zeros(3)
        self._Ainv_locked = np.zeros((robot.nq, robot.nq))

    def compute(
        self, st: RobotState, ref: TaskReference, actuation: JointSelection, t: float
    ) -> NDArray[np.float64]:
        xdd = self.task_acceleration(st, ref)
        np.subtract(xdd, st.Jdqd, out=self._a)
        gamma_f = self.self_motion.torque(st, xdd)
        Ainv = None
        if actuation.locked:
            Ainv = constrained_inverse_inertia(st, actuation.locked, self._Ainv_locked)
        try:
            osf = OperationalSpace.of(st, Ainv)
            ua = UnderactuatedSpace.of(st, actuation, osf, Ainv) if actuation.failed else None
            self.status = "ok"
        except np.linalg.LinAlgError:
            osf, ua = damped_spaces(st, actuation, Ainv)
            self.status = "singular: damped inverse of J A⁻¹ Jᵀ (hand Jacobian lost rank)"
            self.singular_ticks += 1
        if isinstance(self.self_motion, IndexGradient) and not self.self_motion.finite:
            self.status = f"{self.self_motion.index.kind} not finite: no gradient torque"
            self.singular_ticks += 1
        F = osf.Lambda @ self._a
        if ua is None:
            self.tau[:] = st.J.T @ F + osf.NT @ gamma_f + st.h
            if actuation.scale:  # a degraded actuator delivers s of its command
                self.tau /= actuation.torque_scale
            return self.tau
        act = list(actuation.actuated)
        self.tau[:] = 0.0
        self.tau[act] = ua.Ma_pinv @ F + ua.NaT @ gamma_f[act] + ua.SbarT @ st.h
        if actuation.scale:  # a degraded actuator delivers s of its command
            self.tau[act] /= actuation.torque_scale[act]
        return self.tau
