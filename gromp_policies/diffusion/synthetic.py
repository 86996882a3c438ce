"""Synthetic demonstrations in the contract episode format, for tests and benchmarks.

Each episode has a latent 2-vector ``c`` in ``[-1, 1]^2`` that the shear field encodes (two
fixed spatial patterns weighted by ``c`` plus small noise) and that shapes a smooth tool
trajectory: descend 5 cm in z while drifting ``2 cm * c0 * sin(pi s)`` in x and ``2 cm * c1 * s``
in y and turning ``0.3 rad * c0 * s`` about z (``s = t / (T - 1)``). The commanded action at
``t`` is the pose at ``t + 1`` and the measured proprioception at ``t`` is the pose at ``t``,
so the future chunk depends on both modalities: a policy must read the shear field to know
where to go. No physics: this only exercises the learning code.
"""

from __future__ import annotations

import numpy as np

from ..lie import inhand_se2_to_matrix, matrix_to_pose9, pose9_to_matrix


def _rot_z(theta: np.ndarray) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    R = np.zeros(theta.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


def make_synthetic_episodes(
    num_episodes: int, length: int = 64, seed: int = 0, shear_noise: float = 0.02
) -> list[dict[str, np.ndarray]]:
    """Synthetic contract episodes (see module docstring).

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
