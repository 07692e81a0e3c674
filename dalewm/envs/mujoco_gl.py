"""Headless MuJoCo rendering shared by the MuJoCo tasks (Reacher, Cube).

Every MuJoCo task module imports this module before ``mujoco`` or ``dm_control`` so that
``MUJOCO_GL`` defaults to ``egl``: without it MuJoCo tries GLFW and fails on a machine with no
display. Both tasks render through the one path here, a plain ``mujoco.Renderer`` on the task's own
``MjModel``/``MjData``; a dm-control renderer next to a ``mujoco.Renderer`` in one process fails on
EGL with EGL_BAD_DISPLAY (SPEC section 12), so dm-control's renderer is never used.

``FrameRenderer`` renders one fixed camera at the task's resolution. With ``fast=True`` (the
default) shadows, reflections, skybox, haze and multisampling are off: the frames lose nothing a
world model needs and render several times faster on Mesa's llvmpipe. ``fast=False`` keeps the
model's own MuJoCo settings, for benchmarks against the defaults.
"""

from __future__ import annotations

import os
import sys

# MuJoCo and dm-control read MUJOCO_GL once, when they are first imported.
_IMPORTED_TOO_LATE = "mujoco" in sys.modules and "MUJOCO_GL" not in os.environ
os.environ.setdefault("MUJOCO_GL", "egl")

import atexit  # noqa: E402
import weakref  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

EGL_PACKAGES = "libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0"

# Scene flags that cost time on a CPU rasteriser and add nothing a world model needs.
_SLOW_SCENE_FLAGS = (
    mujoco.mjtRndFlag.mjRND_SHADOW,
    mujoco.mjtRndFlag.mjRND_REFLECTION,
    mujoco.mjtRndFlag.mjRND_SKYBOX,
    mujoco.mjtRndFlag.mjRND_FOG,
    mujoco.mjtRndFlag.mjRND_HAZE,
)

_live: "weakref.WeakSet[FrameRenderer]" = weakref.WeakSet()
_exit_hook_registered = False


def _close_all_at_exit() -> None:
    """Free every live GL context before MuJoCo's EGL display is terminated at exit."""
    for renderer in list(_live):
        renderer.close()


def _gl_error(exc: BaseException) -> RuntimeError:
    backend = os.environ.get("MUJOCO_GL", "")
    if _IMPORTED_TOO_LATE:
        hint = (
            "mujoco was imported before dalewm.envs.mujoco_gl with MUJOCO_GL unset, so it chose GLFW, which "
            "needs a display; set MUJOCO_GL=egl in the environment (or import dalewm.envs.reacher / "
            f"dalewm.envs.cube before mujoco); EGL needs the Debian packages {EGL_PACKAGES}"
        )
    elif backend.lower() == "egl":
        hint = (
            f"EGL (MUJOCO_GL=egl) is unusable here: install the Debian packages {EGL_PACKAGES} "
            "(apt-get install -y " + EGL_PACKAGES + "), which give Mesa's llvmpipe software renderer"
        )
    else:
        hint = f"MUJOCO_GL={backend!r} is unusable here; unset it or set MUJOCO_GL=egl for headless rendering"
    return RuntimeError(f"MuJoCo cannot create an OpenGL context: {hint}. Cause: {type(exc).__name__}: {exc}")


class FrameRenderer:
    """A ``mujoco.Renderer`` for one camera of one model, created on the first frame.

    Not thread-safe (an OpenGL context is current on one thread); one per task instance.
    """

    def __init__(self, model: mujoco.MjModel, resolution: int, camera: str, fast: bool = True):
        self.model = model
        self.resolution = int(resolution)
        self.fast = bool(fast)
        self._camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if self._camera_id < 0:
            raise ValueError(f"camera {camera!r} is not in the model")
        self._renderer: mujoco.Renderer | None = None
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = self._camera_id
        self._option = mujoco.MjvOption()

    def _open(self) -> mujoco.Renderer:
        global _exit_hook_registered
        vis = self.model.vis
        # The offscreen framebuffer must hold the frame; multisampling is a framebuffer property,
        # so it is chosen here, before the GL context exists.
        vis.global_.offwidth = max(int(vis.global_.offwidth), self.resolution)
        vis.global_.offheight = max(int(vis.global_.offheight), self.resolution)
        if self.fast:
            vis.quality.offsamples = 0
        try:
            renderer = mujoco.Renderer(self.model, height=self.resolution, width=self.resolution)
        except Exception as exc:  # noqa: BLE001 - ImportError, RuntimeError, mujoco.FatalError, ctypes errors
            raise _gl_error(exc) from exc
        if self.fast:
            for flag in _SLOW_SCENE_FLAGS:
                renderer.scene.flags[flag] = 0
        self._renderer = renderer
        _live.add(self)
        if not _exit_hook_registered:
            # Registered after MuJoCo's own EGL exit hook (made with the first context), so it runs first.
            atexit.register(_close_all_at_exit)
            _exit_hook_registered = True
        return renderer

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """The camera's frame of ``data`` (whose derived quantities must be up to date), uint8 (R, R, 3)."""
        renderer = self._renderer if self._renderer is not None else self._open()
        renderer.update_scene(data, camera=self._camera, scene_option=self._option)
        return renderer.render()

    def close(self) -> None:
        renderer, self._renderer = self._renderer, None
        if renderer is not None:
            try:
                renderer.close()
            finally:
                _live.discard(self)

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - a finaliser must not raise (interpreter shutdown)
            pass
