"""Choose the `mpc_gfs` horizon on the `tuning` campaign (its own seed), never on `standard`.

Each candidate (horizon N steps of Δt s, with the rest of
:class:`~ftc_opt.mpc.MpcController`'s defaults) runs the first ``--n`` scenarios of the `tuning`
preset per robot (the same scenarios for every candidate); the rule: the candidate with the most
survived episodes over both robots wins, ties broken by fewer `tracking_error` halts, then by the
order below (cheapest first). The winner becomes the default of ``MpcController`` and is judged
on `standard` (docs/campaigns.md).

    python experiments/tune_mpc_campaign.py [--n 40] [--robot humanoid_arm panda]
        [--candidate NAME ...] [--out results/tuning/mpc_campaign]

Writes ``<out>/<robot>.json`` (one process per robot may run at once) with, per candidate, the
survived count, halts by (cause, failure mode) and the median and slowest MPC tick, and
``<out>/chosen.json`` with the rule applied to every robot file present.
"""

from __future__ import annotations

import ftc_opt  # noqa: F401  # isort: skip  (first: it pins OpenBLAS's kernels, ftc_opt._blas)
from collections import Counter
from typing import Any

import numpy as np
from campaign_tuning import main

from ftc_opt.app.campaign.episode import ScenarioRun, campaign_robot
from ftc_opt.app.methods import gains_for, symbolic_dynamics
from ftc_opt.campaign.distribution import PRESETS
from ftc_opt.campaign.sampling import sample_scenario
from ftc_opt.indices import GfsIndex
from ftc_opt.mpc import MpcController

CANDIDATES: dict[str, dict[str, Any]] = {
    "N10_dt0.05": {"N": 10, "dt": 0.05},  # 0.5 s, the default before this choice
    "N10_dt0.1": {"N": 10, "dt": 0.1},  # 1 s at the same cost per solve
    "N20_dt0.05": {"N": 20, "dt": 0.05},  # 1 s, finer (about twice the cost per solve)
}


def run_candidate(name: str, robot_name: str, n: int) -> dict[str, Any]:
    robot = campaign_robot(robot_name)
    dyn = symbolic_dynamics(robot)
    g = gains_for(robot)
    survived = 0
    halts: Counter[str] = Counter()
    ticks: list[np.ndarray] = []
    for i in range(n):
        sc = sample_scenario(PRESETS["tuning"], robot, i)
        index = GfsIndex(robot, list(sc.anticipated), dynamics=dyn)
        ctrl = MpcController(
            robot,
            list(sc.anticipated),
            gains=g.task,
            hqp_settings=g.hqp,
            gfs_index=index,
            dynamics=dyn,
            **CANDIDATES[name],
        )
        setup = ScenarioRun.of(robot, sc)
        res = setup.run(ctrl, index, setup.sensor)
        survived += res.completed
        if res.halt is not None:
            halts[f"{res.halt['cause']}/{sc.primary.mode}"] += 1
        if res.n_ticks:
            ticks.append(res.tick_us)
    all_ticks = np.concatenate(ticks) if ticks else np.zeros(1)
    return {
        "n": n,
        "survived": survived,
        "halts": dict(sorted(halts.items())),
        "median_tick_us": float(np.median(all_ticks)),
        "max_tick_us": float(all_ticks.max()),
    }


if __name__ == "__main__":
    main(__doc__, CANDIDATES, run_candidate, "results/tuning/mpc_campaign", dict)
