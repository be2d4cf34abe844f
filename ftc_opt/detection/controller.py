"""A controller that finds out by itself which joints have failed.

:class:`ObservedController` wraps any :class:`~ftc_opt.control.base.Controller`: every tick it runs
the momentum observer (:class:`~.observer.MomentumObserver`) on the measured state and the
command of the previous tick, lets the :class:`~.isolation.FaultIsolator` decide the actuation,
and calls the wrapped controller with that estimate instead of the oracle's ``actuation`` (which
it ignores). The isolator's probe torque is added on the joints it believes failed, and the
command is clipped to ±τ_max (what the actuators receive), which is the torque the observer is
given at the next tick. The joints the wrapped controller anticipates (its GFS) are its own, as
with the oracle. ``sensor``: the :class:`~.sensing.SensorModel` of the encoders the state comes
from, whose velocity lag the observer then matches (None: exact velocities).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..control.base import Controller
from ..model.selection import JointSelection
from ..model.state import RobotState
from ..trajectories import TaskReference
from .isolation import FaultIsolator, IsolationSettings
from .observer import MomentumObserver
from .sensing import SensorModel


class ObservedController(Controller):
    """``inner`` driven by the estimated actuation (module docstring)."""

    def __init__(
        self,
        inner: Controller,
        settings: IsolationSettings | None = None,
        control_rate: float = 500.0,
        sensor: SensorModel | None = None,
    ) -> None:
        super().__init__(inner.robot, inner.gains)
        self.inner = inner
        self.name = inner.name
        self.anticipated = inner.anticipated
        dt = 1.0 / float(control_rate)
        self.settings = settings or IsolationSettings()
        alpha, diff = (0.0, False) if sensor is None else (sensor.velocity_alpha, True)
        self.observer = MomentumObserver(inner.robot, self.settings.observer_gain, dt, alpha, diff)
        self.isolator = FaultIsolator(inner.robot, self.settings, dt, alpha, diff)
        self._tau_prev = np.zeros(self.k)
        self._tau_max = inner.robot.tau_max

    def set_trajectory(self, trajectory: Any) -> None:
        """Hand the reference to a predictive wrapped controller (see ``give_preview``)."""
        setter = getattr(self.inner, "set_trajectory", None)
        if callable(setter):
            setter(trajectory)

    def reset(self, q0: NDArray[np.float64]) -> None:
        super().reset(q0)
        self.inner.reset(q0)
        self.observer.reset()
        self.isolator.reset()
        self._tau_prev[:] = 0.0

    def decision_records(self) -> list[dict[str, object]]:
        """Every decision of the isolator so far, as JSON records with joint names."""
        names = tuple(self.robot.joint_names)
        return [d.to_dict(names) for d in self.isolator.decisions]

    @property
    def estimated(self) -> JointSelection:
        """The actuation the wrapped controller was given at the last tick."""
        return self.isolator.actuation

    def compute(
        self, st: RobotState, ref: TaskReference, actuation: JointSelection, t: float
    ) -> NDArray[np.float64]:
        obs = self.observer
        obs.update(st.q, st.qd, st.A, st.g, self._tau_prev)
        est = self.isolator.update(t, st.q, st.qd, obs.r, obs.tau_filtered, self._tau_prev)
        tau = self.inner.compute(st, ref, est, t)
        self.xdd_star[:] = self.inner.xdd_star
        np.add(tau, self.isolator.probe(t), out=self.tau)
        np.clip(self.tau, -self._tau_max, self._tau_max, out=self.tau)
        self._tau_prev[:] = self.tau
        return self.tau
