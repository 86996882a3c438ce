"""Tests of the task-manifold variants, the tool frame and the held-out coverage check.

References are independent of ``gromp_policies.lie``: SE(3) log / exp from scipy's rotation
vectors and the closed-form left Jacobian (checked against ``scipy.linalg.logm`` / ``expm`` of
the 4x4 matrices), the Karcher mean by its plain fixed-point iteration, the PGA by a full
``numpy.linalg.svd`` and the phase blend by ``numpy.interp``.
"""

import doctest
import warnings

import numpy as np
import pytest
from scipy.linalg import expm, logm

import gromp_policies.manifold_phase
from gromp_policies.lie import se3_exp, se3_inv, se3_log
from gromp_policies.manifold import (
    DEFAULT_PROJECTION,
    DEFAULT_VARIANT,
    FORMAT_VERSION,
    VARIANTS,
    ManifoldCoverageWarning,
    TaskManifold,
)
from gromp_policies.manifold_phase import PhaseManifold, phase_weights, progress_phases
from tests.manifold_reference import (
    GOAL,
    converging_episodes,
    final_push,
    hard_fit,
    hat,
    projector,
    ref_exp,
    ref_karcher,
    ref_log,
    ref_pga,
)


def test_reference_helpers_agree_with_matrix_exp_and_log():
    rng = np.random.default_rng(9)
    for xi in rng.normal(size=(4, 6)) * 0.7:
        np.testing.assert_allclose(ref_exp(xi), expm(hat(xi)), atol=1e-12)
        X = np.real(logm(ref_exp(xi)))
        np.testing.assert_allclose(
            ref_log(ref_exp(xi)), [X[2, 1], X[0, 2], X[1, 0], *X[:3, 3]], atol=1e-9
        )


@pytest.fixture(scope="module")
def episodes():
    return converging_episodes(np.random.default_rng(0))


@pytest.fixture(scope="module")
def fitted(episodes):
    return {v: hard_fit(episodes, v, tolerance=None) for v in VARIANTS}


# ----------------------------------------------------------------------------- API


def test_variant_names_and_default(episodes, fitted):
    assert TaskManifold.VARIANTS == VARIANTS == ("paper", "goal", "phase")
    default = TaskManifold.fit(episodes, tolerance=None)
    assert (default.variant, default.projection) == (DEFAULT_VARIANT, DEFAULT_PROJECTION)
    assert default.frame == "object" and default.spin_axis is None
    np.testing.assert_array_equal(default.mean, fitted[DEFAULT_VARIANT].mean)
    assert isinstance(fitted["phase"], PhaseManifold)
    assert all(isinstance(m, TaskManifold) for m in fitted.values())
    with pytest.raises(ValueError, match="unknown manifold variant 'karcher'"):
        hard_fit(episodes, "karcher")
    with pytest.raises(ValueError, match="n_phases applies to another variant, not 'goal'"):
        hard_fit(episodes, "goal", n_phases=3)
    with pytest.raises(ValueError, match="frame must be one of"):
        hard_fit(episodes, frame="world")
    with pytest.raises(ValueError, match="n_phases must be an int >= 1"):
        hard_fit(episodes, "phase", n_phases=0)
    with pytest.raises(ValueError, match="holds the variants"):
        TaskManifold(np.eye(4), np.eye(6), np.ones(6), [1.0, 1.0], np.ones((2, 6)), variant="phase")
    assert "variant='phase'" in repr(fitted["phase"]) and "n_phases=" in repr(fitted["phase"])


def test_episode_containers_agree(episodes):
    arr = np.stack(episodes)  # (E, T, 4, 4)
    dicts = [{"T_so": e, "T_st": e @ se3_inv(GOAL)} for e in episodes]
    for v in VARIANTS:
        a = hard_fit(episodes, v, tolerance=None)
        for b in (
            hard_fit(arr, v, tolerance=None),
            hard_fit(dicts, v, tolerance=None),
        ):
            np.testing.assert_allclose(b.mean, a.mean, atol=1e-12)
            np.testing.assert_allclose(b.projection_loss(), a.projection_loss(), atol=1e-12)
            np.testing.assert_array_equal(b.episode_ends, a.episode_ends)
        assert a.n_episodes == len(episodes)
    tool = hard_fit(dicts, "goal", frame="tool", tolerance=None)
    assert tool.frame == "tool"
    ref = hard_fit([d["T_st"] for d in dicts], "goal", tolerance=None)
    np.testing.assert_allclose(tool.mean, ref.mean, atol=1e-12)
    with pytest.raises(ValueError, match="episode 0 has no 'T_st' entry"):
        hard_fit([{"T_so": episodes[0]}], frame="tool")
    # the stored trajectories can be rebuilt (coverage refits on them)
    for got, want in zip(a.episodes(), episodes, strict=True):
        np.testing.assert_allclose(got, want, atol=1e-12)


# ----------------------------------------------------------------------------- goal variant


def test_goal_variant_matches_independent_reference(episodes, fitted):
    m = fitted["goal"]
    G = ref_karcher(np.stack([e[-1] for e in episodes]))
    np.testing.assert_allclose(m.mean, G, atol=1e-9)
    T = np.concatenate(episodes)
    X = np.stack([ref_log(np.linalg.inv(G) @ t) for t in T])
    np.testing.assert_allclose(m.twists, X, atol=1e-9)
    s6, P, sv = ref_pga(X)
    np.testing.assert_allclose(np.repeat(m.scale, 3), s6, rtol=1e-9)
    np.testing.assert_allclose(m.singular_values, sv, rtol=1e-7)
    Xn = X / s6
    for i in range(7):
        # the subspaces agree (axes are defined up to sign)
        if i in (0, 6) or (sv[i - 1] > 1.01 * sv[i] and sv[i - 1] > 1e-9 * sv[0]):
            np.testing.assert_allclose(projector(m.components, i), projector(P, i), atol=1e-6)
    # loss: the paper's eq. (proj_loss) written out with the reference axes
    L = [
        np.linalg.norm(Xn - Xn @ projector(P, i), axis=1).sum() / np.linalg.norm(Xn, axis=1).sum()
        + i / 6
        for i in range(7)
    ]
    np.testing.assert_allclose(m.projection_loss(), L, atol=1e-6)
    # projection: G expm(unnorm(P_i P_i^T norm(logm(G^-1 T)))), fused (8 poses) and generic path
    rng = np.random.default_rng(1)
    Q = GOAL @ se3_exp(rng.normal(size=(70, 6)) * np.r_[np.full(3, 0.05), np.full(3, 0.01)])
    for dim in range(7):
        Pd = projector(m.components, dim)
        ref = np.stack(
            [G @ ref_exp(s6 * (Pd @ (ref_log(np.linalg.inv(G) @ q) / s6))) for q in Q[:8]]
        )
        np.testing.assert_allclose(m.project(Q[:8], dim), ref, atol=1e-10)
        np.testing.assert_allclose(m.project(Q, dim)[:8], ref, atol=1e-10)


@pytest.mark.parametrize("variant", ["goal", "phase"])
def test_goal_lies_on_every_submanifold_and_projection_contracts(fitted, variant):
    m = fitted[variant]
    rng = np.random.default_rng(2)
    Q = GOAL @ se3_exp(rng.normal(size=(50, 6)) * np.r_[np.full(3, 0.1), np.full(3, 0.02)])
    s6 = np.repeat(m.scale, 3)
    rho = np.linalg.norm(se3_log(se3_inv(m.mean) @ Q) / s6, axis=1)
    for dim in range(7):
        np.testing.assert_allclose(m.project(m.mean, dim), m.mean, atol=1e-12)
        assert m.residual(m.mean, dim) == pytest.approx(0.0, abs=1e-12)
        P = m.project(Q, dim)
        rho_p = np.linalg.norm(se3_log(se3_inv(m.mean) @ P) / s6, axis=1)
        assert np.all(rho_p <= rho + 1e-12)  # never further from the goal (normalised metric)
    np.testing.assert_allclose(m.project(Q, 6), Q, atol=1e-10)
    np.testing.assert_allclose(m.project(Q, 0), np.broadcast_to(m.mean, Q.shape), atol=1e-12)


def test_paper_variant_pushes_final_poses_away_and_goal_variants_do_not(episodes, fitted):
    """The variants' acceptance measure on a synthetic task: at dims >= 1 the final poses' distance
    to their mean grows by at most 0.05 mm under the phase variant; the paper's PGA at the
    Karcher mean moves them by more than a millimetre at dim 1. The goal variant contracts in
    the normalised metric, but its orthogonal projection mixes rotation into translation, so a
    final pose's position can move out a little; here (final poses scattered by 1 mrad, more
    than in the simulated tasks) by up to 0.07 mm. The four tasks are measured by
    ``benchmarks.projection_study``'s goal-displacement table and tests/test_projection_study."""
    assert final_push(fitted["paper"], episodes, 1) > 1e-3
    for dim in range(1, 7):
        assert final_push(fitted["phase"], episodes, dim) <= 1e-4, dim
        assert final_push(fitted["goal"], episodes, dim) <= 1e-4, dim


# ----------------------------------------------------------------------------- phase variant


def ref_phase_projection(G, s6, centres, P_list, T, dim, r_goal=0.0):
    xn = ref_log(np.linalg.inv(G) @ T) / s6
    rho = np.linalg.norm(xn)
    gamma = float(np.clip(2 - rho / r_goal, 0, 1)) if r_goal > 0 else 0.0
    out = gamma * xn
    for k, P in enumerate(P_list):
        beta = np.interp(rho, centres, np.eye(len(centres))[k])
        out = out + (1 - gamma) * beta * (projector(P, dim) @ xn)
    return G @ ref_exp(out * s6)


def test_phase_variant_matches_independent_reference(episodes, fitted):
    m = fitted["phase"]
    assert m.n_phases == gromp_policies.manifold_phase.DEFAULT_PHASES == 4
    G = ref_karcher(np.stack([e[-1] for e in episodes]))
    np.testing.assert_allclose(m.mean, G, atol=1e-9)
    T = np.concatenate(episodes)
    X = np.stack([ref_log(np.linalg.inv(G) @ t) for t in T])
    s6, _, _ = ref_pga(X)
    Xn = X / s6
    rho = np.linalg.norm(Xn, axis=1)
    edges = np.quantile(rho, [0.25, 0.5, 0.75])
    np.testing.assert_allclose(m.phase_edges, edges, atol=1e-9)
    r_goal = max(np.linalg.norm(ref_log(np.linalg.inv(G) @ e[-1]) / s6) for e in episodes)
    np.testing.assert_allclose(m.goal_radius, r_goal, rtol=1e-9)
    assert r_goal > 0
    labels = np.digitize(rho, edges)
    P_list = []
    for k in range(4):
        _, sv, Vt = np.linalg.svd(Xn[labels == k])
        np.testing.assert_allclose(m.phase_singular_values[k], sv, rtol=1e-7, atol=1e-12)
        np.testing.assert_allclose(m.phase_centres[k], np.median(rho[labels == k]), atol=1e-9)
        for i in range(1, 6):
            if sv[i - 1] > 1.01 * sv[i] and sv[i - 1] > 1e-9 * sv[0]:
                np.testing.assert_allclose(
                    projector(m.phase_components[k], i), projector(Vt.T, i), atol=1e-6
                )
        P_list.append(m.phase_components[k])
    rng = np.random.default_rng(3)
    Q = np.concatenate(episodes)[rng.choice(len(T), 10, replace=False)]
    Q = Q @ se3_exp(rng.normal(size=(10, 6)) * np.r_[np.full(3, 0.01), np.full(3, 0.001)])
    # and poses inside, across and beyond the goal zone
    Q = np.concatenate(
        [Q, G @ se3_exp(np.outer([0.5, 1.2, 1.7, 2.5], [0.0, 0, 0, 0, 0, 1.0]) * r_goal * s6[5])]
    )
    for dim in range(7):
        ref = np.stack(
            [ref_phase_projection(G, s6, m.phase_centres, P_list, q, dim, r_goal) for q in Q]
        )
        np.testing.assert_allclose(m.project(Q, dim), ref, atol=1e-10)
        np.testing.assert_allclose(m.project(Q[:5], dim), ref[:5], atol=1e-10)
    # loss: the paper's definition with this variant's projection of each demonstrated pose
    L = []
    for i in range(7):
        proj = np.stack(
            [
                ref_log(
                    np.linalg.inv(G)
                    @ ref_phase_projection(G, s6, m.phase_centres, P_list, t, i, r_goal)
                )
                for t in T
            ]
        )
        L.append(np.linalg.norm((X - proj) / s6, axis=1).sum() / np.linalg.norm(Xn, axis=1).sum())
    np.testing.assert_allclose(m.projection_loss(), np.array(L) + np.arange(7) / 6, atol=1e-9)


def l_shaped_episodes(n_eps=6):
    """Near the goal a vertical line (goal z axis), further away a horizontal leg at 10 mm."""
    eps = []
    for k in range(n_eps):
        x0 = 0.03 + 0.002 * k
        leg = [np.r_[0, 0, 0, x, 0, 0.01] for x in np.linspace(x0, 0.0, 20)]
        down = [np.r_[0, 0, 0, 0, 0, z] for z in np.linspace(0.01, 0.0, 21)[1:]]
        eps.append(GOAL @ se3_exp(np.array(leg + down)))
    return eps


def test_phase_variant_recovers_a_known_piecewise_manifold():
    m = hard_fit(l_shaped_episodes(), "phase", n_phases=2, tolerance=None)
    assert m.n_phases == 2
    # phase 0 (vertical leg): one axis, pure z; phase 1 (horizontal leg at 10 mm): the x-z plane
    assert m.phase_singular_values[0][1] < 1e-9 * m.phase_singular_values[0][0]
    np.testing.assert_allclose(np.abs(m.phase_components[0][:, 0]), np.eye(6)[5], atol=1e-9)
    assert m.phase_singular_values[1][2] < 1e-9 * m.phase_singular_values[1][1]
    np.testing.assert_allclose(
        projector(m.phase_components[1], 2), np.diag([0, 0, 0, 1.0, 0, 1.0]), atol=1e-9
    )
    # near the goal (below the first centre): dim 1 puts the part back on the goal's z axis
    near = GOAL @ se3_exp(np.r_[0.01, -0.02, 0.03, 4e-4, -3e-4, 0.002])
    assert (
        np.linalg.norm(se3_log(se3_inv(GOAL) @ near) / np.repeat(m.scale, 3)) < m.phase_centres[0]
    )
    rel = se3_inv(GOAL) @ m.project(near, 1)
    np.testing.assert_allclose(rel[:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(rel[:2, 3], 0.0, atol=1e-12)
    # far (beyond the last centre): dim 2 keeps x and z and removes y and rotation
    far = GOAL @ se3_exp(np.r_[0, 0, 0, 0.03, 0.002, 0.01])
    rel = se3_inv(GOAL) @ m.project(far, 2)
    np.testing.assert_allclose(rel[:3, 3], [0.03, 0.0, 0.01], atol=1e-12)
    # in between, the projection changes continuously (blend, no jump between phases)
    path = GOAL @ se3_exp(
        np.stack([np.r_[0, 0, 0, x, 0.002, 0.01] for x in np.linspace(0, 0.03, 301)])
    )
    P = m.project(path, 1)[:, :3, 3]
    assert np.linalg.norm(np.diff(P, axis=0), axis=1).max() < 3 * 0.03 / 300 + 1e-6


def test_phase_with_one_phase_and_no_goal_zone_is_the_goal_variant(episodes, fitted):
    fit1 = hard_fit(episodes, "phase", n_phases=1, tolerance=None)
    one = PhaseManifold(
        fit1.mean,
        fit1.phase_components,
        fit1.phase_singular_values,
        fit1.phase_centres,
        fit1.phase_edges,
        fit1.scale,
        fit1.twists,
        goal_radius=0.0,
    )
    goal = fitted["goal"]
    rng = np.random.default_rng(4)
    Q = GOAL @ se3_exp(rng.normal(size=(12, 6)) * 0.02)
    for dim in range(7):
        np.testing.assert_allclose(one.project(Q, dim), goal.project(Q, dim), atol=1e-12)
        np.testing.assert_allclose(one.residual(Q, dim), goal.residual(Q, dim), atol=1e-12)
    np.testing.assert_allclose(one.projection_loss(), goal.projection_loss(), atol=1e-12)


def test_goal_zone_leaves_assembled_poses_alone(episodes, fitted):
    """Poses within the demonstrated scatter of final poses are not moved; beyond twice that
    radius the zone changes nothing."""
    m = fitted["phase"]
    F = np.stack([e[-1] for e in episodes])
    bare = PhaseManifold(
        m.mean,
        m.phase_components,
        m.phase_singular_values,
        m.phase_centres,
        m.phase_edges,
        m.scale,
        m.twists,
        goal_radius=0.0,
    )
    s6 = np.repeat(m.scale, 3)
    far = GOAL @ se3_exp(np.array([[0, 0, 0, 0, 0, 3.0 * m.goal_radius * s6[5]]]))
    far = np.concatenate([far, np.concatenate(episodes)[:5]])
    for dim in range(7):
        np.testing.assert_allclose(m.project(F, dim), F, atol=1e-12)
        assert m.residual(F, dim).max() < 1e-12
        np.testing.assert_allclose(m.project(far, dim), bare.project(far, dim), atol=1e-12)
    assert max(final_push(bare, episodes, d) for d in range(1, 7)) > 0  # the zone matters


def test_phase_helpers():
    w = phase_weights([0.0, 1.0, 1.5, 2.0, 5.0], [1.0, 2.0, 4.0])
    np.testing.assert_allclose(w.sum(axis=0), 1.0)
    np.testing.assert_allclose(w[:, 0], [1, 0, 0])  # clamped below the first centre
    np.testing.assert_allclose(w[:, 2], [0.5, 0.5, 0])
    np.testing.assert_allclose(w[:, 4], [0, 0, 1])
    edges, labels, centres = progress_phases(np.r_[np.zeros(10), np.linspace(1, 2, 10)], 4)
    assert len(centres) == len(edges) + 1 <= 4  # tied zeros merged
    assert np.all(np.diff(centres) > 0)
    assert np.bincount(labels).min() > 0
    with pytest.raises(ValueError, match="n_phases"):
        progress_phases([1.0], 1.5)


# ----------------------------------------------------------------------------- persistence


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("frame", ["object", "tool"])
def test_save_load_round_trips_every_variant(episodes, variant, frame, tmp_path):
    dicts = [{"T_so": e, "T_st": e @ se3_exp(np.r_[0, 0, 0.1, 0, 0, 0.05])} for e in episodes]
    m = hard_fit(dicts, variant, frame=frame, tolerance=None)
    path = tmp_path / "m.npz"
    m.save(path)
    got = TaskManifold.load(path)
    assert type(got) is type(m) and got.variant == variant and got.frame == frame
    for k in m._arrays():
        np.testing.assert_array_equal(getattr(got, k), getattr(m, k))
    np.testing.assert_array_equal(got.projection_loss(), m.projection_loss())
    T = np.concatenate(episodes)[::5]
    for dim in range(7):
        np.testing.assert_array_equal(got.project(T, dim), m.project(T, dim))
    assert int(np.load(path)["format_version"]) == FORMAT_VERSION == 3


def test_fit_metadata_is_saved_and_implausible_files_are_refused(episodes, tmp_path):
    meta = {"task": "peg", "env_id": "gromp_envs/PegInsertion-v1", "dataset_id": "x/y-v0"}
    m = hard_fit(episodes, "goal", tolerance=None, metadata=meta)
    assert m.metadata["task"] == "peg" and m.metadata["n_episodes"] == len(episodes)
    assert m.metadata["n_poses"] == sum(len(e) for e in episodes)
    path = tmp_path / "m.npz"
    m.save(path)
    assert TaskManifold.load(path).metadata == m.metadata
    with pytest.raises(ValueError, match="JSON"):
        hard_fit(episodes, tolerance=None, metadata={"bad": object()})
    data = dict(np.load(path))
    far = data["mean"].copy()
    far[:3, 3] = [1e4, 0.0, 0.0]
    with open(tmp_path / "far.npz", "wb") as f:
        np.savez(f, **{**data, "mean": far})
    with pytest.raises(ValueError, match="far.npz.*implausible.*from the world origin"):
        TaskManifold.load(tmp_path / "far.npz")


def test_load_reads_version_1_and_rejects_bad_variant(fitted, tmp_path):
    m = fitted["paper"]
    old = tmp_path / "v1.npz"
    with open(old, "wb") as f:
        np.savez(
            f,
            kind=np.array("gromp.TaskManifold"),
            format_version=np.array(1),
            mean=m.mean,
            components=m.components,
            singular_values=m.singular_values,
            scale=m.scale,
            twists=m.twists,
        )
    got = TaskManifold.load(old)
    assert got.variant == "paper" and got.frame == "object" and got.n_episodes == 1
    np.testing.assert_array_equal(got.project(m.mean, 2), m.project(m.mean, 2))
    good = tmp_path / "p.npz"
    fitted["phase"].save(good)
    data = dict(np.load(good))
    bad = tmp_path / "bad.npz"
    with open(bad, "wb") as f:
        np.savez(f, **{**data, "variant": np.array("nope")})
    with pytest.raises(ValueError, match="unknown manifold variant 'nope'"):
        TaskManifold.load(bad)
    with open(bad, "wb") as f:
        np.savez(f, **{k: v for k, v in data.items() if k != "phase_centres"})
    with pytest.raises(ValueError, match="misses entries.*phase_centres"):
        TaskManifold.load(bad)


# ----------------------------------------------------------------------------- coverage


def test_coverage_matches_a_manual_k_fold(episodes, fitted):
    for v in VARIANTS:
        m = fitted[v]
        cov = m.coverage(tolerance=2.5e-4, folds=3)
        assert cov.checked and cov.folds == 3 and cov.n_episodes == len(episodes)
        shifts = [[] for _ in range(7)]
        for f in range(3):
            train = [e for k, e in enumerate(episodes) if k % 3 != f]
            test = [e for k, e in enumerate(episodes) if k % 3 == f]
            mf = hard_fit(train, v, tolerance=None)
            F = np.stack([e[-1] for e in test])
            for i in range(7):
                shifts[i] += list(np.linalg.norm(mf.project(F, i)[:, :3, 3] - F[:, :3, 3], axis=1))
        np.testing.assert_allclose(cov.shift_max, [max(s) for s in shifts], atol=1e-9)
        np.testing.assert_allclose(cov.shift_mean, [np.mean(s) for s in shifts], atol=1e-9)
        assert cov.thin_dims == tuple(i for i in range(7) if max(shifts[i]) > 2.5e-4)
        text = cov.format()
        assert f"variant {v!r}" in text and text.count("\n| ") == 8


def test_fit_warns_with_numbers_when_too_thin(episodes):
    with pytest.warns(
        ManifoldCoverageWarning, match=r"dim \d: .* moves them by up to \d+\.\d\d mm"
    ):
        m = hard_fit(episodes, "paper", tolerance=2.5e-4)
    assert m.coverage(2.5e-4).ok(m.best_dim) is False
    with warnings.catch_warnings():
        warnings.simplefilter("error", ManifoldCoverageWarning)
        hard_fit(episodes, "phase", tolerance=2.5e-4)
        hard_fit(episodes, "paper", tolerance=None)  # check disabled
        hard_fit(np.concatenate(episodes), "paper")  # one trajectory: nothing to hold out
    single = hard_fit(episodes[:1], "goal")
    cov = single.coverage()
    assert not cov.checked and cov.ok(1) is None and "not checked" in cov.format()
    with pytest.raises(ValueError, match="folds"):
        single.coverage(folds=1)
    with pytest.raises(ValueError, match="tolerance"):
        hard_fit(episodes, tolerance=-1.0)


def test_doctests():
    assert doctest.testmod(gromp_policies.manifold_phase).failed == 0


@pytest.mark.parametrize("variant", VARIANTS)
def test_wrapper_path_matches_project_and_residual(fitted, variant):
    """``project_unchecked`` (the wrapper's path, fused for 'paper' / 'goal') agrees with the
    public ``project`` and ``residual`` for short chunks and long batches."""
    m = fitted[variant]
    rng = np.random.default_rng(11)
    for n in (1, 8, 100):
        Q = GOAL @ se3_exp(rng.normal(size=(n, 6)) * np.r_[np.full(3, 0.05), np.full(3, 0.01)])
        for dim in range(7):
            out, res = m.project_unchecked(Q, dim, residual=True)
            np.testing.assert_allclose(out, m.project(Q, dim), atol=1e-12)
            np.testing.assert_allclose(res, m.residual(Q, dim), rtol=1e-10, atol=1e-14)
            assert m.project_unchecked(Q, dim, residual=False)[1] is None


class ShrunkManifold(TaskManifold):
    """A variant as a user adds one: the goal PGA with its singular values scaled by an option
    of its own (a stand-in for any new fit rule)."""

    @classmethod
    def _fit_core(cls, episodes, variant, frame, max_iter, tol, options):
        m = super()._fit_core(episodes, variant, frame, max_iter, tol, {})
        m.singular_values = m.singular_values * float(options.get("shrink", 1.0))
        return m


def test_a_new_variant_is_one_registration(episodes, fitted, tmp_path):
    from gromp_policies.manifold_variants import (
        ManifoldVariant,
        register_variant,
        unregister_variant,
        variant_names,
    )

    spec = ManifoldVariant("shrunk", f"{__name__}:ShrunkManifold", options=("shrink",))
    register_variant(spec)
    try:
        assert register_variant(spec) is spec and "shrunk" in variant_names()
        with pytest.raises(ValueError, match="already registered"):
            register_variant(ManifoldVariant("shrunk", "x:Y"))
        m = hard_fit(episodes, "shrunk", variant_options={"shrink": 0.5}, tolerance=None)
        assert type(m) is ShrunkManifold and m.variant == "shrunk"
        np.testing.assert_allclose(m.singular_values, 0.5 * fitted["goal"].singular_values)
        pose = np.asarray(episodes[0][3])
        np.testing.assert_allclose(m.project(pose, 2), fitted["goal"].project(pose, 2))
        with pytest.raises(ValueError, match="n_phases applies to another variant.*'shrink'"):
            hard_fit(episodes, "shrunk", n_phases=2)
        path = tmp_path / "shrunk.npz"
        m.save(path)
        back = TaskManifold.load(path)
        assert type(back) is ShrunkManifold and back.variant == "shrunk"
        # its own option survives a refit (the coverage check's folds) and the file
        for source in (m, back):
            again = source.refit(list(episodes))
            np.testing.assert_allclose(again.singular_values, m.singular_values, rtol=1e-12)
        assert m.digest() == back.digest()
        # the tube projection applies to it (one set of axes), as to the built-in goal variant
        tube = TaskManifold.fit(episodes, "shrunk", spin_axis=None, tolerance=None)
        assert tube.projection == "tube"
    finally:
        unregister_variant("shrunk")
    assert "shrunk" not in variant_names()
    with pytest.raises(ValueError, match="unknown manifold variant 'shrunk'"):
        hard_fit(episodes, "shrunk")
    with pytest.raises(ValueError, match="built-in"):
        unregister_variant("goal")
