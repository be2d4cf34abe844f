"""Gain sweep for the paper's gradient methods, once per robot (writes results/tuning/<robot>.json).

For each robot and each candidate gain of ``osf_gfs`` (k_𝓕) and ``osf_fs`` (k_f), run ``table1``
(anticipated q4 and q6) and ``comparison``; a gain is admissible when both table1 episodes
complete, and the chosen gain is the admissible one that lasts longest in ``comparison``
(completing beats halting), ties broken by the lower failure-phase RMS error, then by the lower
converged table1 𝓕. The chosen values are copied by hand into ``ftc_opt/app/methods.py::GAINS``.

    python experiments/tune_gains.py [--robots panda humanoid_arm]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
from pathlib import Path

from ftc_opt.app.experiments import SCENARIOS, run_failure_scenario, run_table1
from ftc_opt.app.methods import GAINS, METHODS, MethodGains
from ftc_opt.machine import machine_description
from ftc_opt.model.robot import load_robot

GRID = {
    "osf_gfs": ("k_gfs", [0.01, 0.02, 0.05, 0.1, 0.2, 0.5]),
    "osf_fs": ("k_fs", [0.0005, 0.001, 0.002, 0.005, 0.01, 0.02]),
}


def score(entry: dict) -> tuple:
    c = entry["comparison"]
    t_end = 1e9 if c["completed"] else c["halt"]["t"]
    rms = (c["phases"]["failure"] or {}).get("rms_error_mm") or 1e9
    f_conv = sum(r["gfs_converged"] for r in entry["table1"].values())
    return (entry["table1_completed"], t_end, -rms, -f_conv)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--robots", nargs="+", default=["humanoid_arm", "panda"])
    ap.add_argument("--out", type=Path, default=Path("results/tuning"))
    args = ap.parse_args()
    for rname in args.robots:
        robot = load_robot(rname)
        base = GAINS.get(rname, MethodGains())
        report: dict = {"machine": machine_description(), "robot": rname, "methods": {}}
        for method, (field, values) in GRID.items():
            rows = []
            for v in values:
                gains = dataclasses.replace(base, **{field: v})
                GAINS[rname] = gains
                with tempfile.TemporaryDirectory() as tmp:
                    t1 = run_table1(robot, method, Path(tmp))
                    cmp_ = run_failure_scenario(
                        robot, SCENARIOS["comparison"], method, Path(tmp), False
                    )
                entry = {
                    field: v,
                    "table1_completed": t1["completed"],
                    "table1": t1["table1"],
                    "comparison": {k: cmp_[k] for k in ("completed", "halt", "phases")},
                }
                rows.append(entry)
                c = entry["comparison"]
                print(
                    f"{rname} {method} {field}={v}: table1 completed={t1['completed']} "
                    f"F_conv={[round(r['gfs_converged'], 4) for r in t1['table1'].values()]} "
                    f"comparison completed={c['completed']} halt={c['halt']}",
                    flush=True,
                )
            best = max(rows, key=score)
            report["methods"][method] = {"field": field, "chosen": best[field], "runs": rows}
            print(f"==> {rname} {method}: {field} = {best[field]}", flush=True)
        GAINS[rname] = base
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / f"{rname}.json").write_text(json.dumps(report, indent=2) + "\n")
    assert set(GRID) <= set(METHODS)


if __name__ == "__main__":
    main()
