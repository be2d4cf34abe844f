"""Cold-start initial guesses of the decision vector (see :mod:`ftc_opt.mpc.layout`)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..model.selection import JointSelection
from ..model.state import RobotState
from .layout import DecisionLayout
from .problem import OptimalControlProblem

Array = NDArray[np.float64]

ROLLOUT_KP = 100.0
"""K_p of the posture-holding torque of :func:`rollout_guess`, 1/s²."""
ROLLOUT_KD = 20.0
"""K_d of the posture-holding torque of :func:`rollout_guess`, 1/s."""


def hold_guess(ocp: OptimalControlProblem, layout: DecisionLayout, q0: Array, qd0: Array) -> Array:
    """ "Holding still": x_k = (q0, 0) for k ≥ 1, q̈ = 0 (or Γ = g(q0), clipped to τ_max)."""
    k, N = ocp.k, ocp.N
    w = np.zeros(layout.nw)
    w[: layout.nx] = np.concatenate([q0, qd0])
    if ocp.formulation == "forward":
        st = RobotState(ocp.robot).update(q0, np.zeros(k))
        u0 = np.clip(st.g, -ocp.robot.tau_max, ocp.robot.tau_max)
    else:
        u0 = np.zeros(k)
    for i in range(N):
        w[layout.iu(i) : layout.iu(i) + k] = u0
        o = layout.ix(i + 1)
        w[o : o + k] = q0
    return w


def rollout_guess(
    ocp: OptimalControlProblem,
    layout: DecisionLayout,
    q0: Array,
    qd0: Array,
    actuation: JointSelection,
    fail_from: int | None = None,
) -> Array:
    """The model rolled out over the horizon under a posture-holding torque
    Γ = g + A (K_p (q0 − q) − K_d q̇) on the actuated joints, clipped to the limits, and Γ = 0
    on the joints without torque (braked joints do not accelerate), by the same semi-implicit
    Euler step as the problem. Its defects are zero and it meets the torque constraints."""
    import pinocchio as pin

    k, N, dt = ocp.k, ocp.N, ocp.dt
    model = ocp.robot.model
    data = model.createData()
    tmax = ocp.robot.tau_max
    w = np.zeros(layout.nw)
    q, qd = q0.copy(), qd0.copy()
    w[: layout.nx] = np.concatenate([q, qd])
    free = np.zeros((N, k), dtype=bool)
    free[:, list(actuation.failed)] = True
    if fail_from is not None:
        free[fail_from:, list(ocp.anticipated.failed)] = True
    for i in range(N):
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        g = pin.computeGeneralizedGravity(model, data, q)
        tau = np.clip(g + M @ (ROLLOUT_KP * (q0 - q) - ROLLOUT_KD * qd), -tmax, tmax)
        tau[free[i]] = 0.0
        qdd = pin.aba(model, data, q, qd, tau)
        if actuation.locked:  # braked joints do not accelerate: the reduced arm's dynamics
            R = list(actuation.unlocked)
            nle = pin.nonLinearEffects(model, data, q, qd)
            qdd = np.zeros(k)
            qdd[R] = np.linalg.solve(M[np.ix_(R, R)], (tau - nle)[R])
        # the model's torque omits the joint damping that pin.aba includes: match the OCP
        tau_model = M @ qdd + pin.nonLinearEffects(model, data, q, qd)
        o = layout.iu(i)
        w[o : o + k] = qdd if ocp.formulation == "inverse" else tau_model
        qd = qd + dt * qdd
        q = q + dt * qd
        w[layout.ix(i + 1) : layout.ix(i + 1) + layout.nx] = np.concatenate([q, qd])
    return w
