"""Cartesian impedance controller and force-closing gripper of the GrOMP hand.

The controller runs inside MuJoCo, at every physics substep, so a control step costs barely more
than raw ``mj_step``: the commanded tool pose ``T_st`` is written to the mocap body ``target`` and
six ``position`` actuators with a site transmission on the ``tool`` site relative to the
``target`` site produce the impedance wrench (expressed in the target frame)::

    f   = -K_t (p_tool - p_target)            - D_t v_tool
    tau = -K_r log(R_target^T R_tool)^vee      - D_r omega_tool

saturated at ``force_limit`` / ``torque_limit`` like a real arm's wrench limits. The hand and
fingers are gravity compensated (``gravcomp``), the damping is integrated implicitly
(``implicitfast``). The gripper is a constant-force motor on the tendon ``q_left + q_right``:
``ctrl = -grip_force`` squeezes each pad against the object with ``grip_force`` newtons.

Pure pose helpers for clipping and delta actions live here too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_envs.geometry import so3_exp

#: Names of the six impedance actuators (translation x, y, z then rotation x, y, z).
IMPEDANCE_ACTUATORS = ("imp_x", "imp_y", "imp_z", "imp_rx", "imp_ry", "imp_rz")
#: Name of the gripper's force actuator.
GRIP_ACTUATOR = "grip"
#: Name of the mocap body holding the commanded pose.
TARGET_BODY = "target"


@dataclass(frozen=True)
class ImpedanceGains:
    """Stiffness, damping and wrench limits of the Cartesian impedance controller.

    Attributes:
        stiffness_trans: Translational stiffness ``K_t`` (N/m).
        stiffness_rot: Rotational stiffness ``K_r`` (N m/rad).
        damping_trans: Translational damping ``D_t`` (N s/m).
        damping_rot: Rotational damping ``D_r`` (N m s/rad).
        force_limit: Saturation of each force component (N).
        torque_limit: Saturation of each torque component (N m).
    """

    stiffness_trans: float = 3000.0
    stiffness_rot: float = 100.0
    damping_trans: float = 150.0
    damping_rot: float = 2.5
    force_limit: float = 120.0
    torque_limit: float = 12.0

    def __post_init__(self) -> None:
        for name in ("stiffness_trans", "stiffness_rot", "force_limit", "torque_limit"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value}")
        for name in ("damping_trans", "damping_rot"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a non-negative finite number, got {value}")


def apply_gains(spec: mujoco.MjSpec, gains: ImpedanceGains) -> None:
    """Write ``gains`` into the six impedance ``position`` actuators of a spec (before compile)."""
    for i, name in enumerate(IMPEDANCE_ACTUATORS):
        act = spec.actuator(name)
        if act is None:
            raise ValueError(f"spec has no impedance actuator {name!r} (gripper.xml not included?)")
        rot = i >= 3
        kp = gains.stiffness_rot if rot else gains.stiffness_trans
        kv = gains.damping_rot if rot else gains.damping_trans
        limit = gains.torque_limit if rot else gains.force_limit
        # position actuator: force = kp * (ctrl - length) - kv * velocity
        act.gainprm[0] = kp
        act.biasprm[0] = 0.0
        act.biasprm[1] = -kp
        act.biasprm[2] = -kv
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = np.array([-limit, limit])


def set_grip_range(spec: mujoco.MjSpec, max_force: float) -> None:
    """Set the gripper motor's control range to ``[-max_force, max_force]`` newtons."""
    act = spec.actuator(GRIP_ACTUATOR)
    if act is None:
        raise ValueError(f"spec has no gripper actuator {GRIP_ACTUATOR!r}")
    act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    act.ctrlrange = np.array([-max_force, max_force])


class HandController:
    """Writes commands of the impedance controller and the gripper into ``MjData``.

    Args:
        model: Compiled model containing the common gripper.
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        self._mocap_id = int(model.body(TARGET_BODY).mocapid[0])
        if self._mocap_id < 0:
            raise ValueError(f"body {TARGET_BODY!r} is not a mocap body")
        self._grip_id = int(model.actuator(GRIP_ACTUATOR).id)
        self._quat = np.zeros(4)

    def set_target(self, data: mujoco.MjData, T_st: NDArray[np.float64]) -> None:
        """Command the tool pose ``T_st`` (4x4, world frame)."""
        data.mocap_pos[self._mocap_id] = T_st[:3, 3]
        mujoco.mju_mat2Quat(self._quat, np.ascontiguousarray(T_st[:3, :3]).ravel())
        data.mocap_quat[self._mocap_id] = self._quat

    def target(self, data: mujoco.MjData) -> NDArray[np.float64]:
        """The currently commanded tool pose ``T_st`` (4x4)."""
        T = np.eye(4)
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, data.mocap_quat[self._mocap_id])
        T[:3, :3] = mat.reshape(3, 3)
        T[:3, 3] = data.mocap_pos[self._mocap_id]
        return T

    def set_grip(self, data: mujoco.MjData, force: float) -> None:
        """Squeeze with ``force`` newtons per pad (``force < 0`` opens the gripper)."""
        data.ctrl[self._grip_id] = -float(force)

    def grip_command(self, data: mujoco.MjData) -> float:
        """Current squeezing force command in newtons (negative: opening)."""
        return -float(data.ctrl[self._grip_id])


def clip_position(T: ArrayLike, low: ArrayLike, high: ArrayLike) -> NDArray[np.float64]:
    """Copy of the transform ``T`` with its translation clipped to the box ``[low, high]``."""
    out = np.array(T, dtype=np.float64)
    out[:3, 3] = np.minimum(np.maximum(out[:3, 3], low), high)
    return out


def apply_twist_increment(
    T: ArrayLike, twist: ArrayLike, rot_scale: float, pos_scale: float
) -> NDArray[np.float64]:
    """Move a pose by a scaled world-frame twist increment ``[omega, v]``.

    The rotation ``exp(rot_scale * omega)`` is applied about the tool origin (left-multiplied on
    the rotation, world axes); the translation moves by ``pos_scale * v`` in world axes.
    """
    T = np.asarray(T, dtype=np.float64)
    twist = np.asarray(twist, dtype=np.float64)
    out = T.copy()
    out[:3, :3] = so3_exp(rot_scale * twist[:3]) @ T[:3, :3]
    out[:3, 3] = T[:3, 3] + pos_scale * twist[3:]
    return out
