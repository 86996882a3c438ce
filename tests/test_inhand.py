"""Tests of the tactile in-hand pose estimator (gromp_policies.inhand)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from gromp_policies.inhand import (
    IHP_FORMAT_VERSION,
    IHPConfig,
    IHPNet,
    InHandDataset,
    InHandPoseEstimator,
    TargetNormalizer,
    ihp_loss,
    load_inhand_dataset,
    nominal_from_T_to,
    pose_errors,
    preprocess_tactile,
    train_ihp,
)
from gromp_policies.inhand.model import kl_to_standard_normal
from gromp_policies.inhand.synthetic import (
    SyntheticGelSpec,
    make_synthetic_dataset,
    reference_gel_images,
    render_synthetic_gel,
)
from gromp_policies.inhand.train import main as train_main
from gromp_policies.lie import inhand_se2_to_matrix, matrix_to_inhand_se2, se3_exp

#: Small widths for fast training tests (the paper's widths are tested for shapes only).
SMALL = dict(downsample=8, enc_hidden=64, latent_dim=32, pred_hidden=32, dec_hidden=64)


#: Training tests run on one torch thread (as the benchmarks do).
pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def synthetic() -> InHandDataset:
    return make_synthetic_dataset(400, seed=0)


@pytest.fixture(scope="module")
def trained(synthetic):
    cfg = IHPConfig.paper(epochs=40, batch_size=16, lr=2e-3, seed=0, **SMALL)
    return train_ihp(synthetic, cfg, progress=False)


def _held_out(ds: InHandDataset, cfg: IHPConfig) -> InHandDataset:
    return ds.split(cfg.val_fraction, cfg.seed)[1]


# ----------------------------------------------------------------------------- architecture
def test_paper_layer_shapes_default_input():
    cfg = IHPConfig.paper()
    assert cfg.input_hw == (26, 36)
    net = IHPNet(cfg)
    convs = [m for m in net.encoder_conv if isinstance(m, torch.nn.Conv2d)]
    assert [(c.in_channels, c.out_channels, c.kernel_size) for c in convs] == [
        (6, 12, (3, 3)),
        (12, 32, (3, 3)),
    ]
    assert sum(isinstance(m, torch.nn.MaxPool2d) for m in net.encoder_conv) == 2
    assert net.flat_dim == 32 * 6 * 9
    assert (net.encoder_fc[0].in_features, net.encoder_fc[0].out_features) == (1728, 256)
    assert net.fc_mu.out_features == net.fc_logvar.out_features == 256
    lin = [m for m in net.predictor if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in lin] == [(256, 84), (84, 3)]
    dec = [m for m in net.decoder_fc if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in dec] == [(256, 256), (256, 1728)]
    tconv = [m for m in net.decoder_conv if isinstance(m, torch.nn.ConvTranspose2d)]
    assert [(c.in_channels, c.out_channels, c.kernel_size) for c in tconv] == [
        (32, 12, (4, 4)),
        (12, 6, (4, 4)),
    ]
    out = net(torch.rand(2, 6, 26, 36))
    assert out["mu"].shape == out["logvar"].shape == out["z"].shape == (2, 256)
    assert out["pose"].shape == (2, 3)
    assert out["recon"].shape == (2, 6, 26, 36)


@pytest.mark.parametrize(
    "image_shape,downsample",
    [
        ((104, 144, 3), 1),
        ((104, 144, 3), 8),
        ((104, 144, 3), 16),
        ((27, 37, 3), 1),
        ((30, 22, 3), 1),
    ],
)
def test_decoder_round_trips_input_size(image_shape, downsample):
    cfg = IHPConfig.paper(**{**SMALL, "image_shape": image_shape, "downsample": downsample})
    net = IHPNet(cfg)
    x = torch.rand(3, 6, *cfg.input_hw)
    assert net(x)["recon"].shape == x.shape


def test_net_rejects_wrong_input_shape():
    net = IHPNet(IHPConfig.paper(**SMALL))
    with pytest.raises(ValueError, match="expects input"):
        net(torch.rand(1, 6, 26, 36))


def test_config_validation_and_round_trip():
    cfg = IHPConfig.paper(w_kl=0.5, conv_channels=(4, 8))
    assert IHPConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    with pytest.raises(ValueError, match="downsample"):
        IHPConfig(downsample=32)
    with pytest.raises(ValueError, match="input_mode"):
        IHPConfig(input_mode="rgb")
    with pytest.raises(ValueError, match="w_kl"):
        IHPConfig(w_kl=-1.0)
    with pytest.raises(ValueError, match="unknown"):
        IHPConfig.from_dict({"bogus": 1})


def test_kl_is_zero_at_prior_and_positive_elsewhere():
    mu, logvar = torch.zeros(4, 8), torch.zeros(4, 8)
    assert float(kl_to_standard_normal(mu, logvar)) == pytest.approx(0.0, abs=1e-7)
    # closed form for one dim: 0.5 * (sigma^2 + mu^2 - 1 - log sigma^2)
    mu1, lv1 = torch.tensor([[1.0]]), torch.tensor([[np.log(2.0)]], dtype=torch.float32)
    expected = 0.5 * (2.0 + 1.0 - 1.0 - np.log(2.0))
    assert float(kl_to_standard_normal(mu1, lv1)) == pytest.approx(expected, rel=1e-5)


def test_loss_falls_on_tiny_problem():
    ds = make_synthetic_dataset(32, seed=3)
    cfg = IHPConfig.paper(**SMALL)
    ref = preprocess_tactile(ds.reference, cfg.downsample)
    x = torch.from_numpy(preprocess_tactile(ds.images, cfg.downsample, ref))
    y = torch.from_numpy(TargetNormalizer.fit(ds.se2).normalize(ds.se2).astype(np.float32))
    torch.manual_seed(0)
    net = IHPNet(cfg)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    gen = torch.Generator().manual_seed(0)
    losses = []
    for _ in range(60):
        terms = ihp_loss(net(x, generator=gen), x, y, cfg)
        opt.zero_grad()
        terms["loss"].backward()
        opt.step()
        losses.append(terms["loss"].item())
    assert all(np.isfinite(losses))
    assert np.mean(losses[-5:]) < 0.4 * losses[0]


# ----------------------------------------------------------------------------- training
def test_predictions_correlate_after_short_training(trained, synthetic):
    val = _held_out(synthetic, trained.estimator.config)
    pred = trained.estimator.predict(val.images)
    assert pred.shape == (len(val), 3)
    for k in range(3):
        r = np.corrcoef(pred[:, k], val.se2[:, k])[0, 1]
        assert r > 0.8, f"coordinate {k}: correlation {r:.3f}"
    # far better than predicting the mean pose
    baseline = pose_errors(np.broadcast_to(val.se2.mean(0), val.se2.shape), val.se2)
    for key in ("mae_y_mm", "mae_z_mm", "mae_theta_deg"):
        assert trained.metrics[key] < 0.5 * baseline[key]
    assert 0 <= trained.best_epoch < len(trained.history) == 40


def test_training_is_seeded():
    ds = make_synthetic_dataset(40, seed=1)
    cfg = IHPConfig.paper(epochs=2, batch_size=8, seed=5, **SMALL)
    a = train_ihp(ds, cfg, progress=False)
    b = train_ihp(ds, cfg, progress=False)
    assert a.history == b.history
    np.testing.assert_array_equal(a.estimator.predict(ds.images), b.estimator.predict(ds.images))


def test_prediction_is_deterministic_and_batched(trained, synthetic):
    est = trained.estimator
    imgs = synthetic.images[:5]
    batch = est.predict(imgs)
    single = np.stack([est.predict(im) for im in imgs])
    np.testing.assert_allclose(batch, single, rtol=1e-5, atol=1e-8)
    np.testing.assert_array_equal(est.predict(imgs), batch)


# ----------------------------------------------------------------------------- frames
def test_T_to_consistent_with_inhand_se2(trained, synthetic):
    rng = np.random.default_rng(0)
    T_true = inhand_se2_to_matrix([0.001, -0.002, 0.1]) @ se3_exp(
        np.array([0.0, 0.3, 0.2, 0.004, 0.0, 0.0])
    )
    T_nom = nominal_from_T_to(T_true)
    np.testing.assert_allclose(matrix_to_inhand_se2(T_nom), 0.0, atol=1e-12)
    np.testing.assert_allclose(
        inhand_se2_to_matrix(matrix_to_inhand_se2(T_true)) @ T_nom, T_true, atol=1e-12
    )
    base = trained.estimator
    est = InHandPoseEstimator(base.net, base.normalizer, base.reference, T_nominal=T_nom)
    imgs = synthetic.images[rng.choice(len(synthetic), 4, replace=False)]
    se2 = est.predict(imgs)
    T = est.T_to(imgs)
    assert T.shape == (4, 4, 4)
    np.testing.assert_allclose(T, inhand_se2_to_matrix(se2) @ T_nom, atol=1e-12)
    np.testing.assert_allclose(matrix_to_inhand_se2(T), se2, atol=1e-9)
    np.testing.assert_allclose(T[:, 0, 3], T_nom[0, 3])  # nominal x offset kept
    one = est.T_to(imgs[0])
    assert one.shape == (4, 4)
    # identity nominal: exactly the contract's in-hand matrix
    np.testing.assert_allclose(base.T_to(imgs), inhand_se2_to_matrix(base.predict(imgs)))


def test_nominal_with_inplane_part_is_rejected(trained):
    e = trained.estimator
    with pytest.raises(ValueError, match="in-plane part"):
        InHandPoseEstimator(e.net, e.normalizer, e.reference, inhand_se2_to_matrix([0.0, 0.01, 0]))
    with pytest.raises(ValueError, match="rigid"):
        InHandPoseEstimator(e.net, e.normalizer, e.reference, 2 * np.eye(4))


def test_call_reads_tactile_rgb_only(trained, synthetic):
    est = trained.estimator
    obs = {
        "proprio": np.zeros(9, np.float32),
        "shear": np.zeros((4, 13, 18), np.float32),
        "tactile_rgb": synthetic.images[0],
    }
    info = {"T_to": np.eye(4) * 7.0}  # garbage ground truth must not be used
    np.testing.assert_array_equal(est(obs, info), est.T_to(synthetic.images[0]))
    with pytest.raises(ValueError, match="obs_tactile_rgb=True"):
        est({"proprio": obs["proprio"], "shear": obs["shear"]}, info)
    with pytest.raises(TypeError, match="Dict observation"):
        est(synthetic.images[0], info)


def test_predict_rejects_bad_images(trained):
    est = trained.estimator
    with pytest.raises(TypeError, match="uint8"):
        est.predict(np.zeros((2, 104, 144, 3), np.float32))
    with pytest.raises(ValueError, match="image_shape"):
        est.predict(np.zeros((2, 96, 144, 3), np.uint8))
    with pytest.raises(ValueError, match="2 fingers"):
        est.predict(np.zeros((3, 104, 144, 3), np.uint8))


# ----------------------------------------------------------------------------- persistence
def test_save_refuses_a_file_or_foreign_folder_and_keeps_it(trained, tmp_path):
    est = trained.estimator
    notes = tmp_path / "notes.txt"
    notes.write_text("keep")
    other = tmp_path / "sweep"
    other.mkdir()
    (other / "config.json").write_text('{"study": "sweep"}')
    for target in (notes, other):
        with pytest.raises(FileExistsError, match="estimator checkpoint"):
            est.save(target)
    assert notes.read_text() == "keep"
    assert (other / "config.json").read_text() == '{"study": "sweep"}'
    est.save(tmp_path / "ihp")
    est.save(tmp_path / "ihp")  # its own earlier checkpoint is replaced
    assert InHandPoseEstimator.load(tmp_path / "ihp").config == est.config


def test_save_load_identical_predictions(trained, synthetic, tmp_path):
    est = trained.estimator
    T_nom = nominal_from_T_to(se3_exp(np.array([0.0, 0.5, 0.0, 0.003, 0.0, 0.0])))
    est = InHandPoseEstimator(
        est.net, est.normalizer, est.reference, T_nom, metadata={"task": "peg"}
    )
    est.save(tmp_path / "ihp")
    loaded = InHandPoseEstimator.load(tmp_path / "ihp")
    assert loaded.metadata == {"task": "peg"}
    imgs = synthetic.images[:8]
    np.testing.assert_array_equal(loaded.predict(imgs), est.predict(imgs))
    np.testing.assert_array_equal(loaded.T_to(imgs), est.T_to(imgs))
    assert loaded.config == est.config
    override = InHandPoseEstimator.load(tmp_path / "ihp", T_nominal=np.eye(4))
    np.testing.assert_array_equal(override.T_nominal, np.eye(4))


def test_load_rejects_version_and_shape_mismatch(trained, tmp_path):
    path = trained.estimator.save(tmp_path / "ihp")
    meta = json.loads((path / "config.json").read_text())
    meta["format_version"] = IHP_FORMAT_VERSION + 1
    (path / "config.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="format_version"):
        InHandPoseEstimator.load(path)
    meta["format_version"] = IHP_FORMAT_VERSION
    meta["config"]["latent_dim"] = 48
    (path / "config.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="shapes do not match"):
        InHandPoseEstimator.load(path)
    meta["format"] = "something-else"
    (path / "config.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="not an IHP checkpoint"):
        InHandPoseEstimator.load(path)
    with pytest.raises(FileNotFoundError):
        InHandPoseEstimator.load(tmp_path / "nothing-here")


def test_cli_trains_and_saves(tmp_path, capsys):
    ds = make_synthetic_dataset(30, seed=2)
    ds.save_npz(tmp_path / "inhand.npz")
    args = ["--dataset", str(tmp_path / "inhand.npz"), "--out", str(tmp_path / "ckpt")]
    metrics = train_main([*args, "--epochs", "1", "--downsample", "8", "--no-progress"])
    assert set(metrics) >= {"mae_y_mm", "mae_z_mm", "mae_theta_deg"}
    assert "validation (selection split) MAE" in capsys.readouterr().out
    est = InHandPoseEstimator.load(tmp_path / "ckpt")
    assert est.predict(ds.images[0]).shape == (3,)
    assert (tmp_path / "ckpt" / "history.json").is_file()


def test_cli_refuses_a_bad_device_and_names_a_damaged_dataset(tmp_path):
    ds = make_synthetic_dataset(10, seed=2)
    path = tmp_path / "inhand.npz"
    ds.save_npz(path)
    args = ["--dataset", str(path), "--epochs", "1", "--no-progress"]
    with pytest.raises(ValueError, match="device must be a torch device .* got 'foo'"):
        train_main([*args, "--out", str(tmp_path / "a"), "--device", "foo"])
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ValueError, match=r"inhand.npz: corrupt or truncated in-hand dataset"):
        train_main([*args, "--out", str(tmp_path / "b")])
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    with pytest.raises(ValueError, match="device must be a torch device .* got 'foo'"):
        InHandPoseEstimator.load(tmp_path / "none", device="foo")


# ----------------------------------------------------------------------------- data
def test_dataset_validation_and_npz_round_trip(tmp_path):
    ds = make_synthetic_dataset(10, seed=0)
    with pytest.raises(TypeError, match="uint8"):
        InHandDataset(ds.images.astype(np.float32), ds.se2)
    with pytest.raises(ValueError, match="se2"):
        InHandDataset(ds.images, ds.se2[:5])
    with pytest.raises(ValueError, match="NaN"):
        InHandDataset(ds.images, np.full((10, 3), np.nan))
    ds.save_npz(tmp_path / "a.npz")
    back = load_inhand_dataset(tmp_path / "a.npz")
    np.testing.assert_array_equal(back.images, ds.images)
    np.testing.assert_array_equal(back.se2, ds.se2)
    np.testing.assert_array_equal(back.reference, ds.reference)
    np.savez(tmp_path / "bad.npz", images=ds.images)
    with pytest.raises(ValueError, match="missing keys"):
        load_inhand_dataset(tmp_path / "bad.npz")
    train, val = ds.split(0.2, seed=0)
    assert (len(train), len(val)) == (8, 2)
    assert not set(map(tuple, train.se2)) & set(map(tuple, val.se2))


def test_preprocess_layout_and_range():
    imgs = np.zeros((2, 104, 144, 3), np.uint8)
    imgs[0, ..., 1] = 255  # left finger, green
    x = preprocess_tactile(imgs, 4)
    assert x.shape == (6, 26, 36) and x.dtype == np.float32
    np.testing.assert_allclose(x[1], 1.0)
    assert x[[0, 2, 3, 4, 5]].max() == 0.0
    assert preprocess_tactile(imgs[None].repeat(3, 0), 4).shape == (3, 6, 26, 36)


def test_synthetic_images_are_mirrored_between_fingers():
    spec = SyntheticGelSpec(noise_std=0.0, shear_mm=0.0, twist_rad=0.0, force_gradient=0.0)
    img = render_synthetic_gel(np.array([0.006, 0.0, 0.0]), np.random.default_rng(0), spec)
    assert img.shape == (2, 104, 144, 3) and img.dtype == np.uint8
    ref = reference_gel_images(spec)
    cols = np.abs(img.astype(float) - ref).sum(axis=(1, 3))  # (2, 144) contact per column
    # object at tool y = +6 mm: left pad (u = -y) sees it left of centre, right pad right of it
    assert cols[0, :72].sum() > 3 * cols[0, 72:].sum()
    assert cols[1, 72:].sum() > 3 * cols[1, :72].sum()
    centroid = (cols * (np.arange(144) + 0.5)).sum(axis=1) / cols.sum(axis=1)
    assert centroid[0] == pytest.approx(144 - centroid[1], abs=3.0)
    # 6 mm at 0.219 mm/px is 27 px off the image centre
    assert centroid[0] == pytest.approx(72 - 6.0 / (1.75 / 8), abs=4.0)


def test_pose_errors_wrap_angles():
    pred = np.array([[0.001, 0.0, np.pi - 0.01]])
    true = np.array([[0.0, 0.0, -np.pi + 0.01]])
    err = pose_errors(pred, true)
    assert err["mae_y_mm"] == pytest.approx(1.0)
    assert err["mae_theta_deg"] == pytest.approx(np.rad2deg(0.02))


def test_loads_collector_format_with_session_groups(tmp_path):
    from gromp_envs.data.inhand import save_inhand

    ds = make_synthetic_dataset(12, seed=4)
    session = np.repeat(np.arange(4), 3)
    T_to = inhand_se2_to_matrix(ds.se2)
    path = save_inhand(
        tmp_path / "peg.npz",
        ds.images,
        ds.se2,
        "peg",
        {"env_ids": ["gromp_envs/PegInsertion-v1"]},
        T_to=T_to,
        session=session,
    )
    back = load_inhand_dataset(path)
    np.testing.assert_array_equal(back.images, ds.images)
    np.testing.assert_array_equal(back.groups, session)
    assert list(back.tasks) == ["peg"] * 12
    np.testing.assert_allclose(back.T_to, T_to)
    # whole sessions stay on one side of the split
    train, val = back.split(0.25, seed=0)
    assert len(val) == 3 and not set(train.groups) & set(val.groups)
    # a directory of files: groups stay distinct per file
    save_inhand(
        tmp_path / "nut.npz",
        ds.images[:6],
        ds.se2[:6],
        "nut",
        {"env_ids": []},
        session=np.zeros(6, np.int64),
    )
    both = load_inhand_dataset(tmp_path)
    assert len(both) == 18 and len(np.unique(both.groups)) == 5
    assert both.select_tasks(["nut"]).se2.shape == (6, 3)


def test_mean_nominal_recovers_out_of_plane_part():
    from gromp_policies.inhand.estimator import mean_nominal

    rng = np.random.default_rng(1)
    T_nom = nominal_from_T_to(se3_exp(np.array([0.0, 0.2, -0.3, 0.002, 0.0, 0.0])))
    se2 = rng.uniform(-0.004, 0.004, size=(20, 3))
    wobble = se3_exp(np.concatenate([rng.normal(0, 1e-3, (20, 3)), np.zeros((20, 3))], 1))
    T_to = inhand_se2_to_matrix(se2) @ T_nom @ wobble
    est = mean_nominal(T_to)
    np.testing.assert_allclose(est, T_nom, atol=2e-3)
    np.testing.assert_allclose(matrix_to_inhand_se2(est), 0.0, atol=1e-12)


def test_training_takes_nominal_from_ground_truth():
    ds = make_synthetic_dataset(20, seed=6)
    T_nom = nominal_from_T_to(se3_exp(np.array([0.0, 0.0, 0.4, 0.003, 0.0, 0.0])))
    gt = InHandDataset(
        ds.images, ds.se2, ds.tasks, ds.reference, T_to=inhand_se2_to_matrix(ds.se2) @ T_nom
    )
    cfg = IHPConfig.paper(epochs=1, batch_size=8, **SMALL)
    est = train_ihp(gt, cfg, progress=False).estimator
    np.testing.assert_allclose(est.T_nominal, T_nom, atol=1e-9)
    assert train_ihp(gt, cfg, T_nominal=None, progress=False).estimator.T_nominal.tolist() == (
        np.eye(4).tolist()
    )


def test_grompwrapper_runs_on_estimates(trained):
    gym = pytest.importorskip("gymnasium")
    import gromp_envs  # noqa: F401  (registers the envs)
    from gromp_policies.manifold import TaskManifold
    from gromp_policies.wrapper import GrOMPWrapper

    est = trained.estimator
    env = gym.make("gromp_envs/PegInsertion-v1", obs_tactile_rgb=True)
    try:
        obs, info = env.reset(seed=0)
        rng = np.random.default_rng(0)
        twists = np.concatenate([rng.normal(0, 0.05, (50, 3)), rng.normal(0, 0.005, (50, 3))], 1)
        manifold = TaskManifold.fit(info["T_so"] @ se3_exp(twists))
        # trained on the synthetic task: refused on the peg unless its metadata is cleared
        assert est.metadata == {"task": "synthetic"}
        with pytest.raises(ValueError, match="made for task 'synthetic'.*task 'peg'"):
            GrOMPWrapper(env, manifold, dim=6, inhand=est)
        est.metadata = {}  # the user's deliberate reuse on another task
        wrapped = GrOMPWrapper(env, manifold, dim=6, inhand=est)
        obs, info = wrapped.reset(seed=0)
        for _ in range(3):
            T_hat = wrapped.current_T_to()
            np.testing.assert_array_equal(T_hat, est.T_to(obs["tactile_rgb"]))
            obs, _, terminated, truncated, info = wrapped.step(obs["proprio"])
            assert not (terminated or truncated)
        # with the full manifold the action is unchanged up to the T_to round trip
        a = np.asarray(obs["proprio"], np.float64)
        np.testing.assert_allclose(wrapped.project_chunk(a[None])[0], a, atol=1e-5)
    finally:
        env.close()
    plain = gym.make("gromp_envs/PegInsertion-v1")
    try:
        wrapped = GrOMPWrapper(plain, manifold, dim=6, inhand=est)
        obs, _ = wrapped.reset(seed=0)
        with pytest.raises(ValueError, match="obs_tactile_rgb=True"):
            wrapped.step(obs["proprio"])
    finally:
        plain.close()


def test_inhand_eval_benchmark_smoke():
    from benchmarks.inhand_eval import format_report, run

    r = run(profile="tiny", samples=30, epochs=1, latency_iters=5, progress=False)
    assert r["held_out_samples"] == 6 and r["train_samples"] == 24
    for key in ("mae_y_mm", "mae_z_mm", "mae_theta_deg", "predict_ms_median", "call_ms_median"):
        assert np.isfinite(r[key]) and r[key] > 0
    text = format_report(r)
    assert "MAE theta" in text and "latency" in text


def test_version_1_checkpoint_loads_with_the_filter_off(trained, synthetic, tmp_path):
    # a version-1 checkpoint (the paper's VAE, written before the filter existed) still loads,
    # with the filter off: the callable is the single-frame estimate
    path = trained.estimator.save(tmp_path / "v1")
    meta = json.loads((path / "config.json").read_text())
    meta["format_version"] = 1
    for key in ("filter", "measurement_std"):
        meta.pop(key)
    for key in ("model", "despeckle", "use_shear", "shear_scale", "cnn_channels", "cnn_hidden"):
        meta["config"].pop(key)
    for key in ("augment_gain", "augment_shear"):
        meta["config"].pop(key)
    (path / "config.json").write_text(json.dumps(meta))
    old = InHandPoseEstimator.load(path)
    assert not old.filter_params.enabled and old.required_obs_keys == ("tactile_rgb",)
    img = synthetic.images[0]
    np.testing.assert_array_equal(old({"tactile_rgb": img}, {}), old.T_to(img))
