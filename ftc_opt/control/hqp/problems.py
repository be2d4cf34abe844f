"""The QPs of the hierarchy, built from the tick's state (module docstring of :mod:`.solver`).

Both are over q̈ ∈ Rᵏ (the relaxation also over the box point p ∈ Rᵏ), with the failed joints'
constraints (A_F q̈ + h_F = 0 on the free-swinging joints, q̈_L = 0 on the locked ones) and the
torque rows −τ_lim − h ≤ A_U q̈ ≤ τ_lim − h of the actuated joints U.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ...errors import ShapeError
from ...model.selection import JointSelection
from ...model.state import RobotState
from ...qp import QpProblem
from .tasks import TaskTerms

Array = NDArray[np.float64]


def flat_level_problem(k: int, n_eq: int, n_in: int) -> tuple[QpProblem, Array]:
    """A zeroed level QP over k variables with ``n_eq`` equalities and ``n_in`` torque rows
    whose H, g, A, b, C, l and u are views of one flat buffer, returned with it: one sum of
    the buffer tells whether all of them are finite."""
    sizes = (k * k, k, n_eq * k, n_eq, n_in * k, n_in, n_in)
    buf = np.zeros(sum(sizes))
    parts = []
    at = 0
    for n in sizes:
        parts.append(buf[at : at + n])
        at += n
    H, g, A, b, C, lo, hi = parts
    prob = QpProblem(
        H=H.reshape(k, k),
        g=g,
        A=A.reshape(n_eq, k),
        b=b,
        C=C.reshape(n_in, k),
        l=lo,
        u=hi,
        lb=np.zeros(k),
        ub=np.zeros(k),
    )
    return prob, buf


def torque_rows(
    st: RobotState, act: JointSelection, tau_lim: Array, out: tuple[Array, Array, Array]
) -> tuple[Array, Array, Array]:
    """The torque rows of the actuated joints U, written into ``out`` = (C, l, u):
    C = A_U, l = −τ_lim,U − h_U, u = τ_lim,U − h_U (so that l ≤ C q̈ ≤ u)."""
    U = act.index.actuated
    C, lo, hi = out
    np.take(st.A, U, axis=0, out=C, mode="clip")
    h_U = st.h[U]
    np.take(tau_lim, U, out=lo, mode="clip")
    np.negative(lo, out=lo)
    lo -= h_U
    np.take(tau_lim, U, out=hi, mode="clip")
    hi -= h_U
    return out


def level_qp(
    st: RobotState,
    act: JointSelection,
    terms: Sequence[TaskTerms],
    kept: Sequence[tuple[Array, Array]],
    lb: Array,
    ub: Array,
    tau_lim: Array,
    out: QpProblem | None = None,
    rows: tuple[Array, Array, Array] | None = None,
) -> QpProblem:
    """The QP of one level: minimise Σ ‖C q̈ − d‖² (+ μ‖q̈ − r‖² damping, + ε‖Γ‖² with
    Γ = A q̈ + h) over the ``terms``, subject to the failed joints' constraints, then the
    ``kept`` optima C q̈ = c of the levels above, the torque rows (limits ``tau_lim``, N m) and
    lb ≤ q̈ ≤ ub. Written into ``out`` when given (its sizes must match); ``rows`` are the
    torque rows of :func:`torque_rows` when already computed at this state."""
    k = st.q.shape[0]
    ix = act.index
    F, L = ix.free, ix.locked
    n_f, n_l = F.shape[0], L.shape[0]
    if out is None:
        n_eq = n_f + n_l + sum(C.shape[0] for C, _ in kept)
        n_u = ix.actuated.shape[0]
        out = QpProblem(
            H=np.zeros((k, k)),
            g=np.zeros(k),
            A=np.zeros((n_eq, k)),
            b=np.zeros(n_eq),
            C=np.zeros((n_u, k)),
            l=np.zeros(n_u),
            u=np.zeros(n_u),
            lb=np.zeros(k),
            ub=np.zeros(k),
        )
    H, g = out.H, out.g
    H.fill(0.0)
    g.fill(0.0)
    diag = H.reshape(-1)[:: k + 1]
    eps = 0.0
    for tt in terms:
        H += tt.C.T @ tt.C
        g -= tt.C.T @ tt.d
        if tt.mu > 0.0:
            w2 = 1.0 if tt.mu_weights is None else tt.mu_weights**2
            diag += tt.mu * w2
            if tt.r is not None:
                g -= tt.mu * w2 * tt.r
        eps += tt.eps_tau
    if eps > 0.0:
        H += eps * (st.A.T @ st.A)
        g += eps * (st.A.T @ st.h)
    row = 0
    if n_f:
        np.take(st.A, F, axis=0, out=out.A[:n_f], mode="clip")
        np.negative(st.h[F], out=out.b[:n_f])
        row = n_f
    if n_l:
        block = out.A[row : row + n_l]
        block.fill(0.0)
        block[np.arange(n_l), L] = 1.0  # q̈_L = 0
        out.b[row : row + n_l] = 0.0
        row += n_l
    for C, c in kept:
        m = C.shape[0]
        out.A[row : row + m] = C
        out.b[row : row + m] = c
        row += m
    if out.C.shape[0]:
        if rows is None:
            torque_rows(st, act, tau_lim, (out.C, out.l, out.u))
        else:
            out.C[:] = rows[0]
            out.l[:] = rows[1]
            out.u[:] = rows[2]
    out.lb[:] = lb
    out.ub[:] = ub
    return out


def relaxation_qp(
    st: RobotState, act: JointSelection, lb: Array, ub: Array, tau_lim: Array
) -> QpProblem:
    """min ‖q̈ − p‖² over (q̈, p) with p in the box [min(lb, ub), max(lb, ub)] and q̈ within the
    failed-joint and torque constraints: the smallest widening of an infeasible box."""
    k = st.q.shape[0]
    F, L, U = list(act.free), list(act.locked), list(act.actuated)
    lo, hi = np.minimum(lb, ub), np.maximum(lb, ub)
    eye = np.eye(k)
    H = np.block([[eye, -eye], [-eye, eye]]) + 1e-9 * np.eye(2 * k)
    A = np.zeros((len(F) + len(L), 2 * k))
    A[: len(F), :k] = st.A[F]
    A[len(F) :, :k] = eye[L]
    C = np.zeros((len(U), 2 * k))
    C[:, :k] = st.A[U]
    big = 1e10
    return QpProblem(
        H=H,
        g=np.zeros(2 * k),
        A=A,
        b=np.concatenate([-st.h[F], np.zeros(len(L))]),
        C=C,
        l=-tau_lim[U] - st.h[U],
        u=tau_lim[U] - st.h[U],
        lb=np.concatenate([np.full(k, -big), lo]),
        ub=np.concatenate([np.full(k, big), hi]),
    )


class TorqueDemand:
    """A demand on one actuated joint's torque at the levels below the first: Γ_j ≥ p (p > 0)
    or Γ_j ≤ p (p < 0), N m, within its limits (its torque row l ≤ A_j q̈ ≤ u, Γ_j = A_j q̈ + h_j,
    narrowed to p − h_j ≤ A_j q̈ or A_j q̈ ≤ p − h_j).

    An active fault probe: a failure that the commands never excite is invisible to an
    observer. The hand level does not see the demand, so it is met in the hand task's null
    space; :class:`~.solver.HierarchicalQP` solves a level that cannot meet it again without it
    (``HqpResult.demand_met`` False).
    """

    def __init__(self, k: int) -> None:
        self.k = k
        self.joint: int | None = None
        self.torque = 0.0

    def set(self, joint: int | None, torque: float = 0.0) -> None:
        """Demand ``torque`` (N m, finite) of ``joint`` (an index); None or a zero torque: no
        demand."""
        if joint is None or (isinstance(torque, (int, float)) and torque == 0.0):
            self.joint = None
            return
        if isinstance(joint, bool) or not isinstance(joint, (int, np.integer)):
            raise ShapeError(f"the demanded joint must be an index 0..{self.k - 1}, got {joint!r}")
        if not 0 <= joint < self.k:
            raise ShapeError(f"the demanded joint must be an index 0..{self.k - 1}, got {joint}")
        real = isinstance(torque, (int, float, np.floating)) and not isinstance(torque, bool)
        if not (real and math.isfinite(float(torque))):
            raise ShapeError(f"the demanded torque must be a finite number (N m), got {torque!r}")
        p = float(torque)
        self.joint, self.torque = int(joint), p

    def row(self, act: JointSelection) -> int:
        """The demanded joint's torque row under ``act`` (−1: no demand, or the joint failed)."""
        if self.joint is None:
            return -1
        U = act.index.actuated
        row = int(np.searchsorted(U, self.joint))
        return row if row < U.shape[0] and U[row] == self.joint else -1

    def apply(self, prob: QpProblem, row: int, st: RobotState) -> None:
        """Narrow torque row ``row`` of ``prob`` to the demand (kept within l ≤ u)."""
        assert self.joint is not None
        bound = self.torque - st.h[self.joint]
        if self.torque > 0.0:
            prob.l[row] = min(max(prob.l[row], bound), prob.u[row])
        elif self.torque < 0.0:
            prob.u[row] = max(min(prob.u[row], bound), prob.l[row])


class HeldJoints:
    """Free-swinging joints that are still, modelled as held by their gearbox's friction.

    A free joint's model A_F q̈ + h_F = 0 has no friction; a back-driven gearbox holds a joint
    that gravity and the coupling barely load, and a plan made for a swinging joint can break it
    loose. While |q̇_j| < ``speed`` (rad/s) a free joint j is modelled held: q̈_j = 0, as a
    locked joint, with its coupling torque within a band, −f ≤ A_j q̈ + h_j ≤ f
    (f = ``friction``, N m), so that the plan asks nothing of it that a small friction could
    not hold. Its commanded torque stays 0. ``speed`` 0: off. The band holds at every level,
    the hand's too: where the hand task needs more coupling torque than f, the hand gives way
    rather than the joint. The tasks and limits of the levels see a held joint as locked
    (``TickContext.actuation``).
    """

    def __init__(self, speed: float = 0.0, friction: float = 0.0) -> None:
        for name, v in (("held speed", speed), ("held friction", friction)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v < math.inf:
                raise ShapeError(f"the {name} must be finite and ≥ 0, got {v!r}")
        self.speed = float(speed)
        self.friction = float(friction)
        self._models: dict[tuple[JointSelection, tuple[int, ...]], JointSelection] = {}

    def model(self, act: JointSelection, st: RobotState) -> tuple[JointSelection, tuple[int, ...]]:
        """The actuation the levels are built for at this state, and the held joints: ``act``
        with its still free joints locked (``act`` itself and () when none is held)."""
        if self.speed <= 0.0 or not act.free:
            return act, ()
        held = tuple(j for j in act.free if abs(st.qd[j]) < self.speed)
        if not held:
            return act, ()
        key = (act, held)
        model = self._models.get(key)
        if model is None:
            if len(self._models) >= 64:  # degraded scales make many selections: stay bounded
                self._models.clear()
            locked = tuple(sorted(act.locked + held))
            model = self._models[key] = act.with_modes(locked, act.scale)
        return model, held

    def band_rows(
        self, st: RobotState, held: tuple[int, ...], out: tuple[Array, Array, Array]
    ) -> None:
        """The held joints' band rows, written into ``out`` = (C, l, u): C = A_held,
        l = −f − h_held, u = f − h_held."""
        C, lo, hi = out
        ix = list(held)
        C[:] = st.A[ix]
        np.subtract(-self.friction, st.h[ix], out=lo)
        np.subtract(self.friction, st.h[ix], out=hi)
