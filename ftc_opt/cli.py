"""``ftc-opt``: run the experiments, the report, benchmarks and renders from the shell.

ftc-opt report                         # main job: comparison on the default robot, all methods
ftc-opt run comparison --robot panda --method osf_gfs hqp_gfs
ftc-opt run table1                     # every robot, every method
ftc-opt static-table                   # static GFS minimisation (hand fixed), q4 and q6
ftc-opt bench indices|hqp
ftc-opt render comparison --robot humanoid_arm --method osf --out swing.mp4
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from .errors import FtcError


def _static_table(args: argparse.Namespace) -> int:
    from .indices import GfsIndex
    from .posture import minimise_static_index
    from .robot import load_robot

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
    path = Path(args.out) / "static_table" / "static_table.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {path}")
    return 0


def _run(args: argparse.Namespace) -> int:
    from .experiments import EXPERIMENTS, ROBOTS, run_experiment
    from .methods import all_methods

    names = EXPERIMENTS if args.experiment == "all" else (args.experiment,)
    for name in names:
        run_experiment(
            name,
            robots=args.robot or ROBOTS,
            methods=args.method or all_methods(),
            out_dir=Path(args.out),
            figures=not args.no_figures,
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
    from .experiments import result_path, run_experiment
    from .robot import load_robot
    from .simulation import EpisodeResult, render_episode

    robot_name = args.robot[0] if args.robot else "humanoid_arm"
    method = args.method[0] if args.method else "osf"
    log = result_path(Path(args.out), args.experiment, robot_name, method, "npz")
    if not log.exists():
        run_experiment(args.experiment, [robot_name], [method], Path(args.out), figures=False)
    res = EpisodeResult.load_log(log)
    dest = Path(args.video or f"{args.experiment}_{robot_name}_{method}.mp4")
    render_episode(load_robot(robot_name), res, dest)
    print(f"video: {dest}")
    return 0


def _docs(args: argparse.Namespace) -> int:
    from .report import update_docs

    for path in update_docs(Path(args.docs), Path(args.out)):
        print(f"updated {path}")
    return 0


def _campaign(args: argparse.Namespace) -> int:
    from .campaign.distribution import load_distribution
    from .campaign.engine import run_campaign
    from .campaign.summary import write_summary
    from .report import update_docs

    if args.action == "run":
        dist = load_distribution(args.campaign)
        out = Path(args.out) / "campaigns" / dist.name
        run_campaign(dist, out, engine=args.engine, workers=args.workers, address=args.address)
        return 0
    name = Path(args.campaign).stem if args.campaign.endswith(".toml") else args.campaign
    folder = Path(args.out) / "campaigns" / name
    summary = write_summary(folder)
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

    def robot_method(p: argparse.ArgumentParser) -> None:
        p.add_argument("--robot", nargs="+", help="robot names (default: all shipped)")
        p.add_argument("--method", nargs="+", help="method names (default: all)")

    p = sub.add_parser("report", help="main job: comparison on the default robot + report")
    robot_method(p)
    p.set_defaults(func=_report)
    p = sub.add_parser("run", help="run one experiment (table1, fast_motion, comparison, all)")
    p.add_argument("experiment")
    robot_method(p)
    p.add_argument("--no-figures", action="store_true")
    p.set_defaults(func=_run)
    p = sub.add_parser("static-table", help="static GFS minimisation with the hand fixed")
    p.add_argument("--robot", nargs="+")
    p.set_defaults(func=_static_table)
    p = sub.add_parser("bench", help="benchmarks writing results/bench/<name>.json")
    p.add_argument("name", choices=["indices", "hqp", "solvers"])
    p.add_argument("--reuse-mpc", action="store_true", help="solvers: keep results/bench/mpc.json")
    p.set_defaults(func=_bench)
    p = sub.add_parser("render", help="render an episode to MP4 (headless, EGL)")
    p.add_argument("experiment")
    robot_method(p)
    p.add_argument("--video", help="output .mp4 path")
    p.set_defaults(func=_render)
    p = sub.add_parser("campaign", help="fault campaigns: run PRESET|FILE.toml, or summarise NAME")
    p.add_argument("action", choices=["run", "summary"])
    p.add_argument(
        "campaign", help="preset (smoke, tuning, standard) or TOML file; NAME to summarise"
    )
    p.add_argument("--engine", choices=["ray", "serial"], default="ray")
    p.add_argument("--workers", type=int, default=None, help="Ray workers (default: all CPUs)")
    p.add_argument("--address", default=None, help="join the Ray cluster at this address")
    p.add_argument("--docs", default="docs", help="summary: docs folder to refresh ('' = none)")
    p.set_defaults(func=_campaign)
    p = sub.add_parser("docs", help="refresh the tables of docs/*.md from results/")
    p.add_argument("--docs", default="docs")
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
