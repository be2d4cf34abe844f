"""Choose the `hqp_gfs` settings on the `tuning` campaign (its own seed), never on `standard`.

Each candidate :class:`~ftc_opt.control.hqp.HqpSettings` runs the first ``--n`` scenarios of the
`tuning` preset per robot (the same scenarios for every candidate); the rule: the candidate with the
most survived episodes over both robots wins, ties broken by fewer `tracking_error` halts, then by
the order below (simplest first). The winner becomes the default of ``HqpSettings`` and is judged on
`standard` (docs/campaigns.md, docs/hqp.md).

    python experiments/tune_hqp_campaign.py [--n 40] [--robot humanoid_arm panda]
        [--candidate NAME ...] [--out results/tuning/hqp_campaign]

Writes ``<out>/<robot>.json`` (one process per robot may run at once) with, per candidate, the
survived count, halts by (cause, failure mode) and the slowest tick, and ``<out>/chosen.json``
with the rule applied to every robot file present.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

from campaign_tuning import main

from ftc_opt.app.campaign.episode import ScenarioRun, campaign_robot
from ftc_opt.app.methods import symbolic_dynamics
from ftc_opt.campaign.distribution import PRESETS
from ftc_opt.campaign.sampling import sample_scenario
from ftc_opt.control.hqp import HqpSettings, gfs_hqp
from ftc_opt.indices import GfsIndex


def _three(**kw: Any) -> HqpSettings:
    """A candidate with the third (joint damping) level, the default until two_levels_no_box was
    chosen (results/tuning/hqp_campaign_unboxed): the candidates keep what they were run with."""
    return HqpSettings(regularisation_level=True, **kw)


def _boxed(**kw: Any) -> HqpSettings:
    """A three-level candidate with the hard limit box on failed joints, the default until
    no_failed_box was chosen (results/tuning/hqp_campaign)."""
    return _three(failed_joint_box=True, **kw)


CANDIDATES: dict[str, HqpSettings] = {
    "defaults_before": _boxed(
        preview_time=0.35, self_motion_margin=0.25, posture_gain=0.0, damping=5.0
    ),
    "preview_0.2": _boxed(preview_time=0.2),
    "preview_0.2_margin_0.1": _boxed(preview_time=0.2, self_motion_margin=0.1),
    # one QP fewer a tick: the GFS level's damping term regularises (simpler, so placed first)
    "two_levels_no_box": HqpSettings(regularisation_level=False),
    # the defaults (two levels) with still free joints modelled as held by their gearbox
    # (HeldJoints: q̈ = 0, coupling torque within ±f N m while |q̇| < 0.05 rad/s)
    "held_0.25": HqpSettings(held_speed=0.05, held_friction=0.25),
    "held_0.5": HqpSettings(held_speed=0.05, held_friction=0.5),
    "no_failed_box": _three(failed_joint_box=False),
    "hold_failed_100": _boxed(failed_joint_stiffness=100.0, failed_joint_damping=20.0),
    "hold_failed_100_no_box": _three(
        failed_joint_stiffness=100.0, failed_joint_damping=20.0, failed_joint_box=False
    ),
    "preview_steer_5_no_box": _three(failed_joint_damping=5.0, failed_joint_box=False),
    "preview_steer_5": _boxed(failed_joint_damping=5.0),
    "preview_hold_25_no_box": _three(
        failed_joint_damping=10.0, failed_joint_stiffness=25.0, failed_joint_box=False
    ),
    "passive_5": _boxed(passive_damping=5.0),
    "posture_25": _boxed(posture_gain=25.0, damping=10.0),
    "fast_gfs": _boxed(preview_time=0.2, gfs_levenberg=1e-3),
    "fast_gfs_margin_0.1": _boxed(preview_time=0.2, gfs_levenberg=1e-3, self_motion_margin=0.1),
    "fast_gfs_margin_0.1_mu1e-5": _boxed(
        preview_time=0.2, gfs_levenberg=1e-3, self_motion_margin=0.1, task_levenberg=1e-5
    ),
    "posture_100": _boxed(posture_gain=100.0, damping=20.0),
    "posture_100_preview_0.2": _boxed(posture_gain=100.0, damping=20.0, preview_time=0.2),
    # SelfMotionSpeedLimit: how fast the self-motion may move a joint that may fail (anticipated,
    # failed or degraded) and any other joint (a second failure can strike any joint)
    "anticipated_1": _boxed(anticipated_speed=1.0),
    "anticipated_1_self_2": _boxed(anticipated_speed=1.0, self_motion_speed=2.0),
    "anticipated_1.5_self_2.5": _boxed(anticipated_speed=1.5, self_motion_speed=2.5),
    "anticipated_0.5_self_1.5": _boxed(anticipated_speed=0.5, self_motion_speed=1.5),
    "anticipated_1_self_2_alpha_0.5": _boxed(
        anticipated_speed=1.0, self_motion_speed=2.0, gfs_reduction=0.5
    ),
    # FailedJointSpeedLimit: a speed barrier on the free and degraded joints above the hand
    # (v, rad/s, under the halting rule's 3 rad/s; γ, 1/s), with the defaults chosen before
    "barrier_2.8_rate_10": _boxed(speed_barrier=2.8, speed_barrier_rate=10.0),
    "barrier_2.8_rate_30": _boxed(speed_barrier=2.8, speed_barrier_rate=30.0),
    "barrier_2.5_rate_10": _boxed(speed_barrier=2.5, speed_barrier_rate=10.0),
    "barrier_2.5_rate_30": _boxed(speed_barrier=2.5, speed_barrier_rate=30.0),
    # The speed and barrier passes again without the box (no_failed_box chosen since): a free
    # joint now ends its episodes by passing 3 rad/s rather than by the hand's tracking error
    "barrier_2.8_rate_10_no_box": _three(speed_barrier=2.8, speed_barrier_rate=10.0),
    "barrier_2.8_rate_30_no_box": _three(speed_barrier=2.8, speed_barrier_rate=30.0),
    "barrier_2.5_rate_30_no_box": _three(speed_barrier=2.5, speed_barrier_rate=30.0),
    "anticipated_0.5_self_1.5_no_box": _three(anticipated_speed=0.5, self_motion_speed=1.5),
    "anticipated_1.5_self_2.5_no_box": _three(anticipated_speed=1.5, self_motion_speed=2.5),
}


def run_candidate(name: str, robot_name: str, n: int) -> dict[str, Any]:
    robot = campaign_robot(robot_name)
    dyn = symbolic_dynamics(robot)
    survived = 0
    halts: Counter[str] = Counter()
    slowest = 0.0
    for i in range(n):
        sc = sample_scenario(PRESETS["tuning"], robot, i)
        index = GfsIndex(robot, list(sc.anticipated), dynamics=dyn)
        ctrl = gfs_hqp(robot, list(sc.anticipated), CANDIDATES[name], gfs_index=index)
        setup = ScenarioRun.of(robot, sc)
        res = setup.run(ctrl, index, setup.sensor)
        survived += res.completed
        if res.halt is not None:
            halts[f"{res.halt['cause']}/{sc.primary.mode}"] += 1
        if res.n_ticks:
            slowest = max(slowest, float(res.tick_us.max()))
    halts_sorted = dict(sorted(halts.items()))
    return {"n": n, "survived": survived, "halts": halts_sorted, "max_tick_us": slowest}


if __name__ == "__main__":
    main(__doc__, CANDIDATES, run_candidate, "results/tuning/hqp_campaign", repr)
