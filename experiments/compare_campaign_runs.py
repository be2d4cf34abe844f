"""Two runs of one campaign, episode by episode: are they the same bytes?

A campaign folder's ``episodes.jsonl`` (written by ``ftc-opt campaign summary``) holds, per
episode, the scenario id and a SHA-256 of the logged trajectory (``log_sha256``); its
``summary.json`` holds the campaign digest over all of them. This compares a committed folder
with a rerun (another host, or code whose change should not move a bit) and writes, with both
runs' machines and commits, how many episodes have the same scenario and the same log digest,
whether the campaign digests are equal, and every episode that differs.

    ftc-opt --out /tmp/rerun campaign run tuning --detection observer_torque \\
        --methods hqp_gfs,mpc_gfs --workers 2 --docs ''
    ftc-opt --out /tmp/rerun campaign summary tuning_observer_torque --docs ''
    python experiments/compare_campaign_runs.py \\
        --committed results/campaigns/tuning_observer_torque \\
        --rerun /tmp/rerun/campaigns/tuning_observer_torque --out FILE

With ``--methods`` only those methods' episodes are compared (a rerun of some of the committed
campaign's methods); the campaign digests, which cover every episode, are then not compared.
"""

from __future__ import annotations

import ftc_opt  # noqa: F401  # isort: skip  (first: it pins OpenBLAS's kernels, ftc_opt._blas)
import argparse
import json
from pathlib import Path
from typing import Any

from ftc_opt import atomic
from ftc_opt.app.campaign.summary import episode_lines
from ftc_opt.app.provenance import provenance
from ftc_opt.errors import FtcError


class RunComparisonError(FtcError):
    """The two folders cannot be compared (missing files, duplicate or unmatched episodes)."""


def episodes(folder: Path) -> dict[tuple[str, str, int], dict[str, Any]]:
    """The folder's episode records by (method, robot, index); duplicates are refused."""
    path = folder / "episodes.jsonl"
    if not path.exists():
        raise RunComparisonError(f"{path} missing: run `ftc-opt campaign summary` on the folder")
    out: dict[tuple[str, str, int], dict[str, Any]] = {}
    for rec in episode_lines(folder):
        key = (rec["method"], rec["robot"], int(rec["index"]))
        if key in out:
            raise RunComparisonError(f"{path} holds episode {key} twice")
        out[key] = rec
    return out


def compare(committed: Path, rerun: Path, methods: list[str] | None = None) -> dict[str, Any]:
    a, b = episodes(committed), episodes(rerun)
    if methods is not None:
        a = {key: rec for key, rec in a.items() if key[0] in methods}
        b = {key: rec for key, rec in b.items() if key[0] in methods}
        missing = sorted(set(methods) - {key[0] for key in a})
        if missing:
            raise RunComparisonError(f"{committed} holds no episode of the methods {missing}")
    if set(a) != set(b):
        only = sorted(set(a) ^ set(b))[:5]
        raise RunComparisonError(f"the runs hold different episodes, e.g. {only}")
    differ = []
    same_scenario = same_log = 0
    for key in sorted(a):
        x, y = a[key], b[key]
        s, d = x["scenario_id"] == y["scenario_id"], x["log_sha256"] == y["log_sha256"]
        same_scenario += s
        same_log += d
        if not (s and d):
            differ.append(
                {
                    "method": key[0],
                    "robot": key[1],
                    "index": key[2],
                    "committed": {k: x[k] for k in ("scenario_id", "log_sha256", "survived")},
                    "rerun": {k: y[k] for k in ("scenario_id", "log_sha256", "survived")},
                }
            )
    runs = {}
    for name, folder, recs in (("committed", committed, a), ("rerun", rerun, b)):
        summary = json.loads((folder / "summary.json").read_text())
        run_file = folder / "run.json"
        run = json.loads(run_file.read_text()) if run_file.exists() else {}
        runs[name] = {
            "folder": str(folder),
            "machine": run.get("machine"),
            "episode_commits": sorted({r["commit"] for r in recs.values()}),
            "digest": summary["digest"],
        }
    return {
        "runs": runs,
        "methods": sorted({key[0] for key in a}),
        "episodes": len(a),
        "same_scenario": same_scenario,
        "same_log_digest": same_log,
        "same_campaign_digest": (
            None if methods is not None else runs["committed"]["digest"] == runs["rerun"]["digest"]
        ),
        "differing": differ,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--committed", type=Path, required=True)
    ap.add_argument("--rerun", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--methods", nargs="+", help="compare only these methods' episodes")
    args = ap.parse_args()
    data = compare(args.committed, args.rerun, args.methods)
    atomic.write_json(args.out, {**data, **provenance()})
    digest = {None: "not compared", True: "equal", False: "differs"}[data["same_campaign_digest"]]
    print(
        f"{data['same_log_digest']}/{data['episodes']} log digests and "
        f"{data['same_scenario']}/{data['episodes']} scenarios equal, campaign digest "
        f"{digest}; wrote {args.out}"
    )


if __name__ == "__main__":
    main()
