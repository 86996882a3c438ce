"""Pure parts of the gel model: grid, elastic stick-slip displacement under load, spreading."""

import numpy as np
import pytest

from gromp_envs.tactile.gel import (
    CELL_AREA_MM2,
    CELL_PITCH_MM,
    GEL_SOLVE_ITERATIONS,
    GEL_SOLVE_TOL,
    GRID_COLS,
    GRID_ROWS,
    GelParams,
    cell_centers_mm,
    gel_displacement,
    spread_field,
)
from gromp_envs.tactile.kernels import gel_solve
from tests.reference.tactile import slip_limit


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


def test_slip_limit_zero_without_pressure_and_capped():
    p = np.array([0.0, 1e-6, 10.0, 50.0, 1e4])
    lim = slip_limit(p, 0.8, 50.0, 1.5, min_pressure_kpa=1e-3)
    assert lim[0] == 0.0 and lim[1] == 0.0
    assert lim[2] == pytest.approx(0.8 * 10 / 50)
    assert lim[3] == pytest.approx(0.8 * 50 / 50)
    assert lim[4] == 1.5
    with pytest.raises(ValueError):
        slip_limit(p, 1.0, 0.0, 1.5)


K = 50.0  # kPa/mm
A = CELL_AREA_MM2 * 1e-3  # N per kPa of one cell


def _patch_limit(pressure=40.0, rows=slice(3, 10), cols=slice(4, 14), blur=0.0):
    p = np.zeros((GRID_ROWS, GRID_COLS))
    p[rows, cols] = pressure
    if blur:
        p = spread_field(p, blur).astype(np.float64)
    return slip_limit(p, 1.0, K, 1.5, 1e-3), p


def _load_of(d):
    """Force (N) and torque about the gel origin (N mm) of the tractions k d."""
    tau = K * d * A
    x = cell_centers_mm()
    return tau.reshape(-1, 2).sum(axis=0), float(
        (x[..., 0] * tau[..., 1] - x[..., 1] * tau[..., 0]).sum()
    )


def test_gel_displacement_sticks_elastically():
    lim, _ = _patch_limit()
    n = int((lim > 0).sum())
    d = gel_displacement(lim, [0.3, -0.2], 0.0, K)
    # a uniform translation F / (k A n) of the contact cells, nothing outside
    np.testing.assert_allclose(d[lim > 0], np.broadcast_to([0.3, -0.2], (n, 2)) / (K * A * n))
    assert np.all(d[lim == 0] == 0.0)
    # a pure torque turns the patch about its centroid: d = phi n x (x - c)
    d = gel_displacement(lim, [0.0, 0.0], 4.0, K)
    x = cell_centers_mm()[lim > 0]
    r = x - x.mean(axis=0)
    phi = 4.0 / (K * A * float((r * r).sum()))
    np.testing.assert_allclose(d[lim > 0], phi * np.stack([-r[:, 1], r[:, 0]], axis=1), atol=1e-12)
    force, torque = _load_of(d)
    np.testing.assert_allclose(force, 0.0, atol=1e-12)
    assert torque == pytest.approx(4.0)


def test_gel_displacement_carries_the_load_with_partial_and_gross_slip():
    lim, p = _patch_limit(blur=0.8)  # a blurred patch: weak fringe cells slip first
    capacity = float((K * lim * A).sum())  # = mu * (visible normal force)
    assert capacity == pytest.approx(float(p[p > 1e-3].sum() * A), rel=1e-9)
    for frac in (0.2, 0.6, 0.95):
        load = frac * capacity * np.array([0.6, 0.8])
        d = gel_displacement(lim, load, 0.5, K)
        force, torque = _load_of(d)
        np.testing.assert_allclose(force, load, rtol=1e-6)
        assert torque == pytest.approx(0.5, abs=1e-5)
        mag = np.hypot(d[..., 0], d[..., 1])
        assert np.all(mag <= lim + 1e-12)
        slipping = mag >= lim - 1e-9
        if frac == 0.2:
            assert 0 < slipping[lim > 0].sum() < (lim > 0).sum()  # partial slip at the fringe
            inner = lim > 0.5 * lim.max()
            assert not slipping[inner].any()  # the core sticks
    # beyond the friction capacity every cell slides at its limit along the load
    d = gel_displacement(lim, [3.0 * capacity, 0.0], 0.0, K)
    mag = np.hypot(d[..., 0], d[..., 1])
    np.testing.assert_allclose(mag, lim, atol=1e-9)
    np.testing.assert_allclose(d[lim > 0][:, 1], 0.0, atol=1e-6)
    assert np.all(d[lim > 0][:, 0] > 0)


def test_gel_displacement_returns_to_zero_without_load():
    lim, _ = _patch_limit()
    for load, torque in (([0.0, 0.0], 0.0), ([1e-12, 0.0], 0.0)):
        assert np.abs(gel_displacement(lim, load, torque, K)).max() < 1e-12
    assert np.all(gel_displacement(np.zeros((GRID_ROWS, GRID_COLS)), [1.0, 0.0], 0.0, K) == 0.0)
    with pytest.raises(ValueError):
        gel_displacement(-lim, [1.0, 0.0], 0.0, K)
    with pytest.raises(ValueError):
        gel_displacement(lim, [1.0, 0.0, 0.0], 0.0, K)
    with pytest.raises(ValueError):
        gel_displacement(lim, [1.0, 0.0], 0.0, 0.0)


def test_compiled_gel_solve_matches_the_reference():
    rng = np.random.default_rng(7)
    centers = cell_centers_mm()
    slipped = 0
    for trial in range(40):
        rows = slice(int(rng.integers(0, 6)), int(rng.integers(7, 13)))
        cols = slice(int(rng.integers(0, 8)), int(rng.integers(9, 18)))
        lim, _ = _patch_limit(rng.uniform(5.0, 80.0), rows, cols, blur=rng.uniform(0.0, 1.0))
        capacity = float((K * lim * A).sum())
        load = rng.normal(size=2) * capacity * rng.uniform(0.0, 0.8)
        torque = float(rng.normal() * capacity * rng.uniform(0.0, 3.0))
        if trial % 10 == 9:
            load *= 4.0  # gross slip
        want = gel_displacement(lim, load, torque, K)
        region = np.zeros((GRID_ROWS, GRID_COLS), np.int64)
        got = np.zeros((GRID_ROWS, GRID_COLS, 2))
        gel_solve(lim, centers, region, 0, np.array([*load, torque]), K, CELL_AREA_MM2,
                  GEL_SOLVE_ITERATIONS, GEL_SOLVE_TOL, got)  # fmt: skip
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-7 * max(lim.max(), 1e-3))
        slipped += int((np.hypot(want[..., 0], want[..., 1]) >= lim - 1e-9)[lim > 0].any())
    assert slipped > 10  # partial and gross slip were exercised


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
