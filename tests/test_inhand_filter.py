"""Tests of the in-hand temporal filter and the shear motion read-out (numpy only)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gromp_envs.tactile.gel import cell_centers_mm
from gromp_policies.inhand.filter import (
    FilterParams,
    SlipFilter,
    episode_increments,
    run_filter,
    shear_increment,
    slip_probability,
    wrap_angle,
)

MEAS_STD = np.array([2e-4, 2e-4, np.deg2rad(0.5)])


def _noisy(truth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return truth + rng.normal(0.0, MEAS_STD, truth.shape)


def test_constant_pose_is_averaged():
    rng = np.random.default_rng(0)
    truth = np.tile([0.001, -0.002, 0.03], (200, 1))
    z = _noisy(truth, rng)
    params = FilterParams(process_std=(1e-6, 1e-6, 1e-5))
    mean, std = run_filter(params, z, np.tile(MEAS_STD, (200, 1)))
    raw_err = np.abs(z - truth)[50:].mean(axis=0)
    filt_err = np.abs(mean - truth)[50:].mean(axis=0)
    assert np.all(filt_err < 0.25 * raw_err)
    # the reported std shrinks like 1 / sqrt(n) and stays consistent with the error
    assert np.all(std[-1] < 0.15 * MEAS_STD)
    assert np.all(filt_err < 3 * std[-1])


def test_disabled_filter_passes_measurements_through():
    rng = np.random.default_rng(1)
    z = _noisy(np.zeros((20, 3)), rng)
    mean, std = run_filter(FilterParams(enabled=False), z, np.tile(MEAS_STD, (20, 1)))
    np.testing.assert_array_equal(mean, z)
    np.testing.assert_allclose(std, np.tile(MEAS_STD, (20, 1)))


def test_slip_branch_follows_a_jump_that_the_stick_filter_lags():
    rng = np.random.default_rng(2)
    truth = np.zeros((120, 3))
    truth[60:] += [0.003, -0.002, np.deg2rad(4.0)]  # a slip between frames 59 and 60
    z = _noisy(truth, rng)
    s = np.tile(MEAS_STD, (120, 1))
    stick = FilterParams(process_std=(1e-6, 1e-6, 1e-5))
    slip = stick.replace(slip_std=(3e-3, 3e-3, 0.1), slip_prob=0.01)
    m_stick, _ = run_filter(stick, z, s)
    m_slip, _ = run_filter(slip, z, s)
    after = slice(62, 80)
    assert np.all(np.abs(m_slip[after] - truth[after]).mean(0) < 2 * MEAS_STD)
    assert np.all(np.abs(m_stick[after] - truth[after]).mean(0) > 5 * MEAS_STD)
    # before the jump the mixture still averages the noise like the stick filter
    before = slice(30, 59)
    assert np.all(np.abs(m_slip[before] - truth[before]).mean(0) < 0.5 * MEAS_STD)


def test_unmeasured_coordinate_tracks_prior_plus_shear_motion():
    params = FilterParams(
        prior_mean=(0.0, 0.0, 0.1),
        prior_std=(1e-3, 1e-3, 0.01),
        motion_gain=(1.0, 1.0, 0.8),
        measure=(True, True, False),
    )
    f = SlipFilter(params)
    motion = np.array([0.0, 0.0, 0.02])
    f.step([0.0, 0.0, 1.0], MEAS_STD)  # the angle measurement is ignored
    for _ in range(5):
        mean, _ = f.step([0.0, 0.0, -1.0], MEAS_STD, motion)
    assert mean[2] == pytest.approx(0.1 + 5 * 0.8 * 0.02)


def test_symmetric_angle_measurement_is_wrapped_by_the_period():
    period = math.radians(60.0)
    params = FilterParams(
        prior_mean=(0.0, 0.0, 0.0),
        prior_std=(1e-3, 1e-3, math.radians(2.0)),
        process_std=(1e-5, 1e-5, 1e-4),
        theta_period=period,
    )
    f = SlipFilter(params)
    for _ in range(10):
        mean, _ = f.step([0.0, 0.0, period + math.radians(1.0)], MEAS_STD)
    assert mean[2] == pytest.approx(math.radians(1.0), abs=math.radians(0.2))


def test_first_frame_combines_prior_and_measurement():
    params = FilterParams(prior_mean=(0.0, 0.0, 0.0), prior_std=(1e-3, 1e-3, 0.01))
    mean, std = SlipFilter(params).step([2e-3, 0.0, 0.0], [1e-3, 1e-3, 0.01])
    assert mean[0] == pytest.approx(1e-3)  # equal variances: the midpoint
    assert std[0] == pytest.approx(1e-3 / math.sqrt(2))


def test_slip_probability_rises_with_shear_motion():
    p = FilterParams(slip_prob=0.01, slip_shear_gain=1.0)
    assert slip_probability(p, np.zeros(3)) == pytest.approx(0.01)
    assert slip_probability(p, [1e-4, 0.0, 0.0]) > slip_probability(p, [1e-5, 0.0, 0.0]) > 0.01


def test_params_validation_and_round_trip():
    p = FilterParams(prior_mean=(0.0, 0.012, 0.0), prior_std=(1e-3, 1e-3, 0.05), slip_prob=0.1)
    q = FilterParams.from_dict(p.to_dict())
    assert q == p
    assert FilterParams.from_dict(FilterParams().to_dict()).prior_std == (math.inf,) * 3
    with pytest.raises(ValueError, match="prior_mean"):
        FilterParams(measure=(True, True, False))
    with pytest.raises(ValueError, match="process_std"):
        FilterParams(process_std=(-1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="slip_prob"):
        FilterParams(slip_prob=1.5)
    with pytest.raises(ValueError, match="unknown"):
        FilterParams.from_dict({"nope": 1})


def test_wrap_angle():
    np.testing.assert_allclose(
        wrap_angle([math.pi + 0.1, -math.pi - 0.1]), [-math.pi + 0.1, math.pi - 0.1]
    )
    assert float(wrap_angle(math.radians(61.0), math.radians(60.0))) == pytest.approx(
        math.radians(1.0)
    )


# ------------------------------------------------------------------ shear motion read-out
def _rigid_field(dy: float, dz: float, dth: float, mask: np.ndarray) -> np.ndarray:
    """Gel displacement (mm) of a rigid in-hand motion (m, rad) seen by both pads."""
    c = cell_centers_mm()
    shear = np.zeros((4, 13, 18))
    for pad, sign in ((0, -1.0), (1, 1.0)):
        # left pad u = -y (rotation about tool x is clockwise there), right pad u = +y
        t_u, t_v, om = sign * dy * 1e3, dz * 1e3, sign * dth
        shear[2 * pad] = np.where(mask, t_u - om * c[..., 1], 0.0)
        shear[2 * pad + 1] = np.where(mask, t_v + om * c[..., 0], 0.0)
    return shear


def test_shear_increment_recovers_rigid_motion():
    mask = np.zeros((13, 18), bool)
    mask[1:8, 3:10] = True  # off-centre loaded patch
    a = _rigid_field(1e-4, -5e-5, 0.0, mask)
    b = _rigid_field(1e-4 + 2e-4, -5e-5 + 1e-4, 0.004, mask)
    # b - a: translation (2e-4, 1e-4) m and 0.004 rad about the sites' origin; fitted about the
    # patch centroid c, the rotation adds -omega c_v to the u translation of each pad, which maps
    # to -0.004 c_v in tool y on both pads, and cancels between the pads in tool z.
    d = shear_increment(a, b)
    c_v = cell_centers_mm()[mask].mean(axis=0)[1] * 1e-3
    assert abs(c_v) > 1e-3
    assert d[2] == pytest.approx(0.004, rel=1e-9)
    assert d[0] == pytest.approx(2e-4 - 0.004 * c_v, rel=1e-9)
    assert d[1] == pytest.approx(1e-4, rel=1e-9)
    np.testing.assert_allclose(shear_increment(a, a), 0.0, atol=1e-15)


def test_shear_increment_ignores_unloaded_pads_and_batches():
    mask = np.zeros((13, 18), bool)
    mask[4:9, 6:12] = True
    a = _rigid_field(0.0, 0.0, 0.0, mask)
    b = _rigid_field(3e-4, 0.0, 0.0, mask)
    b[2:] = 0.0  # right pad not loaded in either frame: the left pad alone
    a[2:] = 0.0
    assert shear_increment(a, b)[0] == pytest.approx(3e-4)
    seq = np.stack([a, b, b])
    inc = episode_increments(seq)
    assert inc.shape == (3, 3) and np.all(inc[0] == 0) and np.all(inc[2] == 0)
    assert inc[1, 0] == pytest.approx(3e-4)
    with pytest.raises(ValueError, match="4, 13, 18"):
        shear_increment(np.zeros((4, 12, 18)), np.zeros((4, 12, 18)))
