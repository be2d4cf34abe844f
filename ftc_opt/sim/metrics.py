"""Scoring of an episode log: per-phase tracking, 𝓕, failed-joint and limit metrics.

Phases (:data:`PHASES`): ``pre`` before the first failure, ``failure`` from it to the last
recovery, ``post`` after that (absent when some failure never recovers). Per phase (None if no
tick ran in it): tracking error RMS and maximum (mm); 𝓕 mean and maximum ((m/s^2)^2, None
without anticipated joints); maximum speed (rad/s) and maximum |commanded torque| (N m) of the
joints failed at each tick (None if no joint was failed in the phase); limit violations counted
over (tick, joint) samples: torque when |τ_cmd| > tau_max (worst excess in N m), joint when q is
outside [q_min, q_max] (worst excess in rad; 0.0 when none). ``tick_us``: median, 99th
percentile and maximum of the controller's wall time per tick (µs), and ``cpu_max``, the largest
CPU time of the controller's thread in one tick (µs; None when not recorded): a tick's wall time
also holds what the operating system gave other processes meanwhile, its CPU time does not.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .schedule import TIME_EPS

if TYPE_CHECKING:
    from .log import EpisodeResult

__all__ = ["PHASES", "episode_metrics", "jsonable", "phase_masks"]

PHASES: tuple[str, ...] = ("pre", "failure", "post")
"""Metric phases: before the first failure, from it to the last recovery, after that."""


def _finite_or_none(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def jsonable(obj: Any) -> Any:
    """Recursively turn numpy scalars into Python ones and non-finite floats into None."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return _finite_or_none(float(obj))
    return obj


def phase_masks(
    t: NDArray[np.float64], phase_bounds: tuple[float | None, float | None]
) -> dict[str, NDArray[np.bool_]]:
    """Boolean tick masks of the phases pre / failure / post for tick times t (s)."""
    t_fail, t_rec = phase_bounds
    t = t + TIME_EPS
    pre = np.ones_like(t, dtype=bool) if t_fail is None else t < t_fail
    post = np.zeros_like(pre) if t_rec is None else t >= t_rec
    return {"pre": pre, "failure": ~pre & ~post, "post": post}


def _phase_metrics(res: EpisodeResult, sel: NDArray[np.bool_]) -> dict[str, Any] | None:
    if not sel.any():
        return None
    err = res.error[sel]
    gfs = res.gfs[sel]
    fmask = res.failed[sel]
    tau = res.tau_cmd[sel]
    q = res.q[sel]
    has_gfs = bool(np.isfinite(gfs).any())
    over_tau = np.abs(tau) - res.tau_max
    over_q = np.maximum(q - res.q_max, res.q_min - q)
    n_tau = int(np.count_nonzero(over_tau > 0))
    n_q = int(np.count_nonzero(over_q > 0))
    return {
        "rms_error_mm": 1e3 * float(np.sqrt(np.mean(err**2))),
        "max_error_mm": 1e3 * float(err.max()),
        "gfs_mean": float(np.nanmean(gfs)) if has_gfs else None,
        "gfs_max": float(np.nanmax(gfs)) if has_gfs else None,
        "failed_joint_max_speed": float(np.abs(res.qd[sel][fmask]).max()) if fmask.any() else None,
        "failed_joint_max_abs_torque": float(np.abs(tau[fmask]).max()) if fmask.any() else None,
        "limit_violations": {
            "torque": {"count": n_tau, "worst_excess": float(over_tau.max()) if n_tau else 0.0},
            "joint": {"count": n_q, "worst_excess_rad": float(over_q.max()) if n_q else 0.0},
        },
    }


def _cpu_max(cpu_us: NDArray[np.float64] | None) -> float | None:
    if cpu_us is None or cpu_us.size == 0 or np.isnan(cpu_us).all():
        return None
    return float(np.nanmax(cpu_us))


def episode_metrics(res: EpisodeResult) -> dict[str, Any]:
    """``completed``, ``halt``, ``phases`` and ``tick_us`` of a log (see the module docstring),
    JSON-ready."""
    masks = phase_masks(res.t, res.phase_bounds)
    tick = (
        {
            "median": float(np.median(res.tick_us)),
            "p99": float(np.percentile(res.tick_us, 99)),
            "max": float(np.max(res.tick_us)),
            "cpu_max": _cpu_max(res.tick_cpu_us),
        }
        if res.n_ticks
        else {"median": None, "p99": None, "max": None, "cpu_max": None}
    )
    return jsonable(
        {
            "completed": res.completed,
            "halt": res.halt,
            "phases": {p: _phase_metrics(res, masks[p]) for p in PHASES},
            "tick_us": tick,
        }
    )
