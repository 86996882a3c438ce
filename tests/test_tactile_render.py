"""Raw gel image rendering."""

import cv2
import numpy as np
import pytest

from gromp_envs.tactile.gel import GRID_COLS, GRID_ROWS, IMAGE_HEIGHT, IMAGE_WIDTH, MM_PER_PX
from gromp_envs.tactile.render import (
    CONTACT_RGB,
    SHADING_HALF_PRESSURE_KPA,
    SLOPE_RGB_U,
    SLOPE_RGB_V,
    TEXTURE_MARGIN_PX,
    GelRenderer,
    speckle_texture,
)
from tests.reference.tactile import upsample_cells

ZERO_D = np.zeros((GRID_ROWS, GRID_COLS, 2))
ZERO_P = np.zeros((GRID_ROWS, GRID_COLS))


def test_reference_shape_dtype_and_determinism():
    a, b, c = GelRenderer(seed=0), GelRenderer(seed=0), GelRenderer(seed=1)
    assert a.reference.shape == (IMAGE_HEIGHT, IMAGE_WIDTH, 3)
    assert a.reference.dtype == np.uint8
    np.testing.assert_array_equal(a.reference, b.reference)
    np.testing.assert_array_equal(a.render(ZERO_D, ZERO_P), a.reference)
    assert np.abs(a.reference.astype(int) - c.reference.astype(int)).mean() > 5
    # GelSlim-like colour: green/blue dominate red.
    mean = a.reference.reshape(-1, 3).mean(axis=0)
    assert mean[1] > mean[0] and mean[2] > mean[0]


def test_pressure_lights_the_contact_patch():
    r = GelRenderer(seed=0)
    p = ZERO_P.copy()
    p[4:9, 6:12] = 50.0
    img = r.render(ZERO_D, p).astype(int)
    diff = np.abs(img - r.reference.astype(int)).sum(axis=-1)
    inside = diff[4 * 8 + 8 : 9 * 8 - 8, 6 * 8 + 8 : 12 * 8 - 8].mean()
    outside = diff[:16, :32].mean()
    assert inside > 30 and outside == 0


def test_uniform_displacement_translates_the_dots():
    r = GelRenderer(seed=0)
    d = np.zeros_like(ZERO_D)
    d[..., 0] = 2 * MM_PER_PX  # 2 px along +u (columns)
    d[..., 1] = -1 * MM_PER_PX  # 1 px along -v (rows)
    img = r.render(d, ZERO_P).astype(int)
    ref = r.reference.astype(int)
    # Dots move with the gel, the illumination stays: compare up to the smooth background.
    moved = img[20:-20, 20:-20] - np.roll(ref, (-1, 2), axis=(0, 1))[20:-20, 20:-20]
    unmoved = img[20:-20, 20:-20] - ref[20:-20, 20:-20]
    assert np.abs(moved).mean() < 0.2 * np.abs(unmoved).mean()


def test_render_validates_shapes():
    r = GelRenderer()
    with pytest.raises(ValueError):
        r.render(np.zeros((13, 18)), ZERO_P)
    with pytest.raises(ValueError):
        r.render(ZERO_D, np.zeros((18, 13)))


def test_texture_and_upsampling():
    t = speckle_texture(40, 50, seed=3)
    assert t.shape == (40, 50) and 0.0 <= t.min() and t.max() <= 1.0
    np.testing.assert_array_equal(t, speckle_texture(40, 50, seed=3))
    u = upsample_cells(np.full((GRID_ROWS, GRID_COLS, 2), 0.25))
    assert u.shape == (IMAGE_HEIGHT, IMAGE_WIDTH, 2)
    np.testing.assert_allclose(u, 0.25)


def test_gray_render_matches_rgb_luma():
    r = GelRenderer(seed=2)
    d = np.zeros_like(ZERO_D)
    d[3:10, 4:14] = (0.4, -0.3)
    p = ZERO_P.copy()
    p[3:10, 4:14] = 60.0
    gray = r.render_gray(d, p)
    assert gray.shape == (IMAGE_HEIGHT, IMAGE_WIDTH) and gray.dtype == np.uint8
    luma = cv2.cvtColor(r.render(d, p), cv2.COLOR_RGB2GRAY).astype(int)
    diff = np.abs(gray.astype(int) - luma)
    assert diff.max() <= 1  # equal up to rounding
    np.testing.assert_array_equal(r.reference_gray, r.render_gray(ZERO_D, ZERO_P))


def _reference_render(r: GelRenderer, d: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The render spelled out with OpenCV (bilinear resize, Sobel, remap) in float, for the
    compiled one to match: the dots advected by the displacement times the per-cell light."""
    m = TEXTURE_MARGIN_PX
    d = np.clip(d, -(m - 1) * r.mm_per_px, (m - 1) * r.mm_per_px).astype(np.float32)
    yy, xx = np.mgrid[0 : r.height, 0 : r.width].astype(np.float32)
    shift = upsample_cells(d) / r.mm_per_px
    dots = cv2.remap(r._texture, xx + m - shift[..., 0], yy + m - shift[..., 1], cv2.INTER_LINEAR)
    h = (p / (p + SHADING_HALF_PRESSURE_KPA)).astype(np.float32)
    gu = cv2.Sobel(h, cv2.CV_32F, 1, 0, ksize=1, scale=0.5, borderType=cv2.BORDER_REPLICATE)
    gv = cv2.Sobel(h, cv2.CV_32F, 0, 1, ksize=1, scale=0.5, borderType=cv2.BORDER_REPLICATE)
    light = r._illum + np.einsum(
        "ijk,kc->ijc", np.stack([h, gu, gv], -1), np.array([CONTACT_RGB, SLOPE_RGB_U, SLOPE_RGB_V])
    )
    return upsample_cells(light.astype(np.float32)) * dots[..., None]


def test_compiled_render_matches_an_opencv_reference():
    r = GelRenderer(seed=5)
    rng = np.random.default_rng(0)
    for k in range(4):
        d = rng.uniform(-1.5, 1.5, (GRID_ROWS, GRID_COLS, 2))
        p = rng.uniform(0.0, 400.0 if k else 0.0, (GRID_ROWS, GRID_COLS))
        rgb, gray = r.render_pair(d, p)
        np.testing.assert_array_equal(rgb, r.render(d, p))
        np.testing.assert_array_equal(gray, r.render_gray(d, p))
        ref = _reference_render(r, d, p)
        # (OpenCV's remap quantises its weights to 1/32 px: equal to a few grey levels)
        diff = np.abs(rgb.astype(float) - np.clip(np.rint(ref), 0, 255))
        assert diff.max() <= 4 and diff.mean() < 0.3
        assert np.abs(gray.astype(float) - cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)).max() <= 1
