"""Tests of the tactile in-hand pose estimator on episodes: the CNN with its uncertainty, the
temporal slip filter, online estimates, rollouts and the spin (gromp_policies.inhand)."""

from __future__ import annotations

import numpy as np
import pytest

from gromp_policies.inhand import (
    IHPConfig,
    InHandDataset,
    InHandPoseEstimator,
    nominal_from_T_to,
    pose_errors,
    train_ihp,
)
from gromp_policies.lie import inhand_se2_to_matrix, matrix_to_inhand_se2, se3_exp

#: Training tests run on one torch thread (as the benchmarks do).
pytestmark = pytest.mark.usefixtures("one_torch_thread")


# ----------------------------------------------------------------------------- episodes, filter
@pytest.fixture(scope="module")
def sequences():
    from gromp_policies.inhand.synthetic import make_synthetic_sequences

    return make_synthetic_sequences(48, 5, seed=3)


@pytest.fixture(scope="module")
def trained_cnn(sequences):
    cfg = IHPConfig(
        model="cnn",
        downsample=8,
        despeckle=7,
        use_shear=True,
        pose_loss="nll",
        cnn_channels=(8, 8, 16),
        cnn_hidden=32,
        epochs=25,
        batch_size=16,
        lr=3e-3,
        val_fraction=0.34,
    )
    return train_ihp(sequences, cfg, progress=False)


def _obs(ds: InHandDataset, i: int) -> dict:
    return {"tactile_rgb": ds.images[i], "shear": ds.shear[i]}


def test_cnn_predicts_an_uncertainty_and_the_filter_is_calibrated(trained_cnn, sequences):
    est = trained_cnn.estimator
    se2, std = est.predict_with_std(sequences.images[:5], sequences.shear[:5])
    assert se2.shape == std.shape == (5, 3) and np.all(std > 0)
    assert est.config.model == "cnn" and est.required_obs_keys == ("tactile_rgb", "shear")
    # the filter was fitted on the validation sequences and does not do worse there
    assert est.filter_params.enabled and trained_cnn.filter_metrics
    _, val = sequences.split(est.config.val_fraction, est.config.seed)
    single = pose_errors(est.predict(val.images, val.shear), val.se2)
    filt = trained_cnn.filter_metrics
    keys = ("mae_y_mm", "mae_z_mm", "mae_theta_deg")  # the calibration's objective (1 mm ~ 1 deg)
    assert sum(filt[k] for k in keys) <= sum(single[k] for k in keys) + 1e-9


def test_online_estimates_match_estimate_episode_and_repeats_are_cached(trained_cnn, sequences):
    est = trained_cnn.estimator
    idx = sequences.sequences()[0]
    frames = [_obs(sequences, i) for i in idx]
    est.reset()
    online, stds = [], []
    for k, obs in enumerate(frames):
        online.append(est.estimate_se2(obs))
        stds.append(est.last_std.copy())
        if k == 4:  # the same frame again (e.g. a DP policy reading the pose in the same step)
            again = est.estimate_se2(dict(obs))
            np.testing.assert_array_equal(again, online[-1])
            np.testing.assert_array_equal(est(obs, {}), est.se2_to_T_to(online[-1]))
    online = np.array(online)
    # The float32 network runs batched here and frame by frame above; the two may round
    # differently (seen: 2e-8 rad on a loaded 2-core machine), far below any filter error.
    tol = 1e-6
    batch, batch_std = est.estimate_episode(frames)
    np.testing.assert_allclose(batch, online, atol=tol)
    np.testing.assert_allclose(batch_std, np.array(stds), atol=tol)
    stacked, _ = est.estimate_episode(
        {"tactile_rgb": sequences.images[idx], "shear": sequences.shear[idx]}
    )
    np.testing.assert_allclose(stacked, online, atol=tol)
    # a repeated frame inside an episode does not advance the filter either
    dup = frames[:3] + [frames[2]] + frames[3:]
    d, _ = est.estimate_episode(dup)
    np.testing.assert_allclose(np.delete(d, 3, axis=0), online, atol=tol)
    # reset() starts a new track: the first estimate is the same as the first one before
    est.reset()
    np.testing.assert_allclose(est.estimate_se2(frames[0]), online[0], atol=1e-12)


def test_estimator_requires_shear_when_it_reads_it(trained_cnn, sequences):
    est = trained_cnn.estimator
    with pytest.raises(ValueError, match="shear"):
        est.estimate_se2({"tactile_rgb": sequences.images[0]})
    with pytest.raises(ValueError, match="tactile_rgb"):
        est.estimate_episode({"shear": sequences.shear[:3]})
    bad = np.array(sequences.shear[0], copy=True)
    bad[1, 2, 3] = np.nan
    before = est.estimate_se2(_obs(sequences, 0))
    with pytest.raises(ValueError, match="shear holds 1 NaN"):
        est.estimate_se2({"tactile_rgb": sequences.images[1], "shear": bad})
    # the refused frame left the track as it was: the next good frame continues it
    np.testing.assert_array_equal(est.estimate_se2(_obs(sequences, 0)), before)


def test_filtered_checkpoint_round_trip(trained_cnn, sequences, tmp_path):
    est = trained_cnn.estimator
    est.save(tmp_path / "cnn")
    back = InHandPoseEstimator.load(tmp_path / "cnn")
    assert back.filter_params == est.filter_params
    frames = [_obs(sequences, i) for i in range(10)]
    np.testing.assert_array_equal(back.estimate_episode(frames)[0], est.estimate_episode(frames)[0])


def test_grompwrapper_resets_a_stateful_estimator():
    gym = pytest.importorskip("gymnasium")
    import gromp_envs  # noqa: F401
    from gromp_policies.manifold import TaskManifold
    from gromp_policies.wrapper import GrOMPWrapper

    class Counting:
        def __init__(self) -> None:
            self.resets = 0

        def reset(self) -> None:
            self.resets += 1

        def __call__(self, obs, info):
            return info["T_to"]

    env = gym.make("gromp_envs/PegInsertion-v1", tactile="direct")
    try:
        obs, info = env.reset(seed=0)
        manifold = TaskManifold.fit(info["T_so"] @ se3_exp(np.eye(6)[None].repeat(3, 0)[0] * 1e-3))
        est = Counting()
        wrapped = GrOMPWrapper(env, manifold, dim=6, inhand=est)
        wrapped.reset(seed=1)
        wrapped.reset(seed=2)
        assert est.resets == 2
        GrOMPWrapper(env, manifold, dim=6).reset(seed=3)  # the oracle has nothing to reset
    finally:
        env.close()


def test_despeckle_makes_the_input_insensitive_to_marker_motion():
    from gromp_envs.tactile.render import GelRenderer
    from gromp_policies.inhand.dataset import preprocess_tactile

    r = GelRenderer(seed=0)
    pressure = np.zeros((13, 18))
    pressure[3:10, 5:12] = 30.0
    still = r.render(np.zeros((13, 18, 2)), pressure)
    moved = r.render(np.full((13, 18, 2), 0.6), pressure)  # markers shifted by 0.6 mm
    empty = r.render(np.zeros((13, 18, 2)), np.zeros((13, 18)))

    def cells(img, despeckle):  # the estimator's cell-grid input of one finger
        return preprocess_tactile(np.stack([img, img]), 8, despeckle=despeckle)[:3]

    def diff(a, b, k):
        return float(np.abs(cells(a, k) - cells(b, k)).mean())

    # without despeckling the markers' motion changes the input more than the imprint does
    assert diff(still, moved, 0) > diff(still, empty, 0)
    # with it the marker motion is a small fraction of the imprint signal
    assert diff(still, moved, 7) < 0.3 * diff(still, moved, 0)
    assert diff(still, empty, 7) > 3 * diff(still, moved, 7)


def test_dataset_sequences_kinds_and_held_frames(sequences):
    seqs = sequences.sequences()
    assert len(seqs) == 48 and all(np.all(np.diff(sequences.steps[s]) == 1) for s in seqs)
    sub = sequences.subset(np.arange(30)[::-1])  # reversed storage order: steps sort it back
    assert all(np.all(np.diff(sub.steps[s]) == 1) for s in sub.sequences())
    valid = sequences.valid.copy()
    valid[::2] = False
    ds = InHandDataset(
        sequences.images,
        sequences.se2,
        kinds=np.where(np.arange(len(valid)) < 90, "expert", "dp"),
        valid=valid,
    )
    assert len(ds.held_frames()) == valid.sum()
    assert len(ds.select_kinds(["dp"])) == len(valid) - 90
    with pytest.raises(ValueError, match="no frames of kinds"):
        ds.select_kinds(["gromp-dp"])


def test_rollout_scoring_and_paired_statistics(trained_cnn, sequences):
    from scipy.stats import binomtest

    from benchmarks.inhand_eval import format_rollouts, goal_status, score_rollouts
    from benchmarks.stats import mcnemar_exact, wilson_interval

    row = score_rollouts(trained_cnn.estimator, sequences)
    assert row["rollouts"] == 48 and row["frames"] == len(sequences)
    # the images carry the pose: the estimator beats the image-blind reset-mean control
    for key in ("mae_y_mm", "mae_z_mm"):
        assert row["filtered"][key] < row["reset_mean"][key]
    ok, text = goal_status("peg", {"mae_y_mm": 0.2, "mae_z_mm": 5.0, "mae_theta_deg": 0.4})
    assert ok and "theta <= 0.5 deg" in text
    assert not goal_status("peg", {"mae_y_mm": 0.31, "mae_z_mm": 0.0, "mae_theta_deg": 0.0})[0]
    pooled = {"mae_y_mm": 0.2, "mae_z_mm": 1.0, "mae_theta_deg": 0.4, "frames": 3}
    table = format_rollouts(
        {
            "tasks": {
                "peg": {
                    "kinds": {"expert": row},
                    "pooled": pooled,
                    "goal": text,
                    "goal_met": ok,
                    "latency": {"call_ms_median": 1.0, "call_ms_p90": 1.2},
                    "model": "cnn",
                    "ckpt": "x",
                }
            }
        }
    )
    assert table.startswith("| task | kind |") and "| peg | expert | 48 |" in table
    # 95 % Wilson intervals (reference values) and the exact McNemar test (two-sided binomial)
    lo, hi = wilson_interval(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    assert wilson_interval(0, 40)[0] == 0.0 and wilson_interval(0, 40)[1] == pytest.approx(
        0.0876, abs=1e-4
    )
    for b, c in ((3, 9), (0, 5), (4, 4)):
        assert mcnemar_exact(b, c) == pytest.approx(binomtest(b, b + c, 0.5).pvalue)
    assert mcnemar_exact(0, 0) == 1.0


def test_spin_is_a_fourth_coordinate_of_the_estimate(sequences):
    from gromp_policies.inhand.estimator import spin_from_T_to, spin_matrix

    rng = np.random.default_rng(0)
    T_nom = nominal_from_T_to(se3_exp(np.array([0.0, 0.1, 0.0, 0.002, 0.0, 0.0])))
    spin = rng.uniform(-0.3, 0.3, len(sequences))
    T_to = inhand_se2_to_matrix(sequences.se2) @ spin_matrix(spin, T_nom)
    # the spin is read back exactly and leaves the in-plane part alone
    np.testing.assert_allclose(spin_from_T_to(T_to, T_nom), spin, atol=1e-12)
    np.testing.assert_allclose(matrix_to_inhand_se2(T_to), sequences.se2, atol=1e-12)
    ds = InHandDataset(
        sequences.images,
        sequences.se2,
        reference=sequences.reference,
        groups=sequences.groups,
        T_to=T_to,
        shear=sequences.shear,
        steps=sequences.steps,
    )
    cfg = IHPConfig(spin=True, epochs=2, cnn_channels=(4, 4, 8), cnn_hidden=16, batch_size=32)
    result = train_ihp(ds, cfg, T_nominal=T_nom, progress=False)
    est = result.estimator
    assert est.dims == 4 and est.filter_params.dims == 4 and "mae_spin_deg" in result.metrics
    frames = [_obs(ds, i) for i in range(6)]
    full, full_std = est.estimate_episode(frames, spin=True)
    se2, _ = est.estimate_episode(frames)
    assert full.shape == full_std.shape == (6, 4)
    np.testing.assert_array_equal(se2, full[:, :3])
    est.reset()
    for f in frames:
        T = est(f, {})
    assert est.last_spin == pytest.approx(full[-1, 3]) and est.last_spin_std > 0
    np.testing.assert_allclose(matrix_to_inhand_se2(T), full[-1, :3], atol=1e-9)
    np.testing.assert_allclose(spin_from_T_to(T, T_nom), full[-1, 3], atol=1e-9)
    with pytest.raises(ValueError, match="spin"):
        train_ihp(sequences, cfg.replace(epochs=1), T_nominal=None, progress=False)
