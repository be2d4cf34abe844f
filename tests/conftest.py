"""Shared fixtures: the shipped robots and a third arm that is neither (UR5), loaded once."""

from __future__ import annotations

import ftc_opt  # noqa: F401  # isort: skip  (first: it pins OpenBLAS's kernels, ftc_opt._blas)
import functools

import numpy as np
import pytest

from ftc_opt.indices import FsIndex, GfsIndex
from ftc_opt.model.robot import RobotModel, load_robot
from ftc_opt.model.symbolic import SymbolicDynamics

SHIPPED = ("panda", "humanoid_arm")
"""The robots the controller tests run on (their settings and thresholds are these robots').

Every model test (``any_robot``) also runs on comanplus_arm and on a UR5 from its URDF."""


@functools.cache
def robot(name: str) -> RobotModel:
    if name == "ur5":
        return RobotModel.from_urdf(
            "erd:ur_description/urdf/ur5_joint_limited_robot.urdf", "tool0", armature=0.05
        )
    return load_robot(name)


@functools.cache
def dynamics(name: str) -> SymbolicDynamics:
    return SymbolicDynamics(robot(name))


@functools.cache
def gfs(name: str, joints: tuple[int, ...], mode: str = "vm") -> GfsIndex:
    return GfsIndex(robot(name), list(joints), mode=mode, dynamics=dynamics(name))  # type: ignore[arg-type]


@functools.cache
def fs(name: str, joints: tuple[int, ...], task_space: bool) -> FsIndex:
    return FsIndex(
        robot(name), list(joints), task_space=task_space, mode="vm", dynamics=dynamics(name)
    )


def random_states(name: str, n: int, seed: int = 0):
    """n random (q, q̇, ẍ*) inside the joint limits."""
    r = robot(name)
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield r.random_configuration(rng), rng.normal(0.0, 1.0, r.nq), rng.normal(0.0, 2.0, 3)


@pytest.fixture(params=SHIPPED)
def shipped(request: pytest.FixtureRequest) -> str:
    return request.param


@pytest.fixture(params=(*SHIPPED, "comanplus_arm", "ur5"))
def any_robot(request: pytest.FixtureRequest) -> str:
    return request.param
