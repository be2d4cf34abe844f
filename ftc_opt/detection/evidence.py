"""What a joint's recorded history says: whether something held it, and whether it is still.

The isolator's tests on the ring of its last ticks (:mod:`~ftc_opt.detection.isolation`, module
docstring, "Isolation" and "Torque sensors"): the held torque a joint torque sensor reads
(:func:`holds_torque`, :func:`constant_hold`), the one the momentum observer sees
(:func:`observed_hold`, :func:`held_since_onset`), and a joint's drift and still run
(:func:`stillness`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .fit import ChainResponse

Array = NDArray[np.float64]


def holds_torque(readings: Array, commands: Array, theta0: float) -> bool:
    """Whether joint torque sensor ``readings`` τ̃ (N m) over n ticks show a torque that the
    ``commands`` τ (N m) the actuator was given do not explain, at three standard errors of a
    reading noise θ₀/3: ĉ of the fit τ̃ = a τ + c (:func:`constant_hold`), or the mean of τ̃
    when the commands are too steady to fit or the line leaves more than twice that noise (a
    brake's stopping impulse, a held torque that changed within the window)
    (:mod:`~.isolation`'s docstring, "Torque sensors")."""
    n = len(readings)
    mean_tau = float(commands.mean())
    dev = commands - mean_tau
    spread = float(dev @ dev)
    if n > 2 and spread > 0.0 and mean_tau * mean_tau / spread <= 3.0 / n:
        line = constant_hold(readings, commands, theta0)
        if line is not None:  # the line fits the noise
            return abs(line[1]) > theta0 * math.sqrt(1.0 / n + mean_tau * mean_tau / spread)
    return bool(abs(float(readings.mean())) > theta0 / math.sqrt(n))


def constant_hold(readings: Array, commands: Array, theta0: float) -> tuple[float, float] | None:
    """(â, ĉ) of the least-squares line τ̃ = a τ + c through joint torque sensor ``readings``
    τ̃ (N m) against the ``commands`` τ (N m), when there are three or more, the commands vary
    and the line leaves at most twice the reading noise θ₀/3 (N m, per reading); None
    otherwise. A brake reads a ≈ 0 and c its held torque, a degraded actuator a its scale."""
    n = len(readings)
    mean_tau = float(commands.mean())
    dev = commands - mean_tau
    spread = float(dev @ dev)
    if n < 3 or spread <= 0.0:
        return None
    a = float(dev @ readings) / spread
    c = float(readings.mean()) - a * mean_tau
    res = readings - a * commands - c
    return (a, c) if float(res @ res) <= (n - 2) * (2.0 * theta0 / 3.0) ** 2 else None


def observed_hold(e: Array, tau: Array, response: ChainResponse, n: int) -> float:
    """The torque λ̂ (N m) that held a still joint over its newest ``n`` ticks, as the observer
    sees it, from its residual e and the commands ``tau`` since the onset (oldest first). A
    locked joint's actuator applies nothing, so e = λ ψ − φ, with φ the commands and ψ the unit
    step since the onset through the residual's chain (:class:`ChainResponse`); λ̂ is the least
    squares of e + φ = λ ψ, which a free joint that nothing pulls (e = −φ) gives as 0."""
    T = response.T[: len(tau), : len(tau)]
    held = (e + T @ tau)[-n:]
    step = T.sum(axis=1)[-n:]
    norm = float(step @ step)
    return float(step @ held) / norm if norm > 0.0 else 0.0  # 0: a chain that passes nothing


def held_since_onset(
    e: Array, tau: Array, n_seen: int, onset: int, response: ChainResponse, n: int
) -> float:
    """:func:`observed_hold` of the ticks since the ``onset`` (the whole ring if older: the chain
    has forgotten earlier commands) of a residual ``e`` and commands ``tau`` in the history ring
    (tick i at row i mod its length, ``n_seen`` ticks seen)."""
    n_h = len(e)
    ticks = np.arange(max(onset, n_seen - n_h + 1), n_seen) % n_h  # oldest first
    return observed_hold(e[ticks], tau[ticks], response, n)


def stillness(qs: Array, span: float) -> tuple[float, int]:
    """Of a joint's positions ``qs`` (rad, newest first): the drift, |mean of the newest three −
    mean of the oldest three| (fewer in short windows; the means average encoder noise), and the
    still run, the number of newest samples within ``span`` (rad) of the newest three's mean."""
    m = max(1, min(3, len(qs) // 3))
    ref = float(qs[:m].mean())
    off = np.abs(qs - ref) >= span
    return abs(ref - float(qs[-m:].mean())), int(np.argmax(off)) if off.any() else len(qs)
