"""The tube projection and the multi-turn spin handling of TaskManifold.fit."""

import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gromp_policies.lie import se3_exp
from gromp_policies.manifold import (
    DEFAULT_PROJECTION,
    DEFAULT_VARIANT,
    PAPER,
    ManifoldPreconditionWarning,
    TaskManifold,
)
from gromp_policies.manifold_spin import despin, respin, spin_spread, swing_twist
from gromp_policies.manifold_tube import DEFAULT_TUBE_QUANTILE, Tube, fit_tube

GOAL = se3_exp(np.array([0.1, -0.2, 1.0, 0.3, 0.05, 0.1]))


def approach_demos(n=12, T=40, seed=0):
    """Demonstrations converging on GOAL: a descent with a wobble that shrinks to the goal."""
    rng = np.random.default_rng(seed)
    eps = []
    for _ in range(n):
        s = np.linspace(1.0, 0.0, T)[:, None]
        start = rng.normal(0, 1, 6) * np.array([0.05, 0.05, 0.1, 0.004, 0.004, 0.0])
        xi = s * (start + np.array([0, 0, 0, 0, 0, 0.05])) + rng.normal(0, 2e-4, (T, 6)) * s
        eps.append(GOAL @ se3_exp(xi))
    return eps


def screw_demos(n=8, T=60, turns=1.8, seed=0):
    """A nut-like motion: spin about body z through ``turns`` turns while descending."""
    rng = np.random.default_rng(seed)
    eps = []
    for _ in range(n):
        th = np.linspace(0.0, 2 * np.pi * turns, T)[::-1] + rng.normal(0, 0.05)
        xi = np.zeros((T, 6))
        xi[:, 2] = th
        xi[:, 5] = 0.0025 * th / (2 * np.pi)
        xi[:, 3:5] = rng.normal(0, 1e-4, (T, 2))
        eps.append(GOAL @ se3_exp(xi))
    return eps


def test_defaults_are_the_goal_tube_and_paper_is_the_paper():
    m = TaskManifold.fit(approach_demos(), tolerance=None)
    assert (m.variant, m.projection, DEFAULT_VARIANT, DEFAULT_PROJECTION) == (
        "goal",
        "tube",
        "goal",
        "tube",
    )
    p = TaskManifold.fit(approach_demos(), tolerance=None, **PAPER)
    assert (p.variant, p.projection, p.spin_axis) == ("paper", "hard", None)
    assert m.metadata["projection"] == "tube" and p.metadata["projection"] == "hard"


@pytest.mark.parametrize("variant", ["paper", "goal"])
def test_full_range_tube_leaves_every_demonstrated_pose_where_it_is(variant):
    eps = approach_demos()
    m = TaskManifold.fit(eps, variant, projection="tube", tube_quantile=0.0, tolerance=None)
    hard = TaskManifold.fit(eps, variant, projection="hard", tolerance=None)
    T = np.concatenate(eps)
    for dim in range(7):
        np.testing.assert_allclose(m.project(T, dim), T, atol=1e-9)
    # the hard projection moves them (the demonstrations are not on its sub-manifolds)
    assert np.abs(hard.project(T, 1) - T).max() > 1e-3


def test_tube_clamps_what_lies_beyond_the_demonstrations_and_never_moves_further_away():
    eps = approach_demos()
    m = TaskManifold.fit(eps, projection="tube", tolerance=None)
    rng = np.random.default_rng(3)
    T = np.concatenate(eps)[rng.integers(0, 480, 200)]
    off = T @ se3_exp(rng.normal(0, 1, (200, 6)) * [0.02, 0.02, 0.02, 0.01, 0.01, 0.01])
    for dim in range(6):
        P = m.project(off, dim)
        y = m.components.T @ (m.anchor_twists(off) / m.twist_scale[:, None])
        yp = m.components.T @ (m.anchor_twists(P) / m.twist_scale[:, None])
        # the kept coordinates stay, the clamped ones move towards 0 (never away)
        np.testing.assert_allclose(yp[:dim], y[:dim], atol=1e-8)
        assert np.all(np.abs(yp[dim:]) <= np.abs(y[dim:]) + 1e-9)
        lo, hi = m.tube[dim].bounds(y)
        assert np.all(yp[dim:] >= lo[dim:] - 1e-8) and np.all(yp[dim:] <= hi[dim:] + 1e-8)
        moved = np.abs(yp[dim:] - y[dim:]) > 1e-9
        assert moved.any()  # some of the perturbed poses were outside the tube
        # a clamped coordinate sits on the bound it crossed
        at_bound = np.isclose(yp[dim:], lo[dim:], atol=1e-8) | np.isclose(
            yp[dim:], hi[dim:], atol=1e-8
        )
        assert np.all(at_bound[moved])


def test_zero_width_tube_is_the_hard_projection():
    eps = approach_demos()
    hard = TaskManifold.fit(eps, "goal", projection="hard", tolerance=None)
    zero = [
        Tube(np.array([0.0, 1.0]), np.zeros((2, 6)), np.zeros((2, 6)), np.zeros(6), i)
        for i in range(6)
    ]
    tube = TaskManifold(
        hard.mean,
        hard.components,
        hard.singular_values,
        hard.scale,
        hard.twists,
        variant="goal",
        episode_ends=hard.episode_ends,
        projection="tube",
        tube=zero,
    )
    off = np.concatenate(eps)[::7] @ se3_exp(np.array([0.01, 0, 0.02, 0.001, 0.002, 0]))
    for dim in range(7):
        np.testing.assert_allclose(tube.project(off, dim), hard.project(off, dim), atol=1e-10)


def test_tube_is_continuous_and_bounds_interpolate():
    Y = np.random.default_rng(0).normal(0, 1, (400, 6))
    tube = fit_tube(Y, np.zeros(6), n_bins=6, margin=0.0, n_lead=6)
    y = np.zeros((6, 2001))
    y[0] = np.linspace(0, 4, 2001)
    lo, hi = tube.bounds(y)
    assert np.abs(np.diff(hi, axis=1)).max() < 0.05 and np.abs(np.diff(lo, axis=1)).max() < 0.05
    assert np.all(lo <= 0) and np.all(hi >= 0)
    # a tube's progress is measured in its dim's kept coordinates only
    one = fit_tube(Y, np.zeros(6), n_bins=6, margin=0.0, n_lead=1)
    y_off = y.copy()
    y_off[3] += 5.0  # far off the manifold: same bounds as on it
    np.testing.assert_array_equal(one.bounds(y_off)[0], one.bounds(y)[0])
    with pytest.raises(ValueError, match="lower <= 0 <= upper"):
        Tube(np.array([0.0]), np.ones((1, 6)), np.ones((1, 6)), np.zeros(6))


def test_default_tube_spans_the_central_80_percent():
    assert DEFAULT_TUBE_QUANTILE == 0.1
    eps = approach_demos()
    m = TaskManifold.fit(eps, tolerance=None)
    assert m._tube_options[2] == DEFAULT_TUBE_QUANTILE
    T = np.concatenate(eps)
    # per clamped coordinate about 80 % of the demonstrated values stay (a pose stays when all
    # five of dim 1 do); the rest move by less than the demos' own scatter
    y = m.components.T @ (m.anchor_twists(T) / m.twist_scale[:, None])
    yp = m.components.T @ (m.anchor_twists(m.project(T, 1)) / m.twist_scale[:, None])
    kept = np.isclose(yp[1:], y[1:], rtol=0, atol=1e-9).mean()
    assert 0.7 < kept < 0.95
    moved = np.linalg.norm(m.project(T, 1)[:, :3, 3] - T[:, :3, 3], axis=1)
    spread = np.linalg.norm(T[:, :3, 3] - T[:, :3, 3].mean(axis=0), axis=1).max()
    assert 0 < moved.max() < spread
    # dim 0 has no progress to index by: its tube spans the whole motion
    np.testing.assert_allclose(m.project(T, 0), T, atol=1e-9)


def test_quantile_zero_is_the_demonstrations_full_range():
    rng = np.random.default_rng(5)
    Y = rng.normal(0, 1, (300, 6)) * [1.0, 0.5, 0.2, 0.1, 0.1, 0.05]
    tube = fit_tube(Y, np.zeros(6), n_bins=5, margin=0.0, n_lead=2, quantile=0.0)
    from gromp_policies.manifold_phase import progress_phases

    _, labels, _ = progress_phases(np.linalg.norm(Y[:, :2], axis=1), 5)
    for k in range(len(tube.centres)):
        sel = Y[np.abs(labels - k) <= 1]
        np.testing.assert_array_equal(tube.lower[k], np.minimum(sel.min(axis=0), 0.0))
        np.testing.assert_array_equal(tube.upper[k], np.maximum(sel.max(axis=0), 0.0))


def test_quantile_tube_nests_inside_the_full_range_and_narrows_with_q():
    Y = np.random.default_rng(6).normal(0, 1, (500, 6))
    tubes = [fit_tube(Y, np.zeros(6), 6, 0.0, 3, quantile=q) for q in (0.0, 0.1, 0.25, 0.45)]
    for wide, narrow in zip(tubes, tubes[1:]):
        assert np.all(narrow.lower >= wide.lower) and np.all(narrow.upper <= wide.upper)
    assert np.all(tubes[-1].upper - tubes[-1].lower < 0.5 * (tubes[0].upper - tubes[0].lower))
    # independent reference: numpy's percentile of the pooled bin samples
    k = 2
    from gromp_policies.manifold_phase import progress_phases

    _, labels, _ = progress_phases(np.linalg.norm(Y[:, :3], axis=1), 6)
    sel = Y[np.abs(labels - k) <= 1]
    np.testing.assert_allclose(tubes[2].upper[k], np.maximum(np.percentile(sel, 75, axis=0), 0))


def test_quantile_tube_pulls_in_an_outlying_demonstration_the_full_range_keeps():
    eps = approach_demos()
    outlier = eps[0] @ se3_exp(np.array([0, 0, 0, 0.02, -0.02, 0.0]))  # 28 mm to the side
    eps = [*eps[1:], outlier]
    full = TaskManifold.fit(eps, projection="tube", tube_quantile=0.0, tolerance=None)
    inner = TaskManifold.fit(eps, projection="tube", tube_quantile=0.25, tolerance=None)
    np.testing.assert_allclose(full.project(outlier, 1), outlier, atol=1e-9)
    moved = np.linalg.norm(inner.project(outlier, 1)[:, :3, 3] - outlier[:, :3, 3], axis=1)
    assert moved.max() > 5e-3
    # the quantile survives a refit (the held-out check refits per fold)
    assert inner.refit(eps)._tube_options == inner._tube_options
    assert inner._tube_options[2] == 0.25


@pytest.mark.parametrize("q", [0.5, -0.1, 1.0, float("nan"), True, "0.2"])
def test_bad_tube_quantile_is_refused(q):
    with pytest.raises(ValueError, match="tube quantile must be a number in"):
        TaskManifold.fit(approach_demos(), projection="tube", tube_quantile=q, tolerance=None)


def test_tube_round_trips_and_phase_refuses_it(tmp_path):
    eps = approach_demos()
    m = TaskManifold.fit(eps, projection="tube", tolerance=None)
    m.save(tmp_path / "m.npz")
    back = TaskManifold.load(tmp_path / "m.npz")
    assert back.projection == "tube"
    off = eps[0] @ se3_exp(np.array([0.05, 0.05, 0.0, 0.01, 0.01, 0.0]))
    np.testing.assert_array_equal(back.project(off, 2), m.project(off, 2))
    with pytest.raises(ValueError, match="projection='tube' applies to the variants"):
        TaskManifold.fit(eps, "phase", projection="tube", tolerance=None)
    with pytest.raises(ValueError, match="unknown projection 'soft'"):
        TaskManifold.fit(eps, projection="soft", tolerance=None)
    assert TaskManifold.fit(eps, "phase", tolerance=None).projection == "hard"


def test_swing_twist_against_scipy():
    rng = np.random.default_rng(1)
    axis = np.array([0.2, -0.4, 0.9])
    axis /= np.linalg.norm(axis)
    R = Rotation.random(50, random_state=2).as_matrix()
    S, phi = swing_twist(R, axis)
    twist = Rotation.from_rotvec(phi[:, None] * axis).as_matrix()
    np.testing.assert_allclose(S @ twist, R, atol=1e-12)
    # the swing has no component about the axis: it maps the axis along the great circle
    swing_vec = Rotation.from_matrix(S).as_rotvec()
    np.testing.assert_allclose(swing_vec @ axis, 0.0, atol=1e-10)
    T = np.tile(np.eye(4), (50, 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = rng.normal(size=(50, 3))
    ref = Rotation.random(random_state=3).as_matrix()
    T_sw, R_spin = despin(T, axis, ref)
    np.testing.assert_allclose(respin(T_sw, R_spin), T, atol=1e-12)


def test_multi_turn_motion_is_measured_warned_for_the_paper_and_factored_by_default():
    eps = screw_demos(turns=1.8)
    spread = spin_spread(eps)
    assert spread is not None and spread.wraps
    np.testing.assert_allclose(np.abs(spread.axis), [0, 0, 1], atol=1e-3)
    assert np.degrees(spread.max_turn) == pytest.approx(648, abs=10)
    with pytest.warns(ManifoldPreconditionWarning, match=r"through \d+ deg about its body axis"):
        TaskManifold.fit(eps, tolerance=None, **PAPER)
    m = TaskManifold.fit(eps, tolerance=None)
    assert m.spin_axis is not None and abs(m.spin_axis[2]) > 0.999
    # dim 1 is the descent along the screw axis, not a turn
    assert np.argmax(np.abs(m.components[:, 0])) == 5
    T = np.concatenate(eps)
    full = TaskManifold.fit(eps, tube_quantile=0.0, tolerance=None)
    np.testing.assert_allclose(full.project(T, 1), T, atol=1e-9)  # full range: demos stay put
    # the projection never changes the commanded spin about the axis
    off = T[::5] @ se3_exp(np.array([0.02, -0.03, 0.0, 0.003, -0.002, 0.0]))
    P = m.project(off, 1)
    _, phi_in = swing_twist(m.spin_reference.T @ off[:, :3, :3], m.spin_axis)
    _, phi_out = swing_twist(m.spin_reference.T @ P[:, :3, :3], m.spin_axis)
    np.testing.assert_allclose(np.angle(np.exp(1j * (phi_out - phi_in))), 0.0, atol=1e-9)
    # it does pull the tilted, displaced part back towards the thread line
    assert np.all(
        np.linalg.norm(P[:, :2, 3] - GOAL[:2, 3], axis=1)
        <= np.linalg.norm(off[:, :2, 3] - GOAL[:2, 3], axis=1) + 1e-9
    )


def test_single_turn_data_is_left_exactly_as_the_paper_fits_it():
    eps = approach_demos()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        auto = TaskManifold.fit(eps, "paper", projection="hard", tolerance=None)
    paper = TaskManifold.fit(eps, tolerance=None, **PAPER)
    assert auto.spin_axis is None
    np.testing.assert_array_equal(auto.mean, paper.mean)
    np.testing.assert_array_equal(auto.components, paper.components)


def test_a_motion_no_single_axis_explains_is_refused_with_numbers():
    eps = screw_demos(turns=1.5)
    rng = np.random.default_rng(4)
    tumbled = []
    for e in eps:
        flip = se3_exp(np.array([np.pi * 0.9 * rng.uniform(0.5, 1.0), 0, 0, 0, 0, 0]))
        tumbled.append(np.concatenate([e[: len(e) // 2] @ flip, e[len(e) // 2 :]]))
    with pytest.raises(ValueError, match=r"remaining rotation still spans \d+ deg"):
        TaskManifold.fit(tumbled, tolerance=None)


def test_spin_round_trips(tmp_path):
    m = TaskManifold.fit(screw_demos(), tolerance=None)
    m.save(tmp_path / "nut.npz")
    back = TaskManifold.load(tmp_path / "nut.npz")
    np.testing.assert_array_equal(back.spin_axis, m.spin_axis)
    np.testing.assert_array_equal(back.spin_reference, m.spin_reference)
    T = screw_demos(seed=5)[0] @ se3_exp(np.array([0.01, 0, 0, 0.002, 0, 0]))
    np.testing.assert_array_equal(back.project(T, 2), m.project(T, 2))


@pytest.mark.filterwarnings("error::pytest.PytestUnraisableExceptionWarning")
@pytest.mark.filterwarnings("error::ResourceWarning")
def test_load_closes_the_file_it_refuses(tmp_path):
    import gc

    m = TaskManifold.fit(approach_demos(), tolerance=None)
    m.save(tmp_path / "m.npz")
    data = (tmp_path / "m.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with warnings.catch_warnings():
        warnings.simplefilter("error", ResourceWarning)
        for name in ("cut.npz", "junk.npz"):
            with pytest.raises(ValueError, match="not a readable task-manifold"):
                TaskManifold.load(tmp_path / name)
        TaskManifold.load(tmp_path / "m.npz")
        gc.collect()


def test_tube_options_round_trip_so_a_loaded_manifold_refits_as_fitted(tmp_path):
    eps = approach_demos()
    m = TaskManifold.fit(eps, tube_bins=5, tube_margin=0.25, tube_quantile=0.0, tolerance=None)
    m.save(tmp_path / "m.npz")
    back = TaskManifold.load(tmp_path / "m.npz")
    assert back._tube_options == (5, 0.25, 0.0)
    for a, b in zip(back.refit(eps).tube, m.refit(eps).tube):
        np.testing.assert_array_equal(a.upper, b.upper)
    # a file written before the entry existed was fitted with the defaults of then
    data = dict(np.load(tmp_path / "m.npz"))
    del data["tube_options"]
    np.savez(tmp_path / "old.npz", **data)
    assert TaskManifold.load(tmp_path / "old.npz")._tube_options == (8, 0.25, 0.0)
    data["tube_options"] = np.array([5.0, 0.25, 0.7])
    np.savez(tmp_path / "bad.npz", **data)
    with pytest.raises(ValueError, match="tube_options must be"):
        TaskManifold.load(tmp_path / "bad.npz")


@pytest.mark.parametrize(
    "options, match",
    [
        ({"tube_bins": 0}, r"tube_bins must be an int >= 1, got 0"),
        ({"tube_bins": 2.5}, r"tube_bins must be an int >= 1, got 2.5"),
        ({"tube_bins": True}, r"tube_bins must be an int >= 1, got True"),
        ({"tube_margin": -1.0}, r"tube margin must be a non-negative number"),
        ({"tube_margin": float("nan")}, r"tube margin must be a non-negative number"),
        ({"tube_quantile": 0.5}, r"tube quantile must be a number in \[0, 0.5\)"),
    ],
)
def test_bad_tube_options_are_refused_by_their_own_name(options, match):
    """The goal-anchored default fits a tube; its options are checked as themselves (not as
    the phase variant's ``n_phases``), for a hard projection too (a refit may use them)."""
    eps = approach_demos()
    with pytest.raises(ValueError, match=match):
        TaskManifold.fit(eps, **options)
    with pytest.raises(ValueError, match=match):
        TaskManifold.fit(eps, projection="hard", **options)
