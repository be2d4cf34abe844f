"""The MuJoCo model of an arm: compiled from the same URDF (or MJCF) as the Pinocchio model,
with one torque motor per arm joint, the same joint order, limits, armature and damping, contacts
disabled and an ``ee`` site at the end-effector frame."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from .._validate import as_number
from ..errors import (
    ModelError,
    ModelFileError,
    UnknownFrameError,
    UnknownJointError,
)
from .paths import resolve_package_uri


def mj_names(m: mujoco.MjModel, obj: mujoco.mjtObj) -> list[str]:
    n = {mujoco.mjtObj.mjOBJ_JOINT: m.njnt, mujoco.mjtObj.mjOBJ_BODY: m.nbody}[obj]
    return [mujoco.mj_id2name(m, obj, i) or "" for i in range(n)]


def mujoco_from_urdf(
    src: Path,
    text: str,
    model: pin.Model,
    locks: dict[str, float],
    end_effector: str,
    timestep: float,
) -> mujoco.MjModel:
    """Compile the URDF (file ``src`` with content ``text``) with MuJoCo: resolve meshes, drop
    unsupported visuals (.dae)."""
    root = ET.fromstring(text)
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for el in list(link.findall(tag)):
                mesh = el.find("geometry/mesh")
                if mesh is None:
                    continue
                fname = mesh.get("filename", "")
                if not re.search(r"\.(stl|obj|msh)$", fname, re.IGNORECASE):
                    link.remove(el)
                    continue
                try:
                    mesh.set("filename", str(resolve_package_uri(fname, src.parent)))
                except ModelError:
                    link.remove(el)
    for j in root.iter("joint"):  # MuJoCo would turn <mimic> into an equality; we lock instead
        for mimic in list(j.findall("mimic")):
            j.remove(mimic)
    for old in list(root.findall("mujoco")):
        root.remove(old)
    mj_ext = ET.SubElement(root, "mujoco")
    ET.SubElement(
        mj_ext,
        "compiler",
        {"strippath": "false", "discardvisual": "false", "fusestatic": "false", "angle": "radian"},
    )
    try:
        spec = mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode"))
    except ValueError as e:
        raise ModelFileError(f"MuJoCo cannot read URDF {src}: {e}") from e
    return finish_mujoco_spec(spec, model, locks, end_effector, timestep, src)


def finish_mujoco_spec(
    spec: mujoco.MjSpec,
    model: pin.Model,
    locks: dict[str, float],
    end_effector: str,
    timestep: float,
    src: Path,
) -> mujoco.MjModel:
    """Lock joints, copy joint parameters, add motors and the end-effector site, compile."""
    if not isinstance(end_effector, str) or not model.existFrame(end_effector):
        raise UnknownFrameError(end_effector, [f.name for f in model.frames])
    joints_by_name = {j.name: j for j in spec.joints}
    body_of_joint: dict[str, mujoco.MjsBody] = {}
    for body in spec.bodies:
        for j in body.joints:
            body_of_joint[j.name] = body
    for jn, val in locks.items():
        j = joints_by_name.get(jn)
        if j is None:
            raise UnknownJointError(jn, list(joints_by_name))
        body = body_of_joint[jn]
        if np.linalg.norm(j.pos) > 1e-12:
            raise ModelError(f"cannot lock joint {jn!r}: its MuJoCo anchor is not the body origin")
        axis = np.asarray(j.axis, dtype=float)
        axis = axis / np.linalg.norm(axis)
        if j.type == mujoco.mjtJoint.mjJNT_HINGE:
            dq = np.array([math.cos(val / 2), *(math.sin(val / 2) * axis)])
            quat = np.zeros(4)
            mujoco.mju_mulQuat(quat, np.asarray(body.quat, dtype=float), dq)
            body.quat = quat
        elif j.type == mujoco.mjtJoint.mjJNT_SLIDE:
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, np.asarray(body.quat, dtype=float))
            body.pos = np.asarray(body.pos, dtype=float) + rot.reshape(3, 3) @ axis * val
        else:
            raise ModelError(f"cannot lock joint {jn!r} of MuJoCo type {j.type}")
        spec.delete(j)
    arm = list(model.names[1:])
    for i, jn in enumerate(arm):
        j = joints_by_name.get(jn)
        if j is None:
            raise UnknownJointError(jn, list(joints_by_name))
        j.armature = float(model.armature[i])
        damp = np.zeros(3)
        damp[0] = float(model.damping[i])
        j.damping = damp
        j.frictionloss = 0.0
        lo, hi = float(model.lowerPositionLimit[i]), float(model.upperPositionLimit[i])
        if np.isfinite(lo) and np.isfinite(hi) and hi > lo:
            j.range = [lo, hi]
            j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        tau = float(model.effortLimit[i])
        spec.add_actuator(
            name=jn,
            target=jn,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            ctrlrange=[-tau, tau],
            ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
        )
    # End-effector site on the body carrying the frame's parent joint, at the frame's placement.
    frame = model.frames[model.getFrameId(end_effector)]
    parent_joint = model.names[frame.parentJoint]
    parent_body = body_of_joint[parent_joint] if frame.parentJoint > 0 else spec.worldbody
    quat = pin.Quaternion(frame.placement.rotation).coeffs()  # x, y, z, w
    parent_body.add_site(
        name="ee",
        pos=frame.placement.translation.copy(),
        quat=[quat[3], quat[0], quat[1], quat[2]],
        size=[0.02, 0.02, 0.02],
        rgba=[1, 0.2, 0.2, 1],
    )
    spec.option.timestep = timestep
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    try:
        mj_model = spec.compile()
    except ValueError as e:
        raise ModelFileError(f"MuJoCo cannot compile the model of {src}: {e}") from e
    mj_arm = [
        mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(mj_model.njnt)
    ]
    if mj_arm != arm:
        raise ModelError(f"joint order differs: Pinocchio {arm}, MuJoCo {mj_arm}")
    return mj_model


def mjcf_torque_limit(
    m: mujoco.MjModel, jid: int, jn: str, torque_limits: Mapping[str, float] | float | None
) -> float:
    if isinstance(torque_limits, Mapping) and jn in torque_limits:
        return as_number(torque_limits[jn], f"torque limit of joint {jn!r}")
    if torque_limits is not None and not isinstance(torque_limits, Mapping):
        return as_number(torque_limits, "torque_limits")
    if m.jnt_actfrclimited[jid]:
        return float(np.max(np.abs(m.jnt_actfrcrange[jid])))
    for a in range(m.nu):
        if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT and m.actuator_trnid[a, 0] == jid:
            return float(np.max(np.abs(m.actuator_ctrlrange[a])) * abs(m.actuator_gear[a, 0]))
    raise ModelError(f"no torque limit for joint {jn!r}: pass torque_limits")


def subtree_static_inertia(m: mujoco.MjModel, bid: int, arm: set[str]) -> pin.Inertia:
    """Inertia (in the body frame) of body ``bid`` plus descendants welded to it."""
    total = pin.Inertia.Zero()

    def visit(b: int, pose: pin.SE3) -> None:
        nonlocal total
        ib = pin.Inertia(
            float(m.body_mass[b]),
            m.body_ipos[b].copy(),
            pin.Quaternion(*m.body_iquat[b]).matrix()
            @ np.diag(m.body_inertia[b])
            @ pin.Quaternion(*m.body_iquat[b]).matrix().T,
        )
        total += pose.act(ib)
        for c in range(m.nbody):
            if c != b and m.body_parentid[c] == b:
                moving = (
                    any(
                        mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) in arm
                        for j in range(m.body_jntadr[c], m.body_jntadr[c] + m.body_jntnum[c])
                    )
                    if m.body_jntnum[c] > 0
                    else False
                )
                if not moving:
                    rel = pin.SE3(pin.Quaternion(*m.body_quat[c]).matrix(), m.body_pos[c].copy())
                    visit(c, pose * rel)

    visit(bid, pin.SE3.Identity())
    return total
