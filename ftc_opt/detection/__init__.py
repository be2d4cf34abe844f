"""Failure detection and isolation: controllers that are not told which joint failed.

=======================================  ===================================================
:mod:`~ftc_opt.detection.sensing`        :class:`EncoderSensor`, :class:`SensorModel`: quantised
                                         encoders and a filtered-difference velocity
:mod:`~ftc_opt.detection.observer`       :class:`MomentumObserver`: the generalized-momentum
                                         residual r ≈ unexplained joint torque
:mod:`~ftc_opt.detection.isolation`      :class:`FaultIsolator`: per joint healthy / free /
                                         locked / degraded (with scale), recovery by probing
:mod:`~ftc_opt.detection.modes`          :class:`JointMode`, :class:`Decision`: what the
                                         isolator announces, and the actuation it hands on
:mod:`~ftc_opt.detection.evidence`       the held torque and the stillness a joint's recorded
                                         ticks show (the isolator's locked test)
:mod:`~ftc_opt.detection.fit`            the delivered torque fraction ŝ, least squares
                                         through the residual's filter chain
:mod:`~ftc_opt.detection.probing`        :class:`ActiveProbe`: torque demands on healthy
                                         joints the commands leave unexcited
:mod:`~ftc_opt.detection.controller`     :class:`ObservedController`: any controller driven by
                                         the estimated actuation instead of the oracle's
=======================================  ===================================================
"""

from .controller import ObservedController
from .isolation import TORQUE_SENSOR_ISOLATION, FaultIsolator, IsolationSettings
from .modes import Decision, JointMode
from .observer import MomentumObserver
from .probing import ActiveProbe
from .sensing import ENCODER_19_BIT, TORQUE_SENSOR_NOISE, EncoderSensor, SensorModel

__all__ = [
    "ENCODER_19_BIT",
    "TORQUE_SENSOR_ISOLATION",
    "TORQUE_SENSOR_NOISE",
    "ActiveProbe",
    "Decision",
    "EncoderSensor",
    "FaultIsolator",
    "IsolationSettings",
    "JointMode",
    "MomentumObserver",
    "ObservedController",
    "SensorModel",
]
