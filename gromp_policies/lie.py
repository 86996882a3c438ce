"""Batched SE(3) / SO(3) helpers as pure numpy functions.

Conventions (see DESIGN.md): ``T_ab`` is a ``(..., 4, 4)`` homogeneous transform of frame b
in frame a; twists are ``(..., 6)`` arrays ordered ``[omega, v]``; a *pose9* is
``[x, y, z, r1(3), r2(3)]`` with ``r1, r2`` the first two columns of the rotation matrix.

The in-hand pose of a grasped object is planar: the finger plane is the tool frame's y-z plane
(fingers close along tool x), so ``inhand_se2 = (y, z, theta)`` is the object's offset in that
plane and its rotation about tool x.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Norm below which a 6D-rotation column is treated as degenerate.
GRAM_SCHMIDT_EPS = 1e-9


def _as_float(x: ArrayLike) -> NDArray[np.float64]:
    return np.asarray(x, dtype=np.float64)


def se3_inv(T: ArrayLike) -> NDArray[np.float64]:
    """Inverse of ``(..., 4, 4)`` rigid transforms, using ``R^T`` (no general matrix inverse)."""
    T = _as_float(T)
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"se3_inv expects (..., 4, 4) transforms, got shape {T.shape}")
    R = T[..., :3, :3]
    p = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, p)
    out[..., 3, 3] = 1.0
    return out


def pose9_to_matrix(pose9: ArrayLike) -> NDArray[np.float64]:
    """Convert ``(..., 9)`` pose9 vectors to ``(..., 4, 4)`` transforms.

    The two rotation columns are orthonormalised by Gram-Schmidt (Zhou et al. 2019), so any
    pair of non-parallel vectors gives a valid rotation.

    Raises:
        ValueError: on a wrong last dimension, non-finite entries or degenerate columns.
    """
    pose9 = _as_float(pose9)
    if pose9.shape[-1:] != (9,):
        raise ValueError(f"pose9 must have last dimension 9, got shape {pose9.shape}")
    if not np.all(np.isfinite(pose9)):
        raise ValueError("pose9 contains NaN or inf")
    a1 = pose9[..., 3:6]
    a2 = pose9[..., 6:9]
    n1 = np.linalg.norm(a1, axis=-1, keepdims=True)
    if np.any(n1 < GRAM_SCHMIDT_EPS):
        raise ValueError("pose9 rotation column r1 has (near) zero norm")
    b1 = a1 / n1
    u2 = a2 - np.sum(b1 * a2, axis=-1, keepdims=True) * b1
    n2 = np.linalg.norm(u2, axis=-1, keepdims=True)
    if np.any(n2 < GRAM_SCHMIDT_EPS):
        raise ValueError("pose9 rotation columns r1 and r2 are (near) parallel")
    b2 = u2 / n2
    b3 = np.cross(b1, b2)
    T = np.zeros(pose9.shape[:-1] + (4, 4))
    T[..., :3, 0] = b1
    T[..., :3, 1] = b2
    T[..., :3, 2] = b3
    T[..., :3, 3] = pose9[..., :3]
    T[..., 3, 3] = 1.0
    return T


def matrix_to_pose9(T: ArrayLike) -> NDArray[np.float64]:
    """Convert ``(..., 4, 4)`` transforms to ``(..., 9)`` pose9 vectors."""
    T = _as_float(T)
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"matrix_to_pose9 expects (..., 4, 4) transforms, got shape {T.shape}")
    return np.concatenate([T[..., :3, 3], T[..., :3, 0], T[..., :3, 1]], axis=-1)


def inhand_se2_to_matrix(se2: ArrayLike) -> NDArray[np.float64]:
    """In-hand pose ``(..., 3)`` = ``(y, z, theta)`` to ``T_to`` ``(..., 4, 4)``.

    The object sits at ``(0, y, z)`` in the tool frame, rotated by ``theta`` about tool x.
    """
    se2 = _as_float(se2)
    if se2.shape[-1:] != (3,):
        raise ValueError(f"inhand_se2 must have last dimension 3, got shape {se2.shape}")
    y, z, th = se2[..., 0], se2[..., 1], se2[..., 2]
    c, s = np.cos(th), np.sin(th)
    T = np.zeros(se2.shape[:-1] + (4, 4))
    T[..., 0, 0] = 1.0
    T[..., 1, 1] = c
    T[..., 1, 2] = -s
    T[..., 2, 1] = s
    T[..., 2, 2] = c
    T[..., 1, 3] = y
    T[..., 2, 3] = z
    T[..., 3, 3] = 1.0
    return T


def matrix_to_inhand_se2(T_to: ArrayLike) -> NDArray[np.float64]:
    """Project ``T_to`` ``(..., 4, 4)`` onto the finger plane: ``(y, z, theta)``.

    ``theta`` is the rotation about tool x, read from the rotated tool-y axis; the out-of-plane
    parts (x offset, tilt about y/z) are dropped.
    """
    T_to = _as_float(T_to)
    if T_to.shape[-2:] != (4, 4):
        raise ValueError(f"expects (..., 4, 4) transforms, got shape {T_to.shape}")
    theta = np.arctan2(T_to[..., 2, 1], T_to[..., 1, 1])
    return np.stack([T_to[..., 1, 3], T_to[..., 2, 3], theta], axis=-1)
