"""The QPs of the hierarchy, built from the tick's state (module docstring of :mod:`.solver`).

Both are over q̈ ∈ Rᵏ (the relaxation also over the box point p ∈ Rᵏ), with the failed joints'
constraints (A_F q̈ + h_F = 0 on the free-swinging joints, q̈_L = 0 on the locked ones) and the
torque rows −τ_lim − h ≤ A_U q̈ ≤ τ_lim − h of the actuated joints U.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ...model.selection import JointSelection
from ...model.state import RobotState
from ...qp import QpProblem
from .tasks import TaskTerms

Array = NDArray[np.float64]


def level_qp(
    st: RobotState,
    act: JointSelection,
    terms: Sequence[TaskTerms],
    kept: Sequence[tuple[Array, Array]],
    lb: Array,
    ub: Array,
    tau_lim: Array,
    out: QpProblem | None = None,
) -> QpProblem:
    """The QP of one level: minimise Σ ‖C q̈ − d‖² (+ μ‖q̈ − r‖² damping, + ε‖Γ‖² with
    Γ = A q̈ + h) over the ``terms``, subject to the failed joints' constraints, then the
    ``kept`` optima C q̈ = c of the levels above, the torque rows (limits ``tau_lim``, N m) and
    lb ≤ q̈ ≤ ub. Written into ``out`` when given (its sizes must match)."""
    k = st.q.shape[0]
    F, L, U = list(act.free), list(act.locked), list(act.actuated)
    n_eq = len(F) + len(L) + sum(C.shape[0] for C, _ in kept)
    if out is None:
        out = QpProblem(
            H=np.zeros((k, k)),
            g=np.zeros(k),
            A=np.zeros((n_eq, k)),
            b=np.zeros(n_eq),
            C=np.zeros((len(U), k)),
            l=np.zeros(len(U)),
            u=np.zeros(len(U)),
            lb=np.zeros(k),
            ub=np.zeros(k),
        )
    H, g = out.H, out.g
    H[:] = 0.0
    g[:] = 0.0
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
    if F:
        out.A[: len(F)] = st.A[F]
        np.negative(st.h[F], out=out.b[: len(F)])
        row = len(F)
    if L:
        rows = out.A[row : row + len(L)]
        rows[:] = 0.0
        rows[np.arange(len(L)), L] = 1.0  # q̈_L = 0
        out.b[row : row + len(L)] = 0.0
        row += len(L)
    for C, c in kept:
        m = C.shape[0]
        out.A[row : row + m] = C
        out.b[row : row + m] = c
        row += m
    if U:
        out.C[:] = st.A[U]
        out.l[:] = -tau_lim[U] - st.h[U]
        out.u[:] = tau_lim[U] - st.h[U]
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
