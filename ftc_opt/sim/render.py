"""Rendering a logged episode to an MP4 video, headlessly, with MuJoCo's EGL renderer.

MuJoCo chooses its OpenGL backend from ``MUJOCO_GL`` when ``mujoco`` is first imported, and
refuses to import at all with a value it does not know. Nothing here touches OpenGL before
:func:`render_episode` is called: the EGL context class is installed only for the renderer's
creation, and an unusable ``MUJOCO_GL`` is reported as a :class:`~ftc_opt.errors.RenderError`
naming the valid values.
"""

from __future__ import annotations

import copy
import math
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from .._validate import as_vector
from ..errors import RenderError, SimulationError
from ..model.robot import RobotModel
from .log import EpisodeResult

__all__ = ["MUJOCO_GL_VALUES", "render_episode"]

MUJOCO_GL_VALUES: tuple[str, ...] = ("egl", "osmesa", "glx", "glfw")
"""``MUJOCO_GL`` values MuJoCo accepts on Linux that select a backend (it also accepts
"disable", "off", "enable" and the like)."""


def _check_mujoco_gl() -> None:
    value = os.environ.get("MUJOCO_GL", "egl").strip().lower()
    if value not in MUJOCO_GL_VALUES:
        raise RenderError(
            f"MUJOCO_GL={value!r} selects no OpenGL backend for rendering; valid values: "
            f"{', '.join(MUJOCO_GL_VALUES)} (egl for headless rendering, the default)"
        )


@contextmanager
def _egl_context_class() -> Iterator[None]:
    """Make ``mujoco.Renderer`` create an EGL context even if mujoco was imported before
    ``MUJOCO_GL=egl`` was set (mujoco reads the variable once, at import)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    if os.environ["MUJOCO_GL"].strip().lower() != "egl":
        yield
        return
    try:
        from mujoco.egl import GLContext as EglContext
        from mujoco.rendering.classic import gl_context
    except Exception as exc:  # pragma: no cover - depends on the system's libEGL
        raise RenderError(f"MuJoCo's EGL backend cannot be loaded: {exc}") from exc
    old = getattr(gl_context, "GLContext", None)
    gl_context.GLContext = EglContext  # type: ignore[attr-defined]
    try:
        yield
    finally:
        gl_context.GLContext = old  # type: ignore[attr-defined]


def _camera(
    m: mujoco.MjModel,
    d: mujoco.MjData,
    log: EpisodeResult,
    azimuth: float | None,
    elevation: float,
    distance: float | None,
    lookat: ArrayLike | None,
) -> mujoco.MjvCamera:
    """A free camera looking at the arm and the hand path, from the side the hand reaches to."""
    d.qpos[:] = log.q[0]
    mujoco.mj_forward(m, d)
    base = d.xpos[m.jnt_bodyid[0]].copy()
    hand = np.vstack([log.x, log.x_d]) if log.n_ticks else base[None]
    pts = np.vstack([d.xpos[1:], hand])
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = centre if lookat is None else as_vector(lookat, 3, "lookat")
    radius = float(np.max(np.linalg.norm(pts - cam.lookat, axis=1))) + 0.05
    half_fov = math.radians(0.5 * float(m.vis.global_.fovy))
    cam.distance = 1.15 * radius / math.tan(half_fov) if distance is None else float(distance)
    if azimuth is None:
        reach = hand.mean(axis=0) - base
        phi = (
            math.degrees(math.atan2(reach[1], reach[0])) if np.linalg.norm(reach[:2]) > 1e-3 else 0
        )
        azimuth = phi + 45.0 + 180.0  # camera 45° off the reach direction, looking back at it
    cam.azimuth = azimuth
    cam.elevation = elevation
    return cam


def render_episode(
    robot: RobotModel,
    log: EpisodeResult | str | Path,
    path: str | Path,
    fps: float = 30.0,
    width: int = 640,
    height: int = 480,
    *,
    azimuth: float | None = None,
    elevation: float = -20.0,
    distance: float | None = None,
    lookat: ArrayLike | None = None,
    show_reference: bool = True,
) -> Path:
    """Render a logged episode to an MP4 (H.264) headlessly with MuJoCo's EGL renderer.

    Frames are taken at t = 0, 1/fps, ... up to the last logged tick, each showing the logged q
    of the latest tick at or before that time (the MuJoCo model is not simulated again). The hand
    reference x_d is drawn as a green sphere; the link moved by a failed joint is tinted red
    (blue when the joint is locked). Shadows and reflections are off; a 640 x 480 frame takes
    about 10-15 ms to render on a 2-core CPU, plus encoding. The camera (azimuth and elevation
    in degrees, distance in m, lookat in world coordinates) frames the arm and the hand path
    unless given.

    Needs ``imageio`` and ``imageio-ffmpeg``; raises :class:`RenderError` if either is missing or
    no EGL context can be created. Returns the path written.
    """
    _check_mujoco_gl()
    result = log if isinstance(log, EpisodeResult) else EpisodeResult.load_log(log)
    if result.n_ticks == 0:
        raise SimulationError("the log has no tick to render")
    if tuple(result.joint_names) != tuple(robot.joint_names):
        raise SimulationError(f"the log is of {result.robot_name}, not of {robot.name}")
    if not (fps > 0 and width > 0 and height > 0):
        raise SimulationError("fps, width and height must be positive")
    try:
        import imageio.v2 as imageio
    except ImportError as exc:
        raise RenderError(
            "rendering needs imageio and imageio-ffmpeg (pip install imageio imageio-ffmpeg)"
        ) from exc
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    m = copy.copy(robot.mj_model)
    m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), width)
    m.vis.global_.offheight = max(int(m.vis.global_.offheight), height)
    m.vis.headlight.ambient[:] = 0.35
    m.vis.headlight.diffuse[:] = 0.75
    d = mujoco.MjData(m)
    cam = _camera(m, d, result, azimuth, elevation, distance, lookat)
    try:
        with _egl_context_class():
            renderer = mujoco.Renderer(m, height, width)
    except RenderError:
        raise
    except Exception as exc:
        raise RenderError(f"cannot create a headless OpenGL (EGL) context: {exc}") from exc
    scene = renderer.scene
    scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
    frame_t = np.arange(0.0, result.t[-1] + 1e-9, 1.0 / fps)
    rows = np.clip(np.searchsorted(result.t, frame_t + 1e-9, side="right") - 1, 0, None)
    eye = np.eye(3).ravel()
    green = np.array([0.1, 0.85, 0.2, 0.8], dtype=np.float32)
    red = np.array([0.9, 0.15, 0.1, 1.0], dtype=np.float32)
    blue = np.array([0.2, 0.35, 0.95, 1.0], dtype=np.float32)
    # Encode into a temporary file beside the destination, then rename it into place, so an
    # interrupted render never leaves a truncated video under the final name.
    fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".mp4")
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        writer = imageio.get_writer(
            str(tmp),
            format="FFMPEG",  # type: ignore[arg-type]
            mode="I",
            fps=fps,
            codec="libx264",
            pixelformat="yuv420p",
            macro_block_size=2,
            ffmpeg_log_level="error",
        )
    except Exception as exc:
        renderer.close()
        tmp.unlink(missing_ok=True)
        raise RenderError(
            f"cannot open an FFMPEG writer (pip install imageio-ffmpeg): {exc}"
        ) from exc
    try:
        for r in rows:
            d.qpos[:] = result.q[r]
            mujoco.mj_forward(m, d)
            renderer.update_scene(d, cam)
            failed_bodies = {
                int(m.jnt_bodyid[j]): blue if result.locked[r, j] else red
                for j in np.flatnonzero(result.failed[r])
            }
            if failed_bodies:  # tint the links that failed joints move
                for g in range(scene.ngeom):
                    sg = scene.geoms[g]
                    if sg.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                        tint = failed_bodies.get(int(m.geom_bodyid[sg.objid]))
                        if tint is not None:
                            sg.rgba[:] = tint
            if show_reference and scene.ngeom < scene.maxgeom:
                mujoco.mjv_initGeom(
                    scene.geoms[scene.ngeom],
                    int(mujoco.mjtGeom.mjGEOM_SPHERE),
                    np.array([0.025, 0.0, 0.0]),
                    np.asarray(result.x_d[r], dtype=np.float64),
                    eye,
                    green,
                )
                scene.ngeom += 1
            writer.append_data(renderer.render())
        writer.close()
        os.replace(tmp, path)
    finally:
        writer.close()
        renderer.close()
        tmp.unlink(missing_ok=True)
    return path
