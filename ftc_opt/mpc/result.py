"""The outcome of one MPC solve: :class:`MpcResult` and its :class:`MpcStatus`."""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

USABLE_TOLERANCE = 0.05
"""Constraint violation (N m on the torque constraints) up to which :attr:`MpcResult.usable`
accepts a plan. Tuned, and the episodes are sensitive to it (humanoid ``fast_motion`` with
``mpc_gfs``: completes at 0.01-0.05, halts at 2.87 s with 0.1; Panda ``fast_motion`` halts at
1.42 s with 0.01-0.02 and at 2.60 s with 0.05-0.1)."""


class MpcStatus(enum.Enum):
    """How a solve ended, whatever the solver (each solver's own words map to these in
    :mod:`ftc_opt.mpc.solvers`)."""

    SOLVED = "solved"  # converged within the solver's tolerance
    MAX_ITER = "max_iter"  # the iteration limit was reached (every real-time iteration does)
    SMALL_STEP = "small_step"  # the line search found no decrease, or the step became too small
    INFEASIBLE = "infeasible"  # the solver declared the problem (locally) infeasible
    QP_FAILED = "qp_failed"  # an SQP subproblem was not solved
    NOT_FINITE = "not_finite"  # the solver returned NaN or infinity
    FAILED = "failed"  # any other outcome the solver reports as a failure
    ERROR = "error"  # the solver raised


RTI_ACCEPTED: frozenset[MpcStatus] = frozenset(
    {MpcStatus.SOLVED, MpcStatus.MAX_ITER, MpcStatus.SMALL_STEP}
)
"""Outcomes of a real-time iteration (one SQP iteration) that count as ``found`` when the
iteration was taken and its result is finite."""


@dataclass
class MpcResult:
    """Outcome of one :meth:`~ftc_opt.mpc.GfsMPC.solve` (arrays along the horizon, node k at
    t + k Δt).

    ``found`` is True when the solver reports success (for RTI: one QP step taken with a finite
    result); the arrays hold the solver's last iterate either way. ``code`` is the
    :class:`MpcStatus`; ``status`` the solver's own word for it.
    """

    found: bool
    status: str
    iterations: int
    solve_ms: float  # wall time of the whole call (bounds, warm start, solver, read-out), ms
    q: Array  # (N+1, k) predicted joint positions, rad
    qd: Array  # (N+1, k) predicted joint velocities, rad/s
    qdd: Array  # (N, k) joint accelerations of each step, rad/s^2
    tau: Array  # (N, k) joint torques of each step, N m
    gfs: Array  # (N+1,) predicted 𝓕(q_k, q̇_k, ẍ*_k), (m/s^2)^2
    x: Array  # (N+1, 3) predicted hand positions, m
    objective: float  # value of the objective at the returned iterate
    max_defect: float  # max |dynamics defect| of the multiple shooting at the iterate
    constraint_violation: float  # max violation of every bound and constraint at the iterate
    t: Array  # (N+1,) node times, s (t + k Δt)
    code: MpcStatus = MpcStatus.FAILED

    @property
    def usable(self) -> bool:
        """A plan a controller may follow (converged or not): finite, dynamics defects ≤ 1e-6 and
        every bound and constraint met to :data:`USABLE_TOLERANCE` (0.05 N m on the torques; the
        state bounds are linear and met by every QP step). A real-time iteration meets the
        nonlinear torque constraints only to second order in its step: right after a failure
        (measured, N = 20) its plans miss them by 0.01-5 N m."""
        return bool(
            np.isfinite(self.objective)
            and self.max_defect <= 1e-6
            and self.constraint_violation <= USABLE_TOLERANCE
        )
