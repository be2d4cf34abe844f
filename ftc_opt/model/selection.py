"""Joint selections: which joints have torque (S) and which are failure-anticipated (Š).

As in the paper, a selection is given by the joints *outside* it (the failed or
failure-anticipated joints); ``S`` is the ((k-u) x k) matrix of the rows of the identity for the
joints that keep torque (u failed joints), so S τ are the torques that still act and
S̄ᵀ = (S A⁻¹ Sᵀ)⁻¹ S A⁻¹ its dynamically consistent inverse.

A selection that describes the actuation *now* (what a controller is handed every tick) may say
more about its failed joints: ``locked`` lists those that are braked (the joint does not move,
q̇ = q̈ = 0, and the brake carries an unknown torque; the others swing free), and ``scale`` gives
the fraction s ∈ (0, 1] of the command each actuated joint delivers (a degraded actuator
delivers s τ of a command τ). Both are empty for a plain selection (every failed joint free,
every actuated joint at full strength) and for anticipated selections.

A selection belongs to one robot size k; :meth:`JointSelection.of`, :meth:`JointSelection.sized`
and :func:`as_selection` refuse one of another size (built for another robot) with a
:class:`~ftc_opt.errors.SelectionError`.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..errors import SelectionError
from .robot import RobotModel


def _index_array(ix: tuple[int, ...]) -> NDArray[np.intp]:
    a = np.array(ix, dtype=np.intp)
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class SelectionIndex:
    """Index arrays of a :class:`JointSelection` (see :attr:`JointSelection.index`)."""

    failed: NDArray[np.intp]
    free: NDArray[np.intp]
    locked: NDArray[np.intp]
    actuated: NDArray[np.intp]


@dataclass(frozen=True)
class JointSelection:
    """The partition of k joints into ``actuated`` and ``failed`` (or anticipated) joints;
    ``locked`` ⊆ ``failed`` are braked, ``scale`` (k values or empty) the torque fraction each
    actuated joint delivers (module docstring)."""

    k: int
    failed: tuple[int, ...]
    names: tuple[str, ...] = field(default=(), compare=False)
    locked: tuple[int, ...] = ()
    scale: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if isinstance(self.k, bool) or not isinstance(self.k, (int, np.integer)) or self.k < 1:
            raise SelectionError(f"a joint selection needs a joint count k >= 1, got {self.k!r}")
        if isinstance(self.failed, (str, bytes)) or not isinstance(self.failed, Iterable):
            raise SelectionError(f"failed must be a tuple of joint indices, got {self.failed!r}")
        failed = tuple(self.failed)
        if any(isinstance(i, bool) or not isinstance(i, (int, np.integer)) for i in failed):
            raise SelectionError(
                f"failed must hold joint indices 0..{self.k - 1}, got {failed!r} "
                "(use JointSelection.of(robot, names) for joint names)"
            )
        object.__setattr__(self, "k", int(self.k))
        object.__setattr__(self, "failed", tuple(int(i) for i in failed))
        if len(set(self.failed)) != len(self.failed):
            raise SelectionError(f"joint selection repeats joints: {self.failed}")
        if any(not 0 <= i < self.k for i in self.failed):
            raise SelectionError(f"joint indices {self.failed} out of range 0..{self.k - 1}")
        if len(self.failed) >= self.k:
            raise SelectionError(
                f"selecting {list(self.names or self.failed)} leaves no actuated joint"
            )
        object.__setattr__(self, "failed", tuple(sorted(self.failed)))
        self._check_modes()

    def _check_modes(self) -> None:
        if isinstance(self.locked, (str, bytes)) or not isinstance(self.locked, Iterable):
            raise SelectionError(f"locked must be a tuple of joint indices, got {self.locked!r}")
        locked = tuple(sorted(int(i) for i in self.locked))
        if not set(locked) <= set(self.failed):
            raise SelectionError(
                f"locked joints {locked} must be failed joints (failed: {self.failed})"
            )
        object.__setattr__(self, "locked", locked)
        if isinstance(self.scale, (str, bytes)) or not isinstance(self.scale, Iterable):
            raise SelectionError(
                f"scale must be a tuple of k = {self.k} numbers, got {self.scale!r}"
            )
        scale = tuple(float(x) for x in self.scale)
        if scale:
            if len(scale) != self.k:
                raise SelectionError(
                    f"scale needs k = {self.k} values (one per joint) or none, got {len(scale)}"
                )
            bad = [
                (i, x) for i, x in enumerate(scale) if i not in self.failed and not (0.0 < x <= 1.0)
            ]
            if bad:
                raise SelectionError(
                    f"the torque scale of an actuated joint must be in (0, 1], got {bad} "
                    "(joint, scale); a joint that delivers nothing is a failed joint"
                )
            if all(x == 1.0 for i, x in enumerate(scale) if i not in self.failed):
                scale = ()  # full strength: the plain form, equal to a selection without scale
        object.__setattr__(self, "scale", scale)

    def with_modes(self, locked: Iterable[int] = (), scale: Iterable[float] = ()) -> JointSelection:
        """This selection with the given braked joints and per-joint torque scale."""
        return JointSelection(self.k, self.failed, self.names, tuple(locked), tuple(scale))

    @functools.cached_property
    def free(self) -> tuple[int, ...]:
        """The failed joints that swing free (failed and not locked), ascending."""
        return tuple(i for i in self.failed if i not in self.locked)

    @functools.cached_property
    def unlocked(self) -> tuple[int, ...]:
        """The joints that move (every joint but the locked ones), ascending."""
        return tuple(i for i in range(self.k) if i not in self.locked)

    @functools.cached_property
    def torque_scale(self) -> NDArray[np.float64]:
        """Fraction of the command each joint delivers (k-vector, read-only): ``scale`` on the
        actuated joints (1 without one), 0 on the failed ones."""
        s = np.array(self.scale) if self.scale else np.ones(self.k)
        s[list(self.failed)] = 0.0
        s.flags.writeable = False
        return s

    @property
    def plain(self) -> bool:
        """True when no joint is locked and every actuated joint has full strength."""
        return not self.locked and not self.scale

    @classmethod
    def of(cls, robot: RobotModel, failed: JointSelection | Iterable[str | int]) -> JointSelection:
        """Selection whose failed/anticipated joints are given by name or index (a list, not a
        bare string), or an existing selection, which must be of ``robot``'s size."""
        if isinstance(failed, JointSelection):
            sel = failed.sized(robot.nq, robot.name)
            names = tuple(robot.joint_names[i] for i in sel.failed)
            return cls(sel.k, sel.failed, names, sel.locked, sel.scale)
        idx = robot.joint_indices(failed)
        return cls(robot.nq, tuple(idx), tuple(robot.joint_names[i] for i in sorted(idx)))

    @classmethod
    def full(cls, k: int) -> JointSelection:
        """Full actuation (no failed joint)."""
        return cls(k, ())

    def sized(self, k: int, robot: str | None = None) -> JointSelection:
        """This selection, checked to cover ``k`` joints (the robot it is used with, named
        ``robot`` in the error); raises :class:`SelectionError` otherwise."""
        if self.k != k:
            of = f"robot {robot!r}" if robot else "a robot"
            raise SelectionError(
                f"joint selection {self} is for {self.k} joints, but {of} has {k} joints "
                f"(indices 0..{k - 1}); build it with JointSelection.of(robot, joints)"
            )
        return self

    @functools.cached_property
    def actuated(self) -> tuple[int, ...]:
        """Indices of the joints with torque, ascending (computed once per selection)."""
        return tuple(i for i in range(self.k) if i not in self.failed)

    @functools.cached_property
    def index(self) -> SelectionIndex:
        """The failed, free, locked and actuated joints as read-only integer arrays (for
        indexing NumPy arrays in the control loop without converting a tuple every tick)."""
        return SelectionIndex(
            *(_index_array(ix) for ix in (self.failed, self.free, self.locked, self.actuated))
        )

    @property
    def S(self) -> NDArray[np.float64]:
        """((k-u) x k) selection matrix of the actuated joints."""
        return np.eye(self.k)[list(self.actuated)]

    @property
    def mask(self) -> NDArray[np.bool_]:
        """Boolean k-vector, True on failed/anticipated joints."""
        m = np.zeros(self.k, dtype=bool)
        m[list(self.failed)] = True
        return m

    def __str__(self) -> str:
        text = f"failed={list(self.names or self.failed)}"
        if self.locked:
            text += f", locked={list(self.locked)}"
        if self.scale:
            text += f", scale={[round(x, 3) for x in self.scale]}"
        return text


def as_selection(
    robot: RobotModel, selection: JointSelection | Iterable[str | int] | None
) -> JointSelection:
    """A selection of ``robot``'s joints from a :class:`JointSelection` (checked to be of the
    robot's size), joint names or indices (a list), or None (no failed joint)."""
    if selection is None:
        return JointSelection.full(robot.nq)
    return JointSelection.of(robot, selection)
