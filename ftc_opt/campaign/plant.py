"""The plant a campaign episode simulates, and what the controller's sensors report.

:func:`build_plant` applies a :class:`~.distribution.PlantSpec` to a copy of the robot's MuJoCo
model: per body, mass m ← s_m m, principal inertia I ← s_I ⊙ I (per axis), centre of mass
c ← c + δc (body frame); per joint, viscous damping d ← d + Δd (N m s/rad) and Coulomb friction
(MuJoCo ``frictionloss``, N m). The controller's Pinocchio model is not touched.

:class:`JointSensor` reports q̃ = Q_q(q + n_q), q̇̃ = Q_q̇(q̇ + n_q̇), with Gaussian noise n of
standard deviation σ and rounding Q_δ(x) = δ round(x / δ) to the quantum δ (no rounding when
δ = 0), from a generator seeded by the scenario, so the noise sequence is reproducible.

:func:`plant_robot` is the other way round: a new :class:`~ftc_opt.model.robot.RobotModel` whose
Pinocchio model has the plant's inertias and joint damping, for analyses that must model the
plant itself (the physical limit of a failure, ``experiments/physical_limit.py``), never for the
controllers.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np
from numpy.typing import NDArray

from ..detection.sensing import noisy_quantised
from ..model.mujoco_build import mj_names, subtree_static_inertia
from ..model.robot import RobotModel
from .distribution import CampaignError, PlantSpec, SensorSpec


def build_plant(robot: RobotModel, spec: PlantSpec) -> mujoco.MjModel:
    """A new MjModel: ``robot.mj_model`` with the model error of ``spec`` applied."""
    m = copy.copy(robot.mj_model)
    for b, name in enumerate(spec.bodies):
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        if bid < 0:
            raise CampaignError(f"plant body {name!r} is not in {robot.name}'s MuJoCo model")
        m.body_mass[bid] *= spec.mass_scale[b]
        m.body_inertia[bid] *= np.asarray(spec.inertia_scale[b])
        m.body_ipos[bid] += np.asarray(spec.com_offset[b])
    k = robot.nq
    if spec.extra_damping:
        if len(spec.extra_damping) != k:
            raise CampaignError(f"extra_damping needs {k} values, got {len(spec.extra_damping)}")
        m.dof_damping[:k] += np.asarray(spec.extra_damping)
    if spec.frictionloss:
        if len(spec.frictionloss) != k:
            raise CampaignError(f"frictionloss needs {k} values, got {len(spec.frictionloss)}")
        m.dof_frictionloss[:k] = np.asarray(spec.frictionloss)
    return m


_SAME_BODY = int(mujoco.mjtSameFrame.mjSAMEFRAME_BODY)
_SAME_BODY_ROTATION = int(mujoco.mjtSameFrame.mjSAMEFRAME_BODYROT)


def plant_robot(robot: RobotModel, plant: mujoco.MjModel) -> RobotModel:
    """``robot`` with the inertias and joint damping of ``plant`` (a :func:`build_plant` model):
    each joint's spatial inertia is that of its MuJoCo body and every body welded to it, as the
    plant holds them, so the rigid-body dynamics of the result are the plant's (the same mass
    matrix and bias forces). Limits, armature, start posture and the MuJoCo model's structure
    are the robot's; the result's ``mj_model`` is ``plant``.

    The inertias are those MuJoCo simulates: a body that MuJoCo compiled with its inertial frame
    on its body frame (``body_sameframe``: the Panda's fingers) keeps it there, whatever its
    ``body_ipos`` says afterwards, so a centre-of-mass offset :func:`build_plant` gave it has no
    effect, in the plant or here.

    Raises:
        CampaignError: ``plant`` lacks one of the arm's joints or has other degrees of freedom.
    """
    if plant.nv != robot.mj_model.nv:
        raise CampaignError(
            f"plant has {plant.nv} degrees of freedom, {robot.name}'s MuJoCo model "
            f"{robot.mj_model.nv}"
        )
    model = robot.model.copy()
    arm = set(robot.joint_names)
    simulated = copy.copy(plant)
    for b, same in enumerate(simulated.body_sameframe):
        if same in (_SAME_BODY, _SAME_BODY_ROTATION):
            simulated.body_iquat[b] = (1.0, 0.0, 0.0, 0.0)
        if same == _SAME_BODY:
            simulated.body_ipos[b] = 0.0
    for i, name in enumerate(robot.joint_names):
        jid = mujoco.mj_name2id(plant, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            raise CampaignError(
                f"joint {name!r} of {robot.name} is not in the plant, whose joints are "
                f"{mj_names(plant, mujoco.mjtObj.mjOBJ_JOINT)}"
            )
        model.inertias[i + 1] = subtree_static_inertia(simulated, int(plant.jnt_bodyid[jid]), arm)
        model.damping[i] = plant.dof_damping[plant.jnt_dofadr[jid]]
    out = RobotModel(robot.name, model, plant, robot.end_effector, robot.source)
    out.home = robot.home.copy()
    return out


class JointSensor:
    """Noisy, quantised joint position and velocity (see the module docstring)."""

    def __init__(self, spec: SensorSpec) -> None:
        self.spec = spec
        self._rng = np.random.default_rng(spec.seed)

    def reset(self) -> None:
        self._rng = np.random.default_rng(self.spec.seed)

    def measure(
        self,
        q: NDArray[np.float64],
        qd: NDArray[np.float64],
        q_out: NDArray[np.float64],
        qd_out: NDArray[np.float64],
    ) -> None:
        s = self.spec
        noisy_quantised(q, self._rng, s.q_noise, s.q_quantum, q_out)
        noisy_quantised(qd, self._rng, s.qd_noise, s.qd_quantum, qd_out)
