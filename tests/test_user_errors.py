"""Mistakes a user can make, each answered by an FtcError naming the bad value (and the valid
ones) or by a reported status, never by NaN, a bare TypeError or CasADi's RuntimeError."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import dynamics, robot

from ftc_opt.app.cli import main
from ftc_opt.atomic import OutputPathError
from ftc_opt.control.base import Controller
from ftc_opt.control.osf import IndexGradient, OsfController
from ftc_opt.errors import ArgumentTypeError, ModelError, MpcConfigError, SimulationError
from ftc_opt.indices import GfsIndex
from ftc_opt.model.robot import RobotModel
from ftc_opt.model.selection import JointSelection
from ftc_opt.model.state import RobotState
from ftc_opt.simulation import FailureEvent, FailureSchedule, hand_position, run_episode
from ftc_opt.trajectories import Regulation, TaskReference

ARM2 = Path(__file__).parent / "data" / "arm2.urdf"


def stretched(name: str = "humanoid_arm") -> tuple[RobotModel, np.ndarray]:
    """humanoid_arm at q = 0: the arm hangs fully stretched, its hand Jacobian has rank 2."""
    r = robot(name)
    q = np.zeros(r.nq)
    st = RobotState(r)
    st.update(q, np.zeros(r.nq))
    assert np.linalg.svd(st.J, compute_uv=False)[-1] < 1e-12
    return r, q


def test_stretched_arm_gfs_is_damped_and_reported() -> None:
    r, q = stretched()
    index = GfsIndex(r, [1], mode="vm", dynamics=dynamics(r.name))
    ev = index.evaluate(q, np.zeros(r.nq), [0.1, 0.0, 0.2])
    assert ev.status.startswith("singular") and "singular values" in ev.status
    for a in (ev.value, ev.residual, ev.grad_q, ev.grad_qd, ev.dr_dq, ev.dr_dqd, ev.dr_dxdd):
        assert np.isfinite(a).all()
    assert ev.value > 0.0
    assert index.evaluate(r.home, np.zeros(r.nq)).status == "ok"


def test_stretched_arm_osf_is_damped_and_reported() -> None:
    r, q = stretched()
    st = RobotState(r)
    st.update(q, np.zeros(r.nq))
    ref = TaskReference()
    ref.x[:] = st.x + np.array([0.0, 0.0, 0.01])
    index = GfsIndex(r, [1], mode="vm", dynamics=dynamics(r.name))
    for ctrl in (OsfController(r), OsfController(r, IndexGradient(index, 0.05, 1.0))):
        for failed in ((), (1,)):
            tau = ctrl.compute(st, ref, JointSelection(r.nq, failed), 0.0)
            assert np.isfinite(tau).all(), (ctrl.name, failed)
            assert all(tau[j] == 0.0 for j in failed)
            assert ctrl.status.startswith(("singular", "gfs not finite")), ctrl.status
        assert ctrl.singular_ticks >= 2
    st.update(r.home, np.zeros(r.nq))
    ref.x[:] = st.x
    ctrl = OsfController(r)
    ctrl.compute(st, ref, JointSelection(r.nq, ()), 0.0)
    assert ctrl.status == "ok" and ctrl.singular_ticks == 0


def test_two_dof_arm_is_refused_by_gfs_and_osf() -> None:
    r = RobotModel.from_urdf(ARM2, "tool")
    assert r.nq == 2
    with pytest.raises(ModelError, match=r"at least 3 joints.*arm2 has 2: \['j1', 'j2'\]"):
        GfsIndex(r, ["j1"], mode="vm")
    with pytest.raises(ModelError, match="at least 3 joints"):
        OsfController(r)


def test_times_given_as_strings() -> None:
    r = robot("panda")
    with pytest.raises(ArgumentTypeError, match=r"t_fail must be a number \(s\), got '0.5'"):
        FailureEvent("panda_joint2", "0.5")  # type: ignore[arg-type]
    with pytest.raises(ArgumentTypeError, match=r"t_recover .* got '1'"):
        FailureEvent("panda_joint2", 0.5, "1")  # type: ignore[arg-type]
    with pytest.raises(TypeError):  # still a TypeError for callers catching that
        FailureSchedule.single(r, "panda_joint2", "0.5")  # type: ignore[arg-type]
    traj = Regulation(hand_position(r, r.home))
    with pytest.raises(ArgumentTypeError, match=r"duration must be a number \(s\), got '2'"):
        run_episode(r, OsfController(r), traj, None, "2")  # type: ignore[arg-type]
    with pytest.raises(ArgumentTypeError, match=r"control_rate .* got '500'"):
        run_episode(r, OsfController(r), traj, None, 0.1, control_rate="500")  # type: ignore[arg-type]


class Untouched(Controller):
    """A controller that must never be called (the episode is refused before the loop)."""

    def reset(self, q0: np.ndarray) -> None:
        raise AssertionError("reset called")

    def compute(self, st, ref, actuation, t):
        raise AssertionError("compute called")


def test_failure_after_the_end_is_refused() -> None:
    r = robot("panda")
    traj = Regulation(hand_position(r, r.home))
    sched = FailureSchedule.single(r, "panda_joint2", 3.0)
    with pytest.raises(SimulationError, match=r"t_fail = 3.0 s .* duration 2.0 s.*\[0, 2.0\)"):
        run_episode(r, Untouched(r), traj, sched, 2.0)
    sched = FailureSchedule.single(r, "panda_joint2", 2.0)  # at the end: never takes effect
    with pytest.raises(SimulationError, match="never happens"):
        run_episode(r, Untouched(r), traj, sched, 2.0)


def test_start_outside_the_joint_limits_is_refused() -> None:
    r = robot("panda")
    q0 = r.home.copy()
    q0[6] = r.q_max[6] + 0.06
    traj = Regulation(hand_position(r, q0))
    with pytest.raises(
        SimulationError, match=r"q0 is outside the joint limits of panda: panda_joint7 = 2.9573 "
    ) as info:
        run_episode(r, Untouched(r), traj, None, 0.1, q0=q0)
    assert "[-2.8973, 2.8973]" in str(info.value)


def test_mpc_solver_options_rejected_at_construction() -> None:
    r = robot("humanoid_arm")
    from ftc_opt.mpc import GfsMPC

    with pytest.raises(MpcConfigError, match="bogus_option") as info:
        GfsMPC(r, [1], N=2, solver="ipopt", solver_options={"bogus_option": 1})
    assert "'ipopt'" in str(info.value)
    assert isinstance(info.value.__cause__, RuntimeError)


# ---------------------------------------------------------------------- command line
def test_cli_out_after_subcommand_and_missing_log(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "res"
    assert main(["render", "comparison", "--out", str(out)]) == 2  # --out after the subcommand
    err = capsys.readouterr().err
    assert f"no episode log {out}/comparison/humanoid_arm/osf.npz" in err
    assert "--run" in err and not (Path.cwd() / "comparison_humanoid_arm_osf.mp4").exists()


def test_cli_bad_out_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["run", "comparison", "--robot", "panda", "--method", "osf", "--out", str(f)]) == 2
    assert f"output path {f} exists and is not a folder" in capsys.readouterr().err
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if os.access(ro, os.W_OK):  # root ignores permissions
            pytest.skip("running as root")
        with pytest.raises(OutputPathError, match="cannot be written"):
            from ftc_opt.app.experiments import check_outputs

            check_outputs(["comparison"], ["panda"], ["osf"], ro)
    finally:
        ro.chmod(0o700)


def test_cli_run_refuses_to_overwrite_committed_results_from_a_dirty_tree(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import ftc_opt.app.experiments as ex

    def git(*args: str) -> None:
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    committed = tmp_path / "results" / "comparison" / "panda" / "osf.json"
    committed.parent.mkdir(parents=True)
    committed.write_text("{}\n")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "results")
    ran: list[str] = []
    monkeypatch.setattr(ex, "run_experiment", lambda name, **kw: ran.append(name))
    monkeypatch.setattr(ex, "provenance", lambda: {"commit": "abc1234", "dirty": True})
    argv = ["run", "comparison", "--robot", "panda", "--method", "osf"]
    assert main([*argv, "--out", str(tmp_path / "results")]) == 2
    err = capsys.readouterr().err
    assert "uncommitted changes" in err and "--allow-dirty" in err and str(committed) in err
    assert ran == []
    assert main([*argv, "--method", "hqp_gfs", "--out", str(tmp_path / "results")]) == 0
    assert main([*argv, "--out", str(tmp_path / "results"), "--allow-dirty"]) == 0
    monkeypatch.setattr(ex, "provenance", lambda: {"commit": "abc1234", "dirty": False})
    assert main([*argv, "--out", str(tmp_path / "results")]) == 0
    assert ran == ["comparison"] * 3


def test_cli_with_an_unknown_mujoco_gl(tmp_path: Path) -> None:
    env = {**os.environ, "MUJOCO_GL": "bogus"}
    for argv in (["--help"], ["docs", "--docs", str(tmp_path), "--out", str(tmp_path)]):
        proc = subprocess.run(
            [sys.executable, "-m", "ftc_opt.app.cli", *argv],
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert proc.returncode == 0, proc.stderr
        assert "Traceback" not in proc.stderr
    code = (  # the library imports with a bad MUJOCO_GL; only rendering reports it
        "import ftc_opt; import os; assert os.environ['MUJOCO_GL'] == 'bogus';"
        "from ftc_opt.sim.render import _check_mujoco_gl as c; c()"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode != 0 and "RenderError" in proc.stderr
    assert "MUJOCO_GL='bogus'" in proc.stderr and "egl" in proc.stderr


def test_cli_campaign_accepts_out_after_the_subcommand(tmp_path: Path) -> None:
    from ftc_opt.app.cli import build_parser

    args = build_parser().parse_args(["campaign", "summary", "smoke", "--out", str(tmp_path)])
    assert args.out == str(tmp_path)
    args = build_parser().parse_args(["--out", str(tmp_path), "campaign", "run", "smoke"])
    assert args.out == str(tmp_path)


def test_cli_run_of_some_methods_keeps_the_figures_of_all(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Figures compare every method: ``--method`` skips them unless ``--figures`` asks."""
    import ftc_opt.app.experiments as ex

    drawn: list[bool] = []
    monkeypatch.setattr(ex, "run_experiment", lambda name, **kw: drawn.append(kw["figures"]))
    argv = ["run", "comparison", "--robot", "panda", "--out", str(tmp_path / "results")]
    assert main(argv) == 0
    assert main([*argv, "--no-figures"]) == 0
    capsys.readouterr()
    assert main([*argv, "--method", "osf"]) == 0
    assert "figures not redrawn" in capsys.readouterr().out
    assert main([*argv, "--method", "osf", "--figures"]) == 0
    assert drawn == [True, False, False, True]
    # a run without figures does not count them among the committed files it would overwrite
    planned = ex.planned_outputs("comparison", ["panda"], ["osf"], tmp_path, figures=False)
    assert planned and not any(p.suffix == ".png" for p in planned)
    with_figures = ex.planned_outputs("comparison", ["panda"], ["osf"], tmp_path)
    assert any(p.suffix == ".png" for p in with_figures)
