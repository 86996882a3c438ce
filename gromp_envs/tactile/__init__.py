"""Simulated GelSlim-4.0-like tactile sensing: gel model, image rendering, optical flow.

The public entry point is :class:`~gromp_envs.tactile.sensor.TactileSensor`; each stage is one
module holding its model and its compiled kernels (``contacts``: pad contacts and their forces;
``pressure``: their rasterisation into per-cell pressure; ``gel``: grid and the elastic
stick-slip displacement under load; ``render``: raw gel images; ``flow``: optical-flow shear),
``sensor`` chains them (``sensor_update``), ``compile`` holds the numba options, ``kernels``
re-exports every kernel, and ``scene`` is a two-pad MuJoCo scene to test the sensor on its own.

Example:
    >>> from gromp_envs.tactile import TactileSensor
    >>> from gromp_envs.tactile.scene import PressScene
    >>> scene = PressScene(grip_force=10.0)  # two pads squeezing a 16 x 16 x 12 mm box
    >>> scene.step(30)
    >>> sensor = TactileSensor(scene.model, mode="flow")
    >>> sensor.reset(scene.data)
    >>> scene.push(fy=8.0)  # pull the box with 8 N along tool +y: it sticks, the gels shear
    >>> scene.step(2)
    >>> sensor.update(scene.data)
    >>> x_left, x_right = sensor.shear[0, 6, 9], sensor.shear[2, 6, 9]
    >>> bool(x_left < -0.1 and x_right > 0.1)  # mirrored u axes of the two gels
    True
    >>> scene.push()  # unloaded: the gel springs back
    >>> scene.step(2)
    >>> sensor.update(scene.data)
    >>> bool(abs(sensor.shear[0, 6, 9]) < 0.05)
    True
"""

from gromp_envs.tactile.gel import GelParams
from gromp_envs.tactile.sensor import TactileSensor

__all__ = ["GelParams", "TactileSensor"]
