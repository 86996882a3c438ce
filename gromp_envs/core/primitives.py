"""Motion primitives and grasp orientations shared by the tasks.

The success tests of the paper end with a scripted primitive (a straight insertion, a sliding
motion); :func:`guarded_linear_move` is that primitive, force-limited like a robot's guarded move.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from gromp_envs.core.controller import HandController
from gromp_envs.core.physics import Physics

#: Top-down grasp: tool z = world -z, tool x = world x.
TOP_DOWN = np.diag([1.0, -1.0, -1.0])

#: Nominal grasp orientation: tool z = world -z (top-down), tool x = world y (the pads pinch the
#: housing across its width), tool y = world x (along the plug axis).
GRASP_ROT = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])

#: ``simulate(nstep, data) -> error or None``, e.g. :meth:`GrompEnv._simulate`.
Simulate = Callable[[int, mujoco.MjData], "str | None"]


def guarded_linear_move(
    physics: Physics,
    controller: HandController,
    simulate: Simulate,
    direction: ArrayLike,
    distance: float,
    *,
    speed: float = 0.02,
    max_lead: float = 0.003,
    update_steps: int = 10,
    settle_steps: int = 100,
) -> str | None:
    """Move the hand's command straight along ``direction`` by ``distance`` (a guarded move).

    The commanded pose keeps its orientation and its offset across the line; along the line it
    advances at ``speed`` but never more than ``max_lead`` ahead of the measured tool (so the
    push force stays below about ``stiffness * max_lead``, like a force-limited robot
    primitive). The physics is stepped through ``simulate`` on ``physics.data``.

    Args:
        physics: Read-outs of the data to drive (usually a scratch copy).
        controller: The env's hand controller.
        simulate: ``simulate(nstep, data)`` returning an error string or ``None``.
        direction: World direction ``(3,)`` of the motion (normalised here).
        distance: Length of the stroke (m, >= 0).
        speed: Commanded speed (m/s).
        max_lead: Largest lead of the command over the measured tool along the line (m).
        update_steps: Physics substeps between command updates.
        settle_steps: Substeps simulated at the end of the stroke.

    Returns:
        ``None``, or the physics error reported by ``simulate``.

    Raises:
        ValueError: on a zero direction, a negative distance, a non-positive speed or lead, or
            step counts below 1 (``update_steps``) / 0 (``settle_steps``).
    """
    u = np.asarray(direction, dtype=np.float64)
    norm = float(np.linalg.norm(u))
    if u.shape != (3,) or not norm > 0:
        raise ValueError(f"direction must be a non-zero (3,) vector, got {u}")
    if not (distance >= 0 and speed > 0 and max_lead > 0):
        raise ValueError(
            f"distance must be >= 0, speed and max_lead > 0; got {distance}, {speed}, {max_lead}"
        )
    if int(update_steps) < 1 or int(settle_steps) < 0:
        raise ValueError(f"bad step counts: update_steps={update_steps}, settle={settle_steps}")
    u = u / norm
    data = physics.data
    T = controller.target(data)
    s_target = float(T[:3, 3] @ u)
    origin = T[:3, 3] - s_target * u
    s_end = float(physics.tool_pose()[:3, 3] @ u) + distance
    dt = update_steps * physics.model.opt.timestep
    n_updates = int(math.ceil(1.5 * distance / (speed * dt))) + 1
    for _ in range(n_updates):
        s_tool = float(physics.tool_pose()[:3, 3] @ u)
        s_target = min(s_end, s_target + speed * dt, s_tool + max_lead)
        T[:3, 3] = origin + s_target * u
        controller.set_target(data, T)
        error = simulate(update_steps, data)
        if error is not None:
            return error
    return simulate(settle_steps, data)
