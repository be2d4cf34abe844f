"""How fast the joint that fails was moving: a replay of every halted episode of a campaign.

For one method of a committed campaign (``results/campaigns/<name>/episodes``), this script
replays each halted episode with the code of the current checkout (same scenario, plant, sensor
and oracle detection as the campaign) and records the first failing joint's largest speed before
the failure, its speed at the failure instant, and the largest speed of any joint before the
failure. A free-swinging joint keeps the velocity it fails with and can then be braked only
through the inertial coupling, so these speeds tell whether a halt was prepared before the
failure (docs/hqp.md). The replayed outcome is checked against the episode file.

    python experiments/halt_speeds.py [--campaign standard] [--method hqp_gfs]
        [--results results] [--out results/campaigns/<campaign>/halt_speeds_<method>.json]
"""

from __future__ import annotations

import ftc_opt  # noqa: F401  # isort: skip  (first: it pins OpenBLAS's kernels, ftc_opt._blas)
import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from ftc_opt import atomic
from ftc_opt.app.campaign.episode import ScenarioRun, campaign_robot
from ftc_opt.app.methods import make_controller
from ftc_opt.app.provenance import provenance
from ftc_opt.campaign.distribution import load_distribution
from ftc_opt.campaign.sampling import sample_scenario
from ftc_opt.machine import machine_description


def replay(campaign: str, record: dict[str, Any], method: str) -> dict[str, Any]:
    """One halted episode, replayed: the speeds of the module docstring."""
    robot = campaign_robot(record["robot"])
    sc = sample_scenario(load_distribution(campaign), robot, int(record["index"]))
    if sc.id != record["scenario_id"]:
        raise SystemExit(
            f"scenario {record['scenario_id']} is not index {record['index']} of {campaign}"
        )
    if record.get("detection", "oracle") != "oracle" or record["method"] != method:
        raise SystemExit(
            f"{record['scenario_id']}: an oracle {method} episode is replayed, the file holds "
            f"{record['method']} with detection {record.get('detection')!r}"
        )
    setup = ScenarioRun.of(robot, sc)
    res = setup.run(make_controller(robot, method, list(sc.anticipated)), None, setup.sensor)
    first = sc.primary
    j = robot.joint_index(first.joint)
    k = int(np.searchsorted(res.t, first.t_fail))
    reached = k < res.n_ticks  # False: halted before the failure
    return {
        "scenario_id": sc.id,
        "robot": sc.robot,
        "index": sc.index,
        "joint": first.joint,
        "mode": first.mode,
        "t_fail": first.t_fail,
        "n_failures": len(sc.failures),
        "halt": res.halt,
        "same_as_episode_file": res.halt == record["outcome"]["halt"],
        "joint_max_speed_before": float(np.abs(res.qd[:k, j]).max()) if k else 0.0,
        "joint_speed_at_failure": float(abs(res.qd[k, j])) if reached else None,
        "any_joint_max_speed_before": float(np.abs(res.qd[:k]).max()) if k else 0.0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--campaign", default="standard")
    ap.add_argument("--method", default="hqp_gfs")
    ap.add_argument("--results", type=Path, default=Path("results"))
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    folder = args.results / "campaigns" / args.campaign
    out = args.out or folder / f"halt_speeds_{args.method}.json"
    records = [
        json.loads(p.read_text())
        for p in sorted((folder / "episodes").glob(f"*.{args.method}.json"))
    ]
    halted = [r for r in records if not r["outcome"]["survived"]]
    commits = sorted({(r.get("provenance") or {}).get("commit") or "?" for r in halted})
    rows = []
    for r in sorted(halted, key=lambda r: (r["robot"], r["index"])):
        rows.append(replay(args.campaign, r, args.method))
        print(rows[-1], flush=True)
    summary: dict[str, Any] = {}
    for robot in sorted({r["robot"] for r in rows}):
        mine = [r for r in rows if r["robot"] == robot]
        summary[robot] = {
            "halts": len(mine),
            "joint_faster_than_1_5_before": sum(r["joint_max_speed_before"] > 1.5 for r in mine),
            "joint_faster_than_3_at_failure": sum(
                (r["joint_speed_at_failure"] or 0.0) > 3.0 for r in mine
            ),
            "joint_max_speed_before_median": float(
                np.median([r["joint_max_speed_before"] for r in mine])
            ),
        }
    atomic.write_json(
        out,
        {
            "campaign": args.campaign,
            "method": args.method,
            "episode_commits": commits,
            "summary": summary,
            "halts": rows,
            "machine": machine_description(),
            **provenance(),
        },
    )
    print(out, json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
