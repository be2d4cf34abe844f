"""The decision vector of the multiple-shooting NLP: w = (x_0, u_0, x_1, u_1, …, u_{N−1}, x_N).

x_k = (q_k, q̇_k) (rad, rad/s) are the states at the node times t + k Δt and u_k the controls
of the steps (q̈_k in rad/s² in the inverse-dynamics form, Γ_k in N m in the forward one).
Trajectories are read between nodes as the discretisation implies: states linear in time
between nodes, controls held over their step (:func:`interpolate`, :func:`held_index`). The
warm start (:meth:`DecisionLayout.shift`) and the controller's plan both read them so.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
IntArray = NDArray[np.int_]


def interpolate(X: Array, s: Array) -> Array:
    """Rows of X (N+1 nodes) at fractional node indices s ≥ 0: linear between nodes, X_N at
    and past the last node."""
    N = X.shape[0] - 1
    i0 = np.minimum(np.floor(s).astype(int), N)
    i1 = np.minimum(i0 + 1, N)
    fr = (s - i0)[:, None]
    fr[i0 == N] = 0.0
    return np.asarray((1 - fr) * X[i0] + fr * X[i1], dtype=np.float64)


def held_index(s: Array, N: int) -> IntArray:
    """Index of the step (0 … N−1) whose control holds at fractional node indices s ≥ 0."""
    return np.asarray(np.minimum(np.floor(s).astype(int), N - 1), dtype=np.int_)


def shift_blocks(lam: Array, N: int, shift: int) -> Array:
    """Shift per-step blocks (e.g. constraint multipliers) forward by ``shift`` steps,
    repeating the last one."""
    blocks = lam.reshape(N, -1)
    idx = np.minimum(np.arange(N) + max(shift, 0), N - 1)
    return np.asarray(blocks[idx].ravel(), dtype=np.float64)


class DecisionLayout:
    """Offsets of the states and controls in w, and conversions (see the module docstring)."""

    def __init__(self, N: int, nx: int, nu: int) -> None:
        self.N, self.nx, self.nu = int(N), int(nx), int(nu)
        self.nw = (self.N + 1) * self.nx + self.N * self.nu

    def ix(self, i: int) -> int:
        """Offset of x_i in w."""
        return i * (self.nx + self.nu)

    def iu(self, i: int) -> int:
        """Offset of u_i in w."""
        return i * (self.nx + self.nu) + self.nx

    def states(self, w: Array) -> Array:
        """(N+1, nx) states of w."""
        return np.stack([w[self.ix(i) : self.ix(i) + self.nx] for i in range(self.N + 1)])

    def controls(self, w: Array) -> Array:
        """(N, nu) controls of w."""
        return np.stack([w[self.iu(i) : self.iu(i) + self.nu] for i in range(self.N)])

    def unpack(self, w: Array) -> tuple[Array, Array]:
        """(states, controls) of w."""
        return self.states(w), self.controls(w)

    def pack(self, X: Array, U: Array) -> Array:
        """w of (N+1, nx) states and (N, nu) controls."""
        w = np.empty(self.nw)
        for i in range(self.N + 1):
            w[self.ix(i) : self.ix(i) + self.nx] = X[i]
        for i in range(self.N):
            w[self.iu(i) : self.iu(i) + self.nu] = U[i]
        return w

    def shift(self, w: Array, steps: float) -> Array:
        """w moved forward by ``steps`` (fractional) steps: the node states interpolated, the
        controls held, the end repeated past the horizon."""
        X, U = self.unpack(w)
        s = np.asarray(steps + np.arange(self.N + 1), dtype=np.float64)
        return self.pack(interpolate(X, s), U[held_index(s[: self.N], self.N)])

    def symbols(self, w: Any) -> tuple[list[Any], list[Any]]:
        """The states and controls of a symbolic (CasADi) w, as lists of slices."""
        X = [w[self.ix(i) : self.ix(i) + self.nx] for i in range(self.N + 1)]
        U = [w[self.iu(i) : self.iu(i) + self.nu] for i in range(self.N)]
        return X, U
