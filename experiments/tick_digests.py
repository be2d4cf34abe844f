"""Digests of the ``hqp_gfs`` tick's output over synthetic states: is a refactor bit for bit?

A change meant to make the tick faster or tidier without changing what it commands (e.g. 340fd8e)
is checked here before any campaign is rerun: the tick runs along ``ftc-opt bench hqp``'s path of
states (600 ticks per case, warm starts carried along) for each robot, each of five settings
(two levels, three levels, the speed barrier, DAQP, held joints) and each of five actuations (all
actuated; a free joint; a locked one; a degraded one; a free and a locked one, with a torque
demand from the middle of the path in the two-level case), and a SHA-256 of every tick's τ, q̈,
status, fallback level, limit slack, demand flag and per-level outcome (name, found, code,
residual, iterations) is written per case, with their combined digest. The file names the
machine (OpenBLAS's kernels included, :mod:`ftc_opt._blas`) and the commit; two trees agree if
their digests do on one host.

    python experiments/tick_digests.py --out /tmp/digests.json [--against OTHER.json]
"""

from __future__ import annotations

import ftc_opt  # noqa: F401  # isort: skip  (first: it pins OpenBLAS's kernels, ftc_opt._blas)
import argparse
import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from ftc_opt import atomic
from ftc_opt.app.bench import _path_states
from ftc_opt.app.provenance import provenance
from ftc_opt.control.hqp import HqpSettings, gfs_hqp
from ftc_opt.errors import FtcError
from ftc_opt.indices import GfsIndex
from ftc_opt.machine import machine_description
from ftc_opt.model.robot import load_robot
from ftc_opt.model.selection import JointSelection
from ftc_opt.model.state import RobotState
from ftc_opt.trajectories import Regulation

TICKS = 600
SETTINGS: dict[str, tuple[str, HqpSettings]] = {
    "2lv": ("proxsuite", HqpSettings()),
    "3lv": ("proxsuite", HqpSettings(regularisation_level=True)),
    "barrier": ("proxsuite", HqpSettings(speed_barrier=2.5)),
    "daqp": ("daqp", HqpSettings()),
    "held": ("proxsuite", HqpSettings(held_speed=0.05, held_friction=0.5)),
}


def actuations(k: int) -> dict[str, JointSelection]:
    scale = [1.0] * k
    scale[2] = 0.3
    return {
        "full": JointSelection.full(k),
        "free1": JointSelection(k, (1,)),
        "locked3": JointSelection(k, (3,), locked=(3,)),
        "degraded2": JointSelection(k, (), scale=tuple(scale)),
        "free1_locked5": JointSelection(k, (1, 5), locked=(5,)),
    }


class RobotPath:
    """What every case of one robot shares: the model, its state, the GFS index, the path."""

    def __init__(self, robot_name: str) -> None:
        self.robot = load_robot(robot_name)
        k = self.robot.nq
        self.st = RobotState(self.robot)
        self.index = GfsIndex(self.robot, [1])
        self.states = _path_states(k, self.robot.home, TICKS)
        self.ref = Regulation(self.st.update(self.robot.home, np.zeros(k)).x + 0.005)(0.0)


def case_digest(path: RobotPath, setting: str, actuation: str) -> str:
    """The digest of one case (module docstring), 16 hex digits, with a fresh controller."""
    robot, st, ref = path.robot, path.st, path.ref
    act = actuations(robot.nq)[actuation]
    backend, settings = SETTINGS[setting]
    ctrl = gfs_hqp(robot, [1], settings, backend=backend, gfs_index=path.index)
    ctrl.reset(robot.home)
    h = hashlib.sha256()
    for i, (q, qd) in enumerate(path.states):
        if setting == "2lv" and i == TICKS // 2:
            ctrl.set_torque_demand(0, 0.5)
        st.update(q, qd)
        ctrl.compute(st, ref, act, 0.0)
        r = ctrl.last_result
        if r is None:
            raise FtcError(f"{robot.name} {setting} {actuation}: no result at tick {i}")
        h.update(r.tau.tobytes())
        h.update(r.qdd.tobytes())
        h.update(r.status.value.encode())
        h.update(repr(r.fallback_level).encode())
        h.update(np.float64(r.limit_slack).tobytes())
        h.update(repr(r.demand_met).encode())
        for lv in r.levels:
            h.update(lv.name.encode())
            h.update(repr(lv.found).encode())
            h.update(lv.code.value.encode())
            h.update(np.float64(lv.residual).tobytes())
            h.update(str(lv.iterations).encode())
    return h.hexdigest()[:16]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--against", type=Path, help="an earlier output to compare with")
    args = ap.parse_args()
    cases: dict[str, str] = {}
    total = hashlib.sha256()
    for robot in ("panda", "humanoid_arm"):
        path = RobotPath(robot)
        for setting in SETTINGS:
            for actuation in actuations(path.robot.nq):
                d = cases[f"{robot}/{setting}/{actuation}"] = case_digest(path, setting, actuation)
                total.update(d.encode())
                print(robot, setting, actuation, d, flush=True)
    data: dict[str, Any] = {
        "machine": machine_description(),
        "ticks_per_case": TICKS,
        "cases": cases,
        "total": total.hexdigest()[:16],
    }
    if args.against is not None:
        other = json.loads(args.against.read_text())
        same = [c for c in cases if other.get("cases", {}).get(c) == cases[c]]
        data["against"] = {
            "file": str(args.against),
            "commit": other.get("commit"),
            "machine": other.get("machine"),
            "same_cases": len(same),
            "differing": sorted(set(cases) - set(same)),
        }
    atomic.write_json(args.out, {**data, **provenance()})
    print(f"total {data['total']}; wrote {args.out}")


if __name__ == "__main__":
    main()
