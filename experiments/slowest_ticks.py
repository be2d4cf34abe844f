"""Replay the campaign episodes whose slowest tick passed the bound: is it the controller's work?

For every episode of ``--method`` in ``results/campaigns/<campaign>/episodes`` whose recorded
slowest tick (thread CPU time, else wall time) is above ``--bound`` ms, the episode is run again
(same scenario, same code path as the campaign) and the three slowest ticks of the replay are
recorded with their time, wall and CPU time and what the HQP did there (status, and per level
its iterations, solve time and status). A slow tick that the replay does not reproduce came
from the host; one that it does is the controller's.

    python experiments/slowest_ticks.py [--campaign standard] [--method hqp_gfs] [--bound 5]

Writes ``results/campaigns/<campaign>/slowest_ticks_<method>.json``.
"""

from __future__ import annotations

import ftc_opt  # noqa: F401  # isort: skip  (first: it pins OpenBLAS's kernels, ftc_opt._blas)
import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from ftc_opt import atomic
from ftc_opt.app.campaign.episode import ScenarioRun, campaign_robot
from ftc_opt.app.methods import make_controller
from ftc_opt.app.provenance import provenance
from ftc_opt.campaign.distribution import Scenario
from ftc_opt.control.hqp import CompiledGfsHqp, HierarchicalQP, HqpResult
from ftc_opt.machine import machine_description


def replay(record: dict[str, Any]) -> dict[str, Any]:
    """The replay's three slowest ticks (by CPU time) of one episode record."""
    sc = Scenario.from_dict(record["scenario"])
    robot = campaign_robot(sc.robot)
    setup = ScenarioRun.of(robot, sc)
    ctrl = make_controller(robot, record["method"], list(sc.anticipated))
    results: list[HqpResult | None] = []  # one per control tick (reset's warm-up is not one)
    compute = ctrl.compute

    def logged(*args: Any) -> Any:
        out = compute(*args)
        results.append(
            ctrl.last_result if isinstance(ctrl, HierarchicalQP | CompiledGfsHqp) else None
        )
        return out

    ctrl.compute = logged  # type: ignore[method-assign]
    res = setup.run(ctrl, None, setup.sensor)
    assert res.tick_cpu_us is not None
    slowest = []
    for i in np.argsort(res.tick_cpu_us)[-3:][::-1]:
        entry: dict[str, Any] = {
            "tick": int(i),
            "t": float(res.t[i]),
            "cpu_ms": float(res.tick_cpu_us[i]) / 1e3,
            "wall_ms": float(res.tick_us[i]) / 1e3,
        }
        hqp = results[i] if i < len(results) else None
        if hqp is not None:
            entry["status"] = hqp.status.value
            entry["levels"] = [
                {
                    "name": lv.name,
                    "iterations": lv.iterations,
                    "solve_ms": lv.solve_us / 1e3,
                    "code": lv.code.value,
                }
                for lv in hqp.levels
            ]
        slowest.append(entry)
    return {
        "scenario_id": record["scenario_id"],
        "robot": record["robot"],
        "recorded": record["timing"]["tick_us"],
        "replay_survived": bool(res.completed),
        "recorded_survived": bool(record["outcome"]["survived"]),
        "replay_slowest": slowest,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--campaign", default="standard")
    ap.add_argument("--method", default="hqp_gfs")
    ap.add_argument("--bound", type=float, default=5.0, help="ms")
    ap.add_argument("--results", type=Path, default=Path("results"))
    args = ap.parse_args()
    folder = args.results / "campaigns" / args.campaign
    out: dict[str, Any] = {"campaign": args.campaign, "method": args.method, "bound_ms": args.bound}
    episodes = []
    for path in sorted((folder / "episodes").glob("*.json")):
        rec = json.loads(path.read_text())
        if rec["method"] != args.method:
            continue
        tick = rec["timing"]["tick_us"]
        worst = tick.get("cpu_max") if tick.get("cpu_max") is not None else tick.get("max")
        if worst is not None and worst / 1e3 > args.bound:
            episodes.append(replay(rec))
            print(episodes[-1]["scenario_id"], episodes[-1]["replay_slowest"][0], flush=True)
    out["episodes"] = episodes
    out["machine"] = machine_description()
    atomic.write_json(folder / f"slowest_ticks_{args.method}.json", {**out, **provenance()})


if __name__ == "__main__":
    main()
