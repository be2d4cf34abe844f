"""A quadratic program as data, and the result of solving one.

A :class:`QpProblem` is

    minimise ½ zᵀ H z + gᵀ z   subject to   A z = b,   l ≤ C z ≤ u,   lb ≤ z ≤ ub

Building a problem (controllers, tests) is separate from solving it (:mod:`.backends`). A
:class:`QpSolution` carries a :class:`QpStatus`; ``found`` says whether ``z`` solves the problem.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..errors import ShapeError

Array = NDArray[np.float64]


@dataclass
class QpProblem:
    """Dense QP data (see module docstring). Empty blocks have zero rows."""

    H: Array
    g: Array
    A: Array
    b: Array
    C: Array
    l: Array  # noqa: E741  (the usual QP name of the lower bound)
    u: Array
    lb: Array
    ub: Array

    @property
    def n(self) -> int:
        return self.H.shape[0]

    def validate(self) -> None:
        """Raise ShapeError when blocks disagree in size."""
        n = self.n
        checks = {
            "H": (self.H.shape, (n, n)),
            "g": (self.g.shape, (n,)),
            "A": (self.A.shape[1:], (n,)),
            "b": (self.b.shape, (self.A.shape[0],)),
            "C": (self.C.shape[1:], (n,)),
            "l": (self.l.shape, (self.C.shape[0],)),
            "u": (self.u.shape, (self.C.shape[0],)),
            "lb": (self.lb.shape, (n,)),
            "ub": (self.ub.shape, (n,)),
        }
        for name, (got, want) in checks.items():
            if got != want:
                raise ShapeError(f"QP block {name} has shape {got}, expected {want}")

    def objective(self, z: Array) -> float:
        return float(0.5 * z @ self.H @ z + self.g @ z)

    def violation(self, z: Array) -> float:
        """Largest constraint violation of z (0 when feasible)."""
        v = [0.0]
        if self.A.shape[0]:
            v.append(float(np.abs(self.A @ z - self.b).max()))
        if self.C.shape[0]:
            cz = self.C @ z
            v.append(float(np.maximum(self.l - cz, cz - self.u).max()))
        v.append(float(np.maximum(self.lb - z, z - self.ub).max()))
        return max(v)


class QpStatus(enum.Enum):
    """How a solve ended."""

    SOLVED = "solved"  # within tolerance
    MAX_ITER = "max_iter"  # the iteration limit was reached first
    PRIMAL_INFEASIBLE = "primal_infeasible"
    DUAL_INFEASIBLE = "dual_infeasible"
    NOT_FINITE = "not_finite"  # the solver returned NaN or infinity
    FAILED = "failed"  # any other failure (backend error, constraint violation, ...)


@dataclass
class QpSolution:
    """Outcome of one solve: ``found`` is True only for a solution within tolerance.

    ``code`` is the :class:`QpStatus`; ``status`` the backend's own word for it.
    """

    found: bool
    status: str
    z: Array
    iterations: int = 0
    solve_us: float = 0.0
    extras: dict[str, float] = field(default_factory=dict)
    code: QpStatus = QpStatus.FAILED
