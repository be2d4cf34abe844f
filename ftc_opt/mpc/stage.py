"""The stage functions of the MPC: small CasADi SX functions with exact dense Jacobians.

* node (x, ref, gains) ↦ (Lᵀ ẍ_f(q, q̇, ẍ*), x(q)): the GFS residual, W_𝓕 = L Lᵀ, at the task
  acceleration reference ẍ* = k_p (x_d − x(q)) + k_v (ẋ_d − J(q) q̇) + ẍ_d, with
  ref = (x_d, ẋ_d, ẍ_d) (m, m/s, m/s²) and gains = (k_p, k_v) (1/s², 1/s); and the hand
  position (m);
* step (x, u) ↦ y: the torque Γ = A(q) q̈ + h(q, q̇) (N m) of the inverse-dynamics form
  (u = q̈, RNEA form, no matrix inverse), or the acceleration q̈ = A(q)⁻¹ (Γ − h(q, q̇))
  (rad/s²) of the forward form (u = Γ, by the symbolic Cholesky solve
  :func:`~ftc_opt.indices.chol_solve`);

each also with its dense Jacobians (``node_jac``, ``step_jac``). They are compiled to C once per
robot and anticipated set (:func:`~ftc_opt.compiled.compile_function`, cached on disk; N, Δt,
weights and gains change nothing compiled; ~45 s per robot and anticipated set on the first
call), and kept per :class:`~ftc_opt.model.symbolic.SymbolicDynamics` object for as long as it
lives. The inverse form's step Jacobian has ~28 k SX instructions against ~49 k for the forward one.
"""

from __future__ import annotations

import re
import weakref
from dataclasses import dataclass
from typing import Literal

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..compiled import Mode, compile_function
from ..errors import CompilationError
from ..indices import GfsIndex, chol_solve
from ..model.robot import RobotModel
from ..model.symbolic import SymbolicDynamics

Array = NDArray[np.float64]
Formulation = Literal["inverse", "forward"]


def sqrt_psd(W: Array) -> Array:
    """L with W = L Lᵀ (W symmetric PSD), so ẍ_fᵀ W ẍ_f = ‖Lᵀ ẍ_f‖²."""
    w, V = np.linalg.eigh(W)
    return np.asarray(V * np.sqrt(np.maximum(w, 0.0)), dtype=np.float64)


@dataclass
class StageFunctions:
    """The stage functions (see the module docstring)."""

    node: ca.Function  # (x, ref, gains) -> (e_F, x_hand)
    node_jac: ca.Function  # (x, ref, gains) -> (e_F, x_hand, de_F/dx, dx_hand/dx)
    step: ca.Function  # (x, u) -> y   (y = Γ for "inverse", q̈ for "forward")
    step_jac: ca.Function  # (x, u) -> (y, dy/dx, dy/du)
    compiled: bool


_StageKey = tuple[tuple[int, ...], bytes, str, str]
_CACHE: weakref.WeakKeyDictionary[SymbolicDynamics, dict[_StageKey, StageFunctions]] = (
    weakref.WeakKeyDictionary()
)
"""Stage functions per live SymbolicDynamics, then per (anticipated joints, W_𝓕, formulation,
compile mode); an entry goes with its dynamics object."""


def stage_functions(
    robot: RobotModel,
    dyn: SymbolicDynamics,
    gfs: GfsIndex,
    formulation: Formulation,
    mode: Mode,
) -> StageFunctions:
    """The stage functions of ``robot`` (cached per ``dyn``), compiled unless ``mode="vm"``.

    Raises:
        CompilationError: ``mode="c"`` and no C compiler or the build fails.
    """
    per_dyn = _CACHE.setdefault(dyn, {})
    key = (gfs.selection.failed, gfs.W.tobytes(), formulation, mode)
    if key not in per_dyn:
        per_dyn[key] = _build(robot, dyn, gfs, formulation, mode)
    return per_dyn[key]


def _build(
    robot: RobotModel,
    dyn: SymbolicDynamics,
    gfs: GfsIndex,
    formulation: Formulation,
    mode: Mode,
) -> StageFunctions:
    k = robot.nq
    x = ca.SX.sym("x", 2 * k)
    u = ca.SX.sym("u", k)
    ref = ca.SX.sym("ref", 9)
    gains = ca.SX.sym("gains", 2)
    q, qd = x[:k], x[k:]
    t = dyn.terms(q, qd)
    xh, J = t["x"], t["J"]
    xdd = gains[0] * (ref[0:3] - xh) + gains[1] * (ref[3:6] - ca.mtimes(J, qd)) + ref[6:9]
    L = sqrt_psd(gfs.W)
    e_f = ca.mtimes(ca.DM(L.T), gfs.residual_expression(q, qd, xdd))
    if formulation == "inverse":
        y = ca.mtimes(t["A"], u) + t["h"]  # Γ = A q̈ + h
    else:
        y = chol_solve(t["A"], ca.reshape(u - t["h"], k, 1))  # q̈ = A⁻¹ (Γ − h)
    fail = "_".join(str(i) for i in gfs.selection.failed)
    tag = re.sub(r"\W", "_", f"{robot.name}_{fail}")
    node = ca.Function(f"mpc_node_{tag}", [x, ref, gains], [e_f, xh])
    node_jac = ca.Function(
        f"mpc_node_jac_{tag}",
        [x, ref, gains],
        [e_f, xh, ca.densify(ca.jacobian(e_f, x)), ca.densify(ca.jacobian(xh, x))],
    )
    ftag = re.sub(r"\W", "_", f"{robot.name}")
    step = ca.Function(f"mpc_{formulation}_{ftag}", [x, u], [y])
    step_jac = ca.Function(
        f"mpc_{formulation}_jac_{ftag}",
        [x, u],
        [y, ca.densify(ca.jacobian(y, x)), ca.densify(ca.jacobian(y, u))],
    )
    funs = [node, node_jac, step, step_jac]
    compiled = False
    if mode in ("auto", "c"):
        try:
            funs = [compile_function(f) for f in funs]
            compiled = True
        except CompilationError:
            if mode == "c":
                raise
    return StageFunctions(funs[0], funs[1], funs[2], funs[3], compiled=compiled)
