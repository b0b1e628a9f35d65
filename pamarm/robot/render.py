"""Pictures of the arm: an arm state drawn with MuJoCo's renderer (offscreen) or its viewer.

Drawing only, no control: :class:`ArmRenderer` poses its own copy of the model at the given
joint angles (and its mocap bodies, e.g. the table-tennis scene's ball, where given), draws the
desired pose as a translucent ghost arm, writes the time in the top left corner and returns the
image. The model is the arm's by default, or a scene holding it (``pamarm.world.scene``) with the
arm's joint angles at the ``qpos`` addresses given. :meth:`ArmRenderer.project` maps a world
point to its pixel (the camera's intrinsics and extrinsics). :class:`ArmViewer` shows the same in MuJoCo's
interactive viewer (a display is needed).

OpenGL back end: ``MUJOCO_GL`` names it (``egl``, ``osmesa`` or ``glfw``); unset, a machine
without a display (Linux, no ``DISPLAY``/``WAYLAND_DISPLAY``) tries EGL (GPU or Mesa's
software EGL), then OSMesa, and one with a display uses GLFW.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from pamarm.robot.model import load_model

GHOST_RGBA = (0.1, 0.9, 0.2, 0.4)
"""Color of the desired-pose ghost arm (RGBA)."""
HEADLIGHT_AMBIENT, HEADLIGHT_DIFFUSE = (0.35, 0.35, 0.35), (0.6, 0.6, 0.6)
"""Camera headlight of the pictures (RGB intensities; MuJoCo's defaults are 0.1 and 0.4)."""
HEADLESS_BACKENDS = ("egl", "osmesa")
"""OpenGL back ends tried in order when ``MUJOCO_GL`` is unset and there is no display."""


@dataclass(frozen=True)
class CameraView:
    """A free camera looking at ``lookat`` (m) from ``distance`` (m), azimuth and elevation in deg."""

    lookat: tuple[float, float, float] = (0.0, 0.0, 0.25)
    distance: float = 1.5
    azimuth: float = 120.0
    elevation: float = -15.0


def has_display() -> bool:
    """True where a window can open: Windows, macOS, or ``DISPLAY``/``WAYLAND_DISPLAY`` set."""
    if sys.platform in ("win32", "darwin"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _gl_context(width: int, height: int) -> Any:
    """An OpenGL context for offscreen rendering, from ``MUJOCO_GL`` or the headless fallbacks."""
    requested = os.environ.get("MUJOCO_GL", "").lower().strip()
    if requested:
        names = (requested,)
    elif sys.platform.startswith("linux") and not has_display():
        names = HEADLESS_BACKENDS
    else:
        names = ("glfw",)
    errors = []
    for name in names:
        try:
            if name == "egl":
                from mujoco.egl import GLContext
            elif name == "osmesa":
                from mujoco.osmesa import GLContext
            elif name == "glfw":
                from mujoco.glfw import GLContext
            else:
                raise ValueError(f"MUJOCO_GL must be one of egl, osmesa, glfw; got {requested!r}")
            return GLContext(width, height)
        except ValueError:
            raise
        except Exception as err:  # each back end fails in its own way (ImportError, GL errors)
            errors.append(f"{name}: {type(err).__name__}: {err}")
    raise RuntimeError(
        "no OpenGL context for MuJoCo's renderer (" + "; ".join(errors) + "). Headless: install Mesa's EGL "
        "(libegl1) and run with MUJOCO_GL=egl, or OSMesa (libosmesa6) and MUJOCO_GL=osmesa."
    )


def _display_model(model: mujoco.MjModel | None = None) -> mujoco.MjModel:
    """``model`` (None: the arm's, ``arm.xml``) for drawing, with a brighter headlight than the default."""
    model = load_model() if model is None else model
    model.vis.headlight.ambient[:] = HEADLIGHT_AMBIENT
    model.vis.headlight.diffuse[:] = HEADLIGHT_DIFFUSE
    return model


def _ghost_geoms(model: mujoco.MjModel, data: mujoco.MjData, scene: mujoco.MjvScene) -> None:
    """Append the geoms of the arm's moving bodies (those on a joint), posed as in ``data``, to ``scene``
    in the ghost color."""
    rgba = np.array(GHOST_RGBA, dtype=np.float32)
    for g in range(model.ngeom):
        moving = model.body_dofnum[model.body_weldid[model.geom_bodyid[g]]] > 0
        if not moving or scene.ngeom >= scene.maxgeom:
            continue
        # mjv_initGeom expands a geom's model size (radius, half-length, ...) as MuJoCo's own scene does.
        mujoco.mjv_initGeom(
            scene.geoms[scene.ngeom],
            int(model.geom_type[g]),
            model.geom_size[g],
            data.geom_xpos[g],
            data.geom_xmat[g],
            rgba,
        )
        scene.ngeom += 1


SIZE_RANGE = (16, 4096)
"""Smallest and largest image width and height, pixels."""


def check_size(width: int, height: int) -> None:
    """Refuse an image size that is not two integers in :data:`SIZE_RANGE` (``ValueError``)."""
    lo, hi = SIZE_RANGE
    if not (isinstance(width, int) and isinstance(height, int) and lo <= width <= hi and lo <= height <= hi):
        raise ValueError(
            f"width and height must be integers in [{lo}, {hi}] pixels, got {width!r} x {height!r}"
        )


class ArmRenderer:
    """Offscreen pictures of the arm, (height, width, 3) uint8 RGB.

    Args:
        width, height: image size, pixels.
        view: the camera.
        model: what to draw (None: the arm's model); a scene holding the arm gives ``joints``.
        joints: (4,) the ``qpos`` addresses of the arm's joint angles (None: ``qpos[:4]``).
    """

    def __init__(
        self,
        width: int = 640,
        height: int = 480,
        view: CameraView | None = None,
        model: mujoco.MjModel | None = None,
        joints: np.ndarray | None = None,
    ) -> None:
        check_size(width, height)
        self.model = _display_model(model)
        self._joints = np.arange(4) if joints is None else np.asarray(joints)
        self.model.vis.global_.offwidth = max(width, self.model.vis.global_.offwidth)
        self.model.vis.global_.offheight = max(height, self.model.vis.global_.offheight)
        self.width, self.height = width, height
        self.view = CameraView() if view is None else view
        self._data = mujoco.MjData(self.model)
        self._ghost = mujoco.MjData(self.model)
        self._scene = mujoco.MjvScene(self.model, maxgeom=2 * self.model.ngeom + 10)
        self._option = mujoco.MjvOption()
        self._option.sitegroup[:] = 0  # the tool site is a point, not part of the arm
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self._camera.lookat[:] = self.view.lookat
        self._camera.distance = self.view.distance
        self._camera.azimuth = self.view.azimuth
        self._camera.elevation = self.view.elevation
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._gl = _gl_context(width, height)
        self._gl.make_current()
        self._context = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        self._pixels = np.empty((height, width, 3), dtype=np.uint8)

    def render(
        self,
        q: np.ndarray,
        q_des: np.ndarray | None = None,
        t: float | None = None,
        mocap: np.ndarray | None = None,
        caption: str | None = None,
    ) -> np.ndarray:
        """The arm at joint angles ``q`` (4,) rad, the ghost at ``q_des`` (4,) rad if given, time ``t`` s,
        the model's mocap bodies at ``mocap`` (n_mocap, 3) m if given (the scene's ball), and a
        ``caption`` line in the bottom left corner if given."""
        if mocap is not None:
            self._data.mocap_pos[:] = mocap
        self._pose(self._data, q)
        self._gl.make_current()
        mujoco.mjv_updateScene(
            self.model, self._data, self._option, None, self._camera, mujoco.mjtCatBit.mjCAT_ALL, self._scene
        )
        if q_des is not None:
            self._pose(self._ghost, q_des)
            _ghost_geoms(self.model, self._ghost, self._scene)
        mujoco.mjr_render(self._rect, self._scene, self._context)
        if t is not None:
            mujoco.mjr_overlay(
                mujoco.mjtFont.mjFONT_BIG,
                mujoco.mjtGridPos.mjGRID_TOPLEFT,
                self._rect,
                f"t = {t:.2f} s",
                "",
                self._context,
            )
        if caption:
            mujoco.mjr_overlay(
                mujoco.mjtFont.mjFONT_NORMAL,
                mujoco.mjtGridPos.mjGRID_BOTTOMLEFT,
                self._rect,
                caption,
                "",
                self._context,
            )
        mujoco.mjr_readPixels(self._pixels, None, self._rect, self._context)
        return np.flipud(self._pixels).copy()

    def project(self, point: np.ndarray) -> np.ndarray:
        """Pixel ``(column, row)`` of world ``point`` (3,) m in the last rendered image (pinhole camera)."""
        # The scene holds one camera per eye, half the inter-pupillary distance either side.
        eyes = self._scene.camera
        forward, up = np.array(eyes[0].forward), np.array(eyes[0].up)
        right = np.cross(forward, up)
        d = np.asarray(point, dtype=float) - 0.5 * (np.array(eyes[0].pos) + np.array(eyes[1].pos))
        x, y, z = d @ right, d @ up, d @ forward
        focal = 0.5 * self.height / np.tan(np.deg2rad(self.model.vis.global_.fovy) / 2.0)
        return np.array([0.5 * self.width + focal * x / z, 0.5 * self.height - focal * y / z])

    def _pose(self, data: mujoco.MjData, q: np.ndarray) -> None:
        q = np.asarray(q, dtype=float)
        if q.shape != self._joints.shape or not np.isfinite(q).all():
            raise ValueError(f"q must be {self._joints.size} finite joint angles in rad, got {q!r}")
        data.qpos[self._joints] = q
        mujoco.mj_kinematics(self.model, data)

    def close(self) -> None:
        """Release the OpenGL context (the renderer cannot draw afterwards)."""
        if self._gl is not None:
            self._context.free()
            self._gl.free()
            self._gl = None

    def __enter__(self) -> ArmRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class ArmViewer:
    """MuJoCo's interactive viewer showing arm states (:meth:`show`); needs a display.

    Raises:
        RuntimeError: without a display (the message says so).
    """

    def __init__(
        self,
        view: CameraView | None = None,
        model: mujoco.MjModel | None = None,
        joints: np.ndarray | None = None,
    ) -> None:
        if not has_display():
            raise RuntimeError(
                "MuJoCo's viewer needs a display (DISPLAY or WAYLAND_DISPLAY is unset); "
                "render a video instead: pamarm render RUN_DIR"
            )
        import mujoco.viewer

        self.model = _display_model(model)
        self._joints = np.arange(4) if joints is None else np.asarray(joints)
        self._data = mujoco.MjData(self.model)
        self._ghost = mujoco.MjData(self.model)
        self._handle = mujoco.viewer.launch_passive(self.model, self._data)
        view = CameraView() if view is None else view
        with self._handle.lock():
            self._handle.cam.lookat[:] = view.lookat
            self._handle.cam.distance = view.distance
            self._handle.cam.azimuth = view.azimuth
            self._handle.cam.elevation = view.elevation

    @property
    def running(self) -> bool:
        """False once the user closed the window."""
        return self._handle.is_running()

    def show(self, q: np.ndarray, q_des: np.ndarray | None = None, mocap: np.ndarray | None = None) -> None:
        """Show the arm at ``q`` (4,) rad, the ghost at ``q_des`` (4,) rad and the mocap bodies at
        ``mocap`` (n_mocap, 3) m if given."""
        with self._handle.lock():
            if mocap is not None:
                self._data.mocap_pos[:] = mocap
            self._data.qpos[self._joints] = q
            mujoco.mj_kinematics(self.model, self._data)
            scene = self._handle.user_scn
            scene.ngeom = 0
            if q_des is not None:
                self._ghost.qpos[self._joints] = q_des
                mujoco.mj_kinematics(self.model, self._ghost)
                _ghost_geoms(self.model, self._ghost, scene)
        self._handle.sync()

    def close(self) -> None:
        """Close the window."""
        self._handle.close()
