"""Episodes are bit-identical across processes, hash seeds and repetitions.

The episode is the panda with its fourth joint failing at 0.3 s under ``hqp_gfs``: with
proxsuite's AVX builds (whose solves depend on where malloc places the solver's work buffers,
see :mod:`ftc_opt.qp`) its logs differ between repetitions within a few hundred ticks, so the
comparisons below fail when the placement-dependent build is in use.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

LOGGED = ("q", "qd", "tau_cmd", "tau_applied", "x", "xdd_star", "gfs", "failed")

EPISODE = """
import sys
import numpy as np
from ftc_opt.app.experiments import SCENARIOS
from ftc_opt.app.methods import make_controller
from ftc_opt.qp import PROXSUITE_BUILD
from ftc_opt.model.robot import load_robot
from ftc_opt.simulation import FailureSchedule, hand_position, run_episode

out, names = sys.argv[1], sys.argv[2:]
robot = load_robot("panda")
joint = robot.joint_names[3]
scenario = SCENARIOS["fast_motion"]
logs = {}
for rep in range(2):
    ctrl = make_controller(robot, "hqp_gfs", [joint])
    traj = scenario.trajectory(hand_position(robot, robot.home))
    schedule = FailureSchedule.single(robot, [joint], 0.3, None)
    res = run_episode(robot, ctrl, traj, schedule, 1.5, progress=False)
    for name in names:
        logs[f"{rep}_{name}"] = getattr(res, name)
np.savez(out, **logs)
print(PROXSUITE_BUILD)
"""


def _run_episodes(out: Path, hash_seed: str) -> str:
    """Run the episode twice in a fresh interpreter; return the proxsuite build it used."""
    env = {**os.environ, "PYTHONHASHSEED": hash_seed, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-c", EPISODE, str(out), *LOGGED],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout.strip().splitlines()[-1]


def _first_difference(a: np.ndarray, b: np.ndarray) -> str:
    if a.shape != b.shape:
        return f"shapes {a.shape} and {b.shape}"
    rows = np.flatnonzero((a != b).reshape(a.shape[0], -1).any(axis=1))
    return f"first differing tick {rows[0]} of {a.shape[0]}"


def test_hqp_episode_is_bit_identical_across_processes_and_repetitions(tmp_path: Path) -> None:
    builds = [_run_episodes(tmp_path / f"seed{s}.npz", s) for s in ("1", "2")]
    assert builds == ["proxsuite.proxsuite_pywrap"] * 2
    ref = np.load(tmp_path / "seed1.npz")
    assert ref["0_q"].shape[0] > 100  # the comparison covers the failure, not a few ticks
    for seed in ("1", "2"):
        logs = np.load(tmp_path / f"seed{seed}.npz")
        for rep in ("0", "1"):
            for name in LOGGED:
                a, b = ref[f"0_{name}"], logs[f"{rep}_{name}"]
                assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), (
                    f"{name} of repetition {rep} with PYTHONHASHSEED={seed} differs from the "
                    f"first run: {_first_difference(a, b)}"
                )


def test_importing_ftc_opt_qp_first_selects_the_portable_proxsuite_build() -> None:
    code = (
        "import sys, ftc_opt.qp as q, qpsolvers, proxsuite\n"
        "assert q.proxsuite_is_reproducible(), q.PROXSUITE_BUILD\n"
        "assert proxsuite._submodule.__name__ == 'proxsuite.proxsuite_pywrap'\n"
        "import proxsuite.instructionset as i\n"  # the real module again, not the stand-in
        "assert isinstance(i.has_AVX2(), bool) and i.__name__ == 'proxsuite.instructionset'\n"
        "assert hasattr(i, '__file__')\n"
    )
    proc = subprocess.run(
        [sys.executable, "-W", "error::RuntimeWarning", "-c", code],
        text=True,
        capture_output=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]


def test_proxsuite_imported_earlier_is_reported() -> None:
    code = (
        "import warnings, proxsuite\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    import ftc_opt.qp as q\n"
        "warned = any(issubclass(x.category, RuntimeWarning) for x in w)\n"
        "print(q.PROXSUITE_BUILD == proxsuite._submodule.__name__,\n"
        "      warned != q.proxsuite_is_reproducible())\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], text=True, capture_output=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.split() == ["True", "True"]
