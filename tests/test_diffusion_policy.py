"""DiffusionPolicy: loss, sampling, the step-level policy API, save/load."""

import json

import numpy as np
import pytest
import torch

from gromp_policies.diffusion.config import get_profile
from gromp_policies.diffusion.dataset import ChunkDataset
from gromp_policies.diffusion.normalizer import ChannelNormalizer, PolicyNormalizer
from gromp_policies.diffusion.policy import FORMAT_VERSION, DiffusionPolicy
from gromp_policies.diffusion.synthetic import make_synthetic_episodes
from gromp_policies.lie import pose9_to_matrix

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def episodes():
    return make_synthetic_episodes(2, length=40, seed=0)


@pytest.fixture
def policy(episodes):
    torch.manual_seed(0)
    cfg = get_profile("tiny").policy
    return DiffusionPolicy(cfg, PolicyNormalizer.fit(episodes)).eval()


def _obs(ep, t=0):
    return {"shear": ep["shear"][t], "proprio": ep["proprio"][t]}


def _batched_obs(episodes, ts):
    return {
        "shear": np.stack([episodes[i % 2]["shear"][t] for i, t in enumerate(ts)]),
        "proprio": np.stack([episodes[i % 2]["proprio"][t] for i, t in enumerate(ts)]),
    }


class CountingPolicy:
    """Counts calls of the policy's sampler."""

    def __init__(self, policy):
        self.calls = []
        original = policy._sample_np

        def wrapped(obs, deterministic):
            self.calls.append(obs["proprio"].shape[0])
            return original(obs, deterministic)

        policy._sample_np = wrapped


def test_compute_loss_is_finite_scalar_with_grad(policy, episodes):
    ds = ChunkDataset(episodes, policy.normalizer, 8, get_profile("tiny").data)
    loss = policy.compute_loss(ds.get_batch(range(8)), generator=torch.Generator().manual_seed(0))
    assert loss.ndim == 0 and torch.isfinite(loss)
    loss.backward()
    grads = [p.grad for p in policy.parameters()]
    assert all(g is not None for g in grads)
    assert any(float(g.abs().sum()) > 0 for g in grads)
    # same generator seed -> same loss
    with torch.no_grad():
        a = policy.compute_loss(ds.get_batch(range(8)), generator=torch.Generator().manual_seed(1))
        b = policy.compute_loss(ds.get_batch(range(8)), generator=torch.Generator().manual_seed(1))
    assert a.item() == b.item()
    with pytest.raises(ValueError, match="action"):
        policy.compute_loss({**ds.get_batch(range(2)), "action": torch.zeros(2, 4, 9)})


def test_predict_chunk_finite_orthonormal_pose9(policy, episodes):
    chunk = policy.predict_chunk(_obs(episodes[0]))
    assert chunk.shape == (8, 9) and chunk.dtype == np.float32
    assert np.all(np.isfinite(chunk))
    T = pose9_to_matrix(chunk)
    R = T[:, :3, :3]
    np.testing.assert_allclose(
        R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-5
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-5)
    # returned rotation columns are already orthonormal (Gram-Schmidt applied)
    np.testing.assert_allclose(np.linalg.norm(chunk[:, 3:6], axis=-1), 1.0, atol=1e-5)
    np.testing.assert_allclose(np.sum(chunk[:, 3:6] * chunk[:, 6:9], axis=-1), 0.0, atol=1e-5)


def test_predict_chunk_batched_and_deterministic(policy, episodes):
    obs = _batched_obs(episodes, [0, 5, 9])
    chunks = policy.predict_chunk(obs, deterministic=True)
    assert chunks.shape == (3, 8, 9)
    np.testing.assert_array_equal(chunks, policy.predict_chunk(obs, deterministic=True))
    one = policy.predict_chunk(_obs(episodes[0]), deterministic=True)
    np.testing.assert_array_equal(one, policy.predict_chunk(_obs(episodes[0]), deterministic=True))
    policy.seed(3)
    a = policy.predict_chunk(_obs(episodes[0]))
    b = policy.predict_chunk(_obs(episodes[0]))
    assert not np.array_equal(a, b)  # fresh noise per call
    policy.seed(3)
    np.testing.assert_array_equal(a, policy.predict_chunk(_obs(episodes[0])))


def test_predict_queue_executes_4_of_8(policy, episodes):
    counter = CountingPolicy(policy)
    chunk = policy.predict_chunk(_obs(episodes[0]), deterministic=True)
    counter.calls.clear()
    actions = []
    for t in range(9):
        a, state = policy.predict(_obs(episodes[0], t), deterministic=True)
        assert a.shape == (9,) and a.dtype == np.float32 and state is None
        actions.append(a)
    assert counter.calls == [1, 1, 1]  # re-predicted at steps 0, 4 and 8
    np.testing.assert_array_equal(np.stack(actions[:4]), chunk[:4])
    assert len(policy.queued_actions()) == 3
    policy.reset()
    assert len(policy.queued_actions()) == 0
    policy.predict(_obs(episodes[0]))
    assert len(counter.calls) == 4


def test_predict_batched_queues_and_episode_start(policy, episodes):
    counter = CountingPolicy(policy)
    obs = _batched_obs(episodes, [0, 1])
    a, _ = policy.predict(obs)
    assert a.shape == (2, 9)
    assert counter.calls == [2]
    policy.predict(obs)
    assert counter.calls == [2]
    # env 1 restarts: only it predicts a fresh chunk
    policy.predict(obs, episode_start=np.array([False, True]))
    assert counter.calls == [2, 1]
    assert len(policy.queued_actions(0)) == 1 and len(policy.queued_actions(1)) == 3
    with pytest.raises(ValueError, match="episode_start"):
        policy.predict(obs, episode_start=np.array([True]))


def test_chunk_hook_and_set_queue(policy, episodes):
    seen = []

    def hook(chunk, obs):
        seen.append((chunk.shape, obs["proprio"].shape))
        out = chunk.copy()
        out[..., :3] = 0.0  # e.g. a projection
        return out

    policy.chunk_hook = hook
    a, _ = policy.predict(_obs(episodes[0]))
    assert seen == [((1, 8, 9), (1, 9))]
    np.testing.assert_array_equal(a[:3], 0.0)
    projected = np.tile(np.array([1, 2, 3, 1, 0, 0, 0, 1, 0], np.float32), (2, 1))
    policy.set_queue(projected)
    np.testing.assert_array_equal(policy.predict(_obs(episodes[0]))[0], projected[0])
    np.testing.assert_array_equal(policy.predict(_obs(episodes[0]))[0], projected[1])
    policy.chunk_hook = lambda chunk, obs: chunk[0]  # wrong shape
    with pytest.raises(ValueError, match="chunk_hook"):
        policy.predict(_obs(episodes[0]))


def test_predict_rejects_bad_obs(policy, episodes):
    with pytest.raises(ValueError, match="misses keys"):
        policy.predict({"proprio": episodes[0]["proprio"][0]})
    with pytest.raises(ValueError, match="obs must hold"):
        policy.predict({"shear": np.zeros((4, 13, 17)), "proprio": np.zeros(9)})
    with pytest.raises(ValueError, match="obs must hold"):
        policy.predict({"shear": np.zeros((2, 4, 13, 18)), "proprio": np.zeros((3, 9))})
    with pytest.raises(ValueError, match="NaN"):
        policy.predict({"shear": np.full((4, 13, 18), np.nan), "proprio": np.zeros(9)})
    with pytest.raises(TypeError):
        policy.predict(np.zeros(9))


def test_save_load_round_trip(policy, episodes, tmp_path):
    path = tmp_path / "policy"
    policy.save(path)
    loaded = DiffusionPolicy.load(path)
    assert loaded.config == policy.config
    assert loaded.normalizer == policy.normalizer
    obs = _batched_obs(episodes, [0, 7])
    np.testing.assert_array_equal(
        loaded.predict_chunk(obs, deterministic=True), policy.predict_chunk(obs, deterministic=True)
    )
    meta = json.loads((path / "config.json").read_text())
    assert meta["format_version"] == FORMAT_VERSION


def test_load_rejects_other_version_and_shapes(policy, tmp_path):
    path = tmp_path / "p"
    policy.save(path)
    cfg_file = path / "config.json"
    meta = json.loads(cfg_file.read_text())

    cfg_file.write_text(json.dumps({**meta, "format_version": FORMAT_VERSION + 1}))
    with pytest.raises(ValueError, match="format version"):
        DiffusionPolicy.load(path)

    cfg_file.write_text(json.dumps({**meta, "format": "something_else"}))
    with pytest.raises(ValueError, match="format"):
        DiffusionPolicy.load(path)

    wider = json.loads(json.dumps(meta))
    wider["policy_config"]["unet"]["down_dims"] = [16, 64]
    cfg_file.write_text(json.dumps(wider))
    with pytest.raises(ValueError, match="shape mismatches"):
        DiffusionPolicy.load(path)

    deeper = json.loads(json.dumps(meta))
    deeper["policy_config"]["unet"]["down_dims"] = [16, 32, 64]
    cfg_file.write_text(json.dumps(deeper))
    with pytest.raises(ValueError, match="do not match"):
        DiffusionPolicy.load(path)

    (path / "model.safetensors").unlink()
    with pytest.raises(FileNotFoundError):
        DiffusionPolicy.load(path)


def test_normalizer_must_fit_config(episodes):
    n = PolicyNormalizer.fit(episodes)
    bad = PolicyNormalizer(n.shear, ChannelNormalizer(np.ones(3), np.zeros(3)), n.action)
    with pytest.raises(ValueError, match="proprio"):
        DiffusionPolicy(get_profile("tiny").policy, bad)
    with pytest.raises(TypeError):
        DiffusionPolicy(get_profile("tiny").policy, n.to_dict())


def test_traced_sampling_matches_eager(policy, episodes):
    import copy

    obs = _batched_obs(episodes, [0, 3, 6])
    policy.jit_inference = False
    eager = policy.predict_chunk(obs, deterministic=True)
    policy.jit_inference = True
    traced = policy.predict_chunk(obs, deterministic=True)
    np.testing.assert_allclose(traced, eager, rtol=1e-5, atol=1e-5)
    assert len(policy._traced) == 1
    # traces follow weight changes and are dropped on load/copy
    with torch.no_grad():
        policy.model.final_conv[1].bias.add_(0.5)
    policy.jit_inference = False
    eager2 = policy.predict_chunk(obs, deterministic=True)
    policy.jit_inference = True
    np.testing.assert_allclose(policy.predict_chunk(obs, deterministic=True), eager2, atol=1e-5)
    assert not np.allclose(eager2, eager)
    clone = copy.deepcopy(policy)
    assert clone._traced == {}
    np.testing.assert_allclose(clone.predict_chunk(obs, deterministic=True), eager2, atol=1e-5)
    policy.load_state_dict(clone.state_dict())
    assert policy._traced == {}
