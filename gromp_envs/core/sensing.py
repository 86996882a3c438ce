"""Adapter between the base env and the tactile sensor of :mod:`gromp_envs.tactile`.

:func:`make_tactile_sensor` returns the real :class:`gromp_envs.tactile.sensor.TactileSensor`
when that module is available, and otherwise a :class:`NullTactileSensor` with the same API
whose shear/pressure are zero and whose images are a flat gel colour, so the envs keep working
(and keep their observation contract) without the tactile package.
"""

from __future__ import annotations

import importlib
import importlib.util
from typing import Protocol

import mujoco
import numpy as np
from numpy.typing import NDArray

#: Shear field shape: (x_L, y_L, x_R, y_R) x rows (v) x columns (u).
SHEAR_SHAPE = (4, 13, 18)
#: Pressure field shape: (left, right) x rows x columns.
PRESSURE_SHAPE = (2, 13, 18)
#: Raw gel image shape: (left, right) x H x W x RGB.
IMAGE_SHAPE = (2, 104, 144, 3)
#: Accepted tactile modes.
TACTILE_MODES = ("flow", "direct")


class TactileSensorLike(Protocol):
    """The tactile sensor API the envs rely on (see the project's contracts)."""

    def reset(self, data: mujoco.MjData) -> None: ...

    def update(self, data: mujoco.MjData) -> None: ...

    @property
    def shear(self) -> NDArray[np.float32]: ...

    @property
    def pressure(self) -> NDArray[np.float32]: ...

    def images(self) -> NDArray[np.uint8]: ...


class NullTactileSensor:
    """Stand-in sensor: zero shear and pressure, uniform gel-coloured images."""

    _GEL_RGB = (214, 209, 178)

    def __init__(self, model: mujoco.MjModel, mode: str = "flow", render_images: bool = False):
        del model
        self.mode = mode
        self.render_images = render_images
        self._shear = np.zeros(SHEAR_SHAPE, dtype=np.float32)
        self._pressure = np.zeros(PRESSURE_SHAPE, dtype=np.float32)
        self._images = np.empty(IMAGE_SHAPE, dtype=np.uint8)
        self._images[...] = np.asarray(self._GEL_RGB, dtype=np.uint8)

    def reset(self, data: mujoco.MjData) -> None:
        del data

    def update(self, data: mujoco.MjData) -> None:
        del data

    @property
    def shear(self) -> NDArray[np.float32]:
        return self._shear

    @property
    def pressure(self) -> NDArray[np.float32]:
        return self._pressure

    def images(self) -> NDArray[np.uint8]:
        return self._images.copy()


def tactile_sensor_available() -> bool:
    """Whether :mod:`gromp_envs.tactile.sensor` can be imported."""
    try:
        return importlib.util.find_spec("gromp_envs.tactile.sensor") is not None
    except (ImportError, ValueError):
        return False


def make_tactile_sensor(
    model: mujoco.MjModel, mode: str = "flow", render_images: bool = False
) -> TactileSensorLike:
    """Build the tactile sensor for ``model`` (the null sensor if the real one is missing).

    Raises:
        ValueError: if ``mode`` is not one of :data:`TACTILE_MODES`.
    """
    if mode not in TACTILE_MODES:
        raise ValueError(f"tactile mode must be one of {TACTILE_MODES}, got {mode!r}")
    if tactile_sensor_available():
        module = importlib.import_module("gromp_envs.tactile.sensor")
        return module.TactileSensor(model, mode=mode, render_images=render_images)
    return NullTactileSensor(model, mode=mode, render_images=render_images)
