"""What the controller measures: joint encoders and a velocity estimate from them.

:class:`EncoderSensor` (the default sensor model of every run with failure detection) reports

    q̃_k = Q_δ(q_k + n_k),                 n_k ~ N(0, σ_q²), Q_δ(x) = δ round(x / δ)
    v_k = (q̃_k − q̃_{k−1}) / Δt            (backward difference over one control period Δt)
    q̇̃_k = α q̇̃_{k−1} + (1 − α) v_k,       α = exp(−2π f_c Δt)

a first-order low-pass of the differenced encoder at cut-off f_c (Hz); the first sample gives
q̇̃ = 0 (episodes start at rest). Defaults (:class:`SensorModel`): a 19-bit absolute encoder per
joint (δ = 2π / 2¹⁹ ≈ 1.2e-5 rad), no extra noise, f_c = 100 Hz (lag α Δt / (1 − α) ≈ 0.8 ms,
plus Δt / 2 of the difference) at 500 Hz.

Joint torque sensors (optional, ``torque_noise`` not None; many torque-controlled arms have
them) report the torque the drive applied to the link over the last physics step of the period
that just ended, τ̃_k = τ_drive + w_k, w_k ~ N(0, σ_τ²): the actuator's delivered torque plus,
on a locked joint, the brake's (the runner passes it, :meth:`EncoderSensor.measure_torque`).
Joint friction is taken to act on the link side of the sensor, so a healthy joint reads its
clipped command exactly, up to the noise. A typical figure for a strain-gauge joint torque
sensor is σ_τ of a few hundredths of a newton metre; :data:`TORQUE_SENSOR_NOISE` is used by
the campaigns' ``observer_torque`` detection.

Noise comes from a generator seeded at construction and re-seeded by ``reset``, so an episode's
noise sequence is reproducible.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import DetectionConfigError

ENCODER_19_BIT = 2.0 * math.pi / 2**19
"""Quantum (rad) of a 19-bit absolute encoder."""

TORQUE_SENSOR_NOISE = 0.05
"""Standard deviation (N m) of the joint torque sensors' white noise in the campaigns."""


@dataclass(frozen=True)
class SensorModel:
    """Joint sensing: encoder noise σ_q (rad) and quantum δ (rad), velocity cut-off f_c (Hz),
    control period Δt (s), seed of the noise stream; joint torque sensors of noise σ_τ (N m) when
    ``torque_noise`` is not None (their noise has its own stream, so the encoders' readings do
    not depend on whether torque is sensed)."""

    q_noise: float = 0.0
    q_quantum: float = ENCODER_19_BIT
    velocity_cutoff: float = 100.0
    dt: float = 0.002
    seed: int = 0
    torque_noise: float | None = None

    @property
    def torque_sensors(self) -> bool:
        """Whether the joints have torque sensors."""
        return self.torque_noise is not None

    @property
    def velocity_alpha(self) -> float:
        """α = exp(−2π f_c Δt) of the velocity low-pass."""
        return math.exp(-2.0 * math.pi * self.velocity_cutoff * self.dt)

    def __post_init__(self) -> None:
        for name in ("q_noise", "q_quantum"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise DetectionConfigError(f"{name} must be a finite number ≥ 0, got {v!r}")
        for name in ("velocity_cutoff", "dt"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise DetectionConfigError(f"{name} must be a finite number > 0, got {v!r}")
        tn = self.torque_noise
        real = isinstance(tn, numbers.Real) and not isinstance(tn, bool)
        if tn is not None and not (real and math.isfinite(tn) and tn >= 0):
            raise DetectionConfigError(
                f"torque_noise must be None (no torque sensors) or a finite number ≥ 0 N m, "
                f"got {tn!r}"
            )


def noisy_quantised(
    x: NDArray[np.float64],
    rng: np.random.Generator,
    sigma: float,
    quantum: float,
    out: NDArray[np.float64],
) -> None:
    """out = Q_δ(x + n), n ~ N(0, σ²) drawn from ``rng`` (none when σ = 0), Q_δ the rounding to
    the quantum δ (none when δ = 0)."""
    np.copyto(out, x)
    if sigma > 0.0:
        out += rng.normal(0.0, sigma, x.shape)
    if quantum > 0.0:
        np.divide(out, quantum, out=out)
        np.round(out, out=out)
        np.multiply(out, quantum, out=out)


class EncoderSensor:
    """Quantised, noisy joint positions and their filtered backward difference (module
    docstring); implements the runner's ``Sensor`` protocol."""

    def __init__(self, model: SensorModel | None = None) -> None:
        self.model = model or SensorModel()
        self._alpha = self.model.velocity_alpha
        self._prev: NDArray[np.float64] | None = None
        self._v: NDArray[np.float64] | None = None
        self.reset()

    @property
    def measures_torque(self) -> bool:
        """Whether :meth:`measure_torque` is to be called (the model has torque sensors)."""
        return self.model.torque_sensors

    def reset(self) -> None:
        self._rng = np.random.default_rng(self.model.seed)
        self._torque_rng = np.random.default_rng((self.model.seed, 1))
        self._prev = None
        self._v = None

    def measure_torque(self, tau: NDArray[np.float64], tau_out: NDArray[np.float64]) -> None:
        """Write the torque sensors' reading (N m) of the drive torque ``tau``."""
        noisy_quantised(tau, self._torque_rng, self.model.torque_noise or 0.0, 0.0, tau_out)

    def measure(
        self,
        q: NDArray[np.float64],
        qd: NDArray[np.float64],
        q_out: NDArray[np.float64],
        qd_out: NDArray[np.float64],
    ) -> None:
        m = self.model
        noisy_quantised(q, self._rng, m.q_noise, m.q_quantum, q_out)
        if self._prev is None or self._v is None:
            self._prev = q_out.copy()
            self._v = np.zeros_like(q_out)
        else:
            a = self._alpha
            self._v *= a
            self._v += (1.0 - a) / m.dt * (q_out - self._prev)
            np.copyto(self._prev, q_out)
        np.copyto(qd_out, self._v)
