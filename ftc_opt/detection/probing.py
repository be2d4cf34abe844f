"""Active fault probing: torque demands that make a silent failure visible to the observer.

A failed actuator shows in the momentum residual only as the torque it does not deliver,
(s − 1) τ_j for a command τ_j (s its scale, 0 when it swings free). A joint whose command stays
below the detection threshold θ_j, a wrist or a joint about a vertical axis that carries no
gravity, can therefore be free-swinging for seconds without being detected, until the controller
asks it for torque, which is often when the arm needs it most.

While every joint is announced healthy, :class:`ActiveProbe` asks one joint at a time, for one
period T (``active_probe_period``), for a torque of magnitude

    p_j = a θ⁰_j / (1 − c_r),   θ⁰_j = θ₀ + c_τ τ_max,j,

(a = ``active_probe``; θ₀, c_τ and c_r the threshold's floor, its part per τ_max and its part
relative to the command, :class:`~.isolation.IsolationSettings`), so that a = 1 is the command
at which a free joint at rest would just reach its threshold. The demand has the sign of the
joint's last command for the first half of the period and the opposite one for the second (the
null-space motion it causes comes back). The next joint probed is the next one, in joint order,
whose last command is below p_j in magnitude (a joint asked for more torque than that is
excited already) and whose demand the null space meets with an acceleration of at most
``active_probe_acceleration`` (rad/s²): the least-norm null-space acceleration that changes Γ_j
by p_j is p_j / ‖N A e_j‖, N = I − J⁺J the projector on the hand task's null space (A the
inertia). A joint of little inertia, or whose torque the hand task nearly fixes, would need
tens of rad/s² for a torque at the threshold, and is not probed. The controller meets the
demand in the hand task's null space
(:meth:`~ftc_opt.control.hqp.HierarchicalQP.set_torque_demand`), so a healthy arm keeps its
hand; a failed actuator does not deliver it, and the isolator detects and isolates the failure
from it as from any other command. The probe stops as soon as a joint is detected. When no
joint qualifies, the joints are looked at again a period later (the authority costs a
pseudo-inverse).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..errors import DetectionConfigError
from ..model.robot import RobotModel
from ..model.state import RobotState
from .isolation import IsolationSettings

Array = NDArray[np.float64]


class ActiveProbe:
    """The round-robin torque demands of the module docstring, at control period ``dt`` (s)."""

    def __init__(self, robot: RobotModel, settings: IsolationSettings, dt: float) -> None:
        a = settings.active_probe
        if not a > 0.0:
            raise DetectionConfigError(f"active_probe must be > 0 to probe, got {a!r}")
        if not settings.threshold_relative < 1.0:
            raise DetectionConfigError(
                "active probing needs threshold_relative < 1 (else no command reaches the "
                f"threshold), got {settings.threshold_relative!r}"
            )
        if not settings.active_probe_acceleration > 0.0:
            raise DetectionConfigError(
                "active_probe_acceleration must be > 0 rad/s² (no joint is probed otherwise), "
                f"got {settings.active_probe_acceleration!r}"
            )
        ticks = round(settings.active_probe_period / dt)
        if ticks < 2:
            raise DetectionConfigError(
                f"active_probe_period must span at least 2 control periods of {dt} s, got "
                f"{settings.active_probe_period!r}"
            )
        rest = settings.threshold_floor + settings.threshold_per_tau_max * robot.tau_max
        self.amplitude: Array = a * rest / (1.0 - settings.threshold_relative)
        """p_j, N m (module docstring)."""
        self.ticks = int(ticks)
        """Ticks of one joint's probe (its period)."""
        self.max_acceleration = float(settings.active_probe_acceleration)
        """The largest least-norm null-space acceleration a probe may need, rad/s²."""
        self.k = robot.nq
        self._joint = -1  # the joint probed last
        self._left = 0  # ticks left of its probe
        self._idle = 0  # ticks left before the joints are looked at again, when none qualified
        self._sign = 1.0

    def reset(self) -> None:
        """Forget the probes of an earlier episode (the next probes joint 0 first)."""
        self._joint = -1
        self._left = 0
        self._idle = 0

    def authority(self, st: RobotState) -> Array:
        """‖N A e_j‖ per joint j (kg m²): the change of Γ_j per rad/s² of least-norm null-space
        acceleration at this state (module docstring)."""
        J = st.J
        N = np.eye(self.k) - np.linalg.pinv(J) @ J
        return np.asarray(np.linalg.norm(N @ st.A, axis=0), dtype=np.float64)

    def demand(
        self, all_healthy: bool, tau_prev: Array, st: RobotState
    ) -> tuple[int, float] | None:
        """This tick's demand (joint, torque in N m), or None, given whether every joint is
        announced healthy, the last command ``tau_prev`` (N m) and the state."""
        if not all_healthy:
            self._left = 0
            return None
        if self._left == 0:
            if self._idle > 0:
                self._idle -= 1
                return None
            cheap = self.amplitude <= self.max_acceleration * self.authority(st)
            for step in range(1, self.k + 1):
                j = (self._joint + step) % self.k
                if cheap[j] and abs(tau_prev[j]) < self.amplitude[j]:
                    break
            else:  # every joint is excited already, or too dear: look again a period later
                self._idle = self.ticks - 1
                return None
            self._joint, self._left = j, self.ticks
            self._sign = 1.0 if tau_prev[j] >= 0.0 else -1.0
        sign = self._sign if 2 * self._left > self.ticks else -self._sign
        self._left -= 1
        return self._joint, sign * float(self.amplitude[self._joint])
