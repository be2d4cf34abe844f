"""CompiledGfsHqp: the ``hqp_gfs`` levels from one CasADi function, against the generic
HierarchicalQP built by gfs_hqp (whose levels test_hqp.py checks against Pinocchio, finite
differences and independent solves). The assembly runs on CasADi's virtual machine here (the
C build of the same function is what ftc-opt bench hqp times)."""

from __future__ import annotations

import copy
import dataclasses
import itertools
from typing import Any

import numpy as np
import pytest
from conftest import SHIPPED, gfs, random_states, robot

from ftc_opt.control.hqp import (
    CompiledGfsHqp,
    HierarchicalQP,
    HqpSettings,
    HqpStatus,
    gfs_hqp,
)
from ftc_opt.control.hqp.compiled_gfs import UNSUPPORTED
from ftc_opt.errors import FtcError, HqpConfigError
from ftc_opt.model.selection import JointSelection
from ftc_opt.model.state import RobotState
from ftc_opt.qp import QpProblem
from ftc_opt.sim.schedule import FailureSchedule
from ftc_opt.simulation import hand_position, run_episode
from ftc_opt.trajectories import Regulation

ANTICIPATED = (1,)
FIELDS = ("H", "g", "A", "b", "C", "l", "u", "lb", "ub")


def _pair(
    name: str, settings: HqpSettings | None = None, *, closed_form: bool = True
) -> tuple[HierarchicalQP, CompiledGfsHqp]:
    r = robot(name)
    index = gfs(name, ANTICIPATED)
    s = settings or HqpSettings()
    generic = gfs_hqp(r, ANTICIPATED, s, gfs_index=index)
    fast = CompiledGfsHqp(r, ANTICIPATED, s, gfs_index=index, mode="vm", closed_form=closed_form)
    generic.reset(r.home)
    fast.reset(r.home)
    return generic, fast


def _actuations(k: int) -> dict[str, JointSelection]:
    weak = tuple(0.4 if i == 3 else 1.0 for i in range(k))
    return {
        "full": JointSelection.full(k),
        "free": JointSelection(k, (1,)),
        "locked": JointSelection(k, (1,), locked=(1,)),
        "degraded": JointSelection(k, (2,), scale=weak),
        "free_and_locked": JointSelection(k, (1, 4), locked=(4,)),
    }


def _spy(generic: HierarchicalQP) -> list[QpProblem]:
    """Record a copy of every level QP the generic controller solves."""
    seen: list[QpProblem] = []
    original = generic._solve_level

    def spy(*args: Any, **kwargs: Any) -> Any:
        prob, sol = original(*args, **kwargs)
        seen.append(copy.deepcopy(prob))
        return prob, sol

    generic._solve_level = spy  # type: ignore[method-assign]
    return seen


@pytest.mark.parametrize("shipped", SHIPPED)
@pytest.mark.parametrize("case", list(_actuations(7)))
def test_levels_are_the_generic_levels(shipped: str, case: str) -> None:
    """On random states, both levels' QPs (costs, the failed joints' equalities, the kept hand
    optimum, torque rows, boxes) are those the generic controller solves, and so are the
    commands (to the solvers' tolerance).

    Both controllers are reset before each state, so that both solvers start cold: the hand
    level's optimum is unique only through its 10⁻¹⁰ damping, below the solver's tolerance, so
    its null-space part depends on the warm start, and where the GFS level's box is widened to
    contain it and binds, so does the command. The closed forms are off: this compares the QPs
    the solver is given (test_closed_form_* check the closed forms)."""
    generic, fast = _pair(shipped, closed_form=False)
    act = _actuations(fast.k)[case]
    seen = _spy(generic)
    r = robot(shipped)
    st = RobotState(r)
    compared = 0
    for q, qd, xdd in random_states(shipped, 12, seed=11):
        generic.reset(r.home)
        fast.reset(r.home)
        seen.clear()
        st.update(q, 0.3 * qd)
        ref = generic.solve(st, xdd, act)
        res = fast.solve(st, xdd, act)
        # a hand level at the edge of feasibility may need a (10⁻⁸) relaxed box in one path
        # and not in the other, whose data round differently: both found, the same command
        assert res.found == ref.found and res.fallback_level == ref.fallback_level
        np.testing.assert_allclose(res.tau, ref.tau, atol=1e-6 * (1 + np.abs(ref.tau).max()))
        assert np.all(res.tau[list(act.failed)] == 0.0)
        if not (ref.status is res.status is HqpStatus.SOLVED):
            continue  # a relaxed box, or a tick the fast path handed to the generic one
        assert len(seen) == 2
        sx = fast._structure(act)
        for level, (mine, theirs) in enumerate(zip((sx.p0, sx.p1), seen, strict=True)):
            for f in FIELDS:
                a, b = getattr(mine, f), getattr(theirs, f)
                scale = 1.0 + np.abs(b[np.isfinite(b)]).max(initial=0.0)
                # the GFS level's kept J q̈₀ and box widened to q̈₀ hold each path's own hand
                # solution, equal to the solver's tolerance (10⁻⁷)
                tol = 1e-6 if level == 1 and f in ("b", "lb", "ub") else 1e-9
                np.testing.assert_allclose(a, b, atol=tol * scale, rtol=0, err_msg=f)
        for lv, lv_ref in zip(res.levels, ref.levels, strict=True):
            assert lv.name == lv_ref.name and lv.found
            assert lv.residual == pytest.approx(lv_ref.residual, rel=1e-5, abs=1e-7)
        compared += 1
    assert compared >= 6  # not vacuous


def test_ticks_it_does_not_cover_are_the_generic_controllers() -> None:
    """A NaN reference (task fallback), a torque demand (the probe) and a state past a limit at
    speed (the box is relaxed): the fast path hands these ticks to the generic controller, so
    statuses, slack, demand and command are the generic's."""
    generic, fast = _pair("panda")
    r = robot("panda")
    k = r.nq
    act = JointSelection(k, (1,))
    st = RobotState(r).update(r.home, np.linspace(-0.3, 0.3, k))
    nan = np.full(3, np.nan)
    ref, res = generic.solve(st, nan, act), fast.solve(st, nan, act)
    assert res.status is ref.status is HqpStatus.TASK_FALLBACK
    np.testing.assert_allclose(res.tau, ref.tau, atol=1e-9)
    assert res.tau[1] == 0.0

    xdd = np.array([0.3, -0.2, 0.1])
    for ctrl in (generic, fast):
        ctrl.set_torque_demand(3, 2.0)
    ref, res = generic.solve(st, xdd, act), fast.solve(st, xdd, act)
    assert res.demand_met is not None and res.demand_met == ref.demand_met
    np.testing.assert_allclose(res.tau, ref.tau, atol=1e-9)
    for ctrl in (generic, fast):
        ctrl.set_torque_demand(None)

    q = r.q_max.copy() + 0.05  # past every upper limit, still moving up
    q[3] = r.q_max[3] + 0.05
    st.update(q, np.full(k, 2.0))
    ref, res = generic.solve(st, xdd, act), fast.solve(st, xdd, act)
    assert ref.limit_slack > 0.0
    assert res.status is ref.status and res.limit_slack == pytest.approx(ref.limit_slack)
    np.testing.assert_allclose(res.tau, ref.tau, atol=1e-6 * (1 + np.abs(ref.tau).max()))


def test_a_gfs_level_that_is_not_finite_keeps_the_hand_level() -> None:
    """At the humanoid arm's stretched posture (q = 0) the GFS residual is NaN (Λ does not
    exist): both controllers keep the hand level's solution and say that the GFS level fell
    back. With the closed forms on, the hand level is solved in closed form and its command is
    the same hand acceleration."""
    r = robot("humanoid_arm")
    k = r.nq
    st = RobotState(r).update(np.zeros(k), np.zeros(k))
    act = JointSelection.full(k)
    xdd = np.array([0.1, 0.0, 0.0])
    for closed_form in (False, True):
        generic, fast = _pair("humanoid_arm", closed_form=closed_form)
        ref, res = generic.solve(st, xdd, act), fast.solve(st, xdd, act)
        assert ref.status is HqpStatus.LOWER_LEVEL_FALLBACK and ref.fallback_level == "gfs"
        assert res.status is ref.status and res.fallback_level == "gfs"
        assert res.levels[0].closed_form is closed_form and not res.levels[1].closed_form
        if closed_form:
            np.testing.assert_allclose(st.J @ res.qdd, st.J @ ref.qdd, atol=1e-9)
            np.testing.assert_allclose(res.tau, st.A @ res.qdd + st.h, atol=1e-9)
        else:
            np.testing.assert_allclose(res.tau, ref.tau, atol=1e-6 * (1 + np.abs(ref.tau).max()))


def test_torque_scale_reaches_both_paths() -> None:
    generic, fast = _pair("humanoid_arm")
    r = robot("humanoid_arm")
    scale = np.linspace(0.3, 1.0, r.nq)
    generic.set_torque_scale(scale)
    fast.set_torque_scale(scale)
    np.testing.assert_array_equal(fast.torque_scale, scale)
    st = RobotState(r)
    act = JointSelection(r.nq, (1,))
    for q, qd, xdd in random_states("humanoid_arm", 4, seed=2):
        st.update(q, 0.3 * qd)
        ref, res = generic.solve(st, 5 * xdd, act), fast.solve(st, 5 * xdd, act)
        assert np.all(np.abs(res.tau) <= scale * r.tau_max + 1e-12)
        np.testing.assert_allclose(res.tau, ref.tau, atol=1e-6 * (1 + np.abs(ref.tau).max()))


@pytest.mark.parametrize("shipped", SHIPPED)
def test_along_a_path_warm_started_it_commands_what_the_generic_does(shipped: str) -> None:
    """Without resets: both controllers warm-started by their own previous ticks along a smooth
    path of states, the actuation switching every 100 ticks (every joint, joint 1 free, locked,
    joint 2 free with joint 3 degraded). The same history gives the same statuses and the same
    commands to the solvers' tolerance (closed forms off: they are the exact optima)."""
    generic, fast = _pair(shipped, closed_form=False)
    r = robot(shipped)
    k = r.nq
    acts = list(_actuations(k).values())[:4]
    st = RobotState(r)
    ref = Regulation(st.update(r.home, np.zeros(k)).x + 0.01)(0.0)
    t = np.arange(400) * 0.002
    w = np.linspace(0.5, 1.5, k)
    for i, ti in enumerate(t):
        act = acts[(i // 100) % len(acts)]
        st.update(r.home + 0.1 * np.sin(w * ti), 0.1 * w * np.cos(w * ti))
        expected = generic.compute(st, ref, act, ti).copy()
        got = fast.compute(st, ref, act, ti)
        assert fast.last_result is not None and generic.last_result is not None
        assert fast.last_result.status is generic.last_result.status
        np.testing.assert_allclose(got, expected, atol=1e-7 * (1 + np.abs(expected).max()))


@pytest.mark.parametrize("budget", [1, 30, 800])
def test_a_small_iteration_budget_ends_the_tick_as_the_generic_one(budget: int) -> None:
    """With 1 or 30 iterations per tick the hand level or the GFS level runs out (task fallback,
    lower-level fallback), with 800 both are solved: the fast path reports the generic's status
    and command, a finite torque within limits and zero at the free joint, and uses at most
    one proxsuite outer iteration (max_iter_in + 1 inner ones) more than the generic (its own
    hand solve before it hands the tick over). Closed forms off: they take no iterations."""
    s = HqpSettings(iteration_budget=budget)
    generic, fast = _pair("panda", s, closed_form=False)
    r = robot("panda")
    st = RobotState(r)
    act = JointSelection(r.nq, (1,))
    statuses = set()
    for q, qd, xdd in random_states("panda", 5, seed=3):
        st.update(q, 0.3 * qd)
        ref, res = generic.solve(st, xdd, act), fast.solve(st, xdd, act)
        statuses.add(ref.status)
        assert res.status is ref.status and res.fallback_level == ref.fallback_level
        np.testing.assert_allclose(res.tau, ref.tau, atol=1e-6 * (1 + np.abs(ref.tau).max()))
        assert np.isfinite(res.tau).all() and res.tau[1] == 0.0
        assert np.all(np.abs(res.tau) <= r.tau_max)
        assert res.iterations <= ref.iterations + 16
    expected = {1: {HqpStatus.TASK_FALLBACK}, 800: {HqpStatus.SOLVED}}
    assert statuses == expected.get(budget, statuses)
    assert budget != 30 or HqpStatus.LOWER_LEVEL_FALLBACK in statuses


def test_a_budget_given_to_solve_is_the_settings_budget() -> None:
    """HierarchicalQP.solve(..., budget=b), which the fast path uses to hand a tick over with
    what is left, ends the tick as a controller whose iteration_budget is b does."""
    r = robot("panda")
    index = gfs("panda", ANTICIPATED)
    st = RobotState(r)
    act = JointSelection(r.nq, (1,))
    for b in (1, 30):
        small = gfs_hqp(r, ANTICIPATED, HqpSettings(iteration_budget=b), gfs_index=index)
        default = gfs_hqp(r, ANTICIPATED, HqpSettings(), gfs_index=index)
        for q, qd, xdd in random_states("panda", 3, seed=3):
            small.reset(r.home)
            default.reset(r.home)
            st.update(q, 0.3 * qd)
            ref, res = small.solve(st, xdd, act), default.solve(st, xdd, act, budget=b)
            assert res.status is ref.status and res.iterations == ref.iterations
            np.testing.assert_array_equal(res.tau, ref.tau)


@pytest.mark.parametrize("name", sorted(UNSUPPORTED))
def test_settings_it_does_not_build_are_refused(name: str) -> None:
    value = {"gfs_level": False, "regularisation_level": True, "speed_barrier": 2.0}.get(name, 1.0)
    s = dataclasses.replace(HqpSettings(), **{name: value})
    with pytest.raises(HqpConfigError, match=name) as err:
        CompiledGfsHqp(robot("panda"), ANTICIPATED, s, gfs_index=gfs("panda", ANTICIPATED))
    assert isinstance(err.value, FtcError) and "gfs_hqp" in str(err.value)


def test_an_episode_with_a_failure_matches_the_generic_controllers() -> None:
    """Humanoid arm in MuJoCo, joint 1 free-swinging at 0.2 s: the controllers complete the
    episode with the same hand error; with the closed forms off their commands differ by
    rounding only, with them on (exact optima, the hand level's null space settled by its
    damping) the hand error stays within 0.1 mm of the generic's."""
    r = robot("humanoid_arm")
    index = gfs("humanoid_arm", ANTICIPATED)
    x0 = hand_position(r, r.home)
    sched = FailureSchedule.single(r, [r.joint_names[1]], 0.2)
    logs = []
    generic, fast = _pair("humanoid_arm", closed_form=False)
    closed = _pair("humanoid_arm")[1]
    for ctrl in (generic, fast, closed):
        log = run_episode(r, ctrl, Regulation(x0), sched, 0.6, gfs_index=index, progress=False)
        assert log.completed, log.halt
        assert np.all(log.tau_cmd[log.t >= 0.2 + 1e-9, 1] == 0.0)
        logs.append(log)
    err = [np.linalg.norm(log.x - log.x_d, axis=1) for log in logs]
    np.testing.assert_allclose(err[1], err[0], atol=1e-6)
    np.testing.assert_allclose(err[2], err[0], atol=1e-4)
    assert np.abs(err[2] - err[0]).max() > 0.0  # not the same controller to the bit


def test_the_assembly_is_named_by_its_content() -> None:
    """The name (the C symbol and the cache file) changes with a setting the assembly reads,
    to the last bit, and not with one it does not read (the iteration budget)."""
    from ftc_opt.control.hqp.compiled_gfs import assembly_function

    r, index = robot("panda"), gfs("panda", ANTICIPATED)
    s = HqpSettings()
    name = assembly_function(r, s, index).name()
    assert name == assembly_function(r, dataclasses.replace(s), index).name()
    for change in ({"preview_time": 0.3}, {"damping": s.damping * (1 + 1e-15)}):
        assert assembly_function(r, dataclasses.replace(s, **change), index).name() != name
    budget = dataclasses.replace(s, iteration_budget=s.iteration_budget + 1)
    assert assembly_function(r, budget, index).name() == name


def _independent_optimum(p: QpProblem) -> np.ndarray:
    """The level QP solved by DAQP (qpsolvers), cold, to tight tolerances."""
    import qpsolvers

    has_c = p.C.shape[0] > 0
    G = np.vstack([p.C, -p.C]) if has_c else None
    h = np.concatenate([p.u, -p.l]) if has_c else None
    A, b = (p.A, p.b) if p.A.shape[0] else (None, None)
    lb = np.where(np.isfinite(p.lb), p.lb, -1e9)
    ub = np.where(np.isfinite(p.ub), p.ub, 1e9)
    z = qpsolvers.solve_qp(p.H, p.g, G, h, A, b, lb, ub, solver="daqp", primal_tol=1e-12)
    assert z is not None
    return np.asarray(z)


@pytest.mark.parametrize("shipped", SHIPPED)
@pytest.mark.parametrize("case", list(_actuations(7)))
def test_closed_form_levels_are_the_qp_optima(shipped: str, case: str) -> None:
    _check_closed_form_levels(shipped, case)


def _check_closed_form_levels(shipped: str, case: str) -> int:
    """On random states, a level solved in closed form satisfies every constraint of its QP
    (built by the closed-form-free twin, whose QPs test_levels_are_the_generic_levels checks)
    and is at least as good as DAQP's optimum of it; the GFS level's closed form, on a well
    conditioned level, is DAQP's optimum; the command is Γ = A q̈ + h of it (0 on the failed
    joints, divided by the torque scale). Levels whose bounds bind are among them (held by
    the closed form's rounds, where DAQP's optimum has active bounds)."""
    _, fast = _pair(shipped)
    _, twin = _pair(shipped, closed_form=False)
    act = _actuations(fast.k)[case]
    r = robot(shipped)
    k = r.nq
    st = RobotState(r)
    counts = {True: 0, False: 0}
    held = 0  # closed-form levels with a bound active
    for q, qd, xdd in random_states(shipped, 12, seed=11):
        fast.reset(r.home)
        twin.reset(r.home)
        st.update(q, 0.3 * qd)
        res = fast.solve(st, xdd, act)
        twin.solve(st, xdd, act)  # fills the level QPs from the same data
        assert res.found
        z0 = fast._closed_z0.copy()
        sx = twin._structure(act)
        p0 = copy.deepcopy(sx.p0)
        p1 = copy.deepcopy(sx.p1)
        p1.b[-3:] = st.J @ z0
        p1.lb, p1.ub = np.minimum(twin._lb[k:], z0), np.maximum(twin._ub[k:], z0)
        for level, (p, z) in enumerate(((p0, z0), (p1, res.qdd))):
            closed = res.levels[level].closed_form
            counts[closed] += 1
            if not closed:
                continue
            best = _independent_optimum(p)
            assert p.violation(z) <= 1e-9
            held += bool(np.any((z == p.lb) | (z == p.ub)))
            assert p.objective(z) <= p.objective(best) + 1e-9 * (1 + abs(p.objective(best)))
            if level == 1:
                np.testing.assert_allclose(z, best, atol=1e-6 * (1 + np.abs(best).max()))
        if res.levels[1].closed_form:
            tau = st.A @ res.qdd + st.h
            tau[list(act.failed)] = 0.0
            tau[list(act.actuated)] /= act.torque_scale[list(act.actuated)]
            np.testing.assert_allclose(res.tau, tau, atol=1e-9 * (1 + np.abs(tau).max()))
            assert res.iterations == 0
    assert counts[True] >= 12
    return held


def test_closed_form_levels_with_held_bounds_occur() -> None:
    """The rounds that hold bounds are exercised by the test above (not vacuous)."""
    held = sum(
        _check_closed_form_levels(shipped, case) for shipped in SHIPPED for case in ("full", "free")
    )
    assert held >= 3


def test_a_level_whose_closed_form_is_not_its_optimum_is_the_qp_paths() -> None:
    """With 5 % of the torque, the torque rows bind: the closed forms are not the optima, the
    tick goes to proxsuite, and its command is the closed-form-free twin's, bit for bit (the
    same QPs from the same warm start)."""
    _, fast = _pair("panda")
    _, twin = _pair("panda", closed_form=False)
    r = robot("panda")
    for ctrl in (fast, twin):
        ctrl.set_torque_scale(np.full(r.nq, 0.05))
    st = RobotState(r)
    act = JointSelection(r.nq, (1,))
    solver = 0
    for q, qd, xdd in random_states("panda", 8, seed=4):
        st.update(q, 0.3 * qd)
        res, ref = fast.solve(st, xdd, act), twin.solve(st, xdd, act)
        if not res.levels[0].closed_form:
            solver += 1
            assert res.status is ref.status
            np.testing.assert_array_equal(res.tau, ref.tau)
    assert solver >= 4


def test_closed_form_ticks_need_no_iterations() -> None:
    """With one iteration per tick the QP path runs out on the hand level (task fallback);
    ticks whose levels are in closed form are solved all the same, within the torque limits."""
    s = HqpSettings(iteration_budget=1)
    _, fast = _pair("panda", s)
    r = robot("panda")
    st = RobotState(r)
    act = JointSelection(r.nq, (1,))
    closed = 0
    for q, qd, xdd in random_states("panda", 8, seed=3):
        st.update(q, 0.3 * qd)
        res = fast.solve(st, xdd, act)
        if all(lv.closed_form for lv in res.levels):
            closed += 1
            assert res.status is HqpStatus.SOLVED and res.iterations == 0
            assert np.all(np.abs(res.tau) <= r.tau_max) and res.tau[1] == 0.0
        else:
            assert res.status is not HqpStatus.SOLVED
    assert closed >= 4


def test_the_assembly_reads_whichever_state_it_is_given() -> None:
    """The assembly reads the state's own buffers: a tick on another state object, or on the
    same object updated in place, commands what a fresh controller commands there (closed-form
    ticks, which do not depend on the history), bit for bit."""
    r = robot("humanoid_arm")
    states = list(random_states("humanoid_arm", 6, seed=21))
    used = _pair("humanoid_arm")[1]
    st_a, st_b = RobotState(r), RobotState(r)
    act = JointSelection(r.nq, (1,))
    compared = 0
    for (qa, qda, xa), (qb, qdb, xb) in itertools.pairwise(states):
        st_a.update(qa, 0.3 * qda)
        st_b.update(qb, 0.3 * qdb)
        used.solve(st_a, xa, act)
        got = used.solve(st_b, xb, act)
        fresh = _pair("humanoid_arm")[1]
        ref = fresh.solve(RobotState(r).update(qb, 0.3 * qdb), xb, act)
        if all(lv.closed_form for lv in got.levels + ref.levels):
            np.testing.assert_array_equal(got.tau, ref.tau)
            compared += 1
    assert compared >= 3


def test_the_assembly_is_built_once_per_content() -> None:
    from ftc_opt.control.hqp.compiled_gfs import cached_assembly_function

    r, index = robot("panda"), gfs("panda", ANTICIPATED)
    a = cached_assembly_function(r, HqpSettings(), index)
    assert cached_assembly_function(r, HqpSettings(), index) is a
    b = cached_assembly_function(r, HqpSettings(preview_time=0.31), index)
    assert b is not a and b.name() != a.name()
