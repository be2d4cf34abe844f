"""What the campaign-tuning scripts share: the candidates' runs over robots, the per-robot result
files, and the rule that picks the winner.

A script defines its candidates (an ordered mapping, simplest or cheapest first) and a function
``run(candidate, robot, n)`` that returns ``{"survived": int, "halts": {"<cause>/<mode>": int},
...}`` over the first ``n`` scenarios of the ``tuning`` preset; :func:`main` does the rest. The
rule: the candidate with the most survived episodes over every robot wins, ties broken by fewer
``tracking_error`` halts, then by the candidates' order.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from ftc_opt import atomic
from ftc_opt.app.provenance import provenance
from ftc_opt.machine import machine_description

RULE = "most survived over every robot; then fewest tracking_error halts; then order"


def choose(
    data: Mapping[str, Mapping[str, Any]], robots: list[str], order: list[str]
) -> str | None:
    """The rule of the module docstring, over the candidates of ``order`` run on every robot."""
    full = [c for c in order if all(r in data.get(c, {}) for r in robots)]
    if not full:
        return None

    def key(c: str) -> tuple[int, int, int]:
        surv = sum(data[c][r]["survived"] for r in robots)
        track = sum(
            v for r in robots for k, v in data[c][r]["halts"].items() if k.startswith("tracking")
        )
        return (-surv, track, order.index(c))

    return min(full, key=key)


def merge_candidate(
    path: Path,
    name: str,
    entry: dict[str, Any],
    header: Mapping[str, Any],
    describe: Callable[[str], Any],
) -> None:
    """Add candidate ``name``'s ``entry`` to the robot file ``path`` (merged with the candidates
    it already holds, so one process per robot may run at once), written atomically with
    ``header``, each candidate's settings (``describe(name)``), the machine and provenance."""
    old = json.loads(path.read_text()) if path.exists() else {}
    data = old.get("candidates", {})
    data[name] = entry
    atomic.write_json(
        path,
        {
            "preset": "tuning",
            **header,
            "settings": {c: describe(c) for c in data},
            "candidates": data,
            "machine": machine_description(),
            **provenance(),
        },
    )


def main(
    doc: str,
    candidates: Mapping[str, Any],
    run: Callable[[str, str, int], dict[str, Any]],
    default_out: str,
    describe: Callable[[Any], Any] = repr,
) -> None:
    """Parse the command line (``--n``, ``--robot``, ``--candidate``, ``--out``), run the chosen
    candidates per robot into ``<out>/<robot>.json`` (merged with what the file already holds,
    so one process per robot may run at once), then write ``<out>/chosen.json`` over every robot
    file present. ``describe`` turns a candidate's settings into JSON."""
    ap = argparse.ArgumentParser(description=doc.split("\n")[0])
    ap.add_argument("--n", type=int, default=40)
    ap.add_argument("--robot", nargs="+", default=["humanoid_arm", "panda"])
    ap.add_argument("--candidate", nargs="+", default=list(candidates), choices=list(candidates))
    ap.add_argument("--out", type=Path, default=Path(default_out))
    args = ap.parse_args()
    atomic.check_output_dir(args.out)
    for robot in args.robot:
        path = args.out / f"{robot}.json"
        for cand in args.candidate:
            entry = run(cand, robot, args.n)
            print(cand, robot, entry, flush=True)
            merge_candidate(path, cand, entry, {"robot": robot}, lambda c: describe(candidates[c]))
    write_choice(args.out, list(candidates))


def write_choice(out: Path, order: list[str]) -> None:
    """``<out>/chosen.json``: the rule applied to every ``<out>/<robot>.json``."""
    per_robot = {
        p.stem: json.loads(p.read_text())["candidates"]
        for p in sorted(out.glob("*.json"))
        if p.stem != "chosen"
    }
    merged: dict[str, dict[str, Any]] = {}
    for robot, cands in per_robot.items():
        for cand, entry in cands.items():
            merged.setdefault(cand, {})[robot] = entry
    atomic.write_json(
        out / "chosen.json",
        {
            "rule": RULE,
            "robots": sorted(per_robot),
            "chosen": choose(merged, sorted(per_robot), order),
            "survived": {c: {r: e["survived"] for r, e in v.items()} for c, v in merged.items()},
            **provenance(),
        },
    )
