"""Argument checks shared by the episode modules: times and rates must be real numbers."""

from __future__ import annotations

import math

import numpy as np

from ..errors import ArgumentTypeError, SimulationError


def real(value: object, what: str, unit: str) -> float:
    """``value`` as a float; :class:`ArgumentTypeError` for a string, None, bool or array.

    ``what`` names the argument and ``unit`` its unit in the message (e.g. "t_fail", "s").
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.integer, np.floating)
    ):
        raise ArgumentTypeError(
            f"{what} must be a number ({unit}), got {value!r} of type {type(value).__name__}"
        )
    return float(value)


def finite(value: object, what: str, unit: str) -> float:
    """:func:`real`, and finite (else :class:`SimulationError`)."""
    x = real(value, what, unit)
    if not math.isfinite(x):
        raise SimulationError(f"{what} must be finite ({unit}), got {x}")
    return x
