"""The scenario distribution of fault campaigns: what can fail, when, under which motion and plant.

A :class:`Scenario` is a frozen, JSON-serialisable record of everything an episode needs besides
the controller: robot, start posture, hand motion, failure events, plant model error and sensor.
Its ``id`` is a hash of its content, so two draws with the same bits have the same id. The bits
of a motion's directions (norms) depend on OpenBLAS's kernels: with the CPU's own, 50 of the 320
`standard` scenarios drawn on an AMD EPYC had other ids than those drawn on an Intel Xeon with
AVX-512; with the kernels pinned (:mod:`ftc_opt._blas`) the Xeon draws the EPYC's ids
(results/campaigns/standard_observer_torque/scenario_ids.json).

How scenarios are drawn from it (seeds, the families of draws) is :mod:`.sampling`.

The episode lasts until ``after_failure`` s after the first failure.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import FtcError, UnknownNameError

FAILURE_MODES = ("free", "locked", "degraded")
MOTIONS = ("hold", "straight", "circle", "p2p")
STARTS = ("home", "random", "near_limit")
METHODS_DEFAULT = ("osf_damping", "osf_gfs", "hqp_gfs", "mpc_gfs")


class CampaignError(FtcError, ValueError):
    """An invalid campaign description: unknown key, bad range, unknown preset or robot."""


# ---------------------------------------------------------------------- the scenario record
@dataclass(frozen=True)
class FailureSpec:
    """One failure event: ``joint`` (name) fails at ``t_fail`` (s) in ``mode`` until
    ``t_recover`` (s, None: never); ``scale`` is the fraction of torque a degraded joint keeps;
    ``damping`` and ``frictionloss`` are the friction a free-swinging joint's back-driven
    actuator adds to the plant while it is failed."""

    joint: str
    mode: str
    t_fail: float
    t_recover: float | None = None
    scale: float = 0.0
    damping: float = 0.0  # N m s/rad of the back-driven actuator while free (mode "free")
    frictionloss: float = 0.0  # N m, likewise


@dataclass(frozen=True)
class MotionSpec:
    """Hand motion: ``family`` and its parameters (unused ones are None).

    straight: ``amplitude`` a (m), ``period`` T (s), ``axis`` e; circle: ``radius`` (m),
    ``period`` (s), plane ``axis`` (u, first) and ``axis2`` (v); p2p: ``displacements`` (m) and
    ``move_duration`` (s). All start at ``t0`` (s).
    """

    family: str
    t0: float
    amplitude: float | None = None
    period: float | None = None
    radius: float | None = None
    axis: tuple[float, ...] | None = None
    axis2: tuple[float, ...] | None = None
    displacements: tuple[tuple[float, ...], ...] | None = None
    move_duration: float | None = None


@dataclass(frozen=True)
class PlantSpec:
    """Plant model error, per MuJoCo body (``bodies``) and per joint (in the robot's order)."""

    bodies: tuple[str, ...] = ()
    mass_scale: tuple[float, ...] = ()
    inertia_scale: tuple[tuple[float, ...], ...] = ()
    com_offset: tuple[tuple[float, ...], ...] = ()  # m, in the body frame
    extra_damping: tuple[float, ...] = ()  # N m s/rad
    frictionloss: tuple[float, ...] = ()  # N m

    @property
    def nominal(self) -> bool:
        """True when the plant is the controller's model."""
        return not self.bodies and not any(self.extra_damping) and not any(self.frictionloss)


@dataclass(frozen=True)
class SensorSpec:
    """Joint sensing: Gaussian noise σ and quantum of q (rad) and q̇ (rad/s); ``seed`` of the
    noise stream. All zero: the controller sees the exact state."""

    q_noise: float = 0.0
    q_quantum: float = 0.0
    qd_noise: float = 0.0
    qd_quantum: float = 0.0
    seed: int = 0

    @property
    def exact(self) -> bool:
        return not (self.q_noise or self.q_quantum or self.qd_noise or self.qd_quantum)


@dataclass(frozen=True)
class Scenario:
    """Everything an episode needs but the controller (see the module docstring)."""

    robot: str
    index: int
    seed: int
    duration: float
    start: str
    q0: tuple[float, ...]
    motion: MotionSpec
    failures: tuple[FailureSpec, ...]
    anticipated: tuple[str, ...]
    plant: PlantSpec = field(default_factory=PlantSpec)
    sensor: SensorSpec = field(default_factory=SensorSpec)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dictionary (tuples become lists); :meth:`from_dict` inverts it.

        A failure without friction has no ``damping``/``frictionloss`` keys, so a scenario
        drawn without failed-joint friction has the id it had before that option existed."""
        d = _listify(dataclasses.asdict(self))
        for f in d["failures"]:
            if f["damping"] == 0.0 and f["frictionloss"] == 0.0:
                del f["damping"], f["frictionloss"]
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Scenario:
        m = d["motion"]
        return cls(
            robot=d["robot"],
            index=int(d["index"]),
            seed=int(d["seed"]),
            duration=float(d["duration"]),
            start=d["start"],
            q0=tuple(d["q0"]),
            motion=MotionSpec(
                family=m["family"],
                t0=m["t0"],
                amplitude=m["amplitude"],
                period=m["period"],
                radius=m["radius"],
                axis=None if m["axis"] is None else tuple(m["axis"]),
                axis2=None if m["axis2"] is None else tuple(m["axis2"]),
                displacements=None
                if m["displacements"] is None
                else tuple(tuple(x) for x in m["displacements"]),
                move_duration=m["move_duration"],
            ),
            failures=tuple(FailureSpec(**f) for f in d["failures"]),
            anticipated=tuple(d["anticipated"]),
            plant=PlantSpec(
                bodies=tuple(d["plant"]["bodies"]),
                mass_scale=tuple(d["plant"]["mass_scale"]),
                inertia_scale=tuple(tuple(x) for x in d["plant"]["inertia_scale"]),
                com_offset=tuple(tuple(x) for x in d["plant"]["com_offset"]),
                extra_damping=tuple(d["plant"]["extra_damping"]),
                frictionloss=tuple(d["plant"]["frictionloss"]),
            ),
            sensor=SensorSpec(**d["sensor"]),
        )

    @property
    def id(self) -> str:
        """16 hex digits of the SHA-256 of the canonical JSON of the record."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def t_first_failure(self) -> float:
        return min(f.t_fail for f in self.failures)

    @property
    def primary(self) -> FailureSpec:
        """The first failure (its joint and mode label the scenario in the summaries)."""
        return min(self.failures, key=lambda f: f.t_fail)


def _listify(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _listify(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_listify(v) for v in obj]
    return obj


# ---------------------------------------------------------------------- the distribution
Range = tuple[float, float]


@dataclass(frozen=True)
class ScenarioDistribution:
    """Parameters of the scenario law (module docstring); times in s, angles in rad."""

    name: str = "custom"
    robots: tuple[str, ...] = ("humanoid_arm", "panda")
    scenarios_per_robot: int = 10
    seed: int = 0
    methods: tuple[str, ...] = METHODS_DEFAULT
    failure_window: Range = (1.0, 2.0)
    after_failure: float = 3.0
    mode_weights: tuple[float, float, float] = (0.5, 0.25, 0.25)
    degraded_scale: Range = (0.0, 0.5)
    second_failure: float = 0.15
    second_delay: Range = (0.3, 1.5)
    recovery: float = 0.25
    recovery_delay: Range = (1.0, 2.0)
    motion_start: float = 0.5
    motion_weights: tuple[float, float, float, float] = (0.2, 0.3, 0.25, 0.25)
    straight_amplitude: Range = (0.02, 0.08)
    straight_period: Range = (2.0, 6.0)
    circle_radius: Range = (0.02, 0.08)
    circle_period: Range = (2.0, 5.0)
    move_length: Range = (0.05, 0.2)
    move_duration: Range = (0.3, 1.5)
    reach_offset: float = 0.5
    start_weights: tuple[float, float, float] = (0.4, 0.3, 0.3)
    random_spread: float = 0.5
    limit_clearance: float = 0.15
    near_limit_distance: Range = (0.02, 0.15)
    min_singular: float = 0.05
    plant_error: float = 0.7
    mass_error: float = 0.1
    inertia_error: float = 0.1
    com_error: float = 0.01
    damping: Range = (0.0, 0.5)
    frictionloss: Range = (0.0, 0.3)
    sensor_noise: float = 0.5
    q_noise: float = 2e-5
    q_quantum: float = 2.4e-5
    qd_noise: float = 2e-3
    qd_quantum: float = 1e-4
    backdrive_level: Range = (0.0, 0.0)
    backdrive_damping: Range = (0.0, 0.0)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, list):
                object.__setattr__(self, f.name, tuple(v))
        if self.scenarios_per_robot < 1:
            raise CampaignError(f"scenarios_per_robot must be ≥ 1, got {self.scenarios_per_robot}")
        for name in ("failure_window", "degraded_scale", "second_delay", "recovery_delay",
                     "straight_amplitude", "straight_period", "circle_radius", "circle_period",
                     "move_length", "move_duration", "near_limit_distance", "damping",
                     "frictionloss", "backdrive_level", "backdrive_damping"):  # fmt: skip
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi):
                raise CampaignError(f"{name} must be a range 0 ≤ low ≤ high, got {(lo, hi)}")
        if not self.degraded_scale[1] < 1.0:
            raise CampaignError(f"degraded_scale must stay below 1, got {self.degraded_scale}")
        for name, n in (("mode_weights", 3), ("motion_weights", 4), ("start_weights", 3)):
            w = getattr(self, name)
            if len(w) != n or min(w) < 0 or sum(w) <= 0:
                raise CampaignError(f"{name} needs {n} non-negative weights, got {w}")
        for name in ("second_failure", "recovery", "plant_error", "sensor_noise"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise CampaignError(f"{name} is a probability in [0, 1], got {p}")
        if self.failure_window[0] <= 0 or self.after_failure <= 0:
            raise CampaignError("failure_window must start after 0 s and after_failure be > 0")

    def to_dict(self) -> dict[str, Any]:
        return _listify(dataclasses.asdict(self))

    @property
    def n_episodes(self) -> int:
        return len(self.robots) * self.scenarios_per_robot * len(self.methods)


BACKDRIVE_LEVEL: Range = (0.0, 1.0)
"""Presets' failed-joint Coulomb friction, as a fraction of the catalogue back-driving torque:
from a failure emulated through a torque loop (0, the paper's) to a gear unit's catalogue
back-driving torque (1)."""
BACKDRIVE_DAMPING: Range = (0.0, 0.5)
"""Presets' failed-joint viscous damping (N m s/rad): the range of the plants' healthy extra
damping (no published viscous coefficient of a back-driven drive was found)."""

PRESETS: dict[str, ScenarioDistribution] = {
    "smoke": ScenarioDistribution(
        name="smoke",
        scenarios_per_robot=3,
        seed=20261216,
        methods=("osf_gfs", "hqp_gfs"),
        failure_window=(0.4, 0.6),
        after_failure=1.0,
        motion_start=0.2,
        backdrive_level=BACKDRIVE_LEVEL,
        backdrive_damping=BACKDRIVE_DAMPING,
    ),
    "tuning": ScenarioDistribution(
        name="tuning",
        scenarios_per_robot=60,
        seed=1,
        backdrive_level=BACKDRIVE_LEVEL,
        backdrive_damping=BACKDRIVE_DAMPING,
    ),
    "standard": ScenarioDistribution(
        name="standard",
        scenarios_per_robot=160,
        seed=2,
        backdrive_level=BACKDRIVE_LEVEL,
        backdrive_damping=BACKDRIVE_DAMPING,
    ),
}
"""``smoke`` (12 short episodes, for tests and CI), ``tuning`` (settings are chosen on it, its own
seed) and ``standard`` (results are reported on it); all three with failed-joint friction
(:data:`BACKDRIVE_LEVEL`, :data:`BACKDRIVE_DAMPING`)."""


def load_distribution(spec: str | Path) -> ScenarioDistribution:
    """A preset by name, or a TOML file whose top-level keys are :class:`ScenarioDistribution`
    fields (missing ones take the defaults; ``name`` defaults to the file's stem)."""
    if isinstance(spec, str) and spec in PRESETS:
        return PRESETS[spec]
    path = Path(spec)
    if not path.is_file():
        raise CampaignError(f"{spec!r} is neither a preset ({', '.join(PRESETS)}) nor a TOML file")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise CampaignError(f"{path}: not valid TOML: {exc}") from exc
    valid = {f.name for f in dataclasses.fields(ScenarioDistribution)}
    for key in data:
        if key not in valid:
            raise UnknownNameError("campaign key", key, valid)
    data.setdefault("name", path.stem)
    try:
        return ScenarioDistribution(**data)
    except TypeError as exc:
        raise CampaignError(f"{path}: {exc}") from exc


# ---------------------------------------------------------------------- sampling
