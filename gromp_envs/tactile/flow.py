"""Shear field from gel images by dense optical flow, as done with real GelSlim sensors.

``(x, y) = flow(I_0, I_t)``: the flow from the undeformed reference frame ``I_0`` to the current
frame ``I_t`` (OpenCV DIS optical flow on the grey images), converted from pixels to millimetres
and pooled over each cell's pixel block to the ``13 x 18`` grid. The frames may be the full
``104 x 144`` images or the camera's binned frames (``binning`` ``b``: ``104 / b x 144 / b``);
DIS then starts ``log2 b`` scales finer, so a preset computes the flow at the same resolution
either way.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_envs.tactile.compile import njit as _jit
from gromp_envs.tactile.flow_lk import FixedReferenceFlow
from gromp_envs.tactile.gel import GRID_COLS, GRID_ROWS, MM_PER_PX

#: DIS settings by preset name: (OpenCV base preset, finest scale of the full 104 x 144 frame,
#: patch size, patch stride, gradient-descent iterations, variational refinement iterations).
#: ``"gelslim"`` (default) is tuned for the gel images: half-resolution finest scale (OpenCV's
#: ``ultrafast`` stops at quarter resolution, too coarse for a 13 x 18 field), non-overlapping
#: 8 x 8 patches (16 x 16 px of the full image, one per 2 x 2 cells), no variational refinement.
DIS_PRESETS: dict[str, tuple[int, int, int, int, int, int]] = {
    "gelslim": (cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST, 1, 8, 8, 8, 0),
    "ultrafast": (cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST, 2, 8, 4, 12, 0),
    "fast": (cv2.DISOPTICAL_FLOW_PRESET_FAST, 2, 8, 4, 16, 5),
    "medium": (cv2.DISOPTICAL_FLOW_PRESET_MEDIUM, 1, 8, 3, 25, 5),
}
#: Every flow preset of :class:`ShearFlow`: the DIS presets and ``"lk"``, the fixed-reference
#: coarse-to-fine Lucas-Kanade of :mod:`gromp_envs.tactile.flow_lk` (``LK_SETTINGS``).
FLOW_PRESETS: tuple[str, ...] = (*DIS_PRESETS, "lk")


def _check_binning(binning: object) -> None:
    if isinstance(binning, bool) or not isinstance(binning, int) or binning < 1:
        raise ValueError(f"binning must be a positive int, got {binning!r}")
    if binning & (binning - 1):
        raise ValueError(f"binning must be a power of two, got {binning}")


def make_dis(preset: str = "gelslim", binning: int = 1) -> cv2.DISOpticalFlow:
    """A configured :class:`cv2.DISOpticalFlow` for a preset name of :data:`DIS_PRESETS`, for
    frames binned by ``binning`` (a power of two)."""
    if preset not in DIS_PRESETS:
        raise ValueError(f"unknown DIS preset {preset!r}; choose from {sorted(DIS_PRESETS)}")
    _check_binning(binning)
    base, finest, patch, stride, iters, var_iters = DIS_PRESETS[preset]
    dis = cv2.DISOpticalFlow_create(base)
    dis.setFinestScale(max(finest - (binning.bit_length() - 1), 0))
    dis.setPatchSize(patch)
    dis.setPatchStride(stride)
    dis.setGradientDescentIterations(iters)
    dis.setVariationalRefinementIterations(var_iters)
    return dis


def to_gray(image: ArrayLike) -> NDArray[np.uint8]:
    """Grey uint8 image from an ``(H, W, 3)`` RGB or ``(H, W)`` uint8 image."""
    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise TypeError(f"images must be uint8, got {img.dtype}")
    if img.ndim == 2:
        return img
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    raise ValueError(f"expected an (H, W, 3) or (H, W) image, got shape {img.shape}")


class ShearFlow:
    """Optical-flow shear estimator for one gel image stream.

    Args:
        reference: The undeformed frame ``I_0`` (RGB or grey uint8).
        preset: One of :data:`FLOW_PRESETS`: the DIS preset ``"gelslim"`` (default, about
            0.3 ms per frame), OpenCV's ``"ultrafast"``, ``"fast"``, ``"medium"``, or ``"lk"``
            (:class:`~gromp_envs.tactile.flow_lk.FixedReferenceFlow`, which precomputes what
            depends on the reference frame).
        rows, cols: Output grid.
        mm_per_px: Pixel size on the gel (mm) of the full frame.
        binning: The frames are binned ``binning x binning`` (a power of two; their pixels are
            ``binning * mm_per_px`` wide).

    Example:
        >>> ref = np.random.default_rng(0).integers(0, 255, (104, 144), dtype=np.uint8)
        >>> ShearFlow(ref).shear(ref).shape
        (13, 18, 2)
    """

    def __init__(
        self,
        reference: ArrayLike,
        preset: str = "gelslim",
        rows: int = GRID_ROWS,
        cols: int = GRID_COLS,
        mm_per_px: float = MM_PER_PX,
        binning: int = 1,
    ) -> None:
        if not mm_per_px > 0:
            raise ValueError(f"mm_per_px must be > 0, got {mm_per_px}")
        if preset not in FLOW_PRESETS:
            raise ValueError(f"unknown flow preset {preset!r}; choose from {list(FLOW_PRESETS)}")
        _check_binning(binning)
        self.preset, self.binning = preset, binning
        self._dis = None if preset == "lk" else make_dis(preset, binning)
        self._lk: FixedReferenceFlow | None = None
        self.rows, self.cols = rows, cols
        self.mm_per_px = float(mm_per_px) * binning  # of the frames given
        self.set_reference(reference)

    def __getstate__(self) -> dict:
        # The OpenCV DIS object cannot be pickled; it holds no state between frames (and the
        # fixed-reference flow is rebuilt from the reference).
        state = self.__dict__.copy()
        del state["_dis"], state["_lk"]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._dis = None if self.preset == "lk" else make_dis(self.preset, self.binning)
        self._lk = FixedReferenceFlow(self._ref) if self.preset == "lk" else None

    @property
    def reference(self) -> NDArray[np.uint8]:
        """The undeformed grey frame ``I_0``."""
        return self._ref

    def set_reference(self, reference: ArrayLike) -> None:
        """Replace the undeformed frame ``I_0``."""
        ref = to_gray(reference)
        if ref.shape[0] % self.rows or ref.shape[1] % self.cols:
            raise ValueError(f"reference {ref.shape} does not tile into {self.rows}x{self.cols}")
        self._ref = np.ascontiguousarray(ref)
        if self.preset == "lk":
            self._lk = FixedReferenceFlow(self._ref)

    def pixel_flow(self, image: ArrayLike) -> NDArray[np.float32]:
        """Dense flow ``(H, W, 2)`` in pixels (x along columns, y along rows) from ``I_0``."""
        gray = to_gray(image)
        if gray.shape != self._ref.shape:
            raise ValueError(f"image {gray.shape} does not match reference {self._ref.shape}")
        return self._calc(np.ascontiguousarray(gray)).copy()

    def _calc(self, gray: NDArray[np.uint8]) -> NDArray[np.float32]:
        if self._lk is not None:
            return self._lk.calc_unchecked(gray)
        return self._dis.calc(self._ref, gray, None)

    def shear(self, image: ArrayLike) -> NDArray[np.float32]:
        """Shear ``(rows, cols, 2)`` in mm (u, v components) of ``image`` relative to ``I_0``."""
        cells = np.empty((2, self.rows, self.cols), dtype=np.float32)
        pool_flow(self.pixel_flow(image), self.mm_per_px, cells[0], cells[1])
        return np.ascontiguousarray(cells.transpose(1, 2, 0))

    def shear_into(
        self, gray: NDArray[np.uint8], out_u: NDArray[np.float32], out_v: NDArray[np.float32]
    ) -> None:
        """:meth:`shear` of a C-contiguous grey frame of the reference's shape, written into
        the ``(rows, cols)`` arrays ``out_u, out_v`` (no input checks: the sensor's hot path)."""
        pool_flow(self._calc(gray), self.mm_per_px, out_u, out_v)


# ------------------------------------------------------------------ compiled kernels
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
