"""GelSlim-like raw gel images rendered with numpy / OpenCV.

An image shows the gel from behind, as the sensor's camera does: image columns run along the
pad's ``u`` axis, rows along ``v`` (pixel ``(r, c)`` covers cell ``(r // 8, c // 8)``). It is
composed of

* a fixed illumination background (teal, brighter in the middle, bluer towards ``-u`` and
  greener towards ``+u`` like the side-lit GelSlim gel),
* a fixed random speckle of dark dots printed on the gel (seeded, so identical states give
  identical images), advected by the displacement field with :func:`cv2.remap`,
* contact shading from the pressure map: a brightening of the loaded area plus coloured
  shading of its slopes (photometric-stereo-like, one colour per light direction).

The per-cell light and the displacement are upsampled bilinearly in one compiled pass
(:func:`gromp_envs.tactile.kernels.gel_maps`), the texture is sampled with :func:`cv2.remap`
and the product is rounded to uint8 in another (:func:`~gromp_envs.tactile.kernels.compose_gel`);
a ``104 x 144`` frame takes well under 0.1 ms.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_envs.tactile.compile import njit as _jit
from gromp_envs.tactile.gel import (
    GRID_COLS,
    GRID_ROWS,
    MM_PER_PX,
)

#: Texture margin (px) around the visible image, so advected dots never run out of texture.
TEXTURE_MARGIN_PX = 16
#: Mean spacing of the speckle dots (px).
DOT_SPACING_PX = 6.0
#: Dot radius range (px).
DOT_RADIUS_PX = (1.5, 2.5)
#: Pressure (kPa) at which the contact shading reaches half its full strength.
SHADING_HALF_PRESSURE_KPA = 30.0
#: Background colour at the image centre (RGB, 0..255).
BACKGROUND_RGB = (70.0, 165.0, 160.0)
#: Fraction of the light a dot absorbs (dark, neutral markers: all channels alike).
DOT_DARKENING = 0.6
#: RGB added at full contact (brightened, whiter patch).
CONTACT_RGB = (70.0, 55.0, 45.0)
#: RGB per unit slope of the normalised contact height along u and v (per cell).
SLOPE_RGB_U = (90.0, -20.0, -60.0)
SLOPE_RGB_V = (-30.0, 70.0, -30.0)


def speckle_texture(height: int, width: int, seed: int = 0) -> NDArray[np.float32]:
    """Random dark-dot texture ``(height, width)`` in ``[0, 1]`` (1 = fully dark dot).

    Dots are drawn anti-aliased on a jittered grid (one dot per :data:`DOT_SPACING_PX`
    square) so the texture is dense and uniform enough for optical flow everywhere.
    """
    if height < 1 or width < 1:
        raise ValueError(f"texture size must be positive, got {height} x {width}")
    rng = np.random.default_rng(seed)
    canvas = np.zeros((height, width), dtype=np.uint8)
    shift = 4  # sub-pixel precision of cv2.circle: coordinates in 1/16 px
    ys = np.arange(0.0, height, DOT_SPACING_PX)
    xs = np.arange(0.0, width, DOT_SPACING_PX)
    for y in ys:
        for x in xs:
            cx = x + rng.uniform(0, DOT_SPACING_PX)
            cy = y + rng.uniform(0, DOT_SPACING_PX)
            r = rng.uniform(*DOT_RADIUS_PX)
            cv2.circle(
                canvas,
                (int(round(cx * 16)), int(round(cy * 16))),
                int(round(r * 16)),
                255,
                -1,
                cv2.LINE_AA,
                shift,
            )
    tex = cv2.GaussianBlur(canvas.astype(np.float32) / 255.0, (0, 0), 0.6)
    return np.clip(tex, 0.0, 1.0)


def illumination(height: int, width: int) -> NDArray[np.float32]:
    """Fixed background illumination ``(height, width, 3)`` RGB float32 in 0..255."""
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    xn = (xx + 0.5) / width * 2 - 1
    yn = (yy + 0.5) / height * 2 - 1
    vignette = 1.0 - 0.25 * (xn**2 + yn**2)
    base = np.asarray(BACKGROUND_RGB, dtype=np.float32)
    tint = np.stack([np.zeros_like(xn), 18.0 * xn, -18.0 * xn], axis=-1)
    return (base * vignette[..., None] + tint).astype(np.float32)


class GelRenderer:
    """Renders raw RGB gel images from a displacement field and a pressure map.

    Args:
        seed: Seed of the speckle texture (fixed per sensor; same seed, same images).
        rows, cols: Gel grid size (cells).
        px_per_cell: Pixels per cell (image is ``rows*px`` x ``cols*px``).

    Example:
        >>> r = GelRenderer(seed=0)
        >>> img = r.render(np.zeros((13, 18, 2)), np.zeros((13, 18)))
        >>> img.shape, img.dtype
        ((104, 144, 3), dtype('uint8'))
    """

    def __init__(
        self, seed: int = 0, rows: int = GRID_ROWS, cols: int = GRID_COLS, px_per_cell: int = 8
    ) -> None:
        if rows < 2 or cols < 2 or px_per_cell < 1:
            raise ValueError(f"need rows, cols >= 2, px_per_cell >= 1; got {rows}, {cols}")
        self.rows, self.cols = rows, cols
        self.height, self.width = rows * px_per_cell, cols * px_per_cell
        self.mm_per_px = MM_PER_PX * 8 / px_per_cell
        m = TEXTURE_MARGIN_PX
        # Stored as the light transmitted through the printed dots.
        tex = speckle_texture(self.height + 2 * m, self.width + 2 * m, seed)
        self._texture = (1.0 - DOT_DARKENING * tex).astype(np.float32)
        # Smooth background, stored per cell (upsampled with the contact shading).
        self._illum = cv2.resize(
            illumination(self.height, self.width), (cols, rows), interpolation=cv2.INTER_AREA
        )
        # Rows: light per unit contact height, per unit slope along u and v; RGB -> Y (601).
        self._colors = np.array([CONTACT_RGB, SLOPE_RGB_U, SLOPE_RGB_V, (0.299, 0.587, 0.114)])
        self._no_rgb = np.empty((0, 0, 3), dtype=np.uint8)
        self._max_shift_mm = float(m - 1) * self.mm_per_px
        self._frames: dict[int, _Frame] = {1: _Frame(self._texture, m, self.mm_per_px)}
        zero_d, zero_p = np.zeros((rows, cols, 2)), np.zeros((rows, cols))
        self.reference = self.render(zero_d, zero_p)
        self.reference_gray = self.render_gray(zero_d, zero_p)

    def render(self, displacement_mm: ArrayLike, pressure_kpa: ArrayLike) -> NDArray[np.uint8]:
        """Raw gel image for one finger.

        Args:
            displacement_mm: ``(rows, cols, 2)`` gel displacement ``(u, v)`` in mm.
            pressure_kpa: ``(rows, cols)`` normal pressure in kPa (>= 0).

        Returns:
            ``(H, W, 3)`` uint8 RGB image.
        """
        return self.render_pair(displacement_mm, pressure_kpa)[0]

    def render_gray(
        self, displacement_mm: ArrayLike, pressure_kpa: ArrayLike, binning: int = 1
    ) -> NDArray[np.uint8]:
        """Grey version of :meth:`render` (ITU-R 601 luma), composed in one channel.

        Equals ``cv2.cvtColor(render(...), cv2.COLOR_RGB2GRAY)`` up to rounding, at a fraction
        of the cost: the optical-flow input.

        Args:
            displacement_mm, pressure_kpa: As in :meth:`render`.
            binning: Pixel binning ``b`` (1, 2, 4, ... dividing the cell size): the frame the
                camera would give with ``b x b`` pixels summed, ``(H / b, W / b)``, rendered
                directly at that size from the texture binned once (``cv2.INTER_AREA``). It
                equals the full frame binned up to a grey level or two.
        """
        frame = self._frame(binning)
        gray = np.empty(frame.shape, dtype=np.uint8)
        self._compose(frame, displacement_mm, pressure_kpa, gray, self._no_rgb)
        return gray

    def render_pair(
        self, displacement_mm: ArrayLike, pressure_kpa: ArrayLike
    ) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
        """``(render(...), render_gray(...))`` of one state, composed in one pass."""
        gray = np.empty((self.height, self.width), dtype=np.uint8)
        rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        self._compose(self._frames[1], displacement_mm, pressure_kpa, gray, rgb)
        return rgb, gray

    def _frame(self, binning: int) -> _Frame:
        frame = self._frames.get(binning)
        if frame is None:
            ppc = self.height // self.rows
            if isinstance(binning, bool) or not isinstance(binning, int) or binning < 1:
                raise ValueError(f"binning must be a positive int, got {binning!r}")
            if ppc % binning or TEXTURE_MARGIN_PX % binning:
                raise ValueError(f"binning {binning} does not divide the {ppc} px cells")
            th, tw = self._texture.shape
            tex = cv2.resize(
                self._texture, (tw // binning, th // binning), interpolation=cv2.INTER_AREA
            )
            frame = _Frame(tex, TEXTURE_MARGIN_PX // binning, self.mm_per_px * binning)
            self._frames[binning] = frame
        return frame

    def render_gray_into(
        self,
        displacement_mm: NDArray[np.float32],
        pressure_kpa: NDArray[np.float32],
        binning: int,
        gray: NDArray[np.uint8],
    ) -> None:
        """:meth:`render_gray` into ``gray`` (the sensor's hot path: float32 C-contiguous
        inputs of the right shapes, no checks)."""
        self._compose_unchecked(self._frame(binning), displacement_mm, pressure_kpa, gray)

    def _compose(self, frame: _Frame, displacement_mm, pressure_kpa, gray, rgb) -> None:
        d = np.asarray(displacement_mm, dtype=np.float32)
        p = np.asarray(pressure_kpa, dtype=np.float32)
        if d.shape != (self.rows, self.cols, 2):
            raise ValueError(f"displacement must be {(self.rows, self.cols, 2)}, got {d.shape}")
        if p.shape != (self.rows, self.cols):
            raise ValueError(f"pressure must be {(self.rows, self.cols)}, got {p.shape}")
        self._compose_unchecked(frame, np.ascontiguousarray(d), np.ascontiguousarray(p), gray, rgb)

    def _compose_unchecked(self, frame: _Frame, d, p, gray, rgb=None) -> None:
        if rgb is None:
            rgb = self._no_rgb
        light = frame.light4 if rgb.shape[0] else frame.light1
        gel_maps(
            frame.margin,
            frame.mm_per_px,
            self._max_shift_mm,
            d,
            p,
            self._illum,
            SHADING_HALF_PRESSURE_KPA,
            self._colors,
            frame.map_x,
            frame.map_y,
            light,
        )
        dots = cv2.remap(frame.texture, frame.map_x, frame.map_y, cv2.INTER_LINEAR)
        compose_gel(dots, light, gray, rgb)


class _Frame:
    """Texture and per-pixel buffers of one render resolution."""

    def __init__(self, texture: NDArray[np.float32], margin: int, mm_per_px: float) -> None:
        self.texture = texture
        self.margin = margin
        self.mm_per_px = mm_per_px
        self.shape = (texture.shape[0] - 2 * margin, texture.shape[1] - 2 * margin)
        self.map_x = np.empty(self.shape, dtype=np.float32)
        self.map_y = np.empty(self.shape, dtype=np.float32)
        self.light1 = np.empty((1, *self.shape), dtype=np.float32)
        self.light4 = np.empty((4, *self.shape), dtype=np.float32)


# ------------------------------------------------------------------ compiled kernels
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
