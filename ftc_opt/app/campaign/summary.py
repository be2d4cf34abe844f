"""Survival statistics of a finished campaign: ``summary.json``, markdown tables, figures.

Per robot and method: the survival rate s/n with its 95 % Wilson score interval

    (p̂ + z²/2n ± z √(p̂(1 − p̂)/n + z²/4n²)) / (1 + z²/n),  p̂ = s/n, z = 1.96,

halts by cause and by phase (a halt before the first failure is not a fault-tolerance failure:
the scenario or the plant error was too hard for the controller even healthy), survival broken
down by failing joint, failure mode, motion, start posture, plant and sensor, paired comparisons
(episodes one method survives and the other does not), the failure-phase RMS and maximum hand
error and mean 𝓕 over survived episodes, controller tick time (median and p99 from merged
per-episode histograms, exact maximum), the slowest tick of each episode (``slowest_tick_ms``:
median, p95 and maximum over the episodes, and how many stayed within
:data:`SLOWEST_TICK_BOUND_MS`, of wall time and, where recorded, of the controller thread's CPU
time, which leaves out what the operating system gave other processes) and the number of
episodes ended by an exception.

``digest`` is a SHA-256 over the canonical JSON of every episode's ``outcome`` (with its scenario
id and method), in a fixed order: two runs of the same campaign agree bit for bit iff their
digests agree.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections import defaultdict
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np

from ... import atomic
from ..provenance import provenance
from .engine import CampaignStore
from .episode import TICK_BINS

Z95 = 1.959963984540054
SLOWEST_TICK_BOUND_MS = 5.0
"""The bound every episode's slowest tick is held to (ms; 2.5 control periods at 500 Hz)."""


def wilson(s: int, n: int, z: float = Z95) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion s/n ((0, 1) when n = 0)."""
    if n == 0:
        return 0.0, 1.0
    p = s / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


def _hashed_outcome(outcome: dict[str, Any]) -> dict[str, Any]:
    """The outcome without exception messages (a worker's crash message names processes and
    hosts); the exception type stays."""
    halt = outcome.get("halt")
    if not halt or "exception" not in halt:
        return outcome
    exc = {"type": halt["exception"]["type"]}
    return {**outcome, "halt": {**halt, "exception": exc}}


def digest(records: list[dict[str, Any]]) -> str:
    """SHA-256 over (scenario id, method, outcome) of every record, in (robot, index, method)
    order; exception messages are left out (their types are kept)."""
    h = hashlib.sha256()
    for r in sorted(records, key=lambda r: (r["robot"], r["index"], r["method"])):
        item = {
            "scenario_id": r["scenario_id"],
            "method": r["method"],
            "outcome": _hashed_outcome(r["outcome"]),
        }
        h.update(json.dumps(item, sort_keys=True, separators=(",", ":")).encode())
        h.update(b"\n")
    return h.hexdigest()


def _hist_percentile(hist: dict[int, int], q: float) -> float | None:
    total = sum(hist.values())
    if total == 0:
        return None
    need = q / 100.0 * total
    acc = 0
    for b in sorted(hist):
        acc += hist[b]
        if acc >= need:
            return float(math.sqrt(TICK_BINS[b] * TICK_BINS[b + 1]))  # geometric bin centre
    return float(TICK_BINS[max(hist) + 1])


def _capped(x: float | None, cap: float) -> float | None:
    """A bin-centre percentile never above the exact maximum."""
    return None if x is None else min(x, cap)


def _labels(rec: dict[str, Any]) -> dict[str, str]:
    sc = rec["scenario"]
    first = min(sc["failures"], key=lambda f: f["t_fail"])
    plant = sc["plant"]
    return {
        "joint": first["joint"],
        "mode": first["mode"],
        "motion": sc["motion"]["family"],
        "start": sc["start"],
        "plant": "perturbed" if plant["bodies"] else "nominal inertia",
        "sensor": "noisy" if (sc["sensor"]["q_noise"] or sc["sensor"]["qd_noise"]) else "exact",
        "failures": "two" if len(sc["failures"]) > 1 else "one",
    }


def _mean(xs: list[float]) -> float | None:
    return float(np.mean(xs)) if xs else None


def _median(xs: list[float]) -> float | None:
    return float(np.median(xs)) if xs else None


def _slowest(us: list[float]) -> dict[str, Any] | None:
    """Median, p95 and maximum (ms) of per-episode slowest ticks (µs), and the episodes within
    :data:`SLOWEST_TICK_BOUND_MS`; None without any."""
    if not us:
        return None
    ms = np.asarray(us) * 1e-3
    return {
        "median": float(np.median(ms)),
        "p95": float(np.percentile(ms, 95)),
        "max": float(ms.max()),
        "episodes": len(us),
        "within_bound": int((ms <= SLOWEST_TICK_BOUND_MS).sum()),
    }


def summarise(records: list[dict[str, Any]]) -> dict[str, Any]:
    """The summary dictionary (keys in the module docstring) of a list of episode records."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in records:
        groups[(r["method"], r["robot"])].append(r)
    methods: dict[str, dict[str, Any]] = defaultdict(dict)
    for (method, robot), recs in sorted(groups.items()):
        n = len(recs)
        s = sum(bool(r["outcome"]["survived"]) for r in recs)
        lo, hi = wilson(s, n)
        causes: dict[str, int] = defaultdict(int)
        phases: dict[str, int] = defaultdict(int)
        breakdown: dict[str, dict[str, list[int]]] = defaultdict(
            lambda: defaultdict(lambda: [0, 0])
        )
        hist: dict[int, int] = defaultdict(int)
        tick_max = 0.0
        slowest_wall: list[float] = []
        slowest_cpu: list[float] = []
        rms, emax, gfs = [], [], []
        crashed = 0
        for r in recs:
            out = r["outcome"]
            ok = bool(out["survived"])
            if out["halt"] is not None:
                causes[out["halt"]["cause"]] += 1
                phases[out["halt_phase"]] += 1
                crashed += "exception" in out["halt"]
            for key, label in _labels(r).items():
                cell = breakdown[key][label]
                cell[0] += ok
                cell[1] += 1
            for b, c in r["timing"].get("tick_hist", {}).items():
                hist[int(b)] += int(c)
            tmax = r["timing"]["tick_us"].get("max")
            if tmax is not None:
                tick_max = max(tick_max, float(tmax))
                slowest_wall.append(float(tmax))
            cmax = r["timing"]["tick_us"].get("cpu_max")
            if cmax is not None:
                slowest_cpu.append(float(cmax))
            fp = out["phases"].get("failure")
            if ok and fp:
                rms.append(fp["rms_error_mm"])
                emax.append(fp["max_error_mm"])
                if fp["gfs_mean"] is not None:
                    gfs.append(fp["gfs_mean"])
        pre = phases.get("pre", 0)
        methods[method][robot] = {
            "n": n,
            "survived": s,
            "rate": s / n if n else None,
            "ci95": [lo, hi],
            "halted_before_failure": pre,
            "rate_given_no_pre_failure_halt": s / (n - pre) if n > pre else None,
            "crashed": crashed,
            "halts_by_cause": dict(sorted(causes.items())),
            "halts_by_phase": dict(sorted(phases.items())),
            "breakdown": {
                k: {lab: {"survived": c[0], "n": c[1]} for lab, c in sorted(v.items())}
                for k, v in sorted(breakdown.items())
            },
            "survived_failure_phase": {
                "rms_error_mm_median": _median(rms),
                "rms_error_mm_mean": _mean(rms),
                "max_error_mm_median": _median(emax),
                "gfs_mean_mean": _mean(gfs),
            },
            "tick_us": {
                "median": _capped(_hist_percentile(hist, 50), tick_max),
                "p99": _capped(_hist_percentile(hist, 99), tick_max),
                "max": tick_max if hist else None,
            },
            "slowest_tick_ms": {
                "bound": SLOWEST_TICK_BOUND_MS,
                "wall": _slowest(slowest_wall),
                "cpu": _slowest(slowest_cpu),
            },
        }
    paired: dict[str, dict[str, dict[str, int]]] = defaultdict(dict)
    by_key = {(r["robot"], r["scenario_id"], r["method"]): r for r in records}
    robots = sorted({r["robot"] for r in records})
    names = sorted({r["method"] for r in records})
    for robot in robots:
        ids = sorted({r["scenario_id"] for r in records if r["robot"] == robot})
        for a, b in combinations(names, 2):
            cnt = {"both": 0, "only_" + a: 0, "only_" + b: 0, "neither": 0}
            for sid in ids:
                ra, rb = by_key.get((robot, sid, a)), by_key.get((robot, sid, b))
                if ra is None or rb is None:
                    continue
                sa, sb = ra["outcome"]["survived"], rb["outcome"]["survived"]
                key = (
                    "both" if sa and sb else f"only_{a}" if sa else f"only_{b}" if sb else "neither"
                )
                cnt[key] += 1
            paired[robot][f"{a} vs {b}"] = cnt
    crashed_total = sum(
        1 for r in records if r["outcome"]["halt"] and "exception" in r["outcome"]["halt"]
    )
    return {
        "episodes": len(records),
        "crashed": crashed_total,
        "digest": digest(records),
        "robots": robots,
        "methods": {m: dict(v) for m, v in methods.items()},
        "paired": dict(paired),
    }


# ---------------------------------------------------------------------- markdown
def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:.0f} %"


def _num(x: float | None, spec: str = ".1f") -> str:
    return "–" if x is None else format(x, spec)


def markdown(summary: dict[str, Any], name: str) -> str:
    """The tables of docs/campaigns.md for one campaign summary."""
    meth = summary["methods"]
    dirty = " (dirty tree)" if summary.get("dirty") else ""
    ran = ", ".join(str(c) for c in summary.get("episode_commits", [])) or "?"
    lines = [
        f"Campaign `{name}`: {summary['episodes']} episodes, {summary['crashed']} ended by an "
        f"exception; episodes run at commit {ran}, summarised at {summary.get('commit')}{dirty}; "
        f"digest `{summary['digest'][:16]}`.",
        "",
        "| robot | method | survived | rate (95 % CI) | halted before failure | halts by cause "
        "| survived: failure RMS / max error (median, mm) | mean 𝓕 "
        "| tick median / p99 / max (µs) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for robot in summary["robots"]:
        for m, per in meth.items():
            e = per.get(robot)
            if e is None:
                continue
            causes = ", ".join(f"{c} {k}" for c, k in e["halts_by_cause"].items()) or "–"
            sv = e["survived_failure_phase"]
            t = e["tick_us"]
            lines.append(
                f"| {robot} | {m} | {e['survived']}/{e['n']} | {_pct(e['rate'])} "
                f"({_pct(e['ci95'][0])}–{_pct(e['ci95'][1])}) | {e['halted_before_failure']} | "
                f"{causes} | {_num(sv['rms_error_mm_median'])} / {_num(sv['max_error_mm_median'])}"
                f" | {_num(sv['gfs_mean_mean'], '.3g')} | {_num(t['median'], '.0f')} / "
                f"{_num(t['p99'], '.0f')} / {_num(t['max'], '.0f')} |"
            )
    lines += [
        "",
        f"Slowest tick of each episode (ms): median / p95 / max over the episodes, and the "
        f"episodes within {SLOWEST_TICK_BOUND_MS:g} ms; wall time, and the controller thread's "
        "CPU time where recorded (it leaves out what the machine gave other processes).",
        "",
        "| robot | method | wall | within | CPU | within |",
        "|---|---|---|---|---|---|",
    ]
    for robot in summary["robots"]:
        for m, per in meth.items():
            e = per.get(robot)
            if e is None or "slowest_tick_ms" not in e:
                continue
            cells = []
            for kind in ("wall", "cpu"):
                x = e["slowest_tick_ms"][kind]
                cells += (
                    ["–", "–"]
                    if x is None
                    else [
                        f"{x['median']:.2f} / {x['p95']:.2f} / {x['max']:.2f}",
                        f"{x['within_bound']}/{x['episodes']}",
                    ]
                )
            lines.append(f"| {robot} | {m} | " + " | ".join(cells) + " |")
    for key in ("joint", "mode", "motion", "start", "plant", "sensor", "failures"):
        for robot in summary["robots"]:
            labels = sorted(
                {
                    lab
                    for per in meth.values()
                    if robot in per
                    for lab in per[robot]["breakdown"][key]
                }
            )
            if not labels:
                continue
            lines += ["", f"Survival by {key}, {robot}:", ""]
            lines.append("| method | " + " | ".join(labels) + " |")
            lines.append("|---|" + "---|" * len(labels))
            for m, per in meth.items():
                if robot not in per:
                    continue
                cells = []
                for lab in labels:
                    c = per[robot]["breakdown"][key].get(lab)
                    cells.append("–" if c is None else f"{c['survived']}/{c['n']}")
                lines.append(f"| {m} | " + " | ".join(cells) + " |")
    for robot, pairs in summary["paired"].items():
        lines += ["", f"Paired outcomes, {robot} (episodes of the same scenarios):", ""]
        lines += [
            "| pair | both survive | only first | only second | neither |",
            "|---|---|---|---|---|",
        ]
        for pair, c in pairs.items():
            a, b = pair.split(" vs ")
            lines.append(
                f"| {pair} | {c['both']} | {c['only_' + a]} | {c['only_' + b]} | {c['neither']} |"
            )
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------- figures
def figures(records: list[dict[str, Any]], summary: dict[str, Any], folder: Path) -> list[Path]:
    """``survival_by_joint.png`` and ``hand_error.png`` in ``folder`` (written atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..figures import COLORS

    robots = summary["robots"]
    names = list(summary["methods"])
    out = []
    fig, axes = plt.subplots(len(robots), 1, figsize=(9, 3.2 * len(robots)), squeeze=False)
    for ax, robot in zip(axes[:, 0], robots, strict=True):
        joints = sorted(
            {lab for m in names if robot in summary["methods"][m]
             for lab in summary["methods"][m][robot]["breakdown"]["joint"]}
        )  # fmt: skip
        width = 0.8 / max(1, len(names))
        for i, m in enumerate(names):
            per = summary["methods"][m].get(robot)
            if per is None:
                continue
            bd = per["breakdown"]["joint"]
            rates = [bd[j]["survived"] / bd[j]["n"] if j in bd else 0.0 for j in joints]
            x = np.arange(len(joints)) + (i - (len(names) - 1) / 2) * width
            ax.bar(x, rates, width, label=m, color=COLORS.get(m, "k"))
        ax.set_xticks(np.arange(len(joints)))
        ax.set_xticklabels(joints, rotation=20, fontsize=8)
        ax.set_ylim(0, 1.05)
        ax.set_ylabel("survival rate")
        ax.set_title(f"{robot}: survival by failing joint")
        ax.legend(fontsize=7, ncol=len(names))
    fig.tight_layout()
    out.append(_save(fig, folder / "survival_by_joint.png"))
    plt.close(fig)

    fig, axes = plt.subplots(1, len(robots), figsize=(5.5 * len(robots), 4), squeeze=False)
    for ax, robot in zip(axes[0], robots, strict=True):
        for i, m in enumerate(names):
            pts_ok: list[tuple[float, float]] = []
            pts_bad: list[tuple[float, float]] = []
            for r in records:
                if r["robot"] != robot or r["method"] != m:
                    continue
                fp = r["outcome"]["phases"].get("failure")
                if not fp:
                    continue
                x = r["index"] + (i - (len(names) - 1) / 2) * 0.15
                (pts_ok if r["outcome"]["survived"] else pts_bad).append((x, fp["max_error_mm"]))
            c = COLORS.get(m, "k")
            if pts_ok:
                ax.scatter(*zip(*pts_ok, strict=True), s=8, color=c, label=f"{m} survived")
            if pts_bad:
                ax.scatter(
                    *zip(*pts_bad, strict=True), s=14, color=c, marker="x", label=f"{m} halted"
                )
        ax.axhline(100.0, color="k", lw=0.8, ls="--")
        ax.set_yscale("log")
        ax.set_xlabel("scenario index")
        ax.set_ylabel("max hand error during failure (mm)")
        ax.set_title(robot)
        ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    out.append(_save(fig, folder / "hand_error.png"))
    plt.close(fig)
    return out


def _save(fig: Any, path: Path) -> Path:
    with atomic.atomic_open(path, "wb") as f:
        fig.savefig(f, format="png", dpi=110, metadata={"Software": None})
    return path


# ---------------------------------------------------------------------- the command
def episode_lines(campaign_dir: Path) -> list[dict[str, Any]]:
    """The lines of ``campaign_dir``'s ``episodes.jsonl`` (:func:`write_summary`), in order."""
    text = (campaign_dir / "episodes.jsonl").read_text()
    return [json.loads(x) for x in text.splitlines()]


def write_summary(campaign_dir: Path, with_figures: bool = True) -> dict[str, Any]:
    """Summarise the episode files of ``campaign_dir``: ``summary.json``, ``tables.md``,
    ``episodes.jsonl`` (one compact line per episode, committed in place of the files) and the
    figures; returns the summary."""
    store = CampaignStore(campaign_dir)
    records = store.records()
    if not records:
        from ...campaign.distribution import CampaignError

        raise CampaignError(f"no episode results in {store.episodes}: run the campaign first")
    summary = summarise(records)
    summary["stale_files_ignored"] = store.stale()
    meta_path = campaign_dir / "campaign.json"
    if meta_path.exists():
        meta = json.loads(meta_path.read_text())
        summary["expected_episodes"] = meta["episodes"]
        summary["distribution"] = meta["distribution"]
    run_path = campaign_dir / "run.json"
    if run_path.exists():
        summary["last_run"] = json.loads(run_path.read_text())
    commits = sorted({str(r.get("provenance", {}).get("commit")) for r in records})
    summary["episode_commits"] = commits
    summary.update(provenance())
    atomic.write_json(campaign_dir / "summary.json", summary)
    atomic.write_text(campaign_dir / "tables.md", markdown(summary, campaign_dir.name))
    lines = [
        json.dumps(
            {
                "robot": r["robot"],
                "index": r["index"],
                "scenario_id": r["scenario_id"],
                "method": r["method"],
                **{k: v for k, v in _labels(r).items()},
                "survived": r["outcome"]["survived"],
                "halt": r["outcome"]["halt"],
                "halt_phase": r["outcome"]["halt_phase"],
                "failure_phase": r["outcome"]["phases"].get("failure"),
                "log_sha256": r["outcome"]["log_sha256"],
                "tick_us": r["timing"]["tick_us"],
                "commit": r.get("provenance", {}).get("commit"),
                **_detection_fields(r),
            },
            sort_keys=True,
        )
        for r in records
    ]
    atomic.write_text(campaign_dir / "episodes.jsonl", "\n".join(lines) + "\n")
    if with_figures:
        figures(records, summary, campaign_dir)
    return summary


def _detection_fields(rec: dict[str, Any]) -> dict[str, Any]:
    """What an observer episode's line of episodes.jsonl adds: the isolator's decisions, the
    failures and duration they are judged against and the torque each failure left unexplained
    (so the detection summary can be rebuilt from the committed lines:
    :func:`~.detection.record_from_line`)."""
    if rec["outcome"].get("detection") is None:
        return {}
    sc = rec["scenario"]
    return {
        "detection": rec["outcome"]["detection"],
        "failures": sc["failures"],
        "duration": sc["duration"],
        "lost_torque": rec["outcome"].get("lost_torque"),
    }


def write_detection_summary(
    campaign_dir: Path, out_dir: Path, code: dict[str, Any] | None = None
) -> Path | None:
    """For a campaign run with the observer: the detection figures of
    :func:`~.detection.detection_summary` and survival against the oracle campaign of the same
    distribution (``campaigns/<name without _observer or _observer_torque>``), written to
    ``<out_dir>/detection/summary.json`` for ``standard_observer`` and
    ``<out_dir>/detection/<name>.json`` otherwise; None for an oracle campaign. ``code``: the
    ``{"commit", "dirty"}`` to record (default: :func:`provenance` now); pass the campaign
    summary's, taken before that summary was written, when both are written in one go."""
    from .detection import detection_summary, survival_against_oracle

    meta = campaign_dir / "campaign.json"
    mode = json.loads(meta.read_text()).get("detection") if meta.exists() else None
    if mode not in ("observer", "observer_torque"):
        return None
    records = CampaignStore(campaign_dir).records()
    det = detection_summary(records)
    observer = json.loads((campaign_dir / "summary.json").read_text())
    name = campaign_dir.name
    base = name.removesuffix(f"_{mode}")
    oracle_path = campaign_dir.parent / base / "summary.json"
    oracle = json.loads(oracle_path.read_text()) if oracle_path.exists() else None
    det["survival"] = survival_against_oracle(observer, oracle)
    det["campaign"] = name
    det["oracle_campaign"] = base if oracle is not None else None
    det["episodes"] = len(records)
    det.update(provenance() if code is None else code)
    file = "summary" if name == "standard_observer" else name
    return atomic.write_json(out_dir / "detection" / f"{file}.json", det)
