"""Compiled inner loops of the tactile sensor (numba).

The sensor runs once per control step on a handful of contacts and two small images, so its
cost is the per-call overhead of many small numpy/OpenCV operations rather than arithmetic.
These kernels do the per-contact and per-pixel work in one compiled call each:

* :func:`gather_pad_contacts`: the active contacts of the pad geoms, their normal and
  tangential forces from ``efc_force`` and their positions in each pad's gel frame (used by
  :class:`~gromp_envs.tactile.contacts.PadContactReader`);
* :func:`raster_patches`: contact patches splatted into a pressure raster (used by
  :class:`~gromp_envs.tactile.contacts.PressureRaster`);
* :func:`gel_solve`: the elastic stick-slip displacement of the contact cells under a load
  (the compiled :func:`gromp_envs.tactile.gel.gel_displacement`), and :func:`sensor_update`,
  the whole update from the contact list to the shear field;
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
def _contact_wrench(efc_force, adr, dim, elliptic, friction, out):
    """Contact-frame force ``(normal, tangent 1, tangent 2, torsion)`` of one contact into
    ``out`` (as :func:`mujoco.mj_contactForce`: elliptic cones store it directly; a pyramidal
    cone stores ``2 (dim - 1)`` edge forces, summed for the normal and differenced, times the
    friction coefficient, along each friction direction)."""
    for c in range(4):
        out[c] = 0.0
    if elliptic or dim == 1:
        for c in range(min(dim, 4)):
            out[c] = efc_force[adr + c]
        return
    for e in range(2 * (dim - 1)):
        out[0] += efc_force[adr + e]
    for j in range(min(dim - 1, 3)):
        out[1 + j] = (efc_force[adr + 2 * j] - efc_force[adr + 2 * j + 1]) * friction[j]


@_jit
def gather_pad_contacts(
    contacts, efc_force, elliptic, pad_of_geom, site_ids, geom_bodyid, min_force,
    site_xpos, site_xmat,
):  # fmt: skip
    """Active contacts of every pad, grouped by pad (contact order kept within a pad).

    ``contacts`` is ``(geom, exclude, efc_address, dim, pos, frame, friction)`` of
    ``data.contact`` (:meth:`~gromp_envs.tactile.contacts.PadContactReader.contact_inputs`
    gives the arguments up to ``min_force``). A contact between two pads belongs to both.
    Returns ``(start, local, force, frict, other, body, load)``: pad ``k`` owns rows
    ``start[k]:start[k + 1]``; ``local`` is ``(m, 3)`` position in the pad's site frame (mm),
    then the normal force (N), the sliding friction, the other geom of the pair and its body,
    and ``load`` ``(m, 3)``: the tangential force ``(f_u, f_v)`` (N) the other geom exerts on
    the pad in the site frame and its torsional torque about the pad normal (N mm).
    """
    geom, exclude, efc_address, dim, pos, frame, friction = contacts
    ncon = geom.shape[0]
    npad = site_ids.shape[0]
    ngeom = pad_of_geom.shape[0]
    counts = np.zeros(npad, np.int64)
    wrench = np.zeros((ncon, 4))
    for i in range(ncon):
        g0, g1 = geom[i, 0], geom[i, 1]
        p0 = pad_of_geom[g0] if 0 <= g0 < ngeom else -1
        p1 = pad_of_geom[g1] if 0 <= g1 < ngeom else -1
        if (p0 < 0 and p1 < 0) or exclude[i] != 0 or efc_address[i] < 0:
            continue
        _contact_wrench(efc_force, efc_address[i], dim[i], elliptic, friction[i], wrench[i])
        if wrench[i, 0] > min_force:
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
    load = np.empty((total, 3))
    fw = np.empty(3)
    for i in range(ncon):
        f = wrench[i, 0]
        if not f > min_force:
            continue
        # force and torsional torque on geom 2 (the normal points from geom 1 to geom 2)
        for w in range(3):
            fw[w] = (
                f * frame[i, w] + wrench[i, 1] * frame[i, 3 + w] + wrench[i, 2] * frame[i, 6 + w]
            )
        for side in range(2):
            g = geom[i, side]
            k = pad_of_geom[g] if 0 <= g < ngeom else -1
            if k < 0:
                continue
            sign = 1.0 if side == 1 else -1.0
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
            for c in range(2):
                load[j, c] = sign * (
                    fw[0] * site_xmat[s, c]
                    + fw[1] * site_xmat[s, 3 + c]
                    + fw[2] * site_xmat[s, 6 + c]
                )
            n_dot = (
                frame[i, 0] * site_xmat[s, 2]
                + frame[i, 1] * site_xmat[s, 5]
                + frame[i, 2] * site_xmat[s, 8]
            )
            load[j, 2] = sign * wrench[i, 3] * n_dot * 1000.0
            o = geom[i, 1 - side]
            force[j] = f
            frict[j] = friction[i, 0]
            other[j] = o
            body[j] = geom_bodyid[o] if o >= 0 else -1
    return start, local, force, frict, other, body, load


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
def _region_energy(t0, t1, phi, idx, r, cap, k, a, F0, F1, M, tau):
    """Elastic-plastic energy of the rigid cell motion ``(t, phi)`` (see :func:`gel_solve`);
    the cell tractions are written into ``tau``."""
    e = 0.0
    for q in range(idx.shape[0]):
        d0 = t0 - phi * r[q, 1]
        d1 = t1 + phi * r[q, 0]
        mag = math.sqrt(d0 * d0 + d1 * d1)
        c = cap[q]
        if k * mag > c:
            s = c / max(mag, 1e-300)
            tau[q, 0], tau[q, 1] = s * d0, s * d1
            e += c * mag - c * c / (2.0 * k)
        else:
            tau[q, 0], tau[q, 1] = k * d0, k * d1
            e += 0.5 * k * mag * mag
    return a * e - F0 * t0 - F1 * t1 - M * phi


@_jit
def gel_solve(limit, centers, region_of_cell, region, load, k, cell_area, iters, tol, out):
    """Displacement of the contact cells of one region under its load (:func:`~gromp_envs.
    tactile.gel.gel_displacement`, compiled).

    ``limit`` ``(rows, cols)`` is the slip limit of the pad's cells, ``region_of_cell`` says
    which region each cell belongs to; the cells of ``region`` with a positive limit move as one
    rigid patch under ``load = (f_u, f_v, torque about the gel origin)`` (N, N mm) and their
    displacement is written into ``out`` ``(rows, cols, 2)`` (other cells are left alone).
    """
    rows, cols = limit.shape
    n = 0
    for i in range(rows):
        for j in range(cols):
            if region_of_cell[i, j] == region and limit[i, j] > 0:
                n += 1
    if n == 0:
        return
    idx = np.empty((n, 2), np.int64)
    r = np.empty((n, 2))
    cap = np.empty(n)
    cu = cv = 0.0
    q = 0
    lim_max = 0.0
    for i in range(rows):
        for j in range(cols):
            if region_of_cell[i, j] == region and limit[i, j] > 0:
                idx[q, 0], idx[q, 1] = i, j
                cu += centers[i, j, 0]
                cv += centers[i, j, 1]
                cap[q] = k * limit[i, j]
                lim_max = max(lim_max, limit[i, j])
                q += 1
    cu /= n
    cv /= n
    inertia = 0.0
    for q in range(n):
        r[q, 0] = centers[idx[q, 0], idx[q, 1], 0] - cu
        r[q, 1] = centers[idx[q, 0], idx[q, 1], 1] - cv
        inertia += r[q, 0] * r[q, 0] + r[q, 1] * r[q, 1]
    a = cell_area * 1e-3
    F0, F1 = load[0], load[1]
    M = load[2] - (cu * F1 - cv * F0)
    scale_r = math.sqrt(inertia / n) if inertia > 0 else 1.0
    t0, t1 = F0 / (k * a * n), F1 / (k * a * n)
    phi = M / (k * a * inertia) if inertia > 0 else 0.0
    bound = 1e3 * (lim_max + 1.0)
    tau = np.empty((n, 2))
    trial = np.empty((n, 2))
    energy = _region_energy(t0, t1, phi, idx, r, cap, k, a, F0, F1, M, tau)
    H = np.empty((3, 3))
    for _ in range(iters):
        g0, g1, g2 = -F0, -F1, -M
        for q in range(n):
            g0 += a * tau[q, 0]
            g1 += a * tau[q, 1]
            g2 += a * (r[q, 0] * tau[q, 1] - r[q, 1] * tau[q, 0])
        if abs(g0) + abs(g1) + abs(g2) / scale_r <= tol * (
            1.0 + abs(F0) + abs(F1) + abs(M) / scale_r
        ):
            break
        H[:] = 0.0
        for q in range(n):
            d0 = t0 - phi * r[q, 1]
            d1 = t1 + phi * r[q, 0]
            mag = math.sqrt(d0 * d0 + d1 * d1)
            if k * mag > cap[q]:
                s = cap[q] / max(mag, 1e-300)
                h0, h1 = d0 / max(mag, 1e-300), d1 / max(mag, 1e-300)
                k00, k01, k11 = s * (1.0 - h0 * h0), -s * h0 * h1, s * (1.0 - h1 * h1)
            else:
                k00, k01, k11 = k, 0.0, k
            # B = [[1, 0, -r_v], [0, 1, r_u]]; H += a B^T K B
            ru, rv = r[q, 0], r[q, 1]
            b2_0 = -rv * k00 + ru * k01  # (K B)[0, 2]
            b2_1 = -rv * k01 + ru * k11  # (K B)[1, 2]
            H[0, 0] += a * k00
            H[0, 1] += a * k01
            H[1, 1] += a * k11
            H[0, 2] += a * b2_0
            H[1, 2] += a * b2_1
            H[2, 2] += a * (-rv * b2_0 + ru * b2_1)
        reg = 1e-9 * k * a * n
        H[0, 0] += reg
        H[1, 1] += reg
        H[2, 2] += reg * scale_r * scale_r
        H[1, 0], H[2, 0], H[2, 1] = H[0, 1], H[0, 2], H[1, 2]
        # solve H step = -g (3 x 3, Cramer)
        det = (
            H[0, 0] * (H[1, 1] * H[2, 2] - H[1, 2] * H[2, 1])
            - H[0, 1] * (H[1, 0] * H[2, 2] - H[1, 2] * H[2, 0])
            + H[0, 2] * (H[1, 0] * H[2, 1] - H[1, 1] * H[2, 0])
        )
        if not abs(det) > 0:
            break
        b0, b1, b2 = -g0, -g1, -g2
        s0 = (
            b0 * (H[1, 1] * H[2, 2] - H[1, 2] * H[2, 1])
            - H[0, 1] * (b1 * H[2, 2] - H[1, 2] * b2)
            + H[0, 2] * (b1 * H[2, 1] - H[1, 1] * b2)
        ) / det
        s1 = (
            H[0, 0] * (b1 * H[2, 2] - H[1, 2] * b2)
            - b0 * (H[1, 0] * H[2, 2] - H[1, 2] * H[2, 0])
            + H[0, 2] * (H[1, 0] * b2 - b1 * H[2, 0])
        ) / det
        s2 = (
            H[0, 0] * (H[1, 1] * b2 - b1 * H[2, 1])
            - H[0, 1] * (H[1, 0] * b2 - b1 * H[2, 0])
            + b0 * (H[1, 0] * H[2, 1] - H[1, 1] * H[2, 0])
        ) / det
        slope = g0 * s0 + g1 * s1 + g2 * s2
        alpha = 1.0
        while True:  # backtracking (Armijo) on the energy
            n0 = min(max(t0 + alpha * s0, -bound), bound)
            n1 = min(max(t1 + alpha * s1, -bound), bound)
            n2 = min(max(phi + alpha * s2, -bound / scale_r), bound / scale_r)
            e_new = _region_energy(n0, n1, n2, idx, r, cap, k, a, F0, F1, M, trial)
            if e_new <= energy + 1e-4 * alpha * slope or alpha < 1e-6:
                break
            alpha *= 0.5
        if e_new >= energy and alpha < 1e-6:
            break
        t0, t1, phi, energy = n0, n1, n2, e_new
        tau[:] = trial
    for q in range(n):
        out[idx[q, 0], idx[q, 1], 0] = tau[q, 0] / k
        out[idx[q, 0], idx[q, 1], 1] = tau[q, 1] / k


@_jit
def spread_cells(state, spread, field, shear):
    """``field`` ``(2, rows, cols, 2)`` = ``state`` blurred by the separable odd ``spread``
    kernel (borders replicated), and ``shear`` ``(4, rows, cols)`` the same as
    ``[u_L, v_L, u_R, v_R]``."""
    nf, rows, cols = state.shape[0], state.shape[1], state.shape[2]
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
    site_xpos, site_xmat, friction_override, fallback_friction,
    raster, canvas, state, centers, gel, spread,
    pressure, field, shear, normal_force, pad_load,
):  # fmt: skip
    """One tactile update of all pads, from the contact list to the shear (direct mode).

    ``contacts`` is ``(geom, exclude, efc_address, dim, pos, frame, friction)`` of
    ``data.contact``; ``raster`` is ``(u0, v0, px_mm, min_fraction, upsample, margin, kernel)``
    of the pressure raster (``canvas`` its scratch layers, one per pad) and ``gel`` is
    ``(stiffness, max_disp, min_p, cell_area, iterations, tolerance)``. The contacts of each pad
    are gathered with their normal and tangential forces (:func:`gather_pad_contacts`) and
    rasterised per geom pair (:func:`raster_patches`, :func:`raster_to_cells`). A pad touched by
    several bodies gets one pressure layer per body, and each cell belongs to the body pressing
    hardest on it. The cells of each (pad, body) region then deform under that body's
    tangential load and torque on the pad (:func:`gel_solve`), scaled by the fraction of its
    normal force that falls on the active area (the part of the contact outside it carries its
    share of the load unseen), with slip limits ``min(mu p / k, max_disp)`` (zero where ``p <=
    min_p``); ``state`` receives the cell displacement, ``field`` and ``shear`` its spread
    (:func:`spread_cells`). The friction of a pad is ``friction_override`` unless NaN, else the
    force-weighted mean of its contacts (``fallback_friction`` without contacts).
    ``pad_load`` ``(npad, 3)`` receives each pad's whole tangential load ``(f_u, f_v)`` (N) and
    torque about its gel origin (N mm). Returns the number of pad contacts; with none, the
    state, pressure, field, shear, forces and loads are zeroed.
    """
    u0, v0, px_mm, min_fraction, upsample, margin, kernel = raster
    stiffness, max_disp, min_p, cell_area, iters, tol = gel
    npad = site_ids.shape[0]
    start, local, force, frict, other, body, load = gather_pad_contacts(
        contacts, efc_force, elliptic, pad_of_geom, site_ids, geom_bodyid, min_force,
        site_xpos, site_xmat,
    )  # fmt: skip
    total = start[npad]
    state.fill(0.0)
    pad_load.fill(0.0)
    if total == 0:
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
    rows, cols = pressure.shape[1], pressure.shape[2]
    region_of_cell = np.empty(pressure.shape, np.int64)
    # Region k is pad k's single body; extra regions for pads touched by several bodies.
    nmax = npad + total
    region_pad = np.empty(nmax, np.int64)
    region_load = np.zeros((nmax, 3))
    region_fn = np.zeros(nmax)
    region_seen = np.full(nmax, -1.0)  # visible normal force (N), -1: from the pad's pressure
    nregion = npad
    a_cell = cell_area * 1e-3
    for k in range(npad):
        region_pad[k] = k
        region_of_cell[k].fill(k)
        a, b = start[k], start[k + 1]
        fsum = 0.0
        fmu = 0.0
        for i in range(a, b):
            fsum += force[i]
            fmu += force[i] * frict[i]
            pad_load[k, 0] += load[i, 0]
            pad_load[k, 1] += load[i, 1]
            pad_load[k, 2] += local[i, 0] * load[i, 1] - local[i, 1] * load[i, 0] + load[i, 2]
        normal_force[k] = fsum
        if b == a:
            continue
        mu[k] = fmu / fsum if np.isnan(friction_override) else friction_override
        bodies = _distinct(body[a:b])
        if bodies.shape[0] == 1:
            for t in range(3):
                region_load[k, t] = pad_load[k, t]
            region_fn[k] = fsum
            raster_patches(canvas[k], uv[a:b], force[a:b], other[a:b], u0, v0, px_mm,
                           min_fraction)  # fmt: skip
            continue
        # Several bodies on this pad: one layer and one region each.
        nb = bodies.shape[0]
        layers = np.zeros((nb, canvas.shape[1], canvas.shape[2]), np.float32)
        for j in range(nb):
            m = 0
            for i in range(a, b):
                m += body[i] == bodies[j]
            uv_j, f_j, g_j = np.empty((m, 2)), np.empty(m), np.empty(m, np.int64)
            m = 0
            g = nregion + j
            region_pad[g] = k
            for i in range(a, b):
                if body[i] == bodies[j]:
                    uv_j[m, 0], uv_j[m, 1], f_j[m], g_j[m] = uv[i, 0], uv[i, 1], force[i], other[i]
                    m += 1
                    region_fn[g] += force[i]
                    region_load[g, 0] += load[i, 0]
                    region_load[g, 1] += load[i, 1]
                    region_load[g, 2] += local[i, 0] * load[i, 1] - local[i, 1] * load[i, 0]
                    region_load[g, 2] += load[i, 2]
            raster_patches(layers[j], uv_j, f_j, g_j, u0, v0, px_mm, min_fraction)
        per_body = np.empty((nb, rows, cols), np.float32)
        raster_to_cells(layers, upsample, margin, kernel, per_body)
        for j in range(nb):
            region_seen[nregion + j] = 0.0
        for r in range(rows):
            for c in range(cols):
                best = 0
                for j in range(nb):
                    if per_body[j, r, c] > per_body[best, r, c]:
                        best = j
                region_of_cell[k, r, c] = nregion + best
                region_seen[nregion + best] += per_body[best, r, c] * a_cell
        nregion += nb
        for j in range(nb):  # (the cell average and blur are linear: sum the layers)
            for r in range(canvas.shape[1]):
                for c in range(canvas.shape[2]):
                    canvas[k, r, c] += layers[j, r, c]
    raster_to_cells(canvas, upsample, margin, kernel, pressure)
    limit = np.zeros((npad, rows, cols))
    for k in range(npad):
        seen = 0.0
        for r in range(rows):
            for c in range(cols):
                p = pressure[k, r, c]
                seen += p * a_cell
                if p > min_p:
                    limit[k, r, c] = max(min(mu[k] * p / stiffness, max_disp), 0.0)
        if region_seen[k] < 0:
            region_seen[k] = seen
    scaled = np.empty(3)
    for g in range(nregion):
        if not region_fn[g] > 0:
            continue
        frac = min(region_seen[g] / region_fn[g], 1.0)
        for t in range(3):
            scaled[t] = frac * region_load[g, t]
        k = region_pad[g]
        gel_solve(limit[k], centers, region_of_cell[k], g, scaled, stiffness, cell_area, iters,
                  tol, state[k])  # fmt: skip
    spread_cells(state, spread, field, shear)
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
