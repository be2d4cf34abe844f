"""The backends that solve a :class:`~ftc_opt.qp.problem.QpProblem`:

* ``proxsuite`` (default): a persistent ``proxsuite.proxqp.dense.QP`` per problem structure,
  updated in place and warm-started from its previous result; box constraints native.
* any solver of ``qpsolvers`` by name (``daqp``, ``osqp``, ``proxqp``, ...), through
  ``qpsolvers.solve_problem``.

Backends never raise on an infeasible or failed solve: they return a :class:`QpSolution` whose
``found`` is False and whose ``status`` says why.

Reproducibility: proxsuite ships three builds of its extension (AVX-512, AVX2 and a portable
SSE2 one) and its ``__init__`` loads the widest the CPU supports. In the AVX builds the result
of a solve depends on where the solver's own work buffers lie in memory: the same sequence of
problems, from the same input bytes at the same input alignment (C or Fortran order), gives
different solutions in different processes and in repeated runs within one process, and a
first differing bit grows over the warm-started solves into different trajectories. The likely
mechanism is Eigen's vectorised loops, which peel scalar iterations up to the first 32/64-byte
boundary of their operand, so that the summation order follows ``malloc``'s placement (glibc
guarantees 16 bytes). The portable build uses 16-byte packets, which every allocation
satisfies, and gives identical results whatever the placement; it is also faster on the small
problems of this package (about 250 µs instead of 450 µs per solve when replaying the HQP
levels of a humanoid-arm episode). :func:`_import_proxsuite` therefore loads the portable
build; :data:`PROXSUITE_BUILD` names the build in use and :func:`proxsuite_is_reproducible`
says whether it is the portable one (it is not when ``proxsuite`` or ``qpsolvers`` was
imported before this module).
"""

from __future__ import annotations

import importlib
import sys
import time
import types
import warnings
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import UnknownNameError
from .problem import QpProblem, QpSolution, QpStatus

Array = NDArray[np.float64]

_PORTABLE_BUILD = "proxsuite.proxsuite_pywrap"


def _import_proxsuite() -> types.ModuleType:
    """Import proxsuite so that it loads its portable (placement-independent) build.

    proxsuite's ``__init__`` picks the build by asking ``proxsuite.instructionset`` for AVX2 and
    AVX-512 support; a stand-in module answering "no" is registered for the duration of the
    import only, so later imports of ``proxsuite.instructionset`` get the real one. The builds
    cannot coexist in one process (they register the same nanobind types, and a second
    registration aborts the interpreter), so when proxsuite is already imported its build is
    kept and a :class:`RuntimeWarning` says that solves will not be reproducible.
    """
    module: types.ModuleType
    if "proxsuite" in sys.modules:
        module = sys.modules["proxsuite"]
    else:
        stub = types.ModuleType("proxsuite.instructionset")
        stub.__getattr__ = lambda name: lambda: False  # type: ignore[method-assign]
        sys.modules["proxsuite.instructionset"] = stub
        try:
            module = importlib.import_module("proxsuite")
        finally:
            if sys.modules.get("proxsuite.instructionset") is stub:
                del sys.modules["proxsuite.instructionset"]
            if getattr(sys.modules.get("proxsuite"), "instructionset", None) is stub:
                delattr(sys.modules["proxsuite"], "instructionset")
    build = getattr(getattr(module, "_submodule", None), "__name__", "unknown")
    if build != _PORTABLE_BUILD:
        warnings.warn(
            f"proxsuite was imported before ftc_opt.qp and uses its {build} build, whose results "
            "depend on memory placement: QP solves are not reproducible bit for bit. Import "
            "ftc_opt.qp (or any ftc_opt controller) before proxsuite or qpsolvers.",
            RuntimeWarning,
            stacklevel=2,
        )
    return module


proxsuite = _import_proxsuite()
PROXSUITE_BUILD: str = getattr(getattr(proxsuite, "_submodule", None), "__name__", "unknown")
"""Name of the proxsuite extension module in use (see the module docstring)."""

# qpsolvers imports proxsuite when it is imported, so it must come after _import_proxsuite.
import qpsolvers  # noqa: E402


def proxsuite_is_reproducible() -> bool:
    """True when the portable proxsuite build is in use, so solves are bit-reproducible."""
    return PROXSUITE_BUILD == _PORTABLE_BUILD


class QpBackend:
    """Interface of QP backends; one instance per problem structure (for warm starts)."""

    name = "backend"

    def solve(self, problem: QpProblem, max_iter: int | None = None) -> QpSolution:
        """Solve ``problem``; ``max_iter`` overrides the backend's outer-iteration limit for
        this solve (backends without one ignore it)."""
        raise NotImplementedError


_SOLVED = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
_PROX_CODES = {
    _SOLVED: QpStatus.SOLVED,
    proxsuite.proxqp.QPSolverOutput.PROXQP_MAX_ITER_REACHED: QpStatus.MAX_ITER,
    proxsuite.proxqp.QPSolverOutput.PROXQP_PRIMAL_INFEASIBLE: QpStatus.PRIMAL_INFEASIBLE,
    proxsuite.proxqp.QPSolverOutput.PROXQP_DUAL_INFEASIBLE: QpStatus.DUAL_INFEASIBLE,
}
_STATUS_NAMES = {v: k for k, v in proxsuite.proxqp.QPSolverOutput.__members__.items()}


class ProxsuiteBackend(QpBackend):
    """Persistent proxsuite dense solver, re-initialised only when the structure changes."""

    name = "proxsuite"

    def __init__(self, eps_abs: float = 1e-7, max_iter: int = 100, max_iter_in: int = 15) -> None:
        self.eps_abs = eps_abs
        self.max_iter = max_iter
        self.max_iter_in = max_iter_in
        self._qp: Any = None  # proxsuite.proxqp.dense.QP (the build is chosen at import)
        self._settings: Any = None  # its settings, held to set max_iter without a lookup
        self._limit = -1  # the max_iter its settings hold
        self._shape: tuple[int, int, int] | None = None

    def _make(self, p: QpProblem) -> Any:
        qp = proxsuite.proxqp.dense.QP(p.n, p.A.shape[0], p.C.shape[0], True)
        s = qp.settings
        s.eps_abs = self.eps_abs
        s.eps_rel = 0.0
        # Both loops are bounded: proxsuite's inner (semi-smooth Newton) iterations default to
        # 1500 per outer iteration, so an ill-posed level could take 10⁶ iterations (seconds).
        s.max_iter = self.max_iter
        s.max_iter_in = self.max_iter_in
        s.verbose = False
        s.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        s.primal_infeasibility_solving = False
        # After the levels above are kept as equalities the feasible set of a level can be a
        # single point; proxsuite's default infeasibility test (1e-4) then fires on feasible
        # problems, so infeasibility is only declared when unmistakable.
        s.eps_primal_inf = 1e-12
        s.eps_dual_inf = 1e-12
        # Without the duality-gap test "solved" can be 1e-3 away from the optimum.
        s.check_duality_gap = True
        s.eps_duality_gap_abs = 1e-6
        s.eps_duality_gap_rel = 1e-6
        qp.init(p.H, p.g, p.A, p.b, p.C, p.l, p.u, p.lb, p.ub)
        self._settings = s
        self._limit = s.max_iter
        return qp

    def solve(self, problem: QpProblem, max_iter: int | None = None) -> QpSolution:
        t0 = time.perf_counter_ns()
        shape = (problem.n, problem.A.shape[0], problem.C.shape[0])
        qp = self._qp
        if qp is None or shape != self._shape:
            qp = self._qp = self._make(problem)
            self._shape = shape
        else:
            has_c = shape[2] > 0
            qp.update(
                problem.H,
                problem.g,
                problem.A,
                problem.b,
                problem.C if has_c else None,
                problem.l if has_c else None,
                problem.u if has_c else None,
                problem.lb,
                problem.ub,
                update_preconditioner=False,
            )
        limit = self.max_iter if max_iter is None else max(1, int(max_iter))
        if limit != self._limit:
            self._settings.max_iter = self._limit = limit
        qp.solve()
        res = qp.results
        info = res.info
        status = info.status
        z = np.array(res.x)
        if status == _SOLVED:
            ok, code, name = True, QpStatus.SOLVED, "PROXQP_SOLVED"
            if not np.isfinite(z).all():
                ok, code = False, QpStatus.NOT_FINITE
        else:
            ok = False
            code = _PROX_CODES.get(status, QpStatus.FAILED)
            name = _STATUS_NAMES.get(status, "unknown")
        if not ok:
            self._qp = None  # a failed solve leaves a poor iterate: start the next one cold
        return QpSolution(
            found=ok,
            status=name,
            z=z,
            iterations=int(info.iter),
            solve_us=(time.perf_counter_ns() - t0) / 1e3,
            code=code,
        )


class QpsolversBackend(QpBackend):
    """Any ``qpsolvers`` solver by name (stateless; no warm start)."""

    def __init__(self, solver: str, **options: Any) -> None:
        if solver not in qpsolvers.available_solvers:
            raise UnknownNameError("QP solver", solver, available_backends())
        self.name = solver
        self.options = options

    def solve(self, problem: QpProblem, max_iter: int | None = None) -> QpSolution:
        t0 = time.perf_counter_ns()
        qpp = qpsolvers.Problem(
            problem.H,
            problem.g,
            np.vstack([problem.C, -problem.C]) if problem.C.shape[0] else None,
            np.concatenate([problem.u, -problem.l]) if problem.C.shape[0] else None,
            problem.A if problem.A.shape[0] else None,
            problem.b if problem.A.shape[0] else None,
            problem.lb,
            problem.ub,
        )
        try:
            sol = qpsolvers.solve_problem(qpp, solver=self.name, **self.options)
        except Exception as exc:  # a backend crashing must not crash the control loop
            return QpSolution(False, f"error: {exc}", np.zeros(problem.n), code=QpStatus.FAILED)
        z = sol.x if sol.x is not None else np.full(problem.n, np.nan)
        finite = bool(np.all(np.isfinite(z)))
        found = bool(sol.found) and finite
        if found and problem.violation(z) > 1e-5:
            found = False
        code = QpStatus.SOLVED if found else QpStatus.FAILED
        if sol.found and not finite:
            code = QpStatus.NOT_FINITE
        return QpSolution(
            found=found,
            status="solved" if found else "not found",
            z=np.asarray(z, dtype=float),
            solve_us=(time.perf_counter_ns() - t0) / 1e3,
            code=code,
        )


def available_backends() -> list[str]:
    """Names accepted by :func:`make_backend`: ``proxsuite`` and the installed qpsolvers."""
    return ["proxsuite", *sorted(qpsolvers.available_solvers)]


def make_backend(name: str) -> QpBackend:
    """Backend by name (see :func:`available_backends`)."""
    if name == "proxsuite":
        return ProxsuiteBackend()
    if name in qpsolvers.available_solvers:
        opts: dict[str, Any] = {}
        if name == "osqp":
            opts = {"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": 20000, "polish": True}
        elif name == "proxqp":
            opts = {
                "eps_abs": 1e-7,
                "eps_rel": 0.0,
                "max_iter": 1000,
                "check_duality_gap": True,
                "eps_duality_gap_abs": 1e-6,
                "eps_duality_gap_rel": 1e-6,
            }
        return QpsolversBackend(name, **opts)
    raise UnknownNameError("QP solver", name, available_backends())
