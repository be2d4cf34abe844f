"""The warm start of the MPC: the previous solution, shifted by the time elapsed since it."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .layout import DecisionLayout, shift_blocks

Array = NDArray[np.float64]


class WarmStart:
    """Memory of the last kept iterate w and multipliers (λ_g, λ_x) and of its time.

    :meth:`shifted` moves w forward by the elapsed time e (``DecisionLayout.shift`` by e / Δt
    steps: states interpolated, controls held), λ_g by round(e / Δt) whole steps (last block
    repeated), and keeps λ_x as it is.
    """

    def __init__(self, layout: DecisionLayout, dt: float) -> None:
        self.layout = layout
        self.dt = float(dt)
        self.w: Array | None = None
        self.lam_g: Array | None = None
        self.lam_x: Array | None = None
        self.t: float | None = None

    def store(self, w: Array, lam_g: Array | None, lam_x: Array | None, t: float) -> None:
        """Keep an iterate (w copied) of time t (s)."""
        self.w = w.copy()
        self.lam_g = lam_g
        self.lam_x = lam_x
        self.t = float(t)

    def clear(self) -> None:
        """Forget the kept iterate."""
        self.w = self.lam_g = self.lam_x = None
        self.t = None

    def elapsed(self, t: float | None) -> float:
        """Time since the kept iterate (s): Δt when either time is unknown."""
        if t is None or self.t is None:
            return self.dt
        return float(t) - self.t

    def shifted(self, elapsed: float) -> tuple[Array, Array | None, Array | None] | None:
        """(w, λ_g, λ_x) moved forward by ``elapsed`` s, or None if nothing is kept or the kept
        horizon no longer overlaps (elapsed outside [0, N Δt))."""
        N = self.layout.N
        if self.w is None or not (0.0 <= elapsed < N * self.dt):
            return None
        w = self.layout.shift(self.w, elapsed / self.dt)
        lam_g = lam_x = None
        if self.lam_g is not None and self.lam_x is not None:
            lam_g = shift_blocks(self.lam_g, N, round(elapsed / self.dt))
            lam_x = self.lam_x.copy()
        return w, lam_g, lam_x
