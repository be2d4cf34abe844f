"""Operational-space quantities, fully and under-actuated (the paper's equations 2-11).

All functions take a :class:`~ftc_opt.model.state.RobotState` already updated for this tick and
return NumPy arrays. With locked (braked) joints L the arm moves as the reduced arm of the other
joints R: pass the constrained inverse inertia Ā⁻¹ of :func:`constrained_inverse_inertia`
(A_RR⁻¹ embedded, zero on L) as ``Ainv`` and every formula below holds for the reduced arm.
Units: A in kg m^2, Λ in kg, J in m/rad, torques in N m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..model.selection import JointSelection
from ..model.state import RobotState


@dataclass(frozen=True)
class OperationalSpace:
    """Λ = (J A⁻¹ Jᵀ)⁻¹, J̄ = A⁻¹ Jᵀ Λ, μ = J̄ᵀ b − Λ J̇q̇, p = J̄ᵀ g, Nᵀ = I − Jᵀ J̄ᵀ."""

    Lambda: NDArray[np.float64]
    Jbar: NDArray[np.float64]
    mu: NDArray[np.float64]
    p: NDArray[np.float64]
    NT: NDArray[np.float64]

    @classmethod
    def of(cls, st: RobotState, Ainv: NDArray[np.float64] | None = None) -> OperationalSpace:
        """At the state ``st``; ``Ainv`` replaces A⁻¹ (e.g. the constrained inverse)."""
        Ainv = st.A_inv if Ainv is None else Ainv
        AinvJT = Ainv @ st.J.T
        Lam = np.asarray(np.linalg.inv(st.J @ AinvJT), dtype=np.float64)
        Jbar = AinvJT @ Lam
        mu = Jbar.T @ st.b - Lam @ st.Jdqd
        p = Jbar.T @ st.g
        NT = np.eye(st.k) - st.J.T @ Jbar.T
        return cls(Lam, Jbar, np.asarray(mu, dtype=np.float64), p, NT)


@dataclass(frozen=True)
class UnderactuatedSpace:
    """Quantities of the paper's equations 4-11 for an actuation selection S.

    W = S A⁻¹ Sᵀ, S̄ᵀ = W⁻¹ S A⁻¹, P_a = Sᵀ S̄ᵀ, M_a = J̄ᵀ Sᵀ,
    M_a# = W⁻¹ M_aᵀ (M_a W⁻¹ M_aᵀ)⁻¹, N_aᵀ = I − M_a# M_a.
    """

    S: NDArray[np.float64]
    W: NDArray[np.float64]
    SbarT: NDArray[np.float64]
    Pa: NDArray[np.float64]
    Ma: NDArray[np.float64]
    Ma_pinv: NDArray[np.float64]
    NaT: NDArray[np.float64]

    @classmethod
    def of(
        cls,
        st: RobotState,
        sel: JointSelection,
        osf: OperationalSpace,
        Ainv: NDArray[np.float64] | None = None,
    ) -> UnderactuatedSpace:
        """For the actuated joints of ``sel``; ``Ainv`` replaces A⁻¹ (as in ``osf``)."""
        S = sel.S
        Ainv = st.A_inv if Ainv is None else Ainv
        W = S @ Ainv @ S.T
        Winv = np.linalg.inv(W)
        SbarT = Winv @ S @ Ainv
        Pa = S.T @ SbarT
        Ma = osf.Jbar.T @ S.T
        Ma_pinv = Winv @ Ma.T @ np.linalg.inv(Ma @ Winv @ Ma.T)
        NaT = np.eye(S.shape[0]) - Ma_pinv @ Ma
        return cls(S, W, SbarT, Pa, Ma, Ma_pinv, NaT)


def constrained_inverse_inertia(
    st: RobotState, locked: tuple[int, ...], out: NDArray[np.float64] | None = None
) -> NDArray[np.float64]:
    """Ā⁻¹ = Pᵀ (P A Pᵀ)⁻¹ P, P the rows of the identity of the unlocked joints R (kg⁻¹ m⁻²).

    With the locked joints held (q̈_L = 0 by the brake's torque), the other joints obey
    A_RR q̈_R + h_R = Γ_R, so q̈ = Ā⁻¹ (Γ − h): Ā⁻¹ is the inverse inertia of the braked arm.
    """
    k = st.k
    out = np.zeros((k, k)) if out is None else out
    out[:] = 0.0
    R = [i for i in range(k) if i not in locked]
    out[np.ix_(R, R)] = np.linalg.inv(st.A[np.ix_(R, R)])
    return out
