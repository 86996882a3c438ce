"""Pose formats and frame changes of the SE(3) layer: inverse, tool/object, pose9, in-hand SE(2).

These are the conversions between the representations the envs and policies exchange, each a
pure numpy function over any leading batch shape: :func:`se3_inv` (rigid inverse through
``R^T``), :func:`object_pose` / :func:`tool_pose` (the tool -> held object frame change and its
inverse), :func:`pose9_to_matrix` with its one-pose fast path :func:`pose9_to_matrix_single`
and :func:`matrix_to_pose9` (the 6D-rotation pose vector ``[x, y, z, r1(3), r2(3)]``),
:func:`inhand_se2_to_matrix` / :func:`matrix_to_inhand_se2` and :func:`rot_xyz` (fixed-axis
Euler angles). :mod:`gromp_envs.geometry` re-exports every name here with the exp / log maps,
and states the frame conventions they share.

The in-hand pose of a grasped object is planar. The fingers close along tool x, so the finger
plane is the tool's y-z plane and ``inhand_se2 = (y, z, theta)`` is the object's offset in that
plane together with its rotation about tool x.
"""

from __future__ import annotations

import math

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


def object_pose(T_st: ArrayLike, T_to: ArrayLike) -> NDArray[np.float64]:
    """The held object's world pose ``T_so = T_st T_to`` from tool poses ``(..., 4, 4)`` and
    in-hand poses ``(..., 4, 4)`` (broadcast): the one tool -> object frame change."""
    return _as_float(T_st) @ _as_float(T_to)


def inhand_pose(T_st: ArrayLike, T_so: ArrayLike) -> NDArray[np.float64]:
    """The in-hand pose ``T_to = T_st^-1 T_so`` from tool and object world poses
    ``(..., 4, 4)`` (broadcast), as :meth:`gromp_envs.core.physics.Physics.inhand_pose` reads
    it. (``info["T_to"]`` writes the same product out and can differ from it in the last bit;
    see :meth:`gromp_envs.core.task_hooks.TaskHooks._get_info`.)"""
    return se3_inv(T_st) @ _as_float(T_so)


def tool_pose(T_so: ArrayLike, T_to: ArrayLike) -> NDArray[np.float64]:
    """The tool pose ``T_st = T_so T_to^-1`` that puts the object at ``T_so`` with the grasp
    ``T_to``: the inverse of :func:`object_pose` for the same ``T_to``."""
    return _as_float(T_so) @ se3_inv(T_to)


def _unit_columns(
    a1: NDArray[np.float64], a2: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gram-Schmidt of ``(..., 3)`` column pairs, overflow-safe: ``(b1, b2)`` unit and orthogonal.

    Columns with an entry above 1 in magnitude are first divided by their largest entry (their
    direction is all Gram-Schmidt keeps), so no square, dot product or norm overflows however
    large the finite input. Degenerate columns are refused: ``|r1| < GRAM_SCHMIDT_EPS``, or
    the part of ``r2`` orthogonal to ``r1`` below ``GRAM_SCHMIDT_EPS * max(1, |r2|)`` (the
    relative bound matters for large columns, whose round-off exceeds the absolute one).
    """
    s1 = np.maximum(np.max(np.abs(a1), axis=-1, keepdims=True), 1.0)
    s2 = np.maximum(np.max(np.abs(a2), axis=-1, keepdims=True), 1.0)
    a1 = a1 / s1
    a2 = a2 / s2
    n1 = np.sqrt(np.sum(a1 * a1, axis=-1, keepdims=True))
    if np.any(n1 < GRAM_SCHMIDT_EPS / s1):
        raise ValueError("pose9 rotation column r1 has (near) zero norm")
    b1 = a1 / n1
    u2 = a2 - np.sum(b1 * a2, axis=-1, keepdims=True) * b1
    n2 = np.sqrt(np.sum(u2 * u2, axis=-1, keepdims=True))
    # |u2| (unscaled) = n2 * s2 < eps * max(1, |a2| s2)  <=>  n2 < eps * max(1 / s2, |a2|)
    limit = GRAM_SCHMIDT_EPS * np.maximum(
        1.0 / s2, np.sqrt(np.sum(a2 * a2, axis=-1, keepdims=True))
    )
    if np.any(n2 < limit):
        raise ValueError("pose9 rotation columns r1 and r2 are (near) parallel")
    return b1, u2 / n2


def pose9_to_matrix(pose9: ArrayLike) -> NDArray[np.float64]:
    """Convert ``(..., 9)`` pose9 vectors to ``(..., 4, 4)`` transforms.

    The two rotation columns are orthonormalised by Gram-Schmidt (Zhou et al. 2019), so any
    pair of non-parallel vectors gives a valid rotation, whatever their (finite) magnitude:
    the norms are computed without overflow (columns of norm ``1e154`` or ``1e300`` give the
    same rotation as their unit vectors).

    Raises:
        ValueError: on a wrong last dimension, non-finite entries (also after the conversion to
            float64) or degenerate columns (zero or parallel, see :data:`GRAM_SCHMIDT_EPS`).
    """
    pose9 = _as_float(pose9)
    if pose9.shape[-1:] != (9,):
        raise ValueError(f"pose9 must have last dimension 9, got shape {pose9.shape}")
    if not np.all(np.isfinite(pose9)):
        raise ValueError("pose9 contains NaN or inf")
    b1, b2 = _unit_columns(pose9[..., 3:6], pose9[..., 6:9])
    b3 = np.cross(b1, b2)
    T = np.zeros(pose9.shape[:-1] + (4, 4))
    T[..., :3, 0] = b1
    T[..., :3, 1] = b2
    T[..., :3, 2] = b3
    T[..., :3, 3] = pose9[..., :3]
    T[..., 3, 3] = 1.0
    return T


def pose9_to_matrix_single(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Scalar fast path of :func:`pose9_to_matrix` for one (finite) ``(9,)`` pose9
    (the env's per-step action conversion).

    Same result and the same degeneracy rules; overflow-safe like it: the norms are
    :func:`math.hypot` (no squares), and a column whose norm approaches the float64 limit is
    divided by its largest entry first, so columns of norm ``1e154`` or ``1e308`` give the
    rotation of their directions instead of zeros.
    """
    x, y, z, a1, a2, a3, b1, b2, b3 = a.tolist()
    n1 = math.hypot(a1, a2, a3)
    if n1 > 1e300:  # rare: the norm itself may overflow; scale first (direction unchanged)
        sa = max(abs(a1), abs(a2), abs(a3))
        a1, a2, a3 = a1 / sa, a2 / sa, a3 / sa
        n1 = math.hypot(a1, a2, a3)
    if n1 < GRAM_SCHMIDT_EPS:
        raise ValueError("pose9 rotation column r1 has (near) zero norm")
    a1, a2, a3 = a1 / n1, a2 / n1, a3 / n1
    nb = math.hypot(b1, b2, b3)
    if nb > 1e300:  # rare: scale so that no product below overflows (direction unchanged)
        sb = max(abs(b1), abs(b2), abs(b3))
        b1, b2, b3 = b1 / sb, b2 / sb, b3 / sb
        nb = math.hypot(b1, b2, b3)
    limit = GRAM_SCHMIDT_EPS * max(1.0, nb)
    dot = a1 * b1 + a2 * b2 + a3 * b3
    b1, b2, b3 = b1 - dot * a1, b2 - dot * a2, b3 - dot * a3
    n2 = math.hypot(b1, b2, b3)
    if n2 < limit:
        raise ValueError("pose9 rotation columns r1 and r2 are (near) parallel")
    b1, b2, b3 = b1 / n2, b2 / n2, b3 / n2
    c1, c2, c3 = a2 * b3 - a3 * b2, a3 * b1 - a1 * b3, a1 * b2 - a2 * b1
    return np.array(
        [[a1, b1, c1, x], [a2, b2, c2, y], [a3, b3, c3, z], [0.0, 0.0, 0.0, 1.0]],
        dtype=np.float64,
    )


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


def rot_xyz(angles: ArrayLike) -> NDArray[np.float64]:
    """Rotation ``Rz(c) @ Ry(b) @ Rx(a)`` of fixed-axis angles ``(..., 3)`` = ``(a, b, c)`` (rad).

    Rotations about world x, then y, then z (scipy's extrinsic ``"xyz"`` Euler convention).
    """
    from scipy.spatial.transform import Rotation

    a = _as_float(angles)
    if a.shape[-1:] != (3,):
        raise ValueError(f"rot_xyz expects (..., 3) angles, got shape {a.shape}")
    return Rotation.from_euler("xyz", a.reshape(-1, 3)).as_matrix().reshape(a.shape[:-1] + (3, 3))


__all__ = [
    "GRAM_SCHMIDT_EPS",
    "inhand_pose",
    "inhand_se2_to_matrix",
    "matrix_to_inhand_se2",
    "matrix_to_pose9",
    "object_pose",
    "pose9_to_matrix",
    "pose9_to_matrix_single",
    "rot_xyz",
    "se3_inv",
    "tool_pose",
]
