"""QP backends: optima known by construction (KKT), infeasibility, names, shapes."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest
import qpsolvers

from ftc_opt.errors import ShapeError, UnknownNameError
from ftc_opt.qp import (
    ProxsuiteBackend,
    QpProblem,
    QpsolversBackend,
    available_backends,
    make_backend,
)

BACKENDS = available_backends()


def kkt_problem(
    seed: int, n: int = 8, equalities: bool = True, inequalities: bool = True
) -> tuple[QpProblem, np.ndarray]:
    """A strictly convex QP whose unique optimum z* is chosen first.

    Pick z*, make some constraints active at z* (one inequality at its upper side, one at its
    lower side, one box variable at each bound) and the rest inactive with slack 1, pick
    multipliers of the right sign (strictly positive on the active ones), and set
    g = −(H z* + Aᵀ y + Cᵀ ν + μ) so that z* satisfies the KKT conditions: with H ≻ 0 it is the
    only optimum.
    """
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(n, n))
    H = M @ M.T + np.eye(n)
    z = rng.normal(size=n)
    n_eq, n_in = (2 if equalities else 0), (3 if inequalities else 0)
    A = rng.normal(size=(n_eq, n))
    y = rng.normal(size=n_eq)
    C = rng.normal(size=(n_in, n))
    cz = C @ z
    lo, hi = cz - 1.0, cz + 1.0
    nu = np.zeros(n_in)
    if inequalities:
        hi[0], nu[0] = cz[0], rng.uniform(0.5, 2.0)  # upper side active
        lo[1], nu[1] = cz[1], -rng.uniform(0.5, 2.0)  # lower side active
    lb, ub = z - 1.0, z + 1.0
    mu = np.zeros(n)
    lb[0], mu[0] = z[0], -rng.uniform(0.5, 2.0)  # at its lower bound
    ub[1], mu[1] = z[1], rng.uniform(0.5, 2.0)  # at its upper bound
    g = -(H @ z + A.T @ y + C.T @ nu + mu)
    return QpProblem(H, g, A, A @ z, C, lo, hi, lb, ub), z


def _solve(backend_name: str, problem: QpProblem):
    with warnings.catch_warnings():  # osqp warns about dense input and failed solves
        warnings.simplefilter("ignore")
        return make_backend(backend_name).solve(problem)


STRUCTURES = [(True, True), (False, True), (True, False)]


@pytest.mark.parametrize("equalities, inequalities", STRUCTURES)
@pytest.mark.parametrize("backend", BACKENDS)
def test_backend_finds_the_constructed_optimum(
    backend: str, equalities: bool, inequalities: bool
) -> None:
    """Every backend maps every block correctly (signs, two-sided rows, boxes, empty blocks)."""
    for seed in range(4):
        prob, z_star = kkt_problem(seed, equalities=equalities, inequalities=inequalities)
        prob.validate()
        sol = _solve(backend, prob)
        assert sol.found, sol.status
        assert sol.z.shape == (prob.n,)
        np.testing.assert_allclose(sol.z, z_star, atol=1e-2)  # gross; accuracy is tested below
        assert prob.violation(sol.z) < 1e-5
        assert prob.objective(sol.z) == pytest.approx(prob.objective(z_star), rel=1e-3)


@pytest.mark.parametrize("backend", BACKENDS)
def test_backend_accuracy(backend: str) -> None:
    """120 constructed QPs (cond(H) ~ 10-100): the optimum to 1e-4."""
    worst = 0.0
    for seed in range(40):
        for equalities, inequalities in STRUCTURES:
            prob, z_star = kkt_problem(seed, equalities=equalities, inequalities=inequalities)
            sol = _solve(backend, prob)
            assert sol.found, sol.status
            worst = max(worst, float(np.abs(sol.z - z_star).max()))
    assert worst < 1e-4


def test_kkt_construction_agrees_with_scipy() -> None:
    """The construction itself, checked once against an unrelated solver (SLSQP)."""
    from scipy.optimize import minimize

    prob, z_star = kkt_problem(0)
    cons = [
        {"type": "eq", "fun": lambda z: prob.A @ z - prob.b, "jac": lambda z: prob.A},
        {"type": "ineq", "fun": lambda z: prob.C @ z - prob.l, "jac": lambda z: prob.C},
        {"type": "ineq", "fun": lambda z: prob.u - prob.C @ z, "jac": lambda z: -prob.C},
    ]
    res = minimize(
        lambda z: 0.5 * z @ prob.H @ z + prob.g @ z,
        np.clip(np.zeros(prob.n), prob.lb, prob.ub),
        jac=lambda z: prob.H @ z + prob.g,
        bounds=list(zip(prob.lb, prob.ub, strict=True)),
        constraints=cons,
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 500},
    )
    assert res.success
    np.testing.assert_allclose(res.x, z_star, atol=1e-6)


def infeasible_problem(kind: str, n: int = 4) -> QpProblem:
    """``equality_vs_box``: z = 1 is the only point meeting A z = b, and the box asks z ≥ 2.
    ``crossed_rows``: 1ᵀz ≥ 2 and 1ᵀz ≤ 1."""
    empty = (np.zeros((0, n)), np.zeros(0))
    if kind == "equality_vs_box":
        return QpProblem(
            np.eye(n), np.zeros(n), np.eye(n), np.ones(n), *empty, np.zeros(0),
            np.full(n, 2.0), np.full(n, 3.0),
        )  # fmt: skip
    C = np.ones((2, n))
    return QpProblem(
        np.eye(n), np.zeros(n), *empty, C, np.array([2.0, -1e20]), np.array([1e20, 1.0]),
        np.full(n, -5.0), np.full(n, 5.0),
    )  # fmt: skip


@pytest.mark.parametrize("kind", ["equality_vs_box", "crossed_rows"])
@pytest.mark.parametrize("backend", BACKENDS)
def test_infeasible_problem_reports_not_found(backend: str, kind: str) -> None:
    prob = infeasible_problem(kind)
    prob.validate()
    sol = _solve(backend, prob)
    assert sol.found is False
    assert isinstance(sol.status, str) and sol.status
    assert sol.status not in ("solved", "PROXQP_SOLVED")
    assert sol.z.shape == (prob.n,)


_PROMPT = """
import warnings
import numpy as np
from ftc_opt.qp import QpProblem, make_backend
warnings.simplefilter("ignore")
n = 4
prob = QpProblem(np.eye(n), np.zeros(n), np.eye(n), np.ones(n), np.zeros((0, n)), np.zeros(0),
                 np.zeros(0), np.full(n, 2.0), np.full(n, 3.0))
backend = make_backend({name!r})
sol = backend.solve(prob)
print(sol.found)
"""


@pytest.mark.skipif("proxqp" not in BACKENDS, reason="proxqp not installed")
def test_infeasible_proxqp_solve_is_prompt() -> None:
    """An infeasible solve returns (in a subprocess, so that a hanging solve is cut off; its
    speed is measured by ``ftc-opt bench``, not here)."""
    try:
        out = subprocess.run(
            [sys.executable, "-c", _PROMPT.format(name="proxqp")],
            capture_output=True,
            text=True,
            timeout=120.0,
            check=True,
        ).stdout.split()
    except subprocess.TimeoutExpired:
        pytest.fail("proxqp: an infeasible 4-variable QP did not return (hang)")
    assert out == ["False"]


def test_proxsuite_backend_reused_across_problems_and_after_failure() -> None:
    """One persistent instance (warm start, in-place update) as the HQP uses it per level."""
    backend = ProxsuiteBackend()
    bad, _ = kkt_problem(10)
    bad.lb[:] = bad.ub + 1.0  # an empty box
    for seed in (11, 12, -1, 13, 14):
        if seed < 0:
            assert not backend.solve(bad).found
            continue
        prob, z_star = kkt_problem(seed)
        sol = backend.solve(prob)
        assert sol.found, sol.status
        np.testing.assert_allclose(sol.z, z_star, atol=1e-4)
    # a different structure re-initialises the solver
    prob, z_star = kkt_problem(15, n=5, inequalities=False)
    sol = backend.solve(prob)
    assert sol.found
    np.testing.assert_allclose(sol.z, z_star, atol=1e-4)


def test_available_backends_lists_proxsuite_and_installed_qpsolvers() -> None:
    names = available_backends()
    assert names[0] == "proxsuite"
    assert set(names[1:]) == set(qpsolvers.available_solvers)
    for name in names:
        backend = make_backend(name)
        assert backend.name == name


def test_unknown_backend_name_lists_valid_names() -> None:
    for make in (make_backend, QpsolversBackend):
        with pytest.raises(UnknownNameError) as info:
            make("no_such_solver")
        msg = str(info.value)
        assert "no_such_solver" in msg
        for name in available_backends():
            assert name in msg
        assert isinstance(info.value, KeyError)  # catchable as the builtin too
        assert sorted(info.value.valid) == sorted(available_backends())


def test_validate_catches_every_wrong_shape() -> None:
    good, _ = kkt_problem(0)
    good.validate()
    n, m_eq, m_in = good.n, good.A.shape[0], good.C.shape[0]
    wrong = {
        "H": np.zeros((n, n + 1)),
        "g": np.zeros(n + 1),
        "A": np.zeros((m_eq, n - 1)),
        "b": np.zeros(m_eq + 1),
        "C": np.zeros((m_in, n + 2)),
        "l": np.zeros(m_in - 1),
        "u": np.zeros(m_in + 1),
        "lb": np.zeros(n - 1),
        "ub": np.zeros((n, 1)),
    }
    for name, value in wrong.items():
        fields = {k: getattr(good, k) for k in ("H", "g", "A", "b", "C", "l", "u", "lb", "ub")}
        fields[name] = value
        with pytest.raises(ShapeError, match=rf"\b{name}\b"):
            QpProblem(**fields).validate()


def test_objective_and_violation_closed_forms() -> None:
    prob, z_star = kkt_problem(3)
    z = z_star + 0.5
    assert prob.objective(z) == pytest.approx(0.5 * z @ prob.H @ z + prob.g @ z)
    assert prob.violation(z_star) < 1e-12
    expected = max(
        np.abs(prob.A @ z - prob.b).max(),
        np.maximum(prob.l - prob.C @ z, prob.C @ z - prob.u).max(),
        np.maximum(prob.lb - z, z - prob.ub).max(),
    )
    assert prob.violation(z) == pytest.approx(expected)
