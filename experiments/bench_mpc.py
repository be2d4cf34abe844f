"""MPC solve times per solver at N = 10 and N = 20 (writes results/bench/mpc.json).

Realistic, warm-started states: the humanoid arm's ``fast_motion`` episode (three quick hand moves,
shoulder roll q2 failing at 0.5 s) is run once with the ``hqp_gfs`` controller and its state is
recorded every 20 ms (the MPC's 50 Hz). Each solver then replays that state sequence in order,
warm-started by shifting its own previous solution, with the true hand trajectory over the
horizon and the true actuation (q2 at zero torque during the failure). Per solver and N: median
and p99 of the wall time of :meth:`GfsMPC.solve` (bounds, warm start, solver, read-out), median
iterations, success rate (solver converged; for RTI: the one step was taken) and usable rate
(a finite, feasible plan, converged or not). SQP-type solvers are also timed in real-time-
iteration mode (``<solver>+rti``), and the fastest configuration once more on CasADi's virtual
machine instead of compiled C (``compiled`` section).

    python experiments/bench_mpc.py [--solves 60] [--budget 90] [--solvers ipopt gn-hpipm ...]
"""

from __future__ import annotations

import ftc_opt  # noqa: F401  # isort: skip  (first: it pins OpenBLAS's kernels, ftc_opt._blas)
import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

from ftc_opt import atomic
from ftc_opt.app.experiments import SCENARIOS
from ftc_opt.app.methods import make_controller, symbolic_dynamics
from ftc_opt.app.provenance import provenance
from ftc_opt.indices import GfsIndex
from ftc_opt.machine import machine_description
from ftc_opt.model.robot import load_robot
from ftc_opt.model.selection import JointSelection
from ftc_opt.mpc import GfsMPC, available_solvers
from ftc_opt.simulation import FailureSchedule, hand_position, run_episode

ROBOT = "humanoid_arm"
SCENARIO = "fast_motion"
ANTICIPATED = 1  # shoulder roll q2, the failing joint (as in the experiments)
PERIOD = 0.02  # s between solves (50 Hz)
SOURCE = "mpc_gfs"  # controller whose episode provides the states ("hqp_gfs" or "mpc_gfs")


def _mpc_controller(robot: Any) -> Any:
    """The mpc_gfs controller (gn-hpipm, RTI, every 10th tick, over the HQP)."""
    from ftc_opt.app.methods import gains_for
    from ftc_opt.mpc import MpcController

    g = gains_for(robot)
    dyn = symbolic_dynamics(robot)
    index = GfsIndex(robot, [ANTICIPATED], dynamics=dyn)
    return MpcController(robot, [ANTICIPATED], gains=g.task, hqp_settings=g.hqp, gfs_index=index)


def recorded_states(n: int) -> dict[str, Any]:
    """States of an hqp_gfs episode every PERIOD s: t, q, q̇, failed joints, trajectory."""
    robot = load_robot(ROBOT)
    sc = SCENARIOS[SCENARIO]
    jn = robot.joint_names[sc.failing_joint]
    ctl = make_controller(robot, "hqp_gfs", [jn]) if SOURCE == "hqp_gfs" else _mpc_controller(robot)
    x0 = hand_position(robot, robot.home)
    traj = sc.trajectory(x0)
    sched = FailureSchedule.single(robot, [jn], sc.t_fail, sc.t_recover)
    if hasattr(ctl, "set_trajectory"):
        ctl.set_trajectory(traj)
    res = run_episode(robot, ctl, traj, sched, min(sc.duration, n * PERIOD + 0.1), progress=False)
    step = round(PERIOD * res.control_rate)
    idx = np.arange(0, res.t.size, step)[:n]
    return {
        "robot": robot,
        "trajectory": traj,
        "t": res.t[idx],
        "q": res.q[idx],
        "qd": res.qd[idx],
        "failed": [tuple(np.nonzero(res.failed[i])[0]) for i in idx],
        "completed": res.completed,
    }


def bench_solver(
    states: dict[str, Any],
    solver: str,
    N: int,
    rti: bool,
    budget_s: float,
    mode: str = "auto",
    **options: Any,
) -> dict[str, Any]:
    """Replay the states through one solver configuration; return the statistics."""
    robot = states["robot"]
    k = robot.nq
    mpc = GfsMPC(
        robot,
        [ANTICIPATED],
        N=N,
        dt=0.05,
        solver=solver,
        rti=rti,
        mode=mode,  # type: ignore[arg-type]
        dynamics=symbolic_dynamics(robot),
        **options,
    )
    times, iters, found, usable = [], [], [], []
    wall0 = time.perf_counter()
    rows = zip(states["t"], states["q"], states["qd"], states["failed"], strict=True)
    for t, q, qd, failed in rows:
        res = mpc.solve(q, qd, states["trajectory"], JointSelection(k, failed), float(t))
        times.append(res.solve_ms)
        iters.append(res.iterations)
        found.append(res.found)
        usable.append(res.usable)
        if time.perf_counter() - wall0 > budget_s:
            break
    ms = np.asarray(times)
    return {
        "median_ms": float(np.median(ms)),
        "p99_ms": float(np.percentile(ms, 99)),
        "mean_ms": float(ms.mean()),
        "iterations": float(np.median(iters)),
        "success_rate": float(np.mean(found)),
        "usable_rate": float(np.mean(usable)),
        "n": int(ms.size),
        "compiled": mpc.compiled,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--solves", type=int, default=60, help="states replayed per configuration")
    ap.add_argument("--budget", type=float, default=90.0, help="max seconds per configuration")
    ap.add_argument("--solvers", nargs="*", default=None, help="default: every available one")
    ap.add_argument("--horizons", nargs="*", type=int, default=[10, 20])
    ap.add_argument("--out", type=Path, default=Path("results/bench/mpc.json"))
    args = ap.parse_args()
    solvers = args.solvers or available_solvers()
    states = recorded_states(args.solves)
    robot = states["robot"]
    # compile (or load) the stage functions once, outside every timing
    GfsIndex(robot, [ANTICIPATED], dynamics=symbolic_dynamics(robot))
    GfsMPC(robot, [ANTICIPATED], N=5, solver="ipopt", dynamics=symbolic_dynamics(robot))
    out: dict[str, Any] = {
        "machine": machine_description(),
        **provenance(),
        "robot": ROBOT,
        "anticipated": [robot.joint_names[ANTICIPATED]],
        "states_completed": states["completed"],
        "states": (
            f"{SCENARIO} episode of {SOURCE}, one state every {PERIOD * 1e3:.0f} ms, "
            f"t = {states['t'][0]:.2f}..{states['t'][-1]:.2f} s "
            f"(q2 fails at {SCENARIOS[SCENARIO].t_fail} s)"
        ),
        "dt": 0.05,
        "notes": (
            "solve_ms is the wall time of GfsMPC.solve; '+rti' = one SQP iteration per call; "
            "success_rate: solver converged (RTI: step taken); usable_rate: finite plan meeting "
            "the constraints to USABLE_TOLERANCE (0.05 N m)"
        ),
        "mpc": {},
    }
    for N in args.horizons:
        table: dict[str, Any] = {}
        for solver in solvers:
            variants = [False, True] if solver.startswith(("sqp-", "gn-")) else [False]
            for rti in variants:
                key = solver + ("+rti" if rti else "")
                try:
                    row = bench_solver(states, solver, N, rti, args.budget)
                except Exception as exc:  # a solver that cannot be built is reported, not fatal
                    row = {"error": str(exc).splitlines()[0][:200]}
                table[key] = row
                if "error" in row:
                    print(f"N={N:2d} {key:18s} error: {row['error']}")
                else:
                    print(
                        f"N={N:2d} {key:18s} median {row['median_ms']:8.2f} ms  "
                        f"p99 {row['p99_ms']:8.2f} ms  it {row['iterations']:5.1f}  "
                        f"success {row['success_rate']:.2f}  usable {row['usable_rate']:.2f}  "
                        f"(n={row['n']})",
                        flush=True,
                    )
        out["mpc"][f"N{N}"] = table
        ok = {k: v for k, v in table.items() if "median_ms" in v and v["usable_rate"] >= 0.9}
        if ok:
            best = min(ok, key=lambda s: ok[s]["median_ms"])
            out.setdefault("best", {})[f"N{N}"] = {"solver": best, **ok[best]}
    # compiled C against CasADi's virtual machine, for the fastest N = 10 configuration
    if "best" in out and "N10" in out["best"]:
        key = out["best"]["N10"]["solver"]
        solver, rti = key.replace("+rti", ""), key.endswith("+rti")
        vm = bench_solver(states, solver, 10, rti, args.budget, mode="vm")
        out["compiled"] = {
            "configuration": f"{key}, N = 10",
            "c_median_ms": out["best"]["N10"]["median_ms"],
            "vm_median_ms": vm["median_ms"],
            "vm_p99_ms": vm["p99_ms"],
            "speedup": vm["median_ms"] / out["best"]["N10"]["median_ms"],
        }
        print(f"compiled vs VM ({key}, N=10): {out['compiled']}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic.write_json(args.out, out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
