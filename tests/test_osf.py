"""The paper's OSF controllers [16]/[17]: zero torque on failed joints, null-space torques that
leave the task alone, Appendix A's closed loop against Pinocchio's ABA, tracking in MuJoCo."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import fs, gfs, random_states, robot

from ftc_opt.app.methods import gains_for
from ftc_opt.control.operational import OperationalSpace, UnderactuatedSpace
from ftc_opt.control.osf import (
    IndexGradient,
    NoSelfMotion,
    NullSpaceDamping,
    OsfController,
    SelfMotion,
)
from ftc_opt.model.selection import JointSelection
from ftc_opt.model.state import RobotState
from ftc_opt.simulation import hand_position, run_episode
from ftc_opt.trajectories import CosineTravel, TaskReference

K = 7
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
SELECTIONS = [(), (1,), (3,), (1, 3), (0, 5)]


class FixedTorque(SelfMotion):
    """A given Γ_f, whatever the state."""

    name = "fixed"

    def __init__(self, gamma: np.ndarray) -> None:
        self.gamma = gamma

    def torque(self, st: RobotState, xdd_star: np.ndarray) -> np.ndarray:
        return self.gamma


SELF_MOTIONS = {
    "none": lambda name: NoSelfMotion(K),
    "damping": lambda name: NullSpaceDamping(5.0),
    "gfs_exact": lambda name: IndexGradient(gfs(name, (1,)), 0.05, 1.0),
    "gfs_fd": lambda name: IndexGradient(gfs(name, (1,)), 0.05, 1.0, gradient="fd"),
    "fs": lambda name: IndexGradient(fs(name, (1,), False), 0.01, 1.0),
}


def _reference(st: RobotState, rng: np.random.Generator) -> TaskReference:
    return TaskReference(
        st.x + rng.normal(0.0, 0.02, 3), rng.normal(0.0, 0.2, 3), rng.normal(0.0, 1.0, 3)
    )


class Pin:
    """Independent Pinocchio evaluations (fresh data, no RobotState)."""

    def __init__(self, name: str) -> None:
        self.r = robot(name)
        self.m, self.d, self.fid = self.r.model, self.r.model.createData(), self.r.ee_frame_id

    def hand_acceleration(self, q, qd, tau) -> tuple[np.ndarray, np.ndarray]:
        """q̈ = ABA(q, q̇, τ) and the hand's classical acceleration J q̈ + J̇q̇."""
        qdd = pin.aba(self.m, self.d, q, qd, tau).copy()
        pin.forwardKinematics(self.m, self.d, q, qd, qdd)
        return qdd, pin.getFrameClassicalAcceleration(self.m, self.d, self.fid, _LWA).linear

    def hand(self, q, qd) -> tuple[np.ndarray, np.ndarray]:
        pin.forwardKinematics(self.m, self.d, q, qd)
        pin.updateFramePlacements(self.m, self.d)
        x = self.d.oMf[self.fid].translation.copy()
        return x, pin.getFrameVelocity(self.m, self.d, self.fid, _LWA).linear.copy()

    def terms(self, q, qd):
        """A (CRBA, symmetrised), h = b + g (RNEA at q̈ = 0), J (world-aligned, translation)."""
        A = pin.crba(self.m, self.d, q).copy()
        A = np.triu(A) + np.triu(A, 1).T
        h = pin.rnea(self.m, self.d, q, qd, np.zeros(K)).copy()
        J = pin.computeFrameJacobian(self.m, self.d, q, self.fid, _LWA)[:3].copy()
        return A, h, J


@pytest.mark.parametrize("motion", SELF_MOTIONS)
def test_failed_joint_torque_is_exactly_zero(shipped: str, motion: str) -> None:
    ctrl = OsfController(robot(shipped), SELF_MOTIONS[motion](shipped))
    st = RobotState(robot(shipped))
    rng = np.random.default_rng(11)
    for failed in SELECTIONS[1:]:
        act = JointSelection(K, failed)
        for q, qd, _ in random_states(shipped, 4, seed=12):
            st.update(q, qd)
            tau = ctrl.compute(st, _reference(st, rng), act, 0.0)
            assert np.all(tau[list(failed)] == 0.0)
            assert np.all(tau[list(act.actuated)] != 0.0)
            assert np.all(np.isfinite(tau))


def test_reference_acceleration_is_pd_plus_feedforward(shipped: str) -> None:
    """[19] ẍ* = k_p (x_d − x) + k_v (ẋ_d − ẋ) + ẍ_d, x and ẋ from Pinocchio directly."""
    p = Pin(shipped)
    ctrl = OsfController(p.r)
    st = RobotState(p.r)
    rng = np.random.default_rng(13)
    for q, qd, _ in random_states(shipped, 3, seed=13):
        st.update(q, qd)
        ref = _reference(st, rng)
        ctrl.compute(st, ref, JointSelection.full(K), 0.0)
        x, xd = p.hand(q, qd)
        g = ctrl.gains
        expected = g.kp * (ref.x - x) + g.kv * (ref.xd - xd) + ref.xdd
        np.testing.assert_allclose(ctrl.xdd_star, expected, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("failed", SELECTIONS)
def test_closed_loop_task_acceleration_against_aba(shipped: str, failed: tuple[int, ...]) -> None:
    """Appendix A, with the robot's forward dynamics (ABA) instead of the controller's model:

    * the task acceleration is ẍ* under full actuation, and ẍ* − J A⁻¹ (I − P_a)(b + g) with
      P_a = Sᵀ (S A⁻¹ Sᵀ)⁻¹ S A⁻¹ under failure (computed here from CRBA/RNEA);
    * adding a large null-space torque Γ_f changes q̈ but not the task acceleration, and the
      projector satisfies J A⁻¹ Sᵀ N_aᵀ = 0 (J A⁻¹ Nᵀ = 0 with full actuation).
    """
    p = Pin(shipped)
    st = RobotState(p.r)
    act = JointSelection(K, failed)
    S = np.eye(K)[list(act.actuated)]
    rng = np.random.default_rng(14)
    for q, qd, _ in random_states(shipped, 5, seed=15):
        st.update(q, qd)
        ref = _reference(st, rng)
        gamma = rng.normal(0.0, 20.0, K)
        plain = OsfController(p.r, NoSelfMotion(K))
        shaped = OsfController(p.r, FixedTorque(gamma))
        tau0 = plain.compute(st, ref, act, 0.0).copy()
        tau1 = shaped.compute(st, ref, act, 0.0).copy()
        xdd_star = plain.xdd_star.copy()
        A, h, J = p.terms(q, qd)
        Ainv = np.linalg.inv(A)
        if failed:
            Pa = S.T @ np.linalg.solve(S @ Ainv @ S.T, S @ Ainv)
            expected = xdd_star - J @ Ainv @ (np.eye(K) - Pa) @ h
            assert np.linalg.norm(expected - xdd_star) > 1e-3  # the failure does perturb
        else:
            expected = xdd_star
        qdd0, xdd0 = p.hand_acceleration(q, qd, tau0)
        qdd1, xdd1 = p.hand_acceleration(q, qd, tau1)
        scale = 1.0 + np.abs(expected).max()
        np.testing.assert_allclose(xdd0, expected, atol=1e-8 * scale)
        np.testing.assert_allclose(xdd1, xdd0, atol=1e-8 * scale)
        assert np.abs(qdd1 - qdd0).max() > 1e-2  # Γ_f does move the arm, in the null space
        assert np.all(tau1[list(failed)] == 0.0)
        osf = OperationalSpace.of(st)
        if failed:
            ua = UnderactuatedSpace.of(st, act, osf)
            np.testing.assert_allclose(J @ Ainv @ S.T @ ua.NaT, 0.0, atol=1e-9)
            np.testing.assert_allclose(ua.Ma @ ua.Ma_pinv, np.eye(3), atol=1e-9)
        else:
            np.testing.assert_allclose(J @ Ainv @ osf.NT, 0.0, atol=1e-9)


def test_fd_gradient_gives_the_exact_torque(shipped: str) -> None:
    """The paper's forward differences (Pinocchio, ε = 1e-6) against the exact CasADi gradient:
    the self-motion torque to 1e-4 relative, the commanded torque too."""
    r = robot(shipped)
    index = gfs(shipped, (1,))
    exact = IndexGradient(index, 0.05, damping=0.0)
    fd = IndexGradient(index, 0.05, damping=0.0, gradient="fd")
    c_exact, c_fd = OsfController(r, exact), OsfController(r, fd)
    st = RobotState(r)
    rng = np.random.default_rng(16)
    for failed in ((), (1,)):
        act = JointSelection(K, failed)
        for q, qd, _ in random_states(shipped, 5, seed=17):
            st.update(q, qd)
            ref = _reference(st, rng)
            t_exact = c_exact.compute(st, ref, act, 0.0).copy()
            t_fd = c_fd.compute(st, ref, act, 0.0).copy()
            np.testing.assert_allclose(c_exact.xdd_star, c_fd.xdd_star)
            g_exact = exact.torque(st, c_exact.xdd_star).copy()
            g_fd = fd.torque(st, c_fd.xdd_star).copy()
            assert np.linalg.norm(g_exact) > 1e-3
            assert np.linalg.norm(g_fd - g_exact) <= 1e-4 * np.linalg.norm(g_exact)
            assert np.linalg.norm(t_fd - t_exact) <= 1e-4 * np.linalg.norm(t_exact)
            assert exact.value == pytest.approx(fd.value, rel=1e-10)


TRACKING = {
    "damping": lambda name: NullSpaceDamping(gains_for(robot(name)).nullspace_damping),
    "gfs": lambda name: IndexGradient(
        gfs(name, (1,)), gains_for(robot(name)).k_gfs, gains_for(robot(name)).gradient_damping
    ),
}


@pytest.mark.parametrize("motion", TRACKING)
def test_osf_tracks_the_comparison_trajectory(shipped: str, motion: str) -> None:
    """No failure, MuJoCo, 8 s of the comparison task (3 s hold, then 20 cm cosine travel along
    x every 4 s): RMS hand error below 1 mm, with the method's null-space torque (Γ_f = 0 alone
    lets the Panda's self-motion drift into a joint limit)."""
    r = robot(shipped)
    x0 = hand_position(r, r.home)
    traj = CosineTravel(x0, amplitude=0.1, period=4.0, t0=3.0)
    ctrl = OsfController(r, TRACKING[motion](shipped), gains_for(r).task)
    log = run_episode(r, ctrl, traj, None, 8.0, anticipated=[], progress=False)
    assert log.completed, log.halt
    assert log.t[-1] > 7.99
    err = np.linalg.norm(log.x - log.x_d, axis=1)
    assert np.sqrt(np.mean(err**2)) < 1e-3
    assert np.abs(log.x[:, 0] - x0[0]).max() > 0.19  # the hand really travelled 20 cm
