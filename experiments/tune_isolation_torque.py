"""Choose the isolator's lock and unheld windows with joint torque sensors, on `tuning` only.

Each candidate :class:`~ftc_opt.detection.IsolationSettings` (the defaults of
:data:`~ftc_opt.detection.TORQUE_SENSOR_ISOLATION` with ``lock_ticks`` and ``unheld_ticks``
changed) runs the first ``--n`` scenarios of the `tuning` preset (seed 1, never `standard`) per
robot with ``hqp_gfs`` under ``observer_torque`` detection, and the episode records are
summarised as the campaign's detection summary is (:func:`detection_summary`).

The rule: a candidate is admissible when it has no false alarm, no detection of a healthy joint
during another's failure, at least as many free-swinging and locked failures isolated (right
joint, right mode) as the settings without the unheld test (``no_unheld``, first in the order)
and at least as many survived episodes, over both robots. Among the admissible ones the smallest
worst median isolation delay over (robot, free / locked) wins, ties broken by the smallest mean
of those medians, then by the order (``no_unheld`` first, then the longer windows). The mean was
added after the second pass (``results/tuning/isolation_torque_second_pass``, where
``no_unheld`` was named ``current``): the worst median, the locked joints' 21 ms, which no
unheld window changes, tied it with both unheld windows, and the order alone then kept it.

    python experiments/tune_isolation_torque.py [--n 60] [--robot humanoid_arm panda]
        [--candidate NAME ...] [--out results/tuning/isolation_torque]

Writes ``<out>/<robot>.json`` (one process per robot may run at once; each file is merged with
what it already holds) with, per candidate, the detection summary of its episodes and the
survived count, and ``<out>/chosen.json`` with the rule applied to the robot files present.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

from campaign_tuning import merge_candidate

from ftc_opt import atomic
from ftc_opt.app.campaign.detection import detection_summary
from ftc_opt.app.campaign.episode import campaign_robot, run_campaign_episode
from ftc_opt.app.provenance import provenance
from ftc_opt.campaign.distribution import PRESETS
from ftc_opt.campaign.sampling import sample_scenario
from ftc_opt.detection import TORQUE_SENSOR_ISOLATION, IsolationSettings

METHOD = "hqp_gfs"
MODES = ("free", "locked")


def _candidate(lock_ticks: int, unheld_ticks: int) -> IsolationSettings:
    return dataclasses.replace(
        TORQUE_SENSOR_ISOLATION, lock_ticks=lock_ticks, unheld_ticks=unheld_ticks
    )


CANDIDATES: dict[str, IsolationSettings] = {
    "no_unheld": _candidate(10, 0),
    "unheld_5": _candidate(10, 5),
    "unheld_3": _candidate(10, 3),
    "lock_8_unheld_3": _candidate(8, 3),
    "lock_6_unheld_3": _candidate(6, 3),
}


def run_candidate(name: str, robot_name: str, n: int) -> dict[str, Any]:
    """The detection summary and survival of one candidate over ``n`` tuning scenarios."""
    robot = campaign_robot(robot_name)
    records = []
    for i in range(n):
        sc = sample_scenario(PRESETS["tuning"], robot, i)
        records.append(run_campaign_episode(sc, METHOD, "observer_torque", CANDIDATES[name]))
    summary = detection_summary(records)
    modes = summary["robots"].get(robot_name, {})
    return {
        "survived": sum(r["outcome"]["survived"] for r in records),
        "episodes": n,
        "isolated": {
            m: round(modes[m]["isolation_rate"] * modes[m]["n"]) for m in MODES if m in modes
        },
        "failures": {m: modes[m]["n"] for m in MODES if m in modes},
        "median_delay_ms": {m: modes[m]["delay_ms"]["median"] for m in MODES if m in modes},
        "false_alarms": summary["false_alarms"],
        "wrong_joint": summary["wrong_joint"],
        "detection": summary,
    }


def choose(data: dict[str, dict[str, Any]], robots: list[str], order: list[str]) -> str | None:
    """The rule of the module docstring over the candidates run on every robot."""
    full = [c for c in order if all(r in data.get(c, {}) for r in robots)]
    if "no_unheld" not in full:
        return None

    def total(c: str, key: str) -> int:
        if key == "isolated":
            return sum(v for r in robots for v in data[c][r]["isolated"].values())
        return sum(int(data[c][r][key]) for r in robots)

    def admissible(c: str) -> bool:
        return (
            total(c, "false_alarms") == 0
            and total(c, "wrong_joint") == 0
            and total(c, "isolated") >= total("no_unheld", "isolated")
            and total(c, "survived") >= total("no_unheld", "survived")
        )

    def worst_delay(c: str) -> float:
        return max(
            (v for r in robots for v in data[c][r]["median_delay_ms"].values() if v is not None),
            default=float("inf"),
        )

    def mean_delay(c: str) -> float:
        xs = [v for r in robots for v in data[c][r]["median_delay_ms"].values() if v is not None]
        return sum(xs) / len(xs) if xs else float("inf")

    ok = [c for c in full if admissible(c)]
    return min(ok, key=lambda c: (worst_delay(c), mean_delay(c), order.index(c))) if ok else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=60)
    ap.add_argument("--robot", nargs="+", default=["humanoid_arm", "panda"])
    ap.add_argument("--candidate", nargs="+", default=list(CANDIDATES), choices=list(CANDIDATES))
    ap.add_argument("--out", type=Path, default=Path("results/tuning/isolation_torque"))
    ap.add_argument(
        "--choose-only", action="store_true", help="apply the rule to the files present only"
    )
    args = ap.parse_args()
    atomic.check_output_dir(args.out)
    settings = {c: dataclasses.asdict(s) for c, s in CANDIDATES.items()}
    for robot in [] if args.choose_only else args.robot:
        path = args.out / f"{robot}.json"
        for cand in args.candidate:
            entry = run_candidate(cand, robot, args.n)
            brief = {k: v for k, v in entry.items() if k != "detection"}
            print(cand, robot, brief, flush=True)
            header = {"robot": robot, "method": METHOD, "detection": "observer_torque"}
            merge_candidate(path, cand, entry, header, settings.__getitem__)
    files = {p.stem: json.loads(p.read_text()) for p in sorted(args.out.glob("*.json"))}
    files.pop("chosen", None)
    robots = sorted(files)
    by_cand: dict[str, dict[str, Any]] = {}
    for r, f in files.items():
        for c, e in f["candidates"].items():
            by_cand.setdefault(c, {})[r] = e
    atomic.write_json(
        args.out / "chosen.json",
        {
            "rule": (
                "no false alarm and no wrong joint; free+locked isolated and survived at least "
                "as no_unheld, over every robot; then the smallest worst median "
                "isolation delay over (robot, free/locked); then the smallest mean of those "
                "medians; then order"
            ),
            "robots": robots,
            "order": list(CANDIDATES),
            "chosen": choose(by_cand, robots, list(CANDIDATES)),
            **provenance(),
        },
    )


if __name__ == "__main__":
    main()
