"""Friction of the back-driven actuator at a failed joint (the plant only).

A torque-controlled joint whose actuator loses power is still connected to its gearbox and
motor: the link back-drives them, and the gear's friction acts at the joint. A
:class:`JointFriction` is that friction, added to the plant's joint while a free-swinging
failure (:class:`~ftc_opt.sim.schedule.FailureEvent` with ``mode="free"``) holds, and removed
when it recovers: viscous damping ``damping`` (N m s/rad, MuJoCo ``dof_damping``) and Coulomb
friction ``frictionloss`` (N m, MuJoCo ``dof_frictionloss``, a friction-loss constraint that
sticks while the other torques stay below it). Only the simulator applies it; controllers keep
their nominal model, which has neither.

:func:`backdrive_friction` scales a published back-driving torque to a robot's joint: the
Coulomb part is ``level`` × :data:`BACKDRIVE_TORQUE_FRACTION` × the joint's torque limit,
the fraction being Harmonic Drive's CSF-17-100 gear unit (back-driving torque 3.3 N m,
momentary peak torque 108 N m, so 3.1 %; ratio 100, the ratio class of arm joints). The
sources and their limits are in ``ftc_opt/robots/README.md`` ("Friction of a failed joint").
``level`` 0 is a failure emulated by commanding zero torque through a joint-torque loop (the
paper's experiments, friction compensated), 1 the gear unit's catalogue back-driving torque.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from ..errors import SimulationError
from ..model.robot import RobotModel

__all__ = [
    "BACKDRIVE_TORQUE_FRACTION",
    "FrictionSwitch",
    "JointFriction",
    "backdrive_friction",
]

BACKDRIVE_TORQUE_FRACTION = 3.3 / 108.0
"""Back-driving torque over momentary peak torque of a Harmonic Drive CSF-17-100 gear unit
(3.3 N m / 108 N m, product page of Harmonic Drive LLC); see ``ftc_opt/robots/README.md``."""


def _non_negative(value: object, name: str, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise SimulationError(f"{name} must be a number ({unit}), got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v >= 0.0):
        raise SimulationError(f"{name} must be finite and ≥ 0 ({unit}), got {v}")
    return v


@dataclass(frozen=True)
class JointFriction:
    """Friction added to a failed joint of the plant: viscous ``damping`` (N m s/rad) and
    Coulomb ``frictionloss`` (N m), both finite and ≥ 0 (:class:`SimulationError` otherwise)."""

    damping: float = 0.0
    frictionloss: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "damping", _non_negative(self.damping, "damping", "N m s/rad"))
        object.__setattr__(
            self, "frictionloss", _non_negative(self.frictionloss, "frictionloss", "N m")
        )

    @property
    def zero(self) -> bool:
        """True when it adds nothing."""
        return self.damping == 0.0 and self.frictionloss == 0.0

    def to_dict(self) -> dict[str, float]:
        return {"damping": self.damping, "frictionloss": self.frictionloss}


def backdrive_friction(
    robot: RobotModel, joint: str | int, level: float = 1.0, damping: float = 0.0
) -> JointFriction:
    """The back-driven actuator's friction at ``joint`` (see the module docstring).

    Coulomb friction ``level`` × :data:`BACKDRIVE_TORQUE_FRACTION` × τ_max of the joint (N m);
    viscous ``damping`` (N m s/rad) as given. ``level`` must be finite and ≥ 0; an unknown
    joint raises :class:`~ftc_opt.errors.UnknownJointError`.
    """
    j = robot.joint_index(joint)
    lv = _non_negative(level, "level", "fraction of the catalogue back-driving torque")
    return JointFriction(damping, lv * BACKDRIVE_TORQUE_FRACTION * float(robot.tau_max[j]))


class FrictionSwitch:
    """Writes the failed joints' extra friction into a private MuJoCo model.

    ``model`` is the plant's own copy; its joint damping and friction loss at construction are
    the healthy plant's, restored wherever :meth:`set` is given zero extra friction.
    """

    def __init__(self, model: mujoco.MjModel, k: int) -> None:
        self._m = model
        self._k = k
        self.damping0: NDArray[np.float64] = np.array(model.dof_damping[:k], dtype=float)
        self.frictionloss0: NDArray[np.float64] = np.array(model.dof_frictionloss[:k], dtype=float)

    def set(self, damping: NDArray[np.float64], frictionloss: NDArray[np.float64]) -> None:
        """Plant damping ← healthy + ``damping``, friction loss ← healthy + ``frictionloss``."""
        k = self._k
        self._m.dof_damping[:k] = self.damping0 + damping
        self._m.dof_frictionloss[:k] = self.frictionloss0 + frictionloss
