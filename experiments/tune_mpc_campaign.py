"""Choose the `mpc_gfs` horizon on the `tuning` campaign (its own seed), never on `standard`.

Each candidate (horizon N steps of Δt s, with the rest of
:class:`~ftc_opt.mpc.MpcController`'s defaults) runs the first ``--n`` scenarios of the `tuning`
preset per robot (the same scenarios for every candidate); the rule: the candidate with the most
survived episodes over both robots wins, ties broken by fewer `tracking_error` halts, then by the
order below (cheapest first). The winner becomes the default of ``MpcController`` and is judged
on `standard` (docs/campaigns.md).

    python experiments/tune_mpc_campaign.py [--n 40] [--robot humanoid_arm panda]
        [--candidate NAME ...] [--out results/tuning/mpc_campaign]

Writes ``<out>/<robot>.json`` (one process per robot may run at once) with, per candidate, the
survived count, halts by (cause, failure mode) and the median and slowest MPC tick, and
``<out>/chosen.json`` with the rule applied to every robot file present.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from ftc_opt import atomic
from ftc_opt.app.campaign.episode import build_schedule, build_trajectory, campaign_robot
from ftc_opt.app.methods import gains_for, symbolic_dynamics
from ftc_opt.app.provenance import provenance
from ftc_opt.campaign.distribution import PRESETS
from ftc_opt.campaign.plant import JointSensor, build_plant
from ftc_opt.campaign.sampling import sample_scenario
from ftc_opt.indices import GfsIndex
from ftc_opt.machine import machine_description
from ftc_opt.mpc import MpcController
from ftc_opt.simulation import hand_position, run_episode

CANDIDATES: dict[str, dict[str, Any]] = {
    "N10_dt0.05": {"N": 10, "dt": 0.05},  # 0.5 s, the default before this choice
    "N10_dt0.1": {"N": 10, "dt": 0.1},  # 1 s at the same cost per solve
    "N20_dt0.05": {"N": 20, "dt": 0.05},  # 1 s, finer (about twice the cost per solve)
}


def run_candidate(name: str, robot_name: str, n: int) -> dict[str, Any]:
    robot = campaign_robot(robot_name)
    dyn = symbolic_dynamics(robot)
    g = gains_for(robot)
    survived = 0
    halts: Counter[str] = Counter()
    ticks: list[np.ndarray] = []
    for i in range(n):
        sc = sample_scenario(PRESETS["tuning"], robot, i)
        q0 = np.array(sc.q0)
        index = GfsIndex(robot, list(sc.anticipated), dynamics=dyn)
        ctrl = MpcController(
            robot,
            list(sc.anticipated),
            gains=g.task,
            hqp_settings=g.hqp,
            gfs_index=index,
            dynamics=dyn,
            **CANDIDATES[name],
        )
        trajectory = build_trajectory(sc.motion, hand_position(robot, q0))
        ctrl.set_trajectory(trajectory)
        res = run_episode(
            robot,
            ctrl,
            trajectory,
            build_schedule(robot, sc),
            sc.duration,
            q0=q0,
            gfs_index=index,
            plant=build_plant(robot, sc.plant),
            sensor=None if sc.sensor.exact else JointSensor(sc.sensor),
            progress=False,
        )
        survived += res.completed
        if res.halt is not None:
            halts[f"{res.halt['cause']}/{sc.primary.mode}"] += 1
        if res.n_ticks:
            ticks.append(res.tick_us)
    all_ticks = np.concatenate(ticks) if ticks else np.zeros(1)
    return {
        "n": n,
        "survived": survived,
        "halts": dict(sorted(halts.items())),
        "median_tick_us": float(np.median(all_ticks)),
        "max_tick_us": float(all_ticks.max()),
    }


def choose(data: dict[str, Any], robots: list[str]) -> str | None:
    """The rule of the module docstring, over candidates run on every robot."""
    order = list(CANDIDATES)
    full = [c for c in order if all(r in data.get(c, {}) for r in robots)]
    if not full:
        return None

    def key(c: str) -> tuple[int, int, int]:
        surv = sum(data[c][r]["survived"] for r in robots)
        track = sum(
            v for r in robots for k, v in data[c][r]["halts"].items() if k.startswith("tracking")
        )
        return (-surv, track, order.index(c))

    return min(full, key=key)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=40)
    ap.add_argument("--robot", nargs="+", default=["humanoid_arm", "panda"])
    ap.add_argument("--candidate", nargs="+", default=list(CANDIDATES), choices=list(CANDIDATES))
    ap.add_argument("--out", type=Path, default=Path("results/tuning/mpc_campaign"))
    args = ap.parse_args()
    atomic.check_output_dir(args.out)
    for robot in args.robot:
        path = args.out / f"{robot}.json"
        for cand in args.candidate:
            entry = run_candidate(cand, robot, args.n)
            print(cand, robot, entry, flush=True)
            old = json.loads(path.read_text()) if path.exists() else {}
            data = old.get("candidates", {})
            data[cand] = entry
            atomic.write_json(
                path,
                {
                    "preset": "tuning",
                    "robot": robot,
                    "settings": {c: CANDIDATES[c] for c in data},
                    "candidates": data,
                    "machine": machine_description(),
                    **provenance(),
                },
            )
    per_robot = {
        p.stem: json.loads(p.read_text())["candidates"]
        for p in sorted(args.out.glob("*.json"))
        if p.stem != "chosen"
    }
    merged: dict[str, Any] = {}
    for robot, cands in per_robot.items():
        for cand, entry in cands.items():
            merged.setdefault(cand, {})[robot] = entry
    atomic.write_json(
        args.out / "chosen.json",
        {
            "rule": "most survived over every robot; then fewest tracking_error halts; then order",
            "robots": sorted(per_robot),
            "chosen": choose(merged, sorted(per_robot)),
            "survived": {c: {r: e["survived"] for r, e in v.items()} for c, v in merged.items()},
            **provenance(),
        },
    )


if __name__ == "__main__":
    main()
