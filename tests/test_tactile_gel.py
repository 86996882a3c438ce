"""Pure parts of the gel model: grid, planar motion, stick-slip bristles, spreading."""

import numpy as np
import pytest

from gromp_envs.tactile.gel import (
    CELL_PITCH_MM,
    GRID_COLS,
    GRID_ROWS,
    GelParams,
    bristle_update,
    cell_centers_mm,
    planar_delta,
    rigid_increment,
    slip_limit,
    spread_field,
)


def _pose(theta: float, x: float, y: float, z: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(theta), np.sin(theta)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = (x, y, z)
    return T


def test_cell_centers_layout():
    c = cell_centers_mm()
    assert c.shape == (GRID_ROWS, GRID_COLS, 2)
    np.testing.assert_allclose(np.diff(c[0, :, 0]), CELL_PITCH_MM)  # columns along +u
    np.testing.assert_allclose(np.diff(c[:, 0, 1]), CELL_PITCH_MM)  # rows along +v
    np.testing.assert_allclose(c.reshape(-1, 2).mean(axis=0), 0.0, atol=1e-12)
    assert c[0, 0, 0] == pytest.approx(-8.5 * CELL_PITCH_MM)
    assert c[0, 0, 1] == pytest.approx(-6.0 * CELL_PITCH_MM)
    with pytest.raises(ValueError):
        cell_centers_mm(rows=0)


def test_planar_delta_recovers_motion():
    T0 = _pose(0.3, 1.0, -2.0, 0.5)
    D = _pose(0.05, 0.2, -0.1)
    theta, t = planar_delta(T0, D @ T0)
    assert theta == pytest.approx(0.05)
    np.testing.assert_allclose(t, [0.2, -0.1], atol=1e-12)
    theta, t = planar_delta(np.stack([T0, T0]), np.stack([T0, D @ T0]))
    np.testing.assert_allclose(theta, [0.0, 0.05], atol=1e-12)
    with pytest.raises(ValueError):
        planar_delta(np.eye(3), np.eye(4))


def test_rigid_increment_translation_and_rotation():
    pts = cell_centers_mm()
    inc = rigid_increment(pts, 0.0, np.array([0.3, -0.2]))
    np.testing.assert_allclose(inc, np.broadcast_to([0.3, -0.2], pts.shape))
    w = 1e-4  # small rotation: increment ~ w x r (counter-clockwise)
    inc = rigid_increment(pts, w, np.zeros(2))
    np.testing.assert_allclose(inc[..., 0], -w * pts[..., 1], atol=1e-6)
    np.testing.assert_allclose(inc[..., 1], w * pts[..., 0], atol=1e-6)
    with pytest.raises(ValueError):
        rigid_increment(pts[..., :1], 0.0, np.zeros(2))


def test_slip_limit_zero_without_pressure_and_capped():
    p = np.array([0.0, 1e-6, 10.0, 50.0, 1e4])
    lim = slip_limit(p, 0.8, 50.0, 1.5, min_pressure_kpa=1e-3)
    assert lim[0] == 0.0 and lim[1] == 0.0
    assert lim[2] == pytest.approx(0.8 * 10 / 50)
    assert lim[3] == pytest.approx(0.8 * 50 / 50)
    assert lim[4] == 1.5
    with pytest.raises(ValueError):
        slip_limit(p, 1.0, 0.0, 1.5)


def test_bristle_sticks_then_saturates_then_relaxes():
    d = np.zeros((3, 2))
    lim = np.array([1.0, 1.0, 1.0])
    # Stick: small increments accumulate exactly.
    for _ in range(4):
        d = bristle_update(d, np.tile([0.1, 0.0], (3, 1)), lim)
    np.testing.assert_allclose(d[:, 0], 0.4)
    # Slip: pushing far beyond the limit keeps |d| at the limit, along the pushed direction.
    for _ in range(50):
        d = bristle_update(d, np.tile([0.1, 0.1], (3, 1)), lim)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    np.testing.assert_allclose(d[:, 0], d[:, 1], atol=0.05)
    # Partial unloading slips back to the lower limit, full unloading relaxes to zero.
    d = bristle_update(d, np.zeros((3, 2)), np.array([0.5, 0.0, 2.0]))
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), [0.5, 0.0, 1.0])
    assert np.all(d[1] == 0.0)


def test_bristle_update_validates():
    with pytest.raises(ValueError):
        bristle_update(np.zeros((3, 2)), np.zeros((2, 2)), np.ones(3))
    with pytest.raises(ValueError):
        bristle_update(np.zeros((3, 2)), np.zeros((3, 2)), np.ones(2))
    with pytest.raises(ValueError):
        bristle_update(np.zeros((3, 2)), np.zeros((3, 2)), -np.ones(3))


def test_spread_field_keeps_zero_and_uniform():
    z = np.zeros((GRID_ROWS, GRID_COLS, 2))
    assert np.all(spread_field(z, 0.5) == 0.0)
    u = np.full((GRID_ROWS, GRID_COLS, 2), 0.3)
    np.testing.assert_allclose(spread_field(u, 0.5), 0.3, rtol=1e-6)
    spike = np.zeros((GRID_ROWS, GRID_COLS))
    spike[6, 9] = 1.0
    s = spread_field(spike, 0.5)
    assert s.shape == spike.shape and 0 < s[6, 9] < 1 and s[6, 10] > 0
    assert s.sum() == pytest.approx(1.0, rel=1e-5)
    np.testing.assert_array_equal(spread_field(spike, 0.0), spike)
    with pytest.raises(ValueError):
        spread_field(np.zeros(5), 0.5)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"shear_stiffness_kpa_per_mm": 0.0},
        {"max_displacement_mm": -1.0},
        {"pressure_sigma_mm": float("nan")},
        {"spread_sigma_mm": -0.1},
        {"friction": -0.5},
    ],
)
def test_gel_params_validation(kwargs):
    with pytest.raises(ValueError):
        GelParams(**kwargs)
