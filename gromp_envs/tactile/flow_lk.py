"""Optical flow against a fixed reference frame: coarse-to-fine inverse-compositional patches.

The tactile sensor always measures the flow from the *same* undeformed frame ``I_0`` of a gel to
its current frame ``I_t``. OpenCV's DIS rebuilds everything that depends on ``I_0`` (its
pyramid, gradients, per-patch Hessians) at every call, which is most of its cost on these small
frames. :class:`FixedReferenceFlow` computes those once in :meth:`set_reference` and, per frame,
does only what depends on ``I_t``:

1. a pyramid of ``I_t`` by 2 x 2 means (``levels`` levels, the finest the frame itself);
2. at every level, from the coarsest, a grid of ``patch x patch`` patches covering the frame
   (about ``stride`` apart, first and last flush with the borders); each patch's translation
   ``u`` starts from twice the coarser level's flow at its centre (zero at the coarsest) and is
   refined by ``iterations`` Gauss-Newton steps of the inverse-compositional Lucas-Kanade
   update on the mean-normalised patch (Baker & Matthews 2004):
   ``du = H^-1 sum_x g(x) [(I_t(x + u) - mean) - (I_0(x) - mean_0)]``, ``u <- u - du``, with
   ``g`` the patch's mean-free gradient of ``I_0`` and ``H = sum g g^T`` (both precomputed),
   ``I_t`` sampled bilinearly (clamped at the borders), stopping early once ``|du|`` < 1e-3 px;
3. the dense flow of a level: at each pixel the mean of the flows of the patches that contain
   it, each weighted by ``1 / max(1, |r|)`` of its residual ``r`` at that pixel (a patch that
   does not match there counts less).

The finest level's dense flow is the output, in pixels, like :meth:`cv2.DISOpticalFlow.calc`.
The mean normalisation makes the estimate blind to a uniform brightness change of a patch (the
gel's shading under pressure). What it does not do that DIS does: spatial propagation of the
flow between neighbouring patches and variational refinement (the registered ``gelslim`` DIS
preset does not use refinement either).

Its accuracy and cost against the DIS presets are printed by ``python -m
benchmarks.flow_presets`` (the ``lk`` rows); the sensor uses it with ``flow_preset="lk"``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_envs.tactile.compile import njit as _jit

#: Settings of the ``"lk"`` preset: pyramid levels, patch size, patch stride, iterations.
LK_SETTINGS: dict[str, int] = {"levels": 2, "patch": 8, "stride": 8, "iterations": 2}


def patch_starts(size: int, patch: int, stride: int) -> NDArray[np.int64]:
    """Top-left coordinates of patches of ``patch`` px covering ``size`` px about ``stride`` apart,
    the first at 0 and the last at ``size - patch`` (one patch at 0 if the frame is smaller)."""
    if size <= patch:
        return np.zeros(1, dtype=np.int64)
    n = int(np.ceil((size - patch) / stride)) + 1
    return np.round(np.linspace(0, size - patch, n)).astype(np.int64)


class FixedReferenceFlow:
    """Dense optical flow from one fixed grey frame to any frame of its shape (see the module).

    Args:
        reference: The undeformed grey ``uint8`` frame ``I_0`` ``(H, W)``.
        levels: Pyramid levels (>= 1; each halves the frame by 2 x 2 means).
        patch: Patch size in pixels (>= 2), at every level.
        stride: Approximate distance between patch origins (>= 1).
        iterations: Gauss-Newton iterations per patch and level (>= 1).

    Example:
        >>> ref = np.random.default_rng(0).integers(0, 255, (52, 72), dtype=np.uint8)
        >>> FixedReferenceFlow(ref).calc(ref).shape
        (52, 72, 2)
    """

    def __init__(
        self,
        reference: ArrayLike,
        levels: int = LK_SETTINGS["levels"],
        patch: int = LK_SETTINGS["patch"],
        stride: int = LK_SETTINGS["stride"],
        iterations: int = LK_SETTINGS["iterations"],
    ) -> None:
        for name, v, lo in (
            ("levels", levels, 1),
            ("patch", patch, 2),
            ("stride", stride, 1),
            ("iterations", iterations, 1),
        ):
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
        self.levels, self.patch = int(levels), int(patch)
        self.stride, self.iterations = int(stride), int(iterations)
        self.set_reference(reference)

    def set_reference(self, reference: ArrayLike) -> None:
        """Precompute everything that depends on ``I_0`` (pyramid, gradients, Hessians)."""
        ref = np.asarray(reference)
        if ref.dtype != np.uint8 or ref.ndim != 2:
            raise ValueError(f"reference must be a 2-D uint8 frame, got {ref.dtype} {ref.shape}")
        H, W = ref.shape
        if H >> (self.levels - 1) < 2 or W >> (self.levels - 1) < 2:
            raise ValueError(f"a {H}x{W} frame is too small for {self.levels} pyramid levels")
        self.shape = (H, W)
        self._ref = np.ascontiguousarray(ref)
        self._levels = []  # finest first: (template, gx, gy, hinv, ys, xs) per level
        img = ref.astype(np.float32)
        for _ in range(self.levels):
            P = min(self.patch, img.shape[0], img.shape[1])  # smaller on a tiny coarse level
            ys = patch_starts(img.shape[0], P, self.stride)
            xs = patch_starts(img.shape[1], P, self.stride)
            tmpl, gx, gy, hinv = _prepare_patches(img, ys, xs, P)
            self._levels.append((img, tmpl, gx, gy, hinv, ys, xs, P))
            img = _halve(img)
        self._pyr = [np.empty_like(lv[0]) for lv in self._levels]
        self._dense = [np.empty(lv[0].shape + (2,), np.float32) for lv in self._levels]
        self._acc = [np.empty(lv[0].shape + (3,), np.float32) for lv in self._levels]
        self._init = [np.zeros((len(lv[5]), len(lv[6]), 2), np.float32) for lv in self._levels]

    @property
    def reference(self) -> NDArray[np.uint8]:
        """The reference frame ``I_0``."""
        return self._ref

    def calc(self, image: ArrayLike) -> NDArray[np.float32]:
        """Dense flow ``(H, W, 2)`` in pixels (x along columns, y along rows) from ``I_0``."""
        img = np.asarray(image)
        if img.dtype != np.uint8 or img.shape != self.shape:
            raise ValueError(
                f"image must be uint8 of the reference's shape {self.shape}, "
                f"got {img.dtype} {img.shape}"
            )
        return self.calc_unchecked(np.ascontiguousarray(img)).copy()

    def calc_unchecked(self, gray: NDArray[np.uint8]) -> NDArray[np.float32]:
        """:meth:`calc` of a C-contiguous ``uint8`` frame of the right shape, without checks;
        the returned array is reused by the next call."""
        pyr = self._pyr
        _to_float(gray, pyr[0])
        for k in range(1, self.levels):
            _halve_into(pyr[k - 1], pyr[k])
        coarse = None
        for k in range(self.levels - 1, -1, -1):
            _, tmpl, gx, gy, hinv, ys, xs, P = self._levels[k]
            init = self._init[k]
            if coarse is not None:
                _sample_init(coarse, ys, xs, P, init)
            _track_and_densify(
                pyr[k],
                tmpl,
                gx,
                gy,
                hinv,
                ys,
                xs,
                P,
                self.iterations,
                init,
                self._acc[k],
                self._dense[k],
            )
            coarse = self._dense[k]
        return self._dense[0]


def _halve(img: NDArray[np.float32]) -> NDArray[np.float32]:
    out = np.empty((img.shape[0] // 2, img.shape[1] // 2), np.float32)
    _halve_into(img, out)
    return out


@_jit
def _to_float(gray, out):
    H, W = gray.shape
    for y in range(H):
        for x in range(W):
            out[y, x] = gray[y, x]


@_jit
def _halve_into(img, out):
    for y in range(out.shape[0]):
        for x in range(out.shape[1]):
            out[y, x] = 0.25 * (
                img[2 * y, 2 * x]
                + img[2 * y, 2 * x + 1]
                + img[2 * y + 1, 2 * x]
                + img[2 * y + 1, 2 * x + 1]
            )


@_jit
def _prepare_patches(img, ys, xs, P):
    """Per patch: the mean-free template, its mean-free gradients and the inverse Hessian."""
    H, W = img.shape
    ny, nx = ys.shape[0], xs.shape[0]
    tmpl = np.empty((ny, nx, P, P), np.float32)
    gx = np.empty((ny, nx, P, P), np.float32)
    gy = np.empty((ny, nx, P, P), np.float32)
    hinv = np.empty((ny, nx, 5), np.float64)  # H^-1 (xx, xy, yy), then sum g t (x, y)
    for i in range(ny):
        for j in range(nx):
            y0, x0 = ys[i], xs[j]
            mt = mx = my = 0.0
            for a in range(P):
                for b in range(P):
                    y, x = y0 + a, x0 + b
                    yl, yh = max(y - 1, 0), min(y + 1, H - 1)
                    xl, xh = max(x - 1, 0), min(x + 1, W - 1)
                    t = img[y, x]
                    dx = (img[y, xh] - img[y, xl]) / (xh - xl)
                    dy = (img[yh, x] - img[yl, x]) / (yh - yl)
                    tmpl[i, j, a, b], gx[i, j, a, b], gy[i, j, a, b] = t, dx, dy
                    mt += t
                    mx += dx
                    my += dy
            n = P * P
            mt, mx, my = mt / n, mx / n, my / n
            sxx = sxy = syy = cx = cy = 0.0
            for a in range(P):
                for b in range(P):
                    tmpl[i, j, a, b] -= mt
                    gx[i, j, a, b] -= mx
                    gy[i, j, a, b] -= my
                    u, v = gx[i, j, a, b], gy[i, j, a, b]
                    sxx += u * u
                    sxy += u * v
                    syy += v * v
                    cx += u * tmpl[i, j, a, b]
                    cy += v * tmpl[i, j, a, b]
            reg = 1e-3 * (sxx + syy) + 1e-6
            sxx += reg
            syy += reg
            det = sxx * syy - sxy * sxy
            hinv[i, j, 0] = syy / det
            hinv[i, j, 1] = -sxy / det
            hinv[i, j, 2] = sxx / det
            hinv[i, j, 3] = cx
            hinv[i, j, 4] = cy
    return tmpl, gx, gy, hinv


@_jit
def _bilinear(img, y, x):
    H, W = img.shape
    if y < 0.0:
        y = 0.0
    elif y > H - 1:
        y = H - 1.0
    if x < 0.0:
        x = 0.0
    elif x > W - 1:
        x = W - 1.0
    y0, x0 = int(y), int(x)
    y1, x1 = min(y0 + 1, H - 1), min(x0 + 1, W - 1)
    fy, fx = y - y0, x - x0
    top = img[y0, x0] * (1.0 - fx) + img[y0, x1] * fx
    bot = img[y1, x0] * (1.0 - fx) + img[y1, x1] * fx
    return top * (1.0 - fy) + bot * fy


@_jit
def _shift_weights(H, W, P, y0, x0, u, v):
    """The bilinear sampling of a ``P x P`` patch at ``(y0, x0)`` moved by ``(u, v)`` in an
    ``H x W`` frame: integer offsets ``(iy, ix)``, the four weights (one translation per patch,
    so they are shared by its pixels) and whether every tap lies inside the frame."""
    fy0, fx0 = np.floor(v), np.floor(u)
    iy, ix = int(fy0), int(fx0)
    fy, fx = v - fy0, u - fx0
    inside = y0 + iy >= 0 and x0 + ix >= 0 and y0 + iy + P < H and x0 + ix + P < W
    return (
        iy,
        ix,
        (1.0 - fy) * (1.0 - fx),
        (1.0 - fy) * fx,
        fy * (1.0 - fx),
        fy * fx,
        inside,
    )


@_jit
def _taps(img, r0, c0, w00, w01, w10, w11):
    """``img`` interpolated at the 2 x 2 taps from ``(r0, c0)`` (no bounds checks)."""
    return (
        w00 * img[r0, c0]
        + w01 * img[r0, c0 + 1]
        + w10 * img[r0 + 1, c0]
        + w11 * img[r0 + 1, c0 + 1]
    )


@_jit
def _warp_patch(img, y0, x0, u, v, warped):
    """``img`` sampled bilinearly at ``(y0 + a + v, x0 + b + u)`` into ``warped`` ``(P, P)``;
    returns its mean."""
    H, W = img.shape
    P = warped.shape[0]
    iy, ix, w00, w01, w10, w11, inside = _shift_weights(H, W, P, y0, x0, u, v)
    m = 0.0
    for a in range(P):
        for b in range(P):
            if inside:
                w = _taps(img, y0 + iy + a, x0 + ix + b, w00, w01, w10, w11)
            else:
                w = _bilinear(img, y0 + a + v, x0 + b + u)
            warped[a, b] = w
            m += w
    return m / (P * P)


@_jit
def _gradient_dot(img, y0, x0, u, v, gx, gy):
    """``(sum gx w, sum gy w)`` of the patch ``w`` of ``img`` at ``(y0, x0)`` moved by ``(u, v)``
    (bilinear), in one pass."""
    H, W = img.shape
    P = gx.shape[0]
    iy, ix, w00, w01, w10, w11, inside = _shift_weights(H, W, P, y0, x0, u, v)
    bx = by = 0.0
    for a in range(P):
        for b in range(P):
            if inside:
                w = _taps(img, y0 + iy + a, x0 + ix + b, w00, w01, w10, w11)
            else:
                w = _bilinear(img, y0 + a + v, x0 + b + u)
            bx += gx[a, b] * w
            by += gy[a, b] * w
    return bx, by


@_jit
def _sample_init(coarse, ys, xs, P, init):
    """Twice the coarser level's dense flow at each patch centre of this level."""
    for i in range(ys.shape[0]):
        for j in range(xs.shape[0]):
            cy = 0.5 * (ys[i] + 0.5 * (P - 1)) - 0.25
            cx = 0.5 * (xs[j] + 0.5 * (P - 1)) - 0.25
            init[i, j, 0] = 2.0 * _bilinear(coarse[:, :, 0], cy, cx)
            init[i, j, 1] = 2.0 * _bilinear(coarse[:, :, 1], cy, cx)


@_jit
def _track_and_densify(img, tmpl, gx, gy, hinv, ys, xs, P, iterations, init, acc, dense):
    H, W = img.shape
    ny, nx = ys.shape[0], xs.shape[0]
    acc[:] = 0.0
    warped = np.empty((P, P), np.float32)
    for i in range(ny):
        for j in range(nx):
            y0, x0 = ys[i], xs[j]
            u, v = init[i, j, 0], init[i, j, 1]
            for _ in range(iterations):
                # sum g (w - mean(w) - t) = sum g w - sum g t: g is mean-free, sum g t is fixed
                bx, by = _gradient_dot(img, y0, x0, u, v, gx[i, j], gy[i, j])
                bx -= hinv[i, j, 3]
                by -= hinv[i, j, 4]
                du = hinv[i, j, 0] * bx + hinv[i, j, 1] * by
                dv = hinv[i, j, 1] * bx + hinv[i, j, 2] * by
                u -= du
                v -= dv
                if du * du + dv * dv < 1e-6:
                    break
            m = _warp_patch(img, y0, x0, u, v, warped)
            for a in range(P):
                for b in range(P):
                    r = abs(warped[a, b] - m - tmpl[i, j, a, b])
                    wt = 1.0 / max(1.0, r)
                    acc[y0 + a, x0 + b, 0] += wt * u
                    acc[y0 + a, x0 + b, 1] += wt * v
                    acc[y0 + a, x0 + b, 2] += wt
    for y in range(H):
        for x in range(W):
            s = acc[y, x, 2]
            if s > 0.0:
                dense[y, x, 0] = acc[y, x, 0] / s
                dense[y, x, 1] = acc[y, x, 1] / s
            else:
                dense[y, x, 0] = 0.0
                dense[y, x, 1] = 0.0
