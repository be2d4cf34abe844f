"""What the isolator announces: a joint's mode, the record of each change, and what the
controllers and the recovery probe make of the announced modes."""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..model.robot import RobotModel
from ..model.selection import JointSelection

Array = NDArray[np.float64]


class JointMode(enum.Enum):
    """What the isolator believes of one joint's actuator."""

    HEALTHY = "healthy"
    PENDING = "pending"  # detected, announced free-swinging, mode not yet resolved
    FREE = "free"
    LOCKED = "locked"
    DEGRADED = "degraded"


ACTUATOR_FAILED = (JointMode.FREE, JointMode.LOCKED, JointMode.DEGRADED)
"""The modes in which the actuator is announced not to deliver its whole command."""


@dataclass(frozen=True)
class Decision:
    """One change of a joint's announced mode at time ``t`` (s); ``scale`` for degraded."""

    t: float
    joint: int
    mode: JointMode
    scale: float = 1.0

    def to_dict(self, joint_names: tuple[str, ...] | None = None) -> dict[str, object]:
        """JSON record; the joint by name when ``joint_names`` is given, else by index."""
        joint: object = self.joint if joint_names is None else joint_names[self.joint]
        return {"t": self.t, "joint": joint, "mode": self.mode.value, "scale": self.scale}


def announced(
    robot: RobotModel, modes: list[JointMode], scale: Array, last: JointSelection
) -> JointSelection:
    """The actuation the controllers are handed: pending, free and locked joints failed (locked
    ones also as locked), degraded ones at their announced ``scale``; ``last`` if that would be
    every joint (never announce an arm with nothing left to act)."""
    failed = [
        j for j, m in enumerate(modes) if m in (JointMode.PENDING, JointMode.FREE, JointMode.LOCKED)
    ]
    if len(failed) >= robot.nq:
        return last
    locked = [j for j, m in enumerate(modes) if m is JointMode.LOCKED]
    s = scale.copy()
    s[failed] = 0.0
    names = tuple(robot.joint_names[j] for j in failed)
    return JointSelection(robot.nq, tuple(failed), names, tuple(locked), tuple(s))


def probe_torque(
    modes: list[JointMode], amplitude: Array, period: float, t: float, out: Array
) -> Array:
    """The probe at time t (s), written into ``out``: a square wave of ``amplitude`` (N m) and
    ``period`` (s; 0: none) on the joints announced free, locked or pending, zero elsewhere."""
    out[:] = 0.0
    if period > 0.0:
        sign = 1.0 if (t % period) < 0.5 * period else -1.0
        for j, m in enumerate(modes):
            if m in (JointMode.FREE, JointMode.LOCKED, JointMode.PENDING):
                out[j] = sign * amplitude[j]
    return out
