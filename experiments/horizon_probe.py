"""How long must `mpc_gfs`'s horizon be for the Panda's joint-2 failures of the paper?

``mpc_gfs`` (N = 10 steps of 0.05 s, 0.5 s, chosen on the `tuning` campaign) loses the Panda's
``comparison`` and ``fast_motion``; ``mpc_gfs_1s`` (N = 20, 1 s) completes both
(docs/results.md, "The horizon"). This runs both experiments for MPC horizons in between and
beyond, given as N×Δt, with every other setting of ``mpc_gfs``. It chooses nothing: a horizon
would be chosen on `tuning` (``experiments/tune_mpc_campaign.py``); this says which candidates
hold these two failures at all.

    python experiments/horizon_probe.py [--horizons 15x0.05 10x0.075 ...]
        [--out results/mpc/horizon_probe.json]
"""

from __future__ import annotations

import ftc_opt  # noqa: F401  # isort: skip  (first: it pins OpenBLAS's kernels, ftc_opt._blas)
import argparse
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ftc_opt import atomic
from ftc_opt.app import methods
from ftc_opt.app.experiments import SCENARIOS, run_failure_scenario
from ftc_opt.app.provenance import provenance
from ftc_opt.control.base import Controller
from ftc_opt.errors import FtcError
from ftc_opt.machine import machine_description
from ftc_opt.model.robot import RobotModel, load_robot

DEFAULT_HORIZONS = ("10x0.05", "15x0.05", "10x0.075", "12x0.075", "10x0.1", "20x0.05")


class HorizonError(FtcError):
    """A horizon that is not N×Δt with an int N ≥ 1 and a float Δt > 0."""


def parse_horizon(text: str) -> tuple[int, float]:
    """``"15x0.05"`` → (15, 0.05)."""
    try:
        n, dt = text.split("x")
        steps, step = int(n), float(dt)
    except ValueError:
        raise HorizonError(f"horizon must be NxDT, e.g. 15x0.05, got {text!r}") from None
    if steps < 1 or not step > 0.0:
        raise HorizonError(f"horizon needs N ≥ 1 and DT > 0, got {text!r}")
    return steps, step


def factory(steps: int, step: float) -> methods.Factory:
    name = f"mpc_gfs_N{steps}_dt{step:g}"

    def make(
        robot: RobotModel, anticipated: Sequence[str | int], g: methods.MethodGains
    ) -> Controller:
        ctl = methods._mpc(robot, anticipated, g, N=steps, dt=step)
        ctl.name = name
        return ctl

    return make


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--horizons", nargs="+", default=list(DEFAULT_HORIZONS))
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--out", type=Path, default=Path("results/mpc/horizon_probe.json"))
    args = ap.parse_args()
    robot = load_robot(args.robot)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for text in args.horizons:
            steps, step = parse_horizon(text)
            name = f"mpc_gfs_N{steps}_dt{step:g}"
            methods.EXTRA_METHODS[name] = factory(steps, step)
            row: dict[str, Any] = {"N": steps, "dt": step, "horizon_s": round(steps * step, 6)}
            for experiment in ("comparison", "fast_motion"):
                data = run_failure_scenario(robot, SCENARIOS[experiment], name, Path(tmp))
                failure = data["phases"]["failure"] or {}
                row[experiment] = {
                    "completed": data["completed"],
                    "halt": data["halt"],
                    "failure_rms_error_mm": failure.get("rms_error_mm"),
                    "failed_joint_max_speed": failure.get("failed_joint_max_speed"),
                }
            print(name, {k: row[k]["completed"] for k in ("comparison", "fast_motion")}, flush=True)
            rows.append(row)
    atomic.write_json(
        args.out,
        {"robot": args.robot, "horizons": rows, "machine": machine_description(), **provenance()},
    )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
