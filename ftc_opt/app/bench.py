"""Benchmarks (not timed tests): per-call cost with medians and percentiles, machine named.

``ftc-opt bench indices`` writes ``results/bench/indices.json``, ``ftc-opt bench hqp``
``results/bench/hqp_tick.json``, ``ftc-opt bench detection`` ``results/bench/detection.json``
(what the observer adds to a tick), and ``ftc-opt bench solvers`` runs indices and hqp plus the
MPC solver benchmark, writes ``results/bench/solvers.json`` and refreshes the benchmark tables
of ``docs/timing.md`` when it wrote to the repository's ``results/bench``.
"""

from __future__ import annotations

import contextlib
import gc
import itertools
import json
import time
from collections.abc import Callable, Iterator
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from .. import atomic
from ..compiled import Mode
from ..errors import ShapeError
from ..indices import GfsIndex
from ..machine import machine_description
from ..model.robot import load_robot
from ..model.state import RobotState


@contextlib.contextmanager
def _gc_paused() -> Iterator[None]:
    """Python's cyclic garbage collector off (collected once before), as in the episode runner
    (``run_episode(pause_gc=True)``) and a real-time loop: otherwise a collection of the whole
    heap lands inside some timed call."""
    was = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def time_calls(fun: Callable[[], object], n: int = 2000, warmup: int = 200) -> dict[str, float]:
    """Time ``n`` calls one by one (wall time, the garbage collector paused); return median,
    p90, p99 and mean in microseconds."""
    for _ in range(warmup):
        fun()
    samples = np.empty(n)
    clock = time.perf_counter_ns
    with _gc_paused():
        for i in range(n):
            t0 = clock()
            fun()
            samples[i] = clock() - t0
    return {**percentiles(samples / 1e3), "mean_us": float(samples.mean() / 1e3)}


def percentiles(us: np.ndarray) -> dict[str, Any]:
    """Median, p90 and p99 (µs) and the count of a sample of times in microseconds."""
    return {
        "median_us": float(np.median(us)),
        "p90_us": float(np.percentile(us, 90)),
        "p99_us": float(np.percentile(us, 99)),
        "n": int(us.size),
    }


def bench_indices(
    robots: tuple[str, ...] = ("panda", "humanoid_arm"), n: int = 2000
) -> dict[str, Any]:
    """(a) numeric terms, (b) 𝓕 + exact gradient (compiled, buffer path), (c) 𝓕 + forward
    differences with Pinocchio (k + 1 evaluations, the paper's way), per robot."""
    out: dict[str, Any] = {"machine": machine_description()}
    for name in robots:
        robot = load_robot(name)
        rng = np.random.default_rng(0)
        q = robot.random_configuration(rng)
        qd = rng.normal(0.0, 0.5, robot.nq)
        xdd = rng.normal(0.0, 1.0, 3)
        st = RobotState(robot)
        index = GfsIndex(robot, [3])
        vm = GfsIndex(robot, [3], mode="vm", dynamics=index.dynamics)
        entry: dict[str, Any] = {
            "joints": robot.nq,
            "anticipated": [robot.joint_names[3]],
            "compiled": index.compiled,
            "numeric_terms": time_calls(partial(st.update, q, qd), n),
            "gfs_exact_grad": time_calls(partial(index.value_and_gradient, q, qd, xdd), n),
            "gfs_exact_grad_vm": time_calls(partial(vm.value_and_gradient, q, qd, xdd), n),
            "gfs_fd_grad": time_calls(partial(index.fd_gradient, st, q, qd, xdd), n // 4),
        }
        _, g_exact = index.value_and_gradient(q, qd, xdd)
        _, g_fd = index.fd_gradient(st, q, qd, xdd)
        entry["fd_vs_exact_max_abs_diff"] = float(np.abs(g_exact - g_fd).max())
        entry["speedup_exact_vs_fd"] = (
            entry["gfs_fd_grad"]["median_us"] / entry["gfs_exact_grad"]["median_us"]
        )
        out[name] = entry
    return out


def _path_states(robot_nq: int, home: np.ndarray, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """States along a smooth self-motion-like path around ``home`` (warm starts are realistic)."""
    t = np.arange(n) * 0.002
    w = np.linspace(0.5, 1.5, robot_nq)
    q = home + 0.1 * np.sin(np.outer(t, w))
    qd = 0.1 * w * np.cos(np.outer(t, w))
    return list(zip(q, qd, strict=True))


def bench_hqp_tick(
    robots: tuple[str, ...] = ("panda", "humanoid_arm"),
    backends: tuple[str, ...] | None = None,
    n: int = 2000,
    rounds: int = 5,
    assembly_mode: Mode = "auto",
) -> dict[str, Any]:
    """Whole HQP tick: RobotState.update + HierarchicalQP.compute (bounds, GFS residual and
    Jacobians, every level solved), per robot and QP backend, along a smooth path of states;
    also ``proxsuite_3levels`` (a third, joint-damping level), ``proxsuite_compiled``
    (:class:`~ftc_opt.control.hqp.CompiledGfsHqp`, the ``hqp_gfs`` method, its assembly built
    in ``assembly_mode``) and ``proxsuite_compiled_qp`` (the same with its closed forms off, so
    that every level goes to proxsuite); the compiled entries give ``closed_form_rate``, the
    fraction of ticks whose every level was solved in closed form.

    The variants take turns: the path is cut into ``rounds`` parts, and every variant runs one
    part before any runs the next (each keeping its own controller and warm starts along the
    whole path), so that a slow spell of the host falls on all of them rather than on one; the
    first 50 ticks of each variant are left out. The garbage collector is paused, as in the
    episode runner. Each entry has the wall time's percentiles (``median_us``, ``p90_us``,
    ``p99_us``) and the thread CPU time's median and p99 (``cpu_median_us``, ``cpu_p99_us``:
    what the host gave other processes during a tick is not in them)."""
    if isinstance(rounds, bool) or not isinstance(rounds, int) or rounds < 1:
        raise ShapeError(f"rounds must be an int ≥ 1, got {rounds!r}")
    if isinstance(n, bool) or not isinstance(n, int) or n < max(51, rounds):
        raise ShapeError(f"n must be an int ≥ max(51, rounds) ticks, got {n!r}")
    from ..control.hqp import CompiledGfsHqp, HierarchicalQP, HqpSettings, gfs_hqp
    from ..model.selection import JointSelection
    from ..qp import available_backends
    from ..trajectories import Regulation

    out: dict[str, Any] = {"machine": machine_description(), "rounds": rounds}
    for name in robots:
        robot = load_robot(name)
        st = RobotState(robot)
        index = GfsIndex(robot, [1])
        full = JointSelection.full(robot.nq)
        states = _path_states(robot.nq, robot.home, n)
        ref = Regulation(st.update(robot.home, np.zeros(robot.nq)).x + 0.005)(0.0)
        entry: dict[str, Any] = {}
        variants = [(b, b, HqpSettings()) for b in backends or tuple(available_backends())]
        # The same controller with a strict third (joint damping) level, the default before
        # results/tuning/hqp_campaign_unboxed: one QP more per tick.
        variants.append(("proxsuite_3levels", "proxsuite", HqpSettings(regularisation_level=True)))
        ctrls: dict[str, HierarchicalQP | CompiledGfsHqp] = {}
        for key, backend, settings in variants:
            ctrls[key] = gfs_hqp(robot, [1], settings, backend=backend, gfs_index=index)
        if "proxsuite" in ctrls:  # the default controller, its levels from one compiled function
            for key, closed_form in (
                ("proxsuite_compiled", True),
                ("proxsuite_compiled_qp", False),
            ):
                ctrls[key] = CompiledGfsHqp(
                    robot, [1], HqpSettings(), gfs_index=index, mode=assembly_mode,
                    closed_form=closed_form,
                )  # fmt: skip
        for ctrl in ctrls.values():
            ctrl.reset(robot.home)
        samples = {key: np.empty(len(states)) for key in ctrls}
        cpu_us = {key: np.empty(len(states)) for key in ctrls}
        qp_us = {key: np.empty(len(states)) for key in ctrls}
        found = dict.fromkeys(ctrls, 0)
        closed = dict.fromkeys(ctrls, 0)
        iters: dict[str, list[int]] = {key: [] for key in ctrls}
        clock, cpu = time.perf_counter_ns, time.thread_time_ns
        cuts = np.linspace(0, len(states), rounds + 1).astype(int)
        with _gc_paused():
            for lo, hi in itertools.pairwise(cuts):
                for key, ctrl in ctrls.items():
                    for i in range(lo, hi):
                        q, qd = states[i]
                        c0, t0 = cpu(), clock()
                        st.update(q, qd)
                        ctrl.compute(st, ref, full, 0.0)
                        t1, c1 = clock(), cpu()
                        samples[key][i] = (t1 - t0) / 1e3
                        cpu_us[key][i] = (c1 - c0) / 1e3
                        res = ctrl.last_result
                        assert res is not None
                        found[key] += res.found
                        closed[key] += all(lv.closed_form for lv in res.levels)
                        iters[key].append(sum(lv.iterations for lv in res.levels))
                        qp_us[key][i] = sum(lv.solve_us for lv in res.levels)
        for key, ctrl in ctrls.items():
            cpu_stats = percentiles(cpu_us[key][50:])
            entry[key] = {
                **percentiles(samples[key][50:]),
                "cpu_median_us": cpu_stats["median_us"],
                "cpu_p99_us": cpu_stats["p99_us"],
                "qp_solves_median_us": float(np.median(qp_us[key][50:])),
                "levels": len(ctrl.last_result.levels) if ctrl.last_result else 0,
                "success_rate": found[key] / len(states),
                "iterations_median": float(np.median(iters[key])),
            }
            if isinstance(ctrl, CompiledGfsHqp):
                entry[key]["closed_form_rate"] = closed[key] / len(states)
        entry["components"] = {
            "numeric_terms": time_calls(partial(st.update, robot.home, np.zeros(robot.nq)), n),
            "gfs_residual_and_jacobians": time_calls(
                partial(index.residual_and_jacobians, robot.home, np.zeros(robot.nq), np.zeros(3)),
                n,
            ),
        }
        out[name] = entry
    return out


def bench_detection(
    robots: tuple[str, ...] = ("panda", "humanoid_arm"), n: int = 2000
) -> dict[str, Any]:
    """What failure detection adds to a tick: the ``hqp_gfs`` tick alone and wrapped in an
    :class:`~ftc_opt.detection.ObservedController`, alternating tick by tick along the same path
    of states (so both see the same machine load; the garbage collector paused), and the
    observer and isolator updates alone. The path's states are not the motion the commanded
    torques produce, so the observer sees unexplained torques and the isolator declares and
    follows faults on most joints: the wrapped
    tick is its costly branch (an upper bound); ``isolator_update`` alone, at rest with zero
    residual, is its common, healthy branch."""
    from ..control.hqp import CompiledGfsHqp
    from ..detection import (
        EncoderSensor,
        FaultIsolator,
        MomentumObserver,
        ObservedController,
        SensorModel,
    )
    from ..model.selection import JointSelection
    from ..trajectories import Regulation

    out: dict[str, Any] = {"machine": machine_description()}
    sensing = SensorModel()
    for name in robots:
        robot = load_robot(name)
        st = RobotState(robot)
        index = GfsIndex(robot, [1])
        full = JointSelection.full(robot.nq)
        states = _path_states(robot.nq, robot.home, n)
        ref = Regulation(st.update(robot.home, np.zeros(robot.nq)).x + 0.005)(0.0)
        plain = CompiledGfsHqp(robot, [1], gfs_index=index)  # the hqp_gfs method's controller
        wrapped = ObservedController(CompiledGfsHqp(robot, [1], gfs_index=index), sensor=sensing)
        plain.reset(robot.home)
        wrapped.reset(robot.home)
        t_plain = np.empty(len(states))
        t_wrapped = np.empty(len(states))
        clock = time.perf_counter_ns
        with _gc_paused():
            for i, (q, qd) in enumerate(states):
                for ctrl, samples in ((plain, t_plain), (wrapped, t_wrapped)):
                    t0 = clock()
                    st.update(q, qd)
                    ctrl.compute(st, ref, full, 0.0)
                    samples[i] = (clock() - t0) / 1e3
        entry: dict[str, Any] = {}
        for key, samples in (("hqp_gfs", t_plain), ("hqp_gfs_observed", t_wrapped)):
            entry[key] = percentiles(samples[50:])
        entry["ratio_observed_over_plain_median"] = (
            entry["hqp_gfs_observed"]["median_us"] / entry["hqp_gfs"]["median_us"]
        )
        obs = MomentumObserver(
            robot, dt=sensing.dt, velocity_filter=sensing.velocity_alpha, differenced=True
        )
        iso = FaultIsolator(
            robot, dt=sensing.dt, velocity_filter=sensing.velocity_alpha, differenced=True
        )
        st.update(robot.home, np.zeros(robot.nq))
        tau = np.zeros(robot.nq)
        entry["components"] = {
            "observer_update": time_calls(partial(obs.update, st.q, st.qd, st.A, st.g, tau), n),
            "isolator_update": time_calls(
                partial(iso.update, 0.0, st.q, st.qd, obs.r, obs.tau_filtered, tau), n
            ),
            "encoder_sensor": time_calls(
                partial(
                    EncoderSensor(sensing).measure,
                    st.q,
                    st.qd,
                    np.zeros(robot.nq),
                    np.zeros(robot.nq),
                ),
                n,
            ),
        }
        out[name] = entry
    return out


def bench_solvers(
    out: Path, n: int = 2000, mpc_args: tuple[str, ...] = (), reuse_mpc: bool = False
) -> Path:
    """The solver timing report: indices (compiled and not), QP backends on the HQP tick, and
    the MPC per solver at N = 10 and 20 (``experiments/bench_mpc.py``), merged into
    ``<out>/solvers.json``; then the benchmark tables of the repository's docs are refreshed,
    when ``out`` is the repository's ``results/bench`` (:func:`refresh_bench_docs`)."""
    import subprocess
    import sys

    from .provenance import REPO_ROOT

    indices = bench_indices(n=n)
    write_json(indices, out / "indices.json")
    hqp = bench_hqp_tick(n=n)
    write_json(hqp, out / "hqp_tick.json")
    script = REPO_ROOT / "experiments" / "bench_mpc.py"
    mpc_path = out / "mpc.json"
    if script.exists() and not (reuse_mpc and mpc_path.exists()):
        subprocess.run([sys.executable, str(script), "--out", str(mpc_path), *mpc_args], check=True)
    mpc = json.loads(mpc_path.read_text()) if mpc_path.exists() else {}
    merged = {
        "machine": machine_description(),
        "indices": {k: v for k, v in indices.items() if k not in _STAMP},
        "hqp_tick": {k: v for k, v in hqp.items() if k not in _STAMP},
        "mpc": mpc.get("mpc", {}),
    }
    path = write_json(merged, out / "solvers.json")
    if _is_repository_bench(out, REPO_ROOT):
        pages = refresh_bench_docs(out)
        print(f"docs: refreshed {', '.join(p.name for p in pages) or 'nothing (unchanged)'}")
    else:
        print(f"docs: not refreshed ({out} is not the repository's results/bench)")
    return path


def refresh_bench_docs(out: Path, root: Path | None = None) -> list[Path]:
    """Refresh the ``bench/…`` tables of ``<root>/docs`` (the repository's by default) from
    ``out``, but only when ``out`` is ``<root>/results/bench``: benchmarks written elsewhere
    (``--out /tmp/x``) leave the docs alone, and no other table (campaigns, experiments) is
    rendered from a folder that lacks its files. Returns the pages changed."""
    from .provenance import REPO_ROOT
    from .report import update_docs

    root = REPO_ROOT if root is None else root
    docs = root / "docs"
    if not docs.is_dir() or not _is_repository_bench(out, root):
        return []
    return update_docs(docs, out.parent, prefix="bench/")


def _is_repository_bench(out: Path, root: Path) -> bool:
    return out.resolve() == (root / "results" / "bench").resolve()


_STAMP = ("machine", "commit", "dirty")  # file-level keys, not benchmark entries


def write_json(data: dict[str, Any], path: Path) -> Path:
    """Stamp the code's provenance (``commit``, ``dirty``) and write ``data`` atomically."""
    from .provenance import provenance

    return atomic.write_json(path, {**data, **provenance()})


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="ftc-opt bench", description=__doc__)
    ap.add_argument("name", choices=["indices", "hqp", "solvers", "detection"])
    ap.add_argument("--out", type=Path, default=Path("results/bench"))
    ap.add_argument("-n", type=int, default=2000)
    ap.add_argument(
        "--reuse-mpc",
        action="store_true",
        help="solvers: merge the existing results/bench/mpc.json instead of re-running it",
    )
    args = ap.parse_args(argv)
    if args.name == "solvers":
        print(f"wrote {bench_solvers(args.out, n=args.n, reuse_mpc=args.reuse_mpc)}")
        return 0
    if args.name == "detection":
        data = bench_detection(n=args.n)
        path = write_json(data, args.out / "detection.json")
        for robot, e in data.items():
            if robot == "machine":
                continue
            print(
                f"{robot}: hqp_gfs {e['hqp_gfs']['median_us']:.0f} µs, observed "
                f"{e['hqp_gfs_observed']['median_us']:.0f} µs median "
                f"({e['ratio_observed_over_plain_median']:.2f}x)"
            )
        print(f"wrote {path}")
        return 0
    if args.name == "hqp":
        data = bench_hqp_tick(n=args.n)
        path = write_json(data, args.out / "hqp_tick.json")
        for robot, e in data.items():
            if not isinstance(e, dict):  # machine, rounds
                continue
            for backend, b in e.items():
                if backend == "components":
                    continue
                print(
                    f"{robot} {backend}: tick median {b['median_us']:.0f} µs, "
                    f"p99 {b['p99_us']:.0f} µs, success {b['success_rate']:.3f}"
                )
        print(f"wrote {path}")
        return 0
    data = bench_indices(n=args.n)
    path = write_json(data, args.out / "indices.json")
    for robot, e in data.items():
        if robot == "machine":
            continue
        print(
            f"{robot}: numeric terms {e['numeric_terms']['median_us']:.1f} µs, "
            f"GFS+exact grad {e['gfs_exact_grad']['median_us']:.1f} µs "
            f"(p99 {e['gfs_exact_grad']['p99_us']:.1f}), "
            f"GFS+FD grad {e['gfs_fd_grad']['median_us']:.1f} µs, "
            f"ratio {e['speedup_exact_vs_fd']:.1f}x"
        )
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
