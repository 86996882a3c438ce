"""Raw gel image rendering."""

import cv2
import numpy as np
import pytest

from gromp_envs.tactile.gel import GRID_COLS, GRID_ROWS, IMAGE_HEIGHT, IMAGE_WIDTH, MM_PER_PX
from gromp_envs.tactile.render import GelRenderer, speckle_texture, upsample_cells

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


def test_render_pair_and_saturating_compose_match_the_float_pipeline():
    r = GelRenderer(seed=5)
    rng = np.random.default_rng(0)
    d = rng.uniform(-1.5, 1.5, (GRID_ROWS, GRID_COLS, 2))
    p = rng.uniform(0.0, 400.0, (GRID_ROWS, GRID_COLS))  # bright enough to saturate at 255
    rgb, gray = r.render_pair(d, p)
    np.testing.assert_array_equal(rgb, r.render(d, p))
    np.testing.assert_array_equal(gray, r.render_gray(d, p))
    # The one-call uint8 products equal the float product clipped to 0..255 and rounded, also
    # where it over- and undershoots (light scaled up and shifted below zero).
    dots, shade = r._layers(d, p)
    shade = rng.uniform(-300.0, 700.0, shade.shape).astype(np.float32)
    img = upsample_cells(shade) * cv2.merge([dots] * 3)
    assert img.max() > 255 and img.min() < 0
    np.testing.assert_array_equal(
        r._compose_rgb(dots, shade), cv2.convertScaleAbs(np.maximum(img, 0.0))
    )
    luma = upsample_cells(cv2.transform(shade, r._luma)) * dots
    assert luma.max() > 255 and luma.min() < 0
    np.testing.assert_array_equal(
        r._compose_gray(dots, shade), cv2.convertScaleAbs(np.maximum(luma, 0.0))
    )
