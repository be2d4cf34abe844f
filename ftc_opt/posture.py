"""Static posture optimisation: minimise an index over q with the hand held in place.

    minimise_q   value(q, q̇ = 0, ẍ* = 0)
    subject to   x(q) = x(q₀),   q_min + m ≤ q ≤ q_max − m

solved with IPOPT on the exact symbolic model. This is the static analogue of the paper's
Table I (regulation with GFS minimisation until convergence).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import as_vector
from .indices import QuadraticIndex
from .model.state import RobotState


@dataclass(frozen=True)
class PostureResult:
    """Outcome of :func:`minimise_static_index`; values verified with Pinocchio numerics."""

    success: bool
    status: str
    iterations: int
    q0: NDArray[np.float64]
    q: NDArray[np.float64]
    value0: float
    value: float
    gravity_torque0: NDArray[np.float64]  # g at the anticipated joints, N m, at q0
    gravity_torque: NDArray[np.float64]  # ... at the optimum
    hand_drift: float  # ‖x(q) − x(q0)‖, m


def minimise_static_index(
    index: QuadraticIndex,
    q0: ArrayLike,
    margin: float = 0.05,
    tol: float = 1e-14,
    max_iter: int = 500,
) -> PostureResult:
    """Minimise ``index`` at rest over the hand's self-motion manifold, starting at ``q0``."""
    robot = index.robot
    k = robot.nq
    q_start = as_vector(q0, k, "q0")
    dyn = index.dynamics
    q = ca.SX.sym("q", k)
    zero_k = ca.SX.zeros(k)
    value = index.symbolic(q, zero_k, ca.SX.zeros(3))
    x = dyn.terms(q, zero_k)["x"]
    st = RobotState(robot).update(q_start, np.zeros(k))
    x0 = st.x.copy()
    value0 = index.numeric(st)
    F = list(index.selection.failed)
    g0 = st.g[F].copy()
    scale = 1.0 / max(value0, 1e-9)
    nlp = {"x": q, "f": value * scale, "g": x - ca.DM(x0)}
    solver = ca.nlpsol(
        "posture",
        "ipopt",
        nlp,
        {
            "ipopt.print_level": 0,
            "print_time": False,
            "ipopt.sb": "yes",
            "ipopt.tol": tol,
            "ipopt.max_iter": max_iter,
        },
    )
    lo = np.where(np.isfinite(robot.q_min), robot.q_min + margin, -1e19)
    hi = np.where(np.isfinite(robot.q_max), robot.q_max - margin, 1e19)
    sol = solver(x0=np.clip(q_start, lo, hi), lbx=lo, ubx=hi, lbg=0.0, ubg=0.0)
    stats = solver.stats()
    q_opt = np.asarray(sol["x"]).ravel()
    st.update(q_opt, np.zeros(k))
    return PostureResult(
        success=bool(stats["success"]),
        status=str(stats["return_status"]),
        iterations=int(stats["iter_count"]),
        q0=q_start,
        q=q_opt,
        value0=value0,
        value=index.numeric(st),
        gravity_torque0=g0,
        gravity_torque=st.g[F].copy(),
        hand_drift=float(np.linalg.norm(st.x - x0)),
    )
