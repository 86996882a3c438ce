"""Cameras, rendering and the viewer window of the env.

:class:`EnvViews` is the part of :class:`~gromp_envs.core.base.GrompEnv` that shows the scene:
camera names and validation of ``render_camera``, ``render()`` (offscreen frames through
:class:`~gromp_envs.core.rendering.OffscreenRenderer`, or MuJoCo's passive viewer for
``render_mode="human"``) and ``close()``. :func:`display_available` says whether a window can
be opened at all.
"""

from __future__ import annotations

import numbers
import os
import sys
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from numpy.typing import NDArray

from gromp_envs.core.rendering import OffscreenRenderer

__all__ = ["EnvViews", "display_available"]


def display_available() -> bool:
    """Whether a window can plausibly be opened (a display on Linux; always elsewhere)."""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


class EnvViews:
    """Camera and rendering methods of :class:`~gromp_envs.core.base.GrompEnv` (a mixin of it)."""

    @property
    def camera_names(self) -> tuple[str, ...]:
        """Names of the model's cameras (valid ``render_camera`` values besides ids and -1)."""
        names = (self.model.camera(i).name for i in range(self.model.ncam))
        return tuple(n for n in names if n)

    def _check_camera(self, camera: Any) -> str | int:
        """Validate a ``render_camera`` value (name, id or -1) and return it unchanged."""
        if isinstance(camera, str):
            if camera not in self.camera_names:
                raise ValueError(
                    f"render_camera {camera!r} is not a camera of {type(self).__name__}; "
                    f"its cameras are {list(self.camera_names)} (or an id, or -1 for free)"
                )
            return camera
        if isinstance(camera, bool | np.bool_) or not isinstance(camera, numbers.Integral):
            raise TypeError(
                f"render_camera must be a camera name or id, got {type(camera).__name__} {camera!r}"
            )
        if not -1 <= camera < self.model.ncam:
            raise ValueError(
                f"render_camera id must be in [-1, {self.model.ncam - 1}], got {camera}"
            )
        return int(camera)

    def _camera_id(self) -> int:
        camera = self._check_camera(self.render_camera)
        if isinstance(camera, str):
            return int(mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera))
        return camera

    def render(self) -> NDArray[np.uint8] | None:
        """Render the current state from ``render_camera``.

        Returns:
            ``render_mode="rgb_array"``: a new uint8 frame ``(render_height, render_width, 3)``.
            ``render_mode="human"``: ``None``, after updating the viewer window.
            ``render_mode=None``: ``None`` (with a warning).

        Raises:
            RuntimeError: if no OpenGL backend can be loaded (the message names the backends
                tried), or the viewer window cannot be opened.
        """
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array'")
            return None
        if self.render_mode == "human":
            self._render_human()
            return None
        if self._renderer is None:
            self._renderer = OffscreenRenderer(self.model, self.render_width, self.render_height)
        return self._renderer.render(self.data, self._camera_id())

    def _render_human(self) -> None:
        """Open (first call) and refresh MuJoCo's passive viewer on the env's state."""
        if self._viewer is not None and not self._viewer.is_running():
            self._viewer = None  # the user closed the window: open a new one
        if self._viewer is None:
            try:
                import mujoco.viewer

                self._viewer = mujoco.viewer.launch_passive(
                    self.model, self.data, show_left_ui=False, show_right_ui=False
                )
            except Exception as exc:
                raise RuntimeError(
                    f"render_mode='human' could not open MuJoCo's viewer: {type(exc).__name__}: "
                    f"{exc}; use render_mode='rgb_array' for headless frames"
                ) from exc
            cam = self._camera_id()
            if cam >= 0:
                self._viewer.cam.type = int(mujoco.mjtCamera.mjCAMERA_FIXED)
                self._viewer.cam.fixedcamid = cam
        self._viewer.sync()

    def close(self) -> None:
        """Release the renderer, the viewer window and the sensor's resources."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
        close = getattr(self.tactile, "close", None)
        if callable(close):
            close()
