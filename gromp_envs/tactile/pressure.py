"""Pressure maps of the gel pads: contact patches rasterised, then averaged over the gel cells.

:class:`PressureRaster` turns the pad contacts read by :mod:`gromp_envs.tactile.contacts` into
per-cell normal pressure (kPa). MuJoCo describes a flat face-on-face contact by the corners of
the overlap polygon and a curved or edge contact by one or two points, so all contacts of one
geom pair are read as one convex *patch*. A patch's force is spread evenly over the raster
pixels whose centres fall inside its convex hull, weighted by a plane fitted through the
per-contact forces (a tilted object presses harder on one side); a point or segment patch is
splatted along its extent instead. The raster is 4x finer than the gel grid and has a margin
around the active area, so contacts just outside it still load the border cells; it is averaged
per cell and blurred by a Gaussian of width ``sigma`` (the gel spreading the load). The loops
over patches and pixels are the compiled kernels below: :func:`raster_patches` and
:func:`raster_to_cells`, with their helpers :func:`hull_indices` and :func:`plane_fit`.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_envs.tactile.compile import njit as _jit
from gromp_envs.tactile.gel import CELL_PITCH_MM, GRID_COLS, GRID_ROWS

#: Lower clip of the force-plane modulation, as a fraction of the patch mean.
MIN_PLANE_FRACTION = 0.2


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
        self._kernel = cv2.getGaussianKernel(k, self._sigma_cells).ravel()
        #: The raster's geometry and blur kernel as :func:`~.kernels.sensor_update` takes them.
        self.kernel_args = (
            self._u0,
            self._v0,
            self.px_mm,
            MIN_PLANE_FRACTION,
            self.upsample,
            self.margin,
            self._kernel,
        )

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
        """:meth:`add_patch` without input validation."""
        self.add_patches(canvas, pts, f, np.zeros(pts.shape[0], dtype=np.int64))

    def add_patches(
        self,
        canvas: NDArray[np.float32],
        points_uv: NDArray[np.float64],
        forces: NDArray[np.float64],
        patch: NDArray[np.int64],
    ) -> None:
        """Add several convex patches at once (the sensor's hot path; inputs not validated).

        Args:
            canvas: One ``(H, W)`` float32 layer of :meth:`new_canvas` (modified in place).
            points_uv: ``(n, 2)`` float64 contact points (mm).
            forces: ``(n,)`` float64 normal forces (N, >= 0).
            patch: ``(n,)`` int64 patch id of each contact (e.g. the other geom of the pair):
                contacts sharing an id form one patch.
        """
        raster_patches(
            canvas,
            np.ascontiguousarray(points_uv, dtype=np.float64),
            np.ascontiguousarray(forces, dtype=np.float64),
            np.ascontiguousarray(patch, dtype=np.int64),
            self._u0,
            self._v0,
            self.px_mm,
            MIN_PLANE_FRACTION,
        )

    def to_cells(self, canvas: NDArray[np.float32]) -> NDArray[np.float32]:
        """Blur a ``(k, H, W)`` raster by the gel kernel and average it per cell.

        Returns:
            ``(k, rows, cols)`` float32 pressure (kPa) of the active area.
        """
        k = canvas.shape[0]
        if canvas.shape[1:] != (self.height, self.width):
            raise ValueError(f"canvas must be (k, {self.height}, {self.width}), got {canvas.shape}")
        out = np.empty((k, self.rows, self.cols), dtype=np.float32)
        self.to_cells_into(np.ascontiguousarray(canvas, dtype=np.float32), out)
        return out

    def to_cells_into(self, canvas: NDArray[np.float32], out: NDArray[np.float32]) -> None:
        """:meth:`to_cells` into ``out`` ``(k, rows, cols)`` float32, without input checks."""
        # Average per cell (margin included), then blur by the gel kernel (both linear).
        raster_to_cells(canvas, self.upsample, self.margin, self._kernel, out)


# ------------------------------------------------------------------ compiled kernels
@_jit
def hull_indices(x, y):
    """Convex hull (monotone chain) of points ``(x, y)``: index array, counter-clockwise,
    collinear points dropped; one index for coincident points, two for collinear ones."""
    n = x.shape[0]
    order = np.arange(n)
    for a in range(1, n):  # insertion sort by (x, y): a handful of points
        b = a
        while b > 0 and (
            x[order[b - 1]] > x[order[b]]
            or (x[order[b - 1]] == x[order[b]] and y[order[b - 1]] > y[order[b]])
        ):
            order[b - 1], order[b] = order[b], order[b - 1]
            b -= 1
    hull = np.empty(2 * n + 1, np.int64)
    h = 0
    for half in range(2):
        base = h
        for t in range(n):
            i = order[t] if half == 0 else order[n - 1 - t]
            while h >= base + 2:
                o, a = hull[h - 2], hull[h - 1]
                cross = (x[a] - x[o]) * (y[i] - y[o]) - (y[a] - y[o]) * (x[i] - x[o])
                if cross > 0:
                    break
                h -= 1
            hull[h] = i
            h += 1
        h -= 1  # the last point of each half starts the other one
    if h < 1:
        h = 1
    if h == 2 and x[hull[0]] == x[hull[1]] and y[hull[0]] == y[hull[1]]:
        h = 1
    return hull[:h].copy()


@_jit
def _deposit(canvas, px, py, value):
    """Bilinear deposit of ``value`` at continuous raster position ``(px, py)``."""
    H, W = canvas.shape
    ix = math.floor(px)
    iy = math.floor(py)
    fx = px - ix
    fy = py - iy
    for dy in range(2):
        cy = iy + dy
        if cy < 0 or cy >= H:
            continue
        wy = fy if dy else 1.0 - fy
        for dx in range(2):
            cx = ix + dx
            if cx < 0 or cx >= W:
                continue
            wx = fx if dx else 1.0 - fx
            canvas[cy, cx] += np.float32(value * wx * wy)


@_jit
def _line(canvas, ax, ay, bx, by, total_kpa_px):
    """``n`` equal point loads spread along the segment ``a -> b`` (raster coordinates)."""
    length = math.hypot(bx - ax, by - ay)
    n = int(math.ceil(length)) + 1
    value = total_kpa_px / n
    for k in range(n):
        s = k / (n - 1) if n > 1 else 0.0
        _deposit(canvas, ax + s * (bx - ax), ay + s * (by - ay), value)


@_jit
def _patch(canvas, u, v, f, u0, v0, px_mm, min_fraction):
    """One convex contact patch (its points ``u, v`` in mm, forces ``f``) into ``canvas``."""
    H, W = canvas.shape
    n = u.shape[0]
    total = 0.0
    fmin = np.inf
    fmax = -np.inf
    for i in range(n):
        total += f[i]
        fmin = min(fmin, f[i])
        fmax = max(fmax, f[i])
    if not total > 0:
        return
    inv = 1.0 / px_mm
    px_area = px_mm * px_mm
    scale_kpa = 1000.0 * total  # N / mm^2 -> kPa, times the total force
    hull = hull_indices(u, v)
    h = hull.shape[0]
    area2 = 0.0
    umin = vmin = np.inf
    umax = vmax = -np.inf
    for a in range(h):
        i, j = hull[a - 1], hull[a]
        area2 += u[i] * v[j] - u[j] * v[i]
        umin, umax = min(umin, u[j]), max(umax, u[j])
        vmin, vmax = min(vmin, v[j]), max(vmax, v[j])
    extent = max(umax - umin, vmax - vmin, 1e-12)
    if h < 3 or not area2 > 1e-9 * extent * extent:
        # A point or a line contact: splat along its extent.
        if h == 1 or (umax - umin) ** 2 + (vmax - vmin) ** 2 <= 1e-18:
            i = hull[0]
            _deposit(canvas, (u[i] - u0) * inv - 0.5, (v[i] - v0) * inv - 0.5, scale_kpa / px_area)
            return
        best, bi, bj = -1.0, 0, 0  # the two hull points farthest apart
        for a in range(h):
            for b in range(a + 1, h):
                d2 = (u[hull[a]] - u[hull[b]]) ** 2 + (v[hull[a]] - v[hull[b]]) ** 2
                if d2 > best:
                    best, bi, bj = d2, hull[a], hull[b]
        _line(
            canvas,
            (u[bi] - u0) * inv - 0.5,
            (v[bi] - v0) * inv - 0.5,
            (u[bj] - u0) * inv - 0.5,
            (v[bj] - v0) * inv - 0.5,
            scale_kpa / px_area,
        )
        return
    # Polygon: the pixels whose centres lie in the hull, bounding box first.
    hx = np.empty(h)
    hy = np.empty(h)
    for a in range(h):
        hx[a] = (u[hull[a]] - u0) * inv - 0.5
        hy[a] = (v[hull[a]] - v0) * inv - 0.5
    lox = hix = hx[0]
    loy = hiy = hy[0]
    for a in range(1, h):
        lox, hix = min(lox, hx[a]), max(hix, hx[a])
        loy, hiy = min(loy, hy[a]), max(hiy, hy[a])
    x0 = max(math.floor(lox), 0)
    y0 = max(math.floor(loy), 0)
    x1 = min(math.ceil(hix) + 1, W)
    y1 = min(math.ceil(hiy) + 1, H)
    if x0 >= x1 or y0 >= y1:
        return  # entirely outside the raster
    inside = lox >= 0 and loy >= 0 and hix <= W - 1 and hiy <= H - 1
    # Linear force density fitted through the contact points, when the forces differ: a tilted
    # object presses harder on one side.
    plane = False
    c0 = c1 = c2 = 0.0
    if n >= 3 and fmax - fmin > 1e-6 * total:
        plane, c0, c1, c2 = plane_fit(u, v, f)
    # Covered columns of every row (half-open spans), then the plane's mean over them (in
    # closed form per row: the plane is linear along it).
    span_lo = np.zeros(y1 - y0, np.int64)
    span_hi = np.zeros(y1 - y0, np.int64)
    count = 0
    acc = 0.0
    wmin, wmax = np.inf, -np.inf  # the plane's extremes over the covered pixels
    for r in range(y0, y1):
        lo, hi = _row_span(hx, hy, r)
        lo, hi = max(lo, x0), min(hi, x1)
        if hi <= lo:
            continue
        span_lo[r - y0], span_hi[r - y0] = lo, hi
        n_row = hi - lo
        count += n_row
        if plane:
            base = c0 + c2 * (v0 + (r + 0.5) * px_mm) + c1 * u0
            acc += n_row * base + c1 * px_mm * 0.5 * n_row * (lo + hi)
            first, last = base + c1 * (lo + 0.5) * px_mm, base + c1 * (hi - 0.5) * px_mm
            wmin, wmax = min(wmin, first, last), max(wmax, first, last)
    if count == 0:  # covers no pixel centre: a point load at its vertex centroid
        _deposit(canvas, np.sum(hx) / h, np.sum(hy) / h, scale_kpa / px_area)
        return
    mean = acc / count if plane else 1.0
    modulate = plane and mean > 0
    hi_fraction = 1.0 / min_fraction
    clip = modulate and (wmin / mean < min_fraction or wmax / mean > hi_fraction)
    # The modulated area, to normalise to the exact total force (without clipping the plane's
    # mean over the pixels is ``mean``: the weights sum to the pixel count).
    weight_sum = float(count)
    if clip:
        weight_sum = 0.0
        for r in range(y0, y1):
            a, b = _row_weights(r, c0, c1, c2, u0, v0, px_mm, mean)
            for c in range(span_lo[r - y0], span_hi[r - y0]):
                weight_sum += min(max(a + b * c, min_fraction), hi_fraction)
    if inside:
        k = scale_kpa / (weight_sum * px_area)
    else:  # partly outside the raster: the part outside is not felt
        k = scale_kpa / max(0.5 * area2, 1e-12)
    for r in range(y0, y1):
        row = canvas[r]
        lo, hi = span_lo[r - y0], span_hi[r - y0]
        if not modulate:
            value = np.float32(k)
            for c in range(lo, hi):
                row[c] += value
            continue
        a, b = _row_weights(r, c0, c1, c2, u0, v0, px_mm, mean)
        for c in range(lo, hi):
            w = a + b * c
            if clip:
                w = min(max(w, min_fraction), hi_fraction)
            row[c] += np.float32(w * k)


@_jit
def _row_weights(r, c0, c1, c2, u0, v0, px_mm, mean):
    """``(a, b)``: the force plane over the mean at raster row ``r`` is ``a + b c`` along the
    columns ``c`` (pixel centres at ``u0 + (c + 0.5) px_mm``, ``v0 + (r + 0.5) px_mm``)."""
    a = (c0 + c2 * (v0 + (r + 0.5) * px_mm) + c1 * (u0 + 0.5 * px_mm)) / mean
    return a, c1 * px_mm / mean


@_jit
def plane_fit(u, v, f):
    """Least-squares plane ``f ~ c0 + c1 u + c2 v`` through points ``(u, v)``.

    Closed form of the normal equations in centred coordinates (a 2 x 2 solve). Returns
    ``(ok, c0, c1, c2)``; ``ok`` is False for (nearly) collinear points.
    """
    n = u.shape[0]
    mu = mv = mf = 0.0
    for i in range(n):
        mu += u[i]
        mv += v[i]
        mf += f[i]
    mu /= n
    mv /= n
    mf /= n
    suu = suv = svv = suf = svf = 0.0
    for i in range(n):
        du, dv, dw = u[i] - mu, v[i] - mv, f[i] - mf
        suu += du * du
        suv += du * dv
        svv += dv * dv
        suf += du * dw
        svf += dv * dw
    det = suu * svv - suv * suv
    if not det > 1e-12 * (suu * svv):
        return False, 0.0, 0.0, 0.0
    c1 = (svv * suf - suv * svf) / det
    c2 = (suu * svf - suv * suf) / det
    return True, mf - c1 * mu - c2 * mv, c1, c2


@_jit
def _row_span(hx, hy, r):
    """Columns ``[lo, hi)`` of the integer points of row ``r`` inside the counter-clockwise
    convex polygon ``hx, hy`` (on the boundary counts as inside)."""
    h = hx.shape[0]
    left = -np.inf
    right = np.inf
    for a in range(h):
        b = a + 1 if a + 1 < h else 0
        ex, ey = hx[b] - hx[a], hy[b] - hy[a]
        # inside edge a -> b: ex (r - ya) - ey (c - xa) >= 0
        if ey > 0:
            right = min(right, hx[a] + ex * (r - hy[a]) / ey)
        elif ey < 0:
            left = max(left, hx[a] + ex * (r - hy[a]) / ey)
        elif ex * (r - hy[a]) < 0:
            return 0, 0
    if not left <= right:
        return 0, 0
    return math.ceil(left), math.floor(right) + 1


@_jit
def raster_patches(canvas, uv, force, group, u0, v0, px_mm, min_fraction):
    """Add the contact patches ``uv`` (mm), ``force`` (N) to ``canvas``, one per ``group`` id.

    Each group (the contacts of one geom pair) is one convex patch: its force spread uniformly
    over the pixels whose centres lie in its convex hull, modulated by the plane fitted through
    the contact forces (clipped to ``[min_fraction, 1 / min_fraction]`` of its mean) and
    normalised to the exact total when the hull lies inside the raster. Points and collinear
    patches are splatted bilinearly along their extent. Raster pixel ``(r, c)`` is centred at
    ``(u0 + (c + 0.5) px_mm, v0 + (r + 0.5) px_mm)``; values are kPa.
    """
    n = uv.shape[0]
    done = np.zeros(n, np.bool_)
    sel = np.empty(n, np.int64)
    for a in range(n):
        if done[a]:
            continue
        m = 0
        for b in range(a, n):
            if not done[b] and group[b] == group[a]:
                sel[m] = b
                m += 1
                done[b] = True
        u = np.empty(m)
        v = np.empty(m)
        f = np.empty(m)
        for t in range(m):
            u[t] = uv[sel[t], 0]
            v[t] = uv[sel[t], 1]
            f[t] = force[sel[t]]
        _patch(canvas, u, v, f, u0, v0, px_mm, min_fraction)


@_jit
def raster_to_cells(canvas, upsample, margin, kernel, out):
    """Per-cell pressure of ``(k, H, W)`` raster layers into ``out`` ``(k, rows, cols)``.

    Each layer is averaged over ``upsample x upsample`` pixel blocks (the margin cells
    included), blurred by the separable odd ``kernel`` (zero outside the raster), cropped by
    ``margin`` cells and clipped at zero.
    """
    nlayer, H, W = canvas.shape
    R, C = H // upsample, W // upsample
    rows, cols = out.shape[1], out.shape[2]
    rad = kernel.shape[0] // 2
    inv = 1.0 / (upsample * upsample)
    cells = np.empty((R, C))
    tmp = np.empty((R, C))
    for layer in range(nlayer):
        for i in range(R):
            for j in range(C):
                acc = 0.0
                for y in range(i * upsample, (i + 1) * upsample):
                    row = canvas[layer, y]
                    for x in range(j * upsample, (j + 1) * upsample):
                        acc += row[x]
                cells[i, j] = acc * inv
        for i in range(R):
            for j in range(C):
                acc = 0.0
                for t in range(kernel.shape[0]):
                    jj = j + t - rad
                    if 0 <= jj < C:
                        acc += kernel[t] * cells[i, jj]
                tmp[i, j] = acc
        for i in range(rows):
            for j in range(cols):
                acc = 0.0
                for t in range(kernel.shape[0]):
                    ii = i + margin + t - rad
                    if 0 <= ii < R:
                        acc += kernel[t] * tmp[ii, j + margin]
                out[layer, i, j] = max(acc, 0.0)
