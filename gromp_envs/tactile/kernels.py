"""Compiled inner loops of the tactile sensor (numba).

The sensor runs once per control step on a handful of contacts and two small images, so its
cost is the per-call overhead of many small numpy/OpenCV operations rather than arithmetic.
These kernels do the per-contact and per-pixel work in one compiled call each:

* :func:`gather_pad_contacts`: the active contacts of the pad geoms, their normal forces from
  ``efc_force`` and their positions in each pad's gel frame (used by
  :class:`~gromp_envs.tactile.contacts.PadContactReader`);
* :func:`raster_patches`: contact patches splatted into a pressure raster (used by
  :class:`~gromp_envs.tactile.contacts.PressureRaster`);
* :func:`gel_maps` and :func:`compose_gel`: a raw gel image (grey and optionally RGB) from a
  displacement field and a pressure map, around OpenCV's texture remap (used by
  :class:`~gromp_envs.tactile.render.GelRenderer`).

They are pure functions of their arguments (outputs are written into arrays the caller passes),
compiled on first use and cached on disk next to this file (``cache=True``). They take no
input checks: the wrapping classes validate.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_jit = numba.njit(cache=True, nogil=True)


# ----------------------------------------------------------------------------- contacts
@_jit
def gather_pad_contacts(
    contacts, efc_force, elliptic, pad_of_geom, site_ids, geom_bodyid, min_force,
    site_xpos, site_xmat,
):  # fmt: skip
    """Active contacts of every pad, grouped by pad (contact order kept within a pad).

    ``contacts`` is ``(geom, exclude, efc_address, dim, pos, friction)`` of ``data.contact``
    (:meth:`~gromp_envs.tactile.contacts.PadContactReader.contact_inputs` gives the arguments
    up to ``min_force``). A contact between two pads belongs to both. Returns ``(start, local,
    force, frict, other, body)``: pad ``k`` owns rows ``start[k]:start[k + 1]``; ``local`` is
    ``(m, 3)`` position in the pad's site frame (mm), then the normal force (N), the sliding
    friction, and the other geom of the pair and its body.
    """
    geom, exclude, efc_address, dim, pos, friction = contacts
    ncon = geom.shape[0]
    npad = site_ids.shape[0]
    ngeom = pad_of_geom.shape[0]
    counts = np.zeros(npad, np.int64)
    forces = np.zeros(ncon)
    for i in range(ncon):
        g0, g1 = geom[i, 0], geom[i, 1]
        p0 = pad_of_geom[g0] if 0 <= g0 < ngeom else -1
        p1 = pad_of_geom[g1] if 0 <= g1 < ngeom else -1
        if (p0 < 0 and p1 < 0) or exclude[i] != 0 or efc_address[i] < 0:
            continue
        adr = efc_address[i]
        if elliptic or dim[i] == 1:
            f = efc_force[adr]
        else:  # pyramidal cone: the normal force is the sum of the pyramid-edge forces
            f = 0.0
            for e in range(2 * (dim[i] - 1)):
                f += efc_force[adr + e]
        forces[i] = f
        if f > min_force:
            if p0 >= 0:
                counts[p0] += 1
            if p1 >= 0:
                counts[p1] += 1
    start = np.zeros(npad + 1, np.int64)
    for k in range(npad):
        start[k + 1] = start[k] + counts[k]
    total = start[npad]
    fill = start[:npad].copy()
    local = np.empty((total, 3))
    force = np.empty(total)
    frict = np.empty(total)
    other = np.empty(total, np.int64)
    body = np.empty(total, np.int64)
    for i in range(ncon):
        f = forces[i]
        if not f > min_force:
            continue
        for side in range(2):
            g = geom[i, side]
            k = pad_of_geom[g] if 0 <= g < ngeom else -1
            if k < 0:
                continue
            j = fill[k]
            fill[k] += 1
            s = site_ids[k]
            dx = pos[i, 0] - site_xpos[s, 0]
            dy = pos[i, 1] - site_xpos[s, 1]
            dz = pos[i, 2] - site_xpos[s, 2]
            for c in range(3):  # rel @ R, R row-major
                local[j, c] = (
                    dx * site_xmat[s, c] + dy * site_xmat[s, 3 + c] + dz * site_xmat[s, 6 + c]
                ) * 1000.0
            o = geom[i, 1 - side]
            force[j] = f
            frict[j] = friction[i, 0]
            other[j] = o
            body[j] = geom_bodyid[o] if o >= 0 else -1
    return start, local, force, frict, other, body


# ----------------------------------------------------------------------------- raster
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


# ----------------------------------------------------------------------------- render
@_jit
def _bilinear_index(dst, n_src, ratio):
    """Source index and weight of output sample ``dst`` when upsampling ``n_src`` samples by
    ``ratio`` (pixel-centre aligned, borders replicated; as ``cv2.resize`` INTER_LINEAR)."""
    s = (dst + 0.5) / ratio - 0.5
    i0 = math.floor(s)
    w = s - i0
    if i0 < 0:
        i0, w = 0, 0.0
    if i0 >= n_src - 1:
        i0, w = n_src - 1, 0.0
    i1 = min(i0 + 1, n_src - 1)
    return i0, i1, w


@_jit
def gel_maps(
    margin, mm_per_px, max_shift_mm, displacement, pressure, illum, half_pressure, colors,
    map_x, map_y, light,
):  # fmt: skip
    """Per-pixel texture coordinates and light of one gel image (the dots are then sampled with
    ``cv2.remap(texture, map_x, map_y)`` and multiplied by the light, see :func:`compose_gel`).

    Per cell: the contact "height" ``h = p / (p + half_pressure)``, its central-difference
    slopes ``(dh/du, dh/dv) / 2`` (borders replicated) and the light ``illum + colors[0] h +
    colors[1] dh/du + colors[2] dh/dv`` (RGB). Per pixel, upsampled bilinearly: the light into
    ``light`` ``(C, H, W)`` (grey with the ``colors[3]`` luma weights, then the RGB channels when
    ``C == 4``), and the texture coordinates ``map_x, map_y`` ``(H, W)``: the pixel minus the
    displacement (clipped to ``max_shift_mm`` per cell), in texture pixels with the texture's
    ``margin`` (the dot at rest position ``x`` shows at ``x + d(x)``).
    """
    rows, cols = pressure.shape
    H, W = map_x.shape
    nlight = light.shape[0]
    nch = 2 + nlight
    hgt = np.empty((rows, cols))
    for i in range(rows):
        for j in range(cols):
            p = pressure[i, j]
            hgt[i, j] = p / (p + half_pressure)
    inv = 1.0 / mm_per_px
    cells = np.empty((nch, rows, cols), np.float32)  # (-du, -dv) in px, grey light[, r, g, b]
    rgb = np.empty(3)
    for i in range(rows):
        for j in range(cols):
            gu = 0.5 * (hgt[i, min(j + 1, cols - 1)] - hgt[i, max(j - 1, 0)])
            gv = 0.5 * (hgt[min(i + 1, rows - 1), j] - hgt[max(i - 1, 0), j])
            for ch in range(3):
                rgb[ch] = (
                    illum[i, j, ch]
                    + colors[0, ch] * hgt[i, j]
                    + colors[1, ch] * gu
                    + colors[2, ch] * gv
                )
            du = min(max(displacement[i, j, 0], -max_shift_mm), max_shift_mm)
            dv = min(max(displacement[i, j, 1], -max_shift_mm), max_shift_mm)
            cells[0, i, j] = -du * inv
            cells[1, i, j] = -dv * inv
            cells[2, i, j] = colors[3, 0] * rgb[0] + colors[3, 1] * rgb[1] + colors[3, 2] * rgb[2]
            if nlight == 4:
                for ch in range(3):
                    cells[3 + ch, i, j] = rgb[ch]
    # Separable bilinear upsampling (pixel-centre aligned, borders replicated, as cv2.resize's
    # INTER_LINEAR), columns first.
    wide = np.empty((nch, rows, W), np.float32)
    for c in range(W):
        j0, j1, wc = _bilinear_index(c, cols, W / cols)
        a, b = np.float32(1.0 - wc), np.float32(wc)
        for ch in range(nch):
            for i in range(rows):
                wide[ch, i, c] = a * cells[ch, i, j0] + b * cells[ch, i, j1]
    col = np.arange(W).astype(np.float32) + np.float32(margin)
    for r in range(H):
        i0, i1, wr = _bilinear_index(r, rows, H / rows)
        a, b = np.float32(1.0 - wr), np.float32(wr)
        x0, x1 = wide[0, i0], wide[0, i1]
        y0, y1 = wide[1, i0], wide[1, i1]
        mx, my = map_x[r], map_y[r]
        base = np.float32(r + margin)
        for c in range(W):
            mx[c] = col[c] + a * x0[c] + b * x1[c]
            my[c] = base + a * y0[c] + b * y1[c]
        for ch in range(nlight):
            l0, l1, out = wide[2 + ch, i0], wide[2 + ch, i1], light[ch, r]
            for c in range(W):
                out[c] = a * l0[c] + b * l1[c]


@_jit
def compose_gel(dots, light, gray, rgb):
    """``gray = dots * light[0]`` and, unless ``rgb`` is empty, ``rgb[..., k] = dots *
    light[1 + k]``, rounded and saturated to uint8."""
    H, W = gray.shape
    for r in range(H):
        d, lg, g = dots[r], light[0, r], gray[r]
        for c in range(W):
            g[c] = min(max(round(d[c] * lg[c]), 0), 255)
    if rgb.shape[0] == H:
        for r in range(H):
            d = dots[r]
            for ch in range(3):
                lc = light[1 + ch, r]
                for c in range(W):
                    rgb[r, c, ch] = min(max(round(d[c] * lc[c]), 0), 255)


# ----------------------------------------------------------------------------- gel model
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


@_jit
def planar_motions(xpos0, xmat0, spos0, smat0, xpos1, xmat1, spos1, smat1, sites, bodies, out):
    """In-plane motion of each ``bodies[n]`` relative to the pad frame ``sites[n]`` between two
    states (world body/site positions and row-major rotations ``0`` before, ``1`` after).

    With ``R = Rs^T Rb`` and ``p = Rs^T e`` (``e`` = body origin minus site origin) the body
    pose in the pad frame, the motion is ``Rd = R1 R0^T``, ``td = p1 - Rd p0``, i.e.
    ``Rd = Rs1^T A Rs0`` and ``td = Rs1^T (e1 - A e0)`` with ``A = Rb1 Rb0^T``. Writes
    ``out[n] = (theta, du, dv)`` (rad, mm): the rotation about the pad normal and the in-plane
    translation.
    """
    A = np.empty((3, 3))
    for n in range(sites.shape[0]):
        s, b = sites[n], bodies[n]
        for i in range(3):
            for j in range(3):
                A[i, j] = (
                    xmat1[b, 3 * i] * xmat0[b, 3 * j]
                    + xmat1[b, 3 * i + 1] * xmat0[b, 3 * j + 1]
                    + xmat1[b, 3 * i + 2] * xmat0[b, 3 * j + 2]
                )
        e0x = xpos0[b, 0] - spos0[s, 0]
        e0y = xpos0[b, 1] - spos0[s, 1]
        e0z = xpos0[b, 2] - spos0[s, 2]
        w0 = xpos1[b, 0] - spos1[s, 0] - (A[0, 0] * e0x + A[0, 1] * e0y + A[0, 2] * e0z)
        w1 = xpos1[b, 1] - spos1[s, 1] - (A[1, 0] * e0x + A[1, 1] * e0y + A[1, 2] * e0z)
        w2 = xpos1[b, 2] - spos1[s, 2] - (A[2, 0] * e0x + A[2, 1] * e0y + A[2, 2] * e0z)
        # first two rows of Rs1^T: the columns u, v of the site rotation
        du = (smat1[s, 0] * w0 + smat1[s, 3] * w1 + smat1[s, 6] * w2) * 1000.0
        dv = (smat1[s, 1] * w0 + smat1[s, 4] * w1 + smat1[s, 7] * w2) * 1000.0
        d = np.zeros((2, 2))
        for i in range(2):
            # row i of B = Rs1^T A
            b0 = smat1[s, i] * A[0, 0] + smat1[s, 3 + i] * A[1, 0] + smat1[s, 6 + i] * A[2, 0]
            b1 = smat1[s, i] * A[0, 1] + smat1[s, 3 + i] * A[1, 1] + smat1[s, 6 + i] * A[2, 1]
            b2 = smat1[s, i] * A[0, 2] + smat1[s, 3 + i] * A[1, 2] + smat1[s, 6 + i] * A[2, 2]
            for j in range(2):  # (B Rs0)[i, j]
                d[i, j] = b0 * smat0[s, j] + b1 * smat0[s, 3 + j] + b2 * smat0[s, 6 + j]
        out[n, 0] = math.atan2(d[1, 0] - d[0, 1], d[0, 0] + d[1, 1])
        out[n, 1] = du
        out[n, 2] = dv


@_jit
def gel_step(
    state, centers, motion_of_cell, motions, pressure, friction, stiffness, max_disp, min_p,
    spread, field, shear,
):  # fmt: skip
    """One stick-slip step of both gels, then their smoothed displacement.

    Every cell of finger ``k`` follows the in-plane rigid motion ``motions[motion_of_cell[k, i,
    j]] = (theta, du, dv)`` of the body stuck to it (stick: ``d += R(theta) x + t - x`` at its
    current point ``x = centre + d``), then is clipped to its slip limit ``min(mu_k p / k,
    max_disp)`` (zero where ``p <= min_p``), keeping its direction (slip). ``state`` ``(2, rows,
    cols, 2)`` is updated in place; ``field`` ``(2, rows, cols, 2)`` receives it blurred by the
    separable odd ``spread`` kernel (borders replicated) and ``shear`` ``(4, rows, cols)`` the
    same as ``[u_L, v_L, u_R, v_R]``.
    """
    nf, rows, cols = pressure.shape
    nm = motions.shape[0]
    cs = np.empty(nm)
    sn = np.empty(nm)
    for m in range(nm):
        cs[m] = math.cos(motions[m, 0]) - 1.0
        sn[m] = math.sin(motions[m, 0])
    for k in range(nf):
        mu = friction[k]
        for i in range(rows):
            for j in range(cols):
                m = motion_of_cell[k, i, j]
                dx, dy = state[k, i, j, 0], state[k, i, j, 1]
                px, py = centers[i, j, 0] + dx, centers[i, j, 1] + dy
                nx = dx + cs[m] * px - sn[m] * py + motions[m, 1]
                ny = dy + sn[m] * px + cs[m] * py + motions[m, 2]
                p = pressure[k, i, j]
                limit = max(min(mu * p / stiffness, max_disp), 0.0) if p > min_p else 0.0
                mag = math.sqrt(nx * nx + ny * ny)
                if mag > limit:
                    scale = limit / max(mag, 1e-300)
                    nx *= scale
                    ny *= scale
                state[k, i, j, 0] = nx
                state[k, i, j, 1] = ny
    rad = spread.shape[0] // 2
    tmp = np.empty((rows, cols, 2))
    for k in range(nf):
        for i in range(rows):
            for j in range(cols):
                ax = ay = 0.0
                for t in range(spread.shape[0]):
                    jj = min(max(j + t - rad, 0), cols - 1)
                    ax += spread[t] * state[k, i, jj, 0]
                    ay += spread[t] * state[k, i, jj, 1]
                tmp[i, j, 0] = ax
                tmp[i, j, 1] = ay
        for i in range(rows):
            for j in range(cols):
                ax = ay = 0.0
                for t in range(spread.shape[0]):
                    ii = min(max(i + t - rad, 0), rows - 1)
                    ax += spread[t] * tmp[ii, j, 0]
                    ay += spread[t] * tmp[ii, j, 1]
                field[k, i, j, 0] = ax
                field[k, i, j, 1] = ay
                shear[2 * k, i, j] = ax
                shear[2 * k + 1, i, j] = ay


# ----------------------------------------------------------------------------- whole update
@_jit
def _distinct(values):
    """The distinct values of a short int array, ascending (``np.unique`` for a handful)."""
    out = np.empty(values.shape[0], np.int64)
    n = 0
    for v in values:
        t = 0
        while t < n and out[t] < v:
            t += 1
        if t < n and out[t] == v:
            continue
        for q in range(n, t, -1):  # insert at t
            out[q] = out[q - 1]
        out[t] = v
        n += 1
    return out[:n].copy()


@_jit
def sensor_update(
    contacts, efc_force, elliptic, pad_of_geom, site_ids, geom_bodyid, min_force,
    now, before, move, friction_override, fallback_friction,
    raster, canvas, state, centers, gel, spread,
    pressure, field, shear, normal_force,
):  # fmt: skip
    """One tactile update of all pads, from the contact list to the shear (direct mode).

    ``contacts`` is ``(geom, exclude, efc_address, dim, pos, friction)`` of ``data.contact``,
    ``now`` and ``before`` are ``(xpos, xmat, site_xpos, site_xmat)`` of this and the previous
    step; ``raster`` is ``(u0, v0, px_mm, min_fraction, upsample, margin, kernel)`` of the
    pressure raster (``canvas`` its scratch layers, one per pad) and ``gel`` is ``(stiffness,
    max_disp, min_p)``. The contacts of each pad are gathered (:func:`gather_pad_contacts`) and
    rasterised per geom pair (:func:`raster_patches`, :func:`raster_to_cells`). A pad touched by
    several bodies gets one pressure layer per body, and each cell follows the body pressing
    hardest on it. Each body's planar motion relative to its pad (:func:`planar_motions`, zero
    unless ``move``) then drives the stick-slip step (:func:`gel_step`). The friction of a pad is
    ``friction_override`` unless NaN, else the force-weighted mean of its contacts
    (``fallback_friction`` without contacts). Returns the number of pad contacts; with none,
    the state, pressure, field, shear and forces are zeroed.
    """
    xpos, xmat, site_xpos, site_xmat = now
    u0, v0, px_mm, min_fraction, upsample, margin, kernel = raster
    stiffness, max_disp, min_p = gel
    npad = site_ids.shape[0]
    start, local, force, frict, other, body = gather_pad_contacts(
        contacts, efc_force, elliptic, pad_of_geom, site_ids, geom_bodyid, min_force,
        site_xpos, site_xmat,
    )  # fmt: skip
    total = start[npad]
    if total == 0:
        state.fill(0.0)
        pressure.fill(0.0)
        field.fill(0.0)
        shear.fill(0.0)
        normal_force.fill(0.0)
        return 0
    uv = np.empty((total, 2))
    for i in range(total):
        uv[i, 0] = local[i, 0]
        uv[i, 1] = local[i, 1]
    canvas.fill(0.0)
    mu = np.full(npad, fallback_friction)
    motion_of_cell = np.empty(pressure.shape, np.int64)
    # (site, body) of each motion: motion k is pad k's single body, extra ones for shared pads.
    motion_site = np.empty(npad + total, np.int64)
    motion_body = np.full(npad + total, -1, np.int64)
    nmotion = npad
    for k in range(npad):
        motion_site[k] = site_ids[k]
        motion_of_cell[k].fill(k)
        a, b = start[k], start[k + 1]
        fsum = 0.0
        fmu = 0.0
        for i in range(a, b):
            fsum += force[i]
            fmu += force[i] * frict[i]
        normal_force[k] = fsum
        if b == a:
            continue
        mu[k] = fmu / fsum if np.isnan(friction_override) else friction_override
        bodies = _distinct(body[a:b])
        if bodies.shape[0] == 1:
            motion_body[k] = bodies[0]
            raster_patches(canvas[k], uv[a:b], force[a:b], other[a:b], u0, v0, px_mm,
                           min_fraction)  # fmt: skip
            continue
        # Several bodies on this pad: one layer each.
        nb = bodies.shape[0]
        layers = np.zeros((nb, canvas.shape[1], canvas.shape[2]), np.float32)
        for j in range(nb):
            m = 0
            for i in range(a, b):
                m += body[i] == bodies[j]
            uv_j, f_j, g_j = np.empty((m, 2)), np.empty(m), np.empty(m, np.int64)
            m = 0
            for i in range(a, b):
                if body[i] == bodies[j]:
                    uv_j[m, 0], uv_j[m, 1], f_j[m], g_j[m] = uv[i, 0], uv[i, 1], force[i], other[i]
                    m += 1
            raster_patches(layers[j], uv_j, f_j, g_j, u0, v0, px_mm, min_fraction)
            motion_site[nmotion + j] = site_ids[k]
            motion_body[nmotion + j] = bodies[j]
        per_body = np.empty((nb, pressure.shape[1], pressure.shape[2]), np.float32)
        raster_to_cells(layers, upsample, margin, kernel, per_body)
        for r in range(pressure.shape[1]):
            for c in range(pressure.shape[2]):
                best = 0
                for j in range(nb):
                    if per_body[j, r, c] > per_body[best, r, c]:
                        best = j
                motion_of_cell[k, r, c] = nmotion + best
        nmotion += nb
        for j in range(nb):  # (the cell average and blur are linear: sum the layers)
            for r in range(canvas.shape[1]):
                for c in range(canvas.shape[2]):
                    canvas[k, r, c] += layers[j, r, c]
    raster_to_cells(canvas, upsample, margin, kernel, pressure)
    motions = np.zeros((nmotion, 3))
    if move:
        n_moving = 0
        for n in range(nmotion):
            n_moving += motion_body[n] >= 0
        sites_m, bodies_m = np.empty(n_moving, np.int64), np.empty(n_moving, np.int64)
        index = np.empty(n_moving, np.int64)
        q = 0
        for n in range(nmotion):
            if motion_body[n] >= 0:
                sites_m[q], bodies_m[q], index[q] = motion_site[n], motion_body[n], n
                q += 1
        out = np.empty((n_moving, 3))
        planar_motions(
            before[0], before[1], before[2], before[3], xpos, xmat, site_xpos, site_xmat,
            sites_m, bodies_m, out,
        )  # fmt: skip
        for q in range(n_moving):
            for t in range(3):
                motions[index[q], t] = out[q, t]
    gel_step(state, centers, motion_of_cell, motions, pressure, mu, stiffness, max_disp, min_p,
             spread, field, shear)  # fmt: skip
    return total


@_jit
def pool_flow(flow, scale, out_u, out_v):
    """Block means of a ``(H, W, 2)`` pixel flow over the cells of ``out_u, out_v`` ``(rows,
    cols)``, times ``scale`` (pixels to mm), written into them."""
    H, W = flow.shape[0], flow.shape[1]
    rows, cols = out_u.shape
    by, bx = H // rows, W // cols
    k = scale / (by * bx)
    for i in range(rows):
        for j in range(cols):
            su = sv = 0.0
            for y in range(i * by, (i + 1) * by):
                for x in range(j * bx, (j + 1) * bx):
                    su += flow[y, x, 0]
                    sv += flow[y, x, 1]
            out_u[i, j] = su * k
            out_v[i, j] = sv * k
