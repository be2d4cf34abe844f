"""Drawing scenarios from a :class:`~.distribution.ScenarioDistribution`, reproducibly.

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
"""

from __future__ import annotations

import dataclasses
import zlib
from collections.abc import Mapping, Sequence

import mujoco
import numpy as np
import pinocchio as pin

from ..model.robot import RobotModel
from ..sim.friction import backdrive_friction
from .distribution import (
    FAILURE_MODES,
    MOTIONS,
    STARTS,
    FailureSpec,
    MotionSpec,
    PlantSpec,
    Range,
    Scenario,
    ScenarioDistribution,
    SensorSpec,
)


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
