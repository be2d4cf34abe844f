"""Import MuJoCo so that an unknown ``MUJOCO_GL`` cannot break code that never renders.

``import mujoco`` selects its OpenGL backend from ``MUJOCO_GL`` and raises on a value it does not
know, so a bad value in the environment would break every import of this package. ``ftc_opt``
imports this module (which calls :func:`import_mujoco_without_gl`) before anything imports MuJoCo;
rendering then reports the bad value as a :class:`~ftc_opt.errors.RenderError`
(:mod:`ftc_opt.sim.render`).
"""

from __future__ import annotations

import os
import sys

MUJOCO_GL_ACCEPTED = frozenset(
    {"", "disable", "disabled", "off", "false", "0", "enable", "enabled", "on", "true", "1"}
    | {"glfw", "glx", "egl", "osmesa"}
)
"""``MUJOCO_GL`` values with which ``import mujoco`` succeeds on Linux."""


def import_mujoco_without_gl() -> None:
    """Import MuJoCo so that an unknown ``MUJOCO_GL`` cannot break commands that never render.

    ``import mujoco`` selects its OpenGL backend from ``MUJOCO_GL`` and raises on a value it
    does not know. If the value is such, MuJoCo is imported with the backend disabled and the
    variable is restored; ``render`` then reports the bad value as a RenderError.
    """
    value = os.environ.get("MUJOCO_GL")
    if value is None or value.strip().lower() in MUJOCO_GL_ACCEPTED or "mujoco" in sys.modules:
        return
    os.environ["MUJOCO_GL"] = "disable"
    try:
        import mujoco  # noqa: F401
    finally:
        os.environ["MUJOCO_GL"] = value


import_mujoco_without_gl()
