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

The whole render works on ``104 x 144`` images with precomputed remap grids; it takes a few
tens of microseconds per finger.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_envs.tactile.gel import (
    GRID_COLS,
    GRID_ROWS,
    IMAGE_HEIGHT,
    IMAGE_WIDTH,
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


def upsample_cells(field: ArrayLike, height: int = IMAGE_HEIGHT, width: int = IMAGE_WIDTH):
    """Bilinear upsampling of a ``(rows, cols[, C])`` cell field to ``(height, width[, C])``.

    Cell ``(i, j)`` is centred on pixel ``((i + 0.5) * s - 0.5, (j + 0.5) * s - 0.5)`` with
    ``s`` the pixels per cell, consistent with block pooling (:func:`~.flow.pool_to_cells`).
    """
    f = np.asarray(field, dtype=np.float32)
    if f.ndim not in (2, 3):
        raise ValueError(f"field must be (rows, cols[, C]), got shape {f.shape}")
    return cv2.resize(f, (width, height), interpolation=cv2.INTER_LINEAR)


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
        yy, xx = np.mgrid[0 : self.height, 0 : self.width].astype(np.float32)
        self._grid = np.stack([xx + m, yy + m], axis=-1)  # (H, W, 2) remap base, (x, y)
        self._shade_matrix = np.array(
            [CONTACT_RGB, SLOPE_RGB_U, SLOPE_RGB_V], dtype=np.float32
        ).T  # maps (h, dh/du, dh/dv) -> RGB
        self._luma = np.array([[0.299, 0.587, 0.114]], dtype=np.float32)  # RGB -> Y (601)
        self._max_shift_mm = float(m - 1) * self.mm_per_px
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
        return self._compose_rgb(*self._layers(displacement_mm, pressure_kpa))

    def render_gray(self, displacement_mm: ArrayLike, pressure_kpa: ArrayLike) -> NDArray[np.uint8]:
        """Grey version of :meth:`render` (ITU-R 601 luma), composed in one channel.

        Equals ``cv2.cvtColor(render(...), cv2.COLOR_RGB2GRAY)`` up to rounding (and where a
        colour channel saturates at 255), at a fraction of the cost: the optical-flow input.
        """
        return self._compose_gray(*self._layers(displacement_mm, pressure_kpa))

    def render_pair(
        self, displacement_mm: ArrayLike, pressure_kpa: ArrayLike
    ) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
        """``(render(...), render_gray(...))`` of one state, sharing their common layers."""
        layers = self._layers(displacement_mm, pressure_kpa)
        return self._compose_rgb(*layers), self._compose_gray(*layers)

    def _compose_rgb(self, dots: NDArray[np.float32], shade: NDArray[np.float32]):
        # Product saturated to uint8 in one call (negative -> 0, rounded, > 255 -> 255).
        up = upsample_cells(shade, self.height, self.width)
        return cv2.multiply(up, cv2.merge([dots] * 3), dtype=cv2.CV_8U)

    def _compose_gray(self, dots: NDArray[np.float32], shade: NDArray[np.float32]):
        luma = upsample_cells(cv2.transform(shade, self._luma), self.height, self.width)
        return cv2.multiply(luma, dots, dtype=cv2.CV_8U)

    def _layers(self, displacement_mm: ArrayLike, pressure_kpa: ArrayLike):
        """Full-resolution dot transmittance (1 - darkening) and per-cell RGB light."""
        d = np.asarray(displacement_mm, dtype=np.float32)
        p = np.asarray(pressure_kpa, dtype=np.float32)
        if d.shape != (self.rows, self.cols, 2):
            raise ValueError(f"displacement must be {(self.rows, self.cols, 2)}, got {d.shape}")
        if p.shape != (self.rows, self.cols):
            raise ValueError(f"pressure must be {(self.rows, self.cols)}, got {p.shape}")
        # Dots: the dot at rest position x shows at x + d(x); sample the texture at x - d(x).
        # (Bilinear upsampling keeps the cell-level clip.)
        d = np.clip(d, -self._max_shift_mm, self._max_shift_mm)
        shift = upsample_cells(d, self.height, self.width)
        dots = cv2.remap(
            self._texture,
            cv2.scaleAdd(shift, -1.0 / self.mm_per_px, self._grid),
            None,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        # Background plus contact shading from a saturating "height" of the pressure and its
        # slopes; all smooth, so composed per cell and upsampled once (linear ops commute).
        h = p / (p + SHADING_HALF_PRESSURE_KPA)
        gu = cv2.Sobel(h, cv2.CV_32F, 1, 0, ksize=1, scale=0.5, borderType=cv2.BORDER_REPLICATE)
        gv = cv2.Sobel(h, cv2.CV_32F, 0, 1, ksize=1, scale=0.5, borderType=cv2.BORDER_REPLICATE)
        shade = cv2.add(cv2.transform(cv2.merge([h, gu, gv]), self._shade_matrix), self._illum)
        return dots, shade
