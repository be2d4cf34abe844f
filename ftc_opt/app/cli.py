"""``ftc-opt``: run the experiments, the report, benchmarks and renders from the shell.

ftc-opt report                         # main job: comparison on the default robot, all methods
ftc-opt run comparison --robot panda --method osf_gfs hqp_gfs
ftc-opt run table1                     # every robot, every method
ftc-opt run fast_motion --backdrive 1  # failed joint back-driven: <out>/backdrive_1/fast_motion
ftc-opt static-table                   # static GFS minimisation (hand fixed), q4 and q6
ftc-opt bench indices|hqp|detection
ftc-opt render comparison --robot humanoid_arm --method osf --out results --video swing.mp4

--out (the results folder, default results) may be given before or after the subcommand; every
file a command writes goes under it (a relative --video too). `run` refuses to overwrite result
files that git tracks while the code has uncommitted changes, unless --allow-dirty. `render`
draws an episode from its log (<out>/<experiment>/<robot>/<method>.npz); if the log is missing
it says so, and runs that one episode first only with --run.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

from ..errors import FtcError


def _static_table(args: argparse.Namespace) -> int:
    from .. import atomic
    from ..indices import GfsIndex
    from ..model.robot import load_robot
    from ..posture import minimise_static_index
    from .provenance import provenance

    folder = atomic.check_output_dir(Path(args.out) / "static_table")
    out: dict[str, object] = {}
    print(
        f"{'robot':13s} {'joint':16s} {'F start':>10s} {'F min':>10s} {'g start':>9s} {'g min':>9s}"
        f" {'hand drift':>10s}"
    )
    for rname in args.robot or ["humanoid_arm", "panda"]:
        robot = load_robot(rname)
        rows = {}
        for j in (3, 5):
            index = GfsIndex(robot, [j], mode="vm")
            res = minimise_static_index(index, robot.home)
            jn = robot.joint_names[j]
            rows[f"q{j + 1}"] = {
                "joint": jn,
                "gfs_start": res.value0,
                "gfs_min": res.value,
                "gravity_torque_start": float(res.gravity_torque0[0]),
                "gravity_torque_min": float(res.gravity_torque[0]),
                "hand_drift_m": res.hand_drift,
                "solver": res.status,
                "q_min": res.q.tolist(),
            }
            print(
                f"{rname:13s} q{j + 1} {jn:13s} {res.value0:10.4g} {res.value:10.3g} "
                f"{res.gravity_torque0[0]:9.3f} {res.gravity_torque[0]:9.2e} {res.hand_drift:10.1e}"
            )
        out[rname] = rows
    out.update(provenance())
    path = atomic.write_json(folder / "static_table.json", out)
    print(f"wrote {path}")
    return 0


def _run(args: argparse.Namespace) -> int:
    from ..errors import SimulationError, UnknownNameError
    from .experiments import (
        EXPERIMENTS,
        ROBOTS,
        check_outputs,
        detection_folder,
        friction_folder,
        run_experiment,
    )
    from .methods import all_methods

    if args.experiment != "all" and args.experiment not in EXPERIMENTS:
        raise UnknownNameError("experiment", args.experiment, [*EXPERIMENTS, "all"])
    names = EXPERIMENTS if args.experiment == "all" else (args.experiment,)
    robots = args.robot or ROBOTS
    methods = args.method or all_methods()
    level, damping = args.backdrive, args.backdrive_damping
    for flag, v in (("--backdrive", level), ("--backdrive-damping", damping)):
        if not (math.isfinite(v) and v >= 0.0):
            raise SimulationError(f"{flag} must be finite and ≥ 0, got {v}")
    if args.detection != "oracle":
        if names == ("table1",):
            raise SimulationError(
                "table1 has no failure, so --detection observer does not apply to it; "
                "valid experiments for it: fast_motion, comparison, all"
            )
        names = tuple(n for n in names if n != "table1")
    root = detection_folder(friction_folder(Path(args.out), level, damping), args.detection)
    # The figures compare every method: a run of some of them (--method) would redraw them with
    # those alone, over the figures of a full run, unless --figures asks for it.
    figures = args.method is None if args.figures is None else args.figures
    out = check_outputs(names, robots, methods, root, allow_dirty=args.allow_dirty, figures=figures)
    if args.method is not None and args.figures is None:
        print("figures not redrawn: --method was given (pass --figures to draw its methods)")
    for name in names:
        run_experiment(
            name,
            robots=robots,
            methods=methods,
            out_dir=out,
            figures=figures,
            backdrive_level=level,
            backdrive_damping=damping,
            detection=args.detection,
        )
    return 0


def _report(args: argparse.Namespace) -> int:
    from .experiments import DEFAULT_ROBOT
    from .methods import all_methods
    from .report import write_report

    robot = args.robot[0] if args.robot else DEFAULT_ROBOT
    path = write_report(robot, args.method or all_methods(), Path(args.out))
    print(f"report: {path}")
    return 0


def _bench(args: argparse.Namespace) -> int:
    from .bench import main as bench_main

    extra = ["--reuse-mpc"] if args.reuse_mpc else []
    return bench_main([args.name, "--out", str(Path(args.out) / "bench"), *extra])


def _render(args: argparse.Namespace) -> int:
    from ..atomic import check_output_dir
    from ..errors import UnknownNameError
    from ..model.robot import load_robot
    from ..sim import EpisodeResult, render_episode
    from .experiments import SCENARIOS, MissingLogError, result_path, run_experiment

    if args.experiment not in SCENARIOS:  # table1 logs are per anticipated joint, not per method
        raise UnknownNameError("experiment to render", args.experiment, SCENARIOS)
    robot_name = args.robot[0] if args.robot else "humanoid_arm"
    method = args.method[0] if args.method else "osf"
    out = Path(args.out)
    log = result_path(out, args.experiment, robot_name, method, "npz")
    if not log.exists():
        if not args.run:
            raise MissingLogError(
                f"no episode log {log} to render: run `ftc-opt run {args.experiment} --robot "
                f"{robot_name} --method {method} --out {out}` first, or pass --run to run it now"
            )
        run_experiment(args.experiment, [robot_name], [method], out, figures=False)
    res = EpisodeResult.load_log(log)
    dest = out / (args.video or result_path(Path(), args.experiment, robot_name, method, "mp4"))
    check_output_dir(dest.parent)
    render_episode(load_robot(robot_name), res, dest)
    print(f"video: {dest}")
    return 0


def _docs(args: argparse.Namespace) -> int:
    from .report import update_docs

    for path in update_docs(Path(args.docs), Path(args.out)):
        print(f"updated {path}")
    return 0


def _campaign(args: argparse.Namespace) -> int:
    from ..campaign.distribution import load_distribution
    from .campaign.engine import run_campaign
    from .campaign.summary import write_detection_summary, write_summary
    from .report import update_docs

    if args.action == "run":
        dist = load_distribution(args.campaign)
        if args.methods:
            dist = dataclasses.replace(dist, methods=tuple(args.methods.split(",")))
        suffix = "" if args.detection == "oracle" else f"_{args.detection}"
        out = Path(args.out) / "campaigns" / f"{dist.name}{suffix}"
        run_campaign(
            dist,
            out,
            engine=args.engine,
            workers=args.workers,
            address=args.address,
            detection=args.detection,
        )
        return 0
    try:  # a preset or TOML file: its distribution's name; else a campaign folder's name
        name = load_distribution(args.campaign).name
    except FtcError:
        name = args.campaign
    folder = Path(args.out) / "campaigns" / name
    summary = write_summary(folder)
    code = {k: summary.get(k) for k in ("commit", "dirty")}  # the tree before either file
    det = write_detection_summary(folder, Path(args.out), code)
    if det is not None:
        print(f"detection summary: {det}")
    for m, per in summary["methods"].items():
        for robot, e in per.items():
            lo, hi = e["ci95"]
            print(
                f"{robot:13s} {m:12s} survived {e['survived']:4d}/{e['n']:<4d} "
                f"{100 * e['rate']:5.1f} % (95 % CI {100 * lo:.1f}-{100 * hi:.1f})"
            )
    print(
        f"episodes {summary['episodes']}, crashed {summary['crashed']}, digest {summary['digest']}"
    )
    print(f"wrote {folder / 'summary.json'}")
    if args.docs:
        for path in update_docs(Path(args.docs), Path(args.out)):
            print(f"updated {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="ftc-opt", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--out", default="results", help="results folder (default: results)")
    sub = ap.add_subparsers(dest="command", required=True)

    def out_option(p: argparse.ArgumentParser) -> None:
        # after the subcommand too; SUPPRESS keeps the top-level value when not given here
        p.add_argument("--out", default=argparse.SUPPRESS, help="results folder (default: results)")

    def robot_method(p: argparse.ArgumentParser) -> None:
        p.add_argument("--robot", nargs="+", help="robot names (default: all shipped)")
        p.add_argument("--method", nargs="+", help="method names (default: all)")

    p = sub.add_parser("report", help="main job: comparison on the default robot + report")
    robot_method(p)
    out_option(p)
    p.set_defaults(func=_report)
    p = sub.add_parser("run", help="run one experiment (table1, fast_motion, comparison, all)")
    p.add_argument("experiment")
    robot_method(p)
    out_option(p)
    p.add_argument(
        "--figures",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="redraw the experiment's figures from the logs of this run's methods (default: "
        "only when every method runs, i.e. without --method)",
    )
    p.add_argument(
        "--backdrive",
        type=float,
        default=0.0,
        metavar="LEVEL",
        help="failed joint's Coulomb friction as a fraction of a harmonic drive's catalogue "
        "back-driving torque (default 0: frictionless); results under <out>/backdrive_LEVEL",
    )
    p.add_argument(
        "--backdrive-damping",
        type=float,
        default=0.0,
        metavar="D",
        help="failed joint's added viscous damping (N m s/rad, default 0)",
    )
    p.add_argument(
        "--detection",
        choices=["oracle", "observer"],
        default="oracle",
        help="oracle: the controller is told of the failure (the paper's setting); observer: it "
        "detects it (results under <out>/observer)",
    )
    p.add_argument(
        "--allow-dirty",
        action="store_true",
        help="overwrite result files git tracks even though the code has uncommitted changes",
    )
    p.set_defaults(func=_run)
    p = sub.add_parser("static-table", help="static GFS minimisation with the hand fixed")
    p.add_argument("--robot", nargs="+")
    out_option(p)
    p.set_defaults(func=_static_table)
    p = sub.add_parser("bench", help="benchmarks writing <out>/bench/<name>.json")
    p.add_argument("name", choices=["indices", "hqp", "solvers", "detection"])
    p.add_argument("--reuse-mpc", action="store_true", help="solvers: keep <out>/bench/mpc.json")
    out_option(p)
    p.set_defaults(func=_bench)
    p = sub.add_parser("render", help="render an episode to MP4 (headless, EGL)")
    p.add_argument("experiment", help="fast_motion or comparison")
    robot_method(p)
    out_option(p)
    p.add_argument(
        "--video",
        help="output .mp4 path, relative to --out (default <experiment>/<robot>/<method>.mp4)",
    )
    p.add_argument("--run", action="store_true", help="run the episode first if it has no log")
    p.set_defaults(func=_render)
    p = sub.add_parser("campaign", help="fault campaigns: run PRESET|FILE.toml, or summarise NAME")
    p.add_argument("action", choices=["run", "summary"])
    p.add_argument(
        "campaign", help="preset (smoke, tuning, standard) or TOML file; NAME to summarise"
    )
    p.add_argument("--engine", choices=["ray", "serial"], default="ray")
    p.add_argument(
        "--detection",
        choices=["oracle", "observer", "observer_torque"],
        default="oracle",
        help="oracle: controllers are told each failure; observer: they detect it "
        "(results in campaigns/NAME_observer); observer_torque: they detect it with joint "
        "torque sensors too (campaigns/NAME_observer_torque)",
    )
    p.add_argument("--methods", default=None, help="comma-separated subset of the methods")
    p.add_argument("--workers", type=int, default=None, help="Ray workers (default: all CPUs)")
    p.add_argument("--address", default=None, help="join the Ray cluster at this address")
    p.add_argument("--docs", default="docs", help="summary: docs folder to refresh ('' = none)")
    out_option(p)
    p.set_defaults(func=_campaign)
    p = sub.add_parser("docs", help="refresh the tables of docs/*.md from results/")
    p.add_argument("--docs", default="docs")
    out_option(p)
    p.set_defaults(func=_docs)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    np.set_printoptions(precision=4, suppress=True)
    try:
        return int(args.func(args))
    except FtcError as exc:
        print(f"ftc-opt: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
