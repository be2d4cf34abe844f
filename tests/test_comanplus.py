"""The shipped COMAN+ left arm (``comanplus_arm``) against its source and between its models.

Source numbers: ADVRHumanoids/iit-cogimon-ros-pkg, cogimon_urdf/urdf/parts/arms_macro.urdf.xacro
(macro ``left_arm``, master ad3653ce5fb2959f3098fa17144a848ca95d11bb) and, for the ball hand,
cogimon_urdf/urdf/parts/ball_endeff.urdf.xacro (branch ball_hands, 1a71870bc1d4). See
ftc_opt/robots/README.md.
"""

from __future__ import annotations

import functools

import mujoco
import numpy as np
import pinocchio as pin

from ftc_opt.model.robot import RobotModel, available_robots, load_robot
from ftc_opt.model.state import RobotState
from ftc_opt.model.symbolic import SymbolicDynamics

JOINTS = ("LShSag", "LShLat", "LShYaw", "LElbj", "LForearmPlate", "LWrj1", "LWrj2")
# <limit lower upper effort velocity> and <dynamics damping> of the source's left-arm joints
LOWER = (-3.352, 0.0, -2.55, -2.492, -2.55, -1.562, -2.55)
UPPER = (1.603, 3.517, 2.55, 0.298, 2.55, 1.478, 2.55)
EFFORT = (140.0, 140.0, 120.0, 120.0, 35.0, 35.0, 20.0)
VELOCITY = (6.283,) * 7
DAMPING = (3.0, 3.0, 3.0, 3.0, 0.03, 0.03, 0.03)
# joint <origin> (xyz in mm, rpy in rad) and <axis> of the source, parent to child
ORIGINS_MM = (
    (45.7475, 169.137, 155.126),
    (-90.15, 62.0, 0.0),
    (90.15, 0.0, -218.15),
    (45.0, 55.15, -74.0),
    (-15.0, -55.15, -95.0),
    (0.0, 49.0, -156.0),
    (0.0, -49.0, -174.0),
)
RPY = ((0.174533, 0.0, -0.5235988), (-0.1745327, 0.0, 0.0), *((0.0, 0.0, 0.0),) * 5)
AXES = "yxzyzyz"
# link <mass> and COM <origin> (mm) of the source (LBall from ball_endeff.urdf.xacro; LWrMot3
# and LBall are welded and make up the body of LWrj2)
MASS = (1.9628675, 1.8595811, 1.6678109, 1.3157289, 1.4908547, 1.1263612, 0.27966428 + 1.27)
COM_MM = (
    (-7.4457212, 34.107960, 0.10978102),
    (58.142302, 0.057450803, -77.477683),
    (14.625194, 0.81726720, -28.333545),
    (-7.6833067, -40.302205, -43.492779),
    (-0.11079615, 11.590836, -78.160260),
    (-0.0046502396, -38.014094, -69.926878),
)


@functools.cache
def arm() -> RobotModel:
    return load_robot("comanplus_arm")


def rot(axis: str, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    if axis == "x":
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    if axis == "y":
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy(r: float, p: float, y: float) -> np.ndarray:
    """URDF convention: fixed-axis roll, pitch, yaw, i.e. Rz(y) Ry(p) Rx(r)."""
    return rot("z", y) @ rot("y", p) @ rot("x", r)


def hand_by_hand(q: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Joint origins and frames of the source chain, composed with numpy (the hand centre is the
    origin of the frame after LWrj2: l_wrist_joint and l_handj are identities)."""
    pos, rot_w = np.zeros(3), np.eye(3)
    origins, frames = [], []
    for xyz, angles, axis, qi in zip(ORIGINS_MM, RPY, AXES, q, strict=True):
        pos = pos + rot_w @ (np.array(xyz) * 1e-3)
        rot_w = rot_w @ rpy(*angles) @ rot(axis, qi)
        origins.append(pos)
        frames.append(rot_w)
    return origins, frames


def random_states(n: int, seed: int):
    r = arm()
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield r.random_configuration(rng), rng.normal(0.0, 1.0, r.nq)


def test_listed_and_loads() -> None:
    assert "comanplus_arm" in available_robots()
    r = arm()
    assert r.joint_names == JOINTS
    assert r.end_effector == "hand_center"
    assert np.all((r.q_min < r.home) & (r.home < r.q_max))


def test_limits_efforts_velocities_damping_are_the_source_values() -> None:
    r = arm()
    np.testing.assert_array_equal(r.q_min, LOWER)
    np.testing.assert_array_equal(r.q_max, UPPER)
    np.testing.assert_array_equal(r.tau_max, EFFORT)
    np.testing.assert_array_equal(r.v_max, VELOCITY)
    np.testing.assert_array_equal(r.damping, DAMPING)
    m = r.mj_model  # the plant gets the same numbers
    np.testing.assert_array_equal(m.jnt_range[:, 0], LOWER)
    np.testing.assert_array_equal(m.jnt_range[:, 1], UPPER)
    np.testing.assert_array_equal(m.actuator_ctrlrange[:, 1], EFFORT)
    np.testing.assert_array_equal(m.dof_damping, DAMPING)
    np.testing.assert_array_equal(m.dof_armature, r.armature)
    assert np.all(r.armature > 0)


def test_inertials_are_the_source_values() -> None:
    r = arm()
    for i, (mass, com) in enumerate(zip(MASS, (*COM_MM, None), strict=True)):
        inertia = r.model.inertias[i + 1]
        assert abs(inertia.mass - mass) < 1e-12
        if com is not None:
            np.testing.assert_allclose(inertia.lever, np.array(com) * 1e-3, atol=1e-15)
    np.testing.assert_allclose(
        r.model.inertias[1].inertia[0],  # LShp: ixx ixy ixz (mm^2 scaled by 1e-6)
        [5.3547717e-3, 3.6428926e-4, 1.5089568e-5],
        rtol=1e-12,
    )


def test_shoulder_base_rotation_and_wrist_offset() -> None:
    r = arm()
    data = r.model.createData()
    pin.framesForwardKinematics(r.model, data, np.zeros(7))
    # LShSag frame: rpy (0.174533, 0, -0.5235988) about the torso; LShLat undoes the roll
    np.testing.assert_allclose(
        data.oMi[1].rotation, rot("z", -0.5235988) @ rot("x", 0.174533), atol=1e-15
    )
    np.testing.assert_allclose(data.oMi[2].rotation, rot("z", -0.5235988), atol=1e-6)
    np.testing.assert_allclose(data.oMi[1].translation, [0.0457475, 0.169137, 0.155126])
    # wrist offset: the hand centre is 0.174 m from the wrist-pitch joint along the hand axis
    # (and 0.049 m back onto the forearm axis), whatever the posture
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = r.random_configuration(rng)
        pin.framesForwardKinematics(r.model, data, q)
        hand = data.oMf[r.ee_frame_id].translation
        wrist = data.oMi[6]
        np.testing.assert_allclose(wrist.actInv(hand), [0.0, -0.049, -0.174], atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(hand - wrist.translation), np.hypot(0.049, 0.174))


def test_forward_kinematics_equals_the_source_chain() -> None:
    r = arm()
    data = r.model.createData()
    origins, frames = hand_by_hand(np.zeros(7))
    # q = 0 by hand: LShLat's rpy undoes LShSag's roll, so below the shoulder-roll joint every
    # frame is the torso yawed by -30 deg; LShYaw's x = +90.15 mm undoes LShLat's -90.15 mm
    # (both are along x, which the roll leaves alone), the elbow adds 45 - 15 mm along the yawed
    # x axis, and the y offsets (55.15 mm, 49 mm) cancel pairwise
    # (up to the source's rounding: 0.174533 - 0.1745327 = 3e-7 rad of roll remains)
    yaw = rot("z", -0.5235988) @ rot("x", 0.174533 - 0.1745327)
    shoulder_roll = np.array([0.0457475, 0.169137, 0.155126]) + rpy(
        0.174533, 0.0, -0.5235988
    ) @ np.array([-0.09015, 0.062, 0.0])
    drop = 0.21815 + 0.074 + 0.095 + 0.156 + 0.174
    hand_q0 = shoulder_roll + yaw @ np.array([0.09015 + 0.045 - 0.015, 0.0, -drop])
    np.testing.assert_allclose(origins[-1], hand_q0, atol=1e-14)
    pin.framesForwardKinematics(r.model, data, np.zeros(7))
    np.testing.assert_allclose(data.oMf[r.ee_frame_id].translation, hand_q0, atol=1e-12)
    np.testing.assert_allclose(hand_q0, [0.1022574, 0.2070150, -0.5512578], atol=1e-7)
    for q, _ in random_states(10, seed=4):
        origins, frames = hand_by_hand(q)
        pin.framesForwardKinematics(r.model, data, q)
        for i in range(7):
            np.testing.assert_allclose(data.oMi[i + 1].translation, origins[i], atol=1e-12)
            np.testing.assert_allclose(data.oMi[i + 1].rotation, frames[i], atol=1e-12)
        np.testing.assert_allclose(data.oMf[r.ee_frame_id].translation, origins[-1], atol=1e-12)


def test_mujoco_matches_pinocchio_dynamics() -> None:
    r = arm()
    m, d = r.mj_model, mujoco.MjData(r.mj_model)
    pd = r.model.createData()
    M = np.zeros((r.nq, r.nq))
    worst_M = worst_b = worst_x = 0.0
    for q, qd in random_states(30, seed=3):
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


def test_symbolic_terms_equal_pinocchio() -> None:
    r = arm()
    fun = SymbolicDynamics(r).function()
    st = RobotState(r)
    keys = ("A", "h", "g", "x", "J", "Jdqd")
    worst = dict.fromkeys(keys, 0.0)
    for q, qd in random_states(30, seed=11):
        st.update(q, qd)
        out = dict(zip(keys, fun(q, qd), strict=True))
        ref = {"A": st.A, "h": st.h, "g": st.g, "x": st.x, "J": st.J, "Jdqd": st.Jdqd}
        for key, val in out.items():
            v = np.asarray(val).reshape(np.shape(ref[key]))
            scale = max(1.0, np.abs(ref[key]).max())
            worst[key] = max(worst[key], np.abs(v - ref[key]).max() / scale)
    assert max(worst.values()) < 1e-9, worst
