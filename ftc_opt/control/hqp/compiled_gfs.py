"""The ``hqp_gfs`` controller with its per-tick assembly compiled (:class:`CompiledGfsHqp`).

The generic :class:`~.solver.HierarchicalQP` builds each level from its tasks' terms and its
limits' boxes in Python and NumPy, around three compiled pieces (Pinocchio, the GFS Jacobians,
the QP solver); for the default preset that glue is most of the tick (docs/timing.md). Here one
small CasADi function, generated as C, maps the tick's inputs to the data of both levels:

    inputs   q, q̇, ẍ*; from :class:`~ftc_opt.model.state.RobotState`, J and J̇q̇; from the GFS
             index's compiled function (a clone with buffers of its own, which reads q, q̇
             and ẍ* where the assembly does and is read in place), ẍ_f, D_q and D_q̇; per
             actuation, the self-motion speed bounds v and the joints the limit box covers
    hand     H₀ = JᵀJ + μ₁ I,  g₀ = −Jᵀ(ẍ* − J̇q̇) − μ₁ r,  r = −K_d q̇
    GFS      G = W^½ᵀ(½ T_p² D_q + T_p D_q̇),  c = −W^½ᵀ(α ẍ_f + T_p D_q q̇),
             μ = μ_G max(‖G‖²_F, 10⁻¹²),  H₁ = GᵀG + μ I,  g₁ = −Gᵀc − μ r
    boxes    the task level's viable joint-limit bounds (margin ``limit_margin``), ±∞ on the
             joints it does not cover; below it, those within the self-motion margin and the
             speed bounds max((v − q̇)/Δt, −a), min((−v − q̇)/Δt, a)

(the formulas of :class:`~.tasks.HandTask`, :class:`~.tasks.GfsTask`,
:class:`~.limits.JointLimit` and :class:`~.limits.SelfMotionSpeedLimit`, with D_q, D_q̇ the
partial derivatives of ẍ_f at a fixed ẍ*). Python adds the rows that depend on the actuation,
as the generic solver does (A_F q̈ = −h_F on the free-swinging joints, q̈_L = 0 on the locked
ones, the torque rows of the actuated ones), solves the hand level, then the GFS level with
J q̈ = J q̈₀ kept and its box widened to contain q̈₀, and forms τ from q̈ as
:func:`~.solver.joint_command` does.

Most ticks need no QP solver. The same function also solves each level in closed form
(:func:`~.closed_form.box_qp`: Cholesky factors and Schur complements, unrolled into the
generated C): its optimum under its equalities alone, then, for :data:`CLOSED_FORM_ROUNDS`
rounds, with the joints that went past a bound of its box held at that bound (and held bounds
whose multiplier has the wrong sign released). A round whose KKT residual is within
:data:`CLOSED_FORM_TOLERANCE`, within the box, with the held bounds' multipliers of the right
sign and the torque rows satisfied meets the KKT conditions of the level's QP, and so is its
optimum (the QP is strictly convex). The GFS level's closed form keeps J q̈ = J q̈₀ of the hand
level's closed form. A level solved so reports ``closed_form`` (0 iterations); the first level
with no such round (a torque row binds, or more bounds than the rounds find, or the residual
misses the tolerance) goes to the QP solver, and so do the levels below it. The closed form
is the QP's exact optimum, where the solver stops within its tolerance: the hand level's 10⁻¹⁰
uniqueness damping, below that tolerance, then settles its null-space part (towards −K_d q̇)
where the warm-started solver leaves it where it started. ``closed_form=False`` solves every
level with the QP solver.

The two paths round differently and their solvers stop within tolerance, so from the same
history (both cold, say) their commands agree to about 10⁻⁵ N m, not to the bit. They do not
share warm starts: a tick handed to the generic advances its solvers, not this one's. Where a
level is conditioned so badly that the warm start decides whether it is solved within the
budget, the two can then differ in status and command (one solves the GFS level, the other
keeps the hand level's solution after ``MAX_ITER``): the same controller up to the solver's
tolerance and warm start, not the same numbers (docs/hqp.md compares them on campaigns).

Every tick the fast path does not cover is handed, with the iteration budget left, to the
generic controller of the same settings, which this one holds (:attr:`CompiledGfsHqp.generic`):
a torque demand is set (the fault probe), the hand level's data are not finite (a NaN state or
reference), its box is empty (the generic widens it), or the hand level is not solved (the
generic solves it again from its own warm start, then retries it damped, relaxes the box or
falls back). A GFS level that is not finite or not solved keeps the hand level's solution
(``LOWER_LEVEL_FALLBACK``), as in the generic solver. So the statuses and fallbacks are the
generic controller's, and a tick's solves share one iteration budget: each gets at most what is
left (and at least one proxsuite outer iteration, as in the generic solver).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import time
from collections.abc import Iterable
from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..._validate import as_vector
from ...compiled import FastFunction, Mode
from ...errors import HqpConfigError
from ...indices import GfsIndex
from ...model.robot import RobotModel
from ...model.selection import JointSelection
from ...model.state import RobotState
from ...qp import QpProblem, QpSolution, QpStatus, make_backend
from ...trajectories import TaskReference
from ..base import Controller
from .closed_form import all_true, box_qp
from .limits import SelfMotionSpeedLimit, _CasadiOps, _limit_bounds
from .preset import HqpSettings, gfs_hqp
from .solver import HqpResult, HqpStatus, LevelResult, _outer_limit

Array = NDArray[np.float64]
_sum = np.add.reduce

CLOSED_FORM_ROUNDS = 2
"""Rounds of guessing a level's active bounds after the round with none
(:func:`~.closed_form.box_qp`)."""

CLOSED_FORM_TOLERANCE = 1e-7
"""KKT residual (∞-norm) up to which a level's closed form counts as solved: the absolute
tolerance of :class:`~ftc_opt.qp.ProxsuiteBackend`, the solver it stands in for."""

#: HqpSettings fields that add levels or limits the compiled assembly does not build, with
#: the value it needs.
UNSUPPORTED: dict[str, object] = {
    "gfs_level": True,
    "regularisation_level": False,
    "passive_damping": 0.0,
    "passive_weight": 0.0,
    "failed_joint_damping": 0.0,
    "failed_joint_stiffness": 0.0,
    "speed_barrier": math.inf,
    "held_speed": 0.0,
}


def check_supported(settings: HqpSettings) -> None:
    """Raise :class:`HqpConfigError` when ``settings`` need a level or limit that
    :class:`CompiledGfsHqp` does not build (:data:`UNSUPPORTED`)."""
    bad = {n: getattr(settings, n) for n, v in UNSUPPORTED.items() if getattr(settings, n) != v}
    if bad:
        need = ", ".join(f"{n}={UNSUPPORTED[n]!r}" for n in bad)
        raise HqpConfigError(
            f"CompiledGfsHqp builds hand > GFS with the joint-limit and self-motion speed limits "
            f"only; got {bad}, it needs {need} (use gfs_hqp for the other presets)"
        )


_ASSEMBLIES: dict[tuple[object, ...], ca.Function] = {}


def cached_assembly_function(robot: RobotModel, s: HqpSettings, index: GfsIndex) -> ca.Function:
    """:func:`assembly_function` at the default tolerance and rounds, built once per process
    for each content it depends on (the robot's name, size and joint limits, the settings, the
    GFS weight): building its closed forms' expressions takes longer than the rest of a
    controller's construction."""
    key = (robot.name, robot.nq, robot.q_min.tobytes(), robot.q_max.tobytes(),
           robot.v_max.tobytes(), repr(s), index.W.tobytes(), index.residual_size)  # fmt: skip
    fun = _ASSEMBLIES.get(key)
    if fun is None:
        if len(_ASSEMBLIES) >= 32:
            _ASSEMBLIES.clear()
        fun = _ASSEMBLIES[key] = assembly_function(robot, s, index)
    return fun


def assembly_function(
    robot: RobotModel,
    s: HqpSettings,
    index: GfsIndex,
    tolerance: float = CLOSED_FORM_TOLERANCE,
    rounds: int = CLOSED_FORM_ROUNDS,
) -> ca.Function:
    """The symbolic assembly of both levels (module docstring): inputs (q, q̇, ẍ*, J, J̇q̇, ẍ_f,
    D_q, D_q̇, v, covered, A, h, and the 0/1 masks ``free`` and ``locked``, ``tau_lim`` and the
    torque ``scale``, 1 on failed joints), outputs ``level0`` = [vec H₀; g₀; ẍ* − J̇q̇],
    ``level1`` = [vec H₁; g₁; vec G; c], ``lb`` = [lb₀; lb₁], ``ub`` = [ub₀; ub₁] (vec:
    column-major) and ``closed`` = [ok₀; ok₁; q̈₀; q̈₁; τ; ‖J q̈₀ − (ẍ* − J̇q̇)‖; ‖G q̈₁ − c‖]:
    both levels' closed forms (:func:`~.closed_form.box_qp` with ``rounds`` rounds of held
    bounds; the GFS level's with J q̈ = J q̈₀ of the closed-form q̈₀ and its box widened to
    it), the command of q̈₁, and okᵢ = 1 when level i's and the levels above are their QP's
    optima: a round met the KKT conditions of the box within ``tolerance`` and the torque rows
    hold. Its size does not grow with the GFS's expressions, which stay in the index's own
    compiled function."""
    k, m = robot.nq, index.residual_size
    q, qd, xdd = ca.SX.sym("q", k), ca.SX.sym("qd", k), ca.SX.sym("xdd", 3)
    J, Jdqd = ca.SX.sym("J", 3, k), ca.SX.sym("Jdqd", 3)
    r, Dq, Dqd = ca.SX.sym("r", m), ca.SX.sym("Dq", m, k), ca.SX.sym("Dqd", m, k)
    v, covered = ca.SX.sym("v", k), ca.SX.sym("covered", k)
    eye = ca.DM.eye(k)
    r_mu = -s.damping * qd
    d0 = xdd - Jdqd
    H0 = ca.mtimes(J.T, J) + s.task_levenberg * eye
    g0 = -ca.mtimes(J.T, d0) - s.task_levenberg * r_mu
    T = s.preview_time
    G = 0.5 * T * T * Dq + T * Dqd
    c = -(s.gfs_reduction * r + T * ca.mtimes(Dq, qd))
    if not np.array_equal(index.W, np.eye(m)):
        w, V = np.linalg.eigh(index.W)
        W_half = ca.DM(V * np.sqrt(np.maximum(w, 0.0)))  # W = R Rᵀ, as GfsTask
        G, c = ca.mtimes(W_half.T, G), ca.mtimes(W_half.T, c)
    mu = s.gfs_levenberg * ca.fmax(ca.sumsqr(G), 1e-12)
    H1 = ca.mtimes(G.T, G) + mu * eye
    g1 = -ca.mtimes(G.T, c) - mu * r_mu
    q_min, q_max, v_max = (ca.DM(x) for x in (robot.q_min, robot.q_max, robot.v_max))
    a = ca.DM(np.full(k, s.brake_acceleration))
    dt = s.limit_dt
    box = [
        _limit_bounds(q, qd, q_min, q_max, v_max, a, dt, margin, _CasadiOps)
        for margin in (s.limit_margin, max(s.self_motion_margin, s.limit_margin))
    ]
    inf = ca.DM(np.full(k, np.inf))
    on = covered > 0.5
    lb0, ub0 = ca.if_else(on, box[0][0], -inf), ca.if_else(on, box[0][1], inf)
    lb_sm, ub_sm = ca.if_else(on, box[1][0], -inf), ca.if_else(on, box[1][1], inf)
    v_lb = ca.fmin((-v - qd) / dt, s.brake_acceleration)
    v_ub = ca.fmax((v - qd) / dt, -s.brake_acceleration)
    lb1, ub1 = ca.fmax(ca.fmax(lb0, lb_sm), v_lb), ca.fmin(ca.fmin(ub0, ub_sm), v_ub)
    # both levels in closed form (closed_form.py), for the ticks on which it is their optimum
    M, h = ca.SX.sym("A", k, k), ca.SX.sym("h", k)
    free, locked = ca.SX.sym("free", k), ca.SX.sym("locked", k)
    tau_lim, scale = ca.SX.sym("tau_lim", k), ca.SX.sym("scale", k)
    actuated = 1.0 - free - locked
    E0 = ca.mtimes(ca.diag(free), M) + ca.diag(locked)  # A_F q̈ = −h_F, q̈_L = 0
    z0, _, box0 = box_qp(H0, g0, E0, -free * h, actuated, lb0, ub0, rounds, tolerance)
    E1 = ca.vertcat(E0, J)  # and J q̈ = J q̈₀
    b1 = ca.vertcat(-free * h, ca.mtimes(J, z0))
    lb1w, ub1w = ca.fmin(lb1, z0), ca.fmax(ub1, z0)
    pad1 = ca.vertcat(actuated, ca.DM.zeros(3))
    z1, _, box1 = box_qp(H1, g1, E1, b1, pad1, lb1w, ub1w, rounds, tolerance)

    def torque_ok(z: ca.SX) -> ca.SX:
        tau = ca.mtimes(M, z) + h
        return all_true(ca.if_else(actuated > 0.5, ca.fabs(tau) <= tau_lim, 1.0))

    ok0 = box0 * torque_ok(z0)
    ok1 = ok0 * box1 * torque_ok(z1)
    tau1 = ca.fmin(ca.fmax(ca.mtimes(M, z1) + h, -tau_lim), tau_lim)
    command = ca.if_else(actuated > 0.5, tau1 / scale, 0.0)
    e0, e1 = ca.mtimes(J, z0) - d0, ca.mtimes(G, z1) - c
    closed = ca.vertcat(ok0, ok1, z0, z1, command, ca.norm_2(e0), ca.norm_2(e1))
    vec = ca.vec
    ins = [q, qd, xdd, J, Jdqd, r, Dq, Dqd, v, covered, M, h, free, locked, tau_lim, scale]
    outs = [
        ca.densify(o)
        for o in (
            ca.vertcat(vec(H0), g0, d0),
            ca.vertcat(vec(H1), g1, vec(G), c),
            ca.vertcat(lb0, lb1),
            ca.vertcat(ub0, ub1),
            closed,
        )
    ]
    names = (["q", "qd", "xdd", "J", "Jdqd", "r", "Dq", "Dqd", "v", "covered",
              "A", "h", "free", "locked", "tau_lim", "scale"],
             ["level0", "level1", "lb", "ub", "closed"])  # fmt: skip
    # The name must be a function of the content only (it names the C symbol and the cache
    # file): a digest of the function itself, so every setting and limit it reads is in it.
    content = ca.Function("hqp_gfs_assembly", ins, outs, *names).serialize()
    digest = hashlib.sha256(content.encode()).hexdigest()[:12]
    return ca.Function(f"hqp_gfs_assembly_{robot.name}_{digest}", ins, outs, *names)


@dataclass
class _Structure:
    """What one actuation fixes: the levels' QPs (their equality and torque rows sized for it),
    the self-motion speed bounds, the joints the limit box covers, and the closed form's masks
    (free, locked) and torque scale (1 on the failed joints)."""

    p0: QpProblem
    p1: QpProblem
    v: Array
    covered: Array
    free: Array
    locked: Array
    scale: Array
    full: bool  # every joint actuated


class CompiledGfsHqp(Controller):
    """``hqp_gfs`` with one compiled assembly per tick (module docstring).

    Args:
        robot, anticipated, settings, weight, gfs_index: as :func:`~.gfs_hqp`; the settings
            must keep the default levels and limits (:func:`check_supported`).
        backend: ``"proxsuite"`` or a qpsolvers name, for both levels (and the generic path).
        mode: ``"auto"`` (C when a compiler exists, else CasADi's virtual machine), ``"c"``
            or ``"vm"`` (:class:`~ftc_opt.compiled.FastFunction`).
        closed_form: take a level's closed form when it meets the level's KKT conditions
            (module docstring); False solves every level with ``backend``.
    """

    name = "hqp_gfs"

    def __init__(
        self,
        robot: RobotModel,
        anticipated: Iterable[str | int],
        settings: HqpSettings | None = None,
        *,
        weight: ArrayLike | None = None,
        backend: str = "proxsuite",
        gfs_index: GfsIndex | None = None,
        mode: Mode = "auto",
        closed_form: bool = True,
    ) -> None:
        s = settings or HqpSettings()
        check_supported(s)
        super().__init__(robot, s.task)
        index = gfs_index or GfsIndex(robot, list(anticipated), weight=weight)
        self.settings = s
        self.generic = gfs_hqp(robot, anticipated, s, backend=backend, gfs_index=index)
        """The generic controller of the same settings, which solves the ticks this one does
        not cover (module docstring); it holds the torque scale and the torque demand."""
        self.anticipated = index.selection
        self.backend_name = backend
        self.closed_form = bool(closed_form)
        speed = [lim for lim in self.generic.limits if isinstance(lim, SelfMotionSpeedLimit)]
        self._speed = speed[0] if speed else None
        self.index = index
        self._fun = FastFunction(cached_assembly_function(robot, s, index), mode)
        k, m = self.k, index.residual_size
        ins = self._fun.inputs
        self._xdd, J = ins[2], ins[3]
        # the GFS terms: the index's function with buffers of its own, reading ẍ* from the
        # assembly's input and q, q̇ from the state's buffers (_evaluate), and read by the
        # assembly from its outputs (no copies)
        self._gfs = index.residual_function()
        self._gfs.share_input(2, self._xdd)
        for i, out in enumerate(self._gfs.outputs[:3], start=5):
            self._fun.share_input(i, out)
        self._v_in, self._covered_in = ins[8:10]
        self._free_in, self._locked_in, self._tau_lim_in, self._scale_in = ins[12:]
        self._J = J.reshape(k, 3)  # J's column-major buffer, seen as Jᵀ
        self._level0, self._level1, lb, ub, closed = self._fun.outputs
        kk = k * k
        self._H0, self._g0 = self._level0[:kk].reshape(k, k), self._level0[kk : kk + k]
        self._d0 = self._level0[kk + k :]
        self._H1, self._g1 = self._level1[:kk].reshape(k, k), self._level1[kk : kk + k]
        at = kk + k + m * k
        self._G, self._c = self._level1[kk + k : at].reshape(k, m).T, self._level1[at:]
        self._lb, self._ub = lb, ub
        self._closed = closed
        self._closed_z0, self._closed_z1 = closed[2 : 2 + k], closed[2 + k : 2 + 2 * k]
        self._closed_tau = closed[2 + 2 * k : 2 + 3 * k]
        self._residual_at = 2 + 3 * k  # closed[2 + 3k + i]: level i's residual
        self._level_names = tuple(self.generic.level_names)
        self._lb1, self._ub1 = np.zeros(k), np.zeros(k)
        self._tau_lim_base = robot.tau_max.copy()
        self._tau_lim = robot.tau_max.copy()
        self._structures: dict[JointSelection, _Structure] = {}
        self._last: tuple[JointSelection | None, _Structure | None] = (None, None)
        self._inputs_of: _Structure | None = None
        self._state_of: RobotState | None = None  # whose q, q̇, J̇q̇, A, h the assembly reads
        self._tau = np.zeros(self.k)
        self._neg_tau_lim = np.zeros(self.k)
        self._scratch = RobotState(robot)
        self.last_result: HqpResult | None = None
        self._new_backends()

    @property
    def compiled(self) -> bool:
        """True when the assembly runs as compiled C, False on CasADi's virtual machine."""
        return self._fun.compiled

    def _new_backends(self) -> None:
        self._b0, self._b1 = make_backend(self.backend_name), make_backend(self.backend_name)

    # ------------------------------------------------------------------ configuration
    @property
    def torque_scale(self) -> Array:
        """The per-joint torque-limit scale of :meth:`set_torque_scale` (the generic's)."""
        return self.generic.torque_scale

    def set_torque_scale(self, scale: ArrayLike) -> None:
        """Per-joint torque-limit scale in [0, 1] (:meth:`HierarchicalQP.set_torque_scale`)."""
        self.generic.set_torque_scale(scale)
        self._tau_lim_base[:] = self.generic.torque_scale * self.robot.tau_max
        self._inputs_of = None  # the closed form's torque limits change

    @property
    def takes_torque_demand(self) -> bool:
        return True

    def set_torque_demand(self, joint: int | None, torque: float = 0.0) -> None:
        """A torque demand on one actuated joint (:meth:`HierarchicalQP.set_torque_demand`);
        ticks with a demand are solved by the generic controller."""
        self.generic.set_torque_demand(joint, torque)

    def reset(self, q0: Array) -> None:
        """Forget the episode (the generic's :meth:`~HierarchicalQP.reset` too), after one
        throwaway tick at (q0, q̇ = 0, ẍ* = 0) with every joint actuated."""
        super().reset(q0)
        q = as_vector(q0, self.k, "q0")
        self.generic.reset(q)
        self._scratch.update(q, np.zeros(self.k))
        self.solve(self._scratch, np.zeros(3), JointSelection.full(self.k))
        self._new_backends()
        self.last_result = None

    # ------------------------------------------------------------------ problem building
    def _structure(self, act: JointSelection) -> _Structure:
        last_act, last = self._last
        if act is last_act and last is not None:  # the runner passes one object until a change
            return last
        sx = self._structures.get(act)
        if sx is not None:
            self._last = (act, sx)
            return sx
        if len(self._structures) >= 64:  # degraded scales make many selections: stay bounded
            self._structures.clear()
        k, ix = self.k, act.index
        n_f, n_l, n_u = ix.free.shape[0], ix.locked.shape[0], ix.actuated.shape[0]
        C, lo, hi = np.zeros((n_u, k)), np.zeros(n_u), np.zeros(n_u)
        A0, A1 = np.zeros((n_f + n_l, k)), np.zeros((n_f + n_l + 3, k))
        A0[n_f + np.arange(n_l), ix.locked] = A1[n_f + np.arange(n_l), ix.locked] = 1.0
        p0 = QpProblem(self._H0, self._g0, A0, np.zeros(n_f + n_l), C, lo, hi,
                       self._lb[:k], self._ub[:k])  # fmt: skip
        p1 = QpProblem(self._H1, self._g1, A1, np.zeros(n_f + n_l + 3), C, lo, hi,
                       self._lb1, self._ub1)  # fmt: skip
        v = np.full(k, np.inf) if self._speed is None else self._speed.speeds(act).copy()
        v[ix.locked] = np.inf  # q̈_L = 0 is an equality: no box
        covered = np.zeros(k)  # JointLimit: no box on failed joints (locked ones with the box)
        covered[ix.actuated if not self.settings.failed_joint_box else list(act.unlocked)] = 1.0
        free, locked = np.zeros(k), np.zeros(k)
        free[ix.free], locked[ix.locked] = 1.0, 1.0
        scale = np.where(act.mask, 1.0, act.torque_scale)
        sx = self._structures[act] = _Structure(p0, p1, v, covered, free, locked, scale, n_u == k)
        self._last = (act, sx)
        return sx

    def _evaluate(self, st: RobotState, xdd_star: Array, actuation: JointSelection) -> _Structure:
        """Evaluate the assembly at this state (both levels' data and their closed forms)."""
        sx = self._structure(actuation)
        if st is not self._state_of:  # read the state's own buffers (RobotState updates them
            f = self._fun  # in place) rather than copies of them
            for i, array in ((0, st.q), (1, st.qd), (4, st.Jdqd), (11, st.h)):
                f.share_input(i, array)
            f.share_input(10, st.A.reshape(-1))  # symmetric: row-major order is column-major
            self._gfs.share_input(0, st.q)
            self._gfs.share_input(1, st.qd)
            self._state_of = st
        self._xdd[:] = xdd_star
        np.copyto(self._J, st.J.T)
        self._gfs.evaluate()  # into the assembly's shared inputs
        if sx is not self._inputs_of:  # the inputs an actuation (and the torque scale) fix
            self._v_in[:] = sx.v
            self._covered_in[:] = sx.covered
            self._free_in[:] = sx.free
            self._locked_in[:] = sx.locked
            self._tau_lim_in[:] = self._torque_limits(actuation)
            self._scale_in[:] = sx.scale
            self._inputs_of = sx
        self._fun.evaluate()
        return sx

    def _torque_limits(self, actuation: JointSelection) -> Array:
        """τ_lim of the actuated joints (the torque scales applied), into a preallocated array."""
        tau_lim = self._tau_lim
        if actuation.scale:
            np.multiply(self._tau_lim_base, actuation.torque_scale, out=tau_lim)
        else:
            tau_lim[:] = self._tau_lim_base
        return tau_lim

    def _fill_rows(self, st: RobotState, actuation: JointSelection, sx: _Structure) -> None:
        """Fill both levels' actuation rows for the QP solver; the GFS level's J q̈ = J q̈₀ and
        its box's widening to q̈₀ wait for the hand level's q̈₀."""
        tau_lim = self._torque_limits(actuation)
        ix = actuation.index
        n_f, p0, p1 = ix.free.shape[0], sx.p0, sx.p1
        if n_f:
            np.take(st.A, ix.free, axis=0, out=p0.A[:n_f], mode="clip")
            p1.A[:n_f] = p0.A[:n_f]
            np.negative(st.h[ix.free], out=p0.b[:n_f])
            p1.b[:n_f] = p0.b[:n_f]
        np.negative(tau_lim, out=self._neg_tau_lim)
        if sx.full:
            np.copyto(p0.C, st.A)
            np.subtract(self._neg_tau_lim, st.h, out=p0.l)
            np.subtract(tau_lim, st.h, out=p0.u)
        else:
            U = ix.actuated
            st.A.take(U, axis=0, out=p0.C, mode="clip")
            h_U = st.h[U]
            np.subtract(self._neg_tau_lim[U], h_U, out=p0.l)
            np.subtract(tau_lim[U], h_U, out=p0.u)

    def _command(self, st: RobotState, z: Array, act: JointSelection) -> tuple[Array, Array]:
        """(q̈, τ) of a solution, as :func:`~.solver.joint_command` (z finite here): Γ = A q̈ + h,
        0 on the failed joints, within ±τ_lim, divided by the torque scale."""
        tau = self._tau
        np.matmul(st.A, z, out=tau)
        tau += st.h
        if act.failed:
            tau[act.index.failed] = 0.0
        np.maximum(tau, self._neg_tau_lim, out=tau)
        np.minimum(tau, self._tau_lim, out=tau)
        if act.scale:
            U = act.index.actuated
            tau[U] /= act.torque_scale[U]
        return z.copy(), tau.copy()

    # ------------------------------------------------------------------ solving
    def _generic(
        self, st: RobotState, xdd: Array, act: JointSelection, budget: int, used: int, t0: int
    ) -> HqpResult:
        res = self.generic.solve(st, xdd, act, budget)
        res = dataclasses.replace(
            res, iterations=res.iterations + used, total_us=(time.perf_counter_ns() - t0) / 1e3
        )
        self.last_result = res
        return res

    def _closed_level(self, i: int) -> LevelResult:
        """Level i's result when its closed form is its optimum."""
        residual = float(self._closed[self._residual_at + i])
        return LevelResult(self._level_names[i], True, QpStatus.SOLVED, residual, 0, 0.0, True)

    def _closed_form_result(self, t0: int) -> HqpResult:
        """The tick's result when both levels' closed forms are their optima (no QP solved)."""
        levels = [self._closed_level(0), self._closed_level(1)]
        res = HqpResult(
            found=True,
            status=HqpStatus.SOLVED,
            fallback_level=None,
            qdd=self._closed_z1.copy(),
            tau=self._closed_tau.copy(),
            levels=levels,
            limit_slack=0.0,
            total_us=(time.perf_counter_ns() - t0) / 1e3,
            iterations=0,
        )
        self.last_result = res
        return res

    def solve(self, st: RobotState, xdd_star: Array, actuation: JointSelection) -> HqpResult:
        """Both levels at the current state; never raises (module docstring)."""
        t0 = time.perf_counter_ns()
        budget = self.generic.iteration_budget
        if self.generic.demand.joint is not None:
            return self._generic(st, xdd_star, actuation, budget, 0, t0)
        sx = self._evaluate(st, xdd_star, actuation)
        closed = self.closed_form and self._closed[0] == 1.0
        if closed and self._closed[1] == 1.0:
            return self._closed_form_result(t0)
        self._fill_rows(st, actuation, sx)
        k, n_eq = self.k, sx.p1.A.shape[0]
        names = self._level_names
        if closed:  # the hand level in closed form, the GFS level by the solver
            z0, iterations0 = self._closed_z0, 0
        else:
            # finite hand data mean a finite q (through J), q̇ and ẍ*, so boxes without NaN
            if not math.isfinite(float(_sum(self._level0))) or (sx.p0.lb > sx.p0.ub).any():
                return self._generic(st, xdd_star, actuation, budget, 0, t0)
            sol0 = self._b0.solve(sx.p0, _outer_limit(self._b0, budget))
            if not sol0.found:
                remaining = budget - sol0.iterations
                return self._generic(st, xdd_star, actuation, remaining, sol0.iterations, t0)
            z0, iterations0 = sol0.z, sol0.iterations
        remaining = budget - iterations0
        sx.p1.A[n_eq - 3 :] = st.J
        achieved = np.matmul(st.J, z0, out=sx.p1.b[n_eq - 3 :])
        if closed:
            levels = [self._closed_level(0)]
        else:
            err0 = achieved - self._d0
            levels = [LevelResult(names[0], True, sol0.code, math.sqrt(float(err0 @ err0)),
                                  sol0.iterations, sol0.solve_us)]  # fmt: skip
        if not math.isfinite(float(_sum(self._level1))):
            sol1 = QpSolution(False, "not finite", np.zeros(k), code=QpStatus.NOT_FINITE)
        elif remaining <= 0:
            sol1 = QpSolution(False, "budget spent", np.zeros(k), code=QpStatus.MAX_ITER)
        else:
            np.minimum(self._lb[k:], z0, out=self._lb1)
            np.maximum(self._ub[k:], z0, out=self._ub1)
            sol1 = self._b1.solve(sx.p1, _outer_limit(self._b1, remaining))
        status, fallback, z = HqpStatus.SOLVED, None, sol1.z
        if sol1.found:
            err1 = self._G @ z - self._c
            levels.append(LevelResult(names[1], True, sol1.code, math.sqrt(float(err1 @ err1)),
                                      sol1.iterations, sol1.solve_us))  # fmt: skip
        else:
            levels.append(LevelResult(names[1], False, sol1.code, math.nan, sol1.iterations,
                                      sol1.solve_us))  # fmt: skip
            status, fallback, z = HqpStatus.LOWER_LEVEL_FALLBACK, names[1], z0
        qdd, tau = self._command(st, z, actuation)
        res = HqpResult(
            found=sol1.found,
            status=status,
            fallback_level=fallback,
            qdd=qdd,
            tau=tau,
            levels=levels,
            limit_slack=0.0,
            total_us=(time.perf_counter_ns() - t0) / 1e3,
            iterations=iterations0 + sol1.iterations,
        )
        self.last_result = res
        return res

    def compute(
        self, st: RobotState, ref: TaskReference, actuation: JointSelection, t: float
    ) -> NDArray[np.float64]:
        xdd = self.task_acceleration(st, ref)
        res = self.solve(st, xdd, actuation)
        self.tau[:] = res.tau
        return self.tau
