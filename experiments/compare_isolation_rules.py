"""Judge changes to the isolator's rules on `tuning` only: each variant against the code before.

Each variant is the `tuning` campaign (seed 1, never `standard`) run with the observer or with
torque sensors at the commit that holds the variant's code,

    ftc-opt --out DIR campaign run tuning --detection observer --methods hqp_gfs,mpc_gfs
    ftc-opt --out DIR campaign summary tuning_observer

and this script reads each campaign folder's committed ``episodes.jsonl`` (the detection figures
are rebuilt from its lines: :func:`~ftc_opt.app.campaign.detection.record_from_line`).

The rule: a variant is adopted when, against the baseline (the first folder), its false alarms
and detections of a healthy joint during another's failure are not worse (below), no (robot,
mode) has fewer failures isolated (right joint, right mode, at the end of the failure's window),
and survival is not worse (below). The same rule, with everything judged by count, chose
``unheld_ticks`` (``experiments/tune_isolation_torque.py``).

Survival has two forms (``--survival``):

* ``count`` (the rule until 2026-12-17): no (method, robot) with fewer episodes survived;
* ``paired`` (the default since, decided before the judgement it was first used for): the
  episodes of both runs are paired by (method, robot, scenario), and of the pairs whose outcome
  differs, L are survived by the baseline only and W by the variant only. Survival is worse when
  the one-sided sign test rejects "a flip is as likely either way" at α = 0.05, in one
  (method, robot) or over all of them pooled: P(X ≥ L) < α for X ~ Binomial(L + W, 1/2). With
  torque sensors most flips are chaos (the first detection at the same tick in both runs:
  results/tuning/isolation_wide/active_probe_torque_flips.json), and a count per cell is
  decided by one or two of them; the test loses a cell at 5 of 5 flips, 7 of 8, 9 of 11, and
  never with 4 flips or fewer. With five tests (four cells and the pool) a variant that is truly
  no worse is dropped more often than one time in twenty: the rule leans towards the baseline.

False alarms and wrong-joint detections have two forms too (``--spurious``):

* ``count`` (the rule until 2026-12-17): no more false alarms and no more wrong-joint detections
  over all episodes, each by its total;
* ``paired`` (the default since, decided after ``restart_on_release`` lost on `tuning_wide` by
  one wrong-joint detection, 6 -> 7, against 52 false alarms fewer, and before the judgement
  on a fresh set it was first used for): both are a healthy joint announced failed, so they are
  counted together as *spurious announcements* per episode. Pairing the episodes as above, L
  have more of them with the variant and W fewer; they are worse when the total over all
  episodes is larger, or when the one-sided sign test P(X ≥ L) < α rejects "more or fewer is as
  likely either way" in one (method, robot) or pooled. The total is still a strict count, but
  of both kinds over every episode: one wrong-joint detection more in one episode is offset by
  false alarms fewer in another, which the two separate counts did not allow.

    python experiments/compare_isolation_rules.py --out FILE BASELINE=DIR VARIANT=DIR ...

Writes FILE with, per variant, those counts, the episodes' commits and the verdict.
"""

from __future__ import annotations

import argparse
import math
from collections import Counter
from pathlib import Path
from typing import Any

from ftc_opt import atomic
from ftc_opt.app.campaign.detection import failure_events, false_alarms, record_from_line
from ftc_opt.app.campaign.summary import episode_lines
from ftc_opt.app.provenance import provenance


def figures(folder: Path) -> dict[str, Any]:
    """Counts of one campaign folder: isolated failures per robot and mode (all, observable),
    false alarms, wrong-joint detections, survived episodes per method and robot."""
    lines = episode_lines(folder)
    isolated: Counter[str] = Counter()
    observable: Counter[str] = Counter()
    failures: Counter[str] = Counter()
    survived: Counter[str] = Counter()
    n_false = n_wrong = 0
    for line in lines:
        rec = record_from_line(line)
        for ev in failure_events(rec):
            key = f"{ev['robot']}/{ev['mode']}"
            failures[key] += 1
            isolated[key] += ev["isolated"]
            observable[key] += ev["isolated"] and ev["observable"]
        f, w, _ = false_alarms(rec)
        n_false += f
        n_wrong += w
        survived[f"{line['method']}/{line['robot']}"] += bool(line["survived"])
    return {
        "episodes": len(lines),
        "episode_commits": sorted({str(x["commit"]) for x in lines}),
        "failures": dict(sorted(failures.items())),
        "isolated": dict(sorted(isolated.items())),
        "isolated_observable": dict(sorted(observable.items())),
        "false_alarms": n_false,
        "wrong_joint": n_wrong,
        "survived": dict(sorted(survived.items())),
    }


ALPHA = 0.05
"""Level of the one-sided sign tests of the ``paired`` survival and spurious-announcement
rules."""


def sign_test(losses: int, wins: int) -> float:
    """P(X ≥ losses) for X ~ Binomial(losses + wins, 1/2): the one-sided p-value of "a flip is
    as likely either way" when ``losses`` of the flips went against the variant (1 without
    flips)."""
    n = losses + wins
    return sum(math.comb(n, i) for i in range(losses, n + 1)) / 2**n


def episodes(folder: Path) -> dict[tuple[str, str, str], dict[str, Any]]:
    """The episode lines of a campaign folder by (method, robot, scenario id), each once."""
    out = {}
    for line in episode_lines(folder):
        key = (line["method"], line["robot"], line["scenario_id"])
        if key in out:
            raise SystemExit(f"{folder}: episode {key} appears twice")
        out[key] = line
    return out


def outcomes(folder: Path) -> dict[tuple[str, str, str], bool]:
    """Survival of every episode of a campaign folder by (method, robot, scenario id)."""
    return {key: bool(line["survived"]) for key, line in episodes(folder).items()}


def spurious(folder: Path) -> dict[tuple[str, str, str], int]:
    """False alarms plus wrong-joint detections of every episode of a campaign folder, by
    (method, robot, scenario id)."""
    out = {}
    for key, line in episodes(folder).items():
        f, w, _ = false_alarms(record_from_line(line))
        out[key] = f + w
    return out


def more_or_fewer(
    variant: dict[tuple[str, str, str], int], base: dict[tuple[str, str, str], int]
) -> dict[str, dict[str, Any]]:
    """Per (method, robot) and pooled (``all``): the episodes with more spurious announcements
    with the variant (L) and with fewer (W), the sign test's p-value of L, and both totals."""
    if variant.keys() != base.keys():
        raise SystemExit("the two campaigns hold different episodes: they cannot be paired")
    counts: dict[str, list[int]] = {"all": [0, 0, 0, 0]}
    for key in sorted(base):
        cell = counts.setdefault(f"{key[0]}/{key[1]}", [0, 0, 0, 0])
        for c in (cell, counts["all"]):
            c[2] += base[key]
            c[3] += variant[key]
            if variant[key] != base[key]:
                c[0 if variant[key] > base[key] else 1] += 1
    return {
        k: {"more": lo, "fewer": w, "p": sign_test(lo, w), "baseline": b, "variant": v}
        for k, (lo, w, b, v) in counts.items()
    }


def flips(
    variant: dict[tuple[str, str, str], bool], base: dict[tuple[str, str, str], bool]
) -> dict[str, dict[str, Any]]:
    """Per (method, robot) and pooled (``all``): the flips against the baseline (L survived by
    the baseline only, W by the variant only) and the sign test's p-value of L."""
    if variant.keys() != base.keys():
        raise SystemExit(
            f"the two campaigns hold different episodes ({len(base.keys() - variant.keys())} "
            f"only in the baseline, {len(variant.keys() - base.keys())} only in the variant): "
            "they cannot be paired"
        )
    counts: dict[str, list[int]] = {"all": [0, 0]}
    for key in sorted(base):
        cell = counts.setdefault(f"{key[0]}/{key[1]}", [0, 0])
        if base[key] != variant[key]:
            side = 0 if base[key] else 1
            cell[side] += 1
            counts["all"][side] += 1
    return {
        k: {"baseline_only": lo, "variant_only": w, "p": sign_test(lo, w)}
        for k, (lo, w) in counts.items()
    }


def verdict(
    variant: dict[str, Any],
    base: dict[str, Any],
    paired: dict[str, dict[str, Any]] | None,
    spurious_paired: dict[str, dict[str, Any]] | None = None,
) -> list[str]:
    """What the variant loses against the baseline (the rule of the module docstring; survival
    by count without ``paired``, by the sign test on its flips with it; false alarms and
    wrong-joint detections by count without ``spurious_paired``, as spurious announcements by
    their total and the sign test with it); empty: adopted."""
    losses = []
    for key in ("false_alarms", "wrong_joint") if spurious_paired is None else ():
        if variant[key] > base[key]:
            losses.append(f"{key} {base[key]} -> {variant[key]}")
    for k, f in (spurious_paired or {}).items():
        if k == "all" and f["variant"] > f["baseline"]:
            losses.append(f"spurious announcements {f['baseline']} -> {f['variant']}")
        if f["p"] < ALPHA:
            losses.append(
                f"spurious announcements {k}: more in {f['more']} episodes, fewer in "
                f"{f['fewer']}, sign test p = {f['p']:.3g} < {ALPHA}"
            )
    for group in ("isolated", "survived") if paired is None else ("isolated",):
        for k, v in base[group].items():
            if variant[group].get(k, 0) < v:
                losses.append(f"{group} {k} {v} -> {variant[group].get(k, 0)}")
    for k, f in (paired or {}).items():
        if f["p"] < ALPHA:
            losses.append(
                f"survived {k}: {f['baseline_only']} flips lost, {f['variant_only']} won, "
                f"sign test p = {f['p']:.3g} < {ALPHA}"
            )
    return losses


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("folders", nargs="+", help="NAME=DIR, the baseline first")
    ap.add_argument(
        "--survival",
        choices=("paired", "count"),
        default="paired",
        help="survival by the sign test on paired flips (default) or by count per cell",
    )
    ap.add_argument(
        "--spurious",
        choices=("paired", "count"),
        default="paired",
        help="false alarms and wrong-joint detections together, by their total and the sign "
        "test on paired episodes (default), or each by its count",
    )
    args = ap.parse_args()
    named = [f.split("=", 1) for f in args.folders]
    if any(len(x) != 2 for x in named):
        ap.error(f"folders are NAME=DIR, got {args.folders}")
    if len({name for name, _ in named}) != len(named):
        ap.error(f"folder names must differ, got {[name for name, _ in named]}")
    results = {name: figures(Path(d)) for name, d in named}
    base_name, base_dir = named[0]
    base_outcomes = outcomes(Path(base_dir))
    base_spurious = spurious(Path(base_dir))
    for name, d in named[1:]:
        res = results[name]
        paired = spurious_paired = None
        if args.survival == "paired":
            paired = res["survival_flips"] = flips(outcomes(Path(d)), base_outcomes)
        if args.spurious == "paired":
            spurious_paired = res["spurious_pairs"] = more_or_fewer(
                spurious(Path(d)), base_spurious
            )
        losses = verdict(res, results[base_name], paired, spurious_paired)
        res["losses"] = losses
        res["adopted"] = not losses
    survival = (
        f"survival not worse by the one-sided sign test on paired flips (alpha {ALPHA}) per "
        "(method, robot) and pooled"
        if args.survival == "paired"
        else "no (method, robot) with fewer survived"
    )
    spurious_rule = (
        "spurious announcements (false alarms and wrong-joint detections) not more in total "
        f"and not worse by the one-sided sign test on paired episodes (alpha {ALPHA}) per "
        "(method, robot) and pooled"
        if args.spurious == "paired"
        else "no more false alarms or wrong-joint detections"
    )
    atomic.write_json(
        args.out,
        {
            "rule": (
                f"against the baseline: {spurious_rule}, no (robot, mode) with fewer isolated, "
                f"{survival}"
            ),
            "baseline": base_name,
            "variants": results,
            **provenance(),
        },
    )


if __name__ == "__main__":
    main()
