"""Bounds of the NLP: the initial state, the joint limits and the torque constraints.

For the state x_0 fixed at the measured (q(t), q̇(t)) (lbw = ubw), then at the nodes k ≥ 1
q_min + m ≤ q_k ≤ q_max − m and |q̇_k| ≤ v_max (or ``max_velocity``), widened to contain the
current value (a start slightly past a bound stays feasible; it only may not get worse) and
dropped (±:data:`UNBOUNDED`) for the joints without torque at that step. Torques: |Γ_k| ≤ τ_max
(times a degraded actuator's scale), Γ_k,i = 0 on the joints without torque (|Γ_k,i| ≤
``zero_torque_band`` in the inverse form), unbounded on braked joints (whose q̈ and q̇ are held
at 0 and the measured value instead). In the inverse form |q̈_k| ≤ ``acceleration_limit``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..model.selection import JointSelection
from .layout import DecisionLayout
from .problem import OptimalControlProblem

Array = NDArray[np.float64]

UNBOUNDED = 1e4
"""Bound used for "no bound" on states (rad, rad/s): interior-point QP solvers (HPIPM) stall
when given infinite bounds, which CasADi's interface replaces by 1e8."""


def nlp_bounds(
    ocp: OptimalControlProblem,
    layout: DecisionLayout,
    q0: Array,
    qd0: Array,
    actuation: JointSelection,
    fail_from: int | None,
) -> tuple[Array, Array, Array, Array]:
    """(lbw, ubw, lbg, ubg) of a solve from (q0, q̇0) with this actuation (module docstring)."""
    k, N, r = ocp.k, ocp.N, ocp.robot
    con = ocp.constraints
    inverse = ocp.formulation == "inverse"
    m = con.limit_margin
    big = UNBOUNDED  # finite: HPIPM stalls on (replaced) infinite bounds
    qlo = np.where(np.isfinite(r.q_min), r.q_min + m, -big)
    qhi = np.where(np.isfinite(r.q_max), r.q_max - m, big)
    qlo, qhi = np.minimum(qlo, q0), np.maximum(qhi, q0)
    vmax = np.where(np.isfinite(r.v_max) & (r.v_max > 0), r.v_max, big)
    if con.max_velocity is not None:
        vmax = np.minimum(vmax, con.max_velocity)
    vlo, vhi = np.minimum(-vmax, qd0), np.maximum(vmax, qd0)
    nx = layout.nx
    lbw = np.empty(layout.nw)
    ubw = np.empty(layout.nw)
    x0 = np.concatenate([q0, qd0])
    lbw[:nx] = x0
    ubw[:nx] = x0
    tau_now = r.tau_max * actuation.torque_scale if actuation.scale else r.tau_max
    tau_lo = np.tile(-tau_now, (N, 1))
    tau_hi = np.tile(tau_now, (N, 1))
    for j in actuation.failed:
        tau_lo[:, j] = tau_hi[:, j] = 0.0
    if fail_from is not None:
        for j in ocp.anticipated.failed:
            tau_lo[fail_from:, j] = tau_hi[fail_from:, j] = 0.0
    free_joint = tau_hi == 0.0  # (N, k): no torque at that step
    if inverse and con.zero_torque_band > 0.0:
        # interior-point QP solvers (HPIPM) stall on general constraints of zero width
        tau_lo[free_joint] = -con.zero_torque_band
        tau_hi[free_joint] = con.zero_torque_band
    for j in actuation.locked:  # the brake's torque: unknown, unbounded
        tau_lo[:, j], tau_hi[:, j] = -big, big
    a = con.acceleration_limit
    for i in range(N):
        o = layout.iu(i)
        if inverse:
            lbw[o : o + k], ubw[o : o + k] = -a, a
        else:
            lbw[o : o + k], ubw[o : o + k] = tau_lo[i], tau_hi[i]
        o = layout.ix(i + 1)
        lbw[o : o + k], ubw[o : o + k] = qlo, qhi
        lbw[o + k : o + 2 * k], ubw[o + k : o + 2 * k] = vlo, vhi
        # a joint without torque moves as the dynamics dictate: bounding its state could make
        # the problem infeasible, so it is steered through the cost (failed_velocity) only
        free = free_joint[i]
        if free.any():
            lbw[o : o + k][free], ubw[o : o + k][free] = -big, big
            lbw[o + k : o + 2 * k][free], ubw[o + k : o + 2 * k][free] = -big, big
        for j in actuation.locked:  # braked: q̈ = 0 (q̇ stays at its measured ≈ 0)
            lbw[o + k + j], ubw[o + k + j] = qd0[j], qd0[j]
            if inverse:
                u = layout.iu(i) + j
                lbw[u], ubw[u] = 0.0, 0.0
    n_path = k if inverse else 0
    lbg = np.zeros(N * (nx + n_path))
    ubg = np.zeros(N * (nx + n_path))
    if inverse:
        stride = nx + k
        for i in range(N):
            o = i * stride + nx
            lbg[o : o + k], ubg[o : o + k] = tau_lo[i], tau_hi[i]
    return lbw, ubw, lbg, ubg
