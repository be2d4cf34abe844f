"""Settings sweep of ``hqp_gfs`` on ``fast_motion`` and ``comparison``
(writes results/tuning/hqp_<robot>.json).

The defaults of :class:`ftc_opt.control.hqp.HqpSettings` were chosen from this sweep on
``humanoid_arm``: the setting that completes both scenarios and beats ``osf_gfs`` on
``comparison`` by the comparison rule of docs/results.md (lower failure-phase RMS error and
mean 𝓕). The same settings are used on every robot.

    python experiments/tune_hqp.py [--robot humanoid_arm]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
from pathlib import Path

from ftc_opt.app.experiments import SCENARIOS, run_failure_scenario
from ftc_opt.app.methods import GAINS, MethodGains
from ftc_opt.control.hqp import HqpSettings
from ftc_opt.machine import machine_description
from ftc_opt.model.robot import load_robot

# (preview_time T_p [s], gfs_reduction α, gfs_levenberg μ, damping K_d [1/s], limit_margin [rad])
# (preview_time T_p [s], gfs_reduction α, gfs_levenberg μ, damping K_d [1/s],
#  limit_margin of the task [rad], self_motion_margin [rad])
GRID = [
    (0.25, 1.0, 0.01, 10.0, 0.02, 0.02),
    (0.25, 1.0, 0.01, 5.0, 0.02, 0.02),
    (0.25, 0.3, 0.01, 5.0, 0.02, 0.02),
    (0.35, 0.3, 0.01, 5.0, 0.02, 0.2),
    (0.35, 0.5, 0.01, 5.0, 0.02, 0.2),
    (0.35, 1.0, 0.01, 5.0, 0.02, 0.2),
    (0.35, 1.0, 0.01, 5.0, 0.02, 0.25),
    (0.45, 1.0, 0.01, 5.0, 0.02, 0.2),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--robot", default="humanoid_arm")
    ap.add_argument("--out", type=Path, default=Path("results/tuning"))
    args = ap.parse_args()
    robot = load_robot(args.robot)
    base = GAINS.get(args.robot, MethodGains())
    rows = []
    for tp, alpha, mu, kd, margin, sm_margin in GRID:
        settings = HqpSettings(
            preview_time=tp,
            gfs_reduction=alpha,
            gfs_levenberg=mu,
            damping=kd,
            limit_margin=margin,
            self_motion_margin=sm_margin,
        )
        GAINS[args.robot] = dataclasses.replace(base, hqp=settings)
        row: dict[str, object] = {
            "preview_time": tp,
            "gfs_reduction": alpha,
            "gfs_levenberg": mu,
            "damping": kd,
            "limit_margin": margin,
            "self_motion_margin": sm_margin,
        }
        for scenario in ("fast_motion", "comparison"):
            with tempfile.TemporaryDirectory() as tmp:
                d = run_failure_scenario(robot, SCENARIOS[scenario], "hqp_gfs", Path(tmp), False)
            ph = d["phases"]["failure"] or {}
            row[scenario] = {
                "completed": d["completed"],
                "halt": d["halt"],
                "failure_rms_error_mm": ph.get("rms_error_mm"),
                "failure_gfs_mean": ph.get("gfs_mean"),
            }
        rows.append(row)
        print(row, flush=True)
    GAINS[args.robot] = base
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"hqp_{args.robot}.json"
    path.write_text(json.dumps({"machine": machine_description(), "runs": rows}, indent=2) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
