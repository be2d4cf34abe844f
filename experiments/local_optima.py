"""Does the MPC escape the local optima of gradient projection? (results/mpc/local_optima.json)

The paper's conclusion: gradient projection finds local optima of 𝓕; model predictive control
might overcome them. Measured here, per robot and anticipated joint, from S random start postures
(seed fixed, inside the limits shrunk by 0.15 rad), each at rest with the hand held where it is:

(a) ``gradient``: the paper's descent at rest (q̇ = 0, ẍ* = 0), run to convergence. The joint
    motion the self-motion torque Γ_f = −∇𝓕 produces through [16] at rest is
    Δq ∝ −A⁻¹ Nᵀ ∇𝓕, Nᵀ = I − Jᵀ J̄ᵀ; each step is followed by a task-space correction
    (Gauss-Newton on the hand position), an Armijo line search on 𝓕 and an active set on the
    joint limits (margin 0.02 rad, as the MPC's); it stops when 𝓕 decreases by less than
    1e-12 (1 + 𝓕).
(a') ``ipopt_static``: the same local problem solved by IPOPT (``ftc_opt.posture``), a check
    that (a) really converged to a local minimum.
(b) ``mpc``: the ``mpc_gfs`` controller as registered (``GfsMPC`` N = 10, Δt = 0.05 s,
    gn-hpipm RTI at 50 Hz over the 500 Hz HQP, hand task first, 𝓕 at the predicted
    (q, q̇, ẍ*)) regulating the start hand position in MuJoCo for T s from the start posture;
    ``mpc_rest``: the same with ``gfs_state="rest"`` (𝓕 of the predicted postures at rest).
(c) ``*_from_gradient``: the same MPC episodes started at the posture where (a) stopped: does
    the horizon take the arm "over the hill" out of the gradient's local minimum?

Every 𝓕 reported is the static index at the end posture (q̇ = 0, ẍ* = 0), by the numeric
(Pinocchio) path. "MPC lower" means 𝓕_mpc < 0.9 𝓕_gradient and 𝓕_gradient − 𝓕_mpc > 1e-3
(an absolute floor, since many runs end at 𝓕 ≈ 0 where ratios mean nothing); ratios are
(𝓕_mpc + 1e-3) / (𝓕_gradient + 1e-3).

    python experiments/local_optima.py [--starts 30] [--duration 6] [--robots panda humanoid_arm]
"""

from __future__ import annotations

import ftc_opt  # noqa: F401  # isort: skip  (first: it pins OpenBLAS's kernels, ftc_opt._blas)
import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ftc_opt import atomic
from ftc_opt.app.methods import gains_for, symbolic_dynamics
from ftc_opt.app.provenance import provenance
from ftc_opt.indices import GfsIndex
from ftc_opt.machine import machine_description
from ftc_opt.model.robot import RobotModel, load_robot
from ftc_opt.model.state import RobotState
from ftc_opt.mpc import MpcController
from ftc_opt.posture import minimise_static_index
from ftc_opt.simulation import hand_position, run_episode
from ftc_opt.trajectories import Regulation

Array = NDArray[np.float64]
FLOOR = 1e-3  # (m/s^2)^2: differences below this are ties
LIMIT_MARGIN = 0.02  # rad kept from the joint limits: the same as GfsMPC's default limit_margin


def static_gfs(index: GfsIndex, st: RobotState, q: Array) -> float:
    """𝓕 at rest (q̇ = 0, ẍ* = 0) from the numeric path."""
    st.update(q, np.zeros(q.size))
    return index.numeric(st)


def gradient_descent(
    index: GfsIndex, robot: RobotModel, q0: Array, max_iter: int = 5000
) -> tuple[Array, dict[str, Any]]:
    """The paper's null-space gradient descent at rest, run to convergence (see the docstring).

    Joint limits are handled by an active set: a joint at a bound whose descent direction points
    outward is frozen, and the null-space projection and the hand correction use the free joints
    only (the hand stays put to < 0.1 mm; a step that cannot keep it is rejected).
    """
    k = robot.nq
    st = RobotState(robot)
    zero_k, zero_3 = np.zeros(k), np.zeros(3)
    lo = robot.q_min + LIMIT_MARGIN
    hi = robot.q_max - LIMIT_MARGIN
    q = np.clip(q0.copy(), lo, hi)
    x0 = hand_position(robot, q0)

    def correct(qc: Array, free: NDArray[np.bool_]) -> tuple[Array, float]:
        for _ in range(5):  # Gauss-Newton on the hand position, free joints only
            st.update(qc, zero_k)
            e = x0 - st.x
            if float(np.linalg.norm(e)) < 1e-9:
                break
            dq = np.zeros(k)
            dq[free] = np.linalg.pinv(st.J[:, free]) @ e
            qc = np.clip(qc + dq, lo, hi)
        st.update(qc, zero_k)
        return qc, float(np.linalg.norm(x0 - st.x))

    def direction(free: NDArray[np.bool_], grad: Array) -> Array:
        W = st.A_inv[np.ix_(free, free)]  # metric of the joint motion Γ_f produces at rest
        JF = st.J[:, free]
        P = W - W @ JF.T @ np.linalg.solve(JF @ W @ JF.T, JF @ W)
        d = np.zeros(k)
        d[free] = -P @ grad[free]
        return d

    q, _ = correct(q, np.ones(k, dtype=bool))
    alpha = 1e-3
    it = 0
    f = float(index.value_and_gradient(q, zero_k, zero_3)[0])
    for it in range(1, max_iter + 1):  # noqa: B007 - the count is reported
        st.update(q, zero_k)
        f, g_ = index.value_and_gradient(q, zero_k, zero_3)
        f, grad = float(f), g_.copy()
        free = np.ones(k, dtype=bool)
        for _ in range(k):  # release/freeze joints at the bounds until consistent
            d = direction(free, grad)
            out = ((q <= lo + 1e-9) & (d < 0)) | ((q >= hi - 1e-9) & (d > 0))
            if not out.any() or free.sum() - out.sum() < 4:
                break
            free &= ~out
        slope = float(grad @ d)
        if not (slope < 0.0 and np.isfinite(slope)):
            break
        accepted = False
        f_try = f
        while alpha > 1e-14:
            q_try, drift = correct(np.clip(q + alpha * d, lo, hi), free)
            f_try = float(index.value_and_gradient(q_try, zero_k, zero_3)[0])
            if drift < 1e-4 and f_try <= f + 1e-4 * alpha * slope:
                accepted = True
                break
            alpha *= 0.5
        if not accepted:
            break
        decrease = f - f_try
        q = q_try
        alpha *= 2.0
        f = f_try
        if decrease <= 1e-12 * (1.0 + f):
            break
    st.update(q, zero_k)
    return q, {
        "iterations": it,
        "hand_drift_mm": float(1e3 * np.linalg.norm(st.x - x0)),
        "joints_at_limits": [int(j) for j in np.nonzero((q <= lo + 1e-6) | (q >= hi - 1e-6))[0]],
    }


MPC_VARIANTS: dict[str, dict[str, Any]] = {
    "mpc": {},  # the mpc_gfs controller as registered: 𝓕 at the predicted (q, q̇, ẍ*)
    "mpc_rest": {"gfs_state": "rest"},  # 𝓕 of the predicted postures at rest
}
"""MPC configurations compared with the gradient (keyword arguments of MpcController)."""


def mpc_episode(
    robot: RobotModel,
    joint: int,
    index: GfsIndex,
    q0: Array,
    duration: float,
    options: dict[str, Any],
) -> tuple[Array, dict[str, Any]]:
    """Regulate the hand at x(q0) with mpc_gfs for ``duration`` s; return the final posture."""
    g = gains_for(robot)
    ctl = MpcController(
        robot,
        [joint],
        gains=g.task,
        hqp_settings=g.hqp,
        gfs_index=index,
        dynamics=symbolic_dynamics(robot),
        limit_margin=LIMIT_MARGIN,
        **options,
    )
    x0 = hand_position(robot, q0)
    res = run_episode(
        robot, ctl, Regulation(x0), None, duration, gfs_index=index, q0=q0, progress=False
    )
    q_end = res.q[-1].copy() if res.q.size else q0.copy()
    info = {
        "completed": res.completed,
        "halt": res.halt,
        "hand_drift_mm": float(1e3 * np.max(res.error)) if res.t.size else None,
        "final_speed": float(np.abs(res.qd[-1]).max()) if res.t.size else None,
        "solve_ms_median": float(np.median(ctl.solve_ms)) if ctl.solve_ms else None,
        "unusable_plans": ctl.n_unusable,
        "solves": ctl.n_solves,
    }
    return q_end, info


def compare(f_grad: float, f_mpc: float) -> tuple[bool, bool, float]:
    """(MPC lower by > 10 %, MPC higher by > 10 %, ratio) with the absolute floor FLOOR."""
    lower = f_mpc < 0.9 * f_grad and f_grad - f_mpc > FLOOR
    higher = f_grad < 0.9 * f_mpc and f_mpc - f_grad > FLOOR
    return lower, higher, (f_mpc + FLOOR) / (f_grad + FLOOR)


def summarise(rows: list[dict[str, Any]], key: str) -> dict[str, Any]:
    """Summary of ``key`` (an MPC variant) against the gradient result over the rows."""
    valid = [r for r in rows if r[key] is not None and r[key + "_info"]["completed"]]
    cmp_ = [compare(r["gfs_gradient"], r[key]) for r in valid]
    ratios = np.array([c[2] for c in cmp_]) if cmp_ else np.array([np.nan])
    lower = [r for r, c in zip(valid, cmp_, strict=True) if c[0]]
    return {
        "runs": len(rows),
        "completed": len(valid),
        "fraction_mpc_lower_by_10pct": float(np.mean([c[0] for c in cmp_])) if cmp_ else None,
        "fraction_mpc_higher_by_10pct": float(np.mean([c[1] for c in cmp_])) if cmp_ else None,
        "median_ratio_mpc_over_gradient": float(np.median(ratios)),
        "mean_log10_ratio": float(np.mean(np.log10(ratios))),
        "when_lower": {
            "count": len(lower),
            "median_gradient_gfs": float(np.median([r["gfs_gradient"] for r in lower]))
            if lower
            else None,
            "median_mpc_gfs": float(np.median([r[key] for r in lower])) if lower else None,
        },
    }


def run(robot_name: str, joint: int, starts: int, duration: float, seed: int) -> dict[str, Any]:
    robot = load_robot(robot_name)
    dyn = symbolic_dynamics(robot)
    index = GfsIndex(robot, [joint], dynamics=dyn)
    st = RobotState(robot)
    rng = np.random.default_rng(seed)
    rows: list[dict[str, Any]] = []
    for s in range(starts):
        q0 = robot.random_configuration(rng, margin=0.15)
        t0 = time.perf_counter()
        q_grad, ginfo = gradient_descent(index, robot, q0)
        t_grad = time.perf_counter() - t0
        post = minimise_static_index(index, q0, margin=LIMIT_MARGIN)
        row: dict[str, Any] = {
            "start": s,
            "q0": q0.tolist(),
            "gfs_start": static_gfs(index, st, q0),
            "gfs_gradient": static_gfs(index, st, q_grad),
            "gfs_ipopt_static": float(post.value),
            "gradient_info": {**ginfo, "seconds": t_grad},
            "ipopt_static_info": {"success": post.success, "hand_drift_mm": 1e3 * post.hand_drift},
            "q_gradient": q_grad.tolist(),
        }
        line = (
            f"{robot_name:12s} q{joint + 1} #{s:02d}  F start {row['gfs_start']:8.3f}  "
            f"gradient {row['gfs_gradient']:8.3f}  ipopt {row['gfs_ipopt_static']:8.3f}"
        )
        for name, options in MPC_VARIANTS.items():
            for tag, start in (("", q0), ("_from_gradient", q_grad)):
                key = f"gfs_{name}{tag}"
                q_end, info = mpc_episode(robot, joint, index, start, duration, options)
                row[key] = static_gfs(index, st, q_end) if info["completed"] else None
                row[key + "_info"] = info
                row["q_" + key[4:]] = q_end.tolist()
                line += f"  {name}{tag.replace('_from_gradient', '<-grad')} {_fmt(row[key])}"
        rows.append(row)
        print(line, flush=True)
    return {
        "robot": robot_name,
        "anticipated": robot.joint_names[joint],
        "rows": rows,
        "summary": {
            **{
                name + tag: summarise(rows, f"gfs_{name}{tag}")
                for name in MPC_VARIANTS
                for tag in ("", "_from_gradient")
            },
            "gradient_vs_ipopt_static_median_ratio": float(
                np.median(
                    [(r["gfs_gradient"] + FLOOR) / (r["gfs_ipopt_static"] + FLOOR) for r in rows]
                )
            ),
            "median_gfs": {
                key: float(np.median([r[key] for r in rows if r[key] is not None]))
                for key in (
                    "gfs_start",
                    "gfs_gradient",
                    "gfs_ipopt_static",
                    *(f"gfs_{n}" for n in MPC_VARIANTS),
                )
            },
        },
    }


def _fmt(v: float | None) -> str:
    return "  halted" if v is None else f"{v:8.3f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--starts", type=int, default=30)
    ap.add_argument("--duration", type=float, default=6.0, help="MPC episode length, s")
    ap.add_argument("--robots", nargs="+", default=["humanoid_arm", "panda"])
    ap.add_argument("--joints", nargs="+", type=int, default=[3, 1], help="0-based: 3 = q4")
    ap.add_argument("--seed", type=int, default=2022)
    ap.add_argument("--out", type=Path, default=Path("results/mpc/local_optima.json"))
    args = ap.parse_args()
    out: dict[str, Any] = {
        "machine": machine_description(),
        **provenance(),
        "settings": {
            "starts": args.starts,
            "seed": args.seed,
            "mpc_episode_s": args.duration,
            "floor": FLOOR,
            "mpc": "mpc_gfs defaults: N=10, dt=0.05 s, gn-hpipm RTI every 10th tick over the HQP",
        },
        "runs": [],
    }
    for rname in args.robots:
        for joint in args.joints:
            res = run(rname, joint, args.starts, args.duration, args.seed)
            out["runs"].append(res)
            s = res["summary"]
            print(f"== {rname} {res['anticipated']}: {json.dumps(s, indent=None)}")
            args.out.parent.mkdir(parents=True, exist_ok=True)
            atomic.write_json(args.out, out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
