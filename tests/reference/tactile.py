"""Numpy references of tactile stages whose library versions are compiled kernels.

``slip_limit`` is the per-cell friction limit that :func:`gromp_envs.tactile.kernels.gel_solve`
and the sensor's update compute inline, ``upsample_cells`` the bilinear cell-to-pixel map of the
renderer, ``convex_hull_2d`` a checked wrapper of the contact reader's hull kernel;
:class:`ReferenceRaster` and :func:`reference_read_pad_contacts` are the straightforward
implementations the compiled pressure raster and contact reader replaced.
"""

from __future__ import annotations

import cv2
import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import ConvexHull, QhullError

from gromp_envs.layout import IMAGE_HEIGHT, IMAGE_WIDTH
from gromp_envs.tactile.contacts import MIN_PLANE_FRACTION, PadContacts, PressureRaster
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


class ReferenceRaster(PressureRaster):
    """:class:`PressureRaster` written plainly in numpy, to check the compiled one against:
    scipy's hull, a full ``np.mgrid`` pixel grid, ``lstsq`` for the force plane."""

    def add_patches(self, canvas, points_uv, forces, patch) -> None:
        for g in dict.fromkeys(patch.tolist()):  # patches in order of first appearance
            sel = patch == g
            self.add_patch_unchecked(canvas, points_uv[sel], forces[sel])

    def add_patch_unchecked(self, canvas, pts, f) -> None:
        total = float(f.sum())
        if total <= 0:
            return
        extent = max(float(np.ptp(pts[:, 0])), float(np.ptp(pts[:, 1])), 1e-12)
        try:
            hull = ConvexHull(pts)
            polygon = hull.volume > 0.5e-9 * extent**2
        except QhullError:  # coincident or collinear points
            polygon = False
        if polygon:
            self._polygon(canvas, pts, f, pts[hull.vertices], total)  # scipy: counter-clockwise
        else:
            self._segment(canvas, pts, total)

    def _polygon(self, canvas, pts, f, hull, total) -> None:
        xy = self.to_pixels(hull)
        ys, xs = np.mgrid[0 : self.height, 0 : self.width].astype(np.float64)
        inside = np.ones(xs.shape, dtype=bool)
        for a, b in zip(xy, np.roll(xy, -1, axis=0)):
            inside &= (b[0] - a[0]) * (ys - a[1]) - (b[1] - a[1]) * (xs - a[0]) >= 0
        if not inside.any():
            self._deposit(canvas, xy.mean(axis=0, keepdims=True), 1000.0 * total / self.px_mm**2)
            return
        w = np.ones(xs.shape)
        if pts.shape[0] >= 3 and float(f.max() - f.min()) > 1e-6 * total:
            A = np.column_stack([np.ones(pts.shape[0]), pts])
            coef, _, rank, _ = np.linalg.lstsq(A, f, rcond=None)
            u = self._u0 + (xs + 0.5) * self.px_mm
            v = self._v0 + (ys + 0.5) * self.px_mm
            plane = coef[0] + coef[1] * u + coef[2] * v
            mean = float(plane[inside].mean())
            if rank == 3 and mean > 0:
                w = np.clip(plane / mean, MIN_PLANE_FRACTION, 1 / MIN_PLANE_FRACTION)
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        if lo.min() >= 0 and hi[0] <= self.width - 1 and hi[1] <= self.height - 1:
            denom = float(w[inside].sum()) * self.px_mm**2
        else:
            x, y = hull[:, 0], hull[:, 1]
            denom = 0.5 * abs(float(x @ np.roll(y, -1) - np.roll(x, -1) @ y))
        canvas += np.where(inside, w * (1000.0 * total / denom), 0.0).astype(np.float32)

    def _segment(self, canvas, pts, total) -> None:
        d2 = np.sum((pts[:, None, :] - pts[None, :, :]) ** 2, axis=-1)
        i, j = np.unravel_index(np.argmax(d2), d2.shape)
        xy = self.to_pixels(pts[[i, j]])
        n = int(np.ceil(np.hypot(*(xy[1] - xy[0])))) + 1 if d2[i, j] > 1e-18 else 1
        s = np.linspace(0.0, 1.0, n)[:, None]
        self._deposit(canvas, xy[0] + s * (xy[1] - xy[0]), 1000.0 * total / (n * self.px_mm**2))

    def _deposit(self, canvas, p, value) -> None:
        """Bilinear deposit of equal point loads ``value`` at raster positions ``p``."""
        i0 = np.floor(p).astype(int)
        w1 = p - i0
        for dx, dy in ((0, 0), (1, 0), (0, 1), (1, 1)):
            wx = w1[:, 0] if dx else 1 - w1[:, 0]
            wy = w1[:, 1] if dy else 1 - w1[:, 1]
            cx, cy = i0[:, 0] + dx, i0[:, 1] + dy
            ok = (cx >= 0) & (cx < self.width) & (cy >= 0) & (cy < self.height)
            np.add.at(canvas, (cy[ok], cx[ok]), (value * wx * wy)[ok].astype(np.float32))


def reference_read_pad_contacts(model, data, pad_geoms, sites):
    """The original pad-by-pad contact reader (one ``mj_contactForce`` call per contact)."""
    out = []
    con = data.contact
    buf = np.zeros(6)
    for pad, site in zip(pad_geoms, sites):
        idx = [
            i
            for i in range(data.ncon)
            if pad in con.geom[i] and con.exclude[i] == 0 and con.efc_address[i] >= 0
        ]
        wrench = []
        for i in idx:
            mujoco.mj_contactForce(model, data, i, buf)
            wrench.append(buf.copy())
        keep = [j for j, w in enumerate(wrench) if w[0] > 1e-9]
        idx = np.array([idx[j] for j in keep], dtype=np.int64)
        wrench = np.array([wrench[j] for j in keep]).reshape(-1, 6)
        pair = con.geom[idx]
        other = np.where(pair[:, 0] == pad, pair[:, 1], pair[:, 0]).astype(np.int64)
        R = data.site_xmat[site].reshape(3, 3)
        local = (
            ((con.pos[idx] - data.site_xpos[site]) @ R) * 1000.0 if idx.size else np.zeros((0, 3))
        )
        # mj_contactForce gives the wrench on geom 2 in the contact frame (rows: normal first);
        # the pad feels it with the opposite sign when it is geom 1
        sign = np.where(pair[:, 1] == pad, 1.0, -1.0) if idx.size else np.zeros(0)
        frames = con.frame[idx].reshape(-1, 3, 3)
        f_world = np.einsum("nij,ni->nj", frames, wrench[:, :3]) * sign[:, None]
        tangential = (f_world @ R)[:, :2]
        torsion = sign * wrench[:, 3] * (frames[:, 0, :] @ R[:, 2]) * 1000.0
        out.append(
            PadContacts(
                local[:, :2],
                local[:, 2],
                wrench[:, 0],
                con.friction[idx, 0].astype(np.float64),
                other,
                model.geom_bodyid[other].astype(np.int64),
                tangential,
                torsion,
            )
        )
    return out
