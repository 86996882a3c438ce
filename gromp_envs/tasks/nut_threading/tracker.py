"""Thread engagement of the nut-threading task: turns about the bolt axis, engaged length, tilt,
the per-step :class:`ThreadTracker` and the lift test of the judge's primitive."""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from gromp_envs.tasks.nut_threading.geometry import BOLT_BODY, M20, NUT_BODY, ThreadGeometry


def turn_about_axis(R_prev: NDArray, R_curr: NDArray, axis: NDArray) -> float:
    """Signed rotation (rad) about ``axis`` (unit, world) taking ``R_prev`` to ``R_curr``.

    The relative rotation ``R_curr R_prev^T`` is converted to a rotation vector and projected on
    the axis; valid for increments below pi.
    """
    R_prev = np.asarray(R_prev, dtype=np.float64)
    R_curr = np.asarray(R_curr, dtype=np.float64)
    if R_prev.shape != (3, 3) or R_curr.shape != (3, 3):
        raise ValueError("R_prev and R_curr must be 3x3 rotation matrices")
    dR = R_curr @ R_prev.T
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, dR.ravel())
    rotvec = np.zeros(3)
    mujoco.mju_quat2Vel(rotvec, quat, 1.0)
    return float(rotvec @ np.asarray(axis, dtype=np.float64))


def thread_engagement(T_sb: NDArray, T_so: NDArray, geometry: ThreadGeometry = M20) -> float:
    """Axial overlap (m) of the nut with the bolt's threaded shank, from ``0`` to the nut height.

    Measured along the bolt axis: ``thread top - nut bottom``, clipped to ``[0, nut_thickness]``.
    """
    T_sb = np.asarray(T_sb, dtype=np.float64)
    T_so = np.asarray(T_so, dtype=np.float64)
    if T_sb.shape != (4, 4) or T_so.shape != (4, 4):
        raise ValueError("T_sb and T_so must be 4x4 transforms")
    axis = T_sb[:3, 2]
    top = T_sb[:3, 3] + geometry.bolt_thread_top * axis
    height = float((T_so[:3, 3] - top) @ axis)  # nut centre above the thread end
    overlap = geometry.nut_thickness / 2.0 - height
    return float(np.clip(overlap, 0.0, geometry.nut_thickness))


def nut_tilt(T_sb: NDArray, T_so: NDArray) -> float:
    """Angle (rad) between the nut axis and the bolt axis (0 = coaxial, either direction)."""
    c = float(np.asarray(T_sb)[:3, 2] @ np.asarray(T_so)[:3, 2])
    return float(np.arccos(np.clip(abs(c), 0.0, 1.0)))


@dataclass(frozen=True)
class ThreadState:
    """Progress of the nut on the bolt.

    Attributes:
        turns: Accumulated tightening rotation about the bolt axis since reset (turns; > 0 = on).
        engagement: Axial overlap of the nut with the threaded shank (m).
        advance: Descent of the nut along the bolt axis since reset (m).
        tilt: Angle between nut and bolt axes (rad).
    """

    turns: float
    engagement: float
    advance: float
    tilt: float


class ThreadTracker:
    """Accumulates the nut's turn about the bolt axis and reports its engagement.

    Call :meth:`reset` with the initial nut pose, then :meth:`update` after every control step
    (increments must stay below half a turn).

    Args:
        T_sb: World pose of the bolt frame (4x4).
        geometry: Thread model.
    """

    def __init__(self, T_sb: NDArray, geometry: ThreadGeometry = M20) -> None:
        self.T_sb = np.array(T_sb, dtype=np.float64)
        if self.T_sb.shape != (4, 4):
            raise ValueError("T_sb must be a 4x4 transform")
        self.geometry = geometry
        self._axis = self.T_sb[:3, 2].copy()
        self._R = np.eye(3)
        self._z0 = 0.0
        self._angle = 0.0
        self.state = ThreadState(0.0, 0.0, 0.0, 0.0)

    def reset(self, T_so: NDArray) -> ThreadState:
        """Start tracking from nut pose ``T_so``; returns the initial state."""
        T_so = np.asarray(T_so, dtype=np.float64)
        self._R = T_so[:3, :3].copy()
        self._z0 = float(T_so[:3, 3] @ self._axis)
        self._angle = 0.0
        return self._make_state(T_so)

    def update(self, T_so: NDArray) -> ThreadState:
        """Account for the motion to nut pose ``T_so``; returns the new state."""
        T_so = np.asarray(T_so, dtype=np.float64)
        self._angle += turn_about_axis(self._R, T_so[:3, :3], self._axis)
        self._R = T_so[:3, :3].copy()
        return self._make_state(T_so)

    def _make_state(self, T_so: NDArray) -> ThreadState:
        self.state = ThreadState(
            turns=-self._angle / (2.0 * math.pi),
            engagement=thread_engagement(self.T_sb, T_so, self.geometry),
            advance=self._z0 - float(T_so[:3, 3] @ self._axis),
            tilt=nut_tilt(self.T_sb, T_so),
        )
        return self.state


@dataclass(frozen=True)
class LiftResult:
    """Outcome of :func:`lift_test`.

    Attributes:
        rise: Displacement of the nut along the bolt axis during the pull (m).
        held: Whether the nut rose less than the allowed distance (it is threaded).
    """

    rise: float
    held: bool


def lift_test(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    *,
    force: float = 30.0,
    duration: float = 0.3,
    max_rise: float = 2.5e-3,
    bolt_body: str = BOLT_BODY,
    nut_body: str = NUT_BODY,
    release: Callable[[mujoco.MjModel, mujoco.MjData], None] | None = None,
) -> LiftResult:
    """The paper's success check: pull the nut straight up the bolt axis and see if it comes off.

    Runs on a copy of ``data`` (the caller's state is untouched): ``release`` (e.g. open the
    gripper, deactivate a weld) is applied to the copy, then ``force`` newtons along the bolt
    axis act on the nut for ``duration`` seconds (ramped up over the first 20 %). A threaded nut
    rises by at most its axial play; a nut resting on the thread start lifts off.

    Returns:
        The rise and whether the nut held (``rise < max_rise``).
    """
    if not (force > 0 and duration > 0 and max_rise > 0):
        raise ValueError("force, duration and max_rise must be positive")
    d = copy.copy(data)
    if release is not None:
        release(model, d)
    bid = int(model.body(nut_body).id)
    axis = d.xmat[int(model.body(bolt_body).id)].reshape(3, 3)[:, 2].copy()
    z0 = float(d.xpos[bid] @ axis)
    weight = float(model.body_subtreemass[bid]) * float(np.linalg.norm(model.opt.gravity))
    n = max(1, round(duration / model.opt.timestep))
    ramp = max(1, n // 5)
    rise = 0.0
    for k in range(n):
        d.xfrc_applied[bid, :3] = axis * (weight + force * min(1.0, (k + 1) / ramp))
        mujoco.mj_step(model, d)
        rise = max(rise, float(d.xpos[bid] @ axis) - z0)
        if rise >= max_rise:
            break
    return LiftResult(rise=rise, held=bool(rise < max_rise))
