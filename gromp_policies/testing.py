"""Fixtures of the policy side: a small kinematic env that follows the GrOMP env contract, and
synthetic demonstrations for the learning code (:func:`make_synthetic_episodes`).

Shipped so that examples, downstream tests and the docstrings' doctests can exercise
:class:`~gromp_policies.wrapper.GrOMPWrapper`, bandits and policies in milliseconds, without
MuJoCo. The tool tracks the commanded pose exactly, the grasped object follows it with an in-hand
offset (``inhand_se2``) that drifts by a seeded random walk, and the task is to bring the object
to a fixed goal pose. Observation, action and ``info`` keys, shapes and dtypes are those of the
real envs (``gromp_envs``), in both action modes.

Example:
    >>> from gromp_policies.testing import FakeAssemblyEnv
    >>> env = FakeAssemblyEnv()
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(env.expert_action())
    >>> sorted(info)
    ['T_so', 'T_st', 'T_to', 'inhand_se2', 'is_success']
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from gromp_envs import layout
from gromp_policies.lie import (
    inhand_se2_to_matrix,
    matrix_to_inhand_se2,
    matrix_to_pose9,
    pose9_to_matrix,
    se3_inv,
    so3_exp,
)

__all__ = ["FakeAssemblyEnv", "make_synthetic_episodes"]

SHEAR_SHAPE = layout.SHEAR_SHAPE
CELL_PITCH_MM = layout.CELL_PITCH_MM


def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


class FakeAssemblyEnv(gym.Env):
    """Bring a slipping grasped object to ``GOAL`` (world pose of the object).

    Action (``action_mode="absolute"``, default): ``Box(9,)`` pose9 of the commanded ``T_st``.
    With ``action_mode="delta"``: ``Box(-1, 1, (6,))``, a twist increment ``[omega, v]`` in
    world axes applied to the previous command, scaled by ``delta_rot_scale`` (rad) and
    ``delta_pos_scale`` (m), exactly as the real envs do; :attr:`target_pose` is the command.
    Observation: ``Dict(proprio (9,),
    shear (4, 13, 18))``, float32; the shear field is the in-hand displacement since reset
    (mm) on both gels, plus the rotational field of the in-hand rotation. ``info`` holds
    ``T_st``, ``T_so``, ``T_to`` (float64 4x4), ``inhand_se2`` (y, z, theta) and ``is_success``.
    Success when the object is within ``goal_tol`` (m) and 0.05 rad of ``GOAL``; it terminates
    the episode. Use ``gymnasium.wrappers.TimeLimit`` for truncation.

    Args:
        slip_std: standard deviation of the per-step in-hand random walk (m; rad x 10).
        goal_tol: position tolerance of success (m).
        action_dtype: dtype of the action space (float32 like the real envs, or float64).
        action_mode: ``"absolute"`` (pose9) or ``"delta"`` (twist increments).
        delta_rot_scale: rotation (rad) of a unit ``omega`` delta action.
        delta_pos_scale: translation (m) of a unit ``v`` delta action.
    """

    metadata = {"render_modes": []}
    #: Goal pose of the object: 0.3 m in front of the robot, 0.1 m up, tool pointing down.
    GOAL = np.eye(4)
    GOAL[:3, :3] = _rot_x(np.pi)
    GOAL[:3, 3] = [0.3, 0.0, 0.1]

    def __init__(
        self,
        slip_std: float = 2e-4,
        goal_tol: float = 2e-3,
        action_dtype: type = np.float32,
        action_mode: str = "absolute",
        delta_rot_scale: float = 0.05,
        delta_pos_scale: float = 0.01,
    ) -> None:
        if action_mode not in ("absolute", "delta"):
            raise ValueError(f"action_mode must be 'absolute' or 'delta', got {action_mode!r}")
        self.action_mode = action_mode
        self.delta_rot_scale = float(delta_rot_scale)
        self.delta_pos_scale = float(delta_pos_scale)
        lo = np.array([-1.0, -1.0, -1.0] + [-1.0] * 6)
        hi = np.array([1.0, 1.0, 1.0] + [1.0] * 6)
        if action_mode == "absolute":
            self.action_space = spaces.Box(
                lo.astype(action_dtype), hi.astype(action_dtype), (9,), action_dtype
            )
        else:
            self.action_space = spaces.Box(-1.0, 1.0, (6,), action_dtype)
        self.observation_space = spaces.Dict(
            {
                "proprio": spaces.Box(
                    lo.astype(np.float32), hi.astype(np.float32), (9,), np.float32
                ),
                "shear": spaces.Box(-20.0, 20.0, SHEAR_SHAPE, np.float32),
            }
        )
        self.slip_std = float(slip_std)
        self.goal_tol = float(goal_tol)
        self._T_st = np.eye(4)
        self._se2 = np.zeros(3)
        self._se2_0 = np.zeros(3)
        v, u = np.meshgrid(np.arange(13) - 6.0, np.arange(18) - 8.5, indexing="ij")
        self._cell_u = u * CELL_PITCH_MM
        self._cell_v = v * CELL_PITCH_MM

    # -- state read-outs
    @property
    def T_to(self) -> np.ndarray:
        return inhand_se2_to_matrix(self._se2)

    @property
    def T_so(self) -> np.ndarray:
        return self._T_st @ self.T_to

    @property
    def target_pose(self) -> np.ndarray:
        """The commanded tool pose ``T_st`` (4, 4) of the last step or reset."""
        return self._T_st.copy()

    def _obs(self) -> dict[str, np.ndarray]:
        d = (self._se2 - self._se2_0) * np.array([1000.0, 1000.0, 1.0])  # mm, mm, rad
        # Left gel u = tool -y, v = tool +z; right gel u = tool +y, v = tool +z.
        rot_u = -d[2] * self._cell_v
        rot_v = d[2] * self._cell_u
        shear = np.stack([-d[0] + rot_u, d[1] + rot_v, d[0] - rot_u, d[1] + rot_v]).astype(
            np.float32
        )
        return {
            "proprio": matrix_to_pose9(self._T_st).astype(np.float32),
            "shear": np.clip(shear, -20.0, 20.0),
        }

    def _success(self) -> bool:
        T = self.T_so
        dp = np.linalg.norm(T[:3, 3] - self.GOAL[:3, 3])
        cos = (np.trace(self.GOAL[:3, :3].T @ T[:3, :3]) - 1.0) / 2.0
        return bool(dp < self.goal_tol and np.arccos(np.clip(cos, -1.0, 1.0)) < 0.05)

    def _info(self) -> dict[str, Any]:
        return {
            "T_st": self._T_st.copy(),
            "T_so": self.T_so,
            "T_to": self.T_to,
            "inhand_se2": matrix_to_inhand_se2(self.T_to),
            "is_success": self._success(),
        }

    # -- gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        self._se2 = np.array(
            [rng.uniform(-4e-3, 4e-3), rng.uniform(-4e-3, 4e-3), rng.uniform(-0.1, 0.1)]
        )
        self._se2_0 = self._se2.copy()
        T_so = self.GOAL.copy()
        T_so[:3, 3] += [rng.uniform(-5e-3, 5e-3), rng.uniform(-5e-3, 5e-3), rng.uniform(0.03, 0.05)]
        self._T_st = T_so @ se3_inv(self.T_to)
        return self._obs(), self._info()

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {a.shape}")
        a = np.clip(a, self.action_space.low, self.action_space.high)
        if self.action_mode == "absolute":
            self._T_st = pose9_to_matrix(a)
        else:
            T = self._T_st.copy()
            T[:3, :3] = so3_exp(self.delta_rot_scale * a[:3]) @ T[:3, :3]
            T[:3, 3] = T[:3, 3] + self.delta_pos_scale * a[3:]
            self._T_st = T
        self._se2 = self._se2 + self.np_random.normal(0.0, self.slip_std, 3) * np.array([1, 1, 10])
        self._se2 = np.clip(self._se2, [-8e-3, -8e-3, -0.3], [8e-3, 8e-3, 0.3])
        info = self._info()
        reward = -float(np.linalg.norm(info["T_so"][:3, 3] - self.GOAL[:3, 3]))
        return self._obs(), reward, info["is_success"], False, info

    # -- scripted expert (uses the true in-hand pose)
    def expert_action(self, max_step: float = 5e-3) -> np.ndarray:
        """Pose9 action moving the object straight towards ``GOAL`` by at most ``max_step``.

        Always pose9 (absolute), whatever the action mode.
        """
        T_so = self.T_so
        delta = self.GOAL[:3, 3] - T_so[:3, 3]
        n = np.linalg.norm(delta)
        target = self.GOAL.copy()
        if n > max_step:
            target[:3, 3] = T_so[:3, 3] + delta * (max_step / n)
        return matrix_to_pose9(target @ se3_inv(self.T_to)).astype(self.action_space.dtype)


# ------------------------------------------------------------------ synthetic demonstrations
# Each episode has a latent 2-vector ``c`` in ``[-1, 1]^2`` that the shear field encodes (two
# fixed spatial patterns weighted by ``c`` plus small noise) and that shapes a smooth tool
# trajectory: descend 5 cm in z while drifting ``2 cm * c0 * sin(pi s)`` in x and
# ``2 cm * c1 * s`` in y and turning ``0.3 rad * c0 * s`` about z (``s = t / (T - 1)``). The
# commanded action at ``t`` is the pose at ``t + 1`` and the measured proprioception at ``t`` is
# the pose at ``t``, so the future chunk depends on both modalities: a policy must read the
# shear field to know where to go. No physics: this only exercises the learning code.


def _rot_z(theta: np.ndarray) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    R = np.zeros(theta.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


def make_synthetic_episodes(
    num_episodes: int, length: int = 64, seed: int = 0, shear_noise: float = 0.02
) -> list[dict[str, np.ndarray]]:
    """Synthetic contract episodes for tests and benchmarks (see the comment above).

    Args:
        num_episodes: number of episodes.
        length: ``T``, steps per episode.
        seed: numpy seed.
        shear_noise: std (mm) of the per-step noise on the shear field.

    Returns:
        list of dicts with ``proprio (T, 9)``, ``shear (T, 4, 13, 18)``, ``action (T, 9)`` float32
        and ``T_so, T_st, T_to (T, 4, 4)``, ``inhand_se2 (T, 3)`` float64.
    """
    if num_episodes < 1 or length < 2:
        raise ValueError(f"need num_episodes >= 1 and length >= 2, got {num_episodes}, {length}")
    rng = np.random.default_rng(seed)
    v, u = np.meshgrid(np.linspace(-1, 1, 13), np.linspace(-1, 1, 18), indexing="ij")
    pattern_a = np.stack([u, v, -u, v])  # (4, 13, 18)
    pattern_b = np.stack([np.sin(np.pi * v), np.cos(np.pi * u), np.sin(np.pi * u), -v])
    s = np.linspace(0.0, 1.0, length + 1)
    episodes = []
    for _ in range(num_episodes):
        c = rng.uniform(-1.0, 1.0, size=2)
        start = np.array([0.4, 0.0, 0.2]) + rng.uniform(-0.01, 0.01, size=3)
        pos = np.stack(
            [
                start[0] + 0.02 * c[0] * np.sin(np.pi * s),
                start[1] + 0.02 * c[1] * s,
                start[2] - 0.05 * s,
            ],
            axis=-1,
        )
        T = np.zeros((length + 1, 4, 4))
        # Tool z pointing down (approach), turning about world z.
        R_down = np.diag([1.0, -1.0, -1.0])
        T[:, :3, :3] = _rot_z(0.3 * c[0] * s) @ R_down
        T[:, :3, 3] = pos
        T[:, 3, 3] = 1.0
        pose = matrix_to_pose9(T)
        shear = c[0] * pattern_a + c[1] * pattern_b
        shear = shear[None] * (0.5 + 0.5 * s[:length, None, None, None])
        shear = shear + rng.normal(0.0, shear_noise, size=shear.shape)
        se2 = np.tile([0.0, 0.01 * c[1], 0.05 * c[0]], (length, 1))
        T_to = inhand_se2_to_matrix(se2)
        T_st = pose9_to_matrix(pose[:length])
        episodes.append(
            {
                "proprio": pose[:length].astype(np.float32),
                "shear": shear.astype(np.float32),
                "action": pose[1:].astype(np.float32),
                "T_st": T_st,
                "T_to": T_to,
                "T_so": T_st @ T_to,
                "inhand_se2": se2,
            }
        )
    return episodes
