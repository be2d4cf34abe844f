"""Failure schedules: which joints have no torque, are braked or degraded, and when.

A :class:`FailureEvent` is one failure of a set of joints from ``t_fail`` until ``t_recover``
(s; None: never), in one of three modes:

* ``mode="free"``: the joint swings free: the simulator applies zero torque there whatever the
  controller commands; at recovery torque is applied again.
* ``mode="locked"``: the joint is braked: zero torque and its velocity held at exactly zero
  (:mod:`ftc_opt.sim.brakes`).
* ``mode="degraded"``: the actuator delivers only a fraction ``scale`` ∈ [0, 1) of the torque it
  is commanded (after the ±τ_max clip), e.g. a partially demagnetised motor or a lost phase.

A free-swinging event may carry ``friction`` (:class:`~ftc_opt.sim.friction.JointFriction`):
the back-driven actuator's viscous and Coulomb friction, added to the plant's joint while the
event holds and removed at recovery (the simulator only; the default None is frictionless).

A :class:`FailureSchedule` merges the events of one robot into constant segments. Each segment's
``failed`` selection is what an oracle tells the controller: the failed joints, which of them are
locked, and the torque scale of the degraded ones (a joint degraded to a scale of 0 is announced
as failed, free-swinging).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..errors import SelectionError, SimulationError, UnknownNameError
from ..model.robot import RobotModel
from ..model.selection import JointSelection
from ._checks import finite
from .friction import JointFriction

__all__ = ["FAILURE_MODES", "TIME_EPS", "FailureEvent", "FailureSchedule", "Segment"]

FAILURE_MODES: tuple[str, ...] = ("free", "locked", "degraded")
"""Valid ``FailureEvent.mode`` values."""

TIME_EPS = 1e-9
"""Times closer than this (s) to a failure or recovery time count as at it."""


@dataclass(frozen=True)
class FailureEvent:
    """One failure of a set of joints, from ``t_fail`` until ``t_recover`` (s; None: never).

    ``joints`` are names or indices (one, or a sequence), resolved against the robot by
    :class:`FailureSchedule`. ``mode`` is ``"free"`` (free-swinging), ``"locked"`` (braked) or
    ``"degraded"`` (only the fraction ``scale`` ∈ [0, 1) of the commanded torque acts). The
    failure holds for t_fail ≤ t < t_recover. ``friction`` (``mode="free"`` only) is added to
    each of the event's joints of the plant while it holds (None: no friction beyond the
    plant's own).
    """

    joints: str | int | Sequence[str | int]
    t_fail: float
    t_recover: float | None = None
    mode: str = "free"
    scale: float = 0.0
    friction: JointFriction | None = None

    def __post_init__(self) -> None:
        joints = self.joints
        if isinstance(joints, (str, int, np.integer)):
            joints = (joints,)
        joints = tuple(joints)
        if not joints:
            raise SelectionError("a FailureEvent needs at least one joint")
        object.__setattr__(self, "joints", joints)
        object.__setattr__(self, "t_fail", finite(self.t_fail, "t_fail", "s"))
        if self.t_recover is not None:
            t_recover = finite(self.t_recover, "t_recover", "s")
            if not t_recover > self.t_fail:
                raise SimulationError(
                    f"t_recover must be later than t_fail = {self.t_fail} s, got {t_recover}"
                )
            object.__setattr__(self, "t_recover", t_recover)
        if self.mode not in FAILURE_MODES:
            raise UnknownNameError("failure mode", self.mode, FAILURE_MODES)
        if not isinstance(self.scale, (int, float, np.floating)) or not 0.0 <= self.scale < 1.0:
            raise SimulationError(f"scale must be a number in [0, 1), got {self.scale!r}")
        if self.mode != "degraded" and self.scale != 0.0:
            raise SimulationError(f"scale {self.scale} is only meaningful with mode='degraded'")
        object.__setattr__(self, "scale", float(self.scale))
        if self.friction is not None:
            if not isinstance(self.friction, JointFriction):
                raise SimulationError(
                    f"friction must be a JointFriction or None, got {type(self.friction).__name__}"
                )
            if self.mode != "free":
                raise SimulationError(
                    f"friction is only meaningful with mode='free' (a back-driven actuator), "
                    f"not with mode={self.mode!r}"
                )

    def active(self, t: float) -> bool:
        """True when the event holds at time t (s)."""
        return self.t_fail <= t + TIME_EPS and (
            self.t_recover is None or t + TIME_EPS < self.t_recover
        )


@dataclass(frozen=True)
class Segment:
    """A time interval over which the failed and locked joints do not change."""

    start: float  # s (-inf for the first)
    failed: JointSelection
    locked: tuple[int, ...]
    failed_mask: NDArray[np.bool_]
    locked_mask: NDArray[np.bool_]
    gain: NDArray[np.float64]  # fraction of the clipped command each actuator delivers
    watched: tuple[int, ...]  # joints under the failed-joint speed rule (failed or degraded)
    damping: NDArray[np.float64]  # N m s/rad added to the plant's joints (free, not locked)
    frictionloss: NDArray[np.float64]  # N m added likewise


@dataclass(frozen=True)
class FailureSchedule:
    """Which joints have no torque (failed) and which are braked (locked) at each time.

    Events may overlap; a joint is failed while any of its free or locked events holds, and
    locked while any of its ``locked`` events holds (a brake wins over free swinging); a degraded
    event scales the joint's torque by its ``scale`` (the smallest when several overlap). The
    friction of the free events that hold is summed per joint (not on locked joints).
    The schedule is split into constant segments at construction, so :meth:`failed_at` is a
    bisection that returns the same :class:`~ftc_opt.model.selection.JointSelection` object
    until the next change (no allocation).

    Raises at construction: :class:`~ftc_opt.errors.UnknownJointError` (listing the valid names)
    for a joint not in the robot, :class:`~ftc_opt.errors.SelectionError` if at some time every
    joint would be failed.
    """

    robot: RobotModel = field(repr=False, compare=False)
    events: tuple[FailureEvent, ...] = ()
    _breaks: tuple[float, ...] = field(init=False, repr=False, compare=False)
    _segments: tuple[Segment, ...] = field(init=False, repr=False, compare=False)
    _indices: tuple[tuple[int, ...], ...] = field(init=False, repr=False, compare=False)
    _friction: bool = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        robot = self.robot
        events = tuple(self.events)
        object.__setattr__(self, "events", events)
        for ev in events:
            if not isinstance(ev, FailureEvent):
                raise SimulationError(f"events must be FailureEvent, got {type(ev).__name__}")
        joints = tuple(robot.joint_indices(list(ev.joints)) for ev in events)  # type: ignore[arg-type]
        object.__setattr__(self, "_indices", joints)
        k = robot.nq
        breaks = sorted(
            {ev.t_fail for ev in events}
            | {ev.t_recover for ev in events if ev.t_recover is not None}
        )
        interned: dict[tuple[tuple[int, ...], tuple[int, ...], tuple[float, ...]], JointSelection]
        interned = {((), (), ()): JointSelection(k, ())}
        segments = []
        for start in (-math.inf, *breaks):
            failed: set[int] = set()
            locked: set[int] = set()
            gain = np.ones(k)
            damping = np.zeros(k)
            frictionloss = np.zeros(k)
            for ev, idx in zip(events, joints, strict=True):
                if math.isfinite(start) and ev.active(start):
                    if ev.mode == "degraded":
                        for j in idx:
                            gain[j] = min(gain[j], ev.scale)
                        continue
                    failed.update(idx)
                    if ev.mode == "locked":
                        locked.update(idx)
                    if ev.friction is not None:
                        for j in idx:
                            damping[j] += ev.friction.damping
                            frictionloss[j] += ev.friction.frictionloss
            failed.update(int(j) for j in np.flatnonzero(gain == 0.0))  # degraded to nothing
            gain[list(failed)] = 0.0
            watched = tuple(sorted(failed | {int(j) for j in np.flatnonzero(gain < 1.0)}))
            key = tuple(sorted(failed))
            if len(key) >= k:
                raise SelectionError(
                    f"from t = {start} s every joint of {robot.name} would be failed "
                    f"({[robot.joint_names[i] for i in key]}); at least one must keep torque"
                )
            lk = tuple(sorted(locked))
            scale = tuple(float(x) for x in gain) if np.any((gain > 0) & (gain < 1)) else ()
            if (key, lk, scale) not in interned:
                names = tuple(robot.joint_names[i] for i in key)
                interned[(key, lk, scale)] = JointSelection(k, key, names, lk, scale)
            fm = np.zeros(k, dtype=bool)
            fm[list(key)] = True
            lm = np.zeros(k, dtype=bool)
            lm[list(lk)] = True
            damping[list(lk)] = 0.0
            frictionloss[list(lk)] = 0.0
            for a in (fm, lm, gain, damping, frictionloss):
                a.flags.writeable = False
            sel = interned[(key, lk, scale)]
            segments.append(Segment(start, sel, lk, fm, lm, gain, watched, damping, frictionloss))
        object.__setattr__(self, "_friction", any(ev.friction is not None for ev in events))
        object.__setattr__(self, "_breaks", tuple(breaks))
        object.__setattr__(self, "_segments", tuple(segments))

    # ------------------------------------------------------------------ constructors
    @classmethod
    def none(cls, robot: RobotModel) -> FailureSchedule:
        """No failure at all."""
        return cls(robot, ())

    @classmethod
    def single(
        cls,
        robot: RobotModel,
        joints: str | int | Sequence[str | int],
        t_fail: float,
        t_recover: float | None = None,
        mode: str = "free",
        scale: float = 0.0,
        friction: JointFriction | None = None,
    ) -> FailureSchedule:
        """One event: ``joints`` fail at ``t_fail`` (s) and recover at ``t_recover`` (s)."""
        return cls(robot, (FailureEvent(joints, t_fail, t_recover, mode, scale, friction),))

    # ------------------------------------------------------------------ queries
    def segment_index(self, t: float) -> int:
        """Index of the constant segment holding time t (s); changes exactly at events."""
        return bisect.bisect_right(self._breaks, t + TIME_EPS)

    def failed_at(self, t: float) -> JointSelection:
        """The joints with no torque at time t (s), free or locked; the same object between
        changes."""
        return self._segments[bisect.bisect_right(self._breaks, t + TIME_EPS)].failed

    def locked_at(self, t: float) -> tuple[int, ...]:
        """Indices of the braked joints at time t (s), ascending (a subset of the failed ones)."""
        return self._segments[bisect.bisect_right(self._breaks, t + TIME_EPS)].locked

    def phase_bounds(self) -> tuple[float | None, float | None]:
        """(first failure time, last recovery time) in s.

        The first is None without events; the second is None when some event never recovers
        (so no ``post`` phase exists) or without events.
        """
        if not self.events:
            return None, None
        t_first = min(ev.t_fail for ev in self.events)
        recs = [ev.t_recover for ev in self.events]
        t_last = None if any(r is None for r in recs) else max(r for r in recs if r is not None)
        return t_first, t_last

    @property
    def failing_joints(self) -> tuple[int, ...]:
        """Indices of every joint that fails at some time, ascending."""
        return tuple(sorted({i for idx in self._indices for i in idx}))

    @property
    def has_friction(self) -> bool:
        """True when some event adds friction to the plant (the runner then switches it)."""
        return self._friction

    def friction_record(self) -> list[dict[str, object]]:
        """Per event with friction: joints (names), times and the friction, JSON-ready."""
        out: list[dict[str, object]] = []
        for ev, idx in zip(self.events, self._indices, strict=True):
            if ev.friction is not None:
                out.append(
                    {
                        "joints": [self.robot.joint_names[j] for j in idx],
                        "t_fail": ev.t_fail,
                        "t_recover": ev.t_recover,
                        **ev.friction.to_dict(),
                    }
                )
        return out

    def segment(self, i: int) -> Segment:
        """The i-th constant segment (see :meth:`segment_index`)."""
        return self._segments[i]
