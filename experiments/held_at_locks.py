"""What held each joint the observer announced locked on `tuning`, behind ``held_fraction``.

Every `tuning` episode (seed 1, never `standard`) of the kept isolator's campaign
(``results/tuning/isolation_lock/lock_wait_observer``) with a locked announcement is run again
with the observer and the default isolator; the run must give the committed log digest. At each
locked announcement the torque the observer saw holding the joint over its lock window,
λ̂ = :func:`~ftc_opt.detection.evidence.held_since_onset` on the same ticks as the isolator's
held-torque test, is recorded with the joint's θ₀ and the joint's true mode at that time
(``free``, ``locked``, ``degraded``, or none: a healthy joint).

    python experiments/held_at_locks.py [--campaign DIR] [--out FILE]

Writes FILE (default ``results/tuning/isolation_held/at_locks.json``): one row per locked
announcement, and per true mode the count and the counts with λ̂ below 0.15 θ₀ and 0.3 θ₀.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from ftc_opt import atomic
from ftc_opt.app.campaign.episode import campaign_robot, run_campaign_episode
from ftc_opt.app.provenance import provenance
from ftc_opt.campaign import distribution as dist
from ftc_opt.campaign.sampling import sample_scenario
from ftc_opt.detection import evidence, isolation

FRACTIONS = (0.15, 0.3)


def _recorder(rows: list[dict[str, Any]]) -> Any:
    """A replacement of FaultIsolator._set that records λ̂ at each locked announcement."""
    original = isolation.FaultIsolator._set

    def _set(self: isolation.FaultIsolator, j: int, mode: Any, scale: float = 1.0) -> None:
        if mode is isolation.JointMode.LOCKED:
            k0, s = int(self._onset[j]), self.settings
            _, recent, *_ = isolation.lock_window(self._q_hist[:, j], self._n, k0, s, self.dt)
            e, tau = self._e_hist[:, j], self._tau_hist[:, j]
            held = evidence.held_since_onset(e, tau, self._n, k0, self._response, len(recent))
            rows.append(
                {
                    "t": round(self._t, 6),
                    "joint": self.robot.joint_names[j],
                    "held": held,
                    "theta0": float(self._theta0[j]),
                }
            )
        original(self, j, mode, scale)

    return original, _set


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--campaign", type=Path, default=Path("results/tuning/isolation_lock/lock_wait_observer")
    )
    ap.add_argument("--out", type=Path, default=Path("results/tuning/isolation_held/at_locks.json"))
    args = ap.parse_args()
    spec = dist.PRESETS["tuning"]
    lines = [json.loads(x) for x in (args.campaign / "episodes.jsonl").read_text().splitlines()]
    robots: dict[str, Any] = {}
    out_rows: list[dict[str, Any]] = []
    rows: list[dict[str, Any]] = []
    original, recorder = _recorder(rows)
    isolation.FaultIsolator._set = recorder  # type: ignore[method-assign]
    try:
        for line in lines:
            if not any(d["mode"] == "locked" for d in line.get("detection") or []):
                continue
            robot = robots.setdefault(line["robot"], campaign_robot(line["robot"]))
            scenario = sample_scenario(spec, robot, int(line["index"]))
            assert scenario.id == line["scenario_id"], (scenario.id, line["scenario_id"])
            rows.clear()
            rec = run_campaign_episode(scenario, line["method"], "observer")
            if rec["outcome"]["log_sha256"] != line["log_sha256"]:
                raise SystemExit(f"{scenario.id} {line['method']}: not the committed episode")
            for row in rows:
                truth = [
                    f.mode
                    for f in scenario.failures
                    if f.joint == row["joint"]
                    and f.t_fail <= row["t"]
                    and (f.t_recover is None or row["t"] < f.t_recover)
                ]
                out_rows.append(
                    {
                        "scenario_id": scenario.id,
                        "robot": line["robot"],
                        "method": line["method"],
                        **row,
                        "true_mode": truth[0] if truth else "healthy",
                    }
                )
    finally:
        isolation.FaultIsolator._set = original  # type: ignore[method-assign]
    by_mode: dict[str, dict[str, int]] = {}
    for r in out_rows:
        m = by_mode.setdefault(r["true_mode"], {"n": 0, **{f"below_{c}": 0 for c in FRACTIONS}})
        m["n"] += 1
        for c in FRACTIONS:
            m[f"below_{c}"] += abs(r["held"]) < c * r["theta0"]
    atomic.write_json(
        args.out,
        {"campaign": str(args.campaign), "by_true_mode": by_mode, "rows": out_rows, **provenance()},
    )
    print(json.dumps(by_mode, indent=1))


if __name__ == "__main__":
    main()
