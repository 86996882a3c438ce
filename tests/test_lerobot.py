"""LeRobot for real: export to a LeRobotDataset, train a LeRobot policy a step, drive our envs.

lerobot (0.4.x) pins its own torch, so these tests run in an environment of their own
(``make test-lerobot``) and skip elsewhere.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip(
    "lerobot",
    reason="lerobot is not installed here (it pins torch<2.11, beside which the project's torch "
    "cannot live); `make test-lerobot` runs these tests in an environment of its own",
)
torch = pytest.importorskip("torch")

import gromp_envs  # noqa: E402, F401
from gromp_envs.data import load_episodes  # noqa: E402
from gromp_envs.data.collect import collect_demos  # noqa: E402
from gromp_policies.integrations.lerobot import (  # noqa: E402
    ACTION,
    ENV_STATE,
    IMAGE_KEYS,
    STATE,
    LeRobotPolicy,
    export_lerobot_dataset,
)
from gromp_policies.manifold import TaskManifold  # noqa: E402
from gromp_policies.wrapper import GrOMPWrapper  # noqa: E402

ENV_ID = "gromp_envs/PegInsertion-v1"


def tiny_act(**kw):
    from lerobot.policies.act.configuration_act import ACTConfig

    cfg = dict(
        chunk_size=8,
        n_action_steps=8,
        dim_model=32,
        n_heads=2,
        dim_feedforward=64,
        n_encoder_layers=1,
        n_decoder_layers=1,
        use_vae=False,
        pretrained_backbone_weights=None,  # no download: a randomly initialised ResNet
    )
    cfg.update(kw)
    return ACTConfig(**cfg)


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    root = tmp_path_factory.mktemp("gromp-data")
    torch.set_num_threads(1)
    collect_demos("peg", 2, 0, data_dir=root, progress=False)
    collect_demos(
        "peg",
        1,
        0,
        data_dir=root,
        dataset_id="gromp/peg-insertion/rgb-v0",
        tactile_rgb=True,
        progress=False,
    )
    return root


def test_export_round_trip(demos, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = export_lerobot_dataset(
        "gromp/peg-insertion/expert-v0", "local/peg", tmp_path / "peg", data_dir=demos
    )
    assert isinstance(ds, LeRobotDataset)
    ours = load_episodes("gromp/peg-insertion/expert-v0", data_dir=demos)
    assert ds.num_episodes == len(ours) == 2
    assert ds.num_frames == sum(len(e["action"]) for e in ours)
    assert ds.fps == 10
    assert set(ds.features) >= {STATE, ENV_STATE, ACTION}
    # frame t of episode 1 is our row t (state, flattened shear, action)
    again = LeRobotDataset("local/peg", root=tmp_path / "peg")
    start = len(ours[0]["action"])
    for t in (0, 5):
        item = again[start + t]
        assert int(item["episode_index"]) == 1 and int(item["frame_index"]) == t
        np.testing.assert_allclose(item[STATE].numpy(), ours[1]["proprio"][t], atol=1e-6)
        np.testing.assert_allclose(item[ENV_STATE].numpy(), ours[1]["shear"][t].ravel(), atol=1e-6)
        np.testing.assert_allclose(item[ACTION].numpy(), ours[1]["action"][t], atol=1e-6)
    with pytest.raises(FileExistsError):
        export_lerobot_dataset(
            "gromp/peg-insertion/expert-v0", "local/peg", tmp_path / "peg", data_dir=demos
        )
    with pytest.raises(ValueError, match="tactile_rgb"):
        export_lerobot_dataset(
            "gromp/peg-insertion/expert-v0", "x", tmp_path / "x", data_dir=demos, images=True
        )


def test_act_trains_on_the_export_and_drives_a_wrapped_env(demos, tmp_path):
    """A LeRobot ACT policy: a few training steps on the export, then select_action in our env."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.policies.act.modeling_act import ACTPolicy

    torch.manual_seed(0)
    ds = export_lerobot_dataset(
        "gromp/peg-insertion/expert-v0", "local/peg", tmp_path / "peg", data_dir=demos
    )
    config = tiny_act()
    policy = LeRobotPolicy.from_config(ACTPolicy, config, ds.meta)
    # train: LeRobot's own dataset loading with action chunks, its pre-processor, its loss
    delta = {ACTION: [i / ds.fps for i in config.action_delta_indices]}
    train = LeRobotDataset("local/peg", root=tmp_path / "peg", delta_timestamps=delta)
    loader = torch.utils.data.DataLoader(train, batch_size=8, shuffle=True)
    opt = torch.optim.AdamW(policy.policy.parameters(), lr=1e-3)
    policy.policy.train()
    losses = []
    for _, batch in zip(range(6), loader):
        loss, _ = policy.policy.forward(policy.preprocessor(batch))
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    policy.policy.eval()
    assert all(np.isfinite(losses)), losses
    # save / load round trip of the trained policy and its processors
    policy.policy.save_pretrained(tmp_path / "act")
    policy.preprocessor.save_pretrained(tmp_path / "act")
    policy.postprocessor.save_pretrained(tmp_path / "act")
    loaded = LeRobotPolicy.from_pretrained(ACTPolicy, tmp_path / "act")

    # drive the env through GrOMPWrapper with select_action, as a plain callable
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        manifold = TaskManifold.fit(
            [e["T_so"] for e in load_episodes("gromp/peg-insertion/expert-v0", data_dir=demos)]
        )
    env = GrOMPWrapper(gym.make(ENV_ID, tactile="direct", max_episode_steps=10), manifold, dim=3)
    for pol in (policy, loaded):
        obs, info = env.reset(seed=0)
        pol.reset()
        actions = []
        for _ in range(10):
            a = pol(obs)
            assert a.shape == (9,) and a.dtype == np.float32 and np.isfinite(a).all()
            actions.append(a)
            obs, reward, terminated, truncated, info = env.step(a)
            assert info["gromp"]["dim"] == 3
            np.testing.assert_allclose(info["gromp"]["raw_action"], a, atol=1e-7)
            if terminated or truncated:
                break
        # unnormalised pose9 actions near the demonstrations' workspace, not normalised noise
        assert np.abs(np.array(actions)[:, :3]).max() < 0.5
    # identical weights and processors: identical actions
    obs, _ = env.reset(seed=1)
    policy.reset()
    loaded.reset()
    np.testing.assert_allclose(policy(obs), loaded(obs), atol=1e-5)
    # SB3-style predict, with episode_start resetting the action queue
    a, state = loaded.predict(obs, episode_start=np.array([True]))
    assert state is None and a.shape == (9,)


def test_gel_images_export_and_act_with_vision(demos, tmp_path):
    from lerobot.policies.act.modeling_act import ACTPolicy

    ds = export_lerobot_dataset(
        "gromp/peg-insertion/rgb-v0", "local/rgb", tmp_path / "rgb", data_dir=demos
    )
    assert set(IMAGE_KEYS) <= set(ds.features)
    item = ds[3]
    for key in IMAGE_KEYS:
        img = item[key]
        assert (
            tuple(img.shape) == (3, 104, 144) and 0.0 <= float(img.min()) <= float(img.max()) <= 1.0
        )
    ours = load_episodes("gromp/peg-insertion/rgb-v0", data_dir=demos, include_tactile_rgb=True)
    np.testing.assert_allclose(
        (item[IMAGE_KEYS[1]].permute(1, 2, 0).numpy() * 255).round(),
        ours[0]["tactile_rgb"][3, 1],
        atol=1,
    )
    torch.manual_seed(0)
    policy = LeRobotPolicy.from_config(ACTPolicy, tiny_act(), ds.meta)
    env = gym.make(ENV_ID, tactile="direct", obs_tactile_rgb=True)
    obs, _ = env.reset(seed=0)
    policy.reset()
    a = policy(obs)
    assert a.shape == (9,) and np.isfinite(a).all()
    env.step(a)


def test_adapter_rejects_non_lerobot_policies():
    with pytest.raises(TypeError, match="select_action"):
        LeRobotPolicy(object())
