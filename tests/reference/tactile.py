"""Numpy references of tactile stages whose library versions are compiled kernels.

``slip_limit`` is the per-cell friction limit that :func:`gromp_envs.tactile.kernels.gel_solve`
and the sensor's update compute inline, ``upsample_cells`` the bilinear cell-to-pixel map of the
renderer, ``convex_hull_2d`` a checked wrapper of the contact reader's hull kernel.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_envs.layout import IMAGE_HEIGHT, IMAGE_WIDTH
from gromp_envs.tactile.kernels import hull_indices


def slip_limit(
    pressure_kpa: ArrayLike,
    friction: ArrayLike,
    shear_stiffness_kpa_per_mm: float,
    max_displacement_mm: float,
    min_pressure_kpa: float = 0.0,
) -> NDArray[np.float64]:
    """Largest tangential displacement per cell, ``min(mu p / k, d_max)`` (mm).

    A cell displaced this far carries its full friction traction ``mu p``: beyond it the contact
    slides. Cells with ``p <= min_pressure_kpa`` are not in contact and get a limit of exactly
    zero.

    Args:
        pressure_kpa: Normal pressure per cell (kPa), any shape.
        friction: Friction coefficient, broadcastable to ``pressure_kpa``.
        shear_stiffness_kpa_per_mm: Gel shear stiffness per area ``k`` (kPa/mm), > 0.
        max_displacement_mm: Cap ``d_max`` (mm), >= 0.
        min_pressure_kpa: Contact threshold (kPa).
    """
    if not shear_stiffness_kpa_per_mm > 0:
        raise ValueError(f"shear stiffness must be > 0, got {shear_stiffness_kpa_per_mm}")
    if not max_displacement_mm >= 0:
        raise ValueError(f"max displacement must be >= 0, got {max_displacement_mm}")
    p = np.asarray(pressure_kpa, dtype=np.float64)
    mu = np.asarray(friction, dtype=np.float64)
    lim = np.minimum(mu * p / shear_stiffness_kpa_per_mm, max_displacement_mm)
    return np.where(p > min_pressure_kpa, np.maximum(lim, 0.0), 0.0)


def upsample_cells(field: ArrayLike, height: int = IMAGE_HEIGHT, width: int = IMAGE_WIDTH):
    """Bilinear upsampling of a ``(rows, cols[, C])`` cell field to ``(height, width[, C])``.

    Cell ``(i, j)`` is centred on pixel ``((i + 0.5) * s - 0.5, (j + 0.5) * s - 0.5)`` with
    ``s`` the pixels per cell, consistent with block pooling (``kernels.pool_flow``).
    """
    f = np.asarray(field, dtype=np.float32)
    if f.ndim not in (2, 3):
        raise ValueError(f"field must be (rows, cols[, C]), got shape {f.shape}")
    return cv2.resize(f, (width, height), interpolation=cv2.INTER_LINEAR)


def convex_hull_2d(points: ArrayLike) -> NDArray[np.float64]:
    """Convex hull of 2D points, counter-clockwise (in a right-handed ``u, v`` frame).

    Args:
        points: ``(n, 2)`` points, ``n >= 1``.

    Returns:
        ``(h, 2)`` hull vertices (collinear points on an edge dropped); a single point for
        coincident points and the two extreme points for collinear ones.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] == 0:
        raise ValueError(f"points must be a non-empty (n, 2) array, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("points must be finite")
    return p[hull_indices(np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]))]
