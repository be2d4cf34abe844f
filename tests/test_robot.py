"""MuJoCo and Pinocchio models built from one source agree (mass matrix, bias, parameters)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from conftest import random_states, robot

from ftc_opt.errors import (
    FtcError,
    ModelError,
    UnknownFrameError,
    UnknownJointError,
    UnknownRobotError,
)
from ftc_opt.model.robot import ROBOTS_DIR, RobotModel, available_robots, load_robot


def test_shipped_robots_listed() -> None:
    assert {"panda", "humanoid_arm"} <= set(available_robots())


def test_models_are_package_data() -> None:
    """Every file of ``ftc_opt/robots`` (and ``py.typed``) is declared as package data, so a
    wheel carries it; the models folder lives inside the package."""
    pkg = Path(__file__).resolve().parent.parent / "ftc_opt"
    assert pkg / "robots" == ROBOTS_DIR
    pyproject = pkg.parent / "pyproject.toml"
    patterns = tomllib.loads(pyproject.read_text())["tool"]["setuptools"]["package-data"]["ftc_opt"]
    declared = {p for pattern in patterns for p in pkg.glob(pattern)}
    shipped = {p for p in ROBOTS_DIR.rglob("*") if p.is_file() and "__pycache__" not in p.parts}
    shipped.add(pkg / "py.typed")
    assert shipped <= declared, sorted(str(p) for p in shipped - declared)


def test_mujoco_matches_pinocchio_dynamics(any_robot: str) -> None:
    r = robot(any_robot)
    m, d = r.mj_model, mujoco.MjData(r.mj_model)
    pd = r.model.createData()
    M = np.zeros((r.nq, r.nq))
    worst_M = worst_b = worst_x = 0.0
    for q, qd, _ in random_states(any_robot, 30, seed=3):
        d.qpos[:] = q
        d.qvel[:] = qd
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M)
        Mp = pin.crba(r.model, pd, q)
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        nle = pin.nonLinearEffects(r.model, pd, q, qd)
        pin.framesForwardKinematics(r.model, pd, q)
        worst_M = max(worst_M, np.abs(M - Mp).max() / np.abs(Mp).max())
        worst_b = max(worst_b, np.abs(d.qfrc_bias - nle).max() / max(np.abs(nle).max(), 1.0))
        worst_x = max(
            worst_x, np.abs(d.site_xpos[r.ee_site_id] - pd.oMf[r.ee_frame_id].translation).max()
        )
    assert worst_M < 1e-9
    assert worst_b < 1e-9
    assert worst_x < 1e-12


def test_joint_parameters_agree(any_robot: str) -> None:
    r = robot(any_robot)
    m = r.mj_model
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(m.njnt)]
    assert names == list(r.joint_names)
    np.testing.assert_array_equal(m.jnt_range[:, 0], r.q_min)
    np.testing.assert_array_equal(m.jnt_range[:, 1], r.q_max)
    np.testing.assert_array_equal(m.dof_armature, r.armature)
    np.testing.assert_array_equal(m.dof_damping, r.damping)
    assert m.nu == r.nq
    np.testing.assert_array_equal(m.actuator_trnid[:, 0], np.arange(r.nq))
    np.testing.assert_array_equal(m.actuator_ctrlrange[:, 1], r.tau_max)
    np.testing.assert_array_equal(m.actuator_gear[:, 0], np.ones(r.nq))
    assert np.all(r.armature > 0)


def test_motor_actuators_apply_torque(shipped: str) -> None:
    """A commanded torque reaches the joint unchanged: MuJoCo's q̈ equals Pinocchio's ABA."""
    r = robot(shipped)
    m, d = r.mj_model, mujoco.MjData(r.mj_model)
    rng = np.random.default_rng(5)
    q, qd = r.random_configuration(rng), rng.normal(size=r.nq)
    tau = rng.uniform(-0.5, 0.5, r.nq) * r.tau_max
    d.qpos[:], d.qvel[:], d.ctrl[:] = q, qd, tau
    mujoco.mj_forward(m, d)
    damping = r.damping * qd
    qdd = pin.aba(r.model, r.model.createData(), q, qd, tau - damping)
    np.testing.assert_allclose(d.qacc, qdd, rtol=1e-8, atol=1e-8)


def test_panda_structure() -> None:
    r = robot("panda")
    assert r.nq == 7
    assert r.joint_names[0] == "panda_joint1"
    np.testing.assert_allclose(r.tau_max, [87, 87, 87, 87, 12, 12, 12])
    np.testing.assert_allclose(r.armature, 0.1)


def test_humanoid_arm_hangs_and_swings_like_a_pendulum() -> None:
    r = robot("humanoid_arm")
    assert r.nq == 7
    assert r.joint_names[1] == "shoulder_roll"
    data = r.model.createData()
    q = np.zeros(7)
    pin.framesForwardKinematics(r.model, data, q)
    shoulder = data.oMi[1].translation
    hand = data.oMf[r.ee_frame_id].translation
    assert hand[2] < shoulder[2] - 0.4  # hangs down, human-sized
    np.testing.assert_allclose(pin.computeGeneralizedGravity(r.model, data, q), 0.0, atol=1e-9)
    q[1] = 0.8 if r.q_max[1] > 0.8 else -0.8
    g = pin.computeGeneralizedGravity(r.model, data, q)
    assert abs(g[1]) > 2.0  # abducted arm: shoulder roll carries a pendulum's gravity torque


def test_unknown_names_are_reported_with_valid_choices() -> None:
    with pytest.raises(UnknownFrameError) as e:
        RobotModel.from_urdf("erd:panda_description/urdf/panda.urdf", "no_such_frame")
    assert "panda_hand_tcp" in str(e.value)
    with pytest.raises(UnknownJointError) as e2:
        RobotModel.from_urdf("erd:panda_description/urdf/panda.urdf", "panda_hand_tcp", ["bogus"])
    assert "panda_finger_joint1" in str(e2.value)
    with pytest.raises(UnknownRobotError) as e3:
        load_robot("r2d2")
    assert "panda" in str(e3.value)
    with pytest.raises(UnknownJointError):
        robot("panda").joint_index("panda_joint9")
    with pytest.raises(UnknownJointError):
        robot("panda").joint_index(7)
    with pytest.raises(FtcError):
        RobotModel.from_urdf("/nonexistent.urdf", "x")


def test_unsupported_joint_type_is_a_model_error() -> None:
    # The Kinova arm has continuous joints (two configuration coordinates each).
    with pytest.raises(ModelError, match="JointModelRUBZ"):
        RobotModel.from_urdf("erd:kinova_description/robots/kinova.urdf", "j2s6s200_end_effector")
