"""What the ``hqp_gfs`` tick would cost with its per-tick assembly compiled: a measurement.

The library's tick (``RobotState.update`` + ``HierarchicalQP.compute``) spends most of its time in
Python and NumPy between three compiled pieces (Pinocchio, the GFS Jacobians, proxsuite;
docs/timing.md). This script builds the alternative the HQP issue names, for the default preset
(levels hand > GFS, joint-limit and self-motion speed limits, proxsuite) with every joint
actuated as in ``ftc-opt bench hqp``: **one** CasADi function, generated as C, maps
(q, q̇, x_d, ẋ_d, ẍ_d) to the data of both levels' QPs,

    ẍ* = k_p (x_d − x) + k_v (ẋ_d − J q̇) + ẍ_d
    hand:  H₀ = JᵀJ + μ₁ I,          g₀ = −Jᵀ(ẍ* − J̇q̇) − μ₁ (−K_d q̇)
    GFS:   G = ½ T_p² D_q + T_p D_q̇,  c = −(α ẍ_f + T_p D_q q̇),  μ = μ_G max(‖G‖²_F, 10⁻¹²)
           H₁ = GᵀG + μ I,            g₁ = −Gᵀc − μ (−K_d q̇)
    both:  −τ_max − h ≤ A q̈ ≤ τ_max − h,  the joint-limit boxes (task and self-motion margins),
           the self-motion speed bounds of the anticipated joint,

and Python only hands the arrays to two proxsuite solves (the GFS level keeps J q̈ = J q̈₀ and
a box widened to contain q̈₀, as the library does) and forms τ = A q̈ + h within ±τ_max.

Both ticks run at every state of the bench's path, one after the other (the garbage collector
paused; thread CPU time and wall time per tick), and the file records their medians and p99,
the ratio, and the largest difference of their torques (the two assemblies round differently,
and the solver stops within its tolerance, so they agree to about 10⁻⁶ N m, not to the bit).
It is a measurement of a design, not a controller: limit relaxation, fallbacks, failed joints
and the iteration budget are the library's and are not reproduced here (every tick of the path
must be solved at the first attempt: the file records the rate, ``solved_rate``).

    python experiments/bench_compiled_tick.py [-n 2000] [--out results/bench/compiled_tick.json]
"""

from __future__ import annotations

import ftc_opt  # noqa: F401  # isort: skip  (first: it pins OpenBLAS's kernels, ftc_opt._blas)
import argparse
import gc
import time
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ftc_opt import atomic
from ftc_opt.app.bench import _path_states, percentiles
from ftc_opt.app.provenance import provenance
from ftc_opt.compiled import FastFunction, Mode
from ftc_opt.control.hqp import HqpSettings, gfs_hqp
from ftc_opt.control.hqp.limits import _bounds_function
from ftc_opt.indices import GfsIndex
from ftc_opt.machine import machine_description
from ftc_opt.model.robot import RobotModel, load_robot
from ftc_opt.model.selection import JointSelection
from ftc_opt.model.state import RobotState
from ftc_opt.qp import QpProblem, make_backend
from ftc_opt.trajectories import Regulation

ANTICIPATED = [1]  # as ftc-opt bench hqp


def assembly_function(robot: RobotModel, s: HqpSettings, index: GfsIndex) -> ca.Function:
    """(q, q̇, x_d, ẋ_d, ẍ_d) -> both levels' QP data and (A, h, J) (module docstring)."""
    k = robot.nq
    dyn = index.dynamics
    q, qd = dyn.q, dyn.qd
    xd, xdd_d, x_ref = ca.SX.sym("xd", 3), ca.SX.sym("xdd", 3), ca.SX.sym("x", 3)
    A, h, J, Jdqd, x = dyn.A, dyn.h, dyn.J, dyn.Jdqd, dyn.x
    xdd = s.task.kp * (x_ref - x) + s.task.kv * (xd - ca.mtimes(J, qd)) + xdd_d
    eye = ca.DM.eye(k)
    r_mu = -s.damping * qd
    d0 = xdd - Jdqd
    H0 = ca.mtimes(J.T, J) + s.task_levenberg * eye
    g0 = -ca.mtimes(J.T, d0) - s.task_levenberg * r_mu
    # D_q and D_q̇ are partial derivatives at a fixed ẍ* (GfsIndex.residual_and_jacobians)
    xdd_fixed = ca.SX.sym("xdd_fixed", 3)
    r = index.residual_expression(q, qd, xdd_fixed)
    Dq, Dqd = ca.jacobian(r, q), ca.jacobian(r, qd)
    r, Dq, Dqd = ca.substitute([r, Dq, Dqd], [xdd_fixed], [xdd])
    T = s.preview_time
    G = 0.5 * T * T * Dq + T * Dqd
    c = -(s.gfs_reduction * r + T * ca.mtimes(Dq, qd))
    mu = s.gfs_levenberg * ca.fmax(ca.sumsqr(G), 1e-12)
    H1 = ca.mtimes(G.T, G) + mu * eye
    g1 = -ca.mtimes(G.T, c) - mu * r_mu
    tau = ca.DM(robot.tau_max)
    lo, hi = -tau - h, tau - h
    a_brake = np.full(k, s.brake_acceleration)
    margins = (s.limit_margin, max(s.self_motion_margin, s.limit_margin))
    lb0, ub0, lb_sm, ub_sm = _bounds_function(robot, a_brake, s.limit_dt, margins)(q, qd)
    # SelfMotionSpeedLimit: every joint at self_motion_speed, the anticipated at anticipated_speed
    v = np.full(k, s.self_motion_speed)
    v[ANTICIPATED] = np.minimum(v[ANTICIPATED], s.anticipated_speed)
    v_ub = ca.fmax((ca.DM(v) - qd) / s.limit_dt, -s.brake_acceleration)
    v_lb = ca.fmin((-ca.DM(v) - qd) / s.limit_dt, s.brake_acceleration)
    lb1, ub1 = ca.fmax(lb0, ca.fmax(lb_sm, v_lb)), ca.fmin(ub0, ca.fmin(ub_sm, v_ub))
    outs = [H0, g0, A, lo, hi, lb0, ub0, H1, g1, lb1, ub1, J, h]
    names = ["H0", "g0", "A", "l", "u", "lb0", "ub0", "H1", "g1", "lb1", "ub1", "J", "h"]
    return ca.Function(
        f"hqp_gfs_tick_{robot.name}",
        [q, qd, x_ref, xd, xdd_d],
        [ca.densify(o) for o in outs],
        ["q", "qd", "x_d", "xd_d", "xdd_d"],
        names,
    )


class CompiledTick:
    """Both levels' data from one compiled call, then two proxsuite solves (module docstring)."""

    def __init__(
        self, robot: RobotModel, s: HqpSettings, index: GfsIndex, mode: Mode = "c"
    ) -> None:
        self.fun = FastFunction(assembly_function(robot, s, index), mode)
        self.inputs = self.fun.inputs
        H0, g0, A, lo, hi, lb0, ub0, H1, g1, lb1, ub1, J, h = self.fun.outputs
        k = robot.nq
        self.A, self.h, self.J, self.tau_max = A, h, J, robot.tau_max.copy()
        self.lb1, self.ub1 = lb1, ub1
        self.p0 = QpProblem(H0, g0, np.zeros((0, k)), np.zeros(0), A, lo, hi, lb0, ub0)
        self.p1 = QpProblem(H1, g1, np.zeros((3, k)), np.zeros(3), A, lo, hi, np.zeros(k),
                            np.zeros(k))  # fmt: skip
        self.b0, self.b1 = make_backend("proxsuite"), make_backend("proxsuite")
        self.neg_tau = -self.tau_max
        self.tau = np.zeros(k)
        self.found = 0

    def tick(self, q: np.ndarray, qd: np.ndarray, x_d: np.ndarray) -> np.ndarray:
        i = self.inputs
        i[0][:], i[1][:], i[2][:] = q, qd, x_d  # ẋ_d = ẍ_d = 0 (a regulation, as the bench)
        self.fun.evaluate()
        s0 = self.b0.solve(self.p0)
        z0 = s0.z
        p1 = self.p1
        p1.A[:] = self.J
        np.matmul(self.J, z0, out=p1.b)
        np.minimum(self.lb1, z0, out=p1.lb)
        np.maximum(self.ub1, z0, out=p1.ub)
        s1 = self.b1.solve(p1)
        self.found += s0.found and s1.found
        tau = self.tau
        np.matmul(self.A, s1.z, out=tau)
        tau += self.h
        np.maximum(tau, self.neg_tau, out=tau)
        np.minimum(tau, self.tau_max, out=tau)
        return tau


def measure(robot_name: str, n: int) -> dict[str, Any]:
    """Both ticks at every state of the path, one after the other (module docstring)."""
    robot = load_robot(robot_name)
    k = robot.nq
    s = HqpSettings()
    st = RobotState(robot)
    index = GfsIndex(robot, ANTICIPATED)
    states = _path_states(k, robot.home, n)
    ref = Regulation(st.update(robot.home, np.zeros(k)).x + 0.005)(0.0)
    full = JointSelection.full(k)
    lib = gfs_hqp(robot, ANTICIPATED, s, gfs_index=index)
    lib.reset(robot.home)
    comp = CompiledTick(robot, s, index)
    comp.tick(robot.home, np.zeros(k), ref.x)  # a first call outside the timing, as reset's
    comp.found = 0
    wall = {key: np.empty(n) for key in ("library", "compiled")}
    cpu = {key: np.empty(n) for key in ("library", "compiled")}
    diff = np.empty(n)
    lib_found = 0
    clock, tcpu = time.perf_counter_ns, time.thread_time_ns
    gc.collect()
    gc.disable()
    try:
        for i, (q, qd) in enumerate(states):
            c0, t0 = tcpu(), clock()
            st.update(q, qd)
            tau_lib = lib.compute(st, ref, full, 0.0)
            t1, c1 = clock(), tcpu()
            wall["library"][i], cpu["library"][i] = (t1 - t0) / 1e3, (c1 - c0) / 1e3
            assert lib.last_result is not None
            lib_found += lib.last_result.found
            c0, t0 = tcpu(), clock()
            tau_c = comp.tick(q, qd, ref.x)
            t1, c1 = clock(), tcpu()
            wall["compiled"][i], cpu["compiled"][i] = (t1 - t0) / 1e3, (c1 - c0) / 1e3
            diff[i] = float(np.abs(tau_c - tau_lib).max())
    finally:
        gc.enable()
    out: dict[str, Any] = {}
    for key in wall:
        w, c = percentiles(wall[key][50:]), percentiles(cpu[key][50:])
        out[key] = {**w, "cpu_median_us": c["median_us"], "cpu_p99_us": c["p99_us"]}
    out["ratio_compiled_over_library"] = {
        "median": out["compiled"]["median_us"] / out["library"]["median_us"],
        "cpu_median": out["compiled"]["cpu_median_us"] / out["library"]["cpu_median_us"],
    }
    out["max_abs_torque_difference_Nm"] = float(diff.max())
    out["solved_rate"] = {"library": lib_found / n, "compiled": comp.found / n}
    # CasADi operations of the function (its n_instructions), not machine instructions
    out["compiled_function_instructions"] = int(comp.fun.symbolic.n_instructions())
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("-n", type=int, default=2000, help="ticks per robot (the first 50 left out)")
    ap.add_argument("--robots", default="panda,humanoid_arm")
    ap.add_argument("--out", type=Path, default=Path("results/bench/compiled_tick.json"))
    args = ap.parse_args()
    data: dict[str, Any] = {
        "what": "hqp_gfs tick, library against one compiled assembly (experiments/"
        "bench_compiled_tick.py), alternating per state, garbage collector paused",
        "machine": machine_description(),
        "ticks": args.n,
    }
    for name in args.robots.split(","):
        data[name] = e = measure(name, args.n)
        print(
            f"{name}: library {e['library']['median_us']:.0f} / p99 {e['library']['p99_us']:.0f}"
            f" µs, compiled {e['compiled']['median_us']:.0f} / p99 {e['compiled']['p99_us']:.0f}"
            f" µs (wall; ratio {e['ratio_compiled_over_library']['median']:.2f}), max |Δτ| "
            f"{e['max_abs_torque_difference_Nm']:.1e} N m, solved {e['solved_rate']}"
        )
    atomic.write_json(args.out, {**data, **provenance()})
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
