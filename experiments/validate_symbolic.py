"""Largest difference between the CasADi mirror and Pinocchio's numerics, on random states.

Writes results/validation/symbolic_vs_numeric.json: for each robot (the two shipped ones and
UR5 from example-robot-data, which is neither), over 100 random states within the limits, the
largest difference of A, b + g, g, x, J, J̇q̇ (relative to max(1, |Pinocchio value|)) and of the
GFS residual ẍ_f for anticipated q2, q4 and (q2, q4) (symbolic vs the paper's literal formulas).

    python experiments/validate_symbolic.py
"""

from __future__ import annotations

import ftc_opt  # noqa: F401  # isort: skip  (first: it pins OpenBLAS's kernels, ftc_opt._blas)
import json
from pathlib import Path

import numpy as np

from ftc_opt.indices import GfsIndex
from ftc_opt.machine import machine_description
from ftc_opt.model.robot import RobotModel, load_robot
from ftc_opt.model.state import RobotState
from ftc_opt.model.symbolic import SymbolicDynamics


def main() -> None:
    robots = {
        "panda": load_robot("panda"),
        "humanoid_arm": load_robot("humanoid_arm"),
        "ur5": RobotModel.from_urdf(
            "erd:ur_description/urdf/ur5_joint_limited_robot.urdf", "tool0", armature=0.05
        ),
    }
    out: dict[str, object] = {"machine": machine_description(), "states_per_robot": 100}
    for name, robot in robots.items():
        dyn = SymbolicDynamics(robot)
        fun = dyn.function()
        st = RobotState(robot)
        rng = np.random.default_rng(2026)
        gfs = {
            sel: GfsIndex(robot, list(sel), mode="vm", dynamics=dyn) for sel in ((1,), (3,), (1, 3))
        }
        worst = dict.fromkeys(("A", "h", "g", "x", "J", "Jdqd"), 0.0)
        worst_gfs = {str(k): 0.0 for k in gfs}
        for _ in range(100):
            q = robot.random_configuration(rng)
            qd = rng.normal(0.0, 1.0, robot.nq)
            xdd = rng.normal(0.0, 2.0, 3)
            st.update(q, qd)
            vals = dict(zip(worst, fun(q, qd), strict=True))
            ref = {"A": st.A, "h": st.h, "g": st.g, "x": st.x, "J": st.J, "Jdqd": st.Jdqd}
            for key, val in vals.items():
                v = np.asarray(val).reshape(np.shape(ref[key]))
                worst[key] = max(
                    worst[key], float(np.abs(v - ref[key]).max() / max(1.0, np.abs(ref[key]).max()))
                )
            for sel, index in gfs.items():
                r_sym = index.evaluate(q, qd, xdd).residual
                r_num = index.numeric_residual(st, xdd)
                diff = float(np.abs(r_sym - r_num).max() / max(1.0, np.abs(r_num).max()))
                worst_gfs[str(sel)] = max(worst_gfs[str(sel)], diff)
        out[name] = {"dynamics": worst, "gfs_residual": worst_gfs}
        print(name, max(worst.values()), max(worst_gfs.values()))
    path = Path("results/validation/symbolic_vs_numeric.json")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
