"""Demonstration processing and normalisation of the Diffusion Policy baseline."""

import numpy as np
import pytest
import torch

from gromp_policies.diffusion.config import DataConfig
from gromp_policies.diffusion.dataset import (
    ChunkDataset,
    action_chunk,
    observation_indices,
    sample_time_indices,
    split_episodes,
    validate_episode,
)
from gromp_policies.diffusion.normalizer import ChannelNormalizer, PolicyNormalizer
from gromp_policies.testing import make_synthetic_episodes


@pytest.fixture(scope="module")
def episodes():
    return make_synthetic_episodes(3, length=80, seed=1)


# ------------------------------------------------------------------ normaliser
def test_channel_normalizer_maps_to_unit_interval_and_round_trips():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(50, 5)) * [1, 10, 0.01, 3, 100] + [0, 5, -2, 1, 7]
    n = ChannelNormalizer.fit(x)
    y = n.normalize(x)
    np.testing.assert_allclose(y.min(axis=0), -1.0, atol=1e-12)
    np.testing.assert_allclose(y.max(axis=0), 1.0, atol=1e-12)
    np.testing.assert_allclose(n.unnormalize(y), x, rtol=1e-12, atol=1e-12)
    # float32 and torch keep their type and round-trip to float32 precision
    x32 = x.astype(np.float32)
    assert n.normalize(x32).dtype == np.float32
    t = torch.from_numpy(x32)
    back = n.unnormalize(n.normalize(t))
    assert isinstance(back, torch.Tensor) and back.dtype == torch.float32
    torch.testing.assert_close(back, t, rtol=1e-5, atol=1e-4)


def test_constant_channel_is_finite_and_round_trips():
    x = np.stack([np.linspace(0, 1, 10), np.full(10, 3.5), np.zeros(10)], axis=-1)
    n = ChannelNormalizer.fit(x)
    y = n.normalize(x)
    assert np.all(np.isfinite(y))
    np.testing.assert_array_equal(y[:, 1], 0.0)
    np.testing.assert_array_equal(y[:, 2], 0.0)
    np.testing.assert_array_equal(n.unnormalize(y)[:, 1:], x[:, 1:])


def test_identity_channels_stay_raw():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(20, 9)) * 5
    n = ChannelNormalizer.fit(x, identity_channels=range(3, 9))
    y = n.normalize(x)
    np.testing.assert_array_equal(y[:, 3:], x[:, 3:])
    np.testing.assert_allclose(np.abs(y[:, :3]).max(axis=0), 1.0)
    with pytest.raises(ValueError, match="out of range"):
        ChannelNormalizer.fit(x, identity_channels=[9])


def test_shear_channel_axis():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(7, 4, 13, 18)) * np.array([1, 2, 3, 4])[:, None, None]
    n = ChannelNormalizer.fit(x, channel_axis=-3)
    assert n.num_channels == 4
    y = n.normalize(x)
    np.testing.assert_allclose(y.max(axis=(0, 2, 3)), 1.0)
    np.testing.assert_allclose(y.min(axis=(0, 2, 3)), -1.0)
    # works on a single unbatched field too
    np.testing.assert_allclose(n.normalize(x[0]), y[0])
    with pytest.raises(ValueError, match="channels"):
        n.normalize(x[:, :3])


def test_normalizer_errors():
    with pytest.raises(ValueError, match="NaN"):
        ChannelNormalizer.fit(np.array([[np.nan, 1.0]]))
    with pytest.raises(ValueError):
        ChannelNormalizer.fit(np.zeros((0, 3)))
    with pytest.raises(ValueError, match="non-zero"):
        ChannelNormalizer([0.0], [0.0])


def test_policy_normalizer_fit_and_json_round_trip(episodes, tmp_path):
    n = PolicyNormalizer.fit(episodes)
    # rotation columns of proprio/action are left raw, translations normalised
    np.testing.assert_array_equal(n.action.scale[3:], 1.0)
    np.testing.assert_array_equal(n.proprio.offset[3:], 0.0)
    acts = np.concatenate([e["action"] for e in episodes])
    y = n.action.normalize(acts)
    np.testing.assert_allclose(np.abs(y[:, :3]).max(axis=0), 1.0, atol=1e-6)
    np.testing.assert_array_equal(y[:, 3:], acts[:, 3:])
    path = tmp_path / "norm.json"
    n.save(path)
    back = PolicyNormalizer.load(path)
    assert back == n  # exact: floats are written with full precision
    assert back.inhand is None
    # the synthetic episodes hold y at 0: give each a different in-hand offset
    shifted = [e["inhand_se2"] + [0.001 * i, 0.0, 0.0] for i, e in enumerate(episodes)]
    with_ih = PolicyNormalizer.fit(
        [{**e, "inhand": s} for e, s in zip(episodes, shifted)], inhand=True
    )
    se2 = np.concatenate(shifted)
    y = with_ih.inhand.normalize(se2)
    np.testing.assert_allclose(y.min(axis=0), -1.0, atol=1e-6)  # all three channels scaled
    np.testing.assert_allclose(y.max(axis=0), 1.0, atol=1e-6)
    with_ih.save(path)
    assert PolicyNormalizer.load(path) == with_ih and with_ih != n
    with pytest.raises(ValueError, match="misses keys"):
        PolicyNormalizer.fit([{"proprio": acts}])


# ------------------------------------------------------------------ sampling
def test_sample_time_indices():
    idx = sample_time_indices(256, 64)
    np.testing.assert_array_equal(idx, np.arange(0, 256, 4))
    idx = sample_time_indices(100, 64)
    assert len(np.unique(idx)) == 64 and idx[0] == 0 and idx[-1] <= 99
    short = sample_time_indices(10, 64)
    assert short.shape == (64,) and set(short) == set(range(10))
    with pytest.raises(ValueError):
        sample_time_indices(0, 64)


def test_action_chunk_pads_with_last_action():
    acts = np.arange(5 * 9, dtype=np.float32).reshape(5, 9)
    np.testing.assert_array_equal(action_chunk(acts, 1, 3), acts[1:4])
    chunk = action_chunk(acts, 3, 8)
    np.testing.assert_array_equal(chunk[:2], acts[3:5])
    np.testing.assert_array_equal(chunk[2:], np.repeat(acts[-1:], 6, axis=0))


def test_dataset_counts_64_pairs_times_8_copies(episodes):
    n = PolicyNormalizer.fit(episodes)
    ds = ChunkDataset(episodes, n, horizon=8, config=DataConfig(), seed=0)
    assert ds.num_pairs == 3 * 64
    assert len(ds) == 3 * 64 * 8
    np.testing.assert_array_equal(np.bincount(ds.episode_ids), [64, 64, 64])
    item = ds[5]
    assert item["shear"].shape == (1, 4, 13, 18) and item["shear"].dtype == torch.float32
    assert item["proprio"].shape == (1, 9) and item["action"].shape == (8, 9)
    assert "inhand" not in item
    assert len(ChunkDataset(episodes, n, 8, DataConfig(), augment=False)) == 3 * 64


def test_dataset_pairs_match_episode_and_pad(episodes):
    n = PolicyNormalizer.fit(episodes)
    ds = ChunkDataset(episodes, n, horizon=8, config=DataConfig(), seed=0)
    last = ds.num_pairs - 1  # last pair of episode 2, near its end
    t = int(ds.time_indices[last])
    ep = episodes[2]
    assert t + 8 > len(ep["action"])  # its chunk runs past the end
    expected = action_chunk(ep["action"], t, 8)
    raw = n.action.unnormalize(ds.action[last])
    np.testing.assert_allclose(raw, expected, atol=1e-6)
    np.testing.assert_array_equal(raw[-1], raw[-2])
    np.testing.assert_allclose(
        n.proprio.unnormalize(ds.proprio[last, 0]), ep["proprio"][t], atol=1e-6
    )


def test_observation_indices_clamp_at_episode_start():
    np.testing.assert_array_equal(observation_indices(5, 2), [4, 5])
    np.testing.assert_array_equal(observation_indices(0, 2), [0, 0])
    np.testing.assert_array_equal(observation_indices(1, 3), [0, 0, 1])
    np.testing.assert_array_equal(observation_indices(7, 1), [7])


def test_observation_window_and_inhand_input(episodes):
    eps = [{**ep, "inhand": ep["inhand_se2"].astype(np.float32)} for ep in episodes]
    n = PolicyNormalizer.fit(eps, inhand=True)
    assert n.inhand is not None and n.inhand.num_channels == 3
    ds = ChunkDataset(eps, n, 8, DataConfig(), seed=0, n_obs_steps=2, inhand=True)
    assert ds.shear.shape[1:] == (2, 4, 13, 18) and ds.inhand.shape[1:] == (2, 3)
    for pair in (0, 1, 64 + 10):
        e, t = int(ds.episode_ids[pair]), int(ds.time_indices[pair])
        steps = observation_indices(t, 2)
        np.testing.assert_allclose(
            n.proprio.unnormalize(ds.proprio[pair]), eps[e]["proprio"][steps], atol=1e-6
        )
        np.testing.assert_allclose(
            n.inhand.unnormalize(ds.inhand[pair]), eps[e]["inhand"][steps], atol=1e-6
        )
    # noise goes on the shear field of both steps, never on the in-hand input
    item = ds[ds.num_pairs + 3]
    assert not np.allclose(item["shear"].numpy(), ds.shear[3])
    np.testing.assert_array_equal(item["inhand"].numpy(), ds.inhand[3])
    with pytest.raises(ValueError, match="inhand=True"):
        ChunkDataset(eps, PolicyNormalizer.fit(eps), 8, DataConfig(), inhand=True)
    with pytest.raises(ValueError, match="'inhand' input"):
        ChunkDataset(episodes, n, 8, DataConfig(), inhand=True)


def test_augmentation_noise(episodes):
    n = PolicyNormalizer.fit(episodes)
    cfg = DataConfig()
    ds = ChunkDataset(episodes, n, 8, cfg, seed=3)
    clean = ds.shear[0]
    np.testing.assert_array_equal(ds[0]["shear"].numpy(), clean)  # copy 0 clean
    noisy = np.stack([ds[c * ds.num_pairs]["shear"].numpy() for c in range(1, 8)])
    diff = noisy - clean
    assert abs(diff.std() - 0.1) < 0.01 and abs(diff.mean()) < 0.01
    assert not np.allclose(noisy[0], noisy[1])  # copies get different noise
    # seeded: the same item gives the same noise, another seed different noise
    again = ChunkDataset(episodes, n, 8, cfg, seed=3)
    np.testing.assert_array_equal(again[ds.num_pairs]["shear"], ds[ds.num_pairs]["shear"])
    other = ChunkDataset(episodes, n, 8, cfg, seed=4)
    assert not torch.equal(other[ds.num_pairs]["shear"], ds[ds.num_pairs]["shear"])
    # actions and proprio are never noised
    torch.testing.assert_close(ds[ds.num_pairs]["action"], ds[0]["action"])
    all_noisy = ChunkDataset(episodes, n, 8, DataConfig(clean_first_copy=False), seed=3)
    assert not np.allclose(all_noisy[0]["shear"].numpy(), clean)
    with pytest.raises(IndexError):
        ds[len(ds)]


def test_get_batch_matches_items(episodes):
    n = PolicyNormalizer.fit(episodes)
    ds = ChunkDataset(episodes, n, 8, DataConfig(), seed=0)
    idx = [0, 700, 1500, -1]
    batch = ds.get_batch(idx)
    for row, i in enumerate(idx):
        for k in ("shear", "proprio", "action"):
            torch.testing.assert_close(batch[k][row], ds[i][k])


def test_split_by_episode():
    train, val = split_episodes(10, 0.2, seed=0)
    assert len(train) == 8 and len(val) == 2
    assert sorted(train + val) == list(range(10))
    assert split_episodes(10, 0.2, seed=0) == (train, val)
    assert split_episodes(10, 0.2, seed=1) != (train, val)
    assert split_episodes(1, 0.2, seed=0) == ([0], [])
    assert len(split_episodes(2, 0.2, seed=0)[1]) == 1
    assert split_episodes(5, 0.0, seed=0) == ([0, 1, 2, 3, 4], [])


def test_validate_episode_errors(episodes):
    ep = dict(episodes[0])
    assert validate_episode(ep) == 80
    with pytest.raises(ValueError, match="misses keys"):
        validate_episode({"proprio": ep["proprio"]})
    with pytest.raises(ValueError, match="shear"):
        validate_episode({**ep, "shear": ep["shear"][:, :2]})
    with pytest.raises(ValueError, match="different lengths"):
        validate_episode({**ep, "action": ep["action"][:-1]})
    bad = ep["action"].copy()
    bad[3, 0] = np.inf
    with pytest.raises(ValueError, match="NaN or inf"):
        validate_episode({**ep, "action": bad})
    with pytest.raises(TypeError):
        validate_episode([1, 2])
