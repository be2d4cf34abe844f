"""Does ``mpc_gfs_1s`` survive the Panda's joint-2 failures by its horizon after the failure,
or by the posture its horizon prepares before it?

``mpc_gfs_1s`` (N = 20 steps of 0.05 s) completes the Panda's ``comparison`` and
``fast_motion``, which ``mpc_gfs`` (N = 10) loses (docs/results.md, "The horizon"). This runs
both experiments with a controller that is ``mpc_gfs`` until a joint has failed and
``mpc_gfs_1s`` from then on. The long MPC runs beside the short one from the start (its own
HQP and warm starts, fed the same measured states), so at the switch its plan is warm; only
its command is used after the failure. If it survives, the long horizon is needed only after
the failure; if it does not, what the long horizon buys is the posture at the failure.

    python experiments/horizon_after_failure.py [--out results/mpc/horizon_after_failure.json]
"""

from __future__ import annotations

import ftc_opt  # noqa: F401  # isort: skip  (first: it pins OpenBLAS's kernels, ftc_opt._blas)
import argparse
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ftc_opt import atomic
from ftc_opt.app import methods
from ftc_opt.app.experiments import SCENARIOS, run_failure_scenario
from ftc_opt.app.provenance import provenance
from ftc_opt.control.base import Controller
from ftc_opt.machine import machine_description
from ftc_opt.model.robot import RobotModel, load_robot
from ftc_opt.model.selection import JointSelection
from ftc_opt.model.state import RobotState
from ftc_opt.trajectories import TaskReference, Trajectory

NAME = "mpc_gfs_1s_after_failure"


class LongHorizonAfterFailure(Controller):
    """``mpc_gfs`` before the first failure, ``mpc_gfs_1s`` (run alongside, warm) after it."""

    name = NAME

    def __init__(
        self, robot: RobotModel, anticipated: Sequence[str | int], g: methods.MethodGains
    ) -> None:
        self.short = methods.make_controller(robot, "mpc_gfs", anticipated, g)
        self.long = methods.make_controller(robot, "mpc_gfs_1s", anticipated, g)
        super().__init__(robot, self.short.gains)

    def set_trajectory(self, trajectory: Trajectory | None) -> None:
        for ctl in (self.short, self.long):
            ctl.set_trajectory(trajectory)  # type: ignore[attr-defined]

    def reset(self, q0: NDArray[np.float64]) -> None:
        super().reset(q0)
        self.short.reset(q0)
        self.long.reset(q0)

    def compute(
        self, st: RobotState, ref: TaskReference, actuation: JointSelection, t: float
    ) -> NDArray[np.float64]:
        tau = self.long.compute(st, ref, actuation, t)  # every tick: its plan stays warm
        used = self.long
        if not actuation.failed:
            used, tau = self.short, self.short.compute(st, ref, actuation, t)
        self.tau[:] = tau
        self.xdd_star[:] = used.xdd_star
        return self.tau


def _summary(data: dict[str, Any]) -> dict[str, Any]:
    failure = data["phases"]["failure"] or {}  # None when it halted before the failure
    return {
        "completed": data["completed"],
        "halt": data["halt"],
        "failure_rms_error_mm": failure.get("rms_error_mm"),
        "failure_max_error_mm": failure.get("max_error_mm"),
        "failed_joint_max_speed": failure.get("failed_joint_max_speed"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("results/mpc/horizon_after_failure.json"))
    ap.add_argument("--robot", default="panda")
    args = ap.parse_args()
    robot = load_robot(args.robot)
    methods.EXTRA_METHODS[NAME] = LongHorizonAfterFailure
    episodes = {}
    with tempfile.TemporaryDirectory() as tmp:
        for experiment in ("comparison", "fast_motion"):
            data = run_failure_scenario(robot, SCENARIOS[experiment], NAME, Path(tmp))
            episodes[experiment] = _summary(data)
            print(experiment, episodes[experiment], flush=True)
    atomic.write_json(
        args.out,
        {
            "robot": args.robot,
            "method": NAME,
            "episodes": episodes,
            "machine": machine_description(),
            **provenance(),
        },
    )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
