"""Which ticks of ``ftc-opt bench hqp``'s path does ``CompiledGfsHqp`` give to proxsuite, and why?

The compiled ``hqp_gfs`` solves a level in closed form when that is the level's optimum
(docs/hqp.md); the closed forms hold bounds on q̈ but not the torque rows of the actuated
joints. This runs the benchmark's path of states (full actuation, the same reference) and, for
every tick on which some level went to proxsuite, records which level and whether the solution
proxsuite returned has an actuated joint's torque at its limit (|τ_i| ≥ (1 − 10⁻⁶) τ_lim,i) or
a q̈ bound of the level's box active. No timing, so one commit gives the same file on one host.

    python experiments/closed_form_misses.py [--n 2000]
        [--out results/bench/closed_form_misses.json]
"""

from __future__ import annotations

import ftc_opt  # noqa: F401  # isort: skip  (first: it pins OpenBLAS's kernels, ftc_opt._blas)
import argparse
from pathlib import Path
from typing import Any

import numpy as np

from ftc_opt import atomic
from ftc_opt.app.bench import _path_states
from ftc_opt.app.provenance import provenance
from ftc_opt.control.hqp import CompiledGfsHqp, HqpSettings
from ftc_opt.indices import GfsIndex
from ftc_opt.machine import machine_description
from ftc_opt.model.robot import load_robot
from ftc_opt.model.selection import JointSelection
from ftc_opt.model.state import RobotState
from ftc_opt.trajectories import Regulation

TORQUE_AT_LIMIT = 1.0 - 1e-6
BOUND_ACTIVE = 1e-7  # rad/s², the closed forms' KKT tolerance


def misses(robot_name: str, n: int) -> dict[str, Any]:
    robot = load_robot(robot_name)
    st = RobotState(robot)
    index = GfsIndex(robot, [1])
    full = JointSelection.full(robot.nq)
    ctrl = CompiledGfsHqp(robot, [1], HqpSettings(), gfs_index=index)
    ctrl.reset(robot.home)
    ref = Regulation(st.update(robot.home, np.zeros(robot.nq)).x + 0.005)(0.0)
    ticks: list[int] = []
    by_level = {"hand": 0, "gfs": 0}
    torque_at_limit = bound_active = neither = 0
    for i, (q, qd) in enumerate(_path_states(robot.nq, robot.home, n)):
        st.update(q, qd)
        ctrl.compute(st, ref, full, 0.0)
        res = ctrl.last_result
        assert res is not None
        if all(lv.closed_form for lv in res.levels):
            continue
        ticks.append(i)
        first = next(j for j, lv in enumerate(res.levels) if not lv.closed_form)
        by_level["hand" if first == 0 else "gfs"] += 1
        tau = st.A @ res.qdd + st.h
        at_limit = bool((np.abs(tau) >= TORQUE_AT_LIMIT * robot.tau_max).any())
        lb, ub = ctrl._lb1, ctrl._ub1  # the GFS level's box, as it was given to proxsuite
        active = bool(
            ((res.qdd - lb) <= BOUND_ACTIVE).any() or ((ub - res.qdd) <= BOUND_ACTIVE).any()
        )
        torque_at_limit += at_limit
        bound_active += active
        neither += not (at_limit or active)
    return {
        "ticks": n,
        "closed_form_ticks": n - len(ticks),
        "qp_ticks": len(ticks),
        "first_qp_level": by_level,
        "qp_ticks_torque_at_limit": torque_at_limit,
        "qp_ticks_bound_active": bound_active,
        "qp_ticks_neither": neither,
        "qp_tick_indices": ticks,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--robot", nargs="+", default=["panda", "humanoid_arm"])
    ap.add_argument("--out", type=Path, default=Path("results/bench/closed_form_misses.json"))
    args = ap.parse_args()
    data: dict[str, Any] = {"torque_at_limit": TORQUE_AT_LIMIT, "bound_active": BOUND_ACTIVE}
    for name in args.robot:
        data[name] = misses(name, args.n)
        print(name, {k: v for k, v in data[name].items() if k != "qp_tick_indices"}, flush=True)
    atomic.write_json(args.out, {**data, "machine": machine_description(), **provenance()})
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
