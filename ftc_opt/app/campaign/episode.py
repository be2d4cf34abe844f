"""One campaign episode: a (scenario, method) pair simulated, scored and returned as a record.

:func:`run_campaign_episode` never raises: an exception while the controller is built, in the
controller or in the simulator ends the episode as a recorded halt carrying the exception's type
and message. The record has three parts:

* ``outcome``: what happened, a deterministic function of the scenario and the code (survival,
  halt, per-phase metrics, a SHA-256 of the logged trajectory); campaign digests hash it.
* ``timing``: controller time per tick and wall times, which depend on the machine.
* ``scenario``: the scenario record itself, so that a result file explains itself.

Detection. With ``detection="oracle"`` (the paper's setting) the controller is told each failure
the instant it happens, with its mode (free, locked, degraded with its scale). With
``detection="observer"`` it is told nothing: it is wrapped in an
:class:`~ftc_opt.detection.ObservedController` and sees the joints through an
:class:`~ftc_opt.detection.EncoderSensor` (the scenario's encoder noise and quantum, or a 19-bit
encoder when the scenario's sensor is exact; velocity from filtered differences, the scenario's
q̇ noise unused). ``outcome["detection"]`` then lists every decision of the isolator. With
``detection="observer_torque"`` the arm also has joint torque sensors (noise
:data:`~ftc_opt.detection.TORQUE_SENSOR_NOISE`), and the isolator reads their mismatch with the
command instead of the momentum observer's residual.
"""

from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from ...campaign.distribution import FailureSpec, MotionSpec, Scenario
from ...campaign.plant import JointSensor, build_plant
from ...control.base import Controller
from ...detection import (
    ENCODER_19_BIT,
    TORQUE_SENSOR_NOISE,
    EncoderSensor,
    IsolationSettings,
    ObservedController,
    SensorModel,
)
from ...indices import GfsIndex
from ...model.robot import RobotModel, load_robot
from ...sim.runner import Sensor
from ...simulation import (
    EpisodeResult,
    FailureEvent,
    FailureSchedule,
    HaltCause,
    hand_position,
    run_episode,
)
from ...trajectories import Circle, CosineTravel, QuinticSegments, Regulation, Trajectory
from ..experiments import give_preview
from ..methods import make_controller, symbolic_dynamics

_ROBOTS: dict[str, RobotModel] = {}

DETECTION_MODES: tuple[str, ...] = ("oracle", "observer", "observer_torque")
"""How a campaign's controllers learn of failures (module docstring)."""


def campaign_robot(name: str) -> RobotModel:
    """The robot ``name``, loaded once per process (loading is deterministic)."""
    if name not in _ROBOTS:
        _ROBOTS[name] = load_robot(name)
    return _ROBOTS[name]


def build_trajectory(motion: MotionSpec, x0: np.ndarray) -> Trajectory:
    """The hand reference of a :class:`MotionSpec` starting at x₀ (m)."""
    if motion.family == "hold":
        return Regulation(x0)
    if motion.family == "straight":
        assert motion.amplitude is not None and motion.period is not None
        return CosineTravel(
            x0, motion.amplitude, motion.period, motion.t0, motion.axis or (1, 0, 0)
        )
    if motion.family == "circle":
        assert motion.radius is not None and motion.period is not None
        assert motion.axis is not None and motion.axis2 is not None
        return Circle(x0, motion.radius, motion.period, motion.axis, motion.axis2, t0=motion.t0)
    assert motion.displacements is not None and motion.move_duration is not None
    return QuinticSegments(x0, motion.displacements, motion.t0, motion.move_duration)


def build_schedule(robot: RobotModel, scenario: Scenario) -> FailureSchedule:
    """The scenario's failures as a schedule; a free-swinging failure with friction carries it
    (:class:`~ftc_opt.sim.friction.JointFriction`, applied to the plant while it is failed)."""
    from ...sim.friction import JointFriction

    return FailureSchedule(
        robot,
        tuple(
            FailureEvent(
                f.joint,
                f.t_fail,
                f.t_recover,
                f.mode,
                f.scale,
                JointFriction(f.damping, f.frictionloss) if f.damping or f.frictionloss else None,
            )
            for f in scenario.failures
        ),
    )


def _log_digest(res: EpisodeResult) -> str:
    h = hashlib.sha256()
    for arr in (res.t, res.q, res.qd, res.tau_cmd, res.tau_applied, res.x, res.gfs):
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()[:16]


TICK_BINS = np.geomspace(1.0, 1e7, 561)
"""Edges (µs) of the tick-time histogram: 1 µs to 10 s, 80 bins per decade (2.9 % wide)."""


def tick_histogram(tick_us: np.ndarray) -> dict[str, int]:
    """Sparse histogram {bin index: count} of tick times over :data:`TICK_BINS`; merged over
    episodes it gives campaign-wide percentiles to within a bin (2.9 %)."""
    idx = np.clip(np.searchsorted(TICK_BINS, tick_us, side="right") - 1, 0, len(TICK_BINS) - 2)
    vals, counts = np.unique(idx, return_counts=True)
    return {str(int(v)): int(c) for v, c in zip(vals, counts, strict=True)}


def _phase_of(t: float, scenario: Scenario) -> str:
    t_fail = scenario.t_first_failure
    recs = [f.t_recover for f in scenario.failures]
    t_rec = None if any(r is None for r in recs) else max(r for r in recs if r is not None)
    if t + 1e-9 < t_fail:
        return "pre"
    if t_rec is None or t + 1e-9 < t_rec:
        return "failure"
    return "post"


def _exception_halt(exc: BaseException) -> dict[str, Any]:
    return {
        "t": 0.0,
        "cause": HaltCause.CONTROLLER_ERROR.value,
        "exception": {"type": type(exc).__name__, "message": str(exc)[:500]},
    }


def observer_sensor(scenario: Scenario, torque: bool = False) -> EncoderSensor:
    """The encoder model of an observer episode, with joint torque sensors when ``torque``
    (module docstring)."""
    sp = scenario.sensor
    return EncoderSensor(
        SensorModel(
            q_noise=sp.q_noise,
            q_quantum=sp.q_quantum if sp.q_quantum > 0.0 else ENCODER_19_BIT,
            seed=sp.seed,
            torque_noise=TORQUE_SENSOR_NOISE if torque else None,
        )
    )


def observer_lag(x: np.ndarray, a: float) -> np.ndarray:
    """x through the discrete first-order lag y_k = y_{k−1} + a (x_{k−1} − y_{k−1}), y_0 = 0."""
    y = np.zeros(x.shape[0])
    for k in range(1, x.shape[0]):
        y[k] = y[k - 1] + a * (x[k - 1] - y[k - 1])
    return y


def _lost_torque(
    res: EpisodeResult, scenario: Scenario, robot: RobotModel, controller: ObservedController
) -> list[dict[str, float | str | None]]:
    """Per failure, the torque the isolator can see at the failed joint while failed (N m): the
    torque the model does not explain, τ_f = τ_drive − Γ, Γ the command clipped to ±τ_max (what
    the observer takes to act) and τ_drive what acted: s Γ for a free-swinging (s = 0) or
    degraded actuator, the brake's mean torque over the period for a locked joint (its actuator
    applies nothing). It is taken from the period in which the failure began, through the
    momentum observer's lag (r*_k = r*_{k−1} + K_O Δt (τ_f,k−1 − r*_{k−1}) from r* = 0: the
    residual an exact model would show) or, with joint torque sensors, one period late (the
    reading of a period is the next tick's; the period's mean stands for the sensor's last-step
    reading, which differs only in the period a brake engages). Its largest magnitude (``max``)
    and the first time (s) it reached twice the isolator's absolute threshold θ₀ of that joint
    (``t_observable``; None if never): what makes a failure observable at all; ``source`` says
    what acted on a locked joint (``"brake"``) or that only the command was lost
    (``"command"``)."""
    theta0 = controller.isolator.threshold_floor_per_joint
    obs = None if controller.torque_sensing else controller.observer
    a = 1.0 if obs is None else obs.gain * obs.dt
    out: list[dict[str, float | str | None]] = []
    for f in scenario.failures:
        j = robot.joint_index(f.joint)
        t, seen, source = seen_torque(res, f, j, a)
        lost = np.abs(seen)
        hit = np.flatnonzero(lost >= 2.0 * theta0[j])
        out.append(
            {
                "max": float(lost.max()) if lost.size else 0.0,
                "t_observable": float(t[hit[0]]) if hit.size else None,
                "source": source,
            }
        )
    return out


def seen_torque(
    res: EpisodeResult, f: FailureSpec, j: int, a: float
) -> tuple[np.ndarray, np.ndarray, str]:
    """(t, r*, source) of :func:`_lost_torque` for failure ``f`` at joint j: the ticks from the
    one whose period the failure began in to its recovery, the unexplained torque τ_drive − Γ
    there through the lag y_k = y_{k−1} + a (x_{k−1} − y_{k−1}) (a = K_O Δt; 1 for one period
    late), and what acted (``"brake"``, or ``"command"``: a lost command only)."""
    period = 1.0 / res.control_rate
    end = math.inf if f.t_recover is None else f.t_recover
    sel = (res.t > f.t_fail - period + 1e-9) & (res.t < end)
    cmd = np.clip(res.tau_cmd[sel, j], -res.tau_max[j], res.tau_max[j])
    if f.mode == "locked" and res.brake_torque is not None:
        return res.t[sel], observer_lag(res.brake_torque[sel, j] - cmd, a), "brake"
    tau_f = ((f.scale if f.mode == "degraded" else 0.0) - 1.0) * cmd
    return res.t[sel], observer_lag(tau_f, a), "command"


@dataclass(frozen=True)
class ScenarioRun:
    """What every episode of one scenario shares: the start q0 (rad), the hand reference, the
    failure schedule, the plant and the scenario's own sensor (None when exact); :meth:`run`
    simulates a controller on it."""

    robot: RobotModel
    scenario: Scenario
    q0: np.ndarray
    trajectory: Trajectory
    schedule: FailureSchedule
    plant: mujoco.MjModel
    sensor: JointSensor | None

    @classmethod
    def of(cls, robot: RobotModel, scenario: Scenario) -> ScenarioRun:
        q0 = np.array(scenario.q0)
        return cls(
            robot,
            scenario,
            q0,
            build_trajectory(scenario.motion, hand_position(robot, q0)),
            build_schedule(robot, scenario),
            build_plant(robot, scenario.plant),
            None if scenario.sensor.exact else JointSensor(scenario.sensor),
        )

    def run(
        self, controller: Controller, gfs_index: GfsIndex | None, sensor: Sensor | None
    ) -> EpisodeResult:
        """The episode of ``controller`` (given the whole reference first), read through
        ``sensor``; ``gfs_index`` logs 𝓕 (None: one for the scenario's anticipated joints)."""
        sc, robot = self.scenario, self.robot
        give_preview(controller, self.trajectory)
        if gfs_index is None:
            gfs_index = GfsIndex(robot, list(sc.anticipated), dynamics=symbolic_dynamics(robot))
        return run_episode(
            robot,
            controller,
            self.trajectory,
            self.schedule,
            sc.duration,
            gfs_index=gfs_index,
            q0=self.q0,
            plant=self.plant,
            sensor=sensor,
            progress=False,
        )


def run_campaign_episode(
    scenario: Scenario,
    method: str,
    detection: str = "oracle",
    isolation: IsolationSettings | None = None,
) -> dict[str, Any]:
    """Simulate ``scenario`` with ``method``; the record of the module docstring. ``isolation``
    replaces the isolator's default settings of the ``detection`` mode (observer modes only)."""
    t_wall = time.perf_counter()
    res: EpisodeResult | None = None
    build_s = math.nan
    controller: object = None
    try:
        if detection not in DETECTION_MODES:
            raise ValueError(f"unknown detection {detection!r}; valid: {DETECTION_MODES}")
        robot = campaign_robot(scenario.robot)
        setup = ScenarioRun.of(robot, scenario)
        sensor: JointSensor | EncoderSensor | None = setup.sensor
        controller = make_controller(robot, method, list(scenario.anticipated))
        if detection in ("observer", "observer_torque"):
            sensor = observer_sensor(scenario, torque=detection == "observer_torque")
            controller = ObservedController(controller, isolation, sensor=sensor.model)
        gfs = GfsIndex(robot, list(scenario.anticipated), dynamics=symbolic_dynamics(robot))
        build_s = time.perf_counter() - t_wall
        res = setup.run(controller, gfs, sensor)
    except Exception as exc:  # building failed: the episode halts at t = 0 with the cause
        outcome: dict[str, Any] = {
            "survived": False,
            "halt": _exception_halt(exc),
            "halt_phase": "crash",
            "phases": {"pre": None, "failure": None, "post": None},
            "n_ticks": 0,
            "log_sha256": None,
        }
        tick: dict[str, Any] = {"median": None, "p99": None, "max": None}
        hist: dict[str, int] = {}
    else:
        met = res.metrics()
        halt = met["halt"]
        outcome = {
            "survived": bool(met["completed"]),
            "halt": halt,
            "halt_phase": None if halt is None else _phase_of(float(halt["t"]), scenario),
            "phases": met["phases"],
            "n_ticks": res.n_ticks,
            "log_sha256": _log_digest(res),
        }
        if isinstance(controller, ObservedController):
            outcome["detection"] = controller.decision_records()
            outcome["lost_torque"] = _lost_torque(res, scenario, robot, controller)
        tick = met["tick_us"]
        hist = tick_histogram(res.tick_us)
    return {
        "scenario_id": scenario.id,
        "robot": scenario.robot,
        "index": scenario.index,
        "method": method,
        "detection": detection,
        "outcome": outcome,
        "timing": {
            "tick_us": tick,
            "tick_hist": hist,
            "build_s": build_s if math.isfinite(build_s) else None,
            "wall_s": time.perf_counter() - t_wall,
        },
        "scenario": scenario.to_dict(),
    }
