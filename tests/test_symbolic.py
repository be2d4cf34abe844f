"""The CasADi mirror equals Pinocchio's numerics on random states (shipped robots and UR5)."""

from __future__ import annotations

import numpy as np
from conftest import dynamics, random_states, robot

from ftc_opt.model.state import RobotState


def test_symbolic_terms_equal_pinocchio(any_robot: str) -> None:
    fun = dynamics(any_robot).function()
    st = RobotState(robot(any_robot))
    worst = dict.fromkeys(("A", "h", "g", "x", "J", "Jdqd"), 0.0)
    for q, qd, _ in random_states(any_robot, 100, seed=11):
        st.update(q, qd)
        out = dict(zip(("A", "h", "g", "x", "J", "Jdqd"), fun(q, qd), strict=True))
        ref = {"A": st.A, "h": st.h, "g": st.g, "x": st.x, "J": st.J, "Jdqd": st.Jdqd}
        for key, val in out.items():
            v = np.asarray(val).reshape(np.shape(ref[key]))
            scale = max(1.0, np.abs(ref[key]).max())
            worst[key] = max(worst[key], np.abs(v - ref[key]).max() / scale)
    assert max(worst.values()) < 1e-9, worst


def test_state_terms_are_consistent_with_definitions() -> None:
    """Cross-check RobotState against definitions: ẋ = J q̇ by finite differences of x."""
    r = robot("panda")
    st = RobotState(r)
    rng = np.random.default_rng(2)
    q, qd = r.random_configuration(rng), rng.normal(size=r.nq)
    dt = 1e-6
    x1 = st.update(q + dt * qd, qd).x.copy()
    x0 = st.update(q - dt * qd, qd).x.copy()
    st.update(q, qd)
    np.testing.assert_allclose((x1 - x0) / (2 * dt), st.xd, atol=1e-7)
    # J̇q̇: second derivative of x along the path q(t) = q + t q̇.
    xm = st.update(q - 1e-4 * qd, qd).x.copy()
    xp = st.update(q + 1e-4 * qd, qd).x.copy()
    xc = st.update(q, qd).x.copy()
    np.testing.assert_allclose((xp - 2 * xc + xm) / 1e-8, st.Jdqd, atol=1e-5)
    np.testing.assert_allclose(st.A_inv @ st.A, np.eye(r.nq), atol=1e-10)


def test_symbolic_dynamics_cache_follows_the_robot_object() -> None:
    """One SymbolicDynamics per live RobotModel; a new robot object (even at a reused address)
    gets its own, and the entry goes when the robot does."""
    import gc

    from ftc_opt.app import methods
    from ftc_opt.model.robot import load_robot

    r = robot("panda")
    assert methods.symbolic_dynamics(r) is methods.symbolic_dynamics(r)
    assert methods.symbolic_dynamics(r).robot is r
    other = load_robot("panda")
    dyn = methods.symbolic_dynamics(other)
    assert dyn is not methods.symbolic_dynamics(r) and dyn.robot is other
    n = len(methods._DYNAMICS)
    del other
    gc.collect()
    assert len(methods._DYNAMICS) == n - 1
    assert dyn.k == 7  # the expressions outlive the robot; only the back-reference is gone
