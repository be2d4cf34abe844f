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

With ``active_probe`` > 0 in the settings, a wrapped controller that takes torque demands
(``takes_torque_demand``: :class:`~ftc_opt.control.hqp.HierarchicalQP`, the MPC in mode
``"hqp"``) is asked for the :class:`~.probing.ActiveProbe`'s torques while every joint is
announced healthy; other controllers are not probed (:attr:`ObservedController.probing` is
None).

When that model has joint torque sensors, no observer runs: the isolator reads the mismatch
m = τ̃ − τ between the state's measured torque (``RobotState.tau_measured``, which the episode
runner fills from the sensor) and the previous command, with the settings
:data:`~.isolation.TORQUE_SENSOR_ISOLATION` unless others are given.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..control.base import Controller
from ..errors import DetectionConfigError
from ..model.selection import JointSelection
from ..model.state import RobotState
from ..trajectories import TaskReference
from .isolation import TORQUE_SENSOR_ISOLATION, FaultIsolator, IsolationSettings
from .observer import MomentumObserver
from .probing import ActiveProbe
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
        self.torque_sensing = sensor is not None and sensor.torque_sensors
        """Whether the isolator reads the torque sensors' mismatch instead of the observer."""
        self.observer: MomentumObserver | None = None
        if self.torque_sensing:
            self.settings = settings or TORQUE_SENSOR_ISOLATION
            self.isolator = FaultIsolator(inner.robot, self.settings, dt, torque_sensing=True)
        else:
            self.settings = settings or IsolationSettings()
            alpha, diff = (0.0, False) if sensor is None else (sensor.velocity_alpha, True)
            gain = self.settings.observer_gain
            self.observer = MomentumObserver(inner.robot, gain, dt, alpha, diff)
            self.isolator = FaultIsolator(inner.robot, self.settings, dt, alpha, diff)
        self._tau_prev = np.zeros(self.k)
        self._mismatch = np.zeros(self.k)
        self._tau_max = inner.robot.tau_max
        self._set_demand = getattr(inner, "set_torque_demand", None)
        self.probing: ActiveProbe | None = None
        """The active probe (None: off, or a wrapped controller without torque demands)."""
        if inner.takes_torque_demand and not callable(self._set_demand):
            raise DetectionConfigError(
                f"{type(inner).__name__} says it takes torque demands but has no "
                "set_torque_demand(joint, torque)"
            )
        if self.settings.active_probe > 0.0 and inner.takes_torque_demand:
            self.probing = ActiveProbe(inner.robot, self.settings, dt)

    def set_trajectory(self, trajectory: Any) -> None:
        """Hand the reference to a predictive wrapped controller (see ``give_preview``)."""
        setter = getattr(self.inner, "set_trajectory", None)
        if callable(setter):
            setter(trajectory)

    def reset(self, q0: NDArray[np.float64]) -> None:
        super().reset(q0)
        self.inner.reset(q0)
        if self.observer is not None:
            self.observer.reset()
        self.isolator.reset()
        self._tau_prev[:] = 0.0
        if self.probing is not None:
            self.probing.reset()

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
        if obs is not None:
            obs.update(st.q, st.qd, st.A, st.g, self._tau_prev)
            est = self.isolator.update(t, st.q, st.qd, obs.r, obs.tau_filtered, self._tau_prev)
            for joint, value in self.isolator.restarts:
                obs.restart(joint, value)
            self.isolator.restarts.clear()
        else:
            if st.tau_measured is None:
                raise DetectionConfigError(
                    "the sensor model has joint torque sensors but the state carries no "
                    "measured torque (RobotState.tau_measured is None): give run_episode a "
                    "sensor that measures torque"
                )
            np.subtract(st.tau_measured, self._tau_prev, out=self._mismatch)
            m = self._mismatch
            est = self.isolator.update(t, st.q, st.qd, m, self._tau_prev, self._tau_prev)
        if self.probing is not None:
            demand = self.probing.demand(self.isolator.all_healthy, self._tau_prev, st)
            assert callable(self._set_demand)
            self._set_demand(*(demand or (None,)))
        tau = self.inner.compute(st, ref, est, t)
        self.xdd_star[:] = self.inner.xdd_star
        np.add(tau, self.isolator.probe(t), out=self.tau)
        np.clip(self.tau, -self._tau_max, self._tau_max, out=self.tau)
        self._tau_prev[:] = self.tau
        return self.tau
