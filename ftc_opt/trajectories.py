"""Hand reference trajectories x_d(t), ẋ_d(t), ẍ_d(t) (m, m/s, m/s^2) used by the experiments."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import as_vector


@dataclass
class TaskReference:
    """Desired hand position, velocity and acceleration at one instant (preallocated, mutable)."""

    x: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    xd: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    xdd: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))


class Trajectory:
    """Base class: ``sample(t, out)`` writes the reference at time t (s) into ``out``."""

    def __init__(self, x0: ArrayLike) -> None:
        self.x0 = as_vector(x0, 3, "x0").copy()

    def sample(self, t: float, out: TaskReference) -> TaskReference:
        raise NotImplementedError

    def __call__(self, t: float) -> TaskReference:
        return self.sample(t, TaskReference())


class Regulation(Trajectory):
    """Hold x_d = x₀."""

    def sample(self, t: float, out: TaskReference) -> TaskReference:
        out.x[:] = self.x0
        out.xd[:] = 0.0
        out.xdd[:] = 0.0
        return out


def _quintic(s: float) -> tuple[float, float, float]:
    """Minimum-jerk profile p(s) = 10s³ − 15s⁴ + 6s⁵ and its first two derivatives."""
    s = min(max(s, 0.0), 1.0)
    return (
        10 * s**3 - 15 * s**4 + 6 * s**5,
        30 * s**2 - 60 * s**3 + 30 * s**4,
        60 * s - 180 * s**2 + 120 * s**3,
    )


class QuinticSegments(Trajectory):
    """Consecutive straight moves by ``displacements`` (m), each of ``duration`` s, from ``t0``.

    Each segment follows a quintic (minimum-jerk) time law with zero velocity and acceleration at
    both ends, so the reference is C² continuous.
    """

    def __init__(
        self,
        x0: ArrayLike,
        displacements: Sequence[ArrayLike],
        t0: float,
        duration: float,
    ) -> None:
        super().__init__(x0)
        self.displacements = [as_vector(d, 3, "displacement") for d in displacements]
        self.t0 = float(t0)
        self.duration = float(duration)
        starts = [self.x0.copy()]
        for d in self.displacements:
            starts.append(starts[-1] + d)
        self._starts = starts

    @property
    def t_end(self) -> float:
        return self.t0 + self.duration * len(self.displacements)

    def sample(self, t: float, out: TaskReference) -> TaskReference:
        T = self.duration
        if t < self.t0:
            out.x[:], out.xd[:], out.xdd[:] = self.x0, 0.0, 0.0
            return out
        i = int((t - self.t0) // T)
        if i >= len(self.displacements):
            out.x[:], out.xd[:], out.xdd[:] = self._starts[-1], 0.0, 0.0
            return out
        p, dp, ddp = _quintic((t - self.t0 - i * T) / T)
        d = self.displacements[i]
        out.x[:] = self._starts[i] + p * d
        out.xd[:] = dp / T * d
        out.xdd[:] = ddp / T**2 * d
        return out


class CosineTravel(Trajectory):
    """x_d(t) = x₀ + a (1 − cos(2π (t − t0)/T)) e for t ≥ t0, else x₀ (the paper's Fig. 5 task)."""

    def __init__(
        self,
        x0: ArrayLike,
        amplitude: float = 0.1,
        period: float = 4.0,
        t0: float = 3.0,
        axis: ArrayLike = (1.0, 0.0, 0.0),
    ) -> None:
        super().__init__(x0)
        self.amplitude = float(amplitude)
        self.period = float(period)
        self.t0 = float(t0)
        e = as_vector(axis, 3, "axis")
        self.axis = e / np.linalg.norm(e)

    def sample(self, t: float, out: TaskReference) -> TaskReference:
        if t < self.t0:
            out.x[:], out.xd[:], out.xdd[:] = self.x0, 0.0, 0.0
            return out
        w = 2 * np.pi / self.period
        ph = w * (t - self.t0)
        a = self.amplitude
        out.x[:] = self.x0 + a * (1 - np.cos(ph)) * self.axis
        out.xd[:] = a * w * np.sin(ph) * self.axis
        out.xdd[:] = a * w * w * np.cos(ph) * self.axis
        return out


def _ramp_integral(u: float) -> float:
    """∫₀ᵘ p(s) ds of the quintic ramp p(s) = 10s³ − 15s⁴ + 6s⁵, for u in [0, 1]."""
    return 2.5 * u**4 - 3.0 * u**5 + u**6


class Circle(Trajectory):
    """A circle of ``radius`` (m) through x₀ in the plane spanned by ``u`` and ``v``.

    x_d = c + r (cos φ u + sin φ v) with centre c = x₀ − r u, so x_d(t0) = x₀. The angular speed
    φ̇ ramps from 0 to ω = 2π/period along the quintic ramp p(s) over ``ramp`` s and stays at ω
    after it, so the reference starts at rest and is C² continuous:
    φ = ω T P(τ/T) for τ = t − t0 < T (P = ∫p, P(1) = 1/2), then ω (T/2 + τ − T); φ̇ = ω p(τ/T);
    φ̈ = ω p'(τ/T)/T. ``u`` and ``v`` are made orthonormal (Gram-Schmidt, u first).
    """

    def __init__(
        self,
        x0: ArrayLike,
        radius: float,
        period: float,
        u: ArrayLike,
        v: ArrayLike,
        t0: float = 0.5,
        ramp: float = 1.0,
    ) -> None:
        super().__init__(x0)
        if not (radius > 0 and period > 0 and ramp > 0):
            raise ValueError(
                f"radius, period and ramp must be positive: {radius}, {period}, {ramp}"
            )
        uu = as_vector(u, 3, "u")
        vv = as_vector(v, 3, "v")
        uu = uu / np.linalg.norm(uu)
        vv = vv - (vv @ uu) * uu
        vv = vv / np.linalg.norm(vv)
        self.radius, self.period, self.t0, self.ramp = (
            float(radius),
            float(period),
            float(t0),
            float(ramp),
        )
        self.u, self.v = uu, vv
        self.centre = self.x0 - self.radius * uu

    def sample(self, t: float, out: TaskReference) -> TaskReference:
        tau = t - self.t0
        if tau <= 0.0:
            out.x[:], out.xd[:], out.xdd[:] = self.x0, 0.0, 0.0
            return out
        w = 2 * np.pi / self.period
        T = self.ramp
        if tau < T:
            s = tau / T
            p, dp, _ = _quintic(s)
            phi, phid, phidd = w * T * _ramp_integral(s), w * p, w * dp / T
        else:
            phi, phid, phidd = w * (0.5 * T + tau - T), w, 0.0
        c, sn = np.cos(phi), np.sin(phi)
        r = self.radius
        radial = c * self.u + sn * self.v
        tangent = -sn * self.u + c * self.v
        out.x[:] = self.centre + r * radial
        out.xd[:] = r * phid * tangent
        out.xdd[:] = r * phidd * tangent - r * phid * phid * radial
        return out
