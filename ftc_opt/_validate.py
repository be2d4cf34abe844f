"""Small validation helpers used at construction time and at the entry of public calls."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ModelError, NonFiniteError, ShapeError


def as_vector(value: ArrayLike, size: int, name: str) -> NDArray[np.float64]:
    """Return ``value`` as a float64 vector of length ``size``; raise on shape or non-finite."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (size,):
        raise ShapeError(f"{name} must have shape ({size},), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise NonFiniteError(f"{name} contains non-finite values: {arr}")
    return arr


def as_matrix(value: ArrayLike, shape: tuple[int, int], name: str) -> NDArray[np.float64]:
    """Return ``value`` as a float64 matrix of the given shape; raise on shape or non-finite."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != shape:
        raise ShapeError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise NonFiniteError(f"{name} contains non-finite values")
    return arr


def as_number(value: object, what: str) -> float:
    """``value`` as a float; a :class:`~ftc_opt.errors.ModelError` naming ``what`` if it is not
    a number (bools are not numbers here)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ModelError(f"{what} must be a number, got {value!r}")
    return float(value)
