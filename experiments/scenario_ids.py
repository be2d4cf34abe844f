"""Compare the scenario ids of two campaign folders drawn from the same distribution.

A scenario's id hashes its content (``Scenario.id``), so two folders of the same distribution
should list the same ids. Folders written on different hosts may not: a draw's floating-point
bits (the directions of its motion, from norms and forward kinematics) can depend on the CPU.
This writes how many ids differ and the motion families and start postures of those scenarios
(from the second folder's episode records).

    python experiments/scenario_ids.py results/campaigns/standard \\
        results/campaigns/standard_observer_torque \\
        --out results/campaigns/standard_observer_torque/scenario_ids.json

With ``--draw`` the distribution is also drawn here, and the file says how many of the drawn
ids equal each folder's (``drawn_here``): which host's draws this one reproduces.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path
from typing import Any

from ftc_opt import atomic
from ftc_opt.app.provenance import provenance


def _meta(folder: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """A folder's campaign.json and run.json."""
    return (
        json.loads((folder / "campaign.json").read_text()),
        json.loads((folder / "run.json").read_text()),
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("first", type=Path)
    ap.add_argument("second", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--draw", action="store_true", help="draw the scenarios here too")
    args = ap.parse_args(argv)
    (a, run_a), (b, run_b) = _meta(args.first), _meta(args.second)

    def drawn(meta: dict[str, Any]) -> dict[str, Any]:  # the methods run draw nothing
        return {k: v for k, v in meta["distribution"].items() if k != "methods"}

    if drawn(a) != drawn(b):
        raise SystemExit("the folders were drawn from different distributions")
    if len(a["scenarios"]) != len(b["scenarios"]):
        raise SystemExit("the folders hold different numbers of scenarios")
    differ = {y for x, y in zip(a["scenarios"], b["scenarios"], strict=True) if x != y}
    seen: set[str] = set()
    families: Counter[str] = Counter()
    for line in (args.second / "episodes.jsonl").read_text().splitlines():
        ep = json.loads(line)
        sid = ep["scenario_id"]
        if sid in seen:
            continue
        seen.add(sid)
        families[f"{ep['motion']}/{ep['start']}/{'differs' if sid in differ else 'same'}"] += 1
    out = {
        "first": {"folder": str(args.first), "machine": run_a.get("machine")},
        "second": {"folder": str(args.second), "machine": run_b.get("machine")},
        "scenarios": len(a["scenarios"]),
        "ids_differ": len(differ),
        "by_motion_start": dict(sorted(families.items())),
        **provenance(),
    }
    if args.draw:
        from ftc_opt.campaign.distribution import load_distribution
        from ftc_opt.campaign.sampling import sample_scenarios
        from ftc_opt.machine import machine_description

        dist = load_distribution(a["distribution"]["name"])
        if drawn({"distribution": dist.to_dict()}) != drawn(a):
            raise SystemExit("the folders' distribution is not the preset of that name now")
        here = [s.id for s in sample_scenarios(dist)]
        out["drawn_here"] = {
            "machine": machine_description(),
            "same_as_first": sum(x == y for x, y in zip(here, a["scenarios"], strict=True)),
            "same_as_second": sum(x == y for x, y in zip(here, b["scenarios"], strict=True)),
        }
    atomic.write_json(args.out, out)
    print(f"wrote {args.out}: {len(differ)} of {len(a['scenarios'])} scenario ids differ")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
