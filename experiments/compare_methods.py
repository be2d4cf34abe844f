"""Two methods of one campaign run, scenario by scenario: do they end the same way?

For methods meant to be the same controller computed two ways (``hqp_gfs_generic`` and
``hqp_gfs``: the generic and the compiled assembly of one preset; before the switch of the
default, ``hqp_gfs`` and ``hqp_gfs_compiled``), the bits differ (their rounding differs), so
the question is whether the outcomes do. Per robot this writes how
many scenarios each survived, on how many both end alike (both survive, or both halt for the same
reason), every scenario where they do not, the largest difference of the failure phase's RMS and
maximum hand error over the scenarios both survived and of the halt time over those both lost,
and the median over episodes of each method's median tick (the campaign's ``tick_us``; the two
methods' episodes interleave in one run, so the ratio of those medians compares them on the same
host and load).

    ftc-opt --out /tmp/parity campaign run tuning --methods hqp_gfs_generic,hqp_gfs \\
        --workers 1 --docs ''
    ftc-opt --out /tmp/parity campaign summary tuning --docs ''
    python experiments/compare_methods.py --folder /tmp/parity/campaigns/tuning \\
        --methods hqp_gfs_generic,hqp_gfs --out FILE
"""

from __future__ import annotations

import ftc_opt  # noqa: F401  # isort: skip  (first: it pins OpenBLAS's kernels, ftc_opt._blas)
import argparse
import json
import statistics
from pathlib import Path
from typing import Any

from ftc_opt import atomic
from ftc_opt.app.campaign.summary import episode_lines
from ftc_opt.app.provenance import provenance
from ftc_opt.errors import FtcError


class MethodComparisonError(FtcError):
    """The folder cannot be compared (a method missing, scenarios that do not pair)."""


def _by_scenario(recs: list[dict[str, Any]], method: str) -> dict[tuple[str, str], dict[str, Any]]:
    out: dict[tuple[str, str], dict[str, Any]] = {}
    for rec in recs:
        if rec["method"] == method:
            key = (rec["robot"], rec["scenario_id"])
            if key in out:
                raise MethodComparisonError(f"{method} ran scenario {key} twice")
            out[key] = rec
    if not out:
        have = sorted({r["method"] for r in recs})
        raise MethodComparisonError(f"no episode of method {method!r}; the folder has {have}")
    return out


def _ending(rec: dict[str, Any]) -> str:
    """ "survived" or the halt's cause (its time is compared by the hand errors, not here)."""
    return "survived" if rec["survived"] else f"halt: {rec['halt']['cause']}"


def compare(folder: Path, a: str, b: str) -> dict[str, Any]:
    recs = list(episode_lines(folder))
    ea, eb = _by_scenario(recs, a), _by_scenario(recs, b)
    if set(ea) != set(eb):
        only = sorted(set(ea) ^ set(eb))[:5]
        raise MethodComparisonError(f"{a} and {b} ran different scenarios, e.g. {only}")
    robots: dict[str, Any] = {}
    for robot in sorted({r for r, _ in ea}):
        keys = sorted(k for k in ea if k[0] == robot)
        differ, d_rms, d_max, d_halt = [], [], [], []
        for key in keys:
            x, y = ea[key], eb[key]
            if _ending(x) != _ending(y):
                differ.append(
                    {
                        "scenario_id": key[1],
                        "joint": x["joint"],
                        "mode": x["mode"],
                        a: _ending(x),
                        b: _ending(y),
                    }
                )
            elif not x["survived"]:
                d_halt.append(abs(x["halt"]["t"] - y["halt"]["t"]))
            else:
                fx, fy = x["failure_phase"], y["failure_phase"]
                d_rms.append(abs(fx["rms_error_mm"] - fy["rms_error_mm"]))
                d_max.append(abs(fx["max_error_mm"] - fy["max_error_mm"]))
        tick = {
            m: statistics.median(e[k]["tick_us"]["median"] for k in keys)
            for m, e in ((a, ea), (b, eb))
        }
        robots[robot] = {
            "scenarios": len(keys),
            "survived": {m: sum(e[k]["survived"] for k in keys) for m, e in ((a, ea), (b, eb))},
            "same_ending": len(keys) - len(differ),
            "differing": differ,
            "both_survived_max_abs_diff_mm": {
                "rms_error": max(d_rms, default=0.0),
                "max_error": max(d_max, default=0.0),
            },
            "both_halted_max_abs_diff_s": max(d_halt, default=0.0),
            "median_tick_us": tick,
            "median_tick_ratio": tick[b] / tick[a],
        }
    run_file = folder / "run.json"
    run = json.loads(run_file.read_text()) if run_file.exists() else {}
    return {
        "folder": str(folder),
        "methods": [a, b],
        "machine": run.get("machine"),
        "episode_commits": sorted({r["commit"] for r in recs}),
        "digest": json.loads((folder / "summary.json").read_text())["digest"],
        "robots": robots,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--folder", type=Path, required=True)
    ap.add_argument("--methods", required=True, help="two methods, comma-separated")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    methods = args.methods.split(",")
    if len(methods) != 2:
        raise MethodComparisonError(f"--methods needs two names, got {methods}")
    data = compare(args.folder, *methods)
    atomic.write_json(args.out, {**data, **provenance()})
    for robot, r in data["robots"].items():
        print(
            f"{robot}: same ending {r['same_ending']}/{r['scenarios']}, survived {r['survived']}, "
            f"median tick ratio {r['median_tick_ratio']:.2f}"
        )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
