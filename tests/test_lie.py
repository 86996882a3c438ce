"""Tests of gromp_policies.lie: SO(3)/SE(3) exp/log, rigidity checks and the geodesic mean."""

import numpy as np
import pytest
from scipy.linalg import logm
from scipy.spatial.transform import Rotation

from gromp_policies.lie import (
    NEAR_PI_TOL,
    TAYLOR_ANGLE_TOL,
    check_rigid,
    geodesic_mean,
    matrix_to_pose9,
    pose9_to_matrix,
    rot_xyz,
    se3_exp,
    se3_inv,
    se3_log,
    skew,
    so3_exp,
    so3_log,
)

AXES = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [1, -2, 3], [-1, -1, -1]], dtype=float)
AXES /= np.linalg.norm(AXES, axis=1, keepdims=True)
EDGE_ANGLES = [
    0.0,
    1e-12,
    1e-9,
    1e-6,
    1e-3,
    TAYLOR_ANGLE_TOL,
    TAYLOR_ANGLE_TOL * 1.001,
    np.pi - NEAR_PI_TOL * 1.001,
    np.pi - NEAR_PI_TOL,
    np.pi - 1e-4,
    np.pi - 1e-6,
    np.pi - 1e-9,
    np.pi,
]


def random_twists(rng, n, max_angle=np.pi - 1e-3):
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.uniform(0, max_angle, size=(n, 1))
    return np.concatenate([axis * angle, rng.normal(size=(n, 3))], axis=1)


def edge_twists(rng):
    rows = [np.r_[a * ang, rng.normal(size=3)] for ang in EDGE_ANGLES for a in AXES]
    rows += [np.r_[0, 0, 0, rng.normal(size=3)] for _ in range(5)]  # pure translations
    return np.array(rows)


def vee4(L):
    return np.r_[L[2, 1], L[0, 2], L[1, 0], L[:3, 3]]


def test_skew_matches_cross():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(2, 5, 3))
    np.testing.assert_allclose((skew(a) @ b[..., None])[..., 0], np.cross(a, b), atol=1e-15)


def test_so3_exp_matches_scipy():
    rng = np.random.default_rng(1)
    w = np.concatenate([random_twists(rng, 200)[:, :3], edge_twists(rng)[:, :3]])
    np.testing.assert_allclose(so3_exp(w), Rotation.from_rotvec(w).as_matrix(), atol=1e-12)


def test_so3_log_matches_scipy_below_pi():
    rng = np.random.default_rng(2)
    w = np.concatenate([random_twists(rng, 200)[:, :3], edge_twists(rng)[:-5, :3]])
    w = w[np.linalg.norm(w, axis=1) < np.pi - 1e-6]  # unique log: same sign as scipy
    R = Rotation.from_rotvec(w).as_matrix()
    np.testing.assert_allclose(so3_log(R), Rotation.from_matrix(R).as_rotvec(), atol=1e-9)
    np.testing.assert_allclose(so3_log(R), w, atol=1e-9)


@pytest.mark.parametrize("axis", AXES)
def test_so3_log_exactly_pi(axis):
    R = Rotation.from_rotvec(np.pi * axis).as_matrix()
    w = so3_log(R)
    assert np.linalg.norm(w) == pytest.approx(np.pi, abs=1e-12)
    # at pi, +-axis are both valid logarithms
    assert min(np.abs(w - np.pi * axis).max(), np.abs(w + np.pi * axis).max()) < 1e-9
    np.testing.assert_allclose(so3_exp(w), R, atol=1e-12)


def test_se3_exp_log_round_trip_random_and_edges():
    rng = np.random.default_rng(3)
    xi = np.concatenate([random_twists(rng, 500), edge_twists(rng)])
    T = se3_exp(xi)
    np.testing.assert_allclose(se3_exp(se3_log(T)), T, atol=1e-9)
    # log(exp(xi)) == xi where the log is unique (|omega| < pi)
    inside = np.linalg.norm(xi[:, :3], axis=1) < np.pi - 1e-6
    np.testing.assert_allclose(se3_log(T[inside]), xi[inside], atol=1e-9)


def test_se3_exp_log_round_trip_random_poses():
    rng = np.random.default_rng(4)
    T = np.tile(np.eye(4), (300, 1, 1))
    T[:, :3, :3] = Rotation.random(300, random_state=5).as_matrix()
    T[:, :3, 3] = rng.normal(size=(300, 3))
    np.testing.assert_allclose(se3_exp(se3_log(T)), T, atol=1e-9)


def test_identity_and_pure_translation():
    np.testing.assert_array_equal(se3_log(np.eye(4)), np.zeros(6))
    np.testing.assert_array_equal(se3_exp(np.zeros(6)), np.eye(4))
    T = np.eye(4)
    T[:3, 3] = [0.1, -2.0, 3.0]
    np.testing.assert_allclose(se3_log(T), [0, 0, 0, 0.1, -2.0, 3.0], atol=1e-15)


def test_se3_log_matches_scipy_logm():
    """Independent reference: the matrix logarithm of the 4x4 transform."""
    rng = np.random.default_rng(6)
    xi = random_twists(rng, 40, max_angle=np.pi - 0.2)
    T = se3_exp(xi)
    for Ti, l in zip(T, se3_log(T)):
        np.testing.assert_allclose(l, vee4(np.real(logm(Ti))), atol=1e-9)


def test_se3_exp_matches_scipy_expm():
    from scipy.linalg import expm

    rng = np.random.default_rng(7)
    for x in random_twists(rng, 20):
        X = np.zeros((4, 4))
        X[:3, :3] = skew(x[:3])
        X[:3, 3] = x[3:]
        np.testing.assert_allclose(se3_exp(x), expm(X), atol=1e-12)


def test_tiny_angles_are_accurate():
    for ang in [1e-12, 1e-9, 1e-6, 1e-4]:
        xi = np.array([ang, 0, 0, 0.0, 1.0, 0.0])
        T = se3_exp(xi)
        # exact: R = rot_x(ang), p = V v with V v = [0, sin(a)/a, (1 - cos a)/a]
        assert T[1, 3] == pytest.approx(np.sin(ang) / ang, rel=1e-15)
        assert T[2, 3] == pytest.approx(2 * np.sin(ang / 2) ** 2 / ang, rel=1e-12)
        np.testing.assert_allclose(se3_log(T), xi, rtol=1e-12, atol=1e-18)


def test_batched_shapes():
    rng = np.random.default_rng(8)
    xi = random_twists(rng, 24).reshape(2, 3, 4, 6)
    T = se3_exp(xi)
    assert T.shape == (2, 3, 4, 4, 4)
    assert se3_log(T).shape == (2, 3, 4, 6)
    assert so3_exp(xi[..., :3]).shape == (2, 3, 4, 3, 3)
    assert so3_log(T[..., :3, :3]).shape == (2, 3, 4, 3)
    np.testing.assert_allclose(se3_log(T), xi, atol=1e-9)
    np.testing.assert_allclose(se3_exp(xi[1, 2]), T[1, 2])
    assert se3_log(np.zeros((0, 4, 4))).shape == (0, 6)
    assert se3_exp(np.zeros(6)).shape == (4, 4)


def test_bad_input_raises():
    with pytest.raises(ValueError, match="twists"):
        se3_exp(np.zeros(5))
    with pytest.raises(ValueError, match="NaN"):
        se3_exp(np.full(6, np.nan))
    with pytest.raises(ValueError, match=r"\(\.\.\., 4, 4\)"):
        se3_log(np.eye(3))
    with pytest.raises(ValueError, match="NaN"):
        se3_log(np.full((4, 4), np.inf))
    with pytest.raises(ValueError, match="rotation"):
        so3_log(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="NaN"):
        so3_exp([np.nan, 0, 0])


def test_check_rigid():
    T = se3_exp(np.array([0.3, 0.2, 0.1, 1, 2, 3]))
    np.testing.assert_array_equal(check_rigid(T), T)
    check_rigid(T.astype(np.float32))  # float32 round-off is accepted
    bad = T.copy()
    bad[:3, :3] *= 1.01
    with pytest.raises(ValueError, match="pose is not a rigid"):
        check_rigid(bad, name="pose")
    mirror = T.copy()
    mirror[:3, 2] *= -1
    with pytest.raises(ValueError, match="det"):
        check_rigid(mirror)
    many = np.tile(T, (100, 1, 1))  # the large-batch code path
    check_rigid(many)
    many[57] = mirror
    with pytest.raises(ValueError, match="det"):
        check_rigid(many)
    many[57] = bad
    with pytest.raises(ValueError, match="not a rigid"):
        check_rigid(many)
    bottom = T.copy()
    bottom[3, 0] = 0.5
    with pytest.raises(ValueError, match="bottom row"):
        check_rigid(bottom)
    with pytest.raises(ValueError, match="NaN"):
        check_rigid(np.full((2, 4, 4), np.nan))
    with pytest.raises(ValueError, match="shape"):
        check_rigid(np.eye(3))


def test_geodesic_mean_symmetric_recovers_center():
    rng = np.random.default_rng(9)
    M = se3_exp(np.array([0.4, -0.3, 1.2, 0.5, -0.2, 0.1]))
    xi = random_twists(rng, 30, max_angle=1.0) * 0.5
    T = np.concatenate([M @ se3_exp(xi), M @ se3_exp(-xi)])
    np.testing.assert_allclose(geodesic_mean(T), M, atol=1e-9)


def test_geodesic_mean_weights_and_translations():
    rng = np.random.default_rng(10)
    T = np.tile(np.eye(4), (50, 1, 1))
    T[:, :3, 3] = rng.normal(size=(50, 3))
    w = rng.uniform(0.1, 1.0, size=50)
    np.testing.assert_allclose(geodesic_mean(T)[:3, 3], T[:, :3, 3].mean(0), atol=1e-12)
    np.testing.assert_allclose(geodesic_mean(T)[:3, :3], np.eye(3), atol=1e-12)
    wm = (w[:, None] * T[:, :3, 3]).sum(0) / w.sum()
    np.testing.assert_allclose(geodesic_mean(T, weights=w)[:3, 3], wm, atol=1e-12)
    # weights that select one pose return that pose
    A = se3_exp(random_twists(rng, 3, max_angle=1.0))
    np.testing.assert_allclose(geodesic_mean(A, weights=[0, 1, 0]), A[1], atol=1e-9)


def test_geodesic_mean_satisfies_karcher_condition():
    rng = np.random.default_rng(11)
    T = se3_exp(random_twists(rng, 400, max_angle=1.2) * 0.7)
    M = geodesic_mean(T, tol=1e-13)
    grad = se3_log(se3_inv(M) @ T).mean(axis=0)
    assert np.linalg.norm(grad) < 1e-12
    # leading dims are all samples
    np.testing.assert_allclose(geodesic_mean(T.reshape(20, 20, 4, 4), tol=1e-13), M, atol=1e-10)


def test_geodesic_mean_errors():
    with pytest.raises(ValueError, match="no transforms"):
        geodesic_mean(np.zeros((0, 4, 4)))
    with pytest.raises(ValueError, match="weights"):
        geodesic_mean(np.tile(np.eye(4), (3, 1, 1)), weights=[1, -1, 1])
    with pytest.raises(ValueError, match="sum to zero"):
        geodesic_mean(np.tile(np.eye(4), (3, 1, 1)), weights=[0, 0, 0])
    with pytest.raises(ValueError, match="shape"):
        geodesic_mean(np.tile(np.eye(4), (3, 1, 1)), weights=[1, 1])
    with pytest.raises(ValueError, match="NaN"):
        geodesic_mean(np.full((2, 4, 4), np.nan))
    for tol in (float("nan"), -1.0, 0.0):
        with pytest.raises(ValueError, match="tol must be a positive number"):
            geodesic_mean(np.tile(np.eye(4), (3, 1, 1)), tol=tol)


def test_existing_pose9_helpers_still_round_trip():
    T = se3_exp(np.array([0.1, 0.2, -0.3, 0.5, 0.6, 0.7]))
    np.testing.assert_allclose(pose9_to_matrix(matrix_to_pose9(T)), T, atol=1e-15)


def test_rot_xyz_is_fixed_axis_x_then_y_then_z():
    a, b, c = 0.3, -0.7, 1.9
    expected = so3_exp([0.0, 0.0, c]) @ so3_exp([0.0, b, 0.0]) @ so3_exp([a, 0.0, 0.0])
    np.testing.assert_allclose(rot_xyz([a, b, c]), expected, atol=1e-12)
    batch = rot_xyz(np.zeros((2, 5, 3)))
    assert batch.shape == (2, 5, 3, 3)
    np.testing.assert_allclose(batch, np.broadcast_to(np.eye(3), (2, 5, 3, 3)), atol=0)
    with pytest.raises(ValueError, match="angles"):
        rot_xyz([1.0, 2.0])


def test_blocked_large_batches_match_small_ones():
    """Batches above the cache block size are processed in blocks with identical results."""
    from gromp_envs.geometry import _CACHE_BLOCK, relative_log_soa

    rng = np.random.default_rng(11)
    n = 2 * _CACHE_BLOCK + 37
    T = se3_exp(rng.normal(size=(n, 6)) * 0.7)
    M = se3_exp(np.array([0.2, -0.1, 0.3, 0.5, 0.0, -0.2]))
    logs = relative_log_soa(M, T)
    np.testing.assert_array_equal(logs[:, -5:], relative_log_soa(M, T[-5:]))
    np.testing.assert_allclose(logs.T, se3_log(se3_inv(M) @ T), atol=1e-12)
    check_rigid(T)
    bad = T.copy()
    bad[-3, :3, 1] *= -1  # a reflection in the last block
    with pytest.raises(ValueError, match="det"):
        check_rigid(bad)
    bad[-3] = T[-3]
    bad[_CACHE_BLOCK + 1, 0, 0] += 1e-3
    with pytest.raises(ValueError, match="not a rigid"):
        check_rigid(bad)


def test_object_and_tool_pose_are_the_one_frame_change():
    from scipy.spatial.transform import Rotation

    from gromp_policies.lie import object_pose, tool_pose

    rng = np.random.default_rng(7)
    T_st = np.tile(np.eye(4), (5, 1, 1))
    T_st[:, :3, :3] = Rotation.random(5, random_state=1).as_matrix()
    T_st[:, :3, 3] = rng.normal(size=(5, 3))
    T_to = np.eye(4)
    T_to[:3, :3] = Rotation.from_euler("x", 0.3).as_matrix()
    T_to[:3, 3] = [0.0, 0.002, 0.04]
    T_so = object_pose(T_st, T_to)
    # against scipy's composition of the rotations and the translation by hand
    R = Rotation.from_matrix(T_st[:, :3, :3]) * Rotation.from_matrix(T_to[:3, :3])
    np.testing.assert_allclose(T_so[:, :3, :3], R.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(T_so[:, :3, 3], T_st[:, :3, 3] + T_st[:, :3, :3] @ T_to[:3, 3])
    np.testing.assert_allclose(tool_pose(T_so, T_to), T_st, atol=1e-12)
