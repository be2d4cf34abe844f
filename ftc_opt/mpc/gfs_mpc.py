""":class:`GfsMPC`: the MPC of the predicted GFS, composed of a problem description
(:mod:`~ftc_opt.mpc.problem`), its transcription (:mod:`~ftc_opt.mpc.transcription`), a solver
of the registry (:mod:`~ftc_opt.mpc.solvers`) and a warm start (:mod:`~ftc_opt.mpc.warm_start`).
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_vector
from ..compiled import Mode
from ..control import TaskGains
from ..errors import MpcConfigError, ShapeError
from ..indices import GfsIndex
from ..model.robot import RobotModel
from ..model.selection import JointSelection
from ..model.symbolic import SymbolicDynamics
from ..trajectories import TaskReference, Trajectory
from .bounds import nlp_bounds
from .guesses import hold_guess, rollout_guess
from .layout import DecisionLayout
from .problem import GfsState, MpcConstraints, MpcWeights, check_fail_from, gfs_problem
from .reference import Extrapolation, check_extrapolation, reference_samples
from .result import RTI_ACCEPTED, MpcResult, MpcStatus
from .solvers import SolverSettings, build_solver, solver_spec
from .stage import Formulation, stage_functions
from .transcription import MultipleShooting, read_out
from .warm_start import WarmStart

Array = NDArray[np.float64]


class GfsMPC:
    """Short-horizon MPC minimising the predicted GFS (see :mod:`ftc_opt.mpc`).

    Args:
        robot: the arm.
        anticipated: failure-anticipated joints of the GFS (names or indices), i.e. Š.
        N: number of steps (2-50; 10-20 in use).
        dt: step length Δt in s (0.005-0.1; 0.01-0.05 in use).
        solver: one of :data:`~ftc_opt.mpc.SOLVERS` (see :func:`~ftc_opt.mpc.available_solvers`).
        rti: one SQP iteration per call (real-time iteration); SQP solvers only.
        weights: :class:`~ftc_opt.mpc.MpcWeights`.
        gains: PD gains of ẍ* (default k_p = 400, k_v = 40).
        gfs_weight: W_𝓕 (3 x 3 PSD), default identity; ignored when ``gfs_index`` is given.
        formulation: ``"inverse"`` (controls q̈, torque as an expression; default) or
            ``"forward"`` (controls Γ, q̈ from the Cholesky solve).
        gfs_state: where the running 𝓕 terms are evaluated: ``"predicted"`` (default) at
            (q_k, q̇_k, ẍ*_k); ``"rest"`` at (q_k, 0, ẍ_d,k), the predicted postures judged at
            rest for the planned task acceleration (see :mod:`ftc_opt.mpc.problem`).
            :attr:`MpcResult.gfs` is always the predicted one.
        extrapolation: how a single :class:`TaskReference` is extended over the horizon
            (see :meth:`reference_samples`); a :class:`Trajectory` is sampled instead.
        fail_from: if given, the anticipated joints also have zero torque from step
            ``fail_from`` (0 … N−1) on ("what if it fails now"); can be overridden per call.
        limit_margin: m of the position bounds q_min + m ≤ q ≤ q_max − m, rad.
        max_velocity: optional cap (rad/s) on the planned joint speeds, on top of v_max.
        zero_torque_band: the zero torque of a failed joint is imposed as |Γ_i| ≤ band (N m) in
            the inverse form (an interior-point QP solver stalls on a general constraint of zero
            width); controllers zero that torque exactly anyway. 0 imposes Γ_i = 0.
        acceleration_limit: bound on |q̈| (rad/s²) of the inverse form (keeps the QPs bounded;
            the torque limits are the physical bound).
        max_iter: iteration limit of a full solve (ignored with ``rti``); default 200 for the
            interior-point solvers, 30 for SQP.
        tol: convergence tolerance: ipopt/fatrop ``tol`` (default 1e-8); ``sqp-*``: ``tol_du``,
            the stationarity of the Lagrangian (default 1e-4; primal tolerance 1e-8); ``gn-*``:
            the relative merit decrease of a full step (default 1e-6, see
            :class:`~ftc_opt.mpc.GaussNewtonSqp`).
        levenberg: μ of the Levenberg-Marquardt term μ I added to the Gauss-Newton Hessian of
            the SQP subproblems (changes the steps, not the solution).
        mode: ``"auto"`` (compile the stage functions to C if a compiler exists), ``"c"``
            (require it) or ``"vm"`` (CasADi's virtual machine).
        dynamics: a shared :class:`SymbolicDynamics` (building one costs ~50 ms).
        gfs_index: a shared :class:`GfsIndex` (its joints must be ``anticipated``).
        solver_options: extra options merged into the nlpsol options.

    Attributes: :attr:`problem` (the :class:`~ftc_opt.mpc.problem.OptimalControlProblem`),
    :attr:`transcription` (its :class:`~ftc_opt.mpc.transcription.MultipleShooting`),
    :attr:`layout`, :attr:`solver` (the :class:`~ftc_opt.mpc.solvers.SolverSpec`),
    :attr:`warm_start`, :attr:`last_result`.

    Raises:
        UnknownNameError: unknown solver (lists the valid ones) or unknown formulation.
        MpcConfigError: N, Δt, weights, ``fail_from`` or ``rti`` out of range.
        SelectionError / UnknownJointError: bad anticipated joints.
    """

    def __init__(
        self,
        robot: RobotModel,
        anticipated: Iterable[str | int],
        N: int = 10,
        dt: float = 0.05,
        solver: str = "ipopt",
        rti: bool = False,
        *,
        weights: MpcWeights | None = None,
        gains: TaskGains | None = None,
        gfs_weight: ArrayLike | None = None,
        formulation: Formulation = "inverse",
        gfs_state: GfsState = "predicted",
        extrapolation: Extrapolation = "acceleration",
        fail_from: int | None = None,
        limit_margin: float = 0.02,
        max_velocity: float | None = None,
        acceleration_limit: float = 500.0,
        zero_torque_band: float = 1e-6,
        max_iter: int | None = None,
        tol: float | None = None,
        levenberg: float = 1e-6,
        mode: Mode = "auto",
        dynamics: SymbolicDynamics | None = None,
        gfs_index: GfsIndex | None = None,
        solver_options: dict[str, Any] | None = None,
    ) -> None:
        self.solver = solver_spec(solver, rti)
        self.extrapolation: Extrapolation = check_extrapolation(extrapolation)
        self.settings = SolverSettings(tol, max_iter, bool(rti), float(levenberg)).validate()
        self.weights = (weights or MpcWeights()).validate()
        self.dynamics = dynamics or (gfs_index.dynamics if gfs_index else SymbolicDynamics(robot))
        self.gfs = gfs_index or GfsIndex(
            robot, list(anticipated), weight=gfs_weight, mode="vm", dynamics=self.dynamics
        )
        want = tuple(sorted(robot.joint_indices(list(anticipated))))
        if want != self.gfs.selection.failed:
            raise MpcConfigError(
                f"gfs_index guards joints {self.gfs.selection.failed}, not the anticipated {want}"
            )
        constraints = MpcConstraints(
            float(limit_margin),
            None if max_velocity is None else float(max_velocity),
            float(acceleration_limit),
            float(zero_torque_band),
            fail_from,
        )
        self.problem = gfs_problem(
            robot,
            self.gfs,
            self.dynamics,
            N,
            dt,
            self.weights,
            formulation=formulation,
            gfs_state=gfs_state,
            gains=gains or TaskGains(),
            constraints=constraints,
        )
        ocp, con = self.problem, self.problem.constraints
        self.robot, self.k, self.N, self.dt = robot, ocp.k, ocp.N, ocp.dt
        self.formulation: Formulation = ocp.formulation
        self.gfs_state: GfsState = ocp.gfs_state
        self.gains = ocp.gains
        self.limit_margin, self.max_velocity = con.limit_margin, con.max_velocity
        self.acceleration_limit = con.acceleration_limit
        self.zero_torque_band = con.zero_torque_band
        self.solver_name, self.rti = self.solver.name, self.settings.rti
        self.tol, self.max_iter, self.levenberg = tol, max_iter, self.settings.levenberg
        self.anticipated = self.gfs.selection
        self.fail_from = check_fail_from(fail_from, ocp.N)
        stage = stage_functions(robot, self.dynamics, self.gfs, formulation, mode)
        self.compiled = stage.compiled
        self.transcription = MultipleShooting(self.problem, stage, self.solver.defect_sign)
        self.layout: DecisionLayout = self.transcription.layout
        self.nlp = self.transcription.nlp
        self.nx, self.nu, self.nw = self.layout.nx, self.layout.nu, self.layout.nw
        self.n_path, self.ng, self.np_ = self.transcription.n_path, self.nlp.ng, self.nlp.np_
        self.f_fun, self.g_fun, self.readout = self.nlp.f, self.nlp.g, self.nlp.readout
        self._solver = build_solver(self.solver, self.nlp, self.settings, solver_options)
        self.warm_start = WarmStart(self.layout, self.dt)
        self.last_result: MpcResult | None = None

    # ------------------------------------------------------------------ inputs
    def node_times(self, t: float = 0.0) -> Array:
        """Times of the nodes, t + k Δt (s), k = 0 … N."""
        return np.asarray(float(t) + self.dt * np.arange(self.N + 1), dtype=np.float64)

    def reference_samples(
        self, reference: Trajectory | TaskReference | ArrayLike, t: float = 0.0
    ) -> Array:
        """The (N+1, 9) samples [x_d, ẋ_d, ẍ_d] at the node times
        (:func:`~ftc_opt.mpc.reference.reference_samples` with this MPC's ``extrapolation``)."""
        return reference_samples(reference, self.N, self.dt, t, self.extrapolation)

    def _actuation(self, actuation: JointSelection | Iterable[str | int] | None) -> JointSelection:
        if actuation is None:
            return JointSelection.full(self.k)
        if isinstance(actuation, JointSelection):
            if actuation.k != self.k:
                raise ShapeError(f"actuation selection is for {actuation.k} joints, not {self.k}")
            return actuation
        return JointSelection.of(self.robot, list(actuation))

    def parameters(self, ref: Array, actuation: JointSelection | None = None) -> Array:
        """The NLP's parameter vector p (:meth:`MultipleShooting.parameters`)."""
        return self.transcription.parameters(ref, actuation)

    def bounds(
        self, q0: Array, qd0: Array, actuation: JointSelection, fail_from: int | None
    ) -> tuple[Array, Array, Array, Array]:
        """(lbw, ubw, lbg, ubg) (:func:`~ftc_opt.mpc.bounds.nlp_bounds`)."""
        return nlp_bounds(self.problem, self.layout, q0, qd0, actuation, fail_from)

    def hold_guess(self, q0: Array, qd0: Array) -> Array:
        """Initial guess "holding still" (:func:`~ftc_opt.mpc.guesses.hold_guess`)."""
        return hold_guess(self.problem, self.layout, q0, qd0)

    def rollout_guess(
        self, q0: Array, qd0: Array, actuation: JointSelection, fail_from: int | None = None
    ) -> Array:
        """Dynamically consistent initial guess (:func:`~ftc_opt.mpc.guesses.rollout_guess`):
        a good cold start after a failure, when "holding still" is far from what the free
        joint will do."""
        return rollout_guess(self.problem, self.layout, q0, qd0, actuation, fail_from)

    def reset(self) -> None:
        """Forget the warm start (the next solve starts from :meth:`rollout_guess`)."""
        self.warm_start.clear()
        self.last_result = None

    # ------------------------------------------------------------------ solving
    def solve(
        self,
        q: ArrayLike,
        qd: ArrayLike,
        reference: Trajectory | TaskReference | ArrayLike,
        actuation: JointSelection | Iterable[str | int] | None = None,
        t: float | None = None,
        *,
        fail_from: int | None = None,
        warm_start: bool = True,
        initial_guess: ArrayLike | None = None,
    ) -> MpcResult:
        """Solve the OCP from (q, q̇) at time t; never raises on solver failure.

        Args:
            q, qd: current joint positions (rad) and velocities (rad/s).
            reference: a :class:`Trajectory` (sampled at t + k Δt), a :class:`TaskReference`
                (extrapolated), or (N+1, 9) / (N+1, 3) samples (see :meth:`reference_samples`).
            actuation: joints without torque now (a :class:`JointSelection`, names/indices, or
                None for full actuation).
            t: current time in s (default 0; used to sample a trajectory and to shift the warm
                start by the time elapsed since the previous call; without it the shift is Δt).
            fail_from: override of the constructor's ``fail_from`` for this call.
            warm_start: start from the shifted previous solution when there is one.
            initial_guess: an explicit w (overrides the warm start).

        Raises (bad input only): ShapeError / NonFiniteError, SelectionError, MpcConfigError.
        """
        t0 = time.perf_counter()
        nx = self.nx
        q0 = as_vector(q, self.k, "q")
        qd0 = as_vector(qd, self.k, "qd")
        ref = self.reference_samples(reference, 0.0 if t is None else t)
        sel = self._actuation(actuation)
        ff = self.fail_from if fail_from is None else check_fail_from(fail_from, self.N)
        lbw, ubw, lbg, ubg = self.bounds(q0, qd0, sel, ff)
        p = self.parameters(ref, sel)
        lam_g0: Array | None = None
        lam_x0: Array | None = None
        if initial_guess is not None:
            w0 = as_vector(initial_guess, self.nw, "initial_guess").copy()
        else:
            ws = self.warm_start
            shifted = ws.shifted(ws.elapsed(t)) if warm_start and ws.w is not None else None
            if shifted is None:
                w0 = self.rollout_guess(q0, qd0, sel, ff)
            else:
                w0, lam_g0, lam_x0 = shifted
        w0[:nx] = lbw[:nx]
        w0 = np.clip(w0, lbw, ubw)
        args: dict[str, Any] = {"x0": w0, "p": p, "lbx": lbw, "ubx": ubw, "lbg": lbg, "ubg": ubg}
        if lam_g0 is not None and lam_x0 is not None:
            args["lam_g0"] = lam_g0
            args["lam_x0"] = lam_x0
        lam_g: Array | None
        lam_x: Array | None
        try:
            sol = self._solver(**args)
            stats = self._solver.stats()  # type: ignore[attr-defined]
            w = np.asarray(sol["x"], dtype=float).ravel()
            objective = float(sol["f"])
            lam_g = np.asarray(sol["lam_g"], dtype=float).ravel()
            lam_x = np.asarray(sol["lam_x"], dtype=float).ravel()
            status = str(stats.get("return_status", "unknown"))
            iterations = int(stats.get("iter_count", 0))
            code = self.solver.status(stats)
        except RuntimeError as exc:  # CasADi raises RuntimeError from inside the plugins
            w, objective, lam_g, lam_x = w0, float("nan"), None, None
            status, iterations = f"exception: {exc}".splitlines()[0][:200], 0
            code = MpcStatus.ERROR
        finite = bool(np.all(np.isfinite(w)))
        if self.rti:
            found = finite and iterations >= 1 and code in RTI_ACCEPTED
        else:
            found = finite and code is MpcStatus.SOLVED
        if not finite:
            w = w0
            code = MpcStatus.NOT_FINITE
        gains = np.array([self.gains.kp, self.gains.kv])
        res = read_out(self.transcription, w, p, gains, (lbw, ubw, lbg, ubg), objective)
        res.found, res.status, res.iterations, res.code = found, status, iterations, code
        res.t = self.node_times(0.0 if t is None else t)
        res.solve_ms = (time.perf_counter() - t0) * 1e3
        # warm start from any finite iterate of a completed iteration (the line search keeps the
        # merit decreasing, so later calls continue converging); not after a failed QP
        keep = finite and code not in (MpcStatus.QP_FAILED, MpcStatus.ERROR)
        if keep and np.isfinite(res.objective):
            self.warm_start.store(w, lam_g, lam_x, 0.0 if t is None else float(t))
        else:
            self.warm_start.clear()
        self.last_result = res
        return res

    def objective(
        self, w: ArrayLike, reference: Trajectory | TaskReference | ArrayLike, t: float = 0.0
    ) -> float:
        """Objective value of a decision vector w (e.g. of :meth:`hold_guess`)."""
        p = self.parameters(self.reference_samples(reference, t))
        return float(self.nlp.f(as_vector(w, self.nw, "w"), p))

    def predicted_gfs(
        self, w: ArrayLike, reference: Trajectory | TaskReference | ArrayLike, t: float = 0.0
    ) -> Array:
        """Predicted 𝓕 at the N+1 nodes of a decision vector w."""
        p = self.parameters(self.reference_samples(reference, t))
        gains = np.array([self.gains.kp, self.gains.kv])
        out = self.nlp.readout(as_vector(w, self.nw, "w"), p, gains)
        return np.asarray(out[0], dtype=float).ravel()
