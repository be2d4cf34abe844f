"""Hand reference samples [x_d, ẋ_d, ẍ_d] (m, m/s, m/s²) at the node times of the horizon."""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_vector
from ..errors import ShapeError, UnknownNameError
from ..trajectories import TaskReference, Trajectory

Array = NDArray[np.float64]
Extrapolation = Literal["acceleration", "velocity", "hold"]
EXTRAPOLATIONS: tuple[Extrapolation, ...] = ("acceleration", "velocity", "hold")


def check_extrapolation(name: str) -> Extrapolation:
    """``name`` if it is one of :data:`EXTRAPOLATIONS`; raises UnknownNameError otherwise."""
    for e in EXTRAPOLATIONS:
        if name == e:
            return e
    raise UnknownNameError("extrapolation", name, EXTRAPOLATIONS)


def reference_samples(
    reference: Trajectory | TaskReference | ArrayLike,
    N: int,
    dt: float,
    t: float = 0.0,
    extrapolation: Extrapolation = "acceleration",
) -> Array:
    """The (N+1, 9) samples [x_d, ẋ_d, ẍ_d] at the node times t + k Δt from:

    * a :class:`Trajectory`: sampled at t + k Δt;
    * a :class:`TaskReference` (one instant): extrapolated over τ = k Δt as set by
      ``extrapolation``: ``"acceleration"`` x_d(t + τ) = x_d + ẋ_d τ + ½ ẍ_d τ²,
      ẋ_d(t + τ) = ẋ_d + ẍ_d τ; ``"velocity"`` (ẍ_d taken as 0); ``"hold"`` (x_d held,
      ẋ_d = ẍ_d = 0);
    * an (N+1, 9) array; or an (N+1, 3) array of positions (zero ẋ_d and ẍ_d).

    Raises:
        ShapeError: an array of another shape, or with non-finite values.
    """
    if isinstance(reference, Trajectory):
        out = np.empty((N + 1, 9))
        tr = TaskReference()
        times = np.asarray(float(t) + dt * np.arange(N + 1), dtype=np.float64)
        for i, ti in enumerate(times):
            reference.sample(float(ti), tr)
            out[i, 0:3], out[i, 3:6], out[i, 6:9] = tr.x, tr.xd, tr.xdd
        return out
    if isinstance(reference, TaskReference):
        tau = dt * np.arange(N + 1)[:, None]
        x = as_vector(reference.x, 3, "reference x")
        xd = as_vector(reference.xd, 3, "reference xd")
        xdd = as_vector(reference.xdd, 3, "reference xdd")
        if extrapolation == "hold":
            xd, xdd = np.zeros(3), np.zeros(3)
        elif extrapolation == "velocity":
            xdd = np.zeros(3)
        return np.hstack(
            [
                x + xd * tau + 0.5 * xdd * tau**2,
                xd + xdd * tau,
                np.broadcast_to(xdd, (N + 1, 3)),
            ]
        )
    arr = np.asarray(reference, dtype=float)
    if arr.shape == (N + 1, 3):
        arr = np.hstack([arr, np.zeros((N + 1, 6))])
    if arr.shape != (N + 1, 9):
        raise ShapeError(
            f"reference samples must have shape ({N + 1}, 9) or ({N + 1}, 3), got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ShapeError("reference samples contain non-finite values")
    return arr
