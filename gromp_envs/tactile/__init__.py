"""Simulated GelSlim-4.0-like tactile sensing: gel model, image rendering, optical flow.

The public entry point is :class:`~gromp_envs.tactile.sensor.TactileSensor`; the submodules
hold the pure parts (``gel``: grid and stick-slip displacement model, ``contacts``: pad contacts
and pressure rasterisation, ``render``: raw gel images, ``flow``: optical-flow shear) and
``scene``: a two-pad MuJoCo scene to test the sensor on its own.

Example:
    >>> import mujoco
    >>> from gromp_envs.tactile import TactileSensor
    >>> from gromp_envs.tactile.scene import PressScene
    >>> scene = PressScene(grip_force=10.0)  # two pads squeezing a 16 x 16 x 12 mm box
    >>> scene.step(30)
    >>> sensor = TactileSensor(scene.model, mode="flow")
    >>> sensor.reset(scene.data)
    >>> scene.set_object(y=0.0002)  # slide the box 0.2 mm along tool +y
    >>> scene.step(1)
    >>> sensor.update(scene.data)
    >>> x_left, x_right = sensor.shear[0, 6, 9], sensor.shear[2, 6, 9]
    >>> bool(x_left < -0.1 and x_right > 0.1)  # mirrored u axes of the two gels
    True
"""

from gromp_envs.tactile.gel import GelParams
from gromp_envs.tactile.sensor import TactileSensor

__all__ = ["GelParams", "TactileSensor"]
