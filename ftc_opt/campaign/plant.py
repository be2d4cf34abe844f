"""The plant a campaign episode simulates, and what the controller's sensors report.

:func:`build_plant` applies a :class:`~.distribution.PlantSpec` to a copy of the robot's MuJoCo
model: per body, mass m ← s_m m, principal inertia I ← s_I ⊙ I (per axis), centre of mass
c ← c + δc (body frame); per joint, viscous damping d ← d + Δd (N m s/rad) and Coulomb friction
(MuJoCo ``frictionloss``, N m). The controller's Pinocchio model is not touched.

:class:`JointSensor` reports q̃ = Q_q(q + n_q), q̇̃ = Q_q̇(q̇ + n_q̇), with Gaussian noise n of
standard deviation σ and rounding Q_δ(x) = δ round(x / δ) to the quantum δ (no rounding when
δ = 0), from a generator seeded by the scenario, so the noise sequence is reproducible.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np
from numpy.typing import NDArray

from ..detection.sensing import noisy_quantised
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
