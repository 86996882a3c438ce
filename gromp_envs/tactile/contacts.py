"""Reading gel-pad contacts from MuJoCo and splatting them into a pressure map.

:func:`read_pad_contacts` collects every active contact of the pad geoms, expressed in each
pad's gel site frame (millimetres; ``u, v`` in the gel plane, ``n`` along the inward normal),
with its normal force as :func:`mujoco.mj_contactForce` gives it; :class:`PadContactReader` does
the same for fixed pads every step (the sensor's hot path).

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
from math import ceil, floor, hypot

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
    ``mj_forward``). To read the same pads every step, build a :class:`PadContactReader` once.

    Args:
        model: The MuJoCo model.
        data: The MuJoCo data.
        pad_geoms: Geom ids of the gel pads.
        sites: Site ids of their gel frames (x = u, y = v, z = inward normal), same order.

    Returns:
        One :class:`PadContacts` per pad; forces below :data:`MIN_CONTACT_FORCE_N` are dropped.
    """
    return PadContactReader(model, pad_geoms, sites)(data)


class PadContactReader:
    """Reads the contacts of fixed pad geoms every step (:func:`read_pad_contacts`, cached).

    The geom-to-pad lookup is built once, and all pads are read with one set of array
    operations over the contact list.

    Args:
        model: The MuJoCo model.
        pad_geoms: Geom ids of the gel pads (distinct).
        sites: Site ids of their gel frames, same order.

    Example:
        >>> from gromp_envs.tactile.scene import PressScene
        >>> scene = PressScene()
        >>> scene.step(20)
        >>> m = scene.model
        >>> reader = PadContactReader(m, (m.geom("left_pad").id, m.geom("right_pad").id),
        ...                           (m.site("left_gel").id, m.site("right_gel").id))
        >>> [round(float(c.normal_force.sum()), 2) for c in reader(scene.data)]
        [10.0, 10.0]
    """

    def __init__(
        self, model: mujoco.MjModel, pad_geoms: tuple[int, ...], sites: tuple[int, ...]
    ) -> None:
        if len(pad_geoms) != len(sites):
            raise ValueError(f"need one site per pad geom, got {len(pad_geoms)} and {len(sites)}")
        pads = [int(g) for g in pad_geoms]
        if len(set(pads)) != len(pads):
            raise ValueError(f"pad geoms must be distinct, got {pads}")
        if not 1 <= len(pads) <= 16:
            raise ValueError(f"need 1 to 16 pads, got {len(pads)}")
        for g in pads:
            if not 0 <= g < model.ngeom:
                raise ValueError(f"geom id {g} out of range (model has {model.ngeom} geoms)")
        self.model = model
        self.pad_geoms = tuple(pads)
        self.sites = tuple(int(s) for s in sites)
        self._site_index = np.array(self.sites, dtype=np.int64)
        self._pad_index = np.array(pads, dtype=np.int64)
        # Bit flag of every geom (1 << pad index; 0: not a pad), one more entry for geom -1,
        # and the pad index of every sum of two flags (-1: no pad, -2: two pads).
        self._flag = np.zeros(model.ngeom + 1, dtype=np.int64)
        self._flag[pads] = 1 << np.arange(len(pads))
        self._pad_of_code = np.full(1 << len(pads), -2, dtype=np.int64)
        self._pad_of_code[0] = -1
        self._pad_of_code[1 << np.arange(len(pads))] = np.arange(len(pads))
        self._bounds = np.arange(len(pads) + 1)
        self._bodyid = model.geom_bodyid.astype(np.int64)

    def __call__(self, data: mujoco.MjData) -> list[PadContacts]:
        """One :class:`PadContacts` per pad, as :func:`read_pad_contacts` returns them."""
        npad = len(self.pad_geoms)
        if data.ncon == 0:
            return [PadContacts.empty() for _ in range(npad)]
        con = data.contact
        geoms = con.geom
        flags = self._flag[geoms]
        pad_of = self._pad_of_code[flags[:, 0] + flags[:, 1]]
        idx = np.flatnonzero((pad_of != -1) & (con.exclude == 0) & (con.efc_address >= 0))
        if idx.size == 0:
            return [PadContacts.empty() for _ in range(npad)]
        pad_of = pad_of[idx]
        if pad_of.min() < 0:  # a pad touching another pad: counted for both pads
            return self._per_pad(data)
        force = contact_normal_forces(self.model, data, idx)
        if force.min() <= MIN_CONTACT_FORCE_N:
            keep = force > MIN_CONTACT_FORCE_N
            idx, force, pad_of = idx[keep], force[keep], pad_of[keep]
        if npad > 1 and (pad_of[1:] < pad_of[:-1]).any():  # group by pad, keeping the order
            order = np.argsort(pad_of, kind="stable")
            idx, force, pad_of = idx[order], force[order], pad_of[order]
        # The other geom of each pair: the pair's sum minus the pad.
        other = geoms[idx].sum(axis=1, dtype=np.int64) - self._pad_index[pad_of]
        body = self._bodyid[other]
        frict = con.friction[idx, 0].astype(np.float64, copy=False)
        site = self._site_index[pad_of]
        rel = con.pos[idx] - data.site_xpos[site]
        R = data.site_xmat[site].reshape(-1, 3, 3)
        local = np.matmul(rel[:, None, :], R)[:, 0] * 1000.0
        bounds = np.searchsorted(pad_of, self._bounds).tolist()
        out = []
        for k in range(npad):
            a, b = bounds[k], bounds[k + 1]
            if a == b:
                out.append(PadContacts.empty())
                continue
            out.append(
                PadContacts(
                    uv_mm=local[a:b, :2],
                    normal_mm=local[a:b, 2],
                    normal_force=force[a:b],
                    friction=frict[a:b],
                    geom=other[a:b],
                    body=body[a:b],
                )
            )
        return out

    def _per_pad(self, data: mujoco.MjData) -> list[PadContacts]:
        """Pad by pad (contacts between two pads belong to both)."""
        con = data.contact
        geoms = con.geom
        g0, g1 = geoms[:, 0], geoms[:, 1]
        active = (con.exclude == 0) & (con.efc_address >= 0)
        out = []
        for pad, site in zip(self.pad_geoms, self.sites):
            idx = np.flatnonzero(((g0 == pad) | (g1 == pad)) & active)
            if idx.size:
                force = contact_normal_forces(self.model, data, idx)
                keep = force > MIN_CONTACT_FORCE_N
                idx, force = idx[keep], force[keep]
            if idx.size == 0:
                out.append(PadContacts.empty())
                continue
            pair = geoms[idx]
            other = np.where(pair[:, 0] == pad, pair[:, 1], pair[:, 0]).astype(np.int64)
            R = data.site_xmat[site].reshape(3, 3)
            local = ((con.pos[idx] - data.site_xpos[site]) @ R) * 1000.0
            out.append(
                PadContacts(
                    uv_mm=local[:, :2],
                    normal_mm=local[:, 2],
                    normal_force=force,
                    friction=con.friction[idx, 0].astype(np.float64),
                    geom=other,
                    body=self._bodyid[other],
                )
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
        return efc[adr].astype(np.float64, copy=False)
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
        hull = cv2.convexHull(p.astype(np.float32)).reshape(-1, 2).astype(np.float64)
        if hull.shape[0] >= 3:
            pts = hull.tolist()
            area2 = _area2(pts)
            xs = [q[0] for q in pts]
            ys = [q[1] for q in pts]
            scale = max(max(xs) - min(xs), max(ys) - min(ys), 1e-12)
            if abs(area2) > 1e-9 * scale * scale:
                return hull if area2 > 0 else hull[::-1].copy()
        p = hull if hull.shape[0] >= 2 else p
    # Points, or collinear: the two points farthest apart.
    d2 = np.sum((p[:, None, :] - p[None, :, :]) ** 2, axis=-1)
    i, j = np.unravel_index(np.argmax(d2), d2.shape)
    if d2[i, j] <= 1e-18:
        return p[:1].copy()
    return p[[i, j]].copy()


def _area2(pts: list[list[float]]) -> float:
    """Twice the signed area of a polygon given as ``[[x, y], ...]`` (positive when
    counter-clockwise; a handful of vertices: plain floats beat numpy calls here)."""
    n = len(pts)
    acc = 0.0
    for i in range(n):
        x0, y0 = pts[i - 1]
        x1, y1 = pts[i]
        acc += x0 * y1 - x1 * y0
    return acc


def _inset(poly: list[list[float]], d: float) -> list[list[float]]:
    """Counter-clockwise convex polygon offset inwards by ``d`` (unchanged if that collapses)."""
    pts = poly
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
        out.append([pts[i][0] + d * (ax + bx) / denom, pts[i][1] + d * (ay + by) / denom])
    return out if _area2(out) > 0 else poly


def _plane_fit(pts: NDArray[np.float64], f: NDArray[np.float64]) -> tuple[float, float, float]:
    """Least-squares plane ``f ~ c0 + c1 u + c2 v`` through >= 3 non-collinear points.

    Closed form of the normal equations in centred coordinates (well conditioned, a 2 x 2
    solve); equals ``np.linalg.lstsq([1, u, v], f)`` to rounding.
    """
    uv = pts.tolist()
    fl = f.tolist()
    n = len(fl)
    mu = sum(p[0] for p in uv) / n
    mv = sum(p[1] for p in uv) / n
    mf = sum(fl) / n
    suu = suv = svv = suf = svf = 0.0
    for (u, v), w in zip(uv, fl):
        du, dv, dw = u - mu, v - mv, w - mf
        suu += du * du
        suv += du * dv
        svv += dv * dv
        suf += du * dw
        svf += dv * dw
    det = suu * svv - suv * suv
    if not det > 1e-12 * (suu * svv):  # (nearly) collinear points: minimum-norm solution
        A = np.column_stack([np.ones(n), pts])
        c0, c1, c2 = np.linalg.lstsq(A, f, rcond=None)[0].tolist()
        return c0, c1, c2
    c1 = (svv * suf - suv * svf) / det
    c2 = (suu * svf - suv * suf) / det
    return mf - c1 * mu - c2 * mv, c1, c2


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
        self._inv_px = 1.0 / self.px_mm
        # Pixel-centre coordinates (mm) of the raster columns (u) and rows (v).
        self._u_px = self._u0 + (np.arange(self.width) + 0.5) * self.px_mm
        self._v_px = self._v0 + (np.arange(self.height) + 0.5) * self.px_mm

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
        # Plain floats for the handful of hull vertices (same arithmetic as to_pixels).
        inv, u0, v0 = self._inv_px, self._u0, self._v0
        xy = [[(x - u0) * inv - 0.5, (y - v0) * inv - 0.5] for x, y in hull.tolist()]
        xs = [q[0] for q in xy]
        ys = [q[1] for q in xy]
        lo0, lo1, hi0, hi1 = min(xs), min(ys), max(xs), max(ys)
        x0, y0 = max(floor(lo0) - 1, 0), max(floor(lo1) - 1, 0)
        x1 = min(ceil(hi0) + 2, self.width)
        y1 = min(ceil(hi1) + 2, self.height)
        if x0 >= x1 or y0 >= y1:
            return  # entirely outside the raster
        mask = np.zeros((y1 - y0, x1 - x0), dtype=np.float32)
        # OpenCV fills the pixels under the (rounded) outline inclusively, about one pixel
        # too many per direction: fill the outline offset inwards by half a pixel.
        one = 1 << _SHIFT
        pix = np.array(
            [[round((x - x0) * one), round((y - y0) * one)] for x, y in _inset(xy, 0.5)],
            dtype=np.int32,
        )
        cv2.fillConvexPoly(mask, pix, 1.0, cv2.LINE_8, _SHIFT)
        inside = lo0 >= 0 and lo1 >= 0 and hi0 <= self.width - 1 and hi1 <= self.height - 1
        fl = f.tolist()
        if len(fl) >= 3 and max(fl) - min(fl) > 1e-6 * total:
            # Linear force density fitted through the contact points (least squares), on the
            # pixel-centre coordinates of the bounding box: plane = a[col] + b[row].
            c0, c1, c2 = _plane_fit(pts, f)
            a = c0 + c1 * self._u_px[x0:x1]
            b = c2 * self._v_px[y0:y1]
            colsum = mask.sum(axis=0)  # exact: the mask is 0 / 1 and far below 2**24 pixels
            rowsum = mask.sum(axis=1)
            area_px = float(colsum.sum())
            mean = (float(a @ colsum) + float(b @ rowsum)) / max(area_px, 1.0)
            if mean > 0:
                # The plane is linear: its extremes over the box are at the corners.
                a0, a1, b0, b1 = float(a[0]), float(a[-1]), float(b[0]), float(b[-1])
                low = (min(a0, a1) + min(b0, b1)) / mean
                high = (max(a0, a1) + max(b0, b1)) / mean
                if low >= MIN_PLANE_FRACTION and high <= 1 / MIN_PLANE_FRACTION:
                    # No clipping: the modulated mask sums to the unmodulated area (the plane's
                    # mean over the mask is ``mean``), so scale the plane once and add it.
                    drawn = area_px * self._px_area if inside else 0.0
                    denom = drawn if drawn > 0 else max(0.5 * abs(_area2(hull.tolist())), 1e-12)
                    k = 1000.0 * total / (denom * mean)
                    ak = (a * k).astype(np.float32)
                    bk = (b * k).astype(np.float32)
                    canvas[y0:y1, x0:x1] += mask * (ak[None, :] + bk[:, None])
                    return
                plane = a[None, :] + b[:, None]
                plane /= mean
                np.clip(plane, MIN_PLANE_FRACTION, 1 / MIN_PLANE_FRACTION, out=plane)
                mask *= plane.astype(np.float32)
        # Normalise by the rasterised area when the hull is fully drawn (exact total force),
        # else by the true area (the part outside the raster is not felt).
        drawn = float(mask.sum()) * self._px_area if inside else 0.0
        denom = drawn if drawn > 0 else max(0.5 * abs(_area2(hull.tolist())), 1e-12)
        mask *= np.float32(1000.0 * total / denom)
        canvas[y0:y1, x0:x1] += mask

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
