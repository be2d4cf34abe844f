"""The physical limit of each failure: could any controller have survived it? (results/limits/)

For every failure of the paper's experiments (``fast_motion`` and ``comparison``, q2 free-swinging)
and for a sample of the ``standard`` campaign's scenarios whose first failure is free-swinging
and whose plant has the nominal inertias (so that the problem's model is the plant; the plant's
joint damping and Coulomb friction are in it), or, with ``--lost-by METHOD``, for every scenario
that METHOD lost, whatever its failures and plant (a perturbed plant's problem is built on
:func:`ftc_opt.campaign.plant.plant_robot`, the robot with the plant's inertias; the start state
is still ``hqp_gfs``'s), this script

1. runs ``hqp_gfs`` on the scenario up to the failure instant t_f (same plant, sensor and
   reference as the campaign episode) and takes the true state (q, q̇) there;
2. solves :func:`ftc_opt.feasibility.physical_limit` from that state over ``--horizon`` s in steps
   of ``--dt`` (minimise the largest hand error; zero torque on the free joints, torque, position
   and velocity limits, the failed joint under 3 rad/s), first from a held-posture guess and, if
   no plan is found, from ``hqp_gfs``'s own logged episode;
3. where a plan is found, replays its torques open loop in MuJoCo for ``--replay`` s after t_f
   (``hqp_gfs`` before, the plan's torques linearly interpolated between nodes after, the
   failure schedule and plant of the scenario) and compares the hand error and the failed joint's
   speed with the plan's;
4. for the campaign sample, puts each method's outcome in ``results/campaigns/standard``
   (``episodes.jsonl``) beside the verdict: survival against all sampled episodes and against the
   survivable ones.

    python experiments/physical_limit.py [--out results/limits] [--per-robot 9] [--horizon 3]
        [--robots humanoid_arm panda] [--indices I ...] [--skip-campaign] [--skip-experiments]
        [--backdrive LEVEL]  # the experiments with the failed joint back-driven
    python experiments/physical_limit.py --skip-experiments --friction --lost-by hqp_gfs \
        --name _lost_hqp_gfs  # every scenario hqp_gfs lost

Writes ``experiments.json`` (or ``experiments_backdrive_<LEVEL>.json``) and
``campaign_standard.json``, each naming the commit and dirty flag of the code.
"""

from __future__ import annotations

import ftc_opt  # noqa: F401  # isort: skip  (first: it pins OpenBLAS's kernels, ftc_opt._blas)
import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from ftc_opt import atomic
from ftc_opt.app.campaign.episode import build_schedule, build_trajectory
from ftc_opt.app.experiments import SCENARIOS, failed_joint_friction, give_preview
from ftc_opt.app.methods import make_controller, symbolic_dynamics
from ftc_opt.app.provenance import provenance
from ftc_opt.campaign.distribution import PRESETS, Scenario
from ftc_opt.campaign.plant import JointSensor, build_plant, plant_robot
from ftc_opt.campaign.sampling import sample_scenario
from ftc_opt.control.base import Controller
from ftc_opt.feasibility import LimitResult, physical_limit
from ftc_opt.machine import machine_description
from ftc_opt.model.robot import RobotModel, load_robot
from ftc_opt.model.selection import JointSelection
from ftc_opt.model.state import RobotState
from ftc_opt.sim.runner import Sensor
from ftc_opt.simulation import EpisodeResult, FailureSchedule, hand_position, run_episode
from ftc_opt.trajectories import TaskReference, Trajectory

Array = NDArray[np.float64]
START_METHOD = "hqp_gfs"
JIT = True  # compile the problem (about a minute once per robot); --no-jit to interpret
RATE = 500.0


class PlanReplay(Controller):
    """``inner`` before ``t_switch``; after it, the plan's torques (linear between nodes), zero
    on the failed joints."""

    name = "plan_replay"

    def __init__(self, inner: Controller, t_switch: float, t: Array, tau: Array) -> None:
        super().__init__(inner.robot)
        self.inner = inner
        self.t_switch = t_switch
        self.t_nodes = t
        self.tau_nodes = tau

    def reset(self, q0: Array) -> None:
        super().reset(q0)
        self.inner.reset(q0)

    def compute(
        self, st: RobotState, ref: TaskReference, actuation: JointSelection, t: float
    ) -> Array:
        if t < self.t_switch - 1e-9:
            out = self.inner.compute(st, ref, actuation, t)
            self.xdd_star[:] = self.inner.xdd_star
            return out
        tau = np.array([np.interp(t, self.t_nodes, self.tau_nodes[:, j]) for j in range(self.k)])
        tau[list(actuation.failed)] = 0.0
        return tau


@dataclasses.dataclass
class Case:
    """One failure to check: everything the episode and the problem need."""

    label: str
    robot: RobotModel
    q0: Array
    trajectory: Trajectory
    schedule: FailureSchedule
    anticipated: list[str]
    t_fail: float
    plant: mujoco.MjModel | None
    sensor_factory: Any  # () -> Sensor | None
    plan_robot: RobotModel | None = None  # the problem's model when the plant is perturbed


def _episode(case: Case, controller: Controller, duration: float) -> EpisodeResult:
    sensor: Sensor | None = case.sensor_factory()
    # failures after the end of this (shorter) episode are left out
    events = tuple(ev for ev in case.schedule.events if ev.t_fail < duration)
    return run_episode(
        case.robot,
        controller,
        case.trajectory,
        FailureSchedule(case.robot, events),
        duration,
        q0=case.q0,
        plant=case.plant,
        sensor=sensor,
        anticipated=(),
        progress=False,
    )


def _controller(case: Case) -> Controller:
    c = make_controller(case.robot, START_METHOD, case.anticipated)
    give_preview(c, case.trajectory)
    return c


def _plant_friction(case: Case) -> tuple[Array, Array]:
    m = case.plant if case.plant is not None else case.robot.mj_model
    k = case.robot.nq
    return np.array(m.dof_damping[:k]), np.array(m.dof_frictionloss[:k])


def check_case(case: Case, horizon: float, dt: float, replay: float) -> dict[str, Any]:
    """Steps 1-3 of the module docstring for one case."""
    r = case.robot
    pr = case.plan_robot or r  # the problem models the plant
    k = r.nq
    n = round(horizon / dt)
    damping, friction = _plant_friction(case)
    # 1. the controller's episode with the failure (its state at t_f, and a guess)
    w0 = time.perf_counter()
    full = _episode(case, _controller(case), case.t_fail + horizon)
    # the first control tick at or after the failure (the controller learns of it there)
    at_fail = np.flatnonzero(full.t >= case.t_fail - 1e-9)
    if at_fail.size == 0:  # the controller halted before the failure: no state to start from
        print(f"  {case.label}: {START_METHOD} halted before the failure: {full.halt}")
        return {
            "case": case.label,
            "robot": r.name,
            "t_fail": case.t_fail,
            "start_method": START_METHOD,
            "start_method_outcome": {"completed_horizon": False, "halt": full.halt},
            "survivable": None,
            "skipped": f"{START_METHOD} halted before the failure",
        }
    i_f = int(at_fail[0])
    t0 = float(full.t[i_f])
    t_nodes = t0 + dt * np.arange(n + 1)
    x_ref = np.array([case.trajectory(float(t)).x for t in t_nodes])
    q_f, qd_f = full.q[i_f].copy(), full.qd[i_f].copy()
    ctrl_s = time.perf_counter() - w0
    # 2. the problem, from a held posture, then from the controller's log
    tries: list[dict[str, Any]] = []
    best: LimitResult | None = None
    dyn = symbolic_dynamics(pr)
    for guess_name in ("hold", START_METHOD):
        guess = None
        if guess_name == START_METHOD:
            idx = np.searchsorted(full.t, t_nodes - 1e-9).clip(0, full.t.size - 1)
            guess = (full.q[idx], full.qd[idx])
        res = physical_limit(
            pr,
            q_f,
            qd_f,
            x_ref,
            case.schedule,
            t0,
            dt,
            damping=damping,
            frictionloss=friction,
            dynamics=dyn,
            guess=guess,
            jit=JIT,
        )
        tries.append({"guess": guess_name, **res.summary()})
        print(
            f"  {case.label}: guess {guess_name}: {res.status}, max error "
            f"{1e3 * res.max_error_m:.2f} mm, failed speed {res.max_failed_speed:.2f} rad/s, "
            f"{res.wall_s:.1f} s",
            flush=True,
        )
        if best is None or (res.survivable, -res.max_error_m) > (
            best.survivable,
            -best.max_error_m,
        ):
            best = res
        if res.survivable:
            break
    assert best is not None
    out: dict[str, Any] = {
        "case": case.label,
        "robot": r.name,
        "plan_model": "robot" if case.plan_robot is None else "plant",
        "t_fail": case.t_fail,
        "t_start": t0,
        "failing": [
            {**ev.__dict__, "friction": None if ev.friction is None else ev.friction.to_dict()}
            for ev in case.schedule.events
        ],
        "start_method": START_METHOD,
        "start_state": {"q": q_f.tolist(), "qd": qd_f.tolist()},
        "start_method_outcome": {
            "completed_horizon": full.completed,
            "halt": full.halt,
            "max_error_mm_after_failure": float(1e3 * full.error[i_f:].max()),
        },
        "survivable": best.survivable,
        "plan": {
            **best.summary(),
            "error_mm_at_nodes": [round(1e3 * float(e), 4) for e in best.error_m],
            "failed_speed_at_nodes": [round(float(v), 4) for v in best.failed_speed],
        },
        "tries": tries,
        "controller_episode_s": ctrl_s,
    }
    # 3. the plan replayed open loop
    if best.success:
        rep = _episode(
            case,
            PlanReplay(_controller(case), t0, best.t, best.tau),
            t0 + replay,
        )
        after = rep.t >= t0 - 1e-9
        t_rep = rep.t[after]
        q_plan = np.array([np.interp(t_rep, best.t, best.q[:, j]) for j in range(k)]).T
        in_window = best.t <= t0 + replay + 1e-9
        sched = case.schedule
        watched_rep = np.zeros(rep.qd[after].shape, dtype=bool)  # failed or degraded joints
        for i, ti in enumerate(t_rep):
            watched_rep[i, list(sched.segment(sched.segment_index(float(ti))).watched)] = True
        out["replay"] = {
            "duration_s": replay,
            "completed": rep.completed,
            "halt": rep.halt,
            "max_error_mm": float(1e3 * rep.error[after].max()),
            "plan_max_error_mm": float(1e3 * best.error_m[in_window].max()),
            "max_failed_speed": float(np.where(watched_rep, np.abs(rep.qd[after]), 0.0).max()),
            "plan_max_failed_speed": float(best.failed_speed[in_window].max()),
            "max_joint_deviation_rad": float(np.abs(rep.q[after] - q_plan).max()),
            "start_state_reproduced": bool(
                np.array_equal(rep.q[np.flatnonzero(after)[0]], q_f)
                and np.array_equal(rep.qd[np.flatnonzero(after)[0]], qd_f)
            ),
        }
        print(
            f"  {case.label}: replay {replay} s: max error {out['replay']['max_error_mm']:.2f} mm "
            f"(plan {out['replay']['plan_max_error_mm']:.2f}), failed speed "
            f"{out['replay']['max_failed_speed']:.2f} rad/s, deviation "
            f"{out['replay']['max_joint_deviation_rad']:.4f} rad",
            flush=True,
        )
    return out


# ---------------------------------------------------------------------- the cases
def experiment_cases(robots: list[str], level: float, damping: float) -> list[Case]:
    cases = []
    for rname in robots:
        r = load_robot(rname)
        for sc in SCENARIOS.values():
            jn = r.joint_names[sc.failing_joint]
            fr = failed_joint_friction(r, jn, level, damping)
            cases.append(
                Case(
                    label=f"{sc.name}/{rname}",
                    robot=r,
                    q0=r.home.copy(),
                    trajectory=sc.trajectory(hand_position(r, r.home)),
                    schedule=FailureSchedule.single(r, [jn], sc.t_fail, sc.t_recover, friction=fr),
                    anticipated=[jn],
                    t_fail=sc.t_fail,
                    plant=None,
                    sensor_factory=lambda: None,
                )
            )
    return cases


def campaign_sample(
    robots: list[str],
    per_robot: int | None,
    episodes: Path,
    friction: bool = False,
    indices: list[int] | None = None,
    lost_by: str | None = None,
) -> tuple[list[tuple[Case, Scenario]], dict[str, dict[str, bool]], str]:
    """The first ``per_robot`` scenarios (by index, among ``indices`` when given) of each robot
    whose first failure is free and whose plant has nominal inertias, with each method's
    survival from ``episodes``; with ``lost_by``, the first ``per_robot`` (None: all) that
    method lost, whatever their failures and plants (a perturbed plant's problem models the plant's
    inertias, :func:`~ftc_opt.campaign.plant.plant_robot`)."""
    recs = [json.loads(line) for line in episodes.read_text(encoding="utf-8").splitlines()]
    methods = sorted({str(r["method"]) for r in recs})
    if lost_by is not None and lost_by not in methods:
        raise SystemExit(f"--lost-by {lost_by!r}: {episodes} has the methods {methods}")
    outcome: dict[str, dict[str, bool]] = {}
    meta: dict[str, dict[str, Any]] = {}
    commits = sorted({str(r["commit"]) for r in recs})
    for rec in recs:
        outcome.setdefault(rec["scenario_id"], {})[rec["method"]] = bool(rec["survived"])
        meta[rec["scenario_id"]] = rec
    # friction=False: a campaign run before failed-joint friction existed, whose scenarios are
    # the standard preset's draws without it (same ids, checked below)
    dist = PRESETS["standard"]
    if not friction:
        dist = dataclasses.replace(dist, backdrive_level=(0.0, 0.0), backdrive_damping=(0.0, 0.0))
    out = []
    for rname in robots:
        r = load_robot(rname)
        chosen = sorted(
            (m["index"], sid)
            for sid, m in meta.items()
            if m["robot"] == rname
            and (
                (m["mode"] == "free" and m["plant"] == "nominal inertia")
                if lost_by is None
                else outcome[sid].get(lost_by) is False
            )
            and (indices is None or int(m["index"]) in indices)
        )[:per_robot]
        for index, sid in chosen:
            s = sample_scenario(dist, r, index)
            if s.id != sid:
                raise RuntimeError(
                    f"scenario {rname}/{index}: id {s.id} is not the campaign's {sid}"
                )
            q0 = np.array(s.q0)
            plant = build_plant(r, s.plant)
            spec = s.sensor

            def factory(spec: Any = spec) -> Sensor | None:
                return None if spec.exact else JointSensor(spec)

            case = Case(
                label=f"standard/{rname}/{index}",
                robot=r,
                q0=q0,
                trajectory=build_trajectory(s.motion, hand_position(r, q0)),
                schedule=build_schedule(r, s),
                anticipated=list(s.anticipated),
                t_fail=s.t_first_failure,
                plant=plant,
                sensor_factory=factory,
                plan_robot=None
                if meta[sid]["plant"] == "nominal inertia"
                else plant_robot(r, plant),
            )
            out.append((case, s))
    return out, outcome, ",".join(commits)


def survival_table(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per robot and method: survived / all sampled, and survived / survivable."""
    table: dict[str, Any] = {}
    for robot in sorted({r["robot"] for r in rows}):
        skipped = [r for r in rows if r["robot"] == robot and r["survivable"] is None]
        rr = [r for r in rows if r["robot"] == robot and r["survivable"] is not None]
        surv = [r for r in rr if r["survivable"]]
        methods = sorted({m for r in rr for m in r["methods"]})
        table[robot] = {
            "skipped_start_method_halted_before_failure": len(skipped),
            "sampled": len(rr),
            "survivable": len(surv),
            "methods": {
                m: {
                    "survived_of_all": sum(r["methods"].get(m, False) for r in rr),
                    "survived_of_survivable": sum(r["methods"].get(m, False) for r in surv),
                    "survived_not_survivable": sum(
                        r["methods"].get(m, False) for r in rr if not r["survivable"]
                    ),
                }
                for m in methods
            },
        }
    return table


def markdown(data: dict[str, Any]) -> str:
    """The tables of docs/results.md and docs/campaigns.md from a result file of this script."""
    lines = [
        "| case | survivable | plan: max hand error [mm] | plan: max failed-joint speed [rad/s] "
        "| replay 0.5 s: max error [mm] (plan) | replay: failed-joint speed (plan) "
        "| replay: max joint deviation [rad] | `hqp_gfs` from the same state |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in data["cases"]:
        if c["survivable"] is None:
            lines.append(f"| {c['case']} | – ({c['skipped']}) | | | | | | |")
            continue
        p, rp = c["plan"], c.get("replay")
        rep_err = rep_speed = rep_dev = "–"
        if rp is not None:
            rep_err = f"{rp['max_error_mm']:.2f} ({rp['plan_max_error_mm']:.2f})"
            if not rp["completed"]:
                rep_err += f", halted {rp['halt']['t']:.3f} s ({rp['halt']['cause']})"
            rep_speed = f"{rp['max_failed_speed']:.2f} ({rp['plan_max_failed_speed']:.2f})"
            rep_dev = f"{rp['max_joint_deviation_rad']:.3f}"
        so = c["start_method_outcome"]
        ctrl = (
            "survives the horizon"
            if so["completed_horizon"]
            else f"halted {so['halt']['t']:.2f} s ({so['halt']['cause']})"
        )
        verdict = "yes" if c["survivable"] else f"no plan found ({p['status']})"
        lines.append(
            f"| {c['case']} | {verdict} | {1e3 * p['max_error_m']:.2f} "
            f"| {p['max_failed_speed']:.2f} | {rep_err} | {rep_speed} | {rep_dev} | {ctrl} |"
        )
    out = "\n".join(lines) + "\n"
    if "survival" in data:
        rows = [
            "",
            "| robot | sampled | survivable | method | survived (of all sampled) "
            "| survived (of the survivable) | survived where no plan was found |",
            "|---|---|---|---|---|---|---|",
        ]
        for robot, e in data["survival"].items():
            for m, v in e["methods"].items():
                rows.append(
                    f"| {robot} | {e['sampled']} | {e['survivable']} | `{m}` "
                    f"| {v['survived_of_all']}/{e['sampled']} "
                    f"| {v['survived_of_survivable']}/{e['survivable']} "
                    f"| {v['survived_not_survivable']} |"
                )
        out += "\n".join(rows) + "\n"
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="results/limits")
    ap.add_argument("--robots", nargs="+", default=["humanoid_arm", "panda"])
    ap.add_argument("--per-robot", type=int, default=None, help="default 9; with --lost-by, all")
    ap.add_argument(
        "--indices", type=int, nargs="+", default=None, help="campaign: only these scenarios"
    )
    ap.add_argument("--horizon", type=float, default=3.0)
    ap.add_argument("--dt", type=float, default=0.02)
    ap.add_argument("--replay", type=float, default=0.5)
    ap.add_argument("--backdrive", type=float, default=0.0)
    ap.add_argument("--backdrive-damping", type=float, default=0.0)
    ap.add_argument("--episodes", default="results/campaigns/standard/episodes.jsonl")
    ap.add_argument(
        "--friction",
        action="store_true",
        help="the campaign's scenarios have failed-joint friction (the preset as it is now)",
    )
    ap.add_argument(
        "--episodes-label", default=None, help="where --episodes came from (e.g. file at commit)"
    )
    ap.add_argument(
        "--lost-by",
        default=None,
        metavar="METHOD",
        help="campaign: the scenarios METHOD lost (any failure, any plant) instead of the sample",
    )
    ap.add_argument("--skip-campaign", action="store_true")
    ap.add_argument("--skip-experiments", action="store_true")
    ap.add_argument("--no-jit", action="store_true")
    ap.add_argument("--resume", action="store_true", help="reuse a partial campaign file")
    ap.add_argument("--name", default=None, help="suffix of experiments<NAME>.json (e.g. _coman)")
    ap.add_argument(
        "--markdown", metavar="FILE", help="print the tables of a result file, run nothing"
    )
    args = ap.parse_args(argv)
    if args.markdown:
        print(markdown(json.loads(Path(args.markdown).read_text(encoding="utf-8"))), end="")
        return 0
    global JIT
    JIT = not args.no_jit
    out = atomic.check_output_dir(args.out)
    common = {
        "horizon_s": args.horizon,
        "dt": args.dt,
        "replay_s": args.replay,
        "start_method": START_METHOD,
        "machine": machine_description(),
    }
    if not args.skip_experiments:
        rows = []
        for case in experiment_cases(args.robots, args.backdrive, args.backdrive_damping):
            print(case.label, flush=True)
            rows.append(check_case(case, args.horizon, args.dt, args.replay))
        tag = args.name or (
            ""
            if args.backdrive == 0.0 and args.backdrive_damping == 0.0
            else (
                f"_backdrive_{args.backdrive:g}"
                + (f"_d{args.backdrive_damping:g}" if args.backdrive_damping else "")
            )
        )
        data = {
            **common,
            "backdrive_level": args.backdrive,
            "backdrive_damping": args.backdrive_damping,
            "cases": rows,
            **provenance(),
        }
        path = atomic.write_json(out / f"experiments{tag}.json", data)
        print(f"wrote {path}")
    if not args.skip_campaign:
        per_robot = args.per_robot or (9 if args.lost_by is None else None)
        sample, outcome, commits = campaign_sample(
            args.robots,
            per_robot,
            Path(args.episodes),
            args.friction,
            args.indices,
            args.lost_by,
        )
        rows = []
        partial = out / f"campaign_standard{args.name or ''}.partial.json"
        done: dict[str, Any] = {}
        if args.resume and partial.exists():  # cases of an interrupted run (clean code)
            old = json.loads(partial.read_text(encoding="utf-8"))
            if not old.get("dirty"):
                done = {c["case"]: {"commit": old["commit"], **c} for c in old["cases"]}
        for n_done, (case, scen) in enumerate(sample, 1):
            print(case.label, flush=True)
            if case.label in done:
                rows.append(done[case.label])
                continue
            row = check_case(case, args.horizon, args.dt, args.replay)
            row["scenario_id"] = scen.id
            row["scenario"] = scen.to_dict()
            row["methods"] = outcome[scen.id]
            row["commit"] = provenance()["commit"]  # each case names the code that ran it
            rows.append(row)
            part = {"cases": rows, "complete": n_done == len(sample), **provenance()}
            atomic.write_json(partial, part)
        data = {
            **common,
            "campaign": "standard",
            "failed_joint_friction": args.friction,
            "campaign_episodes": args.episodes_label or args.episodes,
            "campaign_commits": commits,
            "selection": (
                "first --per-robot scenarios by index with a free-swinging first "
                "failure and the nominal inertias"
                if args.lost_by is None
                else f"first --per-robot scenarios by index that {args.lost_by} lost"
            )
            + ("" if args.indices is None else f", among indices {args.indices}"),
            "lost_by": args.lost_by,
            "per_robot": per_robot,
            "survival": survival_table(rows),
            "cases": rows,
            **provenance(),
        }
        path = atomic.write_json(out / f"campaign_standard{args.name or ''}.json", data)
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
