"""Reading gel-pad contacts from MuJoCo and splatting them into a pressure map.

:func:`read_pad_contacts` collects every active contact of the pad geoms, expressed in each
pad's gel site frame (millimetres; ``u, v`` in the gel plane, ``n`` along the inward normal),
with its normal force from :func:`mujoco.mj_contactForce`.

:class:`PressureRaster` turns them into pressure maps on the gel grid. MuJoCo reports a flat
face-on-face contact as the vertices of the overlap polygon, and a curved or edge contact as one
or two points. The contacts of one geom pair are therefore treated as one convex *patch*: its
force is spread uniformly over the patch's convex hull (modulated by a plane fitted through the
per-contact forces, so a tilted object presses harder on one side), a point or segment patch is
splatted along its extent, and the result is blurred by a Gaussian of width ``sigma`` (the gel
spreading the load) and averaged over each cell. Everything is rasterised with OpenCV on a
4x finer grid with a margin around the active area, so contacts just outside it still load its
border cells.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import hypot

import cv2
import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_envs.tactile.gel import CELL_PITCH_MM, GRID_COLS, GRID_ROWS

#: Contacts whose normal force is below this (N) are ignored (inactive margin contacts).
MIN_CONTACT_FORCE_N = 1e-9
#: Lower clip of the force-plane modulation, as a fraction of the patch mean.
MIN_PLANE_FRACTION = 0.2
#: Sub-pixel bits of the OpenCV polygon rasteriser.
_SHIFT = 4


@dataclass(frozen=True)
class PadContacts:
    """Active contacts of one gel pad, in the pad's gel site frame.

    Attributes:
        uv_mm: ``(n, 2)`` contact positions in the gel plane (mm).
        normal_mm: ``(n,)`` contact positions along the pad normal (mm).
        normal_force: ``(n,)`` normal forces (N, positive).
        friction: ``(n,)`` sliding friction coefficients of the contacts.
        geom: ``(n,)`` ids of the other geom of each contact.
        body: ``(n,)`` ids of the body owning that geom.
    """

    uv_mm: NDArray[np.float64]
    normal_mm: NDArray[np.float64]
    normal_force: NDArray[np.float64]
    friction: NDArray[np.float64]
    geom: NDArray[np.int64]
    body: NDArray[np.int64]

    @property
    def count(self) -> int:
        """Number of contacts."""
        return int(self.normal_force.shape[0])

    @classmethod
    def empty(cls) -> PadContacts:
        """A contact set with no contacts."""
        z = np.zeros(0)
        zi = np.zeros(0, dtype=np.int64)
        return cls(np.zeros((0, 2)), z, z, z, zi, zi)


def read_pad_contacts(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    pad_geoms: tuple[int, ...],
    sites: tuple[int, ...],
) -> list[PadContacts]:
    """All active contacts of each pad geom, expressed in the frame of its gel site.

    Requires ``data`` to hold a current constraint solution (after ``mj_step`` or
    ``mj_forward``).

    Args:
        model: The MuJoCo model.
        data: The MuJoCo data.
        pad_geoms: Geom ids of the gel pads.
        sites: Site ids of their gel frames (x = u, y = v, z = inward normal), same order.

    Returns:
        One :class:`PadContacts` per pad; forces below :data:`MIN_CONTACT_FORCE_N` are dropped.
    """
    if len(pad_geoms) != len(sites):
        raise ValueError(f"need one site per pad geom, got {len(pad_geoms)} and {len(sites)}")
    out = [PadContacts.empty() for _ in pad_geoms]
    if data.ncon == 0:
        return out
    con = data.contact
    geoms = con.geom
    g0, g1 = geoms[:, 0], geoms[:, 1]
    active = (con.exclude == 0) & (con.efc_address >= 0)
    pos = frict = None
    for k, (pad, site) in enumerate(zip(pad_geoms, sites)):
        idx = np.flatnonzero(((g0 == pad) | (g1 == pad)) & active)
        if idx.size == 0:
            continue
        force = contact_normal_forces(model, data, idx)
        keep = force > MIN_CONTACT_FORCE_N
        if not keep.all():
            idx, force = idx[keep], force[keep]
            if idx.size == 0:
                continue
        if pos is None:
            pos, frict = con.pos, con.friction
        pair = geoms[idx]
        other = np.where(pair[:, 0] == pad, pair[:, 1], pair[:, 0]).astype(np.int64)
        R = data.site_xmat[site].reshape(3, 3)
        local = ((pos[idx] - data.site_xpos[site]) @ R) * 1000.0
        out[k] = PadContacts(
            uv_mm=local[:, :2],
            normal_mm=local[:, 2],
            normal_force=force,
            friction=frict[idx, 0].astype(np.float64),
            geom=other,
            body=model.geom_bodyid[other].astype(np.int64),
        )
    return out
    con = data.contact
    geoms = con.geom
    active = (con.exclude == 0) & (con.efc_address >= 0)
    pos = frict = None
    buf = np.zeros(6)
    for k, (pad, site) in enumerate(zip(pad_geoms, sites)):
        idx = np.flatnonzero(((geoms[:, 0] == pad) | (geoms[:, 1] == pad)) & active)
        if idx.size == 0:
            continue
        force = np.empty(idx.size)
        for j, i in enumerate(idx.tolist()):
            mujoco.mj_contactForce(model, data, i, buf)
            force[j] = buf[0]
        keep = force > MIN_CONTACT_FORCE_N
        if not keep.all():
            idx, force = idx[keep], force[keep]
            if idx.size == 0:
                continue
        if pos is None:
            pos, frict = con.pos, con.friction
        pair = geoms[idx]
        other = np.where(pair[:, 0] == pad, pair[:, 1], pair[:, 0]).astype(np.int64)
        R = data.site_xmat[site].reshape(3, 3)
        local = ((pos[idx] - data.site_xpos[site]) @ R) * 1000.0
        out[k] = PadContacts(
            uv_mm=local[:, :2],
            normal_mm=local[:, 2],
            normal_force=force,
            friction=frict[idx, 0].astype(np.float64),
            geom=other,
            body=model.geom_bodyid[other].astype(np.int64),
        )
    return out


def contact_normal_forces(
    model: mujoco.MjModel, data: mujoco.MjData, index: NDArray[np.int64]
) -> NDArray[np.float64]:
    """Normal forces (N) of the contacts ``index``, as :func:`mujoco.mj_contactForce` gives them.

    Read straight from ``data.efc_force`` without a Python loop: with elliptic cones (or
    frictionless contacts) the normal force is the first row of each contact's constraint block;
    with pyramidal cones it is the sum of the ``2 (dim - 1)`` pyramid-edge forces.
    """
    con = data.contact
    adr = con.efc_address[index]
    efc = data.efc_force
    if model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC:
        return efc[adr].astype(np.float64)
    edges = np.maximum(2 * (con.dim[index] - 1), 1)
    if np.all(edges == edges[0]):
        return efc[adr[:, None] + np.arange(int(edges[0]))].sum(axis=1)
    rows = np.repeat(adr - np.cumsum(edges) + edges, edges) + np.arange(int(edges.sum()))
    return np.add.reduceat(efc[rows], np.cumsum(edges) - edges)


def convex_hull_2d(points: ArrayLike) -> NDArray[np.float64]:
    """Convex hull of 2D points, counter-clockwise (in a right-handed ``u, v`` frame).

    Args:
        points: ``(n, 2)`` points, ``n >= 1``.

    Returns:
        ``(h, 2)`` hull vertices; a single point for coincident points and the two extreme
        points for collinear ones.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] == 0:
        raise ValueError(f"points must be a non-empty (n, 2) array, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("points must be finite")
    return _hull(p)


def _hull(p: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`convex_hull_2d` without input checks."""
    if p.shape[0] >= 3:
        hull = cv2.convexHull(p.astype(np.float32).reshape(-1, 1, 2)).reshape(-1, 2)
        hull = hull.astype(np.float64)
        if hull.shape[0] >= 3:
            area2 = _signed_area2(hull)
            span = hull.max(axis=0) - hull.min(axis=0)
            scale = max(float(span[0]), float(span[1]), 1e-12)
            if abs(area2) > 1e-9 * scale * scale:
                return hull if area2 > 0 else hull[::-1].copy()
        p = hull if hull.shape[0] >= 2 else p
    # Points, or collinear: the two points farthest apart.
    d2 = np.sum((p[:, None, :] - p[None, :, :]) ** 2, axis=-1)
    i, j = np.unravel_index(np.argmax(d2), d2.shape)
    if d2[i, j] <= 1e-18:
        return p[:1].copy()
    return p[[i, j]].copy()


def _signed_area2(poly: NDArray) -> float:
    """Twice the signed area of a polygon (positive when counter-clockwise)."""
    x, y = poly[:, 0], poly[:, 1]
    return float(x[:-1] @ y[1:] - x[1:] @ y[:-1] + x[-1] * y[0] - x[0] * y[-1])


def _inset(poly: NDArray[np.float64], d: float) -> NDArray[np.float64]:
    """Counter-clockwise convex polygon offset inwards by ``d`` (unchanged if that collapses)."""
    pts = poly.tolist()  # a handful of vertices: plain floats beat numpy calls here
    n = len(pts)
    normals = []
    for i in range(n):
        (x0, y0), (x1, y1) = pts[i], pts[(i + 1) % n]
        ex, ey = x1 - x0, y1 - y0
        length = hypot(ex, ey)
        if length <= 2 * d:
            return poly
        normals.append((-ey / length, ex / length))  # inward (left of a CCW edge)
    out = []
    for i in range(n):
        ax, ay = normals[i - 1]
        bx, by = normals[i]
        denom = 1.0 + ax * bx + ay * by
        if denom < 0.2:  # very sharp corner: the offset vertex would shoot off
            return poly
        out.append((pts[i][0] + d * (ax + bx) / denom, pts[i][1] + d * (ay + by) / denom))
    res = np.array(out)
    return res if _signed_area2(res) > 0 else poly


class PressureRaster:
    """Rasterises contact patches into per-cell pressure maps (kPa).

    Args:
        sigma_mm: Standard deviation of the Gaussian load spreading of the gel (mm), > 0.
        upsample: Raster pixels per cell along each axis.
        margin_cells: Raster margin around the active area (cells); contacts farther outside
            are not felt.
        rows, cols, pitch_mm: Gel grid.

    Example:
        >>> r = PressureRaster(sigma_mm=1.0)
        >>> canvas = r.new_canvas(1)
        >>> r.add_patch(canvas[0], np.array([[-5.0, -4.0], [5.0, -4.0], [5.0, 4.0], [-5.0, 4.0]]),
        ...             np.full(4, 2.0))
        >>> p = r.to_cells(canvas)[0]  # 8 N over 80 mm^2: ~100 kPa in the middle
        >>> bool(90 < p[6, 9] < 110), round(float(p.sum() * 1.75**2 / 1000), 3)  # total in N
        (True, 8.0)
    """

    def __init__(
        self,
        sigma_mm: float,
        upsample: int = 4,
        margin_cells: int = 2,
        rows: int = GRID_ROWS,
        cols: int = GRID_COLS,
        pitch_mm: float = CELL_PITCH_MM,
    ) -> None:
        if not sigma_mm > 0:
            raise ValueError(f"sigma_mm must be > 0, got {sigma_mm}")
        if upsample < 1 or margin_cells < 0 or rows < 1 or cols < 1 or not pitch_mm > 0:
            raise ValueError("need upsample >= 1, margin_cells >= 0, rows, cols >= 1, pitch > 0")
        self.sigma_mm = float(sigma_mm)
        self.rows, self.cols, self.upsample, self.margin = rows, cols, upsample, margin_cells
        self.px_mm = pitch_mm / upsample
        self.height = (rows + 2 * margin_cells) * upsample
        self.width = (cols + 2 * margin_cells) * upsample
        # Raster coordinates: pixel (r, c) is centred at u0 + (c + 0.5) px, v0 + (r + 0.5) px.
        self._u0 = -(cols / 2 + margin_cells) * pitch_mm
        self._v0 = -(rows / 2 + margin_cells) * pitch_mm
        self._origin = np.array([self._u0, self._v0])
        # The load spreading is applied after cell averaging (both are linear filters).
        self._sigma_cells = self.sigma_mm / pitch_mm
        k = 2 * int(np.ceil(3.0 * self._sigma_cells)) + 1
        self._ksize = (k, k)
        self._px_area = self.px_mm**2

    def new_canvas(self, count: int) -> NDArray[np.float32]:
        """``(count, H, W)`` zero raster, one layer per pad."""
        return np.zeros((count, self.height, self.width), dtype=np.float32)

    def to_pixels(self, points_uv: ArrayLike) -> NDArray[np.float64]:
        """Continuous raster coordinates ``(x, y)`` of gel points ``(u, v)`` (mm)."""
        p = np.asarray(points_uv, dtype=np.float64)
        return (p - self._origin) * (1.0 / self.px_mm) - 0.5

    def add_patch(self, canvas: NDArray[np.float32], points_uv: ArrayLike, forces: ArrayLike):
        """Add one convex contact patch to a ``(H, W)`` raster layer, in place.

        Args:
            canvas: One layer of :meth:`new_canvas` (modified in place, float32 kPa).
            points_uv: ``(n, 2)`` contact points of the patch (mm), ``n >= 1``.
            forces: ``(n,)`` their normal forces (N, >= 0).
        """
        pts = np.asarray(points_uv, dtype=np.float64)
        f = np.asarray(forces, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] == 0 or f.shape != pts.shape[:1]:
            raise ValueError(f"need (n, 2) points and (n,) forces, got {pts.shape}, {f.shape}")
        if canvas.shape != (self.height, self.width) or canvas.dtype != np.float32:
            raise ValueError(f"canvas must be float32 {(self.height, self.width)}")
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(pts))) or np.any(f < 0):
            raise ValueError("contact forces must be finite and non-negative, points finite")
        self.add_patch_unchecked(canvas, pts, f)

    def add_patch_unchecked(
        self, canvas: NDArray[np.float32], pts: NDArray[np.float64], f: NDArray[np.float64]
    ) -> None:
        """:meth:`add_patch` without input validation (for the sensor's hot loop)."""
        total = float(f.sum())
        if total <= 0:
            return
        hull = _hull(pts)
        if hull.shape[0] >= 3:
            self._add_polygon(canvas, pts, f, hull, total)
        else:
            self._add_segment(canvas, hull, total)

    def _add_polygon(self, canvas, pts, f, hull, total) -> None:
        xy = self.to_pixels(hull)
        lo = xy.min(axis=0).tolist()
        hi = xy.max(axis=0).tolist()
        x0, y0 = max(int(np.floor(lo[0])) - 1, 0), max(int(np.floor(lo[1])) - 1, 0)
        x1 = min(int(np.ceil(hi[0])) + 2, self.width)
        y1 = min(int(np.ceil(hi[1])) + 2, self.height)
        if x0 >= x1 or y0 >= y1:
            return  # entirely outside the raster
        mask = np.zeros((y1 - y0, x1 - x0), dtype=np.float32)
        # OpenCV fills the pixels under the (rounded) outline inclusively, about one pixel
        # too many per direction: fill the outline offset inwards by half a pixel.
        pix = np.round((_inset(xy, 0.5) - (x0, y0)) * (1 << _SHIFT)).astype(np.int32)
        cv2.fillConvexPoly(mask, pix, 1.0, cv2.LINE_8, _SHIFT)
        inside = lo[0] >= 0 and lo[1] >= 0 and hi[0] <= self.width - 1 and hi[1] <= self.height - 1
        if pts.shape[0] >= 3 and float(f.max() - f.min()) > 1e-6 * total:
            # Linear force density fitted through the contact points (least squares).
            A = np.column_stack([np.ones(pts.shape[0]), pts])
            coef = np.linalg.lstsq(A, f, rcond=None)[0]
            ys, xs = np.mgrid[y0:y1, x0:x1]
            u = self._u0 + (xs + 0.5) * self.px_mm
            v = self._v0 + (ys + 0.5) * self.px_mm
            plane = coef[0] + coef[1] * u + coef[2] * v
            mean = float((plane * mask).sum() / max(mask.sum(), 1.0))
            if mean > 0:
                mask *= np.clip(plane / mean, MIN_PLANE_FRACTION, 1 / MIN_PLANE_FRACTION).astype(
                    np.float32
                )
        # Normalise by the rasterised area when the hull is fully drawn (exact total force),
        # else by the true area (the part outside the raster is not felt).
        drawn = float(mask.sum()) * self._px_area if inside else 0.0
        denom = drawn if drawn > 0 else max(0.5 * abs(_signed_area2(hull)), 1e-12)
        canvas[y0:y1, x0:x1] += mask * np.float32(1000.0 * total / denom)

    def _add_segment(self, canvas, hull, total) -> None:
        xy = self.to_pixels(hull)
        length = float(np.hypot(*(xy[-1] - xy[0]))) if hull.shape[0] == 2 else 0.0
        n = int(np.ceil(length)) + 1
        s = np.linspace(0.0, 1.0, n)[:, None]
        p = xy[0] + s * (xy[-1] - xy[0])
        # Bilinear deposit of n equal point loads.
        i0 = np.floor(p).astype(int)
        w1 = p - i0
        value = 1000.0 * total / (n * self._px_area)
        for dx, dy in ((0, 0), (1, 0), (0, 1), (1, 1)):
            wx = w1[:, 0] if dx else 1 - w1[:, 0]
            wy = w1[:, 1] if dy else 1 - w1[:, 1]
            cx, cy = i0[:, 0] + dx, i0[:, 1] + dy
            ok = (cx >= 0) & (cx < self.width) & (cy >= 0) & (cy < self.height)
            np.add.at(canvas, (cy[ok], cx[ok]), (value * wx * wy)[ok].astype(np.float32))

    def to_cells(self, canvas: NDArray[np.float32]) -> NDArray[np.float32]:
        """Blur a ``(k, H, W)`` raster by the gel kernel and average it per cell.

        Returns:
            ``(k, rows, cols)`` float32 pressure (kPa) of the active area.
        """
        k = canvas.shape[0]
        if canvas.shape[1:] != (self.height, self.width):
            raise ValueError(f"canvas must be (k, {self.height}, {self.width}), got {canvas.shape}")
        # Average per cell (margin included), then blur by the gel kernel; the layers are
        # blurred as one stacked image, their margins keep them apart.
        m = self.margin
        cells = cv2.resize(
            canvas.reshape(k * self.height, self.width),
            (self.cols + 2 * m, k * (self.rows + 2 * m)),
            interpolation=cv2.INTER_AREA,
        )
        cells = cv2.GaussianBlur(
            cells, self._ksize, self._sigma_cells, borderType=cv2.BORDER_CONSTANT
        ).reshape(k, self.rows + 2 * m, self.cols + 2 * m)
        out = cells[:, m : m + self.rows, m : m + self.cols]
        return np.maximum(out, 0.0)
