"""The episode log: :class:`EpisodeResult` and its ``.npz`` layout, defined once here.

A log file (:meth:`EpisodeResult.save_log`) is a compressed NumPy archive holding

* one array per :data:`LOG_COLUMNS` entry, one row per executed control tick;
* the joint limits :data:`LIMIT_ARRAYS` (k-vectors);
* ``meta``: a JSON string with the scalar fields :data:`META_FIELDS`.

:class:`TickLog` is the preallocated buffer the runner fills during an episode with the same
columns, trimmed into an :class:`EpisodeResult` at the end.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..atomic import atomic_open
from ..machine import machine_description
from ..model.robot import RobotModel
from .metrics import episode_metrics, jsonable, phase_masks

__all__ = ["LIMIT_ARRAYS", "LOG_COLUMNS", "META_FIELDS", "EpisodeResult", "LogColumn", "TickLog"]


@dataclass(frozen=True)
class LogColumn:
    """One per-tick array: name, row width (``"k"`` joints, 3, or 1 for a scalar), dtype, and
    the value of rows not yet written."""

    name: str
    width: str | int
    dtype: type
    fill: float = 0.0

    def shape(self, n: int, k: int) -> tuple[int, ...]:
        width = k if self.width == "k" else int(self.width)
        return (n,) if width == 1 else (n, width)


LOG_COLUMNS: tuple[LogColumn, ...] = (
    LogColumn("t", 1, float),  # s
    LogColumn("q", "k", float),  # rad or m
    LogColumn("qd", "k", float),  # rad/s or m/s
    LogColumn("tau_cmd", "k", float),  # N m, the controller's command
    LogColumn("tau_applied", "k", float),  # N m, MjData.actuator_force after the step
    LogColumn("x", 3, float),  # m, hand position
    LogColumn("x_d", 3, float),  # m, hand reference
    LogColumn("xdd_star", 3, float),  # m/s^2, the controller's ẍ*
    LogColumn("gfs", 1, float, math.nan),  # (m/s^2)^2, NaN when not logged
    LogColumn("failed", "k", bool),  # the controller's view of the schedule
    LogColumn("locked", "k", bool),
    LogColumn("tick_us", 1, float),  # µs, wall time of controller.compute
    LogColumn("tick_cpu_us", 1, float, math.nan),  # µs, the thread's CPU time in it
    LogColumn("brake_torque", "k", float, math.nan),  # N m, the brakes' on the locked joints
)
"""The per-tick arrays of a log, in file order."""

LIMIT_ARRAYS: tuple[str, ...] = ("q_min", "q_max", "tau_max")
"""Per-joint arrays stored once per log."""

META_FIELDS: tuple[str, ...] = (
    "completed",
    "halt",
    "robot_name",
    "joint_names",
    "phase_bounds",
    "anticipated",
    "control_rate",
    "physics_dt",
    "duration",
    "wall_time_s",
    "gfs_time_s",
)
"""Scalar fields stored as JSON in the ``meta`` entry."""


class TickLog:
    """Preallocated per-tick arrays (:data:`LOG_COLUMNS`) for an episode of ``n`` ticks."""

    def __init__(self, n: int, k: int) -> None:
        self.columns: dict[str, NDArray[Any]] = {
            c.name: np.full(c.shape(n, k), c.fill, dtype=c.dtype) for c in LOG_COLUMNS
        }

    def trimmed(self, n: int) -> dict[str, NDArray[Any]]:
        """Copies of the first ``n`` rows of every column."""
        return {name: a[:n].copy() for name, a in self.columns.items()}


@dataclass
class EpisodeResult:
    """The log of one episode (one row per executed control tick) and its scoring.

    Arrays (n ticks; k joints): ``t`` (s), ``q`` (rad), ``qd`` (rad/s) at the tick;
    ``tau_cmd`` (N m) the controller's command; ``tau_applied`` (N m) what MuJoCo's actuators
    applied (``MjData.actuator_force``: clipped to ±tau_max, zero on failed joints); ``x``, ``x_d``
    (m) hand position and reference; ``xdd_star`` (m/s^2) the controller's ẍ*; ``gfs``
    ((m/s^2)^2) 𝓕 of the anticipated joints at (q, q̇, ẍ*), NaN when none is logged; ``failed``,
    ``locked`` (bool, n x k) the controller's view of the schedule at the tick; ``tick_us`` (µs)
    the wall time of ``controller.compute`` and ``tick_cpu_us`` (µs) the CPU time the calling
    thread spent in it (the wall time less what the operating system gave other processes; NaN
    in logs written before it was recorded); ``brake_torque`` (N m, n x k) the mean torque the
    brake of each locked joint (``mode="locked"``) applied over the tick's control period (its
    momentum per period, so the impulse that stops a moving joint shows as its mean), 0 on the
    other joints (NaN in logs written before it was recorded): what a locked joint's momentum
    observer sees. A tick whose command was not applied (halt before or during the
    call) is not logged.
    """

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    tau_cmd: NDArray[np.float64]
    tau_applied: NDArray[np.float64]
    x: NDArray[np.float64]
    x_d: NDArray[np.float64]
    xdd_star: NDArray[np.float64]
    gfs: NDArray[np.float64]
    failed: NDArray[np.bool_]
    locked: NDArray[np.bool_]
    tick_us: NDArray[np.float64]
    completed: bool
    halt: dict[str, Any] | None
    robot_name: str
    joint_names: tuple[str, ...]
    q_min: NDArray[np.float64]
    q_max: NDArray[np.float64]
    tau_max: NDArray[np.float64]
    phase_bounds: tuple[float | None, float | None]
    anticipated: tuple[str, ...]
    control_rate: float
    physics_dt: float
    duration: float
    wall_time_s: float = math.nan
    gfs_time_s: float = 0.0
    tick_cpu_us: NDArray[np.float64] | None = None
    brake_torque: NDArray[np.float64] | None = None

    # ------------------------------------------------------------------ derived
    @property
    def n_ticks(self) -> int:
        """Number of logged control ticks."""
        return len(self.t)

    @property
    def error(self) -> NDArray[np.float64]:
        """Hand tracking error ‖x − x_d‖ per tick (m)."""
        return np.linalg.norm(self.x - self.x_d, axis=1)

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        sim = self.n_ticks / self.control_rate
        return sim / self.wall_time_s if self.wall_time_s > 0 else math.nan

    def phase_masks(self) -> dict[str, NDArray[np.bool_]]:
        """Boolean tick masks of the phases pre / failure / post."""
        return phase_masks(self.t, self.phase_bounds)

    def metrics(self) -> dict[str, Any]:
        """``completed``, ``halt``, ``phases`` and ``tick_us`` (see :mod:`ftc_opt.sim.metrics`)."""
        return episode_metrics(self)

    def to_json(self, experiment: str, robot: str | RobotModel, method: str) -> dict[str, Any]:
        """The result-file dictionary, JSON-ready: ``experiment``, ``robot``, ``method``, the
        :meth:`metrics` and ``machine``. Provenance (``commit``, ``dirty``) is the writer's to
        add (the experiment layer stamps :func:`ftc_opt.app.provenance.provenance`)."""
        met = self.metrics()
        return {
            "experiment": experiment,
            "robot": robot if isinstance(robot, str) else robot.name,
            "method": method,
            "completed": met["completed"],
            "halt": met["halt"],
            "phases": met["phases"],
            "tick_us": met["tick_us"],
            "machine": machine_description(),
        }

    # ------------------------------------------------------------------ persistence
    def save_log(self, path: str | Path) -> Path:
        """Write the log to a compressed ``.npz`` (suffix added if missing) atomically; returns
        the path."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        meta = jsonable({name: getattr(self, name) for name in META_FIELDS})
        k = len(self.joint_names)
        arrays: dict[str, np.ndarray] = {
            c.name: np.full(c.shape(self.n_ticks, k), c.fill, dtype=c.dtype)
            if getattr(self, c.name) is None  # a column not recorded (tick_cpu_us, brake_torque)
            else getattr(self, c.name)
            for c in LOG_COLUMNS
        }
        limits = {name: getattr(self, name) for name in LIMIT_ARRAYS}
        with atomic_open(path, "wb") as f:
            # no object arrays (allow_pickle=False): the keyword also keeps the arrays' names
            # from being read as savez_compressed's own parameters
            np.savez_compressed(
                f, allow_pickle=False, **limits, meta=np.array(json.dumps(meta)), **arrays
            )
        return path

    @classmethod
    def load_log(cls, path: str | Path) -> EpisodeResult:
        """Read a log written by :meth:`save_log`."""
        with np.load(Path(path), allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            shape = len(z["t"]), len(meta["joint_names"])
            arrays: dict[str, np.ndarray] = {  # a column missing from an older log is filled
                c.name: z[c.name]
                if c.name in z.files
                else np.full(c.shape(*shape), c.fill, dtype=c.dtype)
                for c in LOG_COLUMNS
            }
            limits = {name: z[name] for name in LIMIT_ARRAYS}
        pb = meta["phase_bounds"]
        wall = meta["wall_time_s"]
        return cls(
            **arrays,
            **limits,
            completed=bool(meta["completed"]),
            halt=meta["halt"],
            robot_name=meta["robot_name"],
            joint_names=tuple(meta["joint_names"]),
            phase_bounds=(pb[0], pb[1]),
            anticipated=tuple(meta["anticipated"]),
            control_rate=float(meta["control_rate"]),
            physics_dt=float(meta["physics_dt"]),
            duration=float(meta["duration"]),
            wall_time_s=math.nan if wall is None else float(wall),
            gfs_time_s=float(meta["gfs_time_s"] or 0.0),
        )
