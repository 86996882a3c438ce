"""Training loop, checkpoints/resume and CLI of the Diffusion Policy baseline."""

import dataclasses
import json
import re

import numpy as np
import pytest
import torch

from gromp_envs.cli_errors import UsageError
from gromp_policies.diffusion.config import (
    DataConfig,
    DiffusionConfig,
    EncoderConfig,
    NoiseConfig,
    UnetConfig,
    get_profile,
)
from gromp_policies.diffusion.policy import DiffusionPolicy
from gromp_policies.diffusion.train import (
    load_episodes,
    load_episodes_npz,
    main,
    save_episodes_npz,
    train_policy,
)
from gromp_policies.testing import make_synthetic_episodes

torch.set_num_threads(1)


def _tiny(**train) -> DiffusionConfig:
    return get_profile("tiny").with_train(**train)


@pytest.fixture(scope="module")
def episodes():
    return make_synthetic_episodes(3, length=48, seed=0)


def test_loss_falls_on_synthetic_problem(episodes):
    cfg = _tiny(num_steps=300, batch_size=64, lr=3e-3, warmup_steps=20, val_every=100, seed=0)
    policy_cfg = dataclasses.replace(
        cfg.policy,
        encoder=EncoderConfig(channels=(8, 16), feature_dim=32),
        unet=UnetConfig(down_dims=(32, 64), n_groups=8, diffusion_step_embed_dim=16),
        noise=NoiseConfig(num_train_timesteps=100, inference_scale=10),
    )
    cfg = cfg.replace(policy=policy_cfg, data=DataConfig(pairs_per_episode=16, augment_copies=2))
    losses = []
    policy = train_policy(episodes, cfg, callback=lambda step, m: losses.append(m["train_loss"]))
    assert len(losses) == 300
    initial, final = np.mean(losses[:10]), np.mean(losses[-20:])
    assert final < 0.5 * initial, (initial, final)
    history = policy.train_history
    assert [r["step"] for r in history] == [100, 200, 300]
    assert history[-1]["val_loss"] < history[0]["val_loss"]
    assert not policy.training
    chunk = policy.predict_chunk(
        {"shear": episodes[0]["shear"][0], "proprio": episodes[0]["proprio"][0]}
    )
    assert chunk.shape == (8, 9) and np.all(np.isfinite(chunk))


@pytest.mark.parametrize("select", ["val_loss", "action_error"])
def test_deploys_weights_chosen_by_the_select_rule(episodes, tmp_path, select):
    cfg = _tiny(num_steps=12, val_every=3, select=select)
    policy = train_policy(episodes, cfg, tmp_path)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["select"] == select
    key = {"val_loss": "val_loss", "action_error": "action_score"}[select]
    scores = [r[key] for r in metrics["history"]]
    assert metrics["best_val"] == min(scores)
    assert metrics["best_step"] == metrics["history"][int(np.argmin(scores))]["step"]
    assert policy.selected_step == metrics["best_step"]
    if select == "action_error":
        for r in metrics["history"]:
            assert r["action_mm"] > 0 and r["action_deg"] >= 0
            assert r["action_score"] == pytest.approx(r["action_mm"] + r["action_deg"])
    saved = DiffusionPolicy.load(tmp_path / "policy")
    for k, v in policy.state_dict().items():
        torch.testing.assert_close(saved.state_dict()[k], v, rtol=0, atol=0)


def test_final_rule_and_no_validation_deploy_the_last_ema(episodes, tmp_path):
    final = train_policy(episodes, _tiny(num_steps=9, val_every=3, select="final"), tmp_path)
    assert final.selected_step == 9
    ckpt = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    ema = ckpt["ema"]["shadow_params"]
    for (name, p), shadow in zip(final.named_parameters(), ema):
        torch.testing.assert_close(p.detach(), shadow, rtol=0, atol=0, msg=name)
    cfg = _tiny(num_steps=9, val_every=3, select="val_loss")
    alone = train_policy(episodes, cfg.replace(data=dataclasses.replace(cfg.data, val_ratio=0.0)))
    assert alone.selected_step == 9  # no held-out episodes: nothing to select on


def test_normalizer_is_fitted_on_the_training_split_only(episodes):
    from gromp_policies.diffusion.dataset import split_episodes
    from gromp_policies.diffusion.normalizer import PolicyNormalizer

    cfg = _tiny(num_steps=2, val_every=2, seed=4)
    policy = train_policy(episodes, cfg)
    train_ids, val_ids = split_episodes(len(episodes), cfg.data.val_ratio, cfg.train.seed)
    assert val_ids
    assert policy.normalizer == PolicyNormalizer.fit([episodes[i] for i in train_ids])
    assert policy.normalizer != PolicyNormalizer.fit(episodes)


class _CausalEstimator:
    """Counts resets and sees frames in order; T_to from the gel image's mean value."""

    def __init__(self):
        self.frames, self.resets = [], 0

    def reset(self):
        self.resets += 1
        self.frames.append("reset")

    def __call__(self, obs, info):
        from gromp_policies.lie import inhand_se2_to_matrix

        assert info == {}  # no ground truth reaches the estimator
        v = float(obs["tactile_rgb"].mean())
        self.frames.append(v)
        return inhand_se2_to_matrix(np.array([1e-4 * v, 0.01, 0.0]))


def test_inhand_inputs_ihp_is_causal_and_oracle_reads_ground_truth(episodes):
    from gromp_policies.diffusion.inhand_input import inhand_inputs

    eps = [
        {
            **ep,
            "tactile_rgb": np.arange(len(ep["proprio"]))[:, None, None, None, None]
            * np.ones((1, 2, 3, 3, 3), np.uint8),
        }
        for ep in episodes[:2]
    ]
    est = _CausalEstimator()
    feats = inhand_inputs(eps, "ihp", est)
    T = len(eps[0]["proprio"])
    assert est.frames == ["reset", *range(T), "reset", *range(T)]
    np.testing.assert_allclose(feats[0][:, 0], 1e-4 * np.arange(T), atol=1e-7)
    oracle = inhand_inputs(eps, "oracle")
    np.testing.assert_allclose(oracle[1], eps[1]["inhand_se2"], atol=1e-6)
    with pytest.raises(ValueError, match="tactile_rgb"):
        inhand_inputs(episodes[:1], "ihp", est)
    with pytest.raises(ValueError, match="estimator"):
        inhand_inputs(eps, "ihp")
    with pytest.raises(ValueError, match="mode"):
        inhand_inputs(eps, "none")


def test_train_with_inhand_input_and_identity(episodes, tmp_path):
    eps = [
        {**ep, "tactile_rgb": np.full((len(ep["proprio"]), 2, 3, 3, 3), 7 * i, np.uint8)}
        for i, ep in enumerate(episodes)
    ]
    cfg = _tiny(num_steps=3, val_every=3).with_obs(inhand_input="ihp", n_obs_steps=2)
    with pytest.raises(ValueError, match="estimator"):
        train_policy(eps, cfg)
    with pytest.raises(ValueError, match="only for inhand_input='ihp'"):
        train_policy(eps, _tiny(num_steps=3), inhand=_CausalEstimator())
    est = _CausalEstimator()
    ident = {"task": "peg", "env_id": "gromp_envs/PegInsertion-v1", "tactile": "direct"}
    policy = train_policy(eps, cfg, tmp_path, inhand=est, identity=ident)
    assert est.resets == 3 and policy.inhand is est
    assert policy.normalizer.inhand is not None
    assert policy.identity.env_id == "gromp_envs/PegInsertion-v1"
    assert policy.identity.num_demos == 3
    loaded = DiffusionPolicy.load(tmp_path / "policy", inhand=est)
    assert loaded.identity == policy.identity and loaded.config.n_obs_steps == 2


def test_object_frame_trains_on_object_poses_and_round_trips(episodes, tmp_path):
    from gromp_policies.diffusion.inhand_input import tool_to_object

    cfg = _tiny(num_steps=3, val_every=3).with_obs(inhand_input="oracle", action_frame="object")
    assert cfg.action_frame == "object"
    policy = train_policy(episodes, cfg, tmp_path)
    # the normaliser saw the training split's object poses, not tool poses
    from gromp_policies.diffusion.dataset import split_episodes

    train_ids, _ = split_episodes(len(episodes), cfg.data.val_ratio, cfg.train.seed)
    obj = np.concatenate(
        [tool_to_object(episodes[i]["proprio"], episodes[i]["inhand_se2"]) for i in train_ids]
    )
    lo, hi = obj[:, :3].min(0), obj[:, :3].max(0)
    norm = policy.normalizer.proprio
    for ep_lo_hi in (lo, hi):
        full = np.zeros(9)
        full[:3] = ep_lo_hi
        assert np.all(np.abs(np.abs(norm.normalize(full)[:3]) - 1.0) < 1e-4)
    loaded = DiffusionPolicy.load(tmp_path / "policy")
    assert loaded.config.action_frame == "object"
    with pytest.raises(ValueError, match="needs an in-hand pose input"):
        _tiny().with_obs(action_frame="object")


def test_resume_continues_identically(episodes, tmp_path):
    cfg = _tiny(num_steps=6, val_every=3, checkpoint_every=100)
    straight = train_policy(episodes, cfg, tmp_path / "a")
    train_policy(episodes, cfg, tmp_path / "b", callback=lambda step, m: step == 3)
    ckpt = torch.load(tmp_path / "b" / "checkpoint.pt", weights_only=False)
    assert ckpt["step"] == 3
    resumed = train_policy(episodes, cfg, tmp_path / "b", resume=True)
    for k, v in straight.state_dict().items():
        torch.testing.assert_close(resumed.state_dict()[k], v, rtol=0, atol=0)
    a = torch.load(tmp_path / "a" / "checkpoint.pt", weights_only=False)
    b = torch.load(tmp_path / "b" / "checkpoint.pt", weights_only=False)
    for k, v in a["model"].items():
        torch.testing.assert_close(b["model"][k], v, rtol=0, atol=0)
    strip = [{k: r[k] for k in ("step", "train_loss", "val_loss", "lr")} for r in a["history"]]
    assert strip == [
        {k: r[k] for k in ("step", "train_loss", "val_loss", "lr")} for r in b["history"]
    ]


def test_resume_between_validations_keeps_the_running_train_loss(episodes, tmp_path):
    cfg = _tiny(num_steps=6, val_every=4, checkpoint_every=100)
    straight = train_policy(episodes, cfg, tmp_path / "a")
    train_policy(episodes, cfg, tmp_path / "b", callback=lambda step, m: step == 3)
    resumed = train_policy(episodes, cfg, tmp_path / "b", resume=True)
    keys = ("step", "train_loss", "val_loss")
    assert [{k: r[k] for k in keys} for r in resumed.train_history] == [
        {k: r[k] for k in keys} for r in straight.train_history
    ]


def test_resume_rejects_other_config_or_data(episodes, tmp_path):
    cfg = _tiny(num_steps=3, val_every=3)
    train_policy(episodes, cfg, tmp_path)
    with pytest.raises(ValueError, match="configuration"):
        train_policy(episodes, _tiny(num_steps=3, val_every=3, lr=0.5), tmp_path, resume=True)
    with pytest.raises(ValueError, match="other data"):
        train_policy(make_synthetic_episodes(3, 48, seed=9), cfg, tmp_path, resume=True)
    with pytest.raises(FileNotFoundError):
        train_policy(episodes, cfg, tmp_path / "empty", resume=True)
    with pytest.raises(ValueError, match="out_dir"):
        train_policy(episodes, cfg, None, resume=True)


def test_single_episode_and_bad_input(episodes):
    policy = train_policy(episodes[:1], _tiny(num_steps=2, val_every=2))
    assert len(policy.train_history) == 1
    with pytest.raises(ValueError, match="at least one"):
        train_policy([], _tiny())
    with pytest.raises(ValueError, match="misses keys"):
        train_policy([{"proprio": episodes[0]["proprio"]}], _tiny())
    with pytest.raises(TypeError):
        train_policy(episodes, dataclasses.asdict(_tiny()))


def test_npz_episode_round_trip(episodes, tmp_path):
    path = tmp_path / "eps.npz"
    save_episodes_npz(path, episodes)
    back = load_episodes_npz(path)
    assert len(back) == 3
    for a, b in zip(episodes, back):
        assert set(a) == set(b)
        for k in a:
            np.testing.assert_array_equal(a[k], b[k])
    assert len(load_episodes(path, max_demos=2)) == 2
    np.savez(tmp_path / "bad.npz", proprio=np.zeros((2, 9)))
    with pytest.raises(ValueError, match="field"):
        load_episodes_npz(tmp_path / "bad.npz")


def test_cli_trains_saves_and_resumes(episodes, tmp_path, capsys):
    data = tmp_path / "eps.npz"
    save_episodes_npz(data, episodes)
    out = tmp_path / "run"
    args = [
        "--dataset",
        str(data),
        "--out",
        str(out),
        "--profile",
        "tiny",
        "--steps",
        "4",
        "--max-demos",
        "2",
        "--seed",
        "1",
        "--no-progress",
        "--threads",
        "1",
    ]
    assert main(args) == 0
    assert "policy saved" in capsys.readouterr().out
    policy = DiffusionPolicy.load(out / "policy")
    assert policy.config == get_profile("tiny").policy
    cfg = json.loads((out / "train_config.json").read_text())
    assert cfg["train"]["seed"] == 1 and cfg["train"]["num_steps"] == 4
    assert main(args + ["--resume"]) == 0  # already finished: reloads the checkpoint
    with pytest.raises(ValueError, match="configuration"):
        main([*args[:7], "5", *args[8:], "--resume"])
    cfg = json.loads((out / "train_config.json").read_text())  # a refused resume wrote nothing
    assert cfg["train"]["num_steps"] == 4
    with pytest.raises(UsageError, match="--dataset given 2 times"):
        main(["--dataset", str(data), *args])
    with pytest.raises(ValueError, match="max_demos=9 but .* holds 3 episode"):
        main([*args[:9], "9", *args[10:], "--out", str(tmp_path / "other")])


def test_cli_refuses_an_unfinished_run_and_overwrite_clears_the_old_one(
    episodes, tmp_path, monkeypatch
):
    from gromp_policies.diffusion import train as train_cli

    data = tmp_path / "eps.npz"
    save_episodes_npz(data, episodes)
    out = tmp_path / "run"
    args = ["--dataset", str(data), "--out", str(out), "--profile", "tiny", "--steps", "4"]
    args += ["--no-progress", "--threads", "1"]
    assert main(args) == 0
    (out / "policy" / "config.json").unlink()  # as if killed before the policy was written
    (out / "policy" / "model.safetensors").unlink()
    with pytest.raises(UsageError, match="unfinished run .*--resume"):
        main(args)
    assert main(args + ["--resume"]) == 0
    assert (out / "policy" / "config.json").is_file()

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(train_cli, "train_policy", interrupted)
    with pytest.raises(KeyboardInterrupt):
        main(args + ["--overwrite", "--seed", "3"])
    assert not (out / "policy").exists()  # no stale policy beside the new run's files
    assert not (out / "checkpoint.pt").exists()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--threads", "0"], "num_threads must be an int >= 1 or None, got 0"),
        (["--device", "foo"], "device must be a torch device such as 'cpu' or 'cuda:0', got 'foo'"),
        (["--device", "cuda:7"], "device 'cuda:7'"),
    ],
)
def test_cli_refuses_a_bad_device_or_thread_count_before_reading(tmp_path, extra, message):
    import torch

    if extra[-1] == "cuda:7" and torch.cuda.device_count() > 7:
        pytest.skip("this machine has 8 GPUs")
    out = tmp_path / "run"
    args = ["--dataset", str(tmp_path / "none.npz"), "--out", str(out), "--profile", "tiny"]
    with pytest.raises(ValueError, match=re.escape(message)):
        main([*args, *extra])  # the dataset does not exist: the check comes first
    assert not (out / "train_config.json").exists()


@pytest.mark.parametrize("damage", ["cut", "text"])
def test_a_damaged_episodes_file_is_named(episodes, tmp_path, damage):
    data = tmp_path / "eps.npz"
    save_episodes_npz(data, episodes)
    raw = data.read_bytes()
    data.write_bytes(raw[: len(raw) // 2] if damage == "cut" else b"not an archive\n")
    with pytest.raises(ValueError, match=rf"{re.escape(str(data))}: corrupt or truncated episodes"):
        load_episodes_npz(data)


@pytest.mark.slow
def test_quick_profile_fits_demonstrations():
    """The quick preset fits shear-conditioned trajectories: on its training episodes its chunks
    are far closer to the demonstrated ones than holding the current pose. (Selection by the
    clean training pairs, val_ratio=0: six demonstrations of a continuous latent are too few to
    ask for generalisation.)"""
    from gromp_policies.diffusion.dataset import action_chunk

    episodes = make_synthetic_episodes(6, length=64, seed=0)
    cfg = get_profile("quick").with_train(num_steps=1000, val_every=250, progress=False)
    cfg = cfg.replace(data=DataConfig(val_ratio=0.0))
    policy = train_policy(episodes, cfg)
    for ep in episodes[:2]:
        errors, hold = [], []
        for t in range(0, 56, 4):
            obs = {"shear": ep["shear"][t], "proprio": ep["proprio"][t]}
            chunk = policy.predict_chunk(obs, deterministic=True)
            truth = action_chunk(ep["action"], t, 8)
            errors.append(np.abs(chunk[:, :3] - truth[:, :3]).max())
            hold.append(np.abs(ep["proprio"][t][:3] - truth[:, :3]).max())
        assert np.mean(errors) < 0.5 * np.mean(hold), (np.mean(errors), np.mean(hold))
