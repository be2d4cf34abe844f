"""Rerun committed campaign episodes on this host and compare their log digests and outcomes.

A campaign's episode records hold a SHA-256 of the logged trajectory (``log_sha256``), a function
of the scenario and the code on one host. This reruns the first ``--n`` episodes of ``--method``
per robot of a committed campaign folder (oracle detection: the campaign's own) and writes, per
episode, the committed and the new scenario id (the scenario is drawn again here, and a draw's
floating-point bits can depend on the host), digest and survival, with both hosts'
descriptions, so that a new machine can be checked against committed results before its runs
are mixed with them.

    python experiments/host_digests.py --campaign standard --method hqp_gfs --n 8 \
        --out results/campaigns/standard/host_digests_hqp_gfs.json

With ``--against FILE`` (an earlier output of this script, from another host) the new digests
and scenario ids are compared with that file's ``here`` too: with OpenBLAS's kernels pinned
(:mod:`ftc_opt._blas`) two hosts give the same bytes.

    python experiments/host_digests.py --campaign standard --method hqp_gfs --n 8 \
        --against results/campaigns/standard/host_digests_hqp_gfs.json \
        --out results/campaigns/standard/host_digests_hqp_gfs_pinned.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from ftc_opt import atomic
from ftc_opt.app.campaign.episode import campaign_robot, run_campaign_episode
from ftc_opt.app.campaign.summary import episode_lines
from ftc_opt.app.provenance import provenance
from ftc_opt.campaign.distribution import load_distribution
from ftc_opt.campaign.sampling import sample_scenario
from ftc_opt.machine import machine_description


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--campaign", default="standard", help="a folder of results/campaigns")
    ap.add_argument("--method", default="hqp_gfs")
    ap.add_argument("--n", type=int, default=4, help="episodes per robot")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--against", type=Path, help="an earlier output of this script")
    args = ap.parse_args(argv)
    other: dict[tuple[str, int], dict[str, Any]] = {}
    if args.against is not None:
        earlier = json.loads(args.against.read_text())
        if (earlier.get("campaign"), earlier.get("method")) != (args.campaign, args.method):
            raise SystemExit(
                f"{args.against} reran {earlier.get('campaign')}/{earlier.get('method')}, not "
                f"{args.campaign}/{args.method}"
            )
        other = {(r["robot"], int(r["index"])): r["here"] for r in earlier["episodes"]}
    folder = Path("results/campaigns") / args.campaign
    meta = json.loads((folder / "campaign.json").read_text())
    if meta.get("detection", "oracle") != "oracle":
        raise SystemExit(f"{args.campaign}: only oracle campaigns are rerun here")
    dist = load_distribution(meta["distribution"]["name"])
    run = json.loads((folder / f"run_{args.method}.json").read_text())
    lines = episode_lines(folder)
    rows: list[dict[str, Any]] = []
    for robot in dist.robots:
        mine = [x for x in lines if x["robot"] == robot and x["method"] == args.method]
        for old in sorted(mine, key=lambda x: int(x["index"]))[: args.n]:
            sc = sample_scenario(dist, campaign_robot(robot), int(old["index"]))
            new = run_campaign_episode(sc, args.method)["outcome"]
            rows.append(
                {
                    "robot": robot,
                    "index": int(old["index"]),
                    "committed": {
                        "scenario_id": old["scenario_id"],
                        "log_sha256": old["log_sha256"],
                        "survived": old["survived"],
                    },
                    "here": {
                        "scenario_id": sc.id,
                        "log_sha256": new["log_sha256"],
                        "survived": new["survived"],
                    },
                }
            )
            if (robot, int(old["index"])) in other:
                rows[-1]["against"] = other[(robot, int(old["index"]))]
            print(rows[-1], flush=True)
    out = {
        "campaign": args.campaign,
        "method": args.method,
        "committed_host": run.get("machine"),
        "committed_commit": run.get("commit"),
        "host": machine_description(),
        "same_scenario": sum(
            r["committed"]["scenario_id"] == r["here"]["scenario_id"] for r in rows
        ),
        "same_digest": sum(r["committed"]["log_sha256"] == r["here"]["log_sha256"] for r in rows),
        "same_survival": sum(r["committed"]["survived"] == r["here"]["survived"] for r in rows),
        "episodes": rows,
        **provenance(),
    }
    if args.against is not None:
        both = [r for r in rows if "against" in r]
        out["against"] = {
            "file": str(args.against),
            "host": earlier.get("host"),
            "commit": earlier.get("commit"),
            "compared": len(both),
            "same_scenario": sum(
                r["against"]["scenario_id"] == r["here"]["scenario_id"] for r in both
            ),
            "same_digest": sum(r["against"]["log_sha256"] == r["here"]["log_sha256"] for r in both),
        }
    atomic.write_json(args.out, out)
    print(
        f"wrote {args.out}: {out['same_scenario']}/{len(rows)} scenarios and "
        f"{out['same_digest']}/{len(rows)} digests equal"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
