"""The handoff: reset spread, the fixed part's pose, placing the grasp and checking it.

:class:`HandoffMixin` is the part of :class:`~gromp_envs.core.base.GrompEnv` that sets up an
episode's start: the reset-spread keywords (validated against the task's class defaults), the
per-episode offset of the fixed part (the realism ladder's ``fixture_pos`` / ``fixture_rot``),
placing hand and object for a handoff ``(T_st, T_to)``, and the checks of user-given reset
options (a rigid ``T_st`` inside the workspace; a grasp that touches both pads without
interpenetration).
"""

from __future__ import annotations

import difflib
import inspect
import math
from collections.abc import Mapping
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from gromp_envs.core.keywords import spread_value
from gromp_envs.core.physics import quat_from_matrix

__all__ = ["MAX_INITIAL_PENETRATION", "MAX_PAD_GAP", "RIGID_TOL", "HandoffMixin"]

#: Reset-option checks: tolerance of a rigid ``T_st`` (orthonormality, bottom row), the deepest
#: initial interpenetration accepted (m) and the widest gap between a pad and the object (m).
RIGID_TOL = 1e-6
MAX_INITIAL_PENETRATION = 0.001
MAX_PAD_GAP = 0.0005


class HandoffMixin:
    """Reset-spread, fixture and handoff helpers of :class:`~gromp_envs.core.base.GrompEnv`
    (a mixin of it)."""

    def _set_start_spread(self, spread: dict[str, Any]) -> None:
        """Validate the reset-spread keywords and set them as instance attributes."""
        unknown = sorted(set(spread) - set(self.start_spread_keys))
        if unknown:
            known = self._keyword_names()
            near = sorted({m for k in unknown for m in difflib.get_close_matches(k, known, 3)})
            hint = f"did you mean {near}? " if near else ""
            raise TypeError(
                f"{type(self).__name__} got unexpected keyword argument(s) {unknown}; {hint}"
                f"its keywords are {known} (the realism ones: gromp_envs.core.realism)"
            )
        for name, value in spread.items():
            setattr(self, name, spread_value(name, value, getattr(type(self), name)))

    @staticmethod
    def _check_reset_options(options: Any) -> dict[str, Any]:
        """``reset``'s options as a dict; refuses another type or an unknown key, naming it."""
        if options is not None and not isinstance(options, Mapping):
            raise TypeError(
                f"reset options must be a dict (keys 'T_st', 'inhand_se2') or None, got "
                f"{type(options).__name__}"
            )
        options = {} if options is None else dict(options)
        unknown = set(options) - {"T_st", "inhand_se2"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; use 'T_st', 'inhand_se2'")
        return options

    @classmethod
    def _keyword_names(cls) -> list[str]:
        """Every keyword ``gym.make`` takes for this env: the constructors' keyword-only
        parameters along the class hierarchy, the realism keywords and the reset spread."""
        from gromp_envs.core.realism import REALISM_KEYS

        names = set(cls.start_spread_keys) | set(REALISM_KEYS)
        for klass in cls.__mro__:
            init = klass.__dict__.get("__init__")
            if init is None:
                continue
            for p in inspect.signature(init).parameters.values():
                if p.kind == inspect.Parameter.KEYWORD_ONLY:
                    names.add(p.name)
        return sorted(names)

    def _fixture_offset_active(self) -> bool:
        """Whether the fixed part is away from its nominal pose in the model."""
        pos, quat = self._fixture_nominal
        fid = self._fixture_id
        return not (
            np.array_equal(self.model.body_pos[fid], pos)
            and np.array_equal(self.model.body_quat[fid], quat)
        )

    def _set_fixture(
        self, pos: NDArray[np.float64], quat: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Put the fixed part's body at ``pos, quat`` in the model; returns the old values."""
        fid = self._fixture_id
        old = (self.model.body_pos[fid].copy(), self.model.body_quat[fid].copy())
        self.model.body_pos[fid] = pos
        self.model.body_quat[fid] = quat
        return old

    def _offset_fixture(self, dp: NDArray[np.float64], yaw: float) -> None:
        """Move the fixed part by ``dp`` (m, world) and turn it by ``yaw`` (rad) about the
        vertical through its origin, from its nominal pose; the task refreshes its caches."""
        pos, quat = self._fixture_nominal
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, quat)
        c, s = math.cos(yaw), math.sin(yaw)
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self._set_fixture(pos + dp, quat_from_matrix(Rz @ R.reshape(3, 3)))
        mujoco.mj_kinematics(self.model, self.data)
        self._fixture_moved()

    def _place_grasp(self, T_st: NDArray[np.float64], T_to: NDArray[np.float64]) -> None:
        self._target = T_st.copy()
        self.controller.set_target(self.data, T_st)
        self.physics.set_hand_pose(T_st)
        self.physics.set_object_pose(T_st @ T_to)
        self.physics.set_finger_opening(0.5 * self.object_width)
        self.controller.set_grip(self.data, self.grip_force)
        mujoco.mj_forward(self.model, self.data)

    def _checked_tool_pose(self, T_st: Any) -> NDArray[np.float64]:
        """``T_st`` as a float array, or a ValueError if it is not a rigid pose in the workspace."""
        T = np.asarray(T_st, dtype=np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise ValueError(f"T_st must be a finite 4x4 transform, got shape {T.shape}")
        R = T[:3, :3]
        ortho = float(np.abs(R.T @ R - np.eye(3)).max())
        if (
            ortho > RIGID_TOL
            or np.linalg.det(R) < 0
            or np.abs(T[3] - [0, 0, 0, 1]).max() > RIGID_TOL
        ):
            raise ValueError(
                "T_st must be a rigid transform (orthonormal rotation with det +1, bottom row "
                f"0 0 0 1); got |R^T R - I| = {ortho:.2e}, det R = {np.linalg.det(R):.4f}, "
                f"bottom row {T[3].tolist()}"
            )
        p = T[:3, 3]
        if np.any(p < self._ws_low - 1e-9) or np.any(p > self._ws_high + 1e-9):
            raise ValueError(
                f"T_st position {p.round(4).tolist()} m is outside the workspace "
                f"{self._ws_low.tolist()} .. {self._ws_high.tolist()}"
            )
        return T

    def _check_handoff(self, se2: NDArray[np.float64]) -> None:
        """ValueError if the placed grasp misses a pad or parts interpenetrate (after forward)."""
        gaps = self.physics.pad_object_gaps()
        if np.any(gaps > MAX_PAD_GAP):
            raise ValueError(
                f"inhand_se2 {se2.round(4).tolist()} puts the object off the pads: it is "
                f"{1e3 * gaps[0]:.1f} mm from the left pad and {1e3 * gaps[1]:.1f} mm from the "
                f"right pad (at most {1e3 * MAX_PAD_GAP:.1f} mm allowed)"
            )
        deep = self.physics.penetrations(MAX_INITIAL_PENETRATION)
        if deep:
            worst = max(deep, key=lambda c: c[2])
            raise ValueError(
                f"the handoff interpenetrates: {len(deep)} contact(s) deeper than "
                f"{1e3 * MAX_INITIAL_PENETRATION:.1f} mm, the deepest {1e3 * worst[2]:.2f} mm "
                f"between geoms {worst[0]!r} and {worst[1]!r} (move T_st or inhand_se2)"
            )
