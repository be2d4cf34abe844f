"""Failure detection: the observer against a known torque, each mode's isolation on short
episodes, no false alarm under model error and sensor noise, the locked-joint model of each
controller against MuJoCo's own dynamics of the braked arm."""

from __future__ import annotations

import copy
import functools
import itertools
from collections.abc import Callable
from dataclasses import replace

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from conftest import dynamics, gfs, robot

from ftc_opt.app.methods import make_controller
from ftc_opt.campaign.distribution import PlantSpec
from ftc_opt.campaign.plant import build_plant
from ftc_opt.control.base import Controller
from ftc_opt.control.hqp import gfs_hqp
from ftc_opt.control.osf import OsfController
from ftc_opt.detection import (
    TORQUE_SENSOR_ISOLATION,
    TORQUE_SENSOR_NOISE,
    EncoderSensor,
    IsolationSettings,
    JointMode,
    MomentumObserver,
    ObservedController,
    SensorModel,
)
from ftc_opt.errors import DetectionConfigError, SelectionError
from ftc_opt.model.selection import JointSelection
from ftc_opt.model.state import RobotState
from ftc_opt.mpc import GfsMPC
from ftc_opt.sim.friction import JointFriction
from ftc_opt.simulation import FailureEvent, FailureSchedule, hand_position, run_episode
from ftc_opt.trajectories import Circle, Regulation, TaskReference

ROBOT = "humanoid_arm"


def _gravity(r, q: np.ndarray) -> np.ndarray:
    return pin.computeGeneralizedGravity(r.model, r.model.createData(), q)


def test_observer_recovers_a_known_external_torque() -> None:
    """MuJoCo arm held by gravity compensation; a known torque step at one joint from 0.2 s:
    the residual follows it through a first-order lag of bandwidth K_O, other joints stay 0."""
    r = robot(ROBOT)
    m = copy.copy(r.mj_model)
    d = mujoco.MjData(m)
    q0 = r.home.copy()
    d.qpos[:] = q0
    obs = MomentumObserver(r, gain=50.0, dt=0.002)
    st = RobotState(r)
    tau_ext = np.zeros(r.nq)
    tau_ext[3] = 2.0
    tau = np.zeros(r.nq)
    t_hist, r_hist = [], []
    n_sub = round(0.002 / m.opt.timestep)
    for i in range(250):  # 0.5 s
        t = i * 0.002
        st.update(d.qpos.copy(), d.qvel.copy())
        obs.update(st.q, st.qd, st.A, st.g, tau)
        t_hist.append(t)
        r_hist.append(obs.r.copy())
        tau = st.g + st.A @ (50.0 * (q0 - st.q) - 15.0 * st.qd)  # posture hold (no τ_ext model)
        d.ctrl[:] = tau
        d.qfrc_applied[:] = tau_ext if t >= 0.2 - 1e-9 else 0.0
        for _ in range(n_sub):
            mujoco.mj_step(m, d)
    R = np.array(r_hist)
    T = np.array(t_hist)
    before = R[T < 0.2]
    assert np.abs(before).max() < 0.02
    settled = R[T > 0.35]
    assert np.allclose(settled[:, 3], 2.0, atol=0.06)
    assert np.abs(np.delete(settled, 3, axis=1)).max() < 0.06
    # the first-order response: 1 − e^{−1} of the step one time constant (1/K_O = 20 ms) after it
    i = int(np.argmin(np.abs(T - 0.222)))
    assert R[i, 3] == pytest.approx(2.0 * (1 - np.exp(-1.0)), abs=0.2)


def test_observer_restart_drops_the_torque_that_ended() -> None:
    """A known torque on one joint from 0.1 to 0.3 s, two observers on the same data, one of
    them restarted at 0 on that joint at 0.3 s: its residual there stays at the true τ_f = 0,
    while the other's decays at K_O (2 e^{−0.5} N m 10 ms later); the other joints are the
    same to the bit."""
    r = robot(ROBOT)
    m = copy.copy(r.mj_model)
    d = mujoco.MjData(m)
    q0 = r.home.copy()
    d.qpos[:] = q0
    plain, restarted = (MomentumObserver(r, gain=50.0, dt=0.002) for _ in range(2))
    st = RobotState(r)
    tau_ext = np.zeros(r.nq)
    tau_ext[3] = 2.0
    tau = np.zeros(r.nq)
    after: list[tuple[float, np.ndarray, np.ndarray]] = []
    n_sub = round(0.002 / m.opt.timestep)
    for i in range(200):
        t = i * 0.002
        st.update(d.qpos.copy(), d.qvel.copy())
        plain.update(st.q, st.qd, st.A, st.g, tau)
        restarted.update(st.q, st.qd, st.A, st.g, tau)
        if i == 150:
            assert restarted.r[3] == pytest.approx(2.0, abs=0.1)
            restarted.restart(3, 0.0)
            assert restarted.r[3] == 0.0
        if i > 150:
            after.append((t, plain.r.copy(), restarted.r.copy()))
        tau = st.g + st.A @ (50.0 * (q0 - st.q) - 15.0 * st.qd)
        d.ctrl[:] = tau
        d.qfrc_applied[:] = tau_ext if 0.1 - 1e-9 <= t < 0.3 - 1e-9 else 0.0
        for _ in range(n_sub):
            mujoco.mj_step(m, d)
    T = np.array([a[0] for a in after])
    P = np.array([a[1] for a in after])
    R = np.array([a[2] for a in after])
    assert np.abs(R[:, 3]).max() < 0.06
    i = int(np.argmin(np.abs(T - 0.31)))
    assert P[i, 3] == pytest.approx(2.0 * np.exp(-0.5), abs=0.15)
    np.testing.assert_array_equal(np.delete(P, 3, axis=1), np.delete(R, 3, axis=1))


def test_encoder_velocity_is_the_filtered_difference() -> None:
    s = EncoderSensor(SensorModel(q_quantum=0.0, velocity_cutoff=50.0, dt=0.002))
    s.reset()
    a = np.exp(-2 * np.pi * 50.0 * 0.002)
    q_out, qd_out = np.zeros(1), np.zeros(1)
    v = 0.0
    for i in range(20):
        q = np.array([0.3 * (i * 0.002) ** 2])
        s.measure(q, np.zeros(1), q_out, qd_out)
        if i > 0:
            diff = (q[0] - 0.3 * ((i - 1) * 0.002) ** 2) / 0.002
            v = a * v + (1 - a) * diff
        assert qd_out[0] == pytest.approx(v, rel=1e-12, abs=1e-15)
        assert q_out[0] == q[0]
    with pytest.raises(DetectionConfigError, match="velocity_cutoff"):
        SensorModel(velocity_cutoff=0.0)


def _episode(
    events: tuple[FailureEvent, ...],
    duration: float = 1.2,
    moving: bool = False,
    sensing: SensorModel | None = None,
    settings: IsolationSettings | None = None,
    **kw: object,
):
    r = robot(ROBOT)
    sensing = sensing or SensorModel()
    ctl = ObservedController(make_controller(r, "osf_damping", []), settings, sensor=sensing)
    x0 = hand_position(r, r.home)
    traj = Circle(x0, 0.05, 2.0, (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)) if moving else Regulation(x0)
    res = run_episode(
        r,
        ctl,
        traj,
        FailureSchedule(r, events),
        duration,
        sensor=EncoderSensor(sensing),
        progress=False,
        **kw,  # type: ignore[arg-type]
    )
    return ctl, res


def _modes(ctl: ObservedController, joint: int) -> list[tuple[float, JointMode, float]]:
    return [(d.t, d.mode, d.scale) for d in ctl.isolator.decisions if d.joint == joint]


def test_free_failure_is_isolated_and_its_recovery_found() -> None:
    """The forearm's roll joint (the arm survives its failure) fails free from 0.3 to 0.8 s."""
    ctl, res = _episode((FailureEvent("forearm_yaw", 0.3, 0.8, "free"),), 1.3)
    assert res.completed
    modes = _modes(ctl, 4)
    assert [d.joint for d in ctl.isolator.decisions] == [4] * len(ctl.isolator.decisions)
    free = [t for t, m, _ in modes if m is JointMode.FREE]
    assert free and 0.3 < free[0] < 0.5  # a small lost torque: found late
    assert modes[-1][1] is JointMode.HEALTHY and 0.8 < modes[-1][0] < 1.0


def test_free_elbow_failure_is_isolated_fast() -> None:
    ctl, _ = _episode((FailureEvent("elbow_pitch", 0.3, None, "free"),), 0.4)
    modes = _modes(ctl, 3)
    assert [d.joint for d in ctl.isolator.decisions] == [3] * len(ctl.isolator.decisions)
    free = [t for t, m, _ in modes if m is JointMode.FREE]
    assert free and 0.3 < free[0] < 0.33


def test_locked_failure_is_isolated_as_locked() -> None:
    """In motion (at rest a braked joint asked for no acceleration leaves no trace)."""
    ctl, res = _episode((FailureEvent("elbow_pitch", 1.5, None, "locked"),), 2.0, moving=True)
    modes = _modes(ctl, 3)
    assert modes and modes[-1][1] is JointMode.LOCKED
    assert modes[-1][0] < 1.54
    assert all(d.joint == 3 for d in ctl.isolator.decisions)
    assert res.completed


def test_degraded_scale_is_estimated() -> None:
    ctl, _ = _episode((FailureEvent("elbow_pitch", 0.3, None, "degraded", 0.3),), 0.6)
    modes = _modes(ctl, 3)
    at = [(t, s) for t, m, s in modes if m is JointMode.DEGRADED and t <= 0.5]
    assert at, modes
    assert abs(at[-1][1] - 0.3) < 0.1


def _healthy_run_with_model_error(seed: int, sensing: SensorModel) -> ObservedController:
    """2 s of motion on a plant whose masses, inertias, centres of mass, damping and friction
    are off the controller's model, seen through ``sensing``; returns the wrapped controller."""
    r = robot(ROBOT)
    rng = np.random.default_rng(seed)
    bodies = tuple(
        mujoco.mj_id2name(r.mj_model, mujoco.mjtObj.mjOBJ_BODY, i)
        for i in range(1, r.mj_model.nbody)
    )
    n = len(bodies)
    spec = PlantSpec(
        bodies=bodies,
        mass_scale=tuple(rng.uniform(0.9, 1.1, n)),
        inertia_scale=tuple(tuple(rng.uniform(0.9, 1.1, 3)) for _ in range(n)),
        com_offset=tuple(tuple(rng.uniform(-0.01, 0.01, 3)) for _ in range(n)),
        extra_damping=tuple(rng.uniform(0.0, 0.5, r.nq)),
        frictionloss=tuple(rng.uniform(0.0, 0.3, r.nq)),
    )
    ctl = ObservedController(make_controller(r, "osf_damping", []), sensor=sensing)
    x0 = hand_position(r, r.home)
    res = run_episode(
        r,
        ctl,
        Circle(x0, 0.05, 2.5, (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
        None,
        2.0,
        plant=build_plant(r, spec),
        sensor=EncoderSensor(sensing),
        progress=False,
    )
    assert res.completed
    return ctl


def test_no_false_alarm_with_model_error_and_sensor_noise() -> None:
    ctl = _healthy_run_with_model_error(3, SensorModel(q_noise=2e-5, q_quantum=2.4e-5, seed=5))
    assert ctl.isolator.decisions == []


# ---------------------------------------------------------------------- joint torque sensors
TORQUE_SENSING = SensorModel(torque_noise=TORQUE_SENSOR_NOISE, seed=2)


class _GravityHold(Controller):
    """τ = g(q) from Pinocchio on every joint but ``zero`` (0 there); records the measured torque
    and the command of every tick."""

    def __init__(self, r, zero: int, after: float) -> None:  # type: ignore[no-untyped-def]
        super().__init__(r)
        self.zero, self.after = zero, after
        self.measured: list[np.ndarray] = []
        self.commands: list[np.ndarray] = []
        self._data = r.model.createData()

    def compute(self, st, ref, actuation, t):  # type: ignore[no-untyped-def]
        assert st.tau_measured is not None
        self.measured.append(st.tau_measured.copy())
        tau = pin.computeGeneralizedGravity(self.robot.model, self._data, st.q).copy()
        if t >= self.after:
            tau[self.zero] = 0.0
        self.commands.append(tau.copy())
        return tau


def _gravity_hold(events: tuple[FailureEvent, ...], cut: float = np.inf):  # type: ignore[no-untyped-def]
    r = robot(ROBOT)
    ctl = _GravityHold(r, zero=3, after=cut)
    res = run_episode(
        r,
        ctl,
        Regulation(hand_position(r, r.home)),
        FailureSchedule(r, events),
        0.4,
        sensor=EncoderSensor(SensorModel(torque_noise=0.0)),
        progress=False,
    )
    assert res.completed
    return r, res, np.array(ctl.measured), np.array(ctl.commands)


def test_torque_sensors_read_the_drive_torque_and_the_brake() -> None:
    """Noise-free torque sensors read the previous command (healthy), s × it (degraded), and on a
    locked joint whose command is cut the brake's torque, which for the arm at rest under
    gravity compensation is that joint's gravity torque (Pinocchio's)."""
    k_fail = round(0.1 * 500) + 1  # the first tick whose previous period was all failed
    _, _, meas, cmd = _gravity_hold((FailureEvent("shoulder_roll", 0.1, None, "degraded", 0.5),))
    others = [0, 2, 3, 4, 5, 6]
    np.testing.assert_allclose(meas[1:k_fail, 1], cmd[: k_fail - 1, 1], atol=1e-9)
    np.testing.assert_allclose(meas[k_fail:, 1], 0.5 * cmd[k_fail - 1 : -1, 1], atol=1e-9)
    np.testing.assert_allclose(meas[1:, others], cmd[:-1, others], atol=1e-9)
    r, res, meas, cmd = _gravity_hold((FailureEvent("elbow_pitch", 0.1, None, "locked"),), 0.2)
    assert np.abs(res.qd).max() < 1e-3  # at rest throughout, to the hold's zero-order hold
    late = slice(int(0.25 * 500), None)  # the command at the locked joint cut since 0.2 s
    g = np.array([_gravity(r, q)[3] for q in res.q[late]])
    assert np.abs(g).min() > 1.0  # the brake carries a real load
    np.testing.assert_allclose(meas[late, 3], g, rtol=1e-3)
    np.testing.assert_allclose(cmd[late, 3], 0.0)


def test_torque_sensor_noise_is_its_own_stream() -> None:
    q = np.linspace(-1.0, 1.0, 7)
    plain, both = (
        EncoderSensor(SensorModel(q_noise=1e-4)),
        EncoderSensor(SensorModel(q_noise=1e-4, torque_noise=0.05)),
    )
    a, b, qd, tau = np.zeros(7), np.zeros(7), np.zeros(7), np.zeros(7)
    reads = []
    for _ in range(2000):
        plain.measure(q, q, a, qd)
        both.measure(q, q, b, qd)
        both.measure_torque(np.ones(7), tau)
        np.testing.assert_array_equal(a, b)
        reads.append(tau.copy())
    w = np.array(reads) - 1.0
    assert abs(w.std() - 0.05) < 0.003 and abs(w.mean()) < 0.003
    assert not plain.measures_torque and both.measures_torque
    for bad in (-0.1, True, float("nan")):
        with pytest.raises(DetectionConfigError, match="torque_noise"):
            SensorModel(torque_noise=bad)  # type: ignore[arg-type]
    assert SensorModel(torque_noise=np.float32(0.05)).torque_sensors


def test_torque_sensing_isolates_each_mode_within_a_few_ticks() -> None:
    """With torque sensors: a free elbow within 10 ms, a degraded one with its scale within 0.05
    by 50 ms after the failure, a locked one in motion, and nothing else announced."""
    ctl, _ = _episode(
        (FailureEvent("elbow_pitch", 0.3, None, "free"),), 0.4, sensing=TORQUE_SENSING
    )
    free = [t for t, m, _ in _modes(ctl, 3) if m is JointMode.FREE]
    assert [d.joint for d in ctl.isolator.decisions] == [3] * len(ctl.isolator.decisions)
    assert free and 0.3 < free[0] < 0.31
    ctl, _ = _episode(
        (FailureEvent("elbow_pitch", 0.3, None, "degraded", 0.3),), 0.4, sensing=TORQUE_SENSING
    )
    at = [(t, sc) for t, m, sc in _modes(ctl, 3) if m is JointMode.DEGRADED and t <= 0.35]
    assert at and abs(at[-1][1] - 0.3) < 0.05, _modes(ctl, 3)
    assert all(d.joint == 3 for d in ctl.isolator.decisions)
    ctl, res = _episode(
        (FailureEvent("elbow_pitch", 1.5, None, "locked"),), 2.0, True, sensing=TORQUE_SENSING
    )
    modes = _modes(ctl, 3)
    assert modes and modes[-1][1] is JointMode.LOCKED and modes[-1][0] < 1.54, modes
    assert all(d.joint == 3 for d in ctl.isolator.decisions)
    assert res.completed


def test_torque_sensing_tells_a_still_free_joint_from_a_locked_one() -> None:
    """A free elbow held still by a strong back-driven gearbox is free by the torque sensor (it
    reads no held torque; the motion shows nothing, and the observer alone announces nothing);
    a released brake leaves no detection behind (in motion, and at rest)."""
    stiff = JointFriction(damping=5000.0, frictionloss=40.0)
    events = (FailureEvent("elbow_pitch", 0.3, None, "free", friction=stiff),)
    ctl, res = _episode(events, 0.6, sensing=TORQUE_SENSING)
    assert np.abs(res.qd[res.t > 0.35, 3]).max() < 0.01  # held still by the friction
    modes = _modes(ctl, 3)
    assert modes and modes[-1][1] is JointMode.FREE, modes
    assert all(m is not JointMode.LOCKED for _, m, _ in modes)
    # resolved free as soon as the sensor has read no held torque for unheld_ticks ticks, not
    # at the end of the lock window (what it takes without the unheld test)
    s, dt = TORQUE_SENSOR_ISOLATION, 0.002
    (t_pending,) = [t for t, m, _ in modes if m is JointMode.PENDING]
    t_free = next(t for t, m, _ in modes if m is JointMode.FREE)
    assert t_free - t_pending < (s.lock_ticks - 2) * dt, modes
    ctl_late, _ = _episode(events, 0.6, sensing=TORQUE_SENSING, settings=replace(s, unheld_ticks=0))
    late = _modes(ctl_late, 3)
    assert [m for _, m, _ in late][-1] is JointMode.FREE, late
    assert late[-1][0] - late[0][0] >= (s.lock_ticks - 2) * dt, late
    ctl, _ = _episode(events, 0.6)  # the observer: the joint moves as if healthy
    assert _modes(ctl, 3) == []
    # in motion the brake is found, then its release, and nothing after it
    release = (FailureEvent("shoulder_roll", 1.5, 1.9, "locked"),)
    ctl, res = _episode(release, 2.4, True, sensing=TORQUE_SENSING)
    modes = _modes(ctl, 1)
    assert [m for _, m, _ in modes][-2:] == [JointMode.LOCKED, JointMode.HEALTHY], modes
    assert all(t < 1.9 or m is JointMode.HEALTHY for t, m, _ in modes), modes
    assert res.completed
    # a brake on a lightly loaded roll joint holds little torque, still above the sensor noise
    ctl, _ = _episode(
        (FailureEvent("forearm_yaw", 1.5, None, "locked"),), 1.8, True, sensing=TORQUE_SENSING
    )
    modes = _modes(ctl, 4)
    assert modes and modes[-1][1] is JointMode.LOCKED, modes
    # at rest a brake that holds what the command asks for is unseen, and so is its release
    ctl, res = _episode(
        (FailureEvent("shoulder_pitch", 1.5, 1.9, "locked"),), 2.1, sensing=TORQUE_SENSING
    )
    assert ctl.isolator.decisions == [] and res.completed


def test_torque_sensing_gives_no_false_alarm_with_model_error() -> None:
    """Plant masses, inertias, damping and friction off the controller's model, encoder and
    torque-sensor noise: no joint announced over 2 s of motion."""
    sensing = SensorModel(q_noise=2e-5, q_quantum=2.4e-5, seed=6, torque_noise=TORQUE_SENSOR_NOISE)
    ctl = _healthy_run_with_model_error(4, sensing)
    assert ctl.torque_sensing and ctl.observer is None
    assert ctl.isolator.decisions == []


def test_torque_sensing_without_a_torque_reading_halts_with_the_reason() -> None:
    r = robot(ROBOT)
    ctl = ObservedController(make_controller(r, "osf_damping", []), sensor=TORQUE_SENSING)
    res = run_episode(
        r,
        ctl,
        Regulation(hand_position(r, r.home)),
        None,
        0.1,
        sensor=EncoderSensor(SensorModel()),
        progress=False,
    )
    assert res.halt is not None and res.halt["cause"] == "controller_error"
    assert "tau_measured" in str(res.halt)


def test_onset_scan_equals_the_brute_force_scan() -> None:
    """The batched onset scan (impulse response, all candidate onsets at once) picks the onset a
    brute-force scan picks (each candidate fitted tick by tick with the recursive chains, its
    error summed over the window), with the same fit and the same chain states afterwards."""
    from ftc_opt.detection import FaultIsolator

    r = robot(ROBOT)
    rng = np.random.default_rng(3)
    iso = FaultIsolator(r, dt=0.002, velocity_filter=0.3, differenced=True)
    k, n_h = r.nq, iso.settings.history
    j = 2
    for trial in range(4):
        iso.reset()
        onset = 140 + 7 * trial
        for i in range(200):
            tau = np.sin(0.05 * i + np.arange(k)) * (3.0 + trial)
            iso._e_hist[i % n_h] = rng.normal(size=k) * 0.05
            iso._tau_hist[i % n_h] = tau
            iso._qd_hist[i % n_h] = rng.normal(size=k) * (0.3 if trial % 2 else 0.0)
            iso._n = i + 1
        # an actuator at 40 % from `onset`: e = (s - 1) φ with φ restarted there
        ref = iso._new_fit()
        for i in range(onset, iso._n):
            ref.add(float(iso._tau_hist[i % n_h, j]), 0.0, float(iso._qd_hist[i % n_h, j]))
            iso._e_hist[i % n_h, j] += -0.6 * ref.phi
        iso.threshold[:] = 0.2
        iso._detect(j)
        first = iso._n - min(iso._n, n_h) + 1
        scores = []
        for k0 in range(first, int(iso._onset[j]) + 20):
            fit, rows, es = iso._new_fit(), [], []
            for i in range(first, iso._n):
                e = float(iso._e_hist[i % n_h, j])
                if i >= k0:
                    fit.add(float(iso._tau_hist[i % n_h, j]), e, float(iso._qd_hist[i % n_h, j]))
                    rows.append(fit._x.copy())
                es.append(e if i >= k0 else 0.0)
            c = fit.coefficients()
            pre = np.array([iso._e_hist[i % n_h, j] for i in range(first, k0)])
            post = np.array(es[k0 - first :]) - (np.array(rows) @ c if rows else 0.0)
            scores.append((float(pre @ pre + post @ post), k0, fit))
        scores = [x for x in scores if x[1] <= iso._n - 1]
        got = iso._fits[j]
        best = min(scores, key=lambda x: x[0])
        # the batched scan considers onsets up to the middle of the excursion's first half
        assert abs(int(iso._onset[j]) - onset) <= 1
        assert int(iso._onset[j]) == best[1] or abs(
            best[0] - next(x[0] for x in scores if x[1] == int(iso._onset[j]))
        ) < 1e-9 * max(1.0, best[0])
        ref_fit = next(x[2] for x in scores if x[1] == int(iso._onset[j]))
        np.testing.assert_allclose(got.S, ref_fit.S, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(got.g, ref_fit.g, rtol=1e-9, atol=1e-9)
        assert got.count == ref_fit.count
        for a, b in ((got._tau, ref_fit._tau), (got._v, ref_fit._v), (got._c, ref_fit._c)):
            assert a is not None and b is not None
            np.testing.assert_allclose(a.state(), b.state(), rtol=1e-9, atol=1e-12)
        assert got.scale(0.0) == pytest.approx(0.4, abs=0.05)
        iso.modes[j] = JointMode.HEALTHY


def test_no_detection_in_the_grace_after_a_recovery() -> None:
    """A residual excursion of 40 ms on a healthy joint is detected, unless it starts right after
    another joint's recovery (the residual of a released brake still decaying): within
    ``recovery_grace`` nothing is detected, after it detection works again."""
    from ftc_opt.detection import FaultIsolator

    r = robot(ROBOT)
    k, dt = r.nq, 0.002
    zeros = np.zeros(k)

    def run(recover: bool, start: int, grace: float = 0.06) -> list[tuple[int, JointMode]]:
        iso = FaultIsolator(r, IsolationSettings(recovery_grace=grace), dt=dt)
        for i in range(60):  # warm-up, healthy and quiet
            iso.update(i * dt, r.home, zeros, zeros, zeros, zeros)
        if recover:
            iso._set(0, JointMode.LOCKED)
            iso._set(0, JointMode.HEALTHY)  # the brake of joint 0 released at tick 60
        res = zeros.copy()
        for i in range(60, 140):
            res[1] = 20.0 if start <= i < start + 20 else 0.0
            iso.update(i * dt, r.home, zeros, res, zeros, zeros)
        return [(d.joint, d.mode) for d in iso.decisions if d.joint == 1]

    assert (1, JointMode.PENDING) in run(recover=False, start=62)
    assert run(recover=True, start=62) == []  # within 60 ms of the release
    assert (1, JointMode.PENDING) in run(recover=True, start=100)  # 80 ms after it
    assert (1, JointMode.PENDING) in run(recover=True, start=62, grace=0.0)


def _stopping_joint(
    lock_wait: int, stop: int | None, speed: float = 0.2, lead: int = 3
) -> list[tuple[int, JointMode]]:
    """Joint 3 moves at ``speed`` rad/s from tick 60 and, when ``stop`` is given, stops dead at
    that tick (a brake); a residual step of 20 N m on it from ``lead`` ticks before the stop (tick
    100 without one), as when a locked joint's onset is found a few ticks early. The decisions on
    it, by tick."""
    from ftc_opt.detection import FaultIsolator

    r = robot(ROBOT)
    k, dt = r.nq, 0.002
    iso = FaultIsolator(r, IsolationSettings(lock_wait=lock_wait), dt=dt)
    q, zeros = r.home.copy(), np.zeros(k)
    start = 100 if stop is None else stop - lead
    for i in range(180):
        qd, res = zeros.copy(), zeros.copy()
        if i >= 60 and (stop is None or i < stop):
            q[3] += speed * dt
            qd[3] = speed
        if i >= start:
            res[3] = 20.0
        iso.update(i * dt, q.copy(), qd, res, zeros, zeros)
    return [(round(d.t / dt), d.mode) for d in iso.decisions if d.joint == 3]


def test_a_joint_stopped_after_an_early_onset_is_locked() -> None:
    """The onset falls before the stop, so the first lock window still holds the joint's last
    motion: without ``lock_wait`` the stopped joint is taken for free, with it the window slides
    on until the lock test passes, within a window after the stop. The same for a slow joint
    (under ``move_speed``) whose onset is found 6 ticks early, still for only a few ticks when
    the first window ends. A joint that keeps moving is announced free at the same tick either
    way."""
    for speed, lead in ((0.2, 3), (0.09, 6)):
        assert _stopping_joint(0, 103, speed, lead)[-1][1] is JointMode.FREE
        waited = _stopping_joint(10, 103, speed, lead)
        assert waited[0][1] is JointMode.PENDING and waited[-1][1] is JointMode.LOCKED
        # the last move at tick 102: a whole window of stillness (10 ticks) ends at tick 111
        assert waited[-1][0] == 102 + 10 - 1
    # the slow joint's onset 9 ticks before the window's stillness: a wait of w < 4 ticks is too
    # short, and it lasts w ticks exactly (resolved w ticks after the first window's end, 106)
    for w in range(4):
        assert _stopping_joint(w, 103, 0.09, 6)[-1] == (106 + w, JointMode.FREE)
    assert _stopping_joint(4, 103, 0.09, 6)[-1] == (110, JointMode.LOCKED)
    assert _stopping_joint(10, stop=None) == _stopping_joint(0, stop=None)
    assert _stopping_joint(0, stop=None)[-1][1] is JointMode.FREE


def test_a_recovered_joint_restarts_its_residual_at_its_baseline() -> None:
    """A locked joint announced healthy again: the isolator's filter restarts at the joint's
    baseline and the observer is asked to restart there too; not with ``restart_on_recovery``
    and ``recovery_probation`` off, nor for a joint that was never failed."""
    from ftc_opt.detection import FaultIsolator

    r = robot(ROBOT)
    k, dt = r.nq, 0.002
    for on in (True, False):
        settings = IsolationSettings(restart_on_recovery=on, recovery_probation=0)
        iso = FaultIsolator(r, settings, dt=dt)
        res = np.full(k, 0.3)  # a steady model-error residual: the baseline follows it
        for i in range(800):
            iso.update(i * dt, r.home, np.zeros(k), res, np.zeros(k), np.zeros(k))
        assert iso.baseline[2] == pytest.approx(0.3, abs=0.01)
        iso._set(2, JointMode.HEALTHY)  # never failed
        iso._set(2, JointMode.LOCKED)
        iso.residual[2] = 5.0  # what the brake held
        for st in iso._stages:
            st[2] = 5.0
        iso._set(2, JointMode.HEALTHY)
        if on:
            assert iso.restarts == [(2, iso.baseline[2])]
            assert iso.residual[2] == iso.baseline[2]
        else:
            assert iso.restarts == [] and iso.residual[2] == 5.0


def test_a_joint_announced_free_early_is_waited_for_before_its_lock_is_decided() -> None:
    """With torque sensors: a locked joint whose brake holds nothing at first (the reading is 0
    N m against a 5 N m command) is announced free after the unheld ticks; it moved slowly (0.09
    rad/s) until 6 ticks after the mismatch began, so its first lock window is not still.
    Without ``lock_wait`` (nor ``relock_held``) it stays free; with it, the window slides on,
    and once the brake holds (1 N m from tick 105) it is locked. With ``relock_held`` and no
    ``lock_wait`` it is locked later, at the first multiple of ``lock_ticks`` ticks after its
    free announcement whose window is still and reads a constant held torque above θ₀ whatever
    the probe commands; a brake that holds 0.1 N m (below θ₀ = 0.15 N m) is not, nor is a free
    joint (reading 0 N m), still or not, nor an actuator that delivers its probe (recovered)."""
    from ftc_opt.detection import FaultIsolator

    r = robot(ROBOT)
    k, dt = r.nq, 0.002

    def run(
        lock_wait: int, relock: bool, held: float = 1.0, delivered: float = 0.0
    ) -> list[tuple[int, JointMode]]:
        settings = replace(TORQUE_SENSOR_ISOLATION, lock_wait=lock_wait, relock_held=relock)
        iso = FaultIsolator(r, settings, dt=dt, torque_sensing=True)
        q, zeros, tau = r.home.copy(), np.zeros(k), np.zeros(k)
        for i in range(180):
            tau[3] = 5.0 + iso.probe(i * dt)[3]  # the command, with the probe once detected
            qd, m = zeros.copy(), zeros.copy()
            if 60 <= i < 103:
                q[3] += 0.09 * dt
                qd[3] = 0.09
            if i >= 97:  # the sensor's reading less the command
                reading = 0.0 if i < 105 else held + delivered * (tau[3] - 5.0)
                m[3] = reading - tau[3]
            iso.update(i * dt, q.copy(), qd, m, tau, tau)
        return [(round(d.t / dt), d.mode) for d in iso.decisions if d.joint == 3]

    early = run(0, False)
    assert [m for _, m in early] == [JointMode.PENDING, JointMode.FREE]
    waited = run(10, False)
    assert waited[:2] == early and waited[-1] == (102 + 10 - 1, JointMode.LOCKED)
    relocked = run(0, True)
    assert relocked[:2] == early and [m for _, m in relocked[2:]] == [JointMode.LOCKED]
    t_free, t_lock = early[1][0], relocked[2][0]
    lock_ticks = TORQUE_SENSOR_ISOLATION.lock_ticks
    # a check whose window lies after the brake began to hold (tick 105), with the probe's
    # command varying in it (a 40 ms square wave: 20 ticks)
    assert t_lock >= 105 + lock_ticks - 1 and (t_lock - t_free) % lock_ticks == 0
    assert t_lock <= 105 + 3 * lock_ticks
    assert run(0, True, held=0.1) == early  # below θ₀
    assert run(0, True, held=0.0) == early  # nothing held: a free joint, for all it can tell
    acting = run(0, True, held=0.0, delivered=1.0)  # the probe acts: no brake (ŝ decides)
    assert JointMode.LOCKED not in [m for _, m in acting]


def test_probation_with_torque_sensing_leaves_the_baseline_alone() -> None:
    """A 1 N m mismatch for 10 ticks on a healthy joint with torque sensors, judged false: the
    mismatch has no memory, so the filter restarts from the newest reading and nothing is
    absorbed, on probation too (absorbing the filtered, still rising value would leave a lasting
    offset, as ``absorb_false_detections`` does)."""
    from ftc_opt.detection import FaultIsolator

    r = robot(ROBOT)
    k, dt = r.nq, 0.002

    def run(settings: IsolationSettings) -> tuple[list[JointMode], float]:
        iso = FaultIsolator(r, settings, dt=dt, torque_sensing=True)
        q, zeros, tau = r.home.copy(), np.zeros(k), np.zeros(k)
        tau[3] = 8.0
        for i in range(200):
            qd, m = zeros.copy(), zeros.copy()
            qd[3] = 0.3
            q[3] += 0.3 * dt
            if 60 <= i < 70:
                m[3] = 1.0
            iso.update(i * dt, q.copy(), qd, m, tau, tau)
        return [d.mode for d in iso.decisions if d.joint == 3], float(iso.baseline[3])

    modes, baseline = run(replace(TORQUE_SENSOR_ISOLATION, false_detection_probation=50))
    assert modes and modes[-1] is JointMode.HEALTHY and JointMode.PENDING in modes
    assert baseline == 0.0
    _, absorbed = run(replace(TORQUE_SENSOR_ISOLATION, absorb_false_detections=True))
    assert abs(absorbed) > 0.05


def test_held_torque_is_what_the_actuator_does_not_explain() -> None:
    """Ten readings of a still joint under a probe that flips after seven ticks (±2.6 N m),
    noise θ₀/3 = 0.05 N m: a degraded actuator (a = 0.2) friction keeps still reads a τ, whose
    mean alone (0.21 N m) is far above θ₀/√n, but nothing is held; a brake's 0.3 N m is held
    whatever is commanded, and so is a brake's stopping impulse, which no line fits; with a
    steady command the mean decides."""
    from ftc_opt.detection.evidence import holds_torque

    theta0 = 0.15
    rng = np.random.default_rng(3)
    noise = rng.normal(0.0, theta0 / 3, 10)
    probe = np.array([2.6] * 7 + [-2.6] * 3)
    degraded = 0.2 * probe + noise
    assert abs(degraded.mean()) > 4 * theta0 / np.sqrt(10)
    assert not holds_torque(degraded, probe, theta0)
    assert holds_torque(0.3 + noise, probe, theta0)
    assert not holds_torque(noise, probe, theta0)
    stop = noise.copy()
    stop[-1] += 1.0  # the oldest tick: the impulse of a brake stopping the joint, then nothing
    assert holds_torque(stop, probe, theta0)  # no line fits it: the mean decides
    # A locked Panda joint 6 of the tuning campaign (readings and commands, newest first): the
    # impulse of its stop at a command unlike the probe's. The line would put it in a: its
    # intercept is under its threshold, the mean is over θ₀/√n, and the fit check keeps the mean.
    tau = np.array([0.36, 0.36, -0.36, -0.36, -0.36, -0.36, -0.36, -0.14, -0.146, -0.119])
    read = np.array([-0.131, -0.117, -0.027, -0.116, 0.016, -0.004, -0.037, -0.018, 0.021, 0.977])
    _, c = np.polyfit(tau, read, 1)
    bound = theta0 * np.sqrt(0.1 + tau.mean() ** 2 / ((tau - tau.mean()) ** 2).sum())
    assert abs(c) < bound and abs(read.mean()) > theta0 / np.sqrt(10)
    assert holds_torque(read, tau, theta0)
    # An offset command (τ̄²/S = 0.2 of the 0.3 that still fits): the intercept's standard
    # error counts it; 0.06 N m is held against the mean's error alone, not against its own.
    sym = np.array([2.6] * 5 + [-2.6] * 5)
    offset = sym + np.sqrt(0.2 * (sym**2).sum())
    line = 0.06 + 0.2 * offset
    assert theta0 / np.sqrt(10) < 0.06 < theta0 * np.sqrt(0.1 + 0.2)
    assert not holds_torque(line, offset, theta0)
    # The fit check counts the line's two parameters (n − 2 degrees of freedom): a degraded
    # actuator's readings whose residual off the line is (n − 1.5) (2θ₀/3)² do not fit, and the
    # mean (held) decides; at (n − 2.5) (2θ₀/3)² the line fits and says nothing is held.
    basis = np.linalg.qr(np.column_stack([np.ones(10), probe]))[0]
    off = noise - basis @ (basis.T @ noise)
    for dof, held in ((8.5, True), (7.5, False)):
        readings = 0.2 * probe + off * (2 * theta0 / 3) * np.sqrt(dof) / np.linalg.norm(off)
        assert holds_torque(readings, probe, theta0) is held
    steady = np.full(10, 2.6)
    assert holds_torque(0.3 + noise, steady, theta0)
    assert holds_torque(0.2 * steady + noise, steady, theta0)  # a steady command: not told
    assert not holds_torque(noise, steady, theta0)


def test_observed_controller_restarts_the_observer_where_the_isolator_asks() -> None:
    """A restart the isolator asks for in a tick reaches the observer in that tick, once."""
    r = robot(ROBOT)
    ctl = ObservedController(make_controller(r, "osf_damping", []), IsolationSettings())
    ctl.reset(r.home)
    st = RobotState(r)
    st.update(r.home, np.zeros(r.nq))
    ref = Regulation(hand_position(r, r.home))(0.0)
    full = JointSelection.full(r.nq)
    ctl.compute(st, ref, full, 0.0)
    update = ctl.isolator.update

    def asking(*args):  # type: ignore[no-untyped-def]
        out = update(*args)
        ctl.isolator.restarts.append((2, 0.5))
        return out

    ctl.isolator.update = asking  # type: ignore[method-assign]
    ctl.compute(st, ref, full, 0.002)
    assert ctl.observer is not None and ctl.observer.r[2] == 0.5
    assert ctl.isolator.restarts == []


def test_isolation_settings_are_validated() -> None:
    with pytest.raises(DetectionConfigError, match="free_scale"):
        IsolationSettings(free_scale=0.9, healthy_scale=0.5)
    with pytest.raises(DetectionConfigError, match="confirm_ticks"):
        IsolationSettings(confirm_ticks=0)
    with pytest.raises(DetectionConfigError, match="unheld_ticks"):
        IsolationSettings(unheld_ticks=10)  # not below the lock window
    with pytest.raises(DetectionConfigError, match=r"lock_ticks \+ lock_wait < history"):
        IsolationSettings(history=10)
    with pytest.raises(DetectionConfigError, match="lock_wait=95"):
        IsolationSettings(lock_wait=95)
    with pytest.raises(DetectionConfigError, match="K_O dt"):
        MomentumObserver(robot(ROBOT), gain=1500.0, dt=0.002)


def test_selection_modes_are_validated() -> None:
    with pytest.raises(SelectionError, match="locked joints"):
        JointSelection(7, (1,), locked=(2,))
    with pytest.raises(SelectionError, match="scale"):
        JointSelection(7, (), scale=(1.0, 1.0))
    with pytest.raises(SelectionError, match=r"\(0, 1\]"):
        JointSelection(7, (), scale=(1.0, 0.0, 1, 1, 1, 1, 1))
    sel = JointSelection(7, (1, 4), locked=(4,), scale=(1, 0, 1, 0.5, 0, 1, 1))
    assert sel.free == (1,) and sel.unlocked == (0, 1, 2, 3, 5, 6)
    assert sel.torque_scale.tolist() == [1, 0, 1, 0.5, 0, 1, 1]
    assert JointSelection(7, (1,), scale=(1,) * 7) == JointSelection(7, (1,))
    ix = sel.index  # the same partition as integer arrays, read-only
    assert ix.failed.tolist() == [1, 4] and ix.free.tolist() == [1]
    assert ix.locked.tolist() == [4] and ix.actuated.tolist() == [0, 2, 3, 5, 6]
    with pytest.raises(ValueError, match="read-only"):
        ix.actuated[0] = 1


# ----------------------------------------------------------------------------- locked joints
def _braked_acceleration(r, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, locked: list[int]):
    """q̈ of MuJoCo's arm (no damping) with the locked joints held: from MuJoCo's mass matrix
    and bias forces, q̈_R = M_RR⁻¹ (τ_R − c_R), q̈_L = 0."""
    m = copy.copy(r.mj_model)
    m.dof_damping[:] = 0.0
    d = mujoco.MjData(m)
    d.qpos[:] = q
    d.qvel[:] = qd
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    R = [i for i in range(r.nq) if i not in locked]
    qdd = np.zeros(r.nq)
    qdd[R] = np.linalg.solve(M[np.ix_(R, R)], (tau - d.qfrc_bias)[R])
    return qdd


def _random_locked_states(n: int, locked: list[int], seed: int = 0):
    r = robot(ROBOT)
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = r.random_configuration(rng)
        qd = rng.normal(0.0, 0.5, r.nq)
        qd[locked] = 0.0
        yield q, qd, rng.normal(0.0, 1.0, 3)


@pytest.mark.parametrize("failed,locked", [((1,), (1,)), ((1, 4), (1, 4))])
def test_osf_with_locked_joints_tracks_exactly_on_mujoco(
    failed: tuple[int, ...], locked: tuple[int, ...]
) -> None:
    r = robot(ROBOT)
    ctl = OsfController(r)
    act = JointSelection(r.nq, failed, locked=locked)
    st = RobotState(r)
    for q, qd, _ in _random_locked_states(4, list(locked)):
        st.update(q, qd)
        ref = TaskReference()
        ref.x[:] = st.x + np.array([0.01, -0.02, 0.005])
        tau = ctl.compute(st, ref, act, 0.0)
        assert np.all(tau[list(failed)] == 0.0)
        qdd = _braked_acceleration(r, q, qd, tau, list(locked))
        xdd = st.J @ qdd + st.Jdqd
        assert np.allclose(xdd, ctl.xdd_star, atol=1e-6 * (1 + np.abs(ctl.xdd_star).max()))


def test_hqp_with_a_locked_joint_predicts_mujoco() -> None:
    r = robot(ROBOT)
    hqp = gfs_hqp(r, [3], gfs_index=gfs(ROBOT, (3,)))
    act = JointSelection(r.nq, (1,), locked=(1,))
    st = RobotState(r)
    for q, qd, xdd in _random_locked_states(4, [1], seed=1):
        st.update(q, qd)
        res = hqp.solve(st, xdd, act)
        assert res.found
        assert res.qdd[1] == pytest.approx(0.0, abs=1e-7)
        assert res.tau[1] == 0.0
        qdd = _braked_acceleration(r, q, qd, res.tau, [1])
        assert np.allclose(qdd, res.qdd, atol=1e-5 * (1 + np.abs(res.qdd).max()))


def test_hqp_commands_a_degraded_joint_over_its_scale() -> None:
    r = robot(ROBOT)
    hqp = gfs_hqp(r, [3], gfs_index=gfs(ROBOT, (3,)))
    scale = (1.0, 1.0, 1.0, 0.4, 1.0, 1.0, 1.0)
    act = JointSelection(r.nq, (), scale=scale)
    st = RobotState(r)
    for q, qd, xdd in _random_locked_states(3, [], seed=2):
        st.update(q, qd)
        res = hqp.solve(st, xdd, act)
        delivered = res.tau * np.array(scale)
        assert np.allclose(delivered, st.A @ res.qdd + st.h, atol=1e-6 * (1 + np.abs(st.h).max()))
        assert abs(res.tau[3]) <= r.tau_max[3] + 1e-9


@functools.cache
def _locked_mpc() -> GfsMPC:
    return GfsMPC(
        robot(ROBOT),
        [3],
        N=4,
        dt=0.05,
        solver="ipopt",
        mode="vm",
        dynamics=dynamics(ROBOT),
        max_iter=200,
    )


def test_mpc_plan_holds_the_locked_joint_with_mujoco_dynamics() -> None:
    r = robot(ROBOT)
    m = _locked_mpc()
    q0 = r.home.copy()
    ref = np.tile(hand_position(r, q0) + np.array([0.0, 0.0, 0.02]), (m.N + 1, 1))
    act = JointSelection(r.nq, (1,), locked=(1,))
    res = m.solve(q0, np.zeros(r.nq), ref, act)
    assert res.usable
    assert np.abs(res.qdd[:, 1]).max() < 1e-6
    assert np.abs(res.qd[:, 1]).max() < 1e-6
    qdd0 = _braked_acceleration(r, res.q[0], res.qd[0], res.tau[0], [1])
    assert np.allclose(qdd0, res.qdd[0], atol=1e-4 * (1 + np.abs(res.qdd[0]).max()))


def test_experiment_runs_with_the_observer(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """``fast_motion`` with detection="observer": the result file says so and lists the
    isolator's decisions, the first on the failing joint after its failure."""
    import dataclasses

    from ftc_opt.app.experiments import SCENARIOS, detection_folder, run_failure_scenario
    from ftc_opt.errors import UnknownNameError

    r = robot(ROBOT)
    sc = dataclasses.replace(SCENARIOS["fast_motion"], duration=1.0)
    data = run_failure_scenario(r, sc, "osf_damping", tmp_path, False, None, "observer")
    assert data["detection_mode"] == "observer"
    joint = r.joint_names[sc.failing_joint]
    first = [d for d in data["detection"] if d["joint"] == joint]
    assert first and first[0]["t"] >= sc.t_fail
    assert detection_folder(tmp_path, "observer") == tmp_path / "observer"
    with pytest.raises(UnknownNameError, match="oracle"):
        detection_folder(tmp_path, "psychic")


def test_observed_hold_is_the_brake_torque() -> None:
    """λ̂ from a residual made by stepping the residual's chain tick by tick (not by the
    impulse-response matrix observed_hold uses): a locked joint (its actuator applies nothing,
    the brake λ) gives λ from the first ticks after the onset on, whatever was commanded; a
    free one nothing."""
    from ftc_opt.detection.evidence import observed_hold
    from ftc_opt.detection.fit import ChainResponse, ResidualChain

    chain = (100.0 * 0.002, 1.0 - np.exp(-0.002 / 0.005), 1, 0.0, False)
    rng = np.random.default_rng(7)
    tau = rng.normal(0.0, 2.0, 12)
    lam = 1.7
    locked, free = ResidualChain(*chain), ResidualChain(*chain)
    e_locked = np.array([locked.step(lam - t) for t in tau])
    e_free = np.array([free.step(-t) for t in tau])
    response = ChainResponse(chain, 100)
    assert observed_hold(e_locked, tau, response, 10) == pytest.approx(lam, rel=1e-9)
    assert observed_hold(e_locked, tau, response, 3) == pytest.approx(lam, rel=1e-9)
    assert abs(observed_hold(e_free, tau, response, 10)) < 1e-9
    assert abs(e_locked[-10:].mean() + response.T[:12, :12].dot(tau)[-10:].mean()) < 0.8 * lam


def _synthetic_joint(
    settings: IsolationSettings,
    ticks: int,
    lost: Callable[[int, float], float],
    speed: Callable[[int], float] = lambda i: 0.0,
) -> list[tuple[int, JointMode]]:
    """(tick, mode) decisions of an isolator fed one joint (humanoid_arm's shoulder yaw) moving
    at ``speed(i)`` rad/s, commanded 8 N m while announced healthy and the probe otherwise, whose
    unexplained torque over the period after tick i is ``lost(i, command)`` (N m): the residual
    is the observer's recursion on it, restarted where the isolator asks (as
    :class:`ObservedController` has the observer do)."""
    from ftc_opt.detection import FaultIsolator

    r = robot(ROBOT)
    k, dt, j = r.nq, 0.002, 2
    iso = FaultIsolator(r, settings, dt=dt)
    a = settings.observer_gain * dt
    q, qd = r.home.copy(), np.zeros(k)
    res, tau = np.zeros(k), np.zeros(k)
    for i in range(ticks):
        iso.update(i * dt, q.copy(), qd.copy(), res.copy(), tau.copy(), tau.copy())
        for joint, value in iso.restarts:
            res[joint] = value
        iso.restarts.clear()
        tau[:] = iso.probe((i + 1) * dt)  # the command of the coming period
        if iso.modes[j] is JointMode.HEALTHY:
            tau[j] = 8.0
        qd[j] = speed(i)
        q[j] += qd[j] * dt
        res[j] += a * (lost(i, float(tau[j])) - res[j])  # the residual at the next tick
    return [(round(d.t / dt), d.mode) for d in iso.decisions if d.joint == j]


def _still_failure(held: float, settings: IsolationSettings) -> list[JointMode]:
    """Modes of a joint that never moves whose actuator stops acting at tick 60 while ``held``
    N m hold it: τ_f = held − τ (a free joint that nothing pulls: held = 0; a brake: its
    torque)."""
    decisions = _synthetic_joint(settings, 200, lambda i, tau: held - tau if i >= 60 else 0.0)
    return [m for _, m in decisions]


def test_a_still_joint_that_nothing_holds_is_not_taken_for_locked() -> None:
    """Still both, a free joint that nothing pulls and a braked one differ in what holds them:
    with held_fraction the first is free and the second locked; without it both are locked."""
    blind = IsolationSettings()
    s = replace(blind, held_fraction=0.15)
    assert _still_failure(0.0, s)[-1] is JointMode.FREE
    assert JointMode.LOCKED not in _still_failure(0.0, s)
    assert _still_failure(2.0, s)[-1] is JointMode.LOCKED
    assert blind.held_fraction == 0.0  # off by default
    assert _still_failure(0.0, blind)[-1] is JointMode.LOCKED
    assert _still_failure(2.0, blind)[-1] is JointMode.LOCKED


def _brake_release(dead: bool, settings: IsolationSettings) -> list[tuple[int, JointMode]]:
    """A joint braked still from tick 60 by a brake holding −6 N m, released at tick 150, after
    which it moves at 0.5 rad/s with its actuator back (``dead`` False) or still without it."""

    def lost(i: int, tau: float) -> float:
        return 0.0 if i < 60 else (-6.0 - tau if i < 150 else (-tau if dead else 0.0))

    return _synthetic_joint(settings, 300, lost, lambda i: 0.5 if i >= 150 else 0.0)


def test_a_recovery_on_probation_is_not_detected_again_and_a_false_one_is_found() -> None:
    """A brake released: without probation (the default) the decaying residual of the torque
    it held is detected as a new fault (and the healthy joint announced free); on probation the
    restarted residual shows nothing, and the recovery stands. A brake released on a dead
    actuator: on probation the commands that do not act announce it free, without a new
    detection."""
    off = IsolationSettings()
    assert off.recovery_probation == 0
    base = replace(off, recovery_probation=50)
    lock = [(66, JointMode.PENDING), (71, JointMode.LOCKED), (151, JointMode.HEALTHY)]
    assert _brake_release(False, base) == lock
    again = _brake_release(False, off)
    assert again[:3] == lock and again[3][1] is JointMode.PENDING and again[3][0] < 160
    dead = _brake_release(True, base)
    assert dead[:3] == lock and dead[3:] == [(dead[3][0], JointMode.FREE)]
    assert dead[3][0] < 160
    late = _brake_release(True, off)
    assert late[3][1] is JointMode.PENDING and late[-1][1] is JointMode.FREE


def _lasting_offset(settings: IsolationSettings) -> list[tuple[int, JointMode]]:
    """A healthy joint moving at 0.3 rad/s whose residual takes a lasting 5 N m from tick 60 on
    (a model error the commands do not explain: no fraction of them, so every detection is
    judged false)."""
    return _synthetic_joint(settings, 300, lambda i, tau: 5.0 if i >= 60 else 0.0, lambda i: 0.3)


def test_a_false_detection_takes_its_residual_as_the_baseline() -> None:
    """A lasting offset above the threshold: with absorb_false_detections, judged a false
    detection once, then absorbed into the baseline; without it, detected again every few
    ticks."""
    s = replace(IsolationSettings(), absorb_false_detections=True)
    once = _lasting_offset(s)
    assert [m for _, m in once] == [JointMode.PENDING, JointMode.HEALTHY], once
    assert not IsolationSettings().absorb_false_detections  # off by default
    again = _lasting_offset(replace(s, absorb_false_detections=False))
    assert len(again) > 20 and {m for _, m in again} == {JointMode.PENDING, JointMode.HEALTHY}


def test_a_false_detection_raises_the_threshold_for_a_while() -> None:
    """The same lasting offset (5 N m, under twice the joint's threshold) with
    false_detection_hold: after each false detection the joint is not detected again for the
    hold (50 ticks), and is once it has passed; without it, again within a few ticks."""
    off = IsolationSettings()
    assert off.false_detection_hold == 0.0  # off by default
    held = _lasting_offset(replace(off, false_detection_hold=0.1))
    pending = [i for i, m in held if m is JointMode.PENDING]
    cleared = [i for i, m in held if m is JointMode.HEALTHY]
    assert len(pending) >= 3 and len(cleared) >= 2, held
    assert all(p - c >= 50 for c, p in zip(cleared, pending[1:], strict=False)), held
    again = [i for i, m in _lasting_offset(off) if m is JointMode.PENDING]
    assert min(b - a for a, b in itertools.pairwise(again)) < 20
    # the threshold is doubled, not detection blocked: an offset above 2θ is detected again
    big = _synthetic_joint(
        replace(off, false_detection_hold=0.1), 300, lambda i, tau: 12.0 if i >= 60 else 0.0,
        lambda i: 0.3,
    )  # fmt: skip
    big_pending = [i for i, m in big if m is JointMode.PENDING]
    assert min(b - a for a, b in itertools.pairwise(big_pending)) < 20
    with pytest.raises(DetectionConfigError, match="false_detection_factor"):
        IsolationSettings(false_detection_factor=0.5)


def test_a_false_detection_on_probation_announces_a_failure_without_a_new_detection() -> None:
    """A lasting 5 N m offset judged a false detection (tick 75, healthy at 76), and from then on
    the actuator at 30 % (5 %) of its 8 N m command, which nearly cancels the offset: without
    absorbing it is never detected; absorbed, only by a new detection; on probation the fit of
    the commands since the false detection announces it degraded (free) at once, and the
    lasting offset alone is still judged false once and left alone."""
    off = IsolationSettings()
    assert off.false_detection_probation == 0  # off by default
    watch = replace(off, false_detection_probation=50)
    false_once = [(75, JointMode.PENDING), (76, JointMode.HEALTHY)]
    assert _lasting_offset(watch) == false_once

    def weak(settings: IsolationSettings, fraction: float) -> list[tuple[int, JointMode]]:
        return _synthetic_joint(
            settings,
            300,
            lambda i, tau: (5.0 if i >= 60 else 0.0) + ((fraction - 1.0) * tau if i >= 76 else 0.0),
            lambda i: 0.3,
        )

    for fraction, mode in ((0.3, JointMode.DEGRADED), (0.05, JointMode.FREE)):
        assert weak(off, fraction) == false_once  # the failure cancels the offset: missed
        watched = weak(watch, fraction)
        assert watched[:2] == false_once and watched[2][1] is mode and watched[2][0] < 85
        assert {m for _, m in watched[2:]} == {mode}  # no new detection, never healthy again
        absorbed = weak(replace(off, absorb_false_detections=True), fraction)
        assert absorbed[2][1] is JointMode.PENDING and absorbed[2][0] > watched[2][0]
    for bad in (True, 2.5):
        with pytest.raises(DetectionConfigError, match="false_detection_probation"):
            IsolationSettings(false_detection_probation=bad)
    with pytest.raises(DetectionConfigError, match="recovery_probation"):
        IsolationSettings(recovery_probation=2.5)


def test_lock_window_waits_only_for_a_joint_still_over_three_samples() -> None:
    """A joint is waited for when its newest three samples (and its last encoder difference) are
    still and an older one of the window is not; two still samples are not enough (one could be
    a joint passing through a turning point)."""
    from ftc_opt.detection.isolation import lock_window

    s, dt = IsolationSettings(), 0.002
    n, onset = 200, 187  # 12 ticks since the onset: a whole window of lock_ticks samples

    def window(newest_first: list[float]) -> tuple[int, list[int], float, float, bool]:
        q = np.zeros(s.history)
        for i, v in enumerate(newest_first):
            q[(n - 1 - i) % s.history] = v
        return lock_window(q, n, onset, s, dt)

    moved = [1e-3] * 10
    since, rows, _, speed, stopping = window([0.0, 0.0, 0.0, *moved[:7]])
    assert since == 12 and len(rows) == s.lock_ticks and speed == 0.0 and stopping
    assert not window([0.0, 0.0, 3e-4, *moved[:7]])[4]  # a still run of 2
    assert not window([0.0] * 10)[4]  # still over the whole window: nothing to wait for
