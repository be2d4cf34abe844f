"""Robot models: one source, two consistent models (Pinocchio for control, MuJoCo to simulate).

:class:`RobotModel` loads an arm from a URDF or MJCF file, locks the requested joints, and builds

* a reduced ``pin.Model`` whose joints are the arm joints (revolute or prismatic, one DoF each),
  with armature (reflected rotor inertia, kg m^2) and viscous damping (N m s/rad) set, and
* a ``mujoco.MjModel`` of the same bodies with one torque (motor) actuator per arm joint, the same
  joint order, position limits, torque limits, armature and damping, contacts disabled, and a site
  at the end-effector frame.

Shipped robots are package data under ``ftc_opt/robots/<name>/robot.json`` (found with
:mod:`importlib.resources`, so they load from an installed wheel too) and load with
:func:`load_robot`.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from .._validate import as_number
from ..errors import (
    ArgumentTypeError,
    FtcError,
    ModelError,
    ModelFileError,
    RobotConfigError,
    UnknownFrameError,
    UnknownJointError,
    UnknownRobotError,
)
from .mujoco_build import (
    finish_mujoco_spec,
    mj_names,
    mjcf_torque_limit,
    mujoco_from_urdf,
    subtree_static_inertia,
)
from .paths import ROBOTS_DIR, read_model_xml, resolve_model_path

__all__ = [
    "ROBOTS_DIR",
    "JointInfo",
    "RobotModel",
    "available_robots",
    "load_robot",
    "read_robot_config",
]

_SUPPORTED_JOINTS = {
    "JointModelRX": "revolute",
    "JointModelRY": "revolute",
    "JointModelRZ": "revolute",
    "JointModelRevoluteUnaligned": "revolute",
    "JointModelPX": "prismatic",
    "JointModelPY": "prismatic",
    "JointModelPZ": "prismatic",
    "JointModelPrismaticUnaligned": "prismatic",
}


@dataclass(frozen=True)
class JointInfo:
    """Static description of one arm joint (the same in both models)."""

    name: str
    kind: str  # "revolute" or "prismatic"
    q_min: float
    q_max: float
    v_max: float
    tau_max: float
    armature: float
    damping: float


class RobotModel:
    """An arm as a reduced Pinocchio model plus a MuJoCo model built from the same source.

    Attributes are read-only views; the models themselves are owned by this object and must not
    be modified by consumers (create a new :class:`RobotModel` instead).
    """

    def __init__(
        self,
        name: str,
        model: pin.Model,
        mj_model: mujoco.MjModel,
        end_effector: str,
        source: Path,
    ) -> None:
        self.name = name
        self.model = model
        self.mj_model = mj_model
        self.source = source
        frame_names = [f.name for f in model.frames]
        if not model.existFrame(end_effector):
            raise UnknownFrameError(end_effector, frame_names)
        self.end_effector = end_effector
        self.ee_frame_id: int = model.getFrameId(end_effector)
        self.joint_names: tuple[str, ...] = tuple(model.names[1:])
        self.nq: int = model.nq
        self.joints: tuple[JointInfo, ...] = tuple(
            JointInfo(
                name=n,
                kind=_SUPPORTED_JOINTS[model.joints[i + 1].shortname()],
                q_min=float(model.lowerPositionLimit[i]),
                q_max=float(model.upperPositionLimit[i]),
                v_max=float(model.velocityLimit[i]),
                tau_max=float(model.effortLimit[i]),
                armature=float(model.armature[i]),
                damping=float(model.damping[i]),
            )
            for i, n in enumerate(self.joint_names)
        )
        self.q_min: NDArray[np.float64] = model.lowerPositionLimit.copy()
        self.q_max: NDArray[np.float64] = model.upperPositionLimit.copy()
        self.v_max: NDArray[np.float64] = model.velocityLimit.copy()
        self.tau_max: NDArray[np.float64] = model.effortLimit.copy()
        self.armature: NDArray[np.float64] = model.armature.copy()
        self.damping: NDArray[np.float64] = model.damping.copy()
        for arr in (self.q_min, self.q_max, self.v_max, self.tau_max, self.armature, self.damping):
            arr.flags.writeable = False
        self.ee_site_id: int = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_SITE, "ee")
        self.home: NDArray[np.float64] = np.clip(
            np.zeros(self.nq), self.q_min, self.q_max
        )  # start posture of the experiments; shipped robots set it in robot.json

    def with_home(self, home: Mapping[str, float] | Sequence[float]) -> RobotModel:
        """Set the start posture (by joint name or as a k-vector, rad) and return self."""
        if isinstance(home, Mapping):
            q = np.zeros(self.nq)
            for jn, v in home.items():
                q[self.joint_index(jn)] = as_number(v, f"home position of joint {jn!r}")
        elif isinstance(home, (str, bytes)) or not isinstance(home, Iterable):
            raise ArgumentTypeError(
                f"home must be a {{joint: value}} mapping or {self.nq} values, got {home!r}"
            )
        else:
            q = np.array([as_number(v, "home position") for v in home], dtype=float)
            if q.shape != (self.nq,):
                raise ModelError(f"home must have {self.nq} entries, got {q.shape}")
        outside = [
            f"{n} = {v:g} not in [{lo:g}, {hi:g}]"
            for n, v, lo, hi in zip(self.joint_names, q, self.q_min, self.q_max, strict=True)
            if not lo <= v <= hi
        ]
        if outside:
            raise ModelError(f"home posture is outside the joint limits: {'; '.join(outside)}")
        self.home = q
        return self

    # ------------------------------------------------------------------ names and indices
    def joint_index(self, joint: str | int) -> int:
        """Index (0-based, in q) of a joint given by name or index; raises with the valid names."""
        if isinstance(joint, (int, np.integer)) and not isinstance(joint, bool):
            if 0 <= int(joint) < self.nq:
                return int(joint)
            raise UnknownJointError(joint, [f"{i} ({n})" for i, n in enumerate(self.joint_names)])
        if isinstance(joint, str) and joint in self.joint_names:
            return self.joint_names.index(joint)
        raise UnknownJointError(joint, self.joint_names)

    def joint_indices(self, joints: Iterable[str | int]) -> tuple[int, ...]:
        """Indices of several joints (names or indices), in the order given.

        ``joints`` is a collection (list, tuple, ...) of names or indices; a bare string, a
        single index or None is refused rather than read as a sequence of characters.
        """
        valid = ", ".join(self.joint_names)
        if isinstance(joints, (str, bytes)):
            raise ArgumentTypeError(
                f"joints must be a list of joint names or indices, not the string {joints!r} "
                f"(for one joint write [{joints!r}]); valid joint names: {valid}"
            )
        if not isinstance(joints, Iterable):
            raise ArgumentTypeError(
                f"joints must be a list of joint names or indices, got {joints!r} "
                f"(for no joint write []); valid joint names: {valid}"
            )
        return tuple(self.joint_index(j) for j in joints)

    # ------------------------------------------------------------------ helpers
    def neutral(self) -> NDArray[np.float64]:
        """Mid-range configuration clipped to the limits (rad or m)."""
        lo = np.where(np.isfinite(self.q_min), self.q_min, -np.pi)
        hi = np.where(np.isfinite(self.q_max), self.q_max, np.pi)
        return 0.5 * (lo + hi)

    def random_configuration(
        self, rng: np.random.Generator, margin: float = 0.05
    ) -> NDArray[np.float64]:
        """Uniform random configuration inside the limits shrunk by ``margin`` on each side."""
        lo = np.where(np.isfinite(self.q_min), self.q_min, -np.pi) + margin
        hi = np.where(np.isfinite(self.q_max), self.q_max, np.pi) - margin
        return rng.uniform(lo, hi)

    def __repr__(self) -> str:
        return (
            f"RobotModel({self.name!r}, joints={list(self.joint_names)}, ee={self.end_effector!r})"
        )

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_urdf(
        cls,
        path: str | Path,
        end_effector: str,
        locked_joints: Mapping[str, float] | Sequence[str] | None = None,
        armature: Mapping[str, float] | float | None = None,
        damping: Mapping[str, float] | float | None = None,
        name: str | None = None,
        timestep: float = 0.001,
    ) -> RobotModel:
        """Load an arm from a URDF file.

        Args:
            path: URDF file, ``package://`` URI or ``erd:<path>`` (example-robot-data).
            end_effector: name of the frame whose origin is the task point.
            locked_joints: joints to fix, as names (locked at 0) or a name -> value mapping.
            armature: reflected rotor inertia per joint (kg m^2 or kg), scalar or by name.
            damping: viscous damping per joint (N m s/rad), scalar or by name; default: the
                URDF's ``<dynamics damping>``.
            name: robot name (default: file stem).
            timestep: MuJoCo physics step in seconds.
        """
        src = resolve_model_path(path)
        text = read_model_xml(src, "URDF")
        try:
            full = pin.buildModelFromUrdf(str(src))
        except (ValueError, RuntimeError) as e:
            raise ModelFileError(f"Pinocchio cannot read URDF {src}: {e}") from e
        locks = _lock_map(locked_joints)
        model = _reduce(full, locks, src)
        _set_joint_params(model, armature, damping)
        _check_torque_limits(model, src, "set <limit effort=...> of the joint in the URDF")
        mj_model = mujoco_from_urdf(src, text, model, locks, end_effector, timestep)
        return cls(name or src.stem, model, mj_model, end_effector, src)

    @classmethod
    def from_mjcf(
        cls,
        path: str | Path,
        end_effector: str,
        locked_joints: Mapping[str, float] | Sequence[str] | None = None,
        torque_limits: Mapping[str, float] | float | None = None,
        name: str | None = None,
        timestep: float = 0.001,
    ) -> RobotModel:
        """Load an arm from an MJCF file.

        Inertias, armature and damping are read by MuJoCo and copied into the Pinocchio model
        so that both agree exactly. ``end_effector`` is a Pinocchio frame (body or site name).
        Torque limits come from ``torque_limits`` or, where absent, from the joint's
        ``actuatorfrcrange`` or an existing actuator's control range times its gear.
        """
        src = resolve_model_path(path)
        read_model_xml(src, "MJCF")
        try:
            full = pin.buildModelFromMJCF(str(src))
        except (ValueError, RuntimeError) as e:
            raise ModelFileError(f"Pinocchio cannot read MJCF {src}: {e}") from e
        locks = _lock_map(locked_joints)
        model = _reduce(full, locks, src)
        try:
            spec = mujoco.MjSpec.from_file(str(src))
            mj_src = spec.compile()
        except ValueError as e:
            raise ModelFileError(f"MuJoCo cannot load MJCF {src}: {e}") from e
        arm = list(model.names[1:])
        if isinstance(torque_limits, Mapping):
            for jn in torque_limits:
                if jn not in arm:
                    raise UnknownJointError(jn, arm)
        for i, jn in enumerate(arm):
            jid = mujoco.mj_name2id(mj_src, mujoco.mjtObj.mjOBJ_JOINT, jn)
            if jid < 0:
                raise UnknownJointError(jn, mj_names(mj_src, mujoco.mjtObj.mjOBJ_JOINT))
            dof = mj_src.jnt_dofadr[jid]
            model.armature[i] = mj_src.dof_armature[dof]
            model.damping[i] = mj_src.dof_damping[dof]
            if mj_src.jnt_limited[jid]:
                model.lowerPositionLimit[i], model.upperPositionLimit[i] = mj_src.jnt_range[jid]
            tau = mjcf_torque_limit(mj_src, jid, jn, torque_limits)
            model.effortLimit[i] = tau
        # Inertias as MuJoCo compiled them (it may derive them from geoms).
        for i, jn in enumerate(arm):
            jid = mujoco.mj_name2id(mj_src, mujoco.mjtObj.mjOBJ_JOINT, jn)
            bid = mj_src.jnt_bodyid[jid]
            model.inertias[i + 1] = subtree_static_inertia(mj_src, bid, set(arm))
        _check_torque_limits(model, src, "pass torque_limits ('torque_limits' in robot.json)")
        for a in list(spec.actuators):
            spec.delete(a)
        mj_model = finish_mujoco_spec(spec, model, locks, end_effector, timestep, src)
        return cls(name or src.stem, model, mj_model, end_effector, src)


def available_robots() -> list[str]:
    """Names of the shipped robots (folders of ``ftc_opt/robots/`` with a ``robot.json``)."""
    if not ROBOTS_DIR.is_dir():
        return []
    return sorted(p.parent.name for p in ROBOTS_DIR.glob("*/robot.json"))


_CONFIG_TYPES: dict[str, tuple[type, ...]] = {
    "name": (str,),
    "urdf": (str,),
    "mjcf": (str,),
    "end_effector": (str,),
    "locked_joints": (dict, list, type(None)),
    "armature": (int, float, dict, type(None)),
    "damping": (int, float, dict, type(None)),
    "torque_limits": (int, float, dict, type(None)),
    "home": (dict, list),
    "description": (str,),
}
"""The keys of a ``robot.json`` and the JSON types each may hold (see ftc_opt/robots/README.md)."""

_URDF_ONLY = ("armature", "damping")
_MJCF_ONLY = ("torque_limits",)


def read_robot_config(path: str | Path) -> dict[str, Any]:
    """Read and check a ``robot.json``: valid JSON, an object with known keys of the right
    types, exactly one of ``urdf``/``mjcf``, an ``end_effector``, and no option of the other
    format. Raises :class:`RobotConfigError` naming the file, the key and the valid choices."""
    cfg_path = Path(path)
    try:
        text = cfg_path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise RobotConfigError(f"cannot read robot description {cfg_path}: {e}") from e
    try:
        cfg = json.loads(text)
    except json.JSONDecodeError as e:
        raise RobotConfigError(
            f"{cfg_path} is not valid JSON: {e.msg} at line {e.lineno}, column {e.colno}"
        ) from e
    if not isinstance(cfg, dict):
        raise RobotConfigError(
            f"{cfg_path} must hold a JSON object with keys {', '.join(_CONFIG_TYPES)}; "
            f"got a {type(cfg).__name__}"
        )
    for key, value in cfg.items():
        if key not in _CONFIG_TYPES:
            raise RobotConfigError(
                f"{cfg_path}: unknown key {key!r}; valid keys: {', '.join(_CONFIG_TYPES)}"
            )
        allowed = _CONFIG_TYPES[key]
        if not isinstance(value, allowed) or (isinstance(value, bool) and bool not in allowed):
            kinds = ", ".join("null" if t is type(None) else t.__name__ for t in allowed)
            raise RobotConfigError(f"{cfg_path}: {key!r} must be one of ({kinds}), got {value!r}")
    formats = [k for k in ("urdf", "mjcf") if k in cfg]
    if len(formats) != 1:
        raise RobotConfigError(
            f"{cfg_path} must name exactly one model file, 'urdf' or 'mjcf'; "
            f"got {formats or 'neither'}"
        )
    if "end_effector" not in cfg:
        raise RobotConfigError(
            f"{cfg_path} has no 'end_effector' (the name of the frame whose position is the "
            f"task); keys given: {', '.join(cfg) or 'none'}"
        )
    other = _MJCF_ONLY if formats == ["urdf"] else _URDF_ONLY
    for key in other:
        if key in cfg:
            raise RobotConfigError(
                f"{cfg_path}: {key!r} is not an option of a {formats[0]!r} robot; its options "
                f"are {', '.join(k for k in _CONFIG_TYPES if k not in other)}"
            )
    return cfg


def load_robot(name: str | Path, timestep: float = 0.001) -> RobotModel:
    """Load a shipped robot by name (see :func:`available_robots`) or a ``robot.json`` path.

    The model file named in ``robot.json`` is relative to the ``robot.json`` unless it is
    absolute, a ``package://`` URI or ``erd:<path>``. Errors raised while building the model
    carry a note naming the ``robot.json``.
    """
    if isinstance(name, Path) or (isinstance(name, str) and name.endswith(".json")):
        cfg_path = Path(name)
    elif isinstance(name, str) and name and "/" not in name and name not in (".", ".."):
        cfg_path = ROBOTS_DIR / name / "robot.json"
    else:
        raise UnknownRobotError(name, available_robots())
    if not cfg_path.is_file():
        raise UnknownRobotError(str(name), available_robots())
    cfg = read_robot_config(cfg_path)
    source = str(cfg.get("urdf") or cfg.get("mjcf"))
    if not source.startswith(("erd:", "package://", "/")):
        source = str(cfg_path.parent / source)
    end_effector = str(cfg["end_effector"])
    locked = cfg.get("locked_joints") or None
    robot_name = str(cfg.get("name", cfg_path.parent.name))
    try:
        if "urdf" in cfg:
            robot = RobotModel.from_urdf(
                source,
                end_effector,
                locked_joints=locked,
                armature=cfg.get("armature"),
                damping=cfg.get("damping"),
                name=robot_name,
                timestep=timestep,
            )
        else:
            robot = RobotModel.from_mjcf(
                source,
                end_effector,
                locked_joints=locked,
                torque_limits=cfg.get("torque_limits"),
                name=robot_name,
                timestep=timestep,
            )
        if "home" in cfg:
            robot.with_home(cfg["home"])
    except FtcError as e:
        e.add_note(f"while loading the robot described by {cfg_path}")
        raise
    return robot


# ---------------------------------------------------------------------- internals
def _lock_map(locked: Mapping[str, float] | Sequence[str] | None) -> dict[str, float]:
    """Joint -> lock value; joint names alone lock at 0."""
    if locked is None:
        return {}
    if isinstance(locked, Mapping):
        return {str(k): as_number(v, f"lock value of joint {k!r}") for k, v in locked.items()}
    if isinstance(locked, (str, bytes)) or not isinstance(locked, Iterable):
        raise ArgumentTypeError(
            f"locked_joints must be a list of joint names or a {{joint: value}} mapping, "
            f"got {locked!r}"
        )
    return {str(k): 0.0 for k in locked}


def _reduce(full: pin.Model, locks: dict[str, float], src: Path) -> pin.Model:
    """The model with ``locks`` fixed, checked to be a chain of supported one-DoF joints."""
    names = list(full.names[1:])
    ids = []
    q_ref = pin.neutral(full)
    for jn, val in locks.items():
        if jn not in names:
            raise UnknownJointError(jn, names)
        jid = full.getJointId(jn)
        if full.joints[jid].nq != 1:
            raise ModelError(f"cannot lock multi-DoF joint {jn!r}")
        iq = full.joints[jid].idx_q
        lo, hi = float(full.lowerPositionLimit[iq]), float(full.upperPositionLimit[iq])
        if not lo <= val <= hi:
            raise ModelError(
                f"lock value {val} of joint {jn!r} is outside its limits [{lo:g}, {hi:g}] in {src}"
            )
        q_ref[iq] = val
        ids.append(jid)
    model = pin.buildReducedModel(full, ids, q_ref) if ids else full.copy()
    for i in range(1, model.njoints):
        short = model.joints[i].shortname()
        if short not in _SUPPORTED_JOINTS:
            raise ModelError(
                f"joint {model.names[i]!r} is of type {short}; supported one-DoF types: "
                f"{', '.join(sorted(_SUPPORTED_JOINTS))} (lock it or change the model)"
            )
    if model.nq != model.nv:
        raise ModelError("only models with nq == nv are supported")
    if model.nq == 0:
        raise ModelError("the model has no joint left after locking")
    return model


def _per_joint(
    model: pin.Model, value: Mapping[str, float] | float | None, what: str
) -> NDArray[np.float64] | None:
    if value is None:
        return None
    names = list(model.names[1:])
    if isinstance(value, Mapping):
        out = np.zeros(model.nq)
        for jn, v in value.items():
            if jn not in names:
                raise UnknownJointError(jn, names)
            out[names.index(jn)] = as_number(v, f"{what} of joint {jn!r}")
        missing = [n for n in names if n not in value]
        if missing:
            raise ModelError(f"{what} is missing joints {missing}")
        return out
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ModelError(
            f"{what} must be a number (all joints) or a {{joint: value}} mapping over "
            f"{', '.join(names)}; got {value!r}"
        )
    return np.full(model.nq, float(value))


def _set_joint_params(
    model: pin.Model,
    armature: Mapping[str, float] | float | None,
    damping: Mapping[str, float] | float | None,
) -> None:
    arm = _per_joint(model, armature, "armature")
    if arm is not None:
        model.armature[:] = arm
    damp = _per_joint(model, damping, "damping")
    if damp is not None:
        model.damping[:] = damp
    names = list(model.names[1:])
    for what, values in (("armature", model.armature), ("damping", model.damping)):
        bad = {n: float(v) for n, v in zip(names, values, strict=True) if not 0.0 <= v < np.inf}
        if bad:
            raise ModelError(f"{what} must be finite and non-negative on every joint; got {bad}")


def _check_torque_limits(model: pin.Model, src: Path, fix: str) -> None:
    """Every arm joint needs a positive finite torque limit (it bounds the motor's control)."""
    bad = {
        n: float(t)
        for n, t in zip(model.names[1:], model.effortLimit, strict=True)
        if not 0.0 < t < np.inf
    }
    if bad:
        raise ModelError(
            f"torque limits must be positive and finite; {src} gives {bad} (N m or N): {fix}"
        )
