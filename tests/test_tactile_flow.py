"""Optical-flow shear from gel images and pooling to the cell grid."""

import numpy as np
import pytest

from gromp_envs.tactile.flow import FLOW_PRESETS, ShearFlow, make_dis, to_gray
from gromp_envs.tactile.gel import GRID_COLS, GRID_ROWS
from gromp_envs.tactile.kernels import pool_flow
from gromp_envs.tactile.render import GelRenderer

ZERO_P = np.zeros((GRID_ROWS, GRID_COLS))


def test_pool_flow_block_average():
    f = np.zeros((104, 144, 2), np.float32)
    f[:8, :8, 0] = 1.0  # cell (0, 0)
    f[8:16, 8:16, 1] = np.arange(64).reshape(8, 8)
    u, v = np.empty((2, GRID_ROWS, GRID_COLS), np.float32)
    pool_flow(f, 1.0, u, v)
    assert u[0, 0] == pytest.approx(1.0) and u[0, 1] == 0.0
    assert v[1, 1] == pytest.approx(31.5)
    with pytest.raises(ValueError):  # frames that do not tile into the cells
        ShearFlow(np.zeros((100, 144), np.uint8))


def test_identical_frames_give_zero_shear():
    r = GelRenderer(seed=0)
    est = ShearFlow(r.reference)
    assert np.abs(est.shear(r.reference)).max() < 1e-3


@pytest.mark.parametrize("preset", FLOW_PRESETS)
def test_uniform_shift_is_measured_in_mm(preset):
    r = GelRenderer(seed=0)
    d = np.zeros((GRID_ROWS, GRID_COLS, 2))
    d[..., 0], d[..., 1] = 0.4, -0.25
    est = ShearFlow(r.reference, preset=preset)
    s = est.shear(r.render(d, ZERO_P))
    assert s.shape == (GRID_ROWS, GRID_COLS, 2) and s.dtype == np.float32
    inner = s[2:-2, 2:-2].reshape(-1, 2)
    np.testing.assert_allclose(np.median(inner, axis=0), [0.4, -0.25], atol=0.05)


def test_flow_validation():
    r = GelRenderer(seed=0)
    with pytest.raises(ValueError):
        ShearFlow(r.reference, preset="turbo")
    with pytest.raises(ValueError):
        make_dis("nope")
    with pytest.raises(TypeError):
        to_gray(r.reference.astype(np.float32))
    est = ShearFlow(r.reference)
    with pytest.raises(ValueError):
        est.shear(r.reference[:-8])
