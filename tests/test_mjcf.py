"""An arm given as MJCF (tests/data/arm3.xml) loads into both models, which agree."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from ftc_opt.indices import GfsIndex
from ftc_opt.model.robot import RobotModel
from ftc_opt.model.state import RobotState
from ftc_opt.model.symbolic import SymbolicDynamics

ARM = Path(__file__).parent / "data" / "arm3.xml"


def test_mjcf_arm_loads_with_parameters_from_the_file() -> None:
    r = RobotModel.from_mjcf(ARM, "tool")
    assert r.joint_names == ("j1", "j2", "j3")
    np.testing.assert_array_equal(r.tau_max, [20.0, 20.0, 10.0])  # from the motors' ctrlrange
    np.testing.assert_array_equal(r.armature, [0.05, 0.05, 0.02])
    np.testing.assert_array_equal(r.damping, [0.1, 0.1, 0.05])
    np.testing.assert_array_equal(r.q_min, [-2.0, -1.5, -2.0])
    assert r.mj_model.nu == 3


def test_mjcf_arm_dynamics_agree_everywhere() -> None:
    r = RobotModel.from_mjcf(ARM, "tool")
    m, d = r.mj_model, mujoco.MjData(r.mj_model)
    pd = r.model.createData()
    fun = SymbolicDynamics(r).function()
    st = RobotState(r)
    gfs = GfsIndex(r, ["j2"], mode="vm")
    rng = np.random.default_rng(4)
    M = np.zeros((3, 3))
    for _ in range(20):
        q, qd = r.random_configuration(rng), rng.normal(size=3)
        d.qpos[:], d.qvel[:] = q, qd
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M)
        Mp = pin.crba(r.model, pd, q)
        np.testing.assert_allclose(M, np.triu(Mp) + np.triu(Mp, 1).T, atol=1e-12)
        np.testing.assert_allclose(
            d.qfrc_bias, pin.nonLinearEffects(r.model, pd, q, qd), atol=1e-12
        )
        st.update(q, qd)
        np.testing.assert_allclose(d.site_xpos[r.ee_site_id], st.x, atol=1e-12)
        A, h, *_ = fun(q, qd)
        np.testing.assert_allclose(np.asarray(A), st.A, atol=1e-12)
        np.testing.assert_allclose(np.asarray(h).ravel(), st.h, atol=1e-12)
        assert np.isclose(gfs.evaluate(q, qd).value, gfs.numeric(st), rtol=1e-9, atol=1e-12)
