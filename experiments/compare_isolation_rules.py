"""Judge changes to the isolator's rules on `tuning` only: each variant against the code before.

Each variant is the `tuning` campaign (seed 1, never `standard`) run with the observer or with
torque sensors at the commit that holds the variant's code,

    ftc-opt --out DIR campaign run tuning --detection observer --methods hqp_gfs,mpc_gfs
    ftc-opt --out DIR campaign summary tuning_observer

and this script reads each campaign folder's committed ``episodes.jsonl`` (the detection figures
are rebuilt from its lines: :func:`~ftc_opt.app.campaign.detection.record_from_line`).

The rule: a variant is adopted when, against the baseline (the first folder), it has no more
false alarms and no more detections of a healthy joint during another's failure, no (robot,
mode) with fewer failures isolated (right joint, right mode, at the end of the failure's window),
and no (method, robot) with fewer episodes survived. The same rule chose ``unheld_ticks``
(``experiments/tune_isolation_torque.py``).

    python experiments/compare_isolation_rules.py --out FILE BASELINE=DIR VARIANT=DIR ...

Writes FILE with, per variant, those counts, the episodes' commits and the verdict.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path
from typing import Any

from ftc_opt import atomic
from ftc_opt.app.campaign.detection import failure_events, false_alarms, record_from_line
from ftc_opt.app.provenance import provenance


def figures(folder: Path) -> dict[str, Any]:
    """Counts of one campaign folder: isolated failures per robot and mode (all, observable),
    false alarms, wrong-joint detections, survived episodes per method and robot."""
    lines = [json.loads(x) for x in (folder / "episodes.jsonl").read_text().splitlines()]
    isolated: Counter[str] = Counter()
    observable: Counter[str] = Counter()
    failures: Counter[str] = Counter()
    survived: Counter[str] = Counter()
    n_false = n_wrong = 0
    for line in lines:
        rec = record_from_line(line)
        for ev in failure_events(rec):
            key = f"{ev['robot']}/{ev['mode']}"
            failures[key] += 1
            isolated[key] += ev["isolated"]
            observable[key] += ev["isolated"] and ev["observable"]
        f, w, _ = false_alarms(rec)
        n_false += f
        n_wrong += w
        survived[f"{line['method']}/{line['robot']}"] += bool(line["survived"])
    return {
        "episodes": len(lines),
        "episode_commits": sorted({str(x["commit"]) for x in lines}),
        "failures": dict(sorted(failures.items())),
        "isolated": dict(sorted(isolated.items())),
        "isolated_observable": dict(sorted(observable.items())),
        "false_alarms": n_false,
        "wrong_joint": n_wrong,
        "survived": dict(sorted(survived.items())),
    }


def verdict(variant: dict[str, Any], base: dict[str, Any]) -> list[str]:
    """What the variant loses against the baseline (the rule of the module docstring); empty:
    adopted."""
    losses = []
    for key in ("false_alarms", "wrong_joint"):
        if variant[key] > base[key]:
            losses.append(f"{key} {base[key]} -> {variant[key]}")
    for group in ("isolated", "survived"):
        for k, v in base[group].items():
            if variant[group].get(k, 0) < v:
                losses.append(f"{group} {k} {v} -> {variant[group].get(k, 0)}")
    return losses


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("folders", nargs="+", help="NAME=DIR, the baseline first")
    args = ap.parse_args()
    named = [f.split("=", 1) for f in args.folders]
    if any(len(x) != 2 for x in named):
        ap.error(f"folders are NAME=DIR, got {args.folders}")
    results = {name: figures(Path(d)) for name, d in named}
    base_name = named[0][0]
    for name, res in results.items():
        if name != base_name:
            losses = verdict(res, results[base_name])
            res["losses"] = losses
            res["adopted"] = not losses
    atomic.write_json(
        args.out,
        {
            "rule": (
                "against the baseline: no more false alarms or wrong-joint detections, no "
                "(robot, mode) with fewer isolated, no (method, robot) with fewer survived"
            ),
            "baseline": base_name,
            "variants": results,
            **provenance(),
        },
    )


if __name__ == "__main__":
    main()
