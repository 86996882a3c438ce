"""Tests of gromp_policies.manifold.TaskManifold on synthetic data with known structure."""

import doctest

import numpy as np
import pytest

import gromp_policies.manifold
from gromp_policies.lie import se3_exp, se3_inv, se3_log
from gromp_policies.manifold import FORMAT_VERSION, PAPER, QR_BLOCK, TaskManifold, tall_qr_r

PITCH = 2.5e-3  # M20 coarse thread, m per turn
SCREW = np.array([0.0, 0.0, 1.0, 0.0, 0.0, PITCH / (2 * np.pi)])  # per rad about z
BASE = se3_exp(np.array([0.1, -0.2, 0.3, 0.4, 0.05, 0.2]))


def paper_fit(*args, **kwargs):
    """``TaskManifold.fit`` with the paper's method (variant, hard projection, no spin axis)."""
    return TaskManifold.fit(*args, **{**PAPER, **kwargs})


def screw_poses(rng, n_eps=6, T=40, noise=(1e-4, 2e-6), span=2.5):
    eps = []
    for _ in range(n_eps):
        s = np.linspace(-span, span, T) + rng.normal() * 0.05
        xi = s[:, None] * SCREW
        xi[:, :3] += rng.normal(size=(T, 3)) * noise[0]
        xi[:, 3:] += rng.normal(size=(T, 3)) * noise[1]
        eps.append(BASE @ se3_exp(xi))
    return eps


def planar_poses(rng, n=300):
    xi = np.zeros((n, 6))
    xi[:, 2] = rng.uniform(-0.5, 0.5, n)  # yaw
    xi[:, 3:5] = rng.uniform(-0.02, 0.02, (n, 2))  # x, y
    T = se3_exp(xi)
    T[:, 2, 3] = 0.05  # on a table
    return BASE @ T


def paper_losses(m):
    """Eq. (proj_loss) written out literally, as an independent reference."""
    Xn = m.twists / np.repeat(m.scale, 3)
    P = m.components
    out = []
    for i in range(7):
        Pi = np.concatenate([P[:, :i], np.zeros((6, 6 - i))], axis=1)
        Xi = Xn @ Pi @ P.T
        out.append(np.linalg.norm(Xn - Xi, axis=1).sum() / np.linalg.norm(Xn, axis=1).sum() + i / 6)
    return np.array(out)


@pytest.fixture(scope="module")
def screw():
    return paper_fit(screw_poses(np.random.default_rng(0)))


def test_screw_dominant_component_is_screw_axis(screw):
    expected = SCREW / np.repeat(screw.scale, 3)
    expected /= np.linalg.norm(expected)
    assert abs(screw.components[:, 0] @ expected) > 0.9999
    sv = screw.singular_values
    assert np.all(np.diff(sv) <= 0)
    assert sv[1] / sv[0] < 1e-2
    np.testing.assert_allclose(screw.components.T @ screw.components, np.eye(6), atol=1e-12)


def test_screw_loss_curve(screw):
    L = screw.projection_loss()
    assert L.shape == (7,)
    np.testing.assert_allclose(L, paper_losses(screw), atol=1e-12)
    assert L[0] == pytest.approx(1.0)
    assert L[6] == pytest.approx(1.0)
    assert int(np.argmin(L)) == 1 == screw.best_dim


def test_screw_on_and_off_manifold():
    m = paper_fit(screw_poses(np.random.default_rng(1), noise=(0.0, 0.0)))
    s = np.linspace(-2.0, 2.0, 9)
    on = BASE @ se3_exp(s[:, None] * SCREW)
    assert m.residual(on, 1).max() < 1e-9
    rng = np.random.default_rng(2)
    # perturbations orthogonal to the screw axis in normalised tangent coordinates
    sc = np.repeat(m.scale, 3)
    d = rng.normal(size=(9, 6)) * 0.05
    d -= (d @ m.components[:, :1]) * m.components[:, 0]
    off = m.mean @ se3_exp(se3_log(se3_inv(m.mean) @ on) + d * sc)
    assert m.residual(off, 1).min() > 1e-3
    proj = m.project(off, 1)
    assert m.residual(proj, 1).max() < 1e-9
    np.testing.assert_allclose(proj, on, atol=1e-9)
    # body-frame perturbations: the result is back on the screw, near where it started
    body = on @ se3_exp(rng.normal(size=(9, 6)) * np.array([0.02, 0.02, 0, 1e-3, 1e-3, 0]))
    pb = m.project(body, 1)
    assert m.residual(pb, 1).max() < 1e-9
    assert np.abs(pb[:, :3, 3] - on[:, :3, 3]).max() < 5e-3
    # projecting is idempotent
    np.testing.assert_allclose(m.project(proj, 1), proj, atol=1e-12)


def test_planar_sliding_has_three_components():
    m = paper_fit(planar_poses(np.random.default_rng(3)))
    sv = m.singular_values
    assert sv[2] > 0.1 * sv[0]
    assert sv[3] < 1e-9 * sv[0]
    # the three axes span (yaw, x, y) of the table frame
    Pin = m.components[:, :3]
    for k in (0, 1, 5):  # roll, pitch, z are absent
        assert np.linalg.norm(Pin[k]) < 1e-9
    L = m.projection_loss()
    np.testing.assert_allclose(L, paper_losses(m), atol=1e-12)
    assert m.best_dim == 3
    assert L[3] == pytest.approx(0.5, abs=1e-9)
    poses = planar_poses(np.random.default_rng(4), 10)
    np.testing.assert_allclose(m.project(poses, 3), poses, atol=1e-12)
    # a lifted / tilted pose goes back to the table plane
    lifted = poses @ se3_exp(np.array([0.05, -0.03, 0, 0, 0, 0.01]))
    in_table = se3_inv(BASE) @ m.project(lifted, 3)
    assert np.abs(in_table[:, 2, 3] - 0.05).max() < 1e-3
    np.testing.assert_allclose(in_table[:, 2, :3], np.tile([0.0, 0, 1], (10, 1)), atol=1e-9)
    assert m.residual(m.project(lifted, 3), 3).max() < 1e-9


def test_dim6_identity_and_dim0_mean(screw):
    rng = np.random.default_rng(5)
    T = se3_exp(rng.normal(size=(7, 6)) * 0.5)
    np.testing.assert_allclose(screw.project(T, 6), T, atol=1e-12)
    np.testing.assert_allclose(screw.project(T, 0), np.broadcast_to(screw.mean, T.shape))
    np.testing.assert_allclose(screw.residual(T, 6), 0, atol=1e-15)
    res = screw.residual(T, np.int64(0))
    xn = se3_log(se3_inv(screw.mean) @ T) / np.repeat(screw.scale, 3)
    np.testing.assert_allclose(res, np.linalg.norm(xn, axis=1), rtol=1e-12)


def test_batch_shapes(screw):
    rng = np.random.default_rng(6)
    T = se3_exp(rng.normal(size=(2, 3, 5, 6)) * 0.3)
    P = screw.project(T, 2)
    assert P.shape == (2, 3, 5, 4, 4)
    assert screw.residual(T, 2).shape == (2, 3, 5)
    np.testing.assert_allclose(P[1, 2], screw.project(T[1, 2], 2), atol=1e-15)
    np.testing.assert_allclose(P[1, 2, 3], screw.project(T[1, 2, 3], 2), atol=1e-15)
    assert screw.project(T[0, 0, 0], 1).shape == (4, 4)
    assert screw.residual(T[0, 0, 0], 1).shape == ()


def test_input_containers_agree():
    eps = screw_poses(np.random.default_rng(7), n_eps=3, T=10)
    a = paper_fit(eps)
    b = paper_fit(np.concatenate(eps))
    c = paper_fit([{"T_so": e, "action": np.zeros((10, 9))} for e in eps])
    for m in (b, c):
        np.testing.assert_allclose(m.mean, a.mean, atol=1e-12)
        np.testing.assert_allclose(m.components, a.components, atol=1e-9)
        np.testing.assert_allclose(m.projection_loss(), a.projection_loss(), atol=1e-12)
    assert a.n_poses == 30


def test_an_empty_episode_is_ignored_with_a_warning():
    eps = screw_poses(np.random.default_rng(7), n_eps=3, T=10)
    with pytest.warns(UserWarning, match=r"1 empty episode\(s\) ignored \(indices \[1\]\)"):
        m = paper_fit([eps[0], np.zeros((0, 4, 4)), eps[1], eps[2]])
    np.testing.assert_allclose(m.components, paper_fit(eps).components, atol=1e-12)


def test_save_load_round_trip(screw, tmp_path):
    path = tmp_path / "manifold.npz"
    screw.save(path)
    m = TaskManifold.load(path)
    for k in ("mean", "components", "singular_values", "scale", "twists"):
        np.testing.assert_array_equal(getattr(m, k), getattr(screw, k))
    np.testing.assert_array_equal(m.projection_loss(), screw.projection_loss())
    T = se3_exp(np.random.default_rng(8).normal(size=(4, 6)))
    np.testing.assert_array_equal(m.project(T, 2), screw.project(T, 2))
    # exact path, no suffix added
    other = tmp_path / "manifold.bin"
    screw.save(other)
    assert other.exists() and not (tmp_path / "manifold.bin.npz").exists()


def test_digest_names_what_projects_not_where_it_lies(screw, tmp_path):
    screw.save(tmp_path / "a.npz")
    (tmp_path / "sub").mkdir()
    screw.save(tmp_path / "sub" / "b.npz")
    a, b = TaskManifold.load(tmp_path / "a.npz"), TaskManifold.load(tmp_path / "sub" / "b.npz")
    assert len(screw.digest()) == 16
    assert a.digest() == b.digest() == screw.digest()
    # another fit (one pose fewer), another dim's projection basis or variant: another digest
    poses = screw_poses(np.random.default_rng(0))
    assert paper_fit(poses).digest() != paper_fit([e[:-1] for e in poses]).digest()
    assert TaskManifold.fit(poses, variant="goal").digest() != paper_fit(poses).digest()


def _write(path, **arrays):
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def test_load_errors(screw, tmp_path):
    good = tmp_path / "good.npz"
    screw.save(good)
    data = dict(np.load(good))
    bad_version = tmp_path / "v.npz"
    _write(bad_version, **{**data, "format_version": np.array(FORMAT_VERSION + 1)})
    with pytest.raises(ValueError, match="format_version"):
        TaskManifold.load(bad_version)
    wrong_kind = tmp_path / "k.npz"
    _write(wrong_kind, **{**data, "kind": np.array("something.else")})
    with pytest.raises(ValueError, match="not a task-manifold file"):
        TaskManifold.load(wrong_kind)
    missing = tmp_path / "m.npz"
    _write(missing, **{k: v for k, v in data.items() if k != "components"})
    with pytest.raises(ValueError, match="misses entries.*components"):
        TaskManifold.load(missing)
    bad_shape = tmp_path / "s.npz"
    _write(bad_shape, **{**data, "components": np.eye(5)})
    with pytest.raises(ValueError, match="components"):
        TaskManifold.load(bad_shape)
    truncated = tmp_path / "t.npz"
    truncated.write_bytes(good.read_bytes()[:200])
    with pytest.raises(ValueError, match="not a readable"):
        TaskManifold.load(truncated)
    garbage = tmp_path / "g.npz"
    garbage.write_bytes(b"definitely not a zip file")
    with pytest.raises(ValueError, match="not a readable"):
        TaskManifold.load(garbage)
    with pytest.raises(FileNotFoundError):
        TaskManifold.load(tmp_path / "nope.npz")


def test_too_few_poses_are_refused_with_the_count_needed():
    for poses in (BASE[None], np.stack([BASE] * 5)):
        with pytest.raises(ValueError, match=r"at least 6 poses .* got \d pose\(s\) in 1 traj"):
            TaskManifold.fit(poses)
    with pytest.raises(ValueError, match="got 4 pose"):
        TaskManifold.fit([np.stack([BASE] * 2), np.stack([BASE] * 2)])


def test_degenerate_identical_poses():
    m = paper_fit(np.stack([BASE] * 6))
    np.testing.assert_allclose(m.mean, BASE, atol=1e-12)
    np.testing.assert_array_equal(m.scale, [1.0, 1.0])
    np.testing.assert_array_equal(m.singular_values, np.zeros(6))
    np.testing.assert_allclose(m.projection_loss(), np.arange(7) / 6)
    assert m.best_dim == 0
    T = se3_exp(np.array([0.1, 0, 0, 0, 0.2, 0]))
    assert np.isfinite(m.project(T, 3)).all()
    np.testing.assert_allclose(m.project(T, 6), T, atol=1e-12)


def test_degenerate_zero_rotation_spread():
    rng = np.random.default_rng(9)
    xi = np.zeros((50, 6))
    xi[:, 3] = rng.uniform(-0.05, 0.05, 50)  # slide along x only
    m = paper_fit(BASE @ se3_exp(xi))
    assert m.scale[0] == 1.0
    assert np.all(np.isfinite(m.projection_loss()))
    assert m.best_dim == 1
    assert m.singular_values[1] < 1e-12 * m.singular_values[0]
    tilted = BASE @ se3_exp(np.array([0.1, 0.0, 0.0, 0.01, 0.0, 0.0]))
    proj = m.project(tilted, 1)
    np.testing.assert_allclose(proj[:3, :3], BASE[:3, :3], atol=1e-12)  # rotation removed


def test_degenerate_zero_translation_spread():
    rng = np.random.default_rng(10)
    xi = np.zeros((40, 6))
    xi[:, 2] = rng.uniform(-1, 1, 40)
    m = paper_fit(BASE @ se3_exp(xi))
    assert m.scale[1] == 1.0
    assert m.best_dim == 1
    assert np.all(np.isfinite(m.singular_values))


def test_fit_and_project_errors(screw):
    T = np.tile(np.eye(4), (5, 1, 1))
    T[2, 0, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        paper_fit(T)
    S = np.tile(np.eye(4), (5, 1, 1))
    S[1, :3, :3] *= 2.0  # scaled, not rigid
    with pytest.raises(ValueError, match="not a rigid"):
        paper_fit(S)
    with pytest.raises(ValueError, match="no poses"):
        paper_fit(np.zeros((0, 4, 4)))
    with pytest.raises(ValueError, match="no episodes"):
        paper_fit([])
    with pytest.raises(ValueError, match="episode 1"):
        paper_fit([np.eye(4)[None], np.eye(3)])
    with pytest.raises(TypeError):
        paper_fit("poses")
    with pytest.raises(ValueError, match="dim"):
        screw.project(np.eye(4), 7)
    with pytest.raises(TypeError, match="dim"):
        screw.project(np.eye(4), 1.5)
    with pytest.raises(ValueError, match="NaN"):
        screw.project(np.full((4, 4), np.nan), 1)
    with pytest.raises(ValueError, match="not a rigid"):
        screw.residual(2 * np.eye(4), 1)


def test_doctests():
    assert doctest.testmod(gromp_policies.manifold).failed == 0


def test_project_near_pi_relative_rotation(screw):
    """Poses rotated by ~pi from the mean take the log map's near-pi branch."""
    axes = np.array([[1.0, 0, 0], [0, 1, 0], [1, 1, 1]]) / np.array([[1], [1], [np.sqrt(3)]])
    xi = np.concatenate([axes * (np.pi - 1e-7), np.full((3, 3), 0.01)], axis=1)
    T = screw.mean @ se3_exp(xi)
    np.testing.assert_allclose(screw.project(T, 6), T, atol=1e-9)
    np.testing.assert_allclose(
        screw.residual(T, 0), np.linalg.norm(xi / np.repeat(screw.scale, 3), axis=1), rtol=1e-6
    )


def paper_projection(m, T, dim):
    """The rollout projection written out with the public Lie helpers, as a reference."""
    s6 = np.repeat(m.scale, 3)
    xn = se3_log(se3_inv(m.mean) @ T) / s6
    Pi = m.components[:, :dim]
    return m.mean @ se3_exp((xn @ Pi @ Pi.T) * s6)


@pytest.mark.parametrize("spread", [0.0, 1e-9, 1e-3, 0.3, 1.5])
def test_short_chunk_projection_matches_reference(screw, spread):
    """Chunks take the fused small-batch kernel: same values as the formula, all dims."""
    rng = np.random.default_rng(int(spread * 1e9) % 1000)
    xi = rng.normal(size=(8, 6)) * spread
    xi[:, 3:] *= 0.05
    T = screw.mean @ se3_exp(xi)
    T[0] = screw.mean  # exactly at the mean: zero twist
    for dim in range(7):
        expected = paper_projection(screw, T, dim)
        np.testing.assert_allclose(screw.project(T, dim), expected, rtol=0, atol=1e-12)
        res = screw.residual(T, dim)
        out, res2 = screw.project_unchecked(T, dim, residual=True)
        np.testing.assert_allclose(out, expected, rtol=0, atol=1e-12)
        np.testing.assert_allclose(res2, res, rtol=1e-12, atol=1e-15)
    # float32-stored poses are accepted (within RIGID_TOL) like check_rigid does
    T32 = T.astype(np.float32)
    np.testing.assert_allclose(screw.project(T32, 2), paper_projection(screw, T32, 2), atol=1e-12)


def test_short_chunk_projection_rejects_invalid_poses(screw):
    T = screw.mean @ se3_exp(np.random.default_rng(3).normal(size=(8, 6)) * 0.1)
    mirrored = T.copy()
    mirrored[2, :3, 0] *= -1
    infinite = T.copy()
    infinite[5, 1, 3] = np.inf
    bottom = T.copy()
    bottom[1, 3, 3] = 1.0 + 3e-5
    scaled = T.copy()
    scaled[7, :3, :3] *= 1.0 + 3e-5
    cases = [("det", mirrored), ("NaN or inf", infinite), ("bottom row", bottom)]
    for message, bad in cases + [("not a rigid", scaled)]:
        with pytest.raises(ValueError, match=message):
            screw.project(bad, 2)
    nan = T.copy()
    nan[0, 0, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        screw.project(nan, 2)


def test_tall_qr_matches_lapack_qr():
    rng = np.random.default_rng(4)
    X = rng.normal(size=(3 * QR_BLOCK + 17, 6)) * np.array([10.0, 1.0, 1.0, 0.1, 1e-3, 1e-3])
    R = tall_qr_r(X)
    R_ref = np.linalg.qr(X, mode="r")
    np.testing.assert_allclose(np.abs(R), np.abs(R_ref), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(
        np.linalg.svd(R, compute_uv=False), np.linalg.svd(X, compute_uv=False), rtol=1e-12
    )
