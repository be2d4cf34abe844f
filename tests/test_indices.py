"""GFS and FS: symbolic equals numeric, exact derivatives equal finite differences, closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import fs, gfs, random_states, robot

from ftc_opt.control.operational import OperationalSpace, UnderactuatedSpace
from ftc_opt.indices import GfsIndex
from ftc_opt.model.selection import JointSelection
from ftc_opt.model.state import RobotState
from ftc_opt.posture import minimise_static_index

SELECTIONS = [(1,), (3,), (5,), (1, 3)]


@pytest.mark.parametrize("joints", SELECTIONS)
def test_gfs_symbolic_equals_numeric(any_robot: str, joints: tuple[int, ...]) -> None:
    index = gfs(any_robot, joints)
    st = RobotState(robot(any_robot))
    for q, qd, xdd in random_states(any_robot, 25, seed=7):
        st.update(q, qd)
        ev = index.evaluate(q, qd, xdd)
        ref = index.numeric_residual(st, xdd)
        np.testing.assert_allclose(ev.residual, ref, rtol=1e-9, atol=1e-9)
        assert ev.value == pytest.approx(index.numeric(st, xdd), rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("task_space", [False, True])
@pytest.mark.parametrize("joints", [(1,), (1, 3)])
def test_fs_symbolic_equals_numeric(
    shipped: str, joints: tuple[int, ...], task_space: bool
) -> None:
    index = fs(shipped, joints, task_space)
    st = RobotState(robot(shipped))
    for q, qd, xdd in random_states(shipped, 20, seed=8):
        st.update(q, qd)
        ev = index.evaluate(q, qd, xdd)
        assert ev.value == pytest.approx(index.numeric(st, xdd), rel=1e-9, abs=1e-12)
        if not task_space:
            assert ev.value == pytest.approx(
                float(st.g[list(joints)] @ st.g[list(joints)]), rel=1e-12
            )


def _central(fun, x: np.ndarray, eps: float) -> np.ndarray:
    cols = []
    for i in range(x.size):
        dx = np.zeros_like(x)
        dx[i] = eps
        cols.append((fun(x + dx) - fun(x - dx)) / (2 * eps))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("joints", [(1,), (3,), (1, 3)])
def test_gfs_derivatives_match_central_differences(any_robot: str, joints: tuple[int, ...]) -> None:
    """Exact ∂ẍ_f/∂(q, q̇, ẍ*) and ∂𝓕/∂q against central differences of the *numeric* path."""
    index = gfs(any_robot, joints)
    st = RobotState(robot(any_robot))

    def r_num(q, qd, xdd):
        st.update(q, qd)
        return index.numeric_residual(st, xdd)

    for q, qd, xdd in random_states(any_robot, 5, seed=9):
        ev = index.evaluate(q, qd, xdd)
        scale = max(1.0, np.abs(ev.dr_dq).max())
        np.testing.assert_allclose(
            _central(lambda v: r_num(v, qd, xdd), q, 1e-6), ev.dr_dq, atol=1e-6 * scale
        )
        np.testing.assert_allclose(
            _central(lambda v: r_num(q, v, xdd), qd, 1e-6), ev.dr_dqd, atol=1e-6 * scale
        )
        np.testing.assert_allclose(
            _central(lambda v: r_num(q, qd, v), xdd, 1e-6), ev.dr_dxdd, atol=1e-7
        )

        def f_num(v):
            st.update(v, qd)
            return np.array(index.numeric(st, xdd))

        gscale = max(1.0, np.abs(ev.grad_q).max())
        np.testing.assert_allclose(_central(f_num, q, 1e-6), ev.grad_q, atol=1e-6 * gscale)
        gqd = _central(lambda v: np.array(index.evaluate(q, v, xdd).value), qd, 1e-6)
        np.testing.assert_allclose(gqd, ev.grad_qd, atol=1e-6 * max(1.0, np.abs(gqd).max()))


@pytest.mark.parametrize("task_space", [False, True])
def test_fs_gradient_matches_central_differences(shipped: str, task_space: bool) -> None:
    index = fs(shipped, (1, 3), task_space)
    st = RobotState(robot(shipped))
    for q, qd, xdd in random_states(shipped, 5, seed=10):
        ev = index.evaluate(q, qd, xdd)

        def f_num(v):
            st.update(v, qd)
            return np.array(index.numeric(st, xdd))

        np.testing.assert_allclose(
            _central(f_num, q, 1e-6), ev.grad_q, atol=1e-6 * max(1, np.abs(ev.grad_q).max())
        )
        np.testing.assert_allclose(ev.grad_qd, 0.0, atol=1e-14)


@pytest.mark.parametrize("joint", [1, 3, 5])
def test_gfs_one_joint_closed_form(shipped: str, joint: int) -> None:
    """α = 1: ẍ_f = J_:,i (q̈*_i − (b_i + g_i)/A_ii); static: 𝓕 = ‖J_:,i‖² g_i² / A_ii²."""
    index = gfs(shipped, (joint,))
    st = RobotState(robot(shipped))
    for q, qd, xdd in random_states(shipped, 10, seed=12):
        st.update(q, qd)
        osf = OperationalSpace.of(st)
        qdd_star = osf.Jbar @ (xdd - st.Jdqd)
        i = joint
        expected = st.J[:, i] * (qdd_star[i] - st.h[i] / st.A[i, i])
        np.testing.assert_allclose(
            index.evaluate(q, qd, xdd).residual, expected, rtol=1e-9, atol=1e-9
        )
        st.update(q, np.zeros_like(qd))
        static = np.sum(st.J[:, i] ** 2) * st.g[i] ** 2 / st.A[i, i] ** 2
        ev0 = index.evaluate(q, np.zeros_like(qd), np.zeros(3))
        assert ev0.value == pytest.approx(static, rel=1e-9, abs=1e-12)


def test_task_fs_is_static_gfs(shipped: str) -> None:
    """FS's task variant is GFS at q̇ = 0, ẍ* = 0: then q̈* = J̄ (0 − J̇q̇) = 0 and b = 0, so
    ẍ_f = −J A⁻¹ (I − Šᵀ S̄̌ᵀ) g = g_f."""
    g_index, f_index = gfs(shipped, (1, 3)), fs(shipped, (1, 3), True)
    for q, _, _ in random_states(shipped, 10, seed=13):
        z = np.zeros_like(q)
        assert g_index.evaluate(q, z).value == pytest.approx(
            f_index.evaluate(q, z).value, rel=1e-10
        )


def test_weight_scales_the_index() -> None:
    r = robot("panda")
    W = np.diag([1.0, 2.0, 0.5])
    weighted = GfsIndex(r, [3], weight=W, mode="vm")
    plain = gfs("panda", (3,))
    for q, qd, xdd in random_states("panda", 5, seed=14):
        ev = plain.evaluate(q, qd, xdd)
        assert weighted.evaluate(q, qd, xdd).value == pytest.approx(ev.residual @ W @ ev.residual)


def test_full_actuation_reductions(shipped: str) -> None:
    """With S = I: W⁻¹ = A, M_a# = Jᵀ, N_aᵀ = I − Jᵀ J̄ᵀ, S̄ᵀ = I."""
    r = robot(shipped)
    st = RobotState(r)
    for q, qd, _ in random_states(shipped, 5, seed=15):
        st.update(q, qd)
        osf = OperationalSpace.of(st)
        ua = UnderactuatedSpace.of(st, JointSelection.full(r.nq), osf)
        np.testing.assert_allclose(np.linalg.inv(ua.W), st.A, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(ua.Ma_pinv, st.J.T, atol=1e-9)
        np.testing.assert_allclose(ua.NaT, osf.NT, atol=1e-9)
        np.testing.assert_allclose(ua.SbarT, np.eye(r.nq), atol=1e-9)


def test_underactuated_closed_loop_facts(shipped: str) -> None:
    """M_a M_a# = I and J A⁻¹ Sᵀ N_aᵀ = 0 (Appendix A)."""
    r = robot(shipped)
    st = RobotState(r)
    sel = JointSelection.of(r, [1])
    for q, qd, _ in random_states(shipped, 5, seed=16):
        st.update(q, qd)
        osf = OperationalSpace.of(st)
        ua = UnderactuatedSpace.of(st, sel, osf)
        np.testing.assert_allclose(ua.Ma @ ua.Ma_pinv, np.eye(3), atol=1e-9)
        np.testing.assert_allclose(st.J @ st.A_inv @ ua.S.T @ ua.NaT, 0.0, atol=1e-9)


def test_compiled_path_equals_virtual_machine() -> None:
    compiled = GfsIndex(robot("panda"), [3], mode="auto")
    vm = gfs("panda", (3,))
    for q, qd, xdd in random_states("panda", 10, seed=17):
        a, b = compiled.evaluate(q, qd, xdd), vm.evaluate(q, qd, xdd)
        np.testing.assert_allclose(a.residual, b.residual, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(a.dr_dq, b.dr_dq, rtol=1e-10, atol=1e-10)
        val, grad = compiled.value_and_gradient(q, qd, xdd)
        assert val == pytest.approx(a.value)
        np.testing.assert_allclose(grad, a.grad_q)


def test_static_posture_optimisation_on_panda() -> None:
    """Drive 𝓕 (anticipated joint 4) below 1e-6 with the hand within 1 mm of where it started."""
    r = robot("panda")
    index = gfs("panda", (3,))
    res = minimise_static_index(index, r.home)
    assert res.success
    st = RobotState(r)
    x0 = st.update(r.home, np.zeros(7)).x.copy()
    assert index.numeric(st) > 1.0  # the start posture is far from optimal
    st.update(res.q, np.zeros(7))
    assert index.numeric(st) < 1e-6
    assert np.linalg.norm(st.x - x0) < 1e-3
    assert np.all(res.q >= r.q_min) and np.all(res.q <= r.q_max)
    assert abs(st.g[3]) < 1e-2 * abs(res.gravity_torque0[0])
