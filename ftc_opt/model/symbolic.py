"""CasADi (SX) mirror of the rigid-body dynamics of a ``pin.Model``.

PyPI's ``pin`` wheel ships no ``pinocchio.casadi``, so the symbolic layer is built here from the
model's joint placements, joint axes and link inertias, with Pinocchio's conventions: spatial
motion vectors are ``[linear; angular]`` expressed in the moving link frame, forces likewise.

* ``A(q)``: composite-rigid-body algorithm plus armature on the diagonal (kg m^2).
* ``h(q, q̇) = b + g``: recursive Newton-Euler with q̈ = 0 (N m); ``g(q)``: with q̇ = 0.
* ``x(q)``: end-effector point in the world (m); ``J(q) = ∂x/∂q``; ``J̇q̇ = ∂(J q̇)/∂q · q̇``,
  the classical acceleration at q̈ = 0.

Every quantity is verified against Pinocchio's numerics in ``tests/test_symbolic.py``.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import casadi as ca
import numpy as np
import pinocchio as pin

from ..errors import ModelError
from .robot import RobotModel

_AXES = {
    "JointModelRX": ("revolute", (1.0, 0.0, 0.0)),
    "JointModelRY": ("revolute", (0.0, 1.0, 0.0)),
    "JointModelRZ": ("revolute", (0.0, 0.0, 1.0)),
    "JointModelPX": ("prismatic", (1.0, 0.0, 0.0)),
    "JointModelPY": ("prismatic", (0.0, 1.0, 0.0)),
    "JointModelPZ": ("prismatic", (0.0, 0.0, 1.0)),
}


def _skew(v: ca.SX) -> ca.SX:
    return ca.vertcat(
        ca.horzcat(0, -v[2], v[1]),
        ca.horzcat(v[2], 0, -v[0]),
        ca.horzcat(-v[1], v[0], 0),
    )


def _joint_axis(joint: pin.JointModel) -> tuple[str, np.ndarray]:
    short = joint.shortname()
    if short in _AXES:
        kind, axis = _AXES[short]
        return kind, np.asarray(axis)
    jm = joint.extract() if hasattr(joint, "extract") else joint
    if short == "JointModelRevoluteUnaligned":
        return "revolute", np.asarray(jm.axis, dtype=float).ravel()
    if short == "JointModelPrismaticUnaligned":
        return "prismatic", np.asarray(jm.axis, dtype=float).ravel()
    raise ModelError(f"symbolic layer does not support joint type {short}")


def _axis_rotation(axis: np.ndarray, s: ca.SX, c: ca.SX) -> ca.SX:
    """Rodrigues rotation about a unit (numeric) axis, with sin/cos given; exploits zeros."""
    a = axis / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    K2 = K @ K
    R = ca.SX(3, 3)
    for i in range(3):
        for j in range(3):
            e = float(i == j)
            R[i, j] = e + s * K[i, j] + (1 - c) * K2[i, j]
    return R


@dataclass(frozen=True)
class _Link:
    parent: int  # index in the joint list, -1 for the root
    R0: np.ndarray  # joint placement rotation (parent -> joint frame)
    p0: np.ndarray  # joint placement translation
    kind: str
    axis: np.ndarray
    I6: np.ndarray  # spatial inertia at the joint frame, [lin; ang] ordering


class SymbolicDynamics:
    """Symbolic (CasADi SX) dynamics of a :class:`RobotModel`.

    Construct once; the symbols ``q`` and ``qd`` and the expressions ``A``, ``h``, ``g``, ``x``,
    ``J``, ``Jdqd`` are attributes, and :meth:`terms` rebuilds them on other symbols (e.g. on
    the decision variables of an optimal control problem).
    """

    def __init__(self, robot: RobotModel) -> None:
        model = robot.model
        self._robot = weakref.ref(robot)  # weak: caches keyed by the robot can let it go
        self.k = model.nq
        self._gravity = np.asarray(model.gravity.linear, dtype=float).copy()
        self._armature = np.asarray(model.armature, dtype=float).copy()
        links = []
        for i in range(1, model.njoints):
            kind, axis = _joint_axis(model.joints[i])
            pl = model.jointPlacements[i]
            inert = model.inertias[i]
            links.append(
                _Link(
                    parent=model.parents[i] - 1,
                    R0=np.asarray(pl.rotation).copy(),
                    p0=np.asarray(pl.translation).copy(),
                    kind=kind,
                    axis=axis,
                    I6=np.asarray(inert.matrix()).copy(),
                )
            )
            if model.joints[i].idx_q != i - 1:
                raise ModelError("joints must be ordered with idx_q equal to their rank")
        self._links = tuple(links)
        frame = model.frames[robot.ee_frame_id]
        self._ee_joint = frame.parentJoint - 1
        self._ee_R = np.asarray(frame.placement.rotation).copy()
        self._ee_p = np.asarray(frame.placement.translation).copy()

        self.q = ca.SX.sym("q", self.k)
        self.qd = ca.SX.sym("qd", self.k)
        t = self.terms(self.q, self.qd)
        self.A: ca.SX = t["A"]
        self.h: ca.SX = t["h"]
        self.g: ca.SX = t["g"]
        self.x: ca.SX = t["x"]
        self.J: ca.SX = t["J"]
        self.Jdqd: ca.SX = t["Jdqd"]

    @property
    def robot(self) -> RobotModel:
        """The robot these dynamics were built from (while it exists)."""
        robot = self._robot()
        if robot is None:
            raise ModelError("the RobotModel these dynamics were built from no longer exists")
        return robot

    # ------------------------------------------------------------------ kinematics
    def _placements(self, q: ca.SX) -> list[tuple[ca.SX, ca.SX]]:
        """Parent-to-child (R, p) of every joint at q: x_parent = R x_child + p."""
        out: list[tuple[ca.SX, ca.SX]] = []
        for i, L in enumerate(self._links):
            if L.kind == "revolute":
                Rj = _axis_rotation(L.axis, ca.sin(q[i]), ca.cos(q[i]))
                out.append((ca.mtimes(ca.DM(L.R0), Rj), ca.SX(ca.DM(L.p0))))
            else:
                a = L.axis / np.linalg.norm(L.axis)
                out.append(
                    (ca.SX(ca.DM(L.R0)), ca.DM(L.p0) + ca.mtimes(ca.DM(L.R0), ca.DM(a)) * q[i])
                )
        return out

    def _world_poses(self, pl: list[tuple[ca.SX, ca.SX]]) -> list[tuple[ca.SX, ca.SX]]:
        poses: list[tuple[ca.SX, ca.SX]] = []
        for i, L in enumerate(self._links):
            R, p = pl[i]
            if L.parent < 0:
                poses.append((R, p))
            else:
                Rp, pp = poses[L.parent]
                poses.append((ca.mtimes(Rp, R), pp + ca.mtimes(Rp, p)))
        return poses

    @staticmethod
    def _X_motion(R: ca.SX, p: ca.SX) -> ca.SX:
        """6x6 motion transform child <- parent for placement (R, p) of the child in the parent."""
        Rt = R.T
        return ca.vertcat(
            ca.horzcat(Rt, -ca.mtimes(Rt, _skew(p))),
            ca.horzcat(ca.SX(3, 3), Rt),
        )

    def _S(self, i: int) -> ca.DM:
        L = self._links[i]
        a = L.axis / np.linalg.norm(L.axis)
        return ca.DM(np.r_[np.zeros(3), a] if L.kind == "revolute" else np.r_[a, np.zeros(3)])

    @staticmethod
    def _crm(v: ca.SX) -> ca.SX:
        lin, ang = v[:3], v[3:]
        return ca.vertcat(
            ca.horzcat(_skew(ang), _skew(lin)),
            ca.horzcat(ca.SX(3, 3), _skew(ang)),
        )

    # ------------------------------------------------------------------ dynamics
    def _rnea(self, X: list[ca.SX], qd: ca.SX, with_gravity: bool, with_velocity: bool) -> ca.SX:
        k = self.k
        a0 = ca.DM(np.r_[-self._gravity, np.zeros(3)]) if with_gravity else ca.DM.zeros(6)
        v: list[ca.SX] = []
        a: list[ca.SX] = []
        f: list[ca.SX] = []
        for i, L in enumerate(self._links):
            S = self._S(i)
            vp = v[L.parent] if L.parent >= 0 else ca.SX.zeros(6)
            ap = a[L.parent] if L.parent >= 0 else a0
            vi = ca.mtimes(X[i], vp) + (S * qd[i] if with_velocity else 0)
            ai = ca.mtimes(X[i], ap)
            if with_velocity:
                ai = ai + ca.mtimes(self._crm(vi), S) * qd[i]
            I6 = ca.DM(L.I6)
            Iv = ca.mtimes(I6, vi)
            fi = ca.mtimes(I6, ai) - ca.mtimes(self._crm(vi).T, Iv)
            v.append(vi)
            a.append(ai)
            f.append(fi)
        tau = [ca.SX(0)] * k
        for i in reversed(range(k)):
            L = self._links[i]
            tau[i] = ca.dot(self._S(i), f[i])
            if L.parent >= 0:
                f[L.parent] = f[L.parent] + ca.mtimes(X[i].T, f[i])
        return ca.vertcat(*tau)

    def _crba(self, X: list[ca.SX]) -> ca.SX:
        k = self.k
        Ic = [ca.SX(ca.DM(L.I6)) for L in self._links]
        for i in reversed(range(k)):
            L = self._links[i]
            if L.parent >= 0:
                Ic[L.parent] = Ic[L.parent] + ca.mtimes([X[i].T, Ic[i], X[i]])
        A = ca.SX.zeros(k, k)
        for i in range(k):
            F = ca.mtimes(Ic[i], self._S(i))
            A[i, i] = ca.dot(self._S(i), F) + self._armature[i]
            j = i
            while self._links[j].parent >= 0:
                F = ca.mtimes(X[j].T, F)
                j = self._links[j].parent
                A[i, j] = ca.dot(F, self._S(j))
                A[j, i] = A[i, j]
        return A

    def terms(self, q: ca.SX, qd: ca.SX) -> dict[str, ca.SX]:
        """All dynamics terms as SX expressions of the given symbols (see module docstring)."""
        pl = self._placements(q)
        X = [self._X_motion(R, p) for R, p in pl]
        poses = self._world_poses(pl)
        if self._ee_joint >= 0:
            Rw, pw = poses[self._ee_joint]
            x = pw + ca.mtimes(Rw, ca.DM(self._ee_p))
        else:
            x = ca.SX(ca.DM(self._ee_p))
        J = ca.jacobian(x, q)
        Jdqd = ca.mtimes(ca.jacobian(ca.mtimes(J, qd), q), qd)
        h = self._rnea(X, qd, with_gravity=True, with_velocity=True)
        g = self._rnea(X, qd, with_gravity=True, with_velocity=False)
        A = self._crba(X)
        return {"A": A, "h": h, "g": g, "b": h - g, "x": x, "J": J, "Jdqd": Jdqd}

    def function(self, name: str = "dynamics") -> ca.Function:
        """CasADi Function (q, qd) -> (A, h, g, x, J, Jdqd)."""
        return ca.Function(
            name,
            [self.q, self.qd],
            [self.A, self.h, self.g, self.x, self.J, self.Jdqd],
            ["q", "qd"],
            ["A", "h", "g", "x", "J", "Jdqd"],
        )
