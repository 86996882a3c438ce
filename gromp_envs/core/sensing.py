"""Adapter between the base env and the tactile sensor of :mod:`gromp_envs.tactile`.

:func:`make_tactile_sensor` builds the :class:`gromp_envs.tactile.sensor.TactileSensor` of an
env (imported on first use). There is no stand-in: a broken tactile package is an import error,
never a silent all-zero shear field.
"""

from __future__ import annotations

from typing import Protocol

import mujoco
import numpy as np
from numpy.typing import NDArray

# Shapes and modes are defined once, in gromp_envs.layout.
from gromp_envs.layout import (  # noqa: F401 (re-exported)
    IMAGE_SHAPE,
    PRESSURE_SHAPE,
    SHEAR_SHAPE,
    TACTILE_MODES,
)


class TactileSensorLike(Protocol):
    """The tactile sensor API the envs rely on (see the project's contracts)."""

    def reset(self, data: mujoco.MjData) -> None: ...

    def update(self, data: mujoco.MjData) -> None: ...

    @property
    def shear(self) -> NDArray[np.float32]: ...

    @property
    def pressure(self) -> NDArray[np.float32]: ...

    def images(self) -> NDArray[np.uint8]: ...


def make_tactile_sensor(
    model: mujoco.MjModel,
    mode: str = "flow",
    render_images: bool = False,
    flow_preset: str = "gelslim",
) -> TactileSensorLike:
    """Build the tactile sensor for ``model``.

    Raises:
        ValueError: if ``mode`` is not one of :data:`TACTILE_MODES` or ``flow_preset`` not one
            of :data:`gromp_envs.tactile.flow.FLOW_PRESETS`.
    """
    if mode not in TACTILE_MODES:
        raise ValueError(f"tactile mode must be one of {TACTILE_MODES}, got {mode!r}")
    from gromp_envs.tactile.flow import FLOW_PRESETS
    from gromp_envs.tactile.sensor import TactileSensor

    if not isinstance(flow_preset, str) or flow_preset not in FLOW_PRESETS:
        raise ValueError(f"flow_preset must be one of {list(FLOW_PRESETS)}, got {flow_preset!r}")
    return TactileSensor(model, mode=mode, render_images=render_images, flow_preset=flow_preset)
