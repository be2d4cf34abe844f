"""The start posture of comanplus_arm's experiments, from what the paper says of its own.

The paper gives no joint angles of its initial posture (Figs. 2a and 5a are photographs); what it
gives is Table I's initial column: the commanded torque at the elbow pitch q4 (4.98 N m) and at
the wrist pitch q6 (−1.91 N m) while the hand is regulated at rest, i.e. the gravity torques
g4(q), g6(q) there, and 𝓕 for q4 (30.1) and q6 (46.5). This script finds, by IPOPT, the posture
nearest (Euclidean, in joint space) to the natural posture of ``models/README.md`` (LShSag −0.3,
LShLat 0.35, LShYaw 0.3, LElbj −1.5, LForearmPlate 0, LWrj1 −0.3, LWrj2 0) with

    g4(q) = 4.98 N m,  g6(q) = −1.91 N m,  q_min + 0.2 ≤ q ≤ q_max − 0.2,

from that posture and from ``--starts`` random ones, and reports whether the two 𝓕 values can be
matched as well (they cannot within the limits on this model: its armature, which 𝓕 depends on,
is an estimate). It writes ``results/comanplus_start.json``; the posture found (rounded to
1e-4 rad) is ``TABLE1_START["comanplus_arm"]`` in ``ftc_opt/app/experiments.py``, the start of
comanplus_arm's ``table1`` (its other experiments start at the natural posture, its ``home``).

    python experiments/comanplus_start.py [--out results/comanplus_start.json] [--starts 30]
"""

from __future__ import annotations

import ftc_opt  # noqa: F401  # isort: skip  (first: it pins OpenBLAS's kernels, ftc_opt._blas)
import argparse
import sys
from typing import Any

import casadi as ca
import numpy as np

from ftc_opt import atomic
from ftc_opt.app.provenance import provenance
from ftc_opt.indices import GfsIndex
from ftc_opt.model.robot import load_robot
from ftc_opt.simulation import hand_position

NATURAL = (-0.3, 0.35, 0.3, -1.5, 0.0, -0.3, 0.0)
TABLE1_TORQUE = {3: 4.98, 5: -1.91}  # q4, q6 (N m)
TABLE1_GFS = {3: 30.1, 5: 46.5}
MARGIN = 0.2  # rad from the limits


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="results/comanplus_start.json")
    ap.add_argument("--starts", type=int, default=30)
    args = ap.parse_args(argv)
    r = load_robot("comanplus_arm")
    i4, i6 = GfsIndex(r, [3], mode="vm"), GfsIndex(r, [5], mode="vm")
    q = ca.SX.sym("q", r.nq)
    z = ca.SX.zeros(r.nq)
    g = i4.dynamics.terms(q, z)["g"]
    f4, f6 = i4.symbolic(q, z, ca.SX.zeros(3)), i6.symbolic(q, z, ca.SX.zeros(3))
    evaluate = ca.Function("ev", [q], [g, f4, f6])
    natural = np.array(NATURAL)
    lo, hi = r.q_min + MARGIN, r.q_max - MARGIN
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-12}
    torques = ca.vertcat(g[3] - TABLE1_TORQUE[3], g[5] - TABLE1_TORQUE[5])
    both = ca.vertcat(torques, f4 - TABLE1_GFS[3], f6 - TABLE1_GFS[5])
    rng = np.random.default_rng(0)
    starts = [natural] + [
        np.clip(natural + rng.uniform(-1.0, 1.0, r.nq), lo, hi) for _ in range(args.starts)
    ]
    found: dict[str, Any] = {}
    for name, cons in (("torques", torques), ("torques_and_gfs", both)):
        solver = ca.nlpsol(name, "ipopt", {"x": q, "f": ca.sumsqr(q - natural), "g": cons}, opts)
        best = None
        n_ok = 0
        for x0 in starts:
            sol = solver(x0=x0, lbx=lo, ubx=hi, lbg=0.0, ubg=0.0)
            if solver.stats()["return_status"] != "Solve_Succeeded":
                continue
            n_ok += 1
            qs = np.asarray(sol["x"]).ravel()
            if best is None or float(sol["f"]) < best[0]:
                best = (float(sol["f"]), qs)
        row: dict[str, Any] = {"starts": len(starts), "converged": n_ok}
        if best is not None:
            qr = np.round(best[1], 4)
            gq, a, b = (np.asarray(v).ravel() for v in evaluate(qr))
            row.update(
                {
                    "q": qr.tolist(),
                    "distance_rad": float(np.linalg.norm(qr - natural)),
                    "gravity_torque": gq.tolist(),
                    "gfs_q4": float(a[0]),
                    "gfs_q6": float(b[0]),
                    "hand_m": hand_position(r, qr).tolist(),
                }
            )
        found[name] = row
        print(name, row)
    data = {
        "robot": r.name,
        "joints": list(r.joint_names),
        "natural_posture": list(NATURAL),
        "table1_torque": {"q4": TABLE1_TORQUE[3], "q6": TABLE1_TORQUE[5]},
        "table1_gfs": {"q4": TABLE1_GFS[3], "q6": TABLE1_GFS[5]},
        "limit_margin_rad": MARGIN,
        "solutions": found,
        **provenance(),
    }
    path = atomic.write_json(args.out, data)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
