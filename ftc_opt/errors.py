"""Exception hierarchy of ftc_opt.

Every error the library raises on purpose derives from :class:`FtcError`, so a control loop
can catch one type. Messages name the offending input and, for names, list the valid choices.
"""

from __future__ import annotations

from collections.abc import Iterable


class FtcError(Exception):
    """Root of every exception raised by ftc_opt."""


class UnknownNameError(FtcError, KeyError):
    """A frame, joint, robot, method or solver name that does not exist."""

    def __init__(self, kind: str, name: object, valid: Iterable[str]) -> None:
        self.kind = kind
        self.name = name
        self.valid = sorted(str(v) for v in valid)
        super().__init__(f"unknown {kind} {name!r}; valid {kind} names: {', '.join(self.valid)}")

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return str(self.args[0])


class UnknownFrameError(UnknownNameError):
    """An end-effector or task frame name not in the model."""

    def __init__(self, name: object, valid: Iterable[str]) -> None:
        super().__init__("frame", name, valid)


class UnknownJointError(UnknownNameError):
    """A joint name (or index) not in the model."""

    def __init__(self, name: object, valid: Iterable[str]) -> None:
        super().__init__("joint", name, valid)


class UnknownRobotError(UnknownNameError):
    """A robot name that is neither shipped nor a path to a model file."""

    def __init__(self, name: object, valid: Iterable[str]) -> None:
        super().__init__("robot", name, valid)


class ShapeError(FtcError, ValueError):
    """An array argument of the wrong shape."""


class NonFiniteError(FtcError, ValueError):
    """A state, reference or command containing NaN or infinity."""


class SelectionError(FtcError, ValueError):
    """An actuation or anticipation selection that is empty, repeated or leaves no joint."""


class ModelError(FtcError, ValueError):
    """A robot description ftc_opt cannot represent (e.g. a multi-DoF or unbounded joint)."""


class CompilationError(FtcError, RuntimeError):
    """Generated C code failed to compile; the caller may fall back to CasADi's VM."""


class SimulationError(FtcError, ValueError):
    """Invalid episode settings: schedule times, physics or control rates, durations."""


class RenderError(FtcError, RuntimeError):
    """No headless OpenGL context (EGL) could be created, or the video encoder is missing."""


class HqpConfigError(FtcError, ValueError):
    """Settings a hierarchical QP controller cannot build (the message names the valid ones)."""


class MpcConfigError(FtcError, ValueError):
    """Invalid MPC settings: horizon, step, weights, solver options, reference timing."""


class ModelFileError(ModelError):
    """A model file ftc_opt cannot read: missing, a folder, empty, not well-formed XML, of the
    other format (URDF given as MJCF or the reverse), or rejected by Pinocchio or MuJoCo."""


class RobotConfigError(ModelError):
    """A ``robot.json`` that is not valid JSON, lacks a required key, has an unknown key, or
    holds a value of the wrong type."""


class ArgumentTypeError(FtcError, TypeError):
    """An argument of the wrong kind, e.g. a bare string or None where a list of joint names is
    expected."""


class DetectionConfigError(FtcError, ValueError):
    """An invalid sensor, observer or fault-isolation setting."""
