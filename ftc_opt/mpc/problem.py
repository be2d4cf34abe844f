"""The optimal-control problem of the MPC, as a description (no transcription, no solver).

Multiple shooting, N steps of length Δt, node times t + k Δt. State x_k = (q_k, q̇_k) ∈ R^{2k}
(rad, rad/s), control u_k ∈ R^k for k = 0 … N−1::

    minimise   Σ_terms Σ_stages ‖√w r(x_k, u_k)‖²             (:mod:`ftc_opt.mpc.costs`)
    subject to x_0 = (q(t), q̇(t))                                 (initial-value embedding)
               q̇_{k+1} = q̇_k + Δt q̈_k,  q_{k+1} = q_k + Δt q̇_{k+1}   (semi-implicit Euler)
               A(q_k) q̈_k = Γ_k − h(q_k, q̇_k)                         (full rigid-body dynamics)
               −τ_max ≤ Γ_k ≤ τ_max,  Γ_k,i = 0 for the failed joints i (and, optionally, for
               the anticipated joints from step j on: "what if it fails now")
               q_min + m ≤ q_k ≤ q_max − m,  |q̇_k| ≤ v_max  (k ≥ 1, joints with torque)

With the weights of :class:`MpcWeights` the objective of :func:`gfs_problem` is::

    Σ_{k=1}^{N} c_k [ w_𝓕 𝓕(q_k, c_q q̇_k, ẍ*_k) + w_x ‖x(q_k) − x_d,k‖² ]
        + Σ_{k=1}^{N} w_v ‖D q̇_k‖² + Σ_{k=0}^{N−1} w_Γ ‖Γ_k‖² + w_a ‖q̈_k‖²
        + w_s 𝓕(q_N, 0, 0)                                     (c_k = 1, c_N = ``terminal``)

with ẍ*_k = k_p (x_d,k − x(q_k)) + k_v (ẋ_d,k − J(q_k) q̇_k) + ẍ_d,k (k_p = 400 1/s²,
k_v = 40 1/s) and 𝓕 = ẍ_fᵀ W_𝓕 ẍ_f of :class:`~ftc_opt.indices.GfsIndex`, W_𝓕 guarding the
anticipated joints Š. D is diagonal: 1, and √``failed_velocity`` on the joints failed now (whose
state bounds are dropped: no bound can be enforced on a free-swinging joint, and imposing one
makes the problem infeasible as it swings).

Exploiting the dynamic terms. 𝓕(q, q̇, ẍ*) depends on q̇ (Coriolis terms, J̇q̇) and on ẍ*,
hence on the predicted hand error through k_p. An optimiser over the trajectory uses both: with
small tracking and velocity weights the plans keep a few mm of hand error (k_p e then cancels
the gravity term of ẍ_f) or keep the arm moving so that the velocity terms cancel it, and the
predicted 𝓕 is ~0 while the posture does not improve (measured: 𝓕 at rest stays ~30 while the
predicted one is 0.01). Hence the defaults w_x = 1e6 (1 mm costs 1) and w_v = 1, and the option
``gfs_state="rest"`` (c_q = 0 and k_p = k_v = 0 in the objective, i.e. 𝓕(q_k, 0, ẍ_d,k): the
predicted postures judged at rest for the planned hand acceleration), which behaves better at
regulation; ``"predicted"`` (c_q = 1) is the default and is better during fast motion with a
failure (see ``experiments/local_optima.py``). w_s (default 0) adds the end posture's 𝓕 at rest.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ..control import TaskGains
from ..errors import MpcConfigError, UnknownNameError
from ..indices import GfsIndex
from ..model.robot import RobotModel
from ..model.selection import JointSelection
from ..model.symbolic import SymbolicDynamics
from .costs import (
    AccelerationCost,
    CostTerm,
    GfsCost,
    StaticTerminalGfsCost,
    TorqueCost,
    TrackingCost,
    VelocityCost,
)
from .stage import Formulation

Array = NDArray[np.float64]
GfsState = Literal["predicted", "rest"]

N_RANGE = (2, 50)
"""Accepted horizon lengths (10-20 in use; shorter ones serve tests)."""
DT_RANGE = (0.005, 0.1)
"""Accepted step lengths in s (0.01-0.05 in use)."""


@dataclass(frozen=True)
class MpcWeights:
    """Weights of the objective (see the module docstring; units in the comments)."""

    gfs: float = 1.0  # w_𝓕, per (m/s^2)^2
    tracking: float = 1e6  # w_x, per m^2 (1 mm of hand error costs 1)
    velocity: float = 1.0  # w_v, per (rad/s)^2
    torque: float = 1e-5  # w_Γ, per (N m)^2
    acceleration: float = 1e-4  # w_a, per (rad/s^2)^2
    terminal: float = 1.0  # c_N, multiplier of the 𝓕 and tracking terms at the last node
    failed_velocity: float = 10.0  # multiplier of w_v on the joints failed now, -
    static_terminal: float = 0.0  # w_s, per (m/s^2)^2, on 𝓕(q_N, 0, 0): the end posture at rest

    def as_sqrt(self) -> Array:
        """(√w_𝓕, √w_x, √w_v, √w_Γ, √w_a, c_N, √w_s)."""
        vals = (self.gfs, self.tracking, self.velocity, self.torque, self.acceleration)
        return np.array(
            [*(math.sqrt(v) for v in vals), self.terminal, math.sqrt(self.static_terminal)]
        )

    def validate(self) -> MpcWeights:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (math.isfinite(v) and v >= 0.0):
                raise MpcConfigError(f"weight {f.name} must be finite and >= 0, got {v}")
        return self


@dataclass(frozen=True)
class MpcConstraints:
    """Bounds of the problem besides the dynamics (units in the comments).

    The torque limits are the robot's τ_max (scaled by a degraded actuator's factor); the joints
    without torque at a step (failed, or anticipated from ``fail_from`` on) get |Γ_i| ≤
    ``zero_torque_band`` in the inverse form (interior-point QP solvers stall on zero-width
    general constraints; controllers zero that torque exactly) and no state bounds.
    """

    limit_margin: float = 0.02  # m of q_min + m ≤ q ≤ q_max − m, rad
    max_velocity: float | None = None  # cap on the planned joint speeds besides v_max, rad/s
    acceleration_limit: float = 500.0  # |q̈| bound of the inverse form, rad/s^2
    zero_torque_band: float = 1e-6  # N m
    fail_from: int | None = None  # step from which the anticipated joints have no torque

    def validate(self, N: int) -> MpcConstraints:
        if not (math.isfinite(self.limit_margin) and self.limit_margin >= 0.0):
            raise MpcConfigError(f"limit_margin must be >= 0 rad, got {self.limit_margin}")
        if self.max_velocity is not None and not (self.max_velocity > 0.0):
            raise MpcConfigError(f"max_velocity must be > 0 rad/s, got {self.max_velocity}")
        band = self.zero_torque_band
        if not (math.isfinite(band) and band >= 0.0):
            raise MpcConfigError(f"zero_torque_band must be >= 0 N m, got {band}")
        if not (self.acceleration_limit > 0.0):
            raise MpcConfigError(f"acceleration_limit must be > 0, got {self.acceleration_limit}")
        check_fail_from(self.fail_from, N)
        return self


def check_fail_from(fail_from: int | None, N: int) -> int | None:
    """``fail_from`` as an int in 0 … N−1, or None. Raises MpcConfigError otherwise."""
    if fail_from is None:
        return None
    if isinstance(fail_from, bool) or not isinstance(fail_from, (int, np.integer)):
        raise MpcConfigError(f"fail_from must be an integer step or None, got {fail_from!r}")
    if not 0 <= int(fail_from) < N:
        raise MpcConfigError(f"fail_from must be in 0..{N - 1}, got {fail_from}")
    return int(fail_from)


@dataclass(frozen=True)
class WeightedCost:
    """A cost term of the problem and its weight w (unit: ``term.unit``)."""

    term: CostTerm
    weight: float


@dataclass
class OptimalControlProblem:
    """What the MPC optimises (see the module docstring): robot, horizon, costs, constraints.

    A description only: :class:`~ftc_opt.mpc.transcription.MultipleShooting` turns it into an
    NLP and :mod:`ftc_opt.mpc.solvers` solves that. Costs are added by name
    (:meth:`add_cost`) and stacked in the order added, node and step terms stage by stage and
    terminal terms last.
    """

    robot: RobotModel
    gfs: GfsIndex  # the GFS of the anticipated joints Š (its weight W_𝓕 included)
    dynamics: SymbolicDynamics
    N: int
    dt: float  # s
    formulation: Formulation = "inverse"
    gfs_state: GfsState = "predicted"
    gains: TaskGains = field(default_factory=TaskGains)  # of ẍ*
    constraints: MpcConstraints = field(default_factory=MpcConstraints)
    terminal: float = 1.0  # c_N, multiplier of the node terms at the last node
    costs: dict[str, WeightedCost] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.formulation not in ("inverse", "forward"):
            raise UnknownNameError("formulation", self.formulation, ("inverse", "forward"))
        if self.gfs_state not in ("predicted", "rest"):
            raise UnknownNameError("GFS state", self.gfs_state, ("predicted", "rest"))
        N = self.N
        if isinstance(N, bool) or not isinstance(N, (int, np.integer)):
            raise MpcConfigError(f"N must be an integer, got {N!r}")
        if not N_RANGE[0] <= int(N) <= N_RANGE[1]:
            raise MpcConfigError(f"N must be in {N_RANGE[0]}..{N_RANGE[1]}, got {N}")
        self.N = int(N)
        dt = float(self.dt)
        if not (math.isfinite(dt) and DT_RANGE[0] <= dt <= DT_RANGE[1]):
            raise MpcConfigError(f"dt must be in [{DT_RANGE[0]}, {DT_RANGE[1]}] s, got {dt}")
        self.dt = dt

    @property
    def k(self) -> int:
        """Number of joints."""
        return self.robot.nq

    @property
    def anticipated(self) -> JointSelection:
        """The failure-anticipated joints Š (those the GFS guards)."""
        return self.gfs.selection

    def add_cost(self, name: str, term: CostTerm, weight: float) -> OptimalControlProblem:
        """Add ``term`` with weight ``weight`` (≥ 0) under ``name``; returns the problem."""
        if name in self.costs:
            raise MpcConfigError(f"the problem already has a cost named {name!r}")
        if not (math.isfinite(weight) and weight >= 0.0):
            raise MpcConfigError(f"weight {name} must be finite and >= 0, got {weight}")
        self.costs[name] = WeightedCost(term, float(weight))
        return self

    def weight(self, name: str) -> float:
        """Weight of the cost ``name``."""
        if name not in self.costs:
            raise UnknownNameError("cost", name, tuple(self.costs))
        return self.costs[name].weight


def gfs_problem(
    robot: RobotModel,
    gfs: GfsIndex,
    dynamics: SymbolicDynamics,
    N: int,
    dt: float,
    weights: MpcWeights | None = None,
    *,
    formulation: Formulation = "inverse",
    gfs_state: GfsState = "predicted",
    gains: TaskGains | None = None,
    constraints: MpcConstraints | None = None,
) -> OptimalControlProblem:
    """The project's problem (module docstring): the six terms of :mod:`ftc_opt.mpc.costs`
    weighted by ``weights`` (default :class:`MpcWeights`)."""
    w = (weights or MpcWeights()).validate()
    ocp = OptimalControlProblem(
        robot,
        gfs,
        dynamics,
        N,
        dt,
        formulation=formulation,
        gfs_state=gfs_state,
        gains=gains or TaskGains(),
        constraints=constraints or MpcConstraints(),
        terminal=w.terminal,
    )
    ocp.constraints.validate(ocp.N)
    ocp.add_cost("gfs", GfsCost(), w.gfs)
    ocp.add_cost("tracking", TrackingCost(), w.tracking)
    ocp.add_cost("velocity", VelocityCost(w.failed_velocity), w.velocity)
    ocp.add_cost("torque", TorqueCost(), w.torque)
    ocp.add_cost("acceleration", AccelerationCost(), w.acceleration)
    ocp.add_cost("static_terminal", StaticTerminalGfsCost(), w.static_terminal)
    return ocp
