"""Named control methods and their gains, tuned once per robot and shared where they coincide.

``make_controller(robot, method, anticipated)`` builds the controller of an experiment's method:

============== ===============================================================================
``osf``         [16]/[17], no self-motion torque
``osf_damping`` [16]/[17], null-space joint damping Γ_f = −k_d q̇
``osf_fs``      [16]/[17], FS gradient descent Γ_f = −k_f ∂f_g/∂q − d q̇
``osf_gfs``     [16]/[17], GFS gradient descent Γ_f = −k_𝓕 ∂𝓕/∂q − d q̇, exact gradient (compiled)
``osf_gfs_fd``  as ``osf_gfs`` with the paper's forward-difference gradient (Pinocchio, k + 1 evals)
``hqp_gfs``     :class:`~ftc_opt.control.hqp.CompiledGfsHqp`: hand > GFS Gauss-Newton
                (joint-damped), both levels' data from one compiled function
``hqp_gfs_generic`` the same preset built by the generic HierarchicalQP
                (:func:`~ftc_opt.control.hqp.gfs_hqp`); by name only
``mpc_gfs``     :class:`~ftc_opt.mpc.MpcController`: GfsMPC at 50 Hz over the 500 Hz HQP
``mpc_gfs_1s``  as ``mpc_gfs`` with a 1 s horizon (N = 20, Δt = 0.05 s); by name only
============== ===============================================================================
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from ..control.base import Controller, TaskGains
from ..control.hqp import CompiledGfsHqp, HqpSettings, gfs_hqp
from ..control.osf import IndexGradient, NoSelfMotion, NullSpaceDamping, OsfController
from ..errors import UnknownNameError
from ..indices import FsIndex, GfsIndex
from ..model.robot import RobotModel
from ..model.symbolic import SymbolicDynamics


@dataclass(frozen=True)
class MethodGains:
    """Gains of one robot (units in the field comments); see docs/results.md for the tuning."""

    task: TaskGains = field(default_factory=TaskGains)
    nullspace_damping: float = 5.0  # k_d of osf_damping, N m s/rad
    gradient_damping: float = 1.0  # d added to the gradient methods, N m s/rad
    k_gfs: float = 0.5  # k_𝓕, N m per (m/s^2)^2 per rad
    k_fs: float = 0.01  # k_f, N m per (N m)^2 per rad
    hqp: HqpSettings = field(default_factory=HqpSettings)  # hqp_gfs (shares the task gains)


GAINS: dict[str, MethodGains] = {
    "panda": MethodGains(k_gfs=0.02, k_fs=0.002),
    "humanoid_arm": MethodGains(k_gfs=0.05, k_fs=0.01),
}
"""Per-robot gains; robots not listed use :class:`MethodGains` defaults. k_𝓕 and k_f come from
``experiments/tune_gains.py`` (results/tuning/<robot>.json); the task gains (k_p = 400, k_v = 40)
and the damping gains are shared by every method and robot."""


def gains_for(robot: RobotModel) -> MethodGains:
    return GAINS.get(robot.name, MethodGains())


_DYNAMICS: weakref.WeakKeyDictionary[RobotModel, SymbolicDynamics] = weakref.WeakKeyDictionary()
"""SymbolicDynamics per live RobotModel; an entry goes with its robot (the dynamics only hold
a weak reference back to it)."""


def symbolic_dynamics(robot: RobotModel) -> SymbolicDynamics:
    """One SymbolicDynamics per RobotModel object (building it costs ~50 ms)."""
    dyn = _DYNAMICS.get(robot)
    if dyn is None:
        dyn = _DYNAMICS[robot] = SymbolicDynamics(robot)
    return dyn


Factory = Callable[[RobotModel, Sequence[str | int], MethodGains], Controller]


def _osf(robot: RobotModel, anticipated: Sequence[str | int], g: MethodGains) -> Controller:
    return OsfController(robot, NoSelfMotion(robot.nq), g.task, name="osf")


def _osf_damping(robot: RobotModel, anticipated: Sequence[str | int], g: MethodGains) -> Controller:
    return OsfController(robot, NullSpaceDamping(g.nullspace_damping), g.task, name="osf_damping")


def _osf_fs(robot: RobotModel, anticipated: Sequence[str | int], g: MethodGains) -> Controller:
    index = FsIndex(robot, anticipated, dynamics=symbolic_dynamics(robot))
    sm = IndexGradient(index, g.k_fs, g.gradient_damping)
    return OsfController(robot, sm, g.task, name="osf_fs")


def _osf_gfs(robot: RobotModel, anticipated: Sequence[str | int], g: MethodGains) -> Controller:
    index = GfsIndex(robot, anticipated, dynamics=symbolic_dynamics(robot))
    sm = IndexGradient(index, g.k_gfs, g.gradient_damping)
    return OsfController(robot, sm, g.task, name="osf_gfs")


def _osf_gfs_fd(robot: RobotModel, anticipated: Sequence[str | int], g: MethodGains) -> Controller:
    index = GfsIndex(robot, anticipated, dynamics=symbolic_dynamics(robot))
    sm = IndexGradient(index, g.k_gfs, g.gradient_damping, gradient="fd")
    return OsfController(robot, sm, g.task, name="osf_gfs_fd")


def _hqp_gfs(robot: RobotModel, anticipated: Sequence[str | int], g: MethodGains) -> Controller:
    index = GfsIndex(robot, anticipated, dynamics=symbolic_dynamics(robot))
    return CompiledGfsHqp(robot, anticipated, g.hqp, gfs_index=index)


def _hqp_gfs_generic(
    robot: RobotModel, anticipated: Sequence[str | int], g: MethodGains
) -> Controller:
    index = GfsIndex(robot, anticipated, dynamics=symbolic_dynamics(robot))
    ctl = gfs_hqp(robot, anticipated, g.hqp, gfs_index=index)
    ctl.name = "hqp_gfs_generic"
    return ctl


def _mpc(
    robot: RobotModel, anticipated: Sequence[str | int], g: MethodGains, **kw: Any
) -> Controller:
    from ..mpc import MpcController

    index = GfsIndex(robot, anticipated, dynamics=symbolic_dynamics(robot))
    return MpcController(
        robot,
        anticipated,
        gains=g.task,
        hqp_settings=g.hqp,
        gfs_index=index,
        dynamics=symbolic_dynamics(robot),
        **kw,
    )


def _mpc_gfs(robot: RobotModel, anticipated: Sequence[str | int], g: MethodGains) -> Controller:
    return _mpc(robot, anticipated, g)


def _mpc_gfs_1s(robot: RobotModel, anticipated: Sequence[str | int], g: MethodGains) -> Controller:
    ctl = _mpc(robot, anticipated, g, N=20, dt=0.05)
    ctl.name = "mpc_gfs_1s"
    return ctl


@dataclass(frozen=True)
class Method:
    """A named method: how to build it, its colour in figures, whether experiments run it by
    default."""

    name: str
    factory: Factory
    colour: str
    default: bool = True


REGISTRY: tuple[Method, ...] = (
    Method("osf", _osf, "tab:gray"),
    Method("osf_damping", _osf_damping, "tab:orange"),
    Method("osf_fs", _osf_fs, "tab:green"),
    Method("osf_gfs", _osf_gfs, "tab:blue"),
    Method("hqp_gfs", _hqp_gfs, "tab:red"),
    Method("mpc_gfs", _mpc_gfs, "tab:purple"),
    # the paper's finite-difference gradient: osf_gfs up to O(ε)
    Method("osf_gfs_fd", _osf_gfs_fd, "tab:cyan", default=False),
    # mpc_gfs with a 1 s horizon (N = 20 steps of 0.05 s); the 0.5 s default won on the tuning
    # campaign (results/tuning/mpc_campaign), this one holds the Panda's comparison failure
    Method("mpc_gfs_1s", _mpc_gfs_1s, "tab:pink", default=False),
    # hqp_gfs with its levels built by the generic HierarchicalQP from its tasks and limits
    # (the same controller to the solver's tolerance; a slower tick)
    Method("hqp_gfs_generic", _hqp_gfs_generic, "tab:brown", default=False),
)
"""Every method: the only place a method's name, factory, colour and default membership live."""

METHODS: dict[str, Factory] = {m.name: m.factory for m in REGISTRY if m.default}
"""Methods run by the experiments by default."""
EXTRA_METHODS: dict[str, Factory] = {m.name: m.factory for m in REGISTRY if not m.default}
"""Methods available by name only."""
COLOURS: dict[str, str] = {m.name: m.colour for m in REGISTRY}
"""Figure colour of every method."""


def registered_methods() -> list[str]:
    """Every method, the ones run by default first."""
    return [m.name for m in REGISTRY]


def all_methods() -> list[str]:
    """Every registered method, paper baselines first."""
    return list(METHODS)


def make_controller(
    robot: RobotModel,
    method: str,
    anticipated: Sequence[str | int],
    gains: MethodGains | None = None,
) -> Controller:
    """Build the controller of ``method`` guarding against failure of ``anticipated`` joints."""
    factories = {**METHODS, **EXTRA_METHODS}
    if method not in factories:
        raise UnknownNameError("method", method, factories)
    return factories[method](robot, anticipated, gains or gains_for(robot))
