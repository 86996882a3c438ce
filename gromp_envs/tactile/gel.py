"""Gel geometry and the stick-slip (elasto-plastic bristle) shear-displacement model.

The gel of each finger is sampled on a ``13 x 18`` grid of cells (rows along the pad's ``v``
axis, columns along ``u``; see :mod:`gromp_envs.tactile` for the frame convention) with a
pitch of 1.75 mm. All lengths here are millimetres, forces newtons and pressures kilopascals.

Model, per cell and per control step:

1. While a cell is loaded (normal pressure ``p > 0``) its gel surface point is stuck to the
   contacting body and follows that body's in-plane rigid motion relative to the pad
   (translation in ``u, v`` plus rotation about the pad normal), see :func:`rigid_increment`.
2. Its displacement is then clipped to the friction (slip) limit
   ``mu * p / k_shear`` (capped at ``max_displacement_mm``): beyond it the contact slips and the
   displacement saturates (:func:`slip_limit`, :func:`bristle_update`).
3. An unloaded cell has a zero slip limit, so it relaxes elastically to zero displacement at
   once; partial unloading lets the displacement slip back to the lower limit.

The observed displacement is the bristle state smoothed by a small Gaussian
(:func:`spread_field`), standing for the elastic coupling of neighbouring gel material.

Everything in this module is a pure numpy/OpenCV function of its arguments.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Number of gel cells along the pad's v axis (image rows).
GRID_ROWS = 13
#: Number of gel cells along the pad's u axis (image columns).
GRID_COLS = 18
#: Cell pitch in millimetres.
CELL_PITCH_MM = 1.75
#: Raw image pixels per cell along each axis.
PX_PER_CELL = 8
#: Raw gel image height (pixels, along v).
IMAGE_HEIGHT = GRID_ROWS * PX_PER_CELL
#: Raw gel image width (pixels, along u).
IMAGE_WIDTH = GRID_COLS * PX_PER_CELL
#: Millimetres per image pixel.
MM_PER_PX = CELL_PITCH_MM / PX_PER_CELL
#: Active gel area (u extent, v extent) in millimetres.
ACTIVE_AREA_MM = (GRID_COLS * CELL_PITCH_MM, GRID_ROWS * CELL_PITCH_MM)
#: Area of one cell in mm^2.
CELL_AREA_MM2 = CELL_PITCH_MM**2


@dataclass(frozen=True)
class GelParams:
    """Physical parameters of the simulated gel (GelSlim-4.0-like defaults).

    Attributes:
        shear_stiffness_kpa_per_mm: Tangential stiffness of the gel per unit area, ``G / h``
            (shear modulus over gel thickness). The default 50 kPa/mm is a soft silicone of
            ``G ~ 125 kPa`` and thickness 2.5 mm.
        friction: Coulomb friction coefficient of the gel against the object. ``None`` uses
            the sliding friction MuJoCo reports for each pad contact (force-weighted mean).
        max_displacement_mm: Hard cap on tangential displacement (the gel cannot shear much
            further than its thickness).
        pressure_sigma_mm: Standard deviation of the Gaussian kernel with which contact
            patches are spread onto the grid (gel blurring of the pressure; also the patch
            size of a point contact).
        spread_sigma_mm: Standard deviation of the Gaussian smoothing of the displacement
            field (elastic coupling between cells). ``0`` disables it.
        min_pressure_kpa: Pressure below which a cell counts as unloaded.
    """

    shear_stiffness_kpa_per_mm: float = 50.0
    friction: float | None = None
    max_displacement_mm: float = 1.5
    pressure_sigma_mm: float = 1.0
    spread_sigma_mm: float = 0.9
    min_pressure_kpa: float = 1e-3

    def __post_init__(self) -> None:
        positive = {
            "shear_stiffness_kpa_per_mm": self.shear_stiffness_kpa_per_mm,
            "max_displacement_mm": self.max_displacement_mm,
            "pressure_sigma_mm": self.pressure_sigma_mm,
        }
        for name, value in positive.items():
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"GelParams.{name} must be a positive finite number, got {value}")
        if not np.isfinite(self.spread_sigma_mm) or self.spread_sigma_mm < 0:
            raise ValueError(f"GelParams.spread_sigma_mm must be >= 0, got {self.spread_sigma_mm}")
        if not np.isfinite(self.min_pressure_kpa) or self.min_pressure_kpa < 0:
            raise ValueError(
                f"GelParams.min_pressure_kpa must be >= 0, got {self.min_pressure_kpa}"
            )
        if self.friction is not None and (not np.isfinite(self.friction) or self.friction < 0):
            raise ValueError(f"GelParams.friction must be None or >= 0, got {self.friction}")


def cell_centers_mm(
    rows: int = GRID_ROWS, cols: int = GRID_COLS, pitch: float = CELL_PITCH_MM
) -> NDArray[np.float64]:
    """Cell centres in the pad site frame.

    Args:
        rows: Cells along v.
        cols: Cells along u.
        pitch: Cell pitch in mm.

    Returns:
        ``(rows, cols, 2)`` array of ``(u, v)`` in mm, centred on the site origin; row ``i``
        sits at ``v = (i - (rows - 1) / 2) * pitch`` and column ``j`` at
        ``u = (j - (cols - 1) / 2) * pitch``.
    """
    if rows < 1 or cols < 1 or not pitch > 0:
        raise ValueError(f"need rows, cols >= 1 and pitch > 0, got {rows}, {cols}, {pitch}")
    u = (np.arange(cols) - (cols - 1) / 2.0) * pitch
    v = (np.arange(rows) - (rows - 1) / 2.0) * pitch
    uu, vv = np.meshgrid(u, v)
    return np.stack([uu, vv], axis=-1)


def planar_delta(T_prev: ArrayLike, T_now: ArrayLike) -> tuple[NDArray, NDArray]:
    """In-plane part of the rigid motion from ``T_prev`` to ``T_now`` (both in the pad frame).

    The motion ``D = T_now @ inv(T_prev)`` maps body points from their previous to their
    current pad-frame position. Its projection onto the pad plane is a rotation ``theta``
    about the pad normal (z) and a translation ``(du, dv)``.

    Args:
        T_prev: ``(..., 4, 4)`` previous body poses in the pad frame (metres or mm).
        T_now: ``(..., 4, 4)`` current body poses, same unit.

    Returns:
        ``(theta, t)``: ``(...,)`` angles in radians and ``(..., 2)`` translations in the unit
        of the inputs.
    """
    T_prev = np.asarray(T_prev, dtype=np.float64)
    T_now = np.asarray(T_now, dtype=np.float64)
    if T_prev.shape[-2:] != (4, 4) or T_now.shape[-2:] != (4, 4):
        raise ValueError(f"expected (..., 4, 4) poses, got {T_prev.shape} and {T_now.shape}")
    R_d = T_now[..., :3, :3] @ np.swapaxes(T_prev[..., :3, :3], -1, -2)
    t_d = T_now[..., :3, 3] - np.einsum("...ij,...j->...i", R_d, T_prev[..., :3, 3])
    theta = np.arctan2(R_d[..., 1, 0] - R_d[..., 0, 1], R_d[..., 0, 0] + R_d[..., 1, 1])
    return theta, t_d[..., :2]


def rigid_increment(points: ArrayLike, theta: ArrayLike, translation: ArrayLike) -> NDArray:
    """Displacement of material points under an in-plane rigid motion.

    Args:
        points: ``(..., 2)`` current point positions ``(u, v)``.
        theta: Rotation angle about the pad normal (radians), broadcastable to ``points[..., 0]``.
        translation: ``(..., 2)`` translation, broadcastable to ``points``.

    Returns:
        ``(..., 2)`` increment ``R(theta) @ x + t - x``.
    """
    x = np.asarray(points, dtype=np.float64)
    if x.shape[-1:] != (2,):
        raise ValueError(f"points must have last dimension 2, got shape {x.shape}")
    th = np.asarray(theta, dtype=np.float64)
    t = np.asarray(translation, dtype=np.float64)
    if t.shape[-1:] != (2,):
        raise ValueError(f"translation must have last dimension 2, got shape {t.shape}")
    c, s = np.cos(th), np.sin(th)
    du = (c - 1.0) * x[..., 0] - s * x[..., 1]
    dv = s * x[..., 0] + (c - 1.0) * x[..., 1]
    return np.stack([du, dv], axis=-1) + t


def slip_limit(
    pressure_kpa: ArrayLike,
    friction: ArrayLike,
    shear_stiffness_kpa_per_mm: float,
    max_displacement_mm: float,
    min_pressure_kpa: float = 0.0,
) -> NDArray[np.float64]:
    """Largest stuck tangential displacement per cell, ``min(mu p / k, d_max)`` (mm).

    Cells with ``p <= min_pressure_kpa`` get a limit of exactly zero.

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
    return _slip_limit(p, mu, shear_stiffness_kpa_per_mm, max_displacement_mm, min_pressure_kpa)


def _slip_limit(p: NDArray, mu: NDArray, k: float, d_max: float, p_min: float) -> NDArray:
    """:func:`slip_limit` on float64 arrays, without checks."""
    lim = np.minimum(mu * p / k, d_max)
    return np.where(p > p_min, np.maximum(lim, 0.0), 0.0)


def bristle_update(
    displacement: ArrayLike, increment: ArrayLike, limit: ArrayLike
) -> NDArray[np.float64]:
    """One elasto-plastic bristle step: stick (add the increment), then slip (clip to limit).

    Args:
        displacement: ``(..., 2)`` current tangential displacement (mm).
        increment: ``(..., 2)`` motion of the contacting surface under each cell since the last
            step (mm), e.g. from :func:`rigid_increment`.
        limit: ``(...)`` slip limit per cell (mm), e.g. from :func:`slip_limit`; zero for an
            unloaded cell, which resets it to zero displacement.

    Returns:
        ``(..., 2)`` new displacement with ``|d| <= limit`` everywhere; its direction is kept
        when it is clipped (the contact slides along the stuck direction).
    """
    d = np.asarray(displacement, dtype=np.float64)
    inc = np.asarray(increment, dtype=np.float64)
    lim = np.asarray(limit, dtype=np.float64)
    if d.shape[-1:] != (2,) or inc.shape != d.shape:
        raise ValueError(
            f"displacement and increment must share a (..., 2) shape, got {d.shape}, {inc.shape}"
        )
    if lim.shape != d.shape[:-1]:
        raise ValueError(f"limit must have shape {d.shape[:-1]}, got {lim.shape}")
    if np.any(lim < 0):
        raise ValueError("slip limit must be non-negative")
    return _bristle_update(d, inc, lim)


def _bristle_update(d: NDArray, inc: NDArray, lim: NDArray) -> NDArray:
    """:func:`bristle_update` on float64 arrays, without checks."""
    new = d + inc
    mag = np.sqrt(new[..., 0] ** 2 + new[..., 1] ** 2)
    scale = np.where(mag > lim, lim / np.maximum(mag, 1e-300), 1.0)
    return new * scale[..., None]


def spread_field(field: ArrayLike, sigma_cells: float) -> NDArray[np.float32]:
    """Gaussian smoothing of a ``(rows, cols, C)`` or ``(rows, cols)`` field (elastic spread).

    Borders are replicated (the gel continues past the active area). ``sigma_cells = 0``
    returns the field unchanged (as float32). A zero field stays exactly zero.
    """
    f = np.asarray(field, dtype=np.float32)
    if f.ndim not in (2, 3):
        raise ValueError(f"field must be (rows, cols[, C]), got shape {f.shape}")
    if sigma_cells < 0:
        raise ValueError(f"sigma_cells must be >= 0, got {sigma_cells}")
    if sigma_cells == 0:
        return f.copy()
    k = 2 * int(np.ceil(2.5 * sigma_cells)) + 1
    out = cv2.GaussianBlur(f, (k, k), sigma_cells, borderType=cv2.BORDER_REPLICATE)
    return out.reshape(f.shape)
