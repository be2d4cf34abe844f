"""Bad input raises a specific subclass of FtcError, at construction wherever possible."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import gfs, robot

from ftc_opt.errors import (
    ArgumentTypeError,
    FtcError,
    ModelError,
    ModelFileError,
    NonFiniteError,
    RobotConfigError,
    SelectionError,
    ShapeError,
    UnknownFrameError,
    UnknownJointError,
    UnknownRobotError,
)
from ftc_opt.indices import FsIndex, GfsIndex
from ftc_opt.model.robot import RobotModel, load_robot
from ftc_opt.model.selection import JointSelection, as_selection
from ftc_opt.model.state import RobotState


def test_state_rejects_bad_shapes_and_non_finite() -> None:
    st = RobotState(robot("panda"))
    with pytest.raises(ShapeError, match=r"^q must"):
        st.update(np.zeros(6), np.zeros(7))
    with pytest.raises(ShapeError, match=r"^qd must"):
        st.update(np.zeros(7), np.zeros((7, 1)))
    with pytest.raises(NonFiniteError):
        st.update(np.full(7, np.nan), np.zeros(7))
    with pytest.raises(NonFiniteError):
        st.update(np.zeros(7), np.array([0, 0, np.inf, 0, 0, 0, 0]))
    with pytest.raises(NonFiniteError):  # +inf and −inf: a NaN sum
        st.update(np.zeros(7), np.array([np.inf, -np.inf, 0, 0, 0, 0, 0]))


def test_finite_values_whose_sum_overflows_are_accepted() -> None:
    """Finite values whose sum overflows are finite (a finiteness test must not sum them), and
    the command's clip, two ufuncs, is np.clip's."""
    from ftc_opt._validate import as_vector
    from ftc_opt.control.hqp.solver import joint_command

    v = as_vector([1e308, 1e308, -1.0], 3, "v")
    with np.errstate(over="ignore"):
        assert np.isinf(v.sum()) and np.array_equal(v, [1e308, 1e308, -1.0])
    st = RobotState(robot("panda"))
    big = np.array([1e308, 1e308, -1e308, 0.0, 0.0, 0.0, 0.0])
    with np.errstate(all="ignore"):  # the terms at such a state are not finite: not checked
        st.update(np.zeros(7), big)  # the state's own test does not raise on finite values
    for bad in (np.nan, np.inf, -np.inf):  # nor passes a non-finite one, whatever the rest
        with pytest.raises(NonFiniteError, match="qd"):
            st.update(np.zeros(7), np.where(np.arange(7) == 3, bad, big))
    st.update(np.zeros(7), np.zeros(7))
    tau_lim = np.full(7, 5.0)
    # τ = A q̈ + h, clipped elementwise as np.clip would
    qdd = np.array([1e3, -1e3, 0.5, -0.5, 0.0, 2e2, -2e2])
    _, tau = joint_command(st, qdd, JointSelection(7, (4,)), tau_lim)
    want = np.clip(st.A @ qdd + st.h, -tau_lim, tau_lim)
    want[4] = 0.0
    assert np.array_equal(tau, want)


def test_index_rejects_bad_selection_and_names() -> None:
    r = robot("panda")
    with pytest.raises(SelectionError, match="leaves no actuated joint"):
        GfsIndex(r, list(range(7)), mode="vm")
    with pytest.raises(SelectionError):
        GfsIndex(r, [], mode="vm")
    with pytest.raises(SelectionError):
        JointSelection.of(r, [2, 2])
    with pytest.raises(UnknownJointError, match="panda_joint1"):
        GfsIndex(r, ["elbow"], mode="vm")
    with pytest.raises(ShapeError):
        GfsIndex(r, [3], weight=np.eye(2), mode="vm")
    with pytest.raises(ShapeError, match="semi-definite"):
        GfsIndex(r, [3], weight=-np.eye(3), mode="vm")
    with pytest.raises(ShapeError):
        FsIndex(r, [1, 3], weight=np.eye(3), mode="vm")  # joint-space FS weight is α x α


def test_index_evaluation_validates_inputs() -> None:
    index = gfs("panda", (3,))
    with pytest.raises(ShapeError):
        index.evaluate(np.zeros(7), np.zeros(7), np.zeros(2))
    with pytest.raises(NonFiniteError):
        index.evaluate(np.zeros(7), np.full(7, np.nan))


def test_one_except_clause_catches_every_input_error() -> None:
    """Real bad calls, each caught by ``except FtcError`` (and by the builtin it refines)."""
    index = gfs("panda", (3,))
    r = robot("panda")
    calls = [
        (lambda: index.evaluate(np.zeros(7), np.zeros(7), np.zeros(2)), ShapeError, ValueError),
        (lambda: index.evaluate(np.zeros(7), np.full(7, np.nan)), NonFiniteError, ValueError),
        (lambda: JointSelection.of(r, list(r.joint_names)), SelectionError, ValueError),
        (lambda: r.joint_indices(["nope"]), UnknownJointError, KeyError),
    ]
    for call, cls, builtin in calls:
        try:
            call()
        except FtcError as exc:
            assert type(exc) is cls, exc
            assert isinstance(exc, builtin)
        else:
            pytest.fail(f"{cls.__name__} not raised")


# ---------------------------------------------------------------------- robot loading
ARM3 = Path(__file__).parent / "data" / "arm3.xml"


def _urdf(effort: float = 10.0) -> str:
    """A two-joint URDF arm (j1, j2, end-effector frame ``tip``) with effort limit ``effort``."""
    inertial = (
        '<inertial><mass value="1"/><origin xyz="0 0 0.1"/>'
        '<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>'
    )
    limit = f'<limit lower="-2" upper="2" effort="{effort}" velocity="3"/>'
    return f"""<robot name="arm2">
  <link name="base"/>
  <link name="l1">{inertial}</link>
  <link name="l2">{inertial}</link>
  <link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <axis xyz="0 1 0"/>{limit}</joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0 0.2"/><axis xyz="0 1 0"/>{limit}</joint>
  <joint name="tip_joint" type="fixed"><parent link="l2"/><child link="tip"/>
    <origin xyz="0 0 0.2"/></joint>
</robot>
"""


def _robot_json(folder: Path, cfg: dict[str, object] | str) -> Path:
    """Write ``arm2.urdf`` and a ``robot.json`` (a dict as JSON, a string verbatim)."""
    (folder / "arm2.urdf").write_text(_urdf())
    path = folder / "robot.json"
    path.write_text(cfg if isinstance(cfg, str) else json.dumps(cfg))
    return path


def test_fixture_urdf_and_robot_json_load(tmp_path: Path) -> None:
    """The URDF and robot.json the tests below break are themselves valid."""
    path = _robot_json(tmp_path, {"urdf": "arm2.urdf", "end_effector": "tip", "armature": 0.1})
    r = load_robot(path)
    assert r.joint_names == ("j1", "j2") and r.name == tmp_path.name
    np.testing.assert_array_equal(r.tau_max, [10.0, 10.0])


def test_malformed_robot_json_names_the_file(tmp_path: Path) -> None:
    path = _robot_json(tmp_path, '{"urdf": "arm2.urdf", "end_effector": "tip",}')
    with pytest.raises(RobotConfigError, match=r"robot\.json is not valid JSON.*line 1"):
        load_robot(str(path))


def test_robot_json_without_end_effector(tmp_path: Path) -> None:
    path = _robot_json(tmp_path, {"urdf": "arm2.urdf"})
    with pytest.raises(RobotConfigError, match=r"no 'end_effector'.*keys given: urdf"):
        load_robot(str(path))


def test_robot_json_with_unknown_key_lists_the_valid_keys(tmp_path: Path) -> None:
    path = _robot_json(tmp_path, {"urdf": "arm2.urdf", "end_effector": "tip", "armatures": 0.1})
    with pytest.raises(RobotConfigError, match=r"unknown key 'armatures'; valid keys: .*armature"):
        load_robot(str(path))


def test_robot_json_errors_from_the_model_name_the_file(tmp_path: Path) -> None:
    path = _robot_json(tmp_path, {"urdf": "arm2.urdf", "end_effector": "hand"})
    with pytest.raises(UnknownFrameError, match=r"unknown frame 'hand'.*tip") as info:
        load_robot(str(path))
    assert str(path) in "".join(getattr(info.value, "__notes__", []))


def test_malformed_urdf(tmp_path: Path) -> None:
    path = tmp_path / "bad.urdf"
    path.write_text(_urdf()[:-20])
    with pytest.raises(ModelFileError, match=r"bad\.urdf is not well-formed XML"):
        RobotModel.from_urdf(path, "tip")


def test_empty_urdf(tmp_path: Path) -> None:
    path = tmp_path / "empty.urdf"
    path.write_text("\n")
    with pytest.raises(ModelFileError, match=r"empty\.urdf is empty"):
        RobotModel.from_urdf(path, "tip")


def test_urdf_rejected_by_pinocchio_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "nojoint.urdf"
    path.write_text('<robot name="x"><joint name="j" type="revolute"/></robot>')
    with pytest.raises(ModelFileError, match=r"Pinocchio cannot read URDF .*nojoint\.urdf"):
        RobotModel.from_urdf(path, "tip")


def test_directory_as_model_path(tmp_path: Path) -> None:
    with pytest.raises(ModelFileError, match="is a folder; give the URDF"):
        RobotModel.from_urdf(tmp_path, "tip")
    with pytest.raises(ModelFileError, match="is a folder"):
        RobotModel.from_mjcf(tmp_path, "tip")


def test_zero_effort_limit_names_the_joints(tmp_path: Path) -> None:
    path = tmp_path / "arm2.urdf"
    path.write_text(_urdf(effort=0.0))
    with pytest.raises(ModelError, match=r"positive and finite.*'j1': 0\.0.*<limit effort"):
        RobotModel.from_urdf(path, "tip")


def test_urdf_given_as_mjcf_and_mjcf_as_urdf(tmp_path: Path) -> None:
    path = tmp_path / "arm2.urdf"
    path.write_text(_urdf())
    with pytest.raises(ModelFileError, match=r"not an MJCF file: .*<robot>.*from_urdf"):
        RobotModel.from_mjcf(path, "tip")
    with pytest.raises(ModelFileError, match=r"not a URDF file: .*<mujoco>.*from_mjcf"):
        RobotModel.from_urdf(ARM3, "tool")


def test_lock_value_outside_the_joint_limits() -> None:
    with pytest.raises(ModelError, match=r"lock value 0\.5 of joint 'panda_finger_joint1'.*0\.04"):
        RobotModel.from_urdf(
            "erd:panda_description/urdf/panda.urdf",
            "panda_hand_tcp",
            locked_joints={"panda_finger_joint1": 0.5, "panda_finger_joint2": 0.0},
        )
    with pytest.raises(ModelError, match="lock value nan of joint 'j3'"):
        RobotModel.from_mjcf(ARM3, "tool", locked_joints={"j3": float("nan")})


def test_nan_armature(tmp_path: Path) -> None:
    path = tmp_path / "arm2.urdf"
    path.write_text(_urdf())
    with pytest.raises(ModelError, match=r"armature must be finite.*'j1': nan"):
        RobotModel.from_urdf(path, "tip", armature=float("nan"))
    with pytest.raises(ModelError, match=r"armature must be finite.*\{'j2': nan\}"):
        RobotModel.from_urdf(path, "tip", armature={"j1": 0.1, "j2": float("nan")})
    with pytest.raises(ModelError, match="damping of joint 'j1' must be a number, got 'x'"):
        RobotModel.from_urdf(path, "tip", damping={"j1": "x", "j2": 0.1})


def test_torque_limit_for_no_joint() -> None:
    with pytest.raises(UnknownJointError, match="unknown joint 'j4'; valid joint names: j1, j2"):
        RobotModel.from_mjcf(ARM3, "tool", torque_limits={"j1": 5.0, "j4": 5.0})


def test_bare_string_as_joint_list() -> None:
    r = robot("humanoid_arm")
    with pytest.raises(ArgumentTypeError, match=r"not the string 'shoulder_roll'.*\['shoulder"):
        r.joint_indices("shoulder_roll")  # type: ignore[arg-type]
    with pytest.raises(ArgumentTypeError, match=r"valid joint names: .*shoulder_roll"):
        JointSelection.of(r, "shoulder_roll")  # type: ignore[arg-type]
    assert r.joint_indices(["shoulder_roll"]) == (1,)


def test_none_as_joint_list() -> None:
    r = robot("humanoid_arm")
    with pytest.raises(ArgumentTypeError, match=r"got None .*valid joint names: .*elbow_pitch"):
        r.joint_indices(None)  # type: ignore[arg-type]
    with pytest.raises(ArgumentTypeError, match="got None"):
        JointSelection.of(r, None)  # type: ignore[arg-type]
    with pytest.raises(UnknownRobotError, match=r"valid robot names: .*humanoid_arm, panda"):
        load_robot(None)  # type: ignore[arg-type]


def test_selection_of_another_robot_size() -> None:
    r = robot("panda")
    other = JointSelection(3, (1,))
    with pytest.raises(SelectionError, match="is for 3 joints, but robot 'panda' has 7 joints"):
        JointSelection.of(r, other)
    with pytest.raises(SelectionError, match="is for 3 joints"):
        as_selection(r, other)
    with pytest.raises(SelectionError, match="is for 3 joints"):
        other.sized(r.nq)
    mine = JointSelection.of(r, JointSelection(7, (3,)))
    assert mine.failed == (3,) and mine.names == ("panda_joint4",)
    assert as_selection(r, None) == JointSelection.full(7)
    with pytest.raises(SelectionError, match="joint indices"):
        JointSelection(7, ("panda_joint1",))  # type: ignore[arg-type]


def test_robot_loading_errors_are_caught_as_model_errors(tmp_path: Path) -> None:
    """File and robot.json problems are caught by ``except ModelError``; every loading problem
    by ``except FtcError``."""
    bad = tmp_path / "bad.urdf"
    bad.write_text(_urdf()[:-20])
    cfg = _robot_json(tmp_path, {"urdf": "arm2.urdf", "end_effector": "tip", "armatures": 0.1})
    for call, cls in (
        (lambda: RobotModel.from_urdf(bad, "tip"), ModelFileError),
        (lambda: load_robot(str(cfg)), RobotConfigError),
    ):
        with pytest.raises(ModelError) as info:
            call()
        assert type(info.value) is cls
    for call, cls in (
        (lambda: robot("humanoid_arm").joint_indices("elbow_pitch"), ArgumentTypeError),
        (lambda: load_robot("no_such_robot"), UnknownRobotError),
    ):
        with pytest.raises(FtcError) as info:
            call()
        assert type(info.value) is cls
