"""The paper's experiments rebuilt for MuJoCo (scenarios and result layout below).

=============== ==========================================================================
``table1``       regulate the start hand position while minimising the index, no failure;
                 anticipated q4, then q6 (paper Table I)
``fast_motion``  three 1 s quintic moves from t = 0.5 s; q2 fails at 0.5 s, recovers at 3.5 s
                 (paper Fig. 3-4)
``comparison``   3 s regulation, then x_d = x₀ + 0.1 (1 − cos(2π (t − 3)/4)) e_x until 24 s;
                 q2 fails at 6 s, recovers at 20 s (paper Fig. 5-6)
=============== ==========================================================================

Each run writes ``results/<experiment>/<robot>/<method>.json`` and a compressed log
``<method>.npz`` beside it (not committed; figures are drawn from it). A result file holds
``experiment``, ``robot``, ``method``, ``completed``, ``halt`` (``{"t", "cause"}`` or null),
``phases`` (``pre``/``failure``/``post`` metrics, :mod:`ftc_opt.sim.metrics`), ``tick_us``,
``machine``, ``plant_friction`` (the plant's joint damping and Coulomb friction, and the friction
added to the failed joint while it is failed), then the provenance of the code that produced it:
``commit`` (short hash) and ``dirty`` (uncommitted changes to tracked files), from
:func:`ftc_opt.app.provenance.provenance`. Every file is written atomically (:mod:`ftc_opt.atomic`).

The failed joint is frictionless by default (beyond the plant's joint damping), as a failure
emulated through a joint-torque loop is. ``backdrive_level`` > 0 (or ``backdrive_damping``)
gives it the friction of a back-driven actuator
(:func:`~ftc_opt.sim.friction.backdrive_friction`); :func:`friction_folder` names the results
folder of such a variant (``<out>/backdrive_<level>[_d<damping>]/<experiment>/...``), so the
frictionless results stay where they are.

Detection. ``detection="oracle"`` (default, the paper's setting) tells the controller of the
failure at once; ``detection="observer"`` wraps it in an
:class:`~ftc_opt.detection.ObservedController` seeing the joints through a 19-bit
:class:`~ftc_opt.detection.EncoderSensor`, and the result file also holds the isolator's
``detection`` decisions. :func:`detection_folder` puts those results in ``<out>/observer/``.
``table1`` has no failure, so detection does not apply to it.

Before running, :func:`check_outputs` refuses an output folder that cannot be written and, from
a dirty work tree, overwriting result files that git tracks (committed results must come from a
committed version of the code) unless ``allow_dirty``.
"""

from __future__ import annotations

import subprocess
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import atomic
from ..control.base import Controller
from ..detection import EncoderSensor, ObservedController, SensorModel
from ..errors import FtcError, UnknownNameError
from ..indices import GfsIndex
from ..model.robot import RobotModel, load_robot
from ..sim.friction import JointFriction, backdrive_friction
from ..simulation import EpisodeResult, FailureSchedule, hand_position, run_episode
from ..trajectories import CosineTravel, QuinticSegments, Regulation, Trajectory
from .methods import EXTRA_METHODS, METHODS, make_controller, symbolic_dynamics
from .provenance import provenance

ROBOTS = ("humanoid_arm", "panda")
DEFAULT_ROBOT = "humanoid_arm"
PAPER_METHODS = ("osf", "osf_damping", "osf_fs", "osf_gfs")


@dataclass(frozen=True)
class Scenario:
    """One failure experiment: reference, failure of q2, duration."""

    name: str
    duration: float
    t_fail: float
    t_recover: float
    failing_joint: int  # index in q (q2 -> 1)
    trajectory: Callable[[np.ndarray], Trajectory]


SCENARIOS: dict[str, Scenario] = {
    "fast_motion": Scenario(
        "fast_motion",
        duration=4.0,
        t_fail=0.5,
        t_recover=3.5,
        failing_joint=1,
        trajectory=lambda x0: QuinticSegments(
            x0, [(0.0, -0.3, 0.1), (-0.3, 0.1, -0.1), (0.3, 0.2, 0.1)], t0=0.5, duration=1.0
        ),
    ),
    "comparison": Scenario(
        "comparison",
        duration=24.0,
        t_fail=6.0,
        t_recover=20.0,
        failing_joint=1,
        trajectory=lambda x0: CosineTravel(x0, amplitude=0.1, period=4.0, t0=3.0),
    ),
}
EXPERIMENTS = ("table1", *SCENARIOS)
TABLE1_JOINTS = (3, 5)  # q4 (elbow pitch) and q6 (wrist pitch)
TABLE1_DURATION = 10.0
TABLE1_START: dict[str, tuple[float, ...]] = {
    "comanplus_arm": (0.576, 1.1239, -0.2268, -0.5767, 1.0066, -0.5448, -0.0001),
}
"""Start posture of ``table1`` where it is not the robot's home (rad, joint order): for
``comanplus_arm`` the posture nearest its home whose gravity torques at q4 and q6 are the paper's
Table I initial torques (4.98 and −1.91 N m), found by ``experiments/comanplus_start.py``
(``results/comanplus_start.json``; a test checks the two agree). The paper's table starts from its
Fig. 2a posture, its other experiments from others (Figs. 3, 5a) of which it gives no number."""


def result_path(out_dir: Path, experiment: str, robot: str, method: str, ext: str) -> Path:
    return out_dir / experiment / robot / f"{method}.{ext}"


class DirtyTreeError(FtcError, RuntimeError):
    """Committed result files would be overwritten by a run of uncommitted code."""


class MissingLogError(FtcError, FileNotFoundError):
    """An episode log (``.npz``) that a figure or a video needs has not been written."""


def planned_outputs(
    experiment: str,
    robots: Sequence[str],
    methods: Sequence[str],
    out_dir: Path,
    figures: bool = True,
) -> list[Path]:
    """Every file :func:`run_experiment` writes for these robots and methods (the figures
    too, when ``figures``)."""
    from .figures import figure_paths

    paths: list[Path] = []
    for rname in robots:
        for method in methods:
            tags = [f"{method}_q{j + 1}" for j in TABLE1_JOINTS] if experiment == "table1" else []
            paths.append(result_path(out_dir, experiment, rname, method, "json"))
            paths += [result_path(out_dir, experiment, rname, n, "npz") for n in tags or [method]]
        if figures:
            paths += figure_paths(experiment, rname, out_dir)
    return paths


def tracked_files(paths: Iterable[Path]) -> list[Path]:
    """The ``paths`` that git tracks in the repository holding them (none outside a checkout)."""
    existing = [p for p in paths if p.exists()]
    if not existing:
        return []
    tracked: list[Path] = []
    for folder in sorted({p.parent for p in existing}):
        names = [p.name for p in existing if p.parent == folder]
        try:
            out = subprocess.run(
                ["git", "ls-files", "-z", "--", *names],
                cwd=folder,
                capture_output=True,
                text=True,
                timeout=30,
                check=False,
            )
        except (OSError, subprocess.SubprocessError):
            return []
        if out.returncode == 0:
            tracked += [folder / n for n in out.stdout.split("\0") if n]
    return tracked


def check_outputs(
    experiments: Sequence[str],
    robots: Sequence[str],
    methods: Sequence[str],
    out_dir: Path,
    allow_dirty: bool = False,
    figures: bool = True,
) -> Path:
    """Check before any episode runs that the results can be written where asked (the
    figures among them when ``figures``).

    Raises :class:`~ftc_opt.atomic.OutputPathError` if ``out_dir`` is not a writable folder
    (it is created if missing), and :class:`DirtyTreeError` if the work tree of the code has
    uncommitted changes and the run would overwrite files git tracks, unless ``allow_dirty``.
    """
    out = atomic.check_output_dir(out_dir)
    if allow_dirty or not provenance()["dirty"]:
        return out
    planned = [p for e in experiments for p in planned_outputs(e, robots, methods, out, figures)]
    committed = tracked_files(planned)
    if committed:
        shown = ", ".join(str(p) for p in committed[:5])
        more = f" and {len(committed) - 5} more" if len(committed) > 5 else ""
        raise DirtyTreeError(
            f"the code has uncommitted changes and the run would overwrite committed results "
            f"({shown}{more}); commit first, choose another --out, or pass --allow-dirty"
        )
    return out


def _check(experiment: str, methods: Sequence[str]) -> None:
    if experiment not in EXPERIMENTS:
        raise UnknownNameError("experiment", experiment, EXPERIMENTS)
    valid = {**METHODS, **EXTRA_METHODS}
    for m in methods:
        if m not in valid:
            raise UnknownNameError("method", m, valid)


def friction_folder(out_dir: Path, backdrive_level: float, backdrive_damping: float = 0.0) -> Path:
    """Results root of a failed-joint friction variant (``out_dir`` itself when frictionless)."""
    if backdrive_level == 0.0 and backdrive_damping == 0.0:
        return out_dir
    tail = f"_d{backdrive_damping:g}" if backdrive_damping else ""
    return out_dir / f"backdrive_{backdrive_level:g}{tail}"


def failed_joint_friction(
    robot: RobotModel, joint: str | int, backdrive_level: float, backdrive_damping: float = 0.0
) -> JointFriction | None:
    """The failed joint's back-driven actuator friction, None when frictionless."""
    if backdrive_level == 0.0 and backdrive_damping == 0.0:
        return None
    return backdrive_friction(robot, joint, backdrive_level, backdrive_damping)


def plant_friction(robot: RobotModel, schedule: FailureSchedule) -> dict[str, Any]:
    """What friction the plant of an episode had: per joint (robot order) its viscous damping
    (N m s/rad) and Coulomb friction (N m), and what the failures added while they held."""
    m = robot.mj_model
    k = robot.nq
    return {
        "joints": list(robot.joint_names),
        "joint_damping": [float(x) for x in m.dof_damping[:k]],
        "joint_frictionloss": [float(x) for x in m.dof_frictionloss[:k]],
        "failed_joint_friction": schedule.friction_record(),
    }


DETECTIONS: tuple[str, ...] = ("oracle", "observer")
"""Valid ``detection`` values of the experiments (module docstring)."""


def detection_folder(out_dir: Path, detection: str) -> Path:
    """Where the results of a ``detection`` variant go: ``out_dir`` for the oracle,
    ``out_dir/observer`` for the observer."""
    if detection not in DETECTIONS:
        raise UnknownNameError("detection", detection, list(DETECTIONS))
    return out_dir if detection == "oracle" else out_dir / detection


def run_failure_scenario(
    robot: RobotModel,
    scenario: Scenario,
    method: str,
    out_dir: Path,
    progress: bool | None = None,
    friction: JointFriction | None = None,
    detection: str = "oracle",
) -> dict[str, Any]:
    """One episode of ``fast_motion`` or ``comparison``; writes JSON and log, returns the JSON.

    ``friction``: added to the failing joint of the plant while it is failed (None: none);
    ``detection``: ``"oracle"`` or ``"observer"`` (module docstring)."""
    detection_folder(out_dir, detection)  # validates
    jn = robot.joint_names[scenario.failing_joint]
    controller: Controller = make_controller(robot, method, [jn])
    sensor: EncoderSensor | None = None
    if detection == "observer":
        sensor = EncoderSensor(SensorModel())
        controller = ObservedController(controller, sensor=sensor.model)
    x0 = hand_position(robot, robot.home)
    schedule = FailureSchedule.single(
        robot, [jn], scenario.t_fail, scenario.t_recover, friction=friction
    )
    gfs = GfsIndex(robot, [jn], dynamics=symbolic_dynamics(robot))
    log = result_path(out_dir, scenario.name, robot.name, method, "npz")
    trajectory = scenario.trajectory(x0)
    give_preview(controller, trajectory)
    res = run_episode(
        robot,
        controller,
        trajectory,
        schedule,
        scenario.duration,
        gfs_index=gfs,
        progress=progress,
        log_path=log,
        sensor=sensor,
    )
    data = res.to_json(scenario.name, robot.name, method)
    data["realtime_factor"] = res.realtime_factor
    data["anticipated"] = [jn]
    data["plant_friction"] = plant_friction(robot, schedule)
    data["detection_mode"] = detection
    if isinstance(controller, ObservedController):
        data["detection"] = controller.decision_records()
    return _write(data, result_path(out_dir, scenario.name, robot.name, method, "json"))


def give_preview(controller: object, trajectory: Trajectory) -> None:
    """Predictive controllers (the MPC) see the hand reference over their horizon."""
    setter = getattr(controller, "set_trajectory", None)
    if callable(setter):
        setter(trajectory)


def convergence_time(t: np.ndarray, f: np.ndarray, fraction: float = 0.05) -> float | None:
    """First time after which |𝓕 − 𝓕_final| stays within ``fraction`` of |𝓕₀ − 𝓕_final|."""
    if f.size == 0:
        return None
    f_final = float(np.mean(f[-max(1, f.size // 50) :]))
    band = fraction * abs(float(f[0]) - f_final)
    outside = np.nonzero(np.abs(f - f_final) > band)[0]
    if outside.size == 0:
        return float(t[0])
    i = int(outside[-1]) + 1
    return float(t[i]) if i < t.size else None


def time_below(t: np.ndarray, f: np.ndarray, level: float) -> float | None:
    """First time after which 𝓕 stays at or below ``level`` (None if it never does)."""
    above = np.nonzero(f > level)[0]
    if above.size == 0:
        return float(t[0]) if t.size else None
    i = int(above[-1]) + 1
    return float(t[i]) if i < t.size else None


def table1_row(res: EpisodeResult, joint: int) -> dict[str, Any]:
    """Initial and converged 𝓕 and commanded torque of the anticipated joint (paper Table I)."""
    n_tail = max(1, res.t.size // 40)  # last 2.5 % of the episode
    return {
        "joint": res.joint_names[joint],
        "gfs_initial": float(res.gfs[0]) if res.gfs.size else None,
        "gfs_converged": float(np.mean(res.gfs[-n_tail:])) if res.gfs.size else None,
        "torque_initial": float(res.tau_cmd[0, joint]) if res.t.size else None,
        "torque_converged": float(np.mean(res.tau_cmd[-n_tail:, joint])) if res.t.size else None,
        "t_converged": convergence_time(res.t, res.gfs),
        "t_below_10pct": time_below(res.t, res.gfs, 0.1 * float(res.gfs[0]))
        if res.t.size
        else None,
        "hand_drift_mm": float(1e3 * np.max(res.error)) if res.t.size else None,
        "completed": res.completed,
    }


def run_table1(robot: RobotModel, method: str, out_dir: Path) -> dict[str, Any]:
    """Regulation with index minimisation, anticipated q4 then q6 (no failure), from
    :data:`TABLE1_START` of the robot or its home."""
    q0 = np.array(TABLE1_START.get(robot.name, robot.home), dtype=float)
    x0 = hand_position(robot, q0)
    episodes: dict[str, Any] = {}
    rows: dict[str, Any] = {}
    for joint in TABLE1_JOINTS:
        jn = robot.joint_names[joint]
        controller = make_controller(robot, method, [jn])
        gfs = GfsIndex(robot, [jn], dynamics=symbolic_dynamics(robot))
        tag = f"q{joint + 1}"
        log = result_path(out_dir, "table1", robot.name, f"{method}_{tag}", "npz")
        give_preview(controller, Regulation(x0))
        res = run_episode(
            robot,
            controller,
            Regulation(x0),
            FailureSchedule.none(robot),
            TABLE1_DURATION,
            gfs_index=gfs,
            q0=q0,
            log_path=log,
        )
        episodes[tag] = res.to_json("table1", robot.name, method)
        rows[tag] = table1_row(res, joint)
    first = episodes[f"q{TABLE1_JOINTS[0] + 1}"]
    data = {
        **first,
        "completed": all(e["completed"] for e in episodes.values()),
        "table1": rows,
        "episodes": episodes,
        "plant_friction": plant_friction(robot, FailureSchedule.none(robot)),
    }
    return _write(data, result_path(out_dir, "table1", robot.name, method, "json"))


def _write(data: dict[str, Any], path: Path) -> dict[str, Any]:
    """Stamp the provenance of the code (``commit``, ``dirty``) and write ``data`` atomically."""
    data.update(provenance())
    atomic.write_json(path, data, default=_json_default)
    return data


def _json_default(o: object) -> object:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o)}")


def run_experiment(
    experiment: str,
    robots: Sequence[str] = ROBOTS,
    methods: Sequence[str] = PAPER_METHODS,
    out_dir: Path = Path("results"),
    figures: bool = True,
    progress: bool | None = None,
    echo: Callable[[str], None] = print,
    backdrive_level: float = 0.0,
    backdrive_damping: float = 0.0,
    detection: str = "oracle",
) -> list[dict[str, Any]]:
    """Run ``experiment`` for every robot and method; write result files and figures.

    ``out_dir`` is checked (created if missing) before the first episode:
    :class:`~ftc_opt.atomic.OutputPathError` if it is not a writable folder. With
    ``backdrive_level`` or ``backdrive_damping`` > 0 the failing joint has a back-driven
    actuator's friction (module docstring) and the results go to
    :func:`friction_folder` of ``out_dir`` (the caller passes that folder as ``out_dir``).
    ``detection="observer"``: the failure is not announced (module docstring); the caller passes
    :func:`detection_folder` as ``out_dir``.
    """
    _check(experiment, methods)
    detection_folder(out_dir, detection)  # validates
    atomic.check_output_dir(out_dir)
    out: list[dict[str, Any]] = []
    for rname in robots:
        robot = load_robot(rname)
        for method in methods:
            if experiment == "table1":
                data = run_table1(robot, method, out_dir)
                rows = data["table1"]
                echo(
                    f"table1 {rname:13s} {method:12s} "
                    + "  ".join(
                        f"{k}: F {r['gfs_initial']:.3g} -> {r['gfs_converged']:.3g}, "
                        f"tau {r['torque_initial']:.2f} -> {r['torque_converged']:.2f} N m"
                        for k, r in rows.items()
                    )
                )
            else:
                sc = SCENARIOS[experiment]
                fr = failed_joint_friction(
                    robot, sc.failing_joint, backdrive_level, backdrive_damping
                )
                data = run_failure_scenario(robot, sc, method, out_dir, progress, fr, detection)
                ph = data["phases"]["failure"] or {}
                halt = data["halt"]
                outcome = (
                    "completed"
                    if data["completed"]
                    else f"halted at {halt['t']:.2f} s ({halt['cause']})"
                )
                echo(
                    f"{experiment} {rname:13s} {method:12s} {outcome}"
                    f"  failure-phase RMS {ph.get('rms_error_mm', float('nan')):.2f} mm,"
                    f" mean GFS {ph.get('gfs_mean', float('nan')):.3g}"
                )
            out.append(data)
        if figures:
            from .figures import plot_experiment

            for path in plot_experiment(experiment, rname, methods, out_dir):
                echo(f"  figure {path}")
    return out
