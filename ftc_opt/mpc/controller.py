""":class:`MpcController`: :class:`~ftc_opt.mpc.GfsMPC` run in episodes, at a slow rate over the
500 Hz :class:`~ftc_opt.control.hqp.HierarchicalQP` (method ``mpc_gfs``) or alone."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from ..compiled import Mode
from ..control import Controller, TaskGains
from ..control.hqp import (
    GfsTask,
    HandTask,
    HierarchicalQP,
    HqpSettings,
    JointLimit,
    JointTrajectoryTask,
    Task,
)
from ..errors import MpcConfigError, UnknownNameError
from ..indices import GfsIndex
from ..model.robot import RobotModel
from ..model.selection import JointSelection
from ..model.state import RobotState
from ..model.symbolic import SymbolicDynamics
from ..trajectories import TaskReference, Trajectory
from .gfs_mpc import GfsMPC
from .layout import held_index, interpolate
from .problem import MpcWeights
from .result import MpcResult

Array = NDArray[np.float64]

ControllerMode = Literal["hqp", "alone"]


@dataclass
class _Plan:
    """The last usable MPC solution, as the controller follows it."""

    t0: float
    dt: float
    q: Array  # (N+1, k)
    qd: Array  # (N+1, k)
    qdd: Array  # (N, k)
    tau: Array  # (N, k)

    def sample(self, t: float) -> tuple[Array, Array, Array, Array]:
        """(q, q̇, q̈, Γ) of the plan at time t (clamped to the horizon), read as the
        discretisation implies (:mod:`ftc_opt.mpc.layout`): states linear between nodes, q̈ and
        Γ held over their step."""
        N = self.qdd.shape[0]
        s = np.array([min(max((t - self.t0) / self.dt, 0.0), float(N))])
        i = int(held_index(s, N)[0])
        return interpolate(self.q, s)[0], interpolate(self.qd, s)[0], self.qdd[i], self.tau[i]


class MpcController(Controller):
    """:class:`GfsMPC` in an episode: a slow MPC loop over the 500 Hz :class:`HierarchicalQP`.

    Every ``solve_every`` control ticks (default 10, i.e. 50 Hz at 500 Hz) the MPC is solved from
    the measured state, warm-started by shifting its previous solution, with the actual
    actuation (failed joints at zero torque) and the hand reference over the horizon (the
    trajectory given to :meth:`set_trajectory`, else the current reference extrapolated at
    constant acceleration). Between solves the controller follows the last usable plan:

    * ``mode="hqp"`` (default): the HQP keeps its strict hand task on level 1 and tracks the plan
      on the level below it (no GFS level unless ``hqp_gfs_level``: the MPC is the GFS
      minimiser), through a :class:`~ftc_opt.control.hqp.JointTrajectoryTask`
      (:attr:`plan_task`) whose target is the tracking law
      q̈ = q̈_p + K_d (q̇_p − q̇) + K_p (q_p − q), with (q_p, q̇_p, q̈_p) the plan at the
      current time.
    * ``mode="alone"``: the plan's torque of the current step is applied directly (zero-order
      hold; zero on the failed joints, clipped to the limits); nothing else closes the loop.

    If no solve has produced a usable plan yet, ``"hqp"`` damps the motion (q̈ = −K_d q̇) and
    ``"alone"`` falls back to the HQP as well. Counters: ``n_solves``, ``n_unusable``,
    ``solve_ms`` (list), ``last_result``. The tick that solves includes the solve time, so the
    episode's tick-time p99 reflects the MPC (measured ~2-3 ms with the defaults).

    Args:
        robot: the arm.
        anticipated: failure-anticipated joints of the GFS (ignored when ``mpc`` is given).
        mode: ``"hqp"`` or ``"alone"`` (see above).
        solve_every: control ticks between MPC solves (10: 50 Hz at 500 Hz).
        gains: task PD gains (of the HQP's hand task and of the MPC's ẍ*).
        hqp_settings: base :class:`HqpSettings`; ``gfs_level``, ``posture_gain`` and
            ``damping`` are overridden by ``hqp_gfs_level``, ``posture_gain`` (K_p, 1/s²) and
            ``posture_damping`` (K_d, 1/s), and its ``failed_joint_box`` by the argument of
            that name.
        failed_joint_box: whether the inner HQP's joint-limit box holds the failed joints too
            (True, unlike ``hqp_gfs``'s default: the MPC's settings were chosen with it,
            results/tuning/mpc_campaign).
        mpc: a ready :class:`GfsMPC` (else one is built from ``N``, ``dt``, ``solver``, ``rti``,
            ``weights``, ``compile_mode`` and ``**mpc_options``, e.g. ``gfs_state``).
        gfs_index, dynamics: shared :class:`GfsIndex` / :class:`SymbolicDynamics`.

    Raises:
        UnknownNameError: unknown ``mode`` (or solver, via :class:`GfsMPC`).
        MpcConfigError: bad ``solve_every`` or gains (or MPC settings).
    """

    name = "mpc_gfs"

    def __init__(
        self,
        robot: RobotModel,
        anticipated: Iterable[str | int],
        *,
        mode: ControllerMode = "hqp",
        solve_every: int = 10,
        gains: TaskGains | None = None,
        hqp_settings: HqpSettings | None = None,
        failed_joint_box: bool = True,
        posture_gain: float = 100.0,
        posture_damping: float = 20.0,
        hqp_gfs_level: bool = False,
        mpc: GfsMPC | None = None,
        gfs_index: GfsIndex | None = None,
        dynamics: SymbolicDynamics | None = None,
        N: int = 10,
        dt: float = 0.05,
        solver: str = "gn-hpipm",
        rti: bool = True,
        weights: MpcWeights | None = None,
        compile_mode: Mode = "auto",
        **mpc_options: Any,
    ) -> None:
        super().__init__(robot, gains)
        if mode not in ("hqp", "alone"):
            raise UnknownNameError("MPC controller mode", mode, ("hqp", "alone"))
        if isinstance(solve_every, bool) or not isinstance(solve_every, (int, np.integer)):
            raise MpcConfigError(f"solve_every must be a positive integer, got {solve_every!r}")
        if solve_every < 1:
            raise MpcConfigError(f"solve_every must be >= 1, got {solve_every}")
        if not (posture_gain > 0.0 and posture_damping >= 0.0):
            raise MpcConfigError("posture_gain must be > 0 and posture_damping >= 0")
        self.mode: ControllerMode = mode
        self.solve_every = int(solve_every)
        self.mpc = mpc or GfsMPC(
            robot,
            anticipated,
            N=N,
            dt=dt,
            solver=solver,
            rti=rti,
            weights=weights,
            gains=self.gains,
            dynamics=dynamics or (gfs_index.dynamics if gfs_index is not None else None),
            gfs_index=gfs_index,
            mode=compile_mode,
            **mpc_options,
        )
        self.anticipated = self.mpc.anticipated
        base = hqp_settings or HqpSettings(task=self.gains)
        self.posture_gain = float(posture_gain)
        self.posture_damping = float(posture_damping)
        self.plan_task = JointTrajectoryTask(
            robot.nq, self.posture_gain, self.posture_damping, base.torque_regularisation
        )
        """The HQP's level tracking the plan (the MPC's only coupling to the HQP)."""
        levels: list[list[Task]] = [[HandTask(base.task_levenberg, self.posture_damping)]]
        if hqp_gfs_level:
            index = gfs_index or GfsIndex(
                robot, self.anticipated.failed, dynamics=self.mpc.dynamics
            )
            levels.append(
                [GfsTask(index, base.preview_time, base.gfs_reduction, base.gfs_levenberg,
                         self.posture_damping)]
            )  # fmt: skip
        levels.append([self.plan_task])
        limit = JointLimit(
            robot,
            base.limit_dt,
            base.brake_acceleration,
            base.limit_margin,
            base.self_motion_margin,
            actuated_only=not failed_joint_box,
        )
        self.hqp = HierarchicalQP(
            robot,
            levels,
            [limit],
            gains=self.gains,
            name="mpc_gfs.hqp",
            iteration_budget=base.iteration_budget,
        )
        self.trajectory: Trajectory | None = None
        self._tick = 0
        self._plan: _Plan | None = None
        self.n_solves = 0
        self.n_unusable = 0
        self.solve_ms: list[float] = []
        self.last_result: MpcResult | None = None

    def set_trajectory(self, trajectory: Trajectory | None) -> None:
        """Give the MPC the whole hand reference (else it extrapolates the current sample)."""
        self.trajectory = trajectory

    @property
    def takes_torque_demand(self) -> bool:
        """True in mode ``"hqp"``, whose HQP makes the command; in mode ``"alone"`` the plan's
        torques are applied once a plan is usable, so a demand would act only before it."""
        return self.mode == "hqp"

    def set_torque_demand(self, joint: int | None, torque: float = 0.0) -> None:
        """The HQP's torque demand (:meth:`HierarchicalQP.set_torque_demand`); in mode
        ``"alone"`` it acts only while no plan is usable (the HQP then makes the command)."""
        self.hqp.set_torque_demand(joint, torque)

    def reset(self, q0: Array) -> None:
        super().reset(q0)
        self.mpc.reset()
        self.hqp.reset(q0)
        self._tick = 0
        self._plan = None
        self.n_solves = 0
        self.n_unusable = 0
        self.solve_ms = []
        self.last_result = None

    def _replan(
        self, st: RobotState, ref: TaskReference, actuation: JointSelection, t: float
    ) -> None:
        reference: Trajectory | TaskReference = self.trajectory if self.trajectory else ref
        res = self.mpc.solve(st.q, st.qd, reference, actuation, t)
        self.n_solves += 1
        self.solve_ms.append(res.solve_ms)
        self.last_result = res
        if res.usable:
            self._plan = _Plan(t, self.mpc.dt, res.q, res.qd, res.qdd, res.tau)
        else:
            self.n_unusable += 1

    def compute(
        self, st: RobotState, ref: TaskReference, actuation: JointSelection, t: float
    ) -> NDArray[np.float64]:
        if self._tick % self.solve_every == 0:
            self._replan(st, ref, actuation, t)
        self._tick += 1
        plan = self._plan
        if self.mode == "alone" and plan is not None:
            self.task_acceleration(st, ref)  # logged ẍ* (for 𝓕), not used by the command
            _, _, _, tau = plan.sample(t)
            tmax = self.robot.tau_max
            if actuation.scale:  # a degraded actuator delivers s of its command
                tmax = tmax * actuation.torque_scale
            np.clip(tau, -tmax, tmax, out=self.tau)
            self.tau[list(actuation.failed)] = 0.0
            if actuation.scale:
                U = list(actuation.actuated)
                self.tau[U] /= actuation.torque_scale[U]
            return self.tau
        if plan is None:
            self.plan_task.clear()  # no plan yet: damp the motion, hold the posture
        else:
            qp, qdp, qddp, _ = plan.sample(t)
            self.plan_task.set_target(qp, qdp, qddp)
        tau = self.hqp.compute(st, ref, actuation, t)
        self.xdd_star[:] = self.hqp.xdd_star
        self.tau[:] = tau
        return self.tau
