"""Fault campaigns: the sampler, the plant and sensor, exception-to-halt, atomic files, resume,
and bit-identical results across engines, worker counts and hash seeds."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from ftc_opt import atomic
from ftc_opt.app.campaign import engine as engine_mod
from ftc_opt.app.campaign import episode as episode_mod
from ftc_opt.app.campaign.engine import CampaignStore, run_campaign
from ftc_opt.app.campaign.summary import (
    digest,
    summarise,
    wilson,
    write_detection_summary,
    write_summary,
)
from ftc_opt.campaign.distribution import (
    PRESETS,
    CampaignError,
    Scenario,
    ScenarioDistribution,
    load_distribution,
)
from ftc_opt.campaign.plant import JointSensor, build_plant, plant_robot
from ftc_opt.campaign.sampling import sample_scenario, sample_scenarios
from ftc_opt.errors import UnknownNameError
from ftc_opt.model.robot import load_robot

TINY = ScenarioDistribution(
    name="tiny",
    robots=("panda",),
    scenarios_per_robot=2,
    seed=7,
    methods=("osf_damping", "osf"),
    failure_window=(0.2, 0.3),
    after_failure=0.3,
    motion_start=0.1,
)
"""Four very short episodes of controllers with no compiled code, for engine tests."""


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


@pytest.fixture(scope="module")
def arm():
    return load_robot("humanoid_arm")


# ---------------------------------------------------------------------- sampler
def test_sampler_is_a_function_of_seed_robot_and_index(panda) -> None:
    d = PRESETS["standard"]
    a = sample_scenario(d, panda, 5)
    b = sample_scenario(d, panda, 5)
    assert a == b and a.id == b.id
    # independent of how many scenarios are drawn, and of the other robots in the campaign
    more = dataclasses.replace(d, robots=("humanoid_arm", "panda"), scenarios_per_robot=7)
    alone = dataclasses.replace(d, robots=("panda",), scenarios_per_robot=6)
    s1 = sample_scenarios(more)[7 + 5]
    s2 = sample_scenarios(alone, {"panda": panda})[5]
    assert s1 == a and s2 == a
    # another seed, another draw
    c = sample_scenario(dataclasses.replace(d, seed=d.seed + 1), panda, 5)
    assert c.id != a.id


def test_scenario_round_trips_through_json_with_the_same_id(arm) -> None:
    for i in range(20):
        s = sample_scenario(PRESETS["standard"], arm, i)
        back = Scenario.from_dict(json.loads(json.dumps(s.to_dict())))
        assert back == s and back.id == s.id


def test_ids_are_distinct_and_content_derived(arm) -> None:
    scen = [sample_scenario(PRESETS["standard"], arm, i) for i in range(60)]
    assert len({s.id for s in scen}) == 60
    s = scen[0]
    moved = dataclasses.replace(s, duration=s.duration + 0.001)
    assert moved.id != s.id


def test_sampled_parameters_lie_in_their_ranges(arm, panda) -> None:
    d = PRESETS["standard"]
    seen_modes, seen_motions, seen_starts = set(), set(), set()
    for robot in (arm, panda):
        for i in range(120):
            s = sample_scenario(d, robot, i)
            f0 = s.primary
            assert d.failure_window[0] <= f0.t_fail <= d.failure_window[1] + 1e-3
            assert math.isclose(s.duration, f0.t_fail + d.after_failure, abs_tol=1e-3)
            assert len({f.joint for f in s.failures}) == len(s.failures)
            for f in s.failures:
                assert f.joint in robot.joint_names
                if f.mode == "degraded":
                    assert d.degraded_scale[0] <= f.scale <= d.degraded_scale[1]
                else:
                    assert f.scale == 0.0
                if f.t_recover is not None:
                    lo, hi = d.recovery_delay
                    assert lo - 1e-3 <= f.t_recover - f.t_fail <= hi + 1e-3
            q0 = np.array(s.q0)
            assert np.all(q0 >= robot.q_min) and np.all(q0 <= robot.q_max)
            if s.start == "near_limit":
                gap = np.minimum(q0 - robot.q_min, robot.q_max - q0)
                lo, hi = d.near_limit_distance
                assert np.any((gap >= lo - 1e-12) & (gap <= hi + 1e-12))
            m = s.motion
            if m.family == "straight":
                assert d.straight_amplitude[0] <= m.amplitude <= d.straight_amplitude[1]
                assert math.isclose(np.linalg.norm(m.axis), 1.0)
            if m.family == "circle":
                assert d.circle_radius[0] <= m.radius <= d.circle_radius[1]
                assert abs(np.dot(m.axis, m.axis2)) < 1e-12
            if m.family == "p2p":
                assert 1 <= len(m.displacements) <= 3
                assert all(np.linalg.norm(x) <= d.move_length[1] + 1e-12 for x in m.displacements)
            p = s.plant
            assert all(d.damping[0] <= x <= d.damping[1] for x in p.extra_damping)
            assert all(d.frictionloss[0] <= x <= d.frictionloss[1] for x in p.frictionloss)
            assert all(abs(x - 1) <= d.mass_error for x in p.mass_scale)
            assert all(abs(c) <= d.com_error for off in p.com_offset for c in off)
            seen_modes.add(f0.mode)
            seen_motions.add(m.family)
            seen_starts.add(s.start)
    assert seen_modes == {"free", "locked", "degraded"}
    assert seen_motions == {"hold", "straight", "circle", "p2p"}
    assert seen_starts == {"home", "random", "near_limit"}


def test_presets_and_toml_files(tmp_path: Path) -> None:
    smoke = load_distribution("smoke")
    assert smoke.n_episodes <= 16
    std = load_distribution("standard")
    assert std.scenarios_per_robot >= 150
    assert set(std.methods) == {"osf_damping", "osf_gfs", "hqp_gfs", "mpc_gfs"}
    assert len({p.seed for p in PRESETS.values()}) == len(PRESETS)  # tuning ≠ judging seeds
    f = tmp_path / "mine.toml"
    f.write_text('robots = ["panda"]\nscenarios_per_robot = 4\nseed = 9\nrecovery = 0.0\n')
    d = load_distribution(f)
    assert d.name == "mine" and d.robots == ("panda",) and d.recovery == 0.0
    f.write_text("scenarios = 4\n")
    with pytest.raises(UnknownNameError, match="scenarios"):
        load_distribution(f)
    f.write_text("failure_window = [2.0, 1.0]\n")
    with pytest.raises(CampaignError, match="failure_window"):
        load_distribution(f)
    with pytest.raises(CampaignError, match="neither a preset"):
        load_distribution("no_such_campaign")


# ---------------------------------------------------------------------- plant and sensor
def test_plant_applies_the_model_error_and_leaves_the_robot_alone(arm) -> None:
    d = dataclasses.replace(PRESETS["standard"], plant_error=1.0)
    s = sample_scenario(d, arm, 3)
    m = build_plant(arm, s.plant)
    m0 = arm.mj_model
    for b, name in enumerate(s.plant.bodies):
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        assert m.body_mass[bid] == pytest.approx(m0.body_mass[bid] * s.plant.mass_scale[b])
        np.testing.assert_allclose(m.body_ipos[bid] - m0.body_ipos[bid], s.plant.com_offset[b])
    np.testing.assert_allclose(m.dof_damping - m0.dof_damping, s.plant.extra_damping)
    np.testing.assert_allclose(m.dof_frictionloss, s.plant.frictionloss)
    # MuJoCo's own mass matrix of the plant differs from the nominal one
    d0, d1 = mujoco.MjData(m0), mujoco.MjData(m)
    for dd, mm in ((d0, m0), (d1, m)):
        dd.qpos[:] = arm.home
        mujoco.mj_forward(mm, dd)
    assert abs(d1.qfrc_bias - d0.qfrc_bias).max() > 1e-3
    assert arm.mj_model.dof_frictionloss.max() == 0.0  # the robot's model is untouched


@pytest.mark.parametrize("name", ["humanoid_arm", "panda"])
def test_plant_robot_has_the_plant_dynamics(name: str) -> None:
    """The Pinocchio model of plant_robot against MuJoCo's own mass matrix and bias forces of
    the perturbed plant, on random states; the nominal model is measurably off."""
    import pinocchio as pin

    r = load_robot(name)
    d = dataclasses.replace(PRESETS["standard"], plant_error=1.0)
    m = build_plant(r, sample_scenario(d, r, 3).plant)
    pr = plant_robot(r, m)
    assert pr.mj_model is m and r.model.inertias[2] != pr.model.inertias[2]
    np.testing.assert_array_equal(pr.damping, m.dof_damping[: r.nq])
    md, rng = mujoco.MjData(m), np.random.default_rng(5)
    M = np.zeros((m.nv, m.nv))
    worst = {"plant": 0.0, "nominal": 0.0}
    for _ in range(20):
        q = rng.uniform(np.maximum(r.q_min, -3.0), np.minimum(r.q_max, 3.0))
        qd = rng.normal(0.0, 1.0, r.nq)
        md.qpos[:], md.qvel[:] = q, qd
        mujoco.mj_forward(m, md)
        mujoco.mj_fullM(m, md, M)
        for key, model in (("plant", pr.model), ("nominal", r.model)):
            pd = model.createData()
            Mp = pin.crba(model, pd, q)
            Mp = np.triu(Mp) + np.triu(Mp, 1).T
            nle = pin.nonLinearEffects(model, pd, q, qd)
            err = max(np.abs(M - Mp).max(), np.abs(md.qfrc_bias - nle).max())
            worst[key] = max(worst[key], err / max(np.abs(M).max(), np.abs(nle).max()))
    assert worst["plant"] < 1e-9
    assert worst["nominal"] > 1e-3


def test_plant_robot_rejects_a_plant_of_another_arm() -> None:
    r, other = load_robot("humanoid_arm"), load_robot("panda")
    with pytest.raises(CampaignError, match=r"'shoulder_pitch' of humanoid_arm .*panda_joint1"):
        plant_robot(r, other.mj_model)


def test_sensor_noise_and_quantisation_are_reproducible() -> None:
    from ftc_opt.campaign.distribution import SensorSpec

    spec = SensorSpec(q_noise=1e-4, q_quantum=1e-3, qd_noise=1e-2, qd_quantum=0.0, seed=3)
    sens = JointSensor(spec)
    q, qd = np.linspace(-1, 1, 7), np.zeros(7)
    qm, qdm = np.zeros(7), np.zeros(7)
    sens.measure(q, qd, qm, qdm)
    np.testing.assert_allclose(qm / 1e-3, np.round(qm / 1e-3), atol=1e-9)  # on the grid
    assert np.abs(qm - q).max() <= 5e-4 + 5e-4  # quantum/2 plus a few σ
    assert np.abs(qdm).max() > 0  # velocity noise present
    first = qm.copy()
    sens.reset()
    sens.measure(q, qd, qm, qdm)
    np.testing.assert_array_equal(qm, first)


# ---------------------------------------------------------------------- episodes never raise
def test_a_controller_that_cannot_be_built_is_a_recorded_halt(panda, monkeypatch) -> None:
    def broken(*args, **kwargs):
        raise RuntimeError("factory exploded")

    monkeypatch.setattr(episode_mod, "make_controller", broken)
    s = sample_scenario(TINY, panda, 0)
    rec = episode_mod.run_campaign_episode(s, "osf")
    halt = rec["outcome"]["halt"]
    assert rec["outcome"]["survived"] is False
    assert halt["cause"] == "controller_error"
    assert halt["exception"] == {"type": "RuntimeError", "message": "factory exploded"}


def test_any_exception_in_the_loop_is_a_recorded_halt(panda) -> None:
    from ftc_opt.control.base import Controller
    from ftc_opt.simulation import hand_position, run_episode
    from ftc_opt.trajectories import Regulation

    class Flaky(Controller):
        def compute(self, st, ref, actuation, t):
            if t >= 0.01:
                return np.zeros(self.k) / np.array([1.0, 2.0])  # a NumPy ValueError
            return np.asarray(st.g, dtype=float).copy()

    class BadReference(Regulation):
        def sample(self, t, out):
            if t >= 0.02:
                raise ZeroDivisionError("reference broke")
            return super().sample(t, out)

    x0 = hand_position(panda, panda.home)
    res = run_episode(panda, Flaky(panda), Regulation(x0), None, 0.1, anticipated=[])
    assert res.halt is not None and res.halt["cause"] == "controller_error"
    assert res.halt["exception"]["type"] == "ValueError"
    assert res.halt["t"] == pytest.approx(0.01)
    ref = BadReference(x0)

    class Gravity(Controller):
        def compute(self, st, r, actuation, t):
            return np.asarray(st.g, dtype=float).copy()

    res = run_episode(panda, Gravity(panda), ref, None, 0.1, anticipated=[])
    assert res.halt is not None and res.halt["cause"] == "simulator_error"
    assert res.halt["exception"] == {"type": "ZeroDivisionError", "message": "reference broke"}


def test_degraded_actuator_delivers_its_fraction(panda) -> None:
    from ftc_opt.app.methods import make_controller
    from ftc_opt.simulation import FailureSchedule, hand_position, run_episode
    from ftc_opt.trajectories import Regulation

    sched = FailureSchedule.single(panda, "panda_joint2", 0.05, mode="degraded", scale=0.3)
    ctrl = make_controller(panda, "osf_damping", [])
    res = run_episode(panda, ctrl, Regulation(hand_position(panda, panda.home)), sched, 0.1)
    after = res.t >= 0.05
    tau = np.clip(res.tau_cmd, -panda.tau_max, panda.tau_max)
    np.testing.assert_allclose(res.tau_applied[after, 1], 0.3 * tau[after, 1], rtol=1e-12)
    np.testing.assert_allclose(res.tau_applied[~after, 1], tau[~after, 1], rtol=1e-12)
    assert not res.failed.any()  # a degraded actuator is not announced to the controller


# ---------------------------------------------------------------------- files and resume
def test_atomic_write_leaves_no_partial_file(tmp_path: Path) -> None:
    dest = tmp_path / "out.json"
    atomic.write_json(dest, {"a": 1})

    class Boom:
        pass

    with pytest.raises(TypeError):
        atomic.write_json(dest, {"a": Boom()})  # fails while serialising
    with pytest.raises(KeyboardInterrupt), atomic.atomic_open(dest) as f:
        f.write('{"half": ')
        raise KeyboardInterrupt
    assert json.loads(dest.read_text()) == {"a": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]


def test_output_path_errors_before_any_episode(tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("")
    with pytest.raises(atomic.OutputPathError, match="not a folder"):
        run_campaign(TINY, f, engine="serial", progress=False, echo=lambda s: None)
    with pytest.raises(CampaignError, match="engine"):
        run_campaign(TINY, tmp_path / "x", engine="dask", progress=False)  # type: ignore[arg-type]


def test_resume_after_interruption_gives_the_same_results(tmp_path: Path, monkeypatch) -> None:
    full = tmp_path / "full"
    run_campaign(TINY, full, engine="serial", progress=False, echo=lambda s: None)
    ref = CampaignStore(full).records()
    assert len(ref) == 4

    real = engine_mod._episode_task
    calls = {"n": 0}

    def interrupted(scenario, method, detection):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(scenario, method, detection)

    part = tmp_path / "part"
    monkeypatch.setattr(engine_mod, "_episode_task", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_campaign(TINY, part, engine="serial", progress=False, echo=lambda s: None)
    files = sorted((part / "episodes").iterdir())
    assert len(files) == 2 and all(p.suffix == ".json" for p in files)  # no temporary files
    monkeypatch.setattr(engine_mod, "_episode_task", real)
    prog = run_campaign(TINY, part, engine="serial", progress=False, echo=lambda s: None)
    assert prog.skipped == 2 and prog.finished == 2
    assert digest(CampaignStore(part).records()) == digest(ref)


def test_summary_statistics(tmp_path: Path) -> None:
    lo, hi = wilson(8, 10)
    assert (lo, hi) == pytest.approx((0.4901624, 0.9433178), abs=1e-6)  # textbook values
    assert wilson(0, 10)[0] == 0.0 and wilson(10, 10)[1] == pytest.approx(1.0)
    run_campaign(TINY, tmp_path / "tiny", engine="serial", progress=False, echo=lambda s: None)
    recs = CampaignStore(tmp_path / "tiny").records()
    s = summarise(recs)
    assert s["episodes"] == 4
    for m in TINY.methods:
        e = s["methods"][m]["panda"]
        assert e["n"] == 2
        assert e["survived"] == sum(r["outcome"]["survived"] for r in recs if r["method"] == m)
        assert e["tick_us"]["max"] >= e["tick_us"]["p99"] * 0.97
        slow = e["slowest_tick_ms"]  # per-episode slowest ticks, from the records themselves
        walls = [r["timing"]["tick_us"]["max"] / 1e3 for r in recs if r["method"] == m]
        cpus = [r["timing"]["tick_us"]["cpu_max"] / 1e3 for r in recs if r["method"] == m]
        assert slow["wall"]["max"] == pytest.approx(max(walls)) == e["tick_us"]["max"] / 1e3
        assert slow["wall"]["within_bound"] == sum(w <= slow["bound"] for w in walls)
        assert slow["cpu"]["max"] == pytest.approx(max(cpus)) and max(cpus) <= max(walls)
    pair = s["paired"]["panda"]["osf vs osf_damping"]
    assert sum(pair.values()) == 2
    out = write_summary(tmp_path / "tiny", with_figures=True)
    assert out["digest"] == s["digest"]
    for name in ("summary.json", "tables.md", "episodes.jsonl", "survival_by_joint.png"):
        assert (tmp_path / "tiny" / name).is_file()


# ---------------------------------------------------------------------- reproducibility
def _digest_in_subprocess(out: Path, engine: str, hash_seed: str, workers: int = 1) -> str:
    code = (
        "import sys\n"
        "from pathlib import Path\n"
        "from ftc_opt.campaign.distribution import PRESETS\n"
        "from ftc_opt.app.campaign.engine import CampaignStore, run_campaign\n"
        "from ftc_opt.app.campaign.summary import digest\n"
        f"run_campaign(PRESETS['smoke'], Path({str(out)!r}), engine={engine!r}, "
        f"workers={workers}, progress=False, echo=lambda s: None)\n"
        f"print(digest(CampaignStore(Path({str(out)!r})).records()))\n"
    )
    env = {**os.environ, "PYTHONHASHSEED": hash_seed}
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=1200
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout.strip().splitlines()[-1]


def test_smoke_digest_is_identical_across_engines_workers_and_hash_seeds(tmp_path: Path) -> None:
    serial_a = _digest_in_subprocess(tmp_path / "a", "serial", "1")
    serial_b = _digest_in_subprocess(tmp_path / "b", "serial", "2")
    ray_2 = _digest_in_subprocess(tmp_path / "c", "ray", "3", workers=2)
    assert serial_a == serial_b == ray_2
    recs = CampaignStore(tmp_path / "a").records()
    assert len(recs) == PRESETS["smoke"].n_episodes
    assert all(r["outcome"]["log_sha256"] for r in recs)
    # per-episode outcomes too, not only the digest
    other = {(r["scenario_id"], r["method"]): r for r in CampaignStore(tmp_path / "c").records()}
    for r in recs:
        assert other[(r["scenario_id"], r["method"])]["outcome"] == r["outcome"]


def test_summary_ignores_files_of_another_plan_and_reruns_crashed_episodes(tmp_path: Path) -> None:
    out = tmp_path / "tiny"
    run_campaign(TINY, out, engine="serial", progress=False, echo=lambda s: None)
    store = CampaignStore(out)
    recs = store.records()
    ref = digest(recs)
    # a file left by an earlier, different distribution in the same folder
    stale = dict(recs[0], scenario_id="0000000000000000")
    atomic.write_json(store.path("0000000000000000", stale["method"]), stale)
    assert len(store.records()) == len(recs) and store.stale() == 1
    assert write_summary(out, with_figures=False)["stale_files_ignored"] == 1
    # a worker that died on every retry: recorded, not done, rerun on resume
    victim = recs[1]
    crash = engine_mod._crash_record(
        Scenario.from_dict(victim["scenario"]), victim["method"], RuntimeError("node 10.0.0.7 lost")
    )
    atomic.write_json(store.path(victim["scenario_id"], victim["method"]), crash)
    assert not store.done(victim["scenario_id"], victim["method"])
    prog = run_campaign(TINY, out, engine="serial", progress=False, echo=lambda s: None)
    assert prog.finished == 1
    assert digest(store.records()) == ref
    # exception messages do not enter the digest (types do)
    a = dict(recs[0], outcome=crash["outcome"])
    b = json.loads(json.dumps(a))
    b["outcome"]["halt"]["exception"]["message"] = "node 10.0.0.9 lost"
    assert digest([a]) == digest([b])


def test_observer_campaign_records_decisions_and_is_summarised(tmp_path: Path) -> None:
    """The same tiny campaign with the observer: every episode carries the isolator's
    decisions and the lost torque, the detection summary names false alarms and survival
    against the oracle run, and a folder keeps the detection it was run with."""
    oracle = tmp_path / "campaigns" / "tiny"
    observer = tmp_path / "campaigns" / "tiny_observer"
    quiet = {"engine": "serial", "progress": False, "echo": lambda s: None}
    run_campaign(TINY, oracle, **quiet)  # type: ignore[arg-type]
    run_campaign(TINY, observer, detection="observer", **quiet)  # type: ignore[arg-type]
    records = CampaignStore(observer).records()
    assert len(records) == 4
    for rec in records:
        assert rec["detection"] == "observer"
        assert isinstance(rec["outcome"]["detection"], list)
        assert len(rec["outcome"]["lost_torque"]) == len(rec["scenario"]["failures"])
    assert all("detection" not in r["outcome"] for r in CampaignStore(oracle).records())
    write_summary(oracle, with_figures=False)
    write_summary(observer, with_figures=False)
    # the committed lines are enough to rebuild the detection figures
    from ftc_opt.app.campaign.detection import detection_summary, record_from_line

    lines = [json.loads(x) for x in (observer / "episodes.jsonl").read_text().splitlines()]
    rebuilt = detection_summary([record_from_line(x) for x in lines])
    assert rebuilt == detection_summary(records)
    path = write_detection_summary(observer, tmp_path)
    assert path == tmp_path / "detection" / "tiny_observer.json"
    det = json.loads(path.read_text())
    assert det["oracle_campaign"] == "tiny"
    assert set(det["survival"]) == set(TINY.methods)
    assert det["healthy_seconds"] > 0 and det["false_alarms"] >= 0
    assert write_detection_summary(oracle, tmp_path) is None
    with pytest.raises(CampaignError, match="detection='observer'"):
        run_campaign(TINY, observer, **quiet)  # type: ignore[arg-type]


def test_degraded_scale_is_judged_after_the_failure_and_after_observability() -> None:
    """A degraded elbow (s = 0.3) from 1 s that is asked for torque only from 1.5 s: 200 ms
    after the failure it is still believed healthy (error 0.7); 200 ms after it became
    observable it is announced at 0.32 (error 0.02). A failure whose window ends before that
    second check has only the first."""
    from ftc_opt.app.campaign.detection import detection_summary, failure_events

    def record(duration: float) -> dict[str, object]:
        return {
            "robot": "humanoid_arm",
            "method": "hqp_gfs",
            "scenario": {
                "duration": duration,
                "failures": [
                    {
                        "joint": "elbow_pitch",
                        "mode": "degraded",
                        "scale": 0.3,
                        "t_fail": 1.0,
                        "t_recover": None,
                    }
                ],
            },
            "outcome": {
                "halt": None,
                "detection": [
                    {"t": 1.52, "joint": "elbow_pitch", "mode": "pending", "scale": 1.0},
                    {"t": 1.53, "joint": "elbow_pitch", "mode": "degraded", "scale": 0.32},
                ],
                "lost_torque": [{"max": 5.0, "t_observable": 1.5, "source": "command"}],
            },
        }

    (ev,) = failure_events(record(3.0))
    assert ev["scale_error"] == pytest.approx(0.7)
    assert ev["observable_scale_error"] == pytest.approx(0.02)
    (short,) = failure_events(record(1.6))
    assert short["scale_error"] == pytest.approx(0.7) and "observable_scale_error" not in short
    entry = detection_summary([record(3.0), record(1.6)])["robots"]["humanoid_arm"]["degraded"]
    assert entry["scale_error"]["n"] == 2 and entry["scale_error"]["within_tolerance"] == 0.0
    assert entry["observable"]["scale_error"]["n"] == 1
    assert entry["observable"]["scale_error"]["within_tolerance"] == 1.0


def test_an_alarm_is_a_healthy_joint_announced_failed_whatever_the_path() -> None:
    """False alarms (no failure active) and wrong-joint detections (another joint failed) count
    each time a healthy joint is announced anything else: a detection ("pending") or a
    probation's direct verdict; the mode changes that follow an alarm do not count again."""
    from ftc_opt.app.campaign.detection import false_alarms

    def d(t: float, joint: str, mode: str) -> dict[str, object]:
        return {"t": t, "joint": joint, "mode": mode, "scale": 1.0}

    rec = {
        "scenario": {
            "duration": 4.0,
            "failures": [{"joint": "elbow_pitch", "mode": "free", "t_fail": 2.0, "t_recover": 3.0}],
        },
        "outcome": {
            "halt": None,
            "detection": [
                d(1.0, "wrist_pitch", "pending"),  # false alarm
                d(1.1, "wrist_pitch", "free"),  # the same alarm resolved
                d(1.5, "wrist_pitch", "healthy"),
                d(1.6, "wrist_pitch", "degraded"),  # a probation's verdict: a false alarm
                d(1.7, "wrist_pitch", "healthy"),
                d(2.01, "elbow_pitch", "pending"),  # the true failure
                d(2.02, "elbow_pitch", "free"),
                d(2.5, "shoulder_yaw", "degraded"),  # wrong joint, directly
                d(2.6, "shoulder_yaw", "healthy"),
                d(2.7, "shoulder_yaw", "pending"),  # wrong joint
                d(3.01, "elbow_pitch", "healthy"),
                d(3.5, "elbow_pitch", "pending"),  # false alarm after the recovery
            ],
        },
    }
    n_false, n_wrong, seconds = false_alarms(rec)
    assert (n_false, n_wrong) == (3, 2)
    assert seconds == pytest.approx(3.0)


def test_lost_torque_is_what_the_model_does_not_explain() -> None:
    """A locked joint's actuator applies nothing and its brake λ holds: the observer sees
    λ − Γ (Γ the clipped command); a free joint's −Γ. Through the observer's lag K_O Δt = 0.2 a
    step c from tick 6 reads c (1 − 0.8^(k − 6)) (the closed form); a torque sensor reads it one
    period late. The tick whose period the failure began in counts."""
    from types import SimpleNamespace

    r = load_robot("panda")
    n = 20
    t = np.arange(n) * 0.002
    tau = np.full((n, r.nq), 5.0)
    tau[:, 3] = 1e3  # clipped to τ_max
    brake = np.zeros((n, r.nq))
    brake[6:, 1] = 8.0  # joint 2 locked at t = 0.011 s (in tick 5's period), 8 N m from tick 6
    res = SimpleNamespace(
        t=t, tau_cmd=tau, brake_torque=brake, control_rate=500.0, tau_max=r.tau_max
    )
    iso = SimpleNamespace(threshold_floor_per_joint=np.full(r.nq, 1.0))  # observable at 2 N m
    failures = SimpleNamespace(
        failures=[
            SimpleNamespace(joint="panda_joint2", mode="locked", t_fail=0.011, t_recover=None),
            SimpleNamespace(joint="panda_joint4", mode="free", t_fail=0.01, t_recover=0.03),
        ]
    )
    observer = SimpleNamespace(
        isolator=iso, torque_sensing=False, observer=SimpleNamespace(gain=100.0, dt=0.002)
    )
    lost = episode_mod._lost_torque(res, failures, r, observer)
    # locked: −5 at tick 5 (λ = 0 yet), 8 − 5 = 3 from tick 6, lagged
    x = np.r_[-5.0, np.full(n - 6, 3.0)]
    y = np.zeros(x.size)
    for k in range(1, x.size):
        y[k] = 0.8 * y[k - 1] + 0.2 * x[k - 1]
    first = 5 + int(np.flatnonzero(np.abs(y) >= 2.0)[0])
    assert lost[0]["source"] == "brake"
    assert lost[0]["max"] == pytest.approx(np.abs(y).max())
    assert lost[0]["t_observable"] == pytest.approx(t[first])
    # free: −τ_max (the clipped command) from tick 5 to the recovery (ticks 5 … 14)
    free = r.tau_max[3] * (1.0 - 0.8 ** np.arange(10))
    assert lost[1]["source"] == "command"
    assert lost[1]["max"] == pytest.approx(free[-1])
    assert lost[1]["t_observable"] == pytest.approx(t[5 + int(np.flatnonzero(free >= 2.0)[0])])
    sensed = SimpleNamespace(isolator=iso, torque_sensing=True)
    lost = episode_mod._lost_torque(res, failures, r, sensed)
    assert lost[0] == {"max": 5.0, "t_observable": pytest.approx(t[6]), "source": "brake"}
    assert lost[1]["max"] == pytest.approx(r.tau_max[3])
    assert lost[1]["t_observable"] == pytest.approx(t[6])


def test_seen_torque_is_the_observers_residual_on_a_locked_joint() -> None:
    """The unexplained torque of a locked elbow (engaged mid-period, at an odd millisecond),
    through the observer's lag, against the MomentumObserver's own residual in an episode with
    exact sensing and the nominal plant."""
    from ftc_opt.app.experiments import SCENARIOS, give_preview
    from ftc_opt.campaign.distribution import FailureSpec
    from ftc_opt.detection import ObservedController
    from ftc_opt.detection import observer as observer_mod
    from ftc_opt.simulation import FailureSchedule, hand_position, run_episode

    r = load_robot("humanoid_arm")
    c = ObservedController(episode_mod.make_controller(r, "hqp_gfs", ["shoulder_roll"]))
    seen_r: list[np.ndarray] = []
    update = observer_mod.MomentumObserver.update

    def record(self, *args):  # type: ignore[no-untyped-def]
        out = update(self, *args)
        seen_r.append(out.copy())
        return out

    traj = SCENARIOS["fast_motion"].trajectory(hand_position(r, r.home))
    give_preview(c, traj)
    j, t_fail = 3, 0.201
    sched = FailureSchedule.single(r, [r.joint_names[j]], t_fail, None, mode="locked")
    try:
        observer_mod.MomentumObserver.update = record  # type: ignore[method-assign]
        res = run_episode(r, c, traj, sched, 0.3, progress=False)
    finally:
        observer_mod.MomentumObserver.update = update  # type: ignore[method-assign]
    assert res.completed
    residual = np.array(seen_r)[-res.n_ticks :, j]  # the episode's ticks (not the warm-up's)
    f = FailureSpec(joint=r.joint_names[j], mode="locked", t_fail=t_fail, t_recover=None)
    t, seen, source = episode_mod.seen_torque(res, f, j, c.observer.gain * c.observer.dt)
    assert source == "brake"
    assert t[0] < t_fail  # the period the brake engaged in
    rows = np.searchsorted(res.t, t)
    assert np.abs(seen).max() > 5.0  # a real load
    np.testing.assert_allclose(seen, residual[rows], atol=0.02 * np.abs(seen).max())
