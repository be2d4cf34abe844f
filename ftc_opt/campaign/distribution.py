"""The scenario distribution of fault campaigns: what can fail, when, under which motion and plant.

A :class:`Scenario` is a frozen, JSON-serialisable record of everything an episode needs besides
the controller: robot, start posture, hand motion, failure events, plant model error and sensor.
Its ``id`` is a hash of its content, so the same draw has the same id on every machine.

Scenario ``i`` of robot ``R`` in a distribution with seed ``s`` is drawn from
``numpy.random.default_rng(SeedSequence(s, spawn_key=(crc32(R), i)))``: it depends only on
``(s, R, i)`` and the distribution's parameters, never on the worker, the order of execution, the
other robots of the campaign or the number of scenarios drawn.

Families (parameters drawn uniformly in the ranges of :class:`ScenarioDistribution`):

* failure: a joint drawn uniformly among the actuated ones fails at t_fail ∈ ``failure_window``
  in mode ``free`` (free-swinging), ``locked`` (braked) or ``degraded`` (a fraction
  ``scale`` ∈ ``degraded_scale`` of the command acts), with probabilities ``mode_weights``; with
  probability ``second_failure`` another joint fails ``second_delay`` s later (same mode law);
  with probability ``recovery`` each failure recovers ``recovery_delay`` s after it began.
* motion: ``hold`` (x_d = x₀), ``straight`` (x₀ + a (1 − cos 2πτ/T) e along a direction e towards
  a reachable point), ``circle`` (radius r, period T, random plane, speed ramped in over 1 s),
  ``p2p`` (1 to 3 quintic moves between reachable points, each of duration ``move_duration``),
  with probabilities ``motion_weights``; every motion starts at ``motion_start`` s.
* start posture: ``home`` (the robot's), ``random`` (home plus a uniform offset of at most
  ``random_spread`` rad per joint, kept ``limit_clearance`` rad inside the limits) or
  ``near_limit`` (home with one joint ``near_limit_distance`` rad inside one of its limits), with
  probabilities ``start_weights``; postures whose hand Jacobian has a smallest singular value
  below ``min_singular`` (m/rad) are redrawn.
* plant: with probability ``plant_error`` the link masses are scaled by 1 ± ``mass_error``, the
  principal inertias by 1 ± ``inertia_error`` (each axis), the centres of mass moved by
  ± ``com_error`` m (each axis); independently, every joint of the plant gets extra viscous
  damping in ``damping`` (N m s/rad) and Coulomb friction in ``frictionloss`` (N m). The
  controller keeps the nominal model.
* sensor: with probability ``sensor_noise`` the controller sees q with Gaussian noise
  (σ ``q_noise`` rad) quantised to ``q_quantum`` rad and q̇ with noise σ ``qd_noise`` rad/s
  quantised to ``qd_quantum`` rad/s; otherwise the exact state.
* failed-joint friction (drawn last, so every other draw is the same as without it): each
  free-swinging failure's back-driven actuator gets Coulomb friction ``level`` ×
  :data:`~ftc_opt.sim.friction.BACKDRIVE_TORQUE_FRACTION` × τ_max of the joint with
  ``level`` ∈ ``backdrive_level``, and viscous damping in ``backdrive_damping`` (N m s/rad),
  added to the plant's joint while it is failed (:class:`~ftc_opt.sim.friction.JointFriction`).
  Both ranges (0, 0) (the default): frictionless, and the scenario ids are those of before.

The episode lasts until ``after_failure`` s after the first failure.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pinocchio as pin

from ..errors import FtcError, UnknownNameError
from ..model.robot import RobotModel
from ..sim.friction import backdrive_friction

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
def _choice(rng: np.random.Generator, options: Sequence[str], weights: Sequence[float]) -> str:
    w = np.asarray(weights, dtype=float)
    return options[int(rng.choice(len(options), p=w / w.sum()))]


def _uniform(rng: np.random.Generator, r: Range) -> float:
    return float(rng.uniform(r[0], r[1]))


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


class _Kinematics:
    """Hand position and Jacobian of one robot (Pinocchio, private data)."""

    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot
        self.data = robot.model.createData()

    def hand(self, q: np.ndarray) -> np.ndarray:
        pin.forwardKinematics(self.robot.model, self.data, q)
        pin.updateFramePlacement(self.robot.model, self.data, self.robot.ee_frame_id)
        return np.array(self.data.oMf[self.robot.ee_frame_id].translation)

    def sigma_min(self, q: np.ndarray) -> float:
        J = pin.computeFrameJacobian(
            self.robot.model, self.data, q, self.robot.ee_frame_id, pin.LOCAL_WORLD_ALIGNED
        )[:3]
        return float(np.linalg.svd(J, compute_uv=False)[-1])


def _start(
    dist: ScenarioDistribution, robot: RobotModel, kin: _Kinematics, rng: np.random.Generator
) -> tuple[str, np.ndarray]:
    kind = _choice(rng, STARTS, dist.start_weights)
    lo = robot.q_min + dist.limit_clearance
    hi = robot.q_max - dist.limit_clearance
    for _ in range(50):
        q = robot.home.copy()
        if kind == "random":
            q = np.clip(q + rng.uniform(-dist.random_spread, dist.random_spread, robot.nq), lo, hi)
        elif kind == "near_limit":
            j = int(rng.integers(robot.nq))
            delta = _uniform(rng, dist.near_limit_distance)
            q[j] = robot.q_min[j] + delta if rng.random() < 0.5 else robot.q_max[j] - delta
        if kind == "home" or kin.sigma_min(q) >= dist.min_singular:
            return kind, q
    return "home", robot.home.copy()


def _reachable_point(
    dist: ScenarioDistribution,
    robot: RobotModel,
    kin: _Kinematics,
    q0: np.ndarray,
    x0: np.ndarray,
    length: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """A displacement of at most ``length`` m from x₀ towards the hand position of a posture
    near q₀ (so the motion heads somewhere the arm can reach)."""
    q = np.clip(
        q0 + rng.uniform(-dist.reach_offset, dist.reach_offset, robot.nq),
        robot.q_min + 0.05,
        robot.q_max - 0.05,
    )
    d = kin.hand(q) - x0
    n = float(np.linalg.norm(d))
    if n < 1e-6:
        return _unit(rng) * length
    return d * min(1.0, length / n)


def _motion(
    dist: ScenarioDistribution,
    robot: RobotModel,
    kin: _Kinematics,
    q0: np.ndarray,
    rng: np.random.Generator,
) -> MotionSpec:
    family = _choice(rng, MOTIONS, dist.motion_weights)
    t0 = dist.motion_start
    x0 = kin.hand(q0)
    if family == "hold":
        return MotionSpec("hold", t0)
    if family == "straight":
        a = _uniform(rng, dist.straight_amplitude)
        d = _reachable_point(dist, robot, kin, q0, x0, 2 * a, rng)
        e = d / np.linalg.norm(d)
        return MotionSpec(
            "straight", t0, amplitude=a, period=_uniform(rng, dist.straight_period),
            axis=tuple(float(x) for x in e),
        )  # fmt: skip
    if family == "circle":
        u = _unit(rng)
        v = np.cross(u, _unit(rng))
        v /= np.linalg.norm(v)
        return MotionSpec(
            "circle", t0, radius=_uniform(rng, dist.circle_radius),
            period=_uniform(rng, dist.circle_period), axis=tuple(float(x) for x in u),
            axis2=tuple(float(x) for x in v),
        )  # fmt: skip
    n_moves = int(rng.integers(1, 4))
    disps = []
    x = x0.copy()
    q_anchor = q0
    for _ in range(n_moves):
        d = _reachable_point(dist, robot, kin, q_anchor, x, _uniform(rng, dist.move_length), rng)
        disps.append(tuple(float(c) for c in d))
        x = x + d
    return MotionSpec(
        "p2p", t0, displacements=tuple(disps), move_duration=_uniform(rng, dist.move_duration)
    )


def _failures(
    dist: ScenarioDistribution, robot: RobotModel, rng: np.random.Generator
) -> tuple[FailureSpec, ...]:
    out = []
    joints = list(range(robot.nq))
    t = _uniform(rng, dist.failure_window)
    n = 2 if rng.random() < dist.second_failure else 1
    for i in range(n):
        j = joints.pop(int(rng.integers(len(joints))))
        mode = _choice(rng, FAILURE_MODES, dist.mode_weights)
        scale = _uniform(rng, dist.degraded_scale) if mode == "degraded" else 0.0
        t_fail = t if i == 0 else t + _uniform(rng, dist.second_delay)
        t_rec = (
            t_fail + _uniform(rng, dist.recovery_delay) if rng.random() < dist.recovery else None
        )
        out.append(FailureSpec(robot.joint_names[j], mode, round(t_fail, 3),
                               None if t_rec is None else round(t_rec, 3), scale))  # fmt: skip
    return tuple(out)


def _arm_bodies(robot: RobotModel) -> list[int]:
    """MuJoCo bodies moved by the arm's joints (with mass), in body order."""
    m = robot.mj_model
    moved = {int(m.jnt_bodyid[j]) for j in range(m.njnt)}
    out = []
    for b in range(1, m.nbody):
        a = b
        while a > 0 and a not in moved:
            a = int(m.body_parentid[a])
        if a > 0 and m.body_mass[b] > 0:
            out.append(b)
    return out


def _plant(dist: ScenarioDistribution, robot: RobotModel, rng: np.random.Generator) -> PlantSpec:
    k = robot.nq
    damping = tuple(float(x) for x in rng.uniform(*dist.damping, k))
    friction = tuple(float(x) for x in rng.uniform(*dist.frictionloss, k))
    if rng.random() >= dist.plant_error:
        return PlantSpec(extra_damping=damping, frictionloss=friction)
    m = robot.mj_model
    bodies = _arm_bodies(robot)
    e_m, e_i, e_c = dist.mass_error, dist.inertia_error, dist.com_error
    return PlantSpec(
        bodies=tuple(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in bodies),
        mass_scale=tuple(float(x) for x in rng.uniform(1 - e_m, 1 + e_m, len(bodies))),
        inertia_scale=tuple(
            tuple(float(x) for x in rng.uniform(1 - e_i, 1 + e_i, 3)) for _ in bodies
        ),
        com_offset=tuple(tuple(float(x) for x in rng.uniform(-e_c, e_c, 3)) for _ in bodies),
        extra_damping=damping,
        frictionloss=friction,
    )


def _sensor(dist: ScenarioDistribution, rng: np.random.Generator) -> SensorSpec:
    seed = int(rng.integers(2**31))
    if rng.random() >= dist.sensor_noise:
        return SensorSpec()
    return SensorSpec(dist.q_noise, dist.q_quantum, dist.qd_noise, dist.qd_quantum, seed)


def _backdrive(
    dist: ScenarioDistribution,
    robot: RobotModel,
    failures: tuple[FailureSpec, ...],
    rng: np.random.Generator,
) -> tuple[FailureSpec, ...]:
    """The failures with their back-driven actuators' friction (free-swinging ones only)."""
    if dist.backdrive_level[1] <= 0.0 and dist.backdrive_damping[1] <= 0.0:
        return failures
    out = []
    for f in failures:
        level = _uniform(rng, dist.backdrive_level)
        damping = _uniform(rng, dist.backdrive_damping)
        if f.mode == "free":
            fr = backdrive_friction(robot, f.joint, level, damping)
            f = dataclasses.replace(f, damping=fr.damping, frictionloss=fr.frictionloss)
        out.append(f)
    return tuple(out)


def scenario_rng(seed: int, robot: str, index: int) -> np.random.Generator:
    """The generator of scenario ``index`` of ``robot`` (independent of everything else)."""
    ss = np.random.SeedSequence(seed, spawn_key=(zlib.crc32(robot.encode()), index))
    return np.random.default_rng(ss)


def sample_scenario(dist: ScenarioDistribution, robot: RobotModel, index: int) -> Scenario:
    """Scenario ``index`` of ``robot`` under ``dist`` (see the module docstring)."""
    rng = scenario_rng(dist.seed, robot.name, index)
    kin = _Kinematics(robot)
    start, q0 = _start(dist, robot, kin, rng)
    motion = _motion(dist, robot, kin, q0, rng)
    failures = _failures(dist, robot, rng)
    plant = _plant(dist, robot, rng)
    sensor = _sensor(dist, rng)
    failures = _backdrive(dist, robot, failures, rng)  # last: the draws above do not move
    t_first = min(f.t_fail for f in failures)
    return Scenario(
        robot=robot.name,
        index=index,
        seed=dist.seed,
        duration=round(t_first + dist.after_failure, 3),
        start=start,
        q0=tuple(float(x) for x in q0),
        motion=motion,
        failures=failures,
        anticipated=(min(failures, key=lambda f: f.t_fail).joint,),
        plant=plant,
        sensor=sensor,
    )


def sample_scenarios(
    dist: ScenarioDistribution, robots: Mapping[str, RobotModel] | None = None
) -> list[Scenario]:
    """Every scenario of ``dist``: robots in the given order, indices 0..n−1 for each."""
    from ..model.robot import load_robot

    out = []
    for name in dist.robots:
        robot = robots[name] if robots is not None and name in robots else load_robot(name)
        out += [sample_scenario(dist, robot, i) for i in range(dist.scenarios_per_robot)]
    return out
