"""Result tables and the main job's report, written from the experiments' JSON files.

``write_report`` runs ``comparison`` on one robot with every method, then writes
``results/report/<robot>.md`` (a markdown summary with the figures). :func:`results_table`
renders any experiment's result files as a markdown table; ``docs/results.md`` quotes them.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .. import atomic
from ..machine import machine_description
from .experiments import SCENARIOS, run_experiment


def load_results(out_dir: Path, experiment: str, robot: str) -> dict[str, dict[str, Any]]:
    """Every ``results/<experiment>/<robot>/<method>.json`` keyed by method."""
    from .methods import EXTRA_METHODS, METHODS

    order = [*METHODS, *EXTRA_METHODS]
    folder = out_dir / experiment / robot
    found = {p.stem: json.loads(p.read_text()) for p in folder.glob("*.json")}
    return dict(sorted(found.items(), key=lambda kv: order.index(kv[0]) if kv[0] in order else 99))


def beats(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Does result ``a`` beat the baseline ``b`` on the same scenario?

    a beats b when it completes where b halts; or, both completing, has lower RMS error during
    failure and lower mean 𝓕 (failure phase) with no more limit violations; or, both halting,
    halts later.
    """
    if a["completed"] and not b["completed"]:
        return True
    if not a["completed"] and not b["completed"]:
        return bool(a["halt"]["t"] > b["halt"]["t"])
    if not a["completed"]:
        return False
    fa, fb = a["phases"]["failure"], b["phases"]["failure"]
    return (
        fa["rms_error_mm"] < fb["rms_error_mm"]
        and fa["gfs_mean"] < fb["gfs_mean"]
        and _violations(a) <= _violations(b)
    )


def _violations(r: dict[str, Any]) -> int:
    total = 0
    for ph in r["phases"].values():
        if ph:
            lv = ph["limit_violations"]
            total += int(lv["torque"]["count"]) + int(lv["joint"]["count"])
    return total


def _fmt(v: object, spec: str = ".2f") -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return format(v, spec)
    return str(v)


def results_table(results: dict[str, dict[str, Any]], baseline: str = "osf_gfs") -> str:
    """Markdown table of failure-experiment results (one row per method)."""
    head = (
        "| method | outcome | RMS err. failure [mm] | max err. failure [mm] | mean 𝓕 failure "
        "| max failed-joint speed [rad/s] | limit violations | tick median / p99 [µs] "
        f"| beats `{baseline}` |\n|---|---|---|---|---|---|---|---|---|\n"
    )
    rows = []
    base = results.get(baseline)
    for method, r in results.items():
        ph = r["phases"]["failure"] or {}
        outcome = (
            "completed"
            if r["completed"]
            else f"halted {r['halt']['t']:.2f} s ({r['halt']['cause']})"
        )
        verdict = "–" if base is None or method == baseline else ("yes" if beats(r, base) else "no")
        tick = f"{_fmt(r['tick_us']['median'], '.0f')} / {_fmt(r['tick_us']['p99'], '.0f')}"
        cells = [
            f"`{method}`",
            outcome,
            _fmt(ph.get("rms_error_mm")),
            _fmt(ph.get("max_error_mm")),
            _fmt(ph.get("gfs_mean"), ".3g"),
            _fmt(ph.get("failed_joint_max_speed")),
            str(_violations(r)),
            tick,
            verdict,
        ]
        rows.append("| " + " | ".join(cells) + " |")
    return head + "\n".join(rows) + "\n"


def table1_table(results: dict[str, dict[str, Any]]) -> str:
    """Markdown table of ``table1`` (initial and converged 𝓕 and torque per anticipated joint)."""
    head = (
        "| method | joint | 𝓕 start | 𝓕 converged | torque start [N m] | torque converged [N m] "
        "| time to converge [s] | time to 𝓕 ≤ 0.1 𝓕₀ [s] | max hand drift [mm] |\n"
        "|---|---|---|---|---|---|---|---|---|\n"
    )
    rows = []
    for method, r in results.items():
        for tag, row in r["table1"].items():
            rows.append(
                f"| `{method}` | {tag} ({row['joint']}) | {_fmt(row['gfs_initial'], '.3g')} "
                f"| {_fmt(row['gfs_converged'], '.3g')} | {_fmt(row['torque_initial'])} "
                f"| {_fmt(row['torque_converged'])} | {_fmt(row['t_converged'])} "
                f"| {_fmt(row.get('t_below_10pct'))} "
                f"| {_fmt(row['hand_drift_mm'])} |"
            )
    return head + "\n".join(rows) + "\n"


def write_report(robot: str, methods: Sequence[str], out_dir: Path) -> Path:
    """Main job: run ``comparison`` on ``robot`` with ``methods``; write the markdown summary."""
    run_experiment("comparison", [robot], methods, out_dir)
    results = load_results(out_dir, "comparison", robot)
    results = {m: results[m] for m in methods if m in results}
    sc = SCENARIOS["comparison"]
    md = [
        f"# ftc_opt report: `comparison` on `{robot}`",
        "",
        f"Scenario: {sc.duration:.0f} s; 3 s regulation with index minimisation, then 20 cm cosine "
        f"travel along x every 4 s; q2 fails (free-swinging) at t = {sc.t_fail:.0f} s and recovers "
        f"at t = {sc.t_recover:.0f} s. Halting rule and metrics: `ftc_opt/sim/halting.py`, "
        "`ftc_opt/sim/metrics.py`.",
        "",
        f"Machine: {machine_description()}",
        "",
        results_table(results),
        "![hand tracking, GFS and failed-joint speed](../comparison/"
        + robot
        + "/figure_tracking.png)",
        "",
        "![hand error and failed-joint torque](../comparison/"
        + robot
        + "/figure_error_torque.png)",
        "",
        "Regenerate with `ftc-opt report`; every number above is read from "
        f"`results/comparison/{robot}/<method>.json`.",
        "",
    ]
    return atomic.write_text(out_dir / "report" / f"{robot}.md", "\n".join(md))


def _marker_blocks(text: str) -> list[str]:
    import re

    return re.findall(r"<!-- BEGIN ([^ ]+) -->", text)


def render_block(key: str, out_dir: Path) -> str:
    """Markdown for a block key ``<experiment>/<robot>`` or ``bench/<name>``."""
    kind, name = key.split("/", 1)
    if kind == "hqp_tuning":
        folder = out_dir / "tuning" / name
        files = sorted(p for p in folder.glob("*.json") if p.stem != "chosen")
        if not files:
            return f"_no files in {folder}: run `python experiments/tune_hqp_campaign.py`_\n"
        per = {p.stem: json.loads(p.read_text()) for p in files}
        robots = sorted(per)
        cands = list(dict.fromkeys(c for r in robots for c in per[r]["candidates"]))
        chosen = folder / "chosen.json"
        pick = json.loads(chosen.read_text())["chosen"] if chosen.exists() else None
        lines = [
            "| candidate | " + " | ".join(f"{r} survived" for r in robots) + " | halts |",
            "|---|" + "---|" * len(robots) + "---|",
        ]
        for c in cands:
            cells, halts = [], []
            for r in robots:
                e = per[r]["candidates"].get(c)
                cells.append("–" if e is None else f"{e['survived']}/{e['n']}")
                if e is not None:
                    halts.append(f"{r}: " + ", ".join(f"{k} {v}" for k, v in e["halts"].items()))
            mark = " (chosen)" if c == pick else ""
            lines.append(f"| `{c}`{mark} | " + " | ".join(cells) + f" | {'; '.join(halts)} |")
        return "\n".join(lines) + "\n"
    if kind == "campaign_run":
        run = out_dir / "campaigns" / name / "run.json"
        if not run.exists():
            return f"_{run} missing: run `ftc-opt campaign run {name}`_\n"
        r = json.loads(run.read_text())
        return (
            f"Machine: {r.get('machine', '?')}\n\n"
            "| campaign | engine | workers | episodes run | wall time | episodes per minute "
            "| compile warm-up |\n|---|---|---|---|---|---|---|\n"
            f"| {name} | {r['engine']} | {r['workers']} | {r['episodes_run']} | "
            f"{r['wall_s'] / 60:.1f} min | {r['episodes_per_minute']:.1f} | "
            f"{r.get('warm_up_s', float('nan')) / 60:.1f} min |\n"
        )
    if kind == "detection":
        path = out_dir / "detection" / f"{name}.json"
        if not path.exists():
            return f"_{path} missing: run `ftc-opt campaign summary standard_observer`_\n"
        from .campaign.detection import detection_markdown

        return detection_markdown(json.loads(path.read_text()))
    if kind == "campaign":
        tables = out_dir / "campaigns" / name / "tables.md"
        if not tables.exists():
            return f"_{tables} missing: run `ftc-opt campaign summary {name}`_\n"
        return tables.read_text()
    if kind == "bench":
        path = out_dir / "bench" / f"{name}.json"
        if not path.exists():
            return f"_{path} missing: run `ftc-opt bench {name.split('_')[0]}`_\n"
        data = json.loads(path.read_text())
        return mpc_bench_table(data) if name == "mpc" else bench_table(data, name)
    results = load_results(out_dir, kind, name)
    if not results:
        return f"_no results in {out_dir / kind / name}: run `ftc-opt run {kind} --robot {name}`_\n"
    return table1_table(results) if kind == "table1" else results_table(results)


def bench_table(data: dict[str, Any], name: str) -> str:
    """Markdown table of a benchmark file (median / p99 per entry; wall time, and the thread CPU
    time where the file has it)."""
    rows: list[tuple[str, str, dict[str, Any]]] = []
    for robot, entries in data.items():
        if robot == "machine" or not isinstance(entries, dict):
            continue
        flat = dict(entries)
        flat.update({f"component: {k}": v for k, v in entries.get("components", {}).items()})
        rows += [(robot, k, e) for k, e in flat.items() if isinstance(e, dict) and "median_us" in e]
    cpu = any("cpu_median_us" in e for _, _, e in rows)
    lines = [f"Machine: {data.get('machine', '?')}", ""]
    if cpu:
        lines += [
            "| robot | entry | median | p99 | CPU median | CPU p99 |",
            "|---|---|---|---|---|---|",
        ]
    else:
        lines += ["| robot | entry | median | p99 |", "|---|---|---|---|"]
    for robot, key, e in rows:
        extra = ""
        if "qp_solves_median_us" in e:
            extra = (
                f" (QP solves {e['qp_solves_median_us']:.0f} µs over {e['levels']} "
                f"levels, success {e['success_rate']:.3f}"
            )
            if "closed_form_rate" in e:
                extra += f", every level in closed form {e['closed_form_rate']:.3f}"
            extra += ")"
        line = f"| {robot} | {key}{extra} | {e['median_us']:.1f} µs | {e['p99_us']:.1f} µs |"
        if cpu:
            line += "".join(
                f" {e[c]:.1f} µs |" if c in e else " – |" for c in ("cpu_median_us", "cpu_p99_us")
            )
        lines.append(line)
    return "\n".join(lines) + "\n"


def mpc_bench_table(data: dict[str, Any]) -> str:
    """Markdown table of ``results/bench/mpc.json``: per horizon and solver."""
    lines = [f"Machine: {data.get('machine', '?')}", ""]
    lines += [
        "| N | solver | median [ms] | p99 [ms] | iterations | success rate |",
        "|---|---|---|---|---|---|",
    ]
    for horizon, solvers in data.get("mpc", {}).items():
        for solver, e in sorted(solvers.items(), key=lambda kv: kv[1]["median_ms"]):
            lines.append(
                f"| {horizon[1:]} | `{solver}` | {e['median_ms']:.2f} | {e['p99_ms']:.2f} "
                f"| {e['iterations']:.0f} | {e['success_rate']:.2f} |"
            )
    return "\n".join(lines) + "\n"


def update_docs(docs: Path, out_dir: Path = Path("results"), prefix: str = "") -> list[Path]:
    """Rewrite every ``<!-- BEGIN key -->…<!-- END key -->`` block of the markdown files in
    ``docs`` whose key starts with ``prefix`` (e.g. ``"bench/"``; every block by default) from
    the result files under ``out_dir``, leaving the hand-written text around them untouched."""
    import re

    changed = []
    for md in sorted(docs.glob("*.md")):
        text = md.read_text()
        new = text
        for key in _marker_blocks(text):
            if not key.startswith(prefix):
                continue
            block = render_block(key, out_dir)
            pattern = re.compile(
                rf"(<!-- BEGIN {re.escape(key)} -->\n).*?(<!-- END {re.escape(key)} -->)", re.S
            )

            def fill(m: re.Match[str], block: str = block) -> str:
                return m.group(1) + block + m.group(2)

            new = pattern.sub(fill, new)
        if new != text:
            atomic.write_text(md, new)
            changed.append(md)
    return changed
