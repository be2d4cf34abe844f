"""Brakes for ``mode="locked"`` failures: hold the locked joints at zero velocity.

``lock_method="exact"`` (default, :class:`_ExactBrake`) applies, through
``MjData.qfrc_applied`` between ``mj_step1`` and ``mj_step2``, the joint-space constraint torque
λ that makes the velocity of the locked joints exactly zero after the step, given MuJoCo's own
mass matrix and its implicit-damping integration (v⁺ = v + h (M + h D)⁻¹ f for the Euler and
implicitfast integrators): a hard brake that stops the joint within one physics step and then
holds its position to round-off, with the other joints moving as in the model with that joint
welded.

``lock_method="equality"`` (:class:`_EqualityBrake`) uses MuJoCo joint equality constraints
instead (activated through ``MjData.eq_active``, target set to the position at engagement); it
needs the MjModel to carry one inactive one-joint equality per arm joint, which
:class:`~ftc_opt.model.robot.RobotModel` does not add today, and MuJoCo enforces it softly
(``solref``).

Both have the same interface: ``set_locked(joints)`` when the locked set changes (after
``mj_step1``), ``before_step2()`` before every ``mj_step2``, and ``torque(out)`` after it: the
torque (N m) each locked joint's brake applied in that step, 0 on the other joints.
"""

from __future__ import annotations

from typing import Literal

import mujoco
import numpy as np
from numpy.typing import NDArray

from ..errors import ModelError, UnknownNameError
from ..model.robot import RobotModel

__all__ = ["LOCK_METHODS", "Brake", "LockMethod", "make_brake"]

LockMethod = Literal["exact", "equality"]
LOCK_METHODS: tuple[str, ...] = ("exact", "equality")
"""Valid ``lock_method`` values of :func:`~ftc_opt.sim.runner.run_episode`."""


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

    def torque(self, out: NDArray[np.float64]) -> None:
        """The brakes' torque of the last step: λ on the locked joints, 0 elsewhere."""
        out[:] = self.d.qfrc_applied[: out.shape[0]]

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

    def torque(self, out: NDArray[np.float64]) -> None:
        """The constraint torque of the last step on the locked joints (the equality's, with
        any joint-limit force there), 0 elsewhere."""
        out[:] = 0.0
        for j in self.locked:
            out[j] = self.d.qfrc_constraint[j]


Brake = _ExactBrake | _EqualityBrake


def check_lock_method(lock_method: str) -> None:
    """:class:`~ftc_opt.errors.UnknownNameError` (listing the valid ones) for a bad method."""
    if lock_method not in LOCK_METHODS:
        raise UnknownNameError("lock method", lock_method, LOCK_METHODS)


def make_brake(
    lock_method: str,
    robot: RobotModel,
    m: mujoco.MjModel,
    d: mujoco.MjData,
    applied: NDArray[np.float64],
) -> Brake:
    """The brake of ``lock_method`` on the private (m, d); ``applied`` is the ctrl torque buffer."""
    check_lock_method(lock_method)
    return _ExactBrake(m, d, applied) if lock_method == "exact" else _EqualityBrake(robot, m, d)
