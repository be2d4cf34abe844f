"""How large is the isolator's residual on healthy arms? The evidence its thresholds rest on.

Replays the first scenarios of the ``tuning`` campaign (seed 1, never ``standard``) per robot
with their failures removed, with ``hqp_gfs`` under the observer (the scenario's plant error
and sensor), and records every tick's residual e = r̄ − b, filtered command τ̂ and velocity.
It then reports, per robot and sensor kind, the largest |e| per joint (3-tick running minimum,
as the detector needs three ticks in a row), and the largest e / θ under the default
:class:`~ftc_opt.detection.IsolationSettings`: below 1 means no false alarm on those replays.

    python experiments/tune_detection.py [--n 20] [--out results/tuning/detection]
"""

from __future__ import annotations

import ftc_opt  # noqa: F401  # isort: skip  (first: it pins OpenBLAS's kernels, ftc_opt._blas)
import argparse
import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from ftc_opt import atomic
from ftc_opt.app.campaign import episode as E
from ftc_opt.app.provenance import provenance
from ftc_opt.campaign.distribution import load_distribution
from ftc_opt.campaign.sampling import sample_scenarios
from ftc_opt.detection import IsolationSettings, ObservedController
from ftc_opt.machine import machine_description

_TRACE: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []


class _Recording(ObservedController):
    """ObservedController that never decides (θ₀ huge) and records what the isolator sees."""

    def __init__(self, inner: Any, sensor: Any = None) -> None:
        super().__init__(inner, IsolationSettings(threshold_floor=1e9), sensor=sensor)

    def compute(self, st, ref, actuation, t):  # type: ignore[no-untyped-def]
        out = super().compute(st, ref, actuation, t)
        iso = self.isolator
        _TRACE.append(
            (iso.residual - iso.baseline, self.observer.tau_filtered.copy(), st.qd.copy())
        )
        return out


def _running_min3(x: np.ndarray) -> np.ndarray:
    return np.minimum(np.minimum(x[2:], x[1:-1]), x[:-2])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20, help="scenarios per robot")
    ap.add_argument("--out", default="results/tuning/detection")
    args = ap.parse_args()
    out = atomic.check_output_dir(Path(args.out))
    dist = load_distribution("tuning")
    s = IsolationSettings()
    E.ObservedController = _Recording  # type: ignore[misc]
    result: dict[str, Any] = {"settings": dataclasses.asdict(s), "robots": {}}
    for robot in dist.robots:
        r = E.campaign_robot(robot)
        theta0 = s.threshold_floor + s.threshold_per_tau_max * r.tau_max
        scenarios = [sc for sc in sample_scenarios(dist, {robot: r}) if sc.robot == robot]
        per: dict[str, dict[str, Any]] = {}
        for sc in scenarios[: args.n]:
            _TRACE.clear()
            E.run_campaign_episode(dataclasses.replace(sc, failures=()), "hqp_gfs", "observer")
            skip = s.warmup_ticks
            e = np.array([x[0] for x in _TRACE])[skip:]
            tf = np.array([x[1] for x in _TRACE])[skip:]
            qd = np.array([x[2] for x in _TRACE])[skip:]
            theta = theta0 + s.threshold_relative * np.abs(tf) + s.threshold_velocity * np.abs(qd)
            kind = "exact" if sc.sensor.exact else "noisy"
            g = per.setdefault(kind, {"episodes": 0, "max_abs_e": np.zeros(r.nq), "ratio": 0.0})
            g["episodes"] += 1
            g["max_abs_e"] = np.maximum(g["max_abs_e"], _running_min3(np.abs(e)).max(0))
            g["ratio"] = max(g["ratio"], float(_running_min3(np.abs(e) / theta).max()))
            print(f"{robot} {sc.index:3d} {kind}: worst e/θ so far {g['ratio']:.2f}", flush=True)
        result["robots"][robot] = {
            kind: {
                "episodes": g["episodes"],
                "max_abs_residual": dict(
                    zip(r.joint_names, (float(x) for x in g["max_abs_e"]), strict=True)
                ),
                "worst_ratio": g["ratio"],
            }
            for kind, g in per.items()
        }
    result["machine"] = machine_description()
    result.update(provenance())
    path = atomic.write_json(out / "healthy_residuals.json", result)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
