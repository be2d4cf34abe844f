"""The least-squares fit behind isolation: what a torque becomes in the residual, and ŝ from it.

An actuator that delivers s τ of its command τ leaves the torque (s − 1) τ unexplained, which
reaches the isolator's residual e through a linear, time-invariant chain (the velocity's
difference and filter, the observer's low-pass, the residual filter: :class:`ResidualChain`).
:class:`ScaleFit` fits e = (s − 1) φ (φ the command through that chain) by least squares, with the
joint's own viscous and Coulomb friction as two more, ridge-regularised, unknowns.
:class:`ChainResponse` fits every candidate onset of a fault at once from the chain's impulse
response.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
ChainArgs = tuple[float, float, int, float, bool]


class ResidualChain:
    """What a torque acting at a joint becomes in the isolator's residual: the velocity's
    difference and filter (matched by the observer), the observer's low-pass, the residual
    filter; one scalar signal."""

    def __init__(self, a: float, b: float, stages: int, alpha: float, differenced: bool) -> None:
        self.a, self.b, self.alpha, self.differenced = a, b, alpha, differenced
        self.last = 0.0
        self.filt = 0.0
        self.obs = 0.0
        self.stage = [0.0] * stages
        self.out = 0.0

    def step(self, u: float) -> float:
        if self.differenced:
            u, self.last = 0.5 * (u + self.last), u
        if self.alpha > 0.0:
            self.filt = self.alpha * self.filt + (1.0 - self.alpha) * u
            u = self.filt
        self.obs += self.a * (u - self.obs)
        x = self.obs
        for i, y in enumerate(self.stage):
            y += self.b * (x - y)
            self.stage[i] = x = y
        self.out = x
        return x

    def state(self) -> list[float]:
        """The chain's internal state (last input, velocity filter, observer, stages)."""
        return [self.last, self.filt, self.obs, *self.stage]

    def set_state(self, v: NDArray[np.float64]) -> None:
        self.last, self.filt, self.obs = float(v[0]), float(v[1]), float(v[2])
        self.stage = [float(y) for y in v[3:]]
        self.out = self.stage[-1] if self.stage else self.obs


FRICTION_PRIOR = (1.0, 2.0)
"""Scales (N m s/rad, N m) of the viscous and Coulomb friction the fit allows at a failed joint
(a back-driven gearbox) without evidence: a ridge of σ² n / scale² with σ = 0.3 N m."""


class ScaleFit:
    """Least squares of e = (s − 1) φ (φ the command through the residual's chain), with, when
    ``friction`` is set, the joint's own viscous and Coulomb friction −d q̇ − c sign q̇ (through
    the same chain) as two more unknowns, so that a free joint whose back-driven gearbox resists
    its motion is not taken for a degraded actuator."""

    def __init__(self, chain: tuple[float, float, int, float, bool], forget: float, friction: bool):
        self.forget = forget
        self.friction = friction
        self._tau = ResidualChain(*chain)
        self._v = ResidualChain(*chain) if friction else None
        self._c = ResidualChain(*chain) if friction else None
        n = 3 if friction else 1
        self.S = np.zeros((n, n))
        self.g = np.zeros(n)
        self.count = 0.0
        self.phi = 0.0
        self._x = np.zeros(n)
        self._xx = np.zeros((n, n))

    @property
    def s_pp(self) -> float:
        return float(self.S[0, 0])

    def advance(self, tau_prev: float, qd: float = 0.0) -> None:
        """Step the regressors' chains by one tick (x = the new regressor row)."""
        x = self._x
        x[0] = self.phi = self._tau.step(tau_prev)
        if self._v is not None and self._c is not None:
            x[1] = self._v.step(-qd)
            x[2] = self._c.step(-math.copysign(1.0, qd) if qd != 0.0 else 0.0)

    def add(self, tau_prev: float, e: float, qd: float = 0.0) -> None:
        self.advance(tau_prev, qd)
        x = self._x
        f = self.forget
        self.S *= f
        self.S += np.outer(x, x, out=self._xx)
        self.g *= f
        self.g += e * x
        self.count = f * self.count + 1.0

    def coefficients(self) -> NDArray[np.float64]:
        """(s − 1[, d, c]) of the fit (the friction ones ridge-regularised)."""
        if not self.friction:
            return np.array([self.g[0] / self.S[0, 0]]) if self.S[0, 0] > 0 else np.zeros(1)
        ridge = np.diag([0.0, *(0.09 * self.count / s**2 for s in FRICTION_PRIOR)])
        try:
            return np.asarray(np.linalg.solve(self.S + ridge + 1e-12 * np.eye(3), self.g))
        except np.linalg.LinAlgError:
            return np.zeros(3)

    def scale(self, min_excitation: float) -> float | None:
        """ŝ, or None while Σ φ² < ``min_excitation`` (N² m²)."""
        if self.S[0, 0] < min_excitation:
            return None
        return 1.0 + float(self.coefficients()[0])


class ChainResponse:
    """The chain's response to a unit input, for fits restarted at any tick of a window.

    ``T`` (n × n), T[k, i] = h[k − i]: the response at tick k to a unit input at tick i with the
    chain at rest before i, so that a regressor restarted at k₀ is T u with u zeroed before k₀;
    ``states[m]``: the chain's internal state m ticks after a unit input."""

    def __init__(self, chain: ChainArgs, n: int) -> None:
        c = ResidualChain(*chain)
        rows = []
        for i in range(n):
            c.step(1.0 if i == 0 else 0.0)
            rows.append(c.state())
        self.states = np.array(rows)
        h = self.states[:, -1]
        lag = np.arange(n)[:, None] - np.arange(n)[None, :]
        self.T = np.where(lag >= 0, h[np.clip(lag, 0, n - 1)], 0.0)

    def best_onset(
        self, e: Array, tau: Array, qd: Array, offsets: NDArray[np.int_], fit: ScaleFit
    ) -> int:
        """Fit e = (s − 1) φ + friction over the window (e, command ``tau``, velocity ``qd``,
        oldest first) with the regressors restarted at each candidate offset, score each by its
        squared error over the whole window (e itself before the offset, where the regressors
        are zero), and leave the best one's fit in ``fit`` (a fresh :class:`ScaleFit` with
        friction), its chains set to the state they reach from the offset to now so that it
        continues tick by tick. Returns the best offset (the first of equal scores)."""
        span = len(e)
        live = np.arange(span)[None, :] >= offsets[:, None]  # (candidates, span)
        T = self.T[:span, :span]
        inputs = (tau, -qd, -np.sign(qd))  # of φ, of the viscous and the Coulomb regressor
        X = [(live * u) @ T.T for u in inputs]
        S = np.empty((len(offsets), 3, 3))
        for a in range(3):
            for b in range(a, 3):
                S[:, a, b] = S[:, b, a] = np.einsum("cl,cl->c", X[a], X[b])
        g = np.stack([x @ e for x in X], axis=-1)
        count = (span - offsets).astype(float)
        ridge = np.zeros_like(S)
        for i, scale in enumerate(FRICTION_PRIOR, start=1):
            ridge[:, i, i] = 0.09 * count / scale**2
        ridge += 1e-12 * np.eye(3)
        try:
            c = np.linalg.solve(S + ridge, g[..., None])[..., 0]
        except np.linalg.LinAlgError:
            c = np.zeros_like(g)
        sse = -2.0 * np.einsum("ci,ci->c", c, g) + np.einsum("ci,cij,cj->c", c, S, c)
        best = int(np.argmin(sse))
        m = span - int(offsets[best])  # ticks from the onset to now
        response = self.states[:m][::-1].T  # chain state now per unit input at a tick
        for chain, u in zip((fit._tau, fit._v, fit._c), inputs, strict=True):
            if chain is not None:
                chain.set_state(response @ u[span - m :])
        fit.phi = float(X[0][best, -1])
        fit.S[:] = S[best]
        fit.g[:] = g[best]
        fit.count = float(count[best])
        return int(offsets[best])


class RecoveryWatch:
    """A joint announced healthy again, after a failure (its residual restarted at its
    baseline) or after a false detection (its residual taken as the baseline), watched for
    ``ticks`` ticks, so that e = (s − 1) φ of the commands since then (with the joint's
    friction): :meth:`add` returns ŝ of that fit once the commands have excited it
    (Σ φ² ≥ ``min_excitation``, N² m²), None before; ``left`` counts the ticks down, and
    ``start`` is the tick the watch began."""

    def __init__(self, chain: ChainArgs, ticks: int, min_excitation: float, start: int) -> None:
        self.fit = ScaleFit(chain, 1.0, True)
        self.left = ticks
        self.min_excitation = min_excitation
        self.start = start

    def add(self, tau_prev: float, e: float, qd: float) -> float | None:
        self.fit.add(tau_prev, e, qd)
        self.left -= 1
        return self.fit.scale(self.min_excitation)
