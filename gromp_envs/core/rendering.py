"""Offscreen rendering with a headless OpenGL backend chosen on first use.

MuJoCo's Python bindings pick their OpenGL backend from ``MUJOCO_GL`` when ``mujoco`` is
imported; with the variable unset they pick GLFW, which needs a display, so rendering on a
headless machine fails with ``an OpenGL platform library has not been loaded``. The envs do not
rely on that choice: :class:`OffscreenRenderer` builds its own GL context the first time a frame
is needed, with

* the backend ``MUJOCO_GL`` names (``egl``, ``osmesa``, ``glfw``, ...), when it is set: an
  explicit choice is always respected, whenever it was made;
* otherwise ``egl``, then ``osmesa``: the first one that creates a context is kept for the
  process (:func:`gl_backend` reports it); if neither loads, a :class:`RuntimeError` names both
  and what each said.

``PYOPENGL_PLATFORM``, when set, restricts the automatic choice to that platform (PyOpenGL can
load only one per process).
"""

from __future__ import annotations

import importlib
import os
import sys
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

#: Backends tried, in order, when ``MUJOCO_GL`` is unset.
HEADLESS_BACKENDS = ("egl", "osmesa")
_DISABLED = ("disable", "disabled", "off", "false", "0")

_chosen: tuple[str, type] | None = None  # the automatic choice, kept for the process
_last: str | None = None  # backend of the last context created


def _context_class(backend: str) -> type:
    """The ``GLContext`` class of MuJoCo's module for ``backend`` (imports it)."""
    if backend in ("egl", "osmesa", "glfw", "cgl"):
        return importlib.import_module(f"mujoco.{backend}").GLContext
    cls = getattr(mujoco, "GLContext", None)  # MuJoCo's own choice from MUJOCO_GL
    if cls is None:
        raise RuntimeError(f"MuJoCo has no OpenGL context for MUJOCO_GL={backend!r}")
    return cls


def _forget_pyopengl(platform_before: str | None) -> None:
    """Undo a failed backend import so that the next backend can load PyOpenGL afresh."""
    for name in [m for m in sys.modules if m == "OpenGL" or m.startswith("OpenGL.")]:
        del sys.modules[name]
    for name in [m for m in sys.modules if m in ("mujoco.egl", "mujoco.osmesa")]:
        del sys.modules[name]
    for name in [m for m in sys.modules if m.startswith(("mujoco.egl.", "mujoco.osmesa."))]:
        del sys.modules[name]
    if platform_before is None:
        os.environ.pop("PYOPENGL_PLATFORM", None)
    else:
        os.environ["PYOPENGL_PLATFORM"] = platform_before


def _try_backend(backend: str, width: int, height: int) -> tuple[type, Any]:
    """Load ``backend`` and create a context; on failure leave PyOpenGL as it was."""
    fresh = "OpenGL" not in sys.modules
    platform_before = os.environ.get("PYOPENGL_PLATFORM")
    try:
        cls = _context_class(backend)
        return cls, cls(width, height)
    except Exception:
        if fresh:
            _forget_pyopengl(platform_before)
        raise


def gl_backend() -> str | None:
    """Name of the OpenGL backend of the last renderer created (None before the first)."""
    return _last


def create_gl_context(width: int, height: int) -> tuple[str, Any]:
    """A current-able GL context of at least ``width x height`` and the backend it came from.

    Raises:
        RuntimeError: if ``MUJOCO_GL`` disables rendering, if the backend it names cannot
            create a context, or (``MUJOCO_GL`` unset) if neither ``egl`` nor ``osmesa`` can.
    """
    global _chosen, _last
    requested = os.environ.get("MUJOCO_GL", "").strip().lower()
    if requested in _DISABLED:
        raise RuntimeError(f"rendering is disabled by MUJOCO_GL={requested!r}")
    if requested:
        try:
            cls, ctx = _try_backend(requested, width, height)
        except Exception as exc:
            raise RuntimeError(
                f"MUJOCO_GL={requested!r} could not create an OpenGL context: "
                f"{type(exc).__name__}: {exc}. Unset MUJOCO_GL to try egl then osmesa, or "
                "install the backend's system library (EGL: libegl1; OSMesa: libosmesa6)."
            ) from exc
        _last = requested
        return requested, ctx
    if _chosen is not None:
        _last = _chosen[0]
        return _chosen[0], _chosen[1](width, height)
    platform = os.environ.get("PYOPENGL_PLATFORM", "").strip().lower()
    candidates = [b for b in HEADLESS_BACKENDS if not platform or b == platform]
    errors = []
    for backend in candidates:
        try:
            cls, ctx = _try_backend(backend, width, height)
        except Exception as exc:
            errors.append(f"{backend}: {type(exc).__name__}: {exc}")
            continue
        _chosen = (backend, cls)
        _last = backend
        return backend, ctx
    tried = " and ".join(candidates) if candidates else "none"
    hint = (
        f" (PYOPENGL_PLATFORM={platform!r} allows only that platform)"
        if platform and not candidates
        else ""
    )
    raise RuntimeError(
        "no headless OpenGL backend could be loaded for rendering (MUJOCO_GL is unset, tried "
        f"{tried}{hint}):\n  "
        + "\n  ".join(errors or ["no candidate backend"])
        + "\nInstall EGL (Debian/Ubuntu: apt-get install libegl1) or OSMesa (libosmesa6), or "
        "set MUJOCO_GL to a backend that works on this machine (e.g. glfw with a display)."
    )


class OffscreenRenderer:
    """Render RGB frames of a model from its named cameras into an offscreen buffer.

    A thin replacement for :class:`mujoco.Renderer` whose GL context comes from
    :func:`create_gl_context` (headless by default).

    Args:
        model: the compiled model; its ``vis.global_.offwidth/offheight`` must cover the size.
        width: frame width (px).
        height: frame height (px).

    Raises:
        ValueError: if the size exceeds the model's offscreen buffer.
        RuntimeError: if no OpenGL backend can be loaded (see :func:`create_gl_context`).
    """

    def __init__(self, model: mujoco.MjModel, width: int, height: int) -> None:
        buf_w, buf_h = int(model.vis.global_.offwidth), int(model.vis.global_.offheight)
        if width > buf_w or height > buf_h:
            raise ValueError(
                f"frame size {width}x{height} exceeds the model's offscreen buffer {buf_w}x{buf_h}"
            )
        self.model = model
        self.width, self.height = int(width), int(height)
        self._mjr: mujoco.MjrContext | None = None
        self.backend, self._gl = create_gl_context(self.width, self.height)
        self._gl.make_current()
        self._scene = mujoco.MjvScene(model, maxgeom=10000)
        self._option = mujoco.MjvOption()
        self._camera = mujoco.MjvCamera()
        self._mjr = mujoco.MjrContext(model, int(mujoco.mjtFontScale.mjFONTSCALE_150))
        mujoco.mjr_setBuffer(int(mujoco.mjtFramebuffer.mjFB_OFFSCREEN), self._mjr)
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)

    def render(self, data: mujoco.MjData, camera: int) -> NDArray[np.uint8]:
        """A new ``(height, width, 3)`` uint8 frame of ``data`` from camera id ``camera``.

        ``camera = -1`` is MuJoCo's default free camera.
        """
        if self._mjr is None:
            raise RuntimeError("OffscreenRenderer is closed")
        self._gl.make_current()
        cam = self._camera
        if camera < 0:
            mujoco.mjv_defaultFreeCamera(self.model, cam)
        else:
            cam.type = int(mujoco.mjtCamera.mjCAMERA_FIXED)
            cam.fixedcamid = int(camera)
        mujoco.mjv_updateScene(
            self.model, data, self._option, None, cam, int(mujoco.mjtCatBit.mjCAT_ALL), self._scene
        )
        mujoco.mjr_render(self._rect, self._scene, self._mjr)
        mujoco.mjr_readPixels(self._rgb, None, self._rect, self._mjr)
        return np.flipud(self._rgb).copy()

    def close(self) -> None:
        """Free the MuJoCo render context and the GL context (idempotent)."""
        if self._mjr is not None:
            self._gl.make_current()
            self._mjr.free()
            self._mjr = None
            self._gl.free()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: the GL library may already be gone
            pass


def write_video(frames: Any, path: str | os.PathLike[str], fps: float = 10.0) -> str:
    """Write RGB frames ``(T, H, W, 3)`` uint8 (a sequence or an array) as an MP4 video.

    Uses moviepy (the ``[bench]`` extra), like Gymnasium's ``RecordVideo``. Frames come from
    an env made with ``render_mode="rgb_array"`` (``env.render()`` after each reset and step);
    ``fps`` is usually ``env.metadata["render_fps"]`` (``1 / control_dt``).

    Returns:
        The path written (parent folders are created).

    Raises:
        ValueError: on no frames, or frames that are not ``(H, W, 3)`` uint8 of one size.
        ImportError: without moviepy.
    """
    frames = [np.asarray(f) for f in frames]
    if not frames:
        raise ValueError("write_video needs at least one frame")
    shape = frames[0].shape
    if (
        len(shape) != 3
        or shape[2] != 3
        or any(f.shape != shape or f.dtype != np.uint8 for f in frames)
    ):
        raise ValueError(f"frames must all be (H, W, 3) uint8 of one size, got {shape} first")
    try:
        from moviepy.video.io.ImageSequenceClip import ImageSequenceClip
    except ImportError as exc:
        raise ImportError(
            "write_video needs moviepy: pip install 'gromp-gym[bench]' (or moviepy)"
        ) from exc
    path = os.fspath(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    clip = ImageSequenceClip(frames, fps=fps)
    clip.write_videofile(path, logger=None)
    clip.close()
    return path
