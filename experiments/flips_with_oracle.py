"""The episodes two observer campaigns disagree on, rerun with the oracle.

When an isolator variant survives an episode its baseline loses, or the other way round, the
oracle (the failure announced at once, to the right joint and mode) tells whether finding the
failure sooner is what the episode needed. For every (robot, index, method) whose survival
differs between the two folders' ``episodes.jsonl``, this reruns the scenario with
``detection="oracle"`` at the current code and writes, per episode, both observer outcomes, the
first detection of each, and the oracle's outcome.

    python experiments/flips_with_oracle.py --campaign experiments/tuning_wide.toml \
        --out results/tuning/isolation_wide/active_probe_flips.json \
        results/tuning/isolation_wide/kept_epyc_observer \
        results/tuning/isolation_wide/active_probe_observer
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from ftc_opt import atomic
from ftc_opt.app.campaign.episode import campaign_robot, run_campaign_episode
from ftc_opt.app.provenance import provenance
from ftc_opt.campaign.distribution import load_distribution
from ftc_opt.campaign.sampling import sample_scenario


def _episodes(folder: Path) -> dict[tuple[str, int, str], dict[str, Any]]:
    lines = (folder / "episodes.jsonl").read_text().splitlines()
    return {(x["robot"], int(x["index"]), x["method"]): x for x in map(json.loads, lines)}


def _first_detection(line: dict[str, Any]) -> dict[str, Any] | None:
    dets = line.get("detection") or []
    return {k: dets[0][k] for k in ("t", "joint", "mode")} if dets else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--campaign", required=True, help="the campaigns' distribution")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("baseline", type=Path)
    ap.add_argument("variant", type=Path)
    args = ap.parse_args(argv)
    dist = load_distribution(args.campaign)
    base, var = _episodes(args.baseline), _episodes(args.variant)
    rows = []
    for key in sorted(set(base) & set(var)):
        b, v = base[key], var[key]
        if bool(b["survived"]) == bool(v["survived"]):
            continue
        robot, index, method = key
        rec = run_campaign_episode(sample_scenario(dist, campaign_robot(robot), index), method)
        rows.append(
            {
                "robot": robot,
                "index": index,
                "method": method,
                "failures": [{k: f[k] for k in ("joint", "t_fail", "mode")} for f in b["failures"]],
                "baseline": {"survived": bool(b["survived"]), "first": _first_detection(b)},
                "variant": {"survived": bool(v["survived"]), "first": _first_detection(v)},
                "oracle": {
                    "survived": bool(rec["outcome"]["survived"]),
                    "halt": rec["outcome"]["halt"],
                },
            }
        )
        print(key, rows[-1]["oracle"], flush=True)
    survived_by = {
        "variant_only": sum(r["variant"]["survived"] for r in rows),
        "baseline_only": sum(r["baseline"]["survived"] for r in rows),
    }
    lost_with_oracle = {
        side: sum(r[side]["survived"] and not r["oracle"]["survived"] for r in rows)
        for side in ("baseline", "variant")
    }
    undetected_by_winner = {
        side: sum(r[side]["survived"] and r[side]["first"] is None for r in rows)
        for side in ("baseline", "variant")
    }
    out = {
        "baseline": str(args.baseline),
        "variant": str(args.variant),
        "flips": len(rows),
        "survived_by": survived_by,
        "survived_by_side_but_lost_with_oracle": lost_with_oracle,
        "survived_by_side_without_any_detection": undetected_by_winner,
        "episodes": rows,
        **provenance(),
    }
    atomic.write_json(args.out, out)
    print(f"wrote {args.out}: {len(rows)} flips, {lost_with_oracle}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
