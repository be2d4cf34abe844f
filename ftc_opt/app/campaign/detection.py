"""How well the observer found the failures of a campaign run with ``detection="observer"``.

Per failure event (joint j, mode m, from t_fail to its recovery or the end of the episode, which
is the halt when there is one), from the isolator's decisions on joint j in that window:

* detection delay: first decision on j that is not ``healthy`` (``pending`` counts) − t_fail;
* isolation delay: first decision on j of the true mode − t_fail;
* isolated: j's announced mode at the end of the window is the true mode (and it was reached);
* degraded: the scale error |ŝ − s| of the scale announced 200 ms after t_fail (ŝ = 0 if the
  joint is then announced free or locked, 1 if healthy), and whether it is within 0.1; for an
  observable failure (below) also 200 ms after it became observable (a fraction of a torque
  that was never asked for cannot be told sooner), when that is still within its window.

Observable failures. A free or degraded actuator that was never asked for much torque while it
was failed leaves no trace in any residual (nor much in the motion), nor does a brake that never
had to hold more than the command asked: a failure counts as *observable* when the torque the
model does not explain at the joint, τ_drive − Γ (Γ the clipped command; τ_drive = s Γ for a
free or degraded actuator, the brake's mean torque for a locked joint), seen through the
momentum observer's lag K_O (the residual an exact model would show; one period late with
torque sensors), reached twice the isolator's absolute threshold θ₀ of that joint within its
window; the episode records it as ``lost_torque`` (its maximum and the first time it reached
2 θ₀). Figures are also given over observable failures alone, with the isolation delay counted
from that time as well as from the failure. Locked failures of episodes that did not record the
brake's torque (``source`` not ``"brake"``) are always counted.

False alarms: a healthy joint announced anything other than healthy (a detection, or a
probation's verdict) while no failure is active anywhere in the arm (failure-free time: before
the first failure, and after every failure has recovered), over ``healthy_seconds`` of such time
watched; such announcements on a healthy joint while another one has failed are counted apart
(``wrong_joint``).
"""

from __future__ import annotations

import itertools
from collections import defaultdict
from typing import Any

import numpy as np

SCALE_CHECK_S = 0.2
"""Time after a degraded failure at which its estimated scale is judged (s)."""
SCALE_TOLERANCE = 0.1
"""Largest scale error counted as a correct estimate."""


def record_from_line(line: dict[str, Any]) -> dict[str, Any]:
    """The parts of an episode record the detection figures read, from its line of a campaign's
    ``episodes.jsonl`` (which is committed in place of the episode files). A line of an oracle
    episode has no decisions, and gives no failure events; one written before lines carried
    ``lost_torque`` counts every failure as observable, as :func:`failure_events` does."""
    return {
        "robot": line["robot"],
        "method": line["method"],
        "scenario": {"failures": line.get("failures", []), "duration": line.get("duration")},
        "outcome": {
            "halt": line["halt"],
            "detection": line.get("detection"),
            "lost_torque": line.get("lost_torque"),
        },
    }


def _end(rec: dict[str, Any]) -> float:
    halt = rec["outcome"].get("halt")
    return float(halt["t"]) if halt else float(rec["scenario"]["duration"])


def _announced(decisions: list[dict[str, Any]], joint: str, t: float) -> dict[str, Any] | None:
    """The last decision on ``joint`` at or before time t (None: never decided, healthy)."""
    last = None
    for d in decisions:
        if d["t"] > t + 1e-9:
            break
        if d["joint"] == joint:
            last = d
    return last


def _scale_error(
    decisions: list[dict[str, Any]], failure: dict[str, Any], t_check: float, t_end: float
) -> float | None:
    """|ŝ − s| of the scale announced for a degraded ``failure`` at ``t_check`` (ŝ = 0 if the
    joint is then announced free or locked, 1 if healthy); None if ``t_check`` is after
    ``t_end``, the end of the failure's window."""
    if t_check > t_end:
        return None
    d = _announced(decisions, failure["joint"], t_check)
    mode = "healthy" if d is None else d["mode"]
    est = {"degraded": None, "healthy": 1.0}.get(mode, 0.0)
    s_hat = float(d["scale"]) if est is None and d is not None else est
    return abs(float(s_hat or 0.0) - float(failure["scale"]))


def failure_events(rec: dict[str, Any]) -> list[dict[str, Any]]:
    """One record per failure of the episode, with its detection figures (module docstring)."""
    decisions = rec["outcome"].get("detection")
    if decisions is None:
        return []
    t_end = _end(rec)
    out = []
    lost = rec["outcome"].get("lost_torque") or [None] * len(rec["scenario"]["failures"])
    for f, lost_tau in zip(rec["scenario"]["failures"], lost, strict=True):
        t0 = float(f["t_fail"])
        if t0 >= t_end:
            continue  # the episode ended before this failure
        t1 = min(t_end, float(f["t_recover"]) if f["t_recover"] is not None else t_end)
        mine = [d for d in decisions if d["joint"] == f["joint"] and t0 - 1e-9 <= d["t"] <= t1]
        det = next((d["t"] for d in mine if d["mode"] != "healthy"), None)
        iso = next((d["t"] for d in mine if d["mode"] == f["mode"]), None)
        last = _announced(decisions, f["joint"], t1)
        isolated = iso is not None and last is not None and last["mode"] == f["mode"]
        ev: dict[str, Any] = {
            "robot": rec["robot"],
            "method": rec["method"],
            "joint": f["joint"],
            "mode": f["mode"],
            "watched_s": t1 - t0,
            "detected": det is not None,
            "isolated": isolated,
            "detection_ms": None if det is None else 1e3 * (det - t0),
            "isolation_ms": None if iso is None else 1e3 * (iso - t0),
            "lost_torque": None if lost_tau is None else lost_tau["max"],
        }
        t_obs: float | None = None if lost_tau is None else lost_tau["t_observable"]
        if lost_tau is None or (f["mode"] == "locked" and lost_tau.get("source") != "brake"):
            ev["observable"], t_obs = True, t0
        else:
            ev["observable"] = t_obs is not None and t_obs < t1
        ev["observable_isolation_ms"] = (
            None
            if iso is None or t_obs is None or not ev["observable"]
            else 1e3 * max(0.0, iso - max(t0, t_obs))
        )
        if f["mode"] == "degraded":
            checks = {"scale_error": t0}
            if ev["observable"] and t_obs is not None:
                checks["observable_scale_error"] = max(t0, t_obs)
            for key, t_from in checks.items():
                err = _scale_error(decisions, f, t_from + SCALE_CHECK_S, t1)
                if err is not None:
                    ev[key] = err
        out.append(ev)
    return out


def false_alarms(rec: dict[str, Any]) -> tuple[int, int, float]:
    """(false alarms in failure-free time, announcements of a healthy joint as failed during
    another's failure, failure-free seconds watched) of one episode (module docstring)."""
    decisions = rec["outcome"].get("detection")
    if decisions is None:
        return 0, 0, 0.0
    t_end = _end(rec)
    fails = rec["scenario"]["failures"]
    intervals = [
        (float(f["t_fail"]), float(f["t_recover"]) if f["t_recover"] is not None else np.inf)
        for f in fails
    ]

    def active(t: float) -> list[str]:
        return [f["joint"] for f, (a, b) in zip(fails, intervals, strict=True) if a <= t < b]

    free_time = 0.0
    edges = sorted({0.0, t_end, *(x for ab in intervals for x in ab if x < t_end)})
    for a, b in itertools.pairwise(edges):
        if not active(0.5 * (a + b)):
            free_time += b - a
    n_false = n_wrong = 0
    mode: dict[str, str] = {}  # each joint's announced mode before the decision
    for d in decisions:
        was, mode[d["joint"]] = mode.get(d["joint"], "healthy"), d["mode"]
        # an alarm: a healthy joint announced anything else (a detection, "pending", or a
        # probation's verdict)
        if was != "healthy" or d["mode"] == "healthy" or d["t"] > t_end:
            continue
        act = active(d["t"])
        if not act:
            n_false += 1
        elif d["joint"] not in act:
            n_wrong += 1
    return n_false, n_wrong, free_time


def _stats(xs: list[float]) -> dict[str, float | None]:
    if not xs:
        return {"median": None, "p95": None, "max": None}
    a = np.asarray(xs, dtype=float)
    return {
        "median": float(np.median(a)),
        "p95": float(np.percentile(a, 95)),
        "max": float(a.max()),
    }


def _scale_stats(errs: list[float]) -> dict[str, Any]:
    return {
        **_stats(errs),
        "n": len(errs),
        "within_tolerance": sum(x <= SCALE_TOLERANCE for x in errs) / len(errs) if errs else None,
    }


def detection_summary(records: list[dict[str, Any]]) -> dict[str, Any]:
    """``robots.<robot>.<mode>`` (pooled over methods) and ``methods.<method>.<robot>.<mode>``
    with n, isolation_rate, detection_rate, delay_ms (isolation delay of the isolated
    failures: median, p95, max), detection_ms and, for degraded, scale_error (also under
    ``observable``, judged 200 ms after observability); top-level
    false_alarms, wrong_joint and healthy_seconds."""
    groups: dict[tuple[str, ...], list[dict[str, Any]]] = defaultdict(list)
    n_false = n_wrong = 0
    free_s = 0.0
    for rec in records:
        for ev in failure_events(rec):
            groups[("robots", ev["robot"], ev["mode"])].append(ev)
            groups[("methods", ev["method"], ev["robot"], ev["mode"])].append(ev)
        f, w, s = false_alarms(rec)
        n_false += f
        n_wrong += w
        free_s += s
    out: dict[str, Any] = {
        "robots": {},
        "methods": {},
        "false_alarms": n_false,
        "wrong_joint": n_wrong,
        "healthy_seconds": free_s,
        "scale_check_s": SCALE_CHECK_S,
        "scale_tolerance": SCALE_TOLERANCE,
    }
    for key in sorted(groups):
        evs = groups[key]
        n = len(evs)
        entry: dict[str, Any] = {
            "n": n,
            "isolation_rate": sum(e["isolated"] for e in evs) / n,
            "detection_rate": sum(e["detected"] for e in evs) / n,
            "delay_ms": _stats([e["isolation_ms"] for e in evs if e["isolated"]]),
            "detection_ms": _stats([e["detection_ms"] for e in evs if e["detected"]]),
        }
        obs = [e for e in evs if e["observable"]]
        entry["observable"] = {
            "n": len(obs),
            "isolation_rate": sum(e["isolated"] for e in obs) / len(obs) if obs else None,
            "delay_ms": _stats([e["isolation_ms"] for e in obs if e["isolated"]]),
            "delay_from_observable_ms": _stats(
                [e["observable_isolation_ms"] for e in obs if e["isolated"]]
            ),
        }
        if key[-1] == "degraded":
            entry["scale_error"] = _scale_stats(
                [e["scale_error"] for e in evs if "scale_error" in e]
            )
            entry["observable"]["scale_error"] = _scale_stats(
                [e["observable_scale_error"] for e in obs if "observable_scale_error" in e]
            )
        node = out[key[0]]
        for part in key[1:-1]:
            node = node.setdefault(part, {})
        node[key[-1]] = entry
    return out


def survival_against_oracle(
    observer: dict[str, Any], oracle: dict[str, Any] | None
) -> dict[str, dict[str, dict[str, Any]]]:
    """``<method>.<robot>``: survival rate with the observer, with the oracle (same scenarios,
    from the oracle campaign's summary, None if absent) and the difference in points."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for m, per in observer["methods"].items():
        for robot, e in per.items():
            o = None if oracle is None else oracle["methods"].get(m, {}).get(robot)
            rate_o = None if o is None else o["rate"]
            out.setdefault(m, {})[robot] = {
                "observer": {"survived": e["survived"], "n": e["n"], "rate": e["rate"]},
                "oracle": None
                if o is None
                else {"survived": o["survived"], "n": o["n"], "rate": rate_o},
                "points": None if rate_o is None else 100.0 * (e["rate"] - rate_o),
            }
    return out


def detection_markdown(summary: dict[str, Any]) -> str:
    """The tables of docs/detection.md from a detection summary."""
    lines = [
        "| robot | mode | failures | isolated | isolation delay median / p95 / max (ms) "
        "| detection delay median / p95 / max (ms) | observable: failures, isolated, "
        "delay median / p95 from the failure, from observability (ms) "
        "| scale within 0.1 at 200 ms: after the failure; observable, after observability |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def ms(d: dict[str, float | None]) -> str:
        return " / ".join("–" if d[k] is None else f"{d[k]:.0f}" for k in ("median", "p95", "max"))

    for robot, modes in summary["robots"].items():
        for mode, e in modes.items():
            ob = e["observable"]
            scale = "–"
            if "scale_error" in e:
                scale = "; ".join(
                    "–"
                    if sc is None or sc["within_tolerance"] is None
                    else f"{100 * sc['within_tolerance']:.0f} % of {sc['n']} (median error "
                    f"{sc['median']:.3f})"
                    for sc in (e["scale_error"], ob.get("scale_error"))
                )
            ob_rate = "–" if ob["isolation_rate"] is None else f"{100 * ob['isolation_rate']:.1f} %"
            ob_ms = ", ".join(
                " / ".join(
                    "–" if ob[key][k] is None else f"{ob[key][k]:.0f}" for k in ("median", "p95")
                )
                for key in ("delay_ms", "delay_from_observable_ms")
            )
            lines.append(
                f"| {robot} | {mode} | {e['n']} | {100 * e['isolation_rate']:.1f} % "
                f"| {ms(e['delay_ms'])} | {ms(e['detection_ms'])} "
                f"| {ob['n']}, {ob_rate}, {ob_ms} | {scale} |"
            )
    lines += [
        "",
        f"False alarms in failure-free time: **{summary['false_alarms']}** over "
        f"{summary['healthy_seconds']:.0f} s watched; a healthy joint announced failed while "
        f"another had failed: {summary['wrong_joint']}.",
    ]
    surv = summary.get("survival")
    if surv:
        lines += [
            "",
            "| method | robot | survived, observer | survived, oracle | difference (points) |",
            "|---|---|---|---|---|",
        ]
        for m, per in surv.items():
            for robot, e in per.items():
                ob, orc = e["observer"], e["oracle"]
                o_txt = (
                    "–"
                    if orc is None
                    else f"{orc['survived']}/{orc['n']} ({100 * orc['rate']:.1f} %)"
                )
                pts = "–" if e["points"] is None else f"{e['points']:+.1f}"
                lines.append(
                    f"| {m} | {robot} | {ob['survived']}/{ob['n']} ({100 * ob['rate']:.1f} %) "
                    f"| {o_txt} | {pts} |"
                )
    return "\n".join(lines) + "\n"
