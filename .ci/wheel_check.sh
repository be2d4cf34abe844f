#!/usr/bin/env bash
# Wheel check: build the ftc_opt wheel, install it with its dependencies (from the package
# registry) into a fresh virtual environment, and from a folder outside the checkout load both
# shipped robots and run a 1 s hqp_gfs episode in MuJoCo. Proves that the robot models ship as
# package data and that the installed package works without the source tree.
#
# Builds the work tree; with WHEEL_CHECK_REF=<commit> (e.g. HEAD) it builds that commit instead
# (git archive), leaving uncommitted changes out. Everything goes to a temporary folder that is
# removed at the end; the wheel is also copied to dist/.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
python=${PYTHON:-python3}
work=$(mktemp -d "${TMPDIR:-/tmp}/ftc_opt_wheel.XXXXXX")
trap 'rm -rf "$work"' EXIT
start=$SECONDS

src=$root
if [[ -n "${WHEEL_CHECK_REF:-}" ]]; then
    src=$work/src
    mkdir -p "$src"
    git -C "$root" archive --format=tar "$WHEEL_CHECK_REF" | tar -x -C "$src"
    echo "== wheel check: building $WHEEL_CHECK_REF ($(git -C "$root" rev-parse --short "$WHEEL_CHECK_REF"))"
else
    echo "== wheel check: building the work tree"
fi

echo "== build wheel"
"$python" -m pip wheel --quiet --no-deps -w "$work/dist" "$src"
wheel=$(ls "$work"/dist/ftc_opt-*.whl)
mkdir -p "$root/dist"
cp "$wheel" "$root/dist/"
echo "$(basename "$wheel"): $("$python" -m zipfile -l "$wheel" | grep -c 'ftc_opt/robots/') model files"

echo "== fresh venv, install the wheel and its dependencies"
"$python" -m venv "$work/venv"
venv_python=$work/venv/bin/python
"$venv_python" -m pip install --quiet --upgrade pip
"$venv_python" -m pip install --quiet "$wheel"

echo "== load the shipped robots and run a 1 s hqp_gfs episode, outside the checkout"
mkdir -p "$work/run"
cd "$work/run"
export FTC_OPT_CACHE=$work/cache
cat > check.py <<'PY'
"""Installed ftc_opt: shipped robots load, an hqp_gfs episode runs to completion."""

from pathlib import Path

import ftc_opt
from ftc_opt.app.methods import make_controller
from ftc_opt.model.robot import available_robots, load_robot
from ftc_opt.simulation import FailureSchedule, hand_position, run_episode
from ftc_opt.trajectories import CosineTravel

package = Path(ftc_opt.__file__).resolve().parent
assert "site-packages" in package.parts, f"ftc_opt imported from {package}, not the venv"
assert (package / "py.typed").is_file(), "py.typed is missing from the wheel"
shipped = {"panda", "humanoid_arm", "comanplus_arm"}
assert set(available_robots()) == shipped, available_robots()
for name in sorted(shipped):
    r = load_robot(name)
    assert r.nq == 7, (name, r.nq)
    print(f"{name}: {r.nq} joints, end effector {r.end_effector!r}, source {r.source}")

robot = load_robot("humanoid_arm")
ctrl = make_controller(robot, "hqp_gfs", ["shoulder_roll"])
traj = CosineTravel(hand_position(robot, robot.home), amplitude=0.05, period=2.0, t0=0.2)
fail = FailureSchedule.single(robot, ["shoulder_roll"], t_fail=0.5, t_recover=0.9)
res = run_episode(robot, ctrl, traj, fail, duration=1.0, progress=False)
assert res.completed, f"the hqp_gfs episode did not complete: halt {res.halt}"
assert res.n_ticks == 500, res.n_ticks
print(
    f"hqp_gfs episode on humanoid_arm: completed, {res.n_ticks} ticks, "
    f"max hand error {1000 * res.error.max():.1f} mm, wall {res.wall_time_s:.1f} s"
)
PY
"$venv_python" check.py
echo "== wheel check passed in $((SECONDS - start)) s"
