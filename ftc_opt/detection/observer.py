"""The generalized-momentum residual observer (De Luca and Mattone, ICRA 2003; Haddadin, De Luca
and Albu-Schäffer, IEEE T-RO 33(6), 2017).

With p = A(q) q̇ the generalized momentum, the arm obeys ṗ = τ + Cᵀ(q, q̇) q̇ − g(q) − D q̇ + τ_f,
where τ is the commanded torque, D the nominal viscous joint damping and τ_f every torque the
model does not explain: an actuator that delivers s τ instead of τ gives τ_f = (s − 1) τ (s = 0
free-swinging), a brake its reaction, model error the rest. The residual

    r(t) = K_O [ p(t) − p(0) − ∫₀ᵗ (τ + Cᵀ q̇ − g − D q̇ + r) ds ]

obeys ṙ = K_O (τ_f − r): each component is τ_f of that joint through a first-order low-pass of
bandwidth K_O (1/s), needing no joint acceleration. Discretised at the control period Δt with the
torque held over the period (zero-order hold) and the other terms at the previous tick:

    I_k = I_{k−1} + Δt (τ_{k−1} + Cᵀ_{k−1} q̇_{k−1} − g_{k−1} − D q̇_{k−1} + r_{k−1})
    r_k = K_O (p_k − p_0 − I_k)

so that r_k = (1 − K_O Δt) r_{k−1} + K_O Δt τ_f,k−1 to first order (stable for K_O Δt < 2). The
observer also filters the command through the same recursion, τ̂_k, so that a degraded
actuator shows as r = (s − 1) τ̂ exactly (the filters are linear and equal).

Measured velocity. When q̇ is the backward difference of the encoder over one period, low-passed
by q̇̃_k = α q̇̃_{k−1} + (1 − α) v_k (:class:`~.sensing.EncoderSensor`), the measured momentum lags
the true one by about Δt/2 + α Δt/(1 − α), and during fast motion that lag alone leaves a
residual of the order of K_O × lag × A q̈. The observer then passes its integrand u (the
bracket above) through the same chain, ū_k = α ū_{k−1} + (1 − α) (u_{k−1} + u_{k−2}) / 2, so that
both sides of r lag alike and r ≈ τ_f through the lag, the observer's low-pass and nothing else
(``velocity_filter`` = α; ``differenced`` = True).

C is Pinocchio's Coriolis matrix with Ȧ = C + Cᵀ (``computeCoriolisMatrix``).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..errors import DetectionConfigError
from ..model.robot import RobotModel

Array = NDArray[np.float64]


class MomentumObserver:
    """Residual r ≈ τ_f per joint (N m) from measured (q, q̇) and the commanded torque."""

    def __init__(
        self,
        robot: RobotModel,
        gain: float = 100.0,
        dt: float = 0.002,
        velocity_filter: float = 0.0,
        differenced: bool = False,
    ) -> None:
        if not (math.isfinite(gain) and gain > 0.0):
            raise DetectionConfigError(f"observer gain K_O must be > 0 (1/s), got {gain!r}")
        if not (math.isfinite(dt) and dt > 0.0):
            raise DetectionConfigError(f"observer period dt must be > 0 (s), got {dt!r}")
        if gain * dt >= 2.0:
            raise DetectionConfigError(
                f"K_O dt = {gain * dt:g} must be < 2 for a stable discrete observer "
                f"(gain {gain} 1/s, dt {dt} s)"
            )
        if not 0.0 <= velocity_filter < 1.0:
            raise DetectionConfigError(
                f"velocity_filter α must be in [0, 1), got {velocity_filter!r}"
            )
        self.robot = robot
        self.velocity_filter = float(velocity_filter)
        self.differenced = bool(differenced)
        self.gain = float(gain)
        self.dt = float(dt)
        k = robot.nq
        self.k = k
        self._model = robot.model
        self._data = robot.model.createData()
        self.damping = np.asarray(robot.mj_model.dof_damping[:k], dtype=float).copy()
        self.r = np.zeros(k)
        """Residual (N m): the unexplained joint torque, low-passed at K_O."""
        self.tau_filtered = np.zeros(k)
        """The commanded torque through the residual's own low-pass (N m)."""
        self._p0 = np.zeros(k)
        self._p = np.zeros(k)  # the momentum at the last update
        self._integral = np.zeros(k)
        self._flow = np.zeros(k)  # Cᵀ q̇ − g − D q̇ at the previous tick
        self._u_prev = np.zeros(k)  # integrand of the tick before (differenced velocity)
        self._u_filt = np.zeros(k)  # integrand through the velocity filter
        self._started = False
        self._primed = False

    def reset(self) -> None:
        self.r[:] = 0.0
        self.tau_filtered[:] = 0.0
        self._integral[:] = 0.0
        self._u_prev[:] = 0.0
        self._u_filt[:] = 0.0
        self._started = False
        self._primed = False

    def restart(self, joint: int, value: float = 0.0) -> None:
        """Restart joint ``joint``'s residual at ``value`` (N m) from the last update on, as if
        the observer had been started then with that residual: the torque it was tracking there
        (a released brake's, a recovered actuator's) is dropped instead of decaying at K_O. Each
        component of r has its own recursion, so the other joints are untouched."""
        self._integral[joint] = self._p[joint] - self._p0[joint] - value / self.gain
        self.r[joint] = value

    def update(self, q: Array, qd: Array, A: Array, g: Array, tau_prev: Array) -> Array:
        """Advance one control period to the state (q, q̇) (rad, rad/s) with inertia A and
        gravity torque g at it; ``tau_prev`` is the torque commanded over the period that just
        ended (N m, after the ±τ_max clip). Returns r (owned by the observer)."""
        p = self._p = A @ qd
        if not self._started:
            self._p0[:] = p
            self._started = True
        else:
            a = self.gain * self.dt
            u = self._flow + tau_prev
            if not self._primed:  # the filters start from the first integrand (at rest)
                self._u_prev[:] = u
                self._u_filt[:] = u
                self._primed = True
            if self.differenced:
                u, self._u_prev = 0.5 * (u + self._u_prev), u
            if self.velocity_filter > 0.0:
                self._u_filt *= self.velocity_filter
                self._u_filt += (1.0 - self.velocity_filter) * u
                u = self._u_filt
            self._integral += self.dt * (u + self.r)
            np.multiply(self.gain, p - self._p0 - self._integral, out=self.r)
            self.tau_filtered += a * (tau_prev - self.tau_filtered)
        C = pin.computeCoriolisMatrix(self._model, self._data, q, qd)
        np.subtract(C.T @ qd, g, out=self._flow)
        self._flow -= self.damping * qd
        return self.r
