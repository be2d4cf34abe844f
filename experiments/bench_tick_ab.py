"""The HQP tick of two source trees, measured alternately in one run: a speed-up as a ratio.

Timings of one tree taken on different runs of this host differ by up to 2.7x (docs/timing.md),
so a change's effect on the tick is measured here against the tree before it, in the same run:
each round runs the tick loop of ``ftc-opt bench hqp`` (the generic ``HierarchicalQP`` preset
or, with ``--controller compiled``, ``CompiledGfsHqp``, with proxsuite, a smooth path of states,
full actuation) once per tree in a fresh interpreter, alternating the order, and records the
median and the p99 of the tick's thread CPU time (µs; the wall time would also hold what the
host gave other processes) and a SHA-256 of every tick's torques, so that a speed-up that
should leave the commands alone is seen to. The file gives per robot and tree the rounds'
medians and p99s, the median of each over the rounds, their ratios (after / before) and the
command digests.

    git worktree add --detach /tmp/before <commit>
    python experiments/bench_tick_ab.py --before /tmp/before --after . \\
        [--rounds 5] [--controller generic|compiled] [--out results/bench/hqp_tick_ab.json]
"""

from __future__ import annotations

import ftc_opt  # noqa: F401  # isort: skip  (first: it pins OpenBLAS's kernels, ftc_opt._blas)
import argparse
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ftc_opt import atomic
from ftc_opt.app.provenance import provenance
from ftc_opt.machine import machine_description

TICK_LOOP = """
import hashlib, json, sys, time
import numpy as np
from ftc_opt.app.bench import _path_states
from ftc_opt.control.hqp import HqpSettings, gfs_hqp
from ftc_opt.indices import GfsIndex
from ftc_opt.model.robot import load_robot
from ftc_opt.model.selection import JointSelection
from ftc_opt.model.state import RobotState
from ftc_opt.trajectories import Regulation

robot = load_robot(sys.argv[1])
st = RobotState(robot)
make = gfs_hqp
if sys.argv[3] == "compiled":  # only trees since 0858f97 have it
    from ftc_opt.control.hqp import CompiledGfsHqp as make
ctrl = make(robot, [1], HqpSettings(), gfs_index=GfsIndex(robot, [1]))
ctrl.reset(robot.home)
full = JointSelection.full(robot.nq)
ref = Regulation(st.update(robot.home, np.zeros(robot.nq)).x + 0.005)(0.0)
states = _path_states(robot.nq, robot.home, int(sys.argv[2]))
us, digest = [], hashlib.sha256()
for i, (q, qd) in enumerate(states):
    c0 = time.thread_time_ns()
    st.update(q, qd)
    tau = ctrl.compute(st, ref, full, 0.0)
    c1 = time.thread_time_ns()
    digest.update(tau.tobytes())
    if i >= 200:
        us.append((c1 - c0) / 1e3)
print(json.dumps({"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)),
                  "tau_sha256": digest.hexdigest()}))
"""


def _tree_commit(tree: Path) -> dict[str, Any]:
    def git(*args: str) -> str:
        return subprocess.run(
            ["git", "-C", str(tree), *args], capture_output=True, text=True, check=True
        ).stdout.strip()

    return {"commit": git("rev-parse", "--short", "HEAD"), "dirty": bool(git("status", "-s"))}


def _run(tree: Path, robot: str, n: int, controller: str) -> dict[str, Any]:
    env = {**os.environ, "PYTHONPATH": str(tree.resolve())}
    out = subprocess.run(
        [sys.executable, "-c", TICK_LOOP, robot, str(n), controller],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--before", type=Path, required=True)
    ap.add_argument("--after", type=Path, default=Path("."))
    ap.add_argument("--robot", nargs="+", default=["panda", "humanoid_arm"])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--controller", choices=["generic", "compiled"], default="generic")
    ap.add_argument("--n", type=int, default=2200, help="ticks per run (the first 200 dropped)")
    ap.add_argument("--out", type=Path, default=Path("results/bench/hqp_tick_ab.json"))
    args = ap.parse_args()
    trees = {"before": args.before, "after": args.after}
    result: dict[str, Any] = {
        "trees": {k: _tree_commit(v) for k, v in trees.items()},
        "rounds": args.rounds,
        "ticks_per_run": args.n - 200,
        "controller": args.controller,
        "clock": "thread CPU time of RobotState.update + the controller's compute",
    }
    for robot in args.robot:
        rounds: dict[str, list[float]] = {"before": [], "after": []}
        p99: dict[str, list[float]] = {"before": [], "after": []}
        digests: dict[str, set[str]] = {"before": set(), "after": set()}
        for i in range(args.rounds):
            order = ("before", "after") if i % 2 == 0 else ("after", "before")
            for key in order:
                run = _run(trees[key], robot, args.n, args.controller)
                rounds[key].append(run["median_us"])
                p99[key].append(run["p99_us"])
                digests[key].add(run["tau_sha256"])
            print(robot, i, {k: v[-1] for k, v in rounds.items()}, flush=True)
        med = {k: float(np.median(v)) for k, v in rounds.items()}
        med99 = {k: float(np.median(v)) for k, v in p99.items()}
        result[robot] = {
            "rounds_median_us": rounds,
            "median_us": med,
            "ratio_after_before": med["after"] / med["before"],
            "rounds_p99_us": p99,
            "p99_us": med99,
            "p99_ratio_after_before": med99["after"] / med99["before"],
            "tau_sha256": {k: sorted(v) for k, v in digests.items()},
            "same_commands": digests["before"] == digests["after"] and len(digests["after"]) == 1,
        }
    result["machine"] = machine_description()
    atomic.write_json(args.out, {**result, **provenance()})


if __name__ == "__main__":
    main()
