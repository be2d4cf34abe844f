"""Short-horizon model predictive control on the predicted GFS.

Gradient projection on the GFS 𝓕 stops at local optima. :class:`GfsMPC` instead optimises a
whole short trajectory of the full rigid-body dynamics, so the predicted 𝓕 along the horizon
(not only its local slope) decides the motion. :class:`MpcController` runs it in episodes,
over the 500 Hz :class:`~ftc_opt.control.hqp.HierarchicalQP` (method ``mpc_gfs``) or alone.

The package separates what is solved from how:

* :mod:`~ftc_opt.mpc.problem`: the optimal-control problem as a description
  (:class:`~ftc_opt.mpc.problem.OptimalControlProblem`: robot, N, Δt, named weighted costs,
  constraints; :func:`~ftc_opt.mpc.problem.gfs_problem` builds the project's one from
  :class:`MpcWeights`); the maths is in its docstring;
* :mod:`~ftc_opt.mpc.costs`: the cost terms, each a residual and its Jacobian (every term is a
  sum of squares, so the Hessian is Gauss-Newton, 2 J_Rᵀ J_R, for every solver);
* :mod:`~ftc_opt.mpc.stage`: the compiled stage functions (GFS residual, hand position, torque
  or acceleration, with exact Jacobians);
* :mod:`~ftc_opt.mpc.layout`, :mod:`~ftc_opt.mpc.transcription`, :mod:`~ftc_opt.mpc.bounds`:
  the multiple-shooting NLP (decision vector, block Jacobians, parameters, bounds);
* :mod:`~ftc_opt.mpc.solvers`: the solver registry (:data:`SOLVERS`: ipopt, fatrop,
  ``sqp-<qp>``, ``gn-<qp>`` with :class:`GaussNewtonSqp`), each solver's options and the map of
  its outcomes to :class:`MpcStatus`;
* :mod:`~ftc_opt.mpc.warm_start`, :mod:`~ftc_opt.mpc.guesses`, :mod:`~ftc_opt.mpc.reference`:
  initial guesses and reference samples; :mod:`~ftc_opt.mpc.result`: :class:`MpcResult`.

``rti=True`` makes an SQP solver do one iteration per call (real-time iteration). Every call is
warm-started by shifting the previous solution by the time elapsed since it (states
interpolated, controls held).
"""

from __future__ import annotations

from ..errors import MpcConfigError
from .bounds import UNBOUNDED
from .controller import ControllerMode, MpcController
from .costs import (
    AccelerationCost,
    CostTerm,
    GfsCost,
    StaticTerminalGfsCost,
    TorqueCost,
    TrackingCost,
    VelocityCost,
)
from .gauss_newton import GaussNewtonSqp
from .gfs_mpc import GfsMPC
from .layout import DecisionLayout
from .problem import (
    DT_RANGE,
    N_RANGE,
    GfsState,
    MpcConstraints,
    MpcWeights,
    OptimalControlProblem,
    gfs_problem,
)
from .reference import Extrapolation
from .result import USABLE_TOLERANCE, MpcResult, MpcStatus
from .solvers import QP_SOLVERS, SOLVERS, SolverSpec, available_solvers, solver_available
from .stage import Formulation
from .transcription import MultipleShooting
from .warm_start import WarmStart

__all__ = [
    "DT_RANGE",
    "N_RANGE",
    "QP_SOLVERS",
    "SOLVERS",
    "UNBOUNDED",
    "USABLE_TOLERANCE",
    "AccelerationCost",
    "ControllerMode",
    "CostTerm",
    "DecisionLayout",
    "Extrapolation",
    "Formulation",
    "GaussNewtonSqp",
    "GfsCost",
    "GfsMPC",
    "GfsState",
    "MpcConfigError",
    "MpcConstraints",
    "MpcController",
    "MpcResult",
    "MpcStatus",
    "MpcWeights",
    "MultipleShooting",
    "OptimalControlProblem",
    "SolverSpec",
    "StaticTerminalGfsCost",
    "TorqueCost",
    "TrackingCost",
    "VelocityCost",
    "WarmStart",
    "available_solvers",
    "gfs_problem",
    "solver_available",
]
