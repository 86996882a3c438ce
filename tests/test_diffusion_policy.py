"""DiffusionPolicy: loss, sampling, the step-level policy API, save/load."""

import json

import numpy as np
import pytest
import torch

from gromp_policies.diffusion.config import get_profile
from gromp_policies.diffusion.dataset import ChunkDataset
from gromp_policies.diffusion.normalizer import ChannelNormalizer, PolicyNormalizer
from gromp_policies.diffusion.policy import FORMAT_VERSION, DiffusionPolicy
from gromp_policies.lie import pose9_to_matrix
from gromp_policies.testing import make_synthetic_episodes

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

        def wrapped(obs, deterministic, *rest):
            self.calls.append(obs["proprio"].shape[0])
            return original(obs, deterministic, *rest)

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
    # a row's fixed-noise chunk does not depend on the batch it is sampled in (round-off aside)
    np.testing.assert_allclose(chunks[0], one, atol=1e-4)
    same = {k: np.stack([v, v]) for k, v in _obs(episodes[0]).items()}
    twice = policy.predict_chunk(same, deterministic=True)
    np.testing.assert_allclose(twice[0], twice[1], atol=1e-4)
    np.testing.assert_allclose(twice[0], one, atol=1e-4)
    policy.seed(3)
    a = policy.predict_chunk(_obs(episodes[0]), deterministic=False)
    b = policy.predict_chunk(_obs(episodes[0]), deterministic=False)
    assert not np.array_equal(a, b)  # fresh noise per call
    policy.seed(3)
    np.testing.assert_array_equal(a, policy.predict_chunk(_obs(episodes[0]), deterministic=False))
    # the default follows config.noise.sample_noise ("fixed" in the presets)
    assert policy.config.noise.sample_noise == "fixed"
    np.testing.assert_array_equal(policy.predict_chunk(_obs(episodes[0])), one)
    import dataclasses

    policy.config = dataclasses.replace(
        policy.config, noise=dataclasses.replace(policy.config.noise, sample_noise="fresh")
    )
    policy.seed(3)
    np.testing.assert_array_equal(policy.predict_chunk(_obs(episodes[0])), a)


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


def test_save_refuses_a_folder_that_is_not_a_policy_and_keeps_it(policy, tmp_path):
    work = tmp_path / "experiment"
    work.mkdir()
    (work / "results.csv").write_text("hours of rollouts")
    with pytest.raises(FileExistsError, match="not a Diffusion Policy folder"):
        policy.save(work)
    assert (work / "results.csv").read_text() == "hours of rollouts"
    policy.save(tmp_path / "p")
    policy.save(tmp_path / "p")  # an earlier policy is replaced
    assert DiffusionPolicy.load(tmp_path / "p").config == policy.config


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


# ------------------------------------------------------------------ observation options
def _policy_with(episodes, **policy_changes):
    import dataclasses

    cfg = dataclasses.replace(get_profile("tiny").policy, **policy_changes)
    inhand = cfg.inhand_input != "none"
    eps = [{**ep, "inhand": ep["inhand_se2"]} for ep in episodes] if inhand else episodes
    torch.manual_seed(0)
    return DiffusionPolicy(cfg, PolicyNormalizer.fit(eps, inhand=inhand)).eval()


class WindowRecorder:
    """Records the observation windows the sampler receives."""

    def __init__(self, policy):
        self.windows = []
        original = policy._sample_np

        def wrapped(obs, deterministic, *rest):
            self.windows.append({k: v.copy() for k, v in obs.items()})
            return original(obs, deterministic, *rest)

        policy._sample_np = wrapped


def test_n_obs_steps_window_holds_previous_step(episodes):
    policy = _policy_with(episodes, n_obs_steps=2)
    rec = WindowRecorder(policy)
    ep = episodes[0]
    for t in range(9):
        policy.predict(_obs(ep, t))
    assert len(rec.windows) == 3  # steps 0, 4, 8
    for w, t in zip(rec.windows, (0, 4, 8)):
        assert w["proprio"].shape == (1, 2, 9) and w["shear"].shape == (1, 2, 4, 13, 18)
        prev = max(t - 1, 0)  # at the episode start the first frame stands in
        np.testing.assert_array_equal(w["proprio"][0], ep["proprio"][[prev, t]])
        np.testing.assert_array_equal(w["shear"][0, 0], ep["shear"][prev])
    # a new episode forgets the history
    policy.predict(_obs(ep, 20), episode_start=np.array([True]))
    np.testing.assert_array_equal(rec.windows[-1]["proprio"][0], ep["proprio"][[20, 20]])
    # the stateless chunk API repeats the current frame
    chunk = policy.predict_chunk(_obs(ep, 5))
    np.testing.assert_array_equal(rec.windows[-1]["proprio"][0], ep["proprio"][[5, 5]])
    assert chunk.shape == (8, 9)


def test_oracle_inhand_input_reads_info(episodes):
    from gromp_policies.lie import inhand_se2_to_matrix

    policy = _policy_with(episodes, inhand_input="oracle")
    rec = WindowRecorder(policy)
    obs = _obs(episodes[0])
    with pytest.raises(ValueError, match="info"):
        policy.predict(obs)
    se2 = np.array([0.002, 0.011, 0.05])
    a = policy.predict_chunk(obs, deterministic=True, info={"T_to": inhand_se2_to_matrix(se2)})
    np.testing.assert_allclose(rec.windows[-1]["inhand"][0, 0], se2, atol=1e-6)
    other = {"T_to": inhand_se2_to_matrix(np.array([-0.003, 0.014, -0.08]))}
    b = policy.predict_chunk(obs, deterministic=True, info=other)
    assert not np.allclose(a, b)  # the condition reaches the chunk
    with pytest.raises(ValueError, match="only an inhand_input='ihp'"):
        policy.set_inhand(lambda o, i: np.eye(4))


class FakeEstimator:
    """Stateful stand-in for the IHP: T_to from the mean of the gel image, counts resets."""

    required_obs_keys = ("tactile_rgb",)

    def __init__(self):
        self.calls, self.resets = [], 0

    def reset(self):
        self.resets += 1

    def __call__(self, obs, info):
        from gromp_policies.lie import inhand_se2_to_matrix

        v = float(np.asarray(obs["tactile_rgb"]).mean())
        self.calls.append(v)
        return inhand_se2_to_matrix(np.array([1e-4 * v, 0.012, 0.0]))


def test_ihp_inhand_input_runs_estimator_every_step(episodes):
    policy = _policy_with(episodes, inhand_input="ihp")
    with pytest.raises(ValueError, match="estimator"):
        policy.predict({**_obs(episodes[0]), "tactile_rgb": np.zeros((2, 4, 4, 3))})
    est = FakeEstimator()
    policy.set_inhand(est)
    assert policy.required_obs_keys == ("proprio", "shear", "tactile_rgb")
    rec = WindowRecorder(policy)
    policy.reset()
    assert est.resets == 1
    for t in range(6):
        img = np.full((2, 4, 4, 3), t, dtype=np.uint8)
        policy.predict({**_obs(episodes[0], t), "tactile_rgb": img})
    assert est.calls == [0, 1, 2, 3, 4, 5]  # every frame, in order (a filter sees them all)
    np.testing.assert_allclose(rec.windows[1]["inhand"][0, 0], [4e-4, 0.012, 0.0], atol=1e-7)
    policy.predict({**_obs(episodes[0]), "tactile_rgb": img}, episode_start=np.array([True]))
    assert est.resets == 2
    batch = {k: np.stack([v, v]) for k, v in {**_obs(episodes[0]), "tactile_rgb": img}.items()}
    with pytest.raises(ValueError, match="stateful"):
        policy.predict(batch)
    with pytest.raises(TypeError):
        policy.set_inhand("ihp")


class _Spec:
    def __init__(self, id):
        self.id = id


class _Env:
    def __init__(self, env_id, tactile="direct", rgb=False):
        import gymnasium as gym

        self.spec = _Spec(env_id)
        keys = {"proprio": gym.spaces.Box(-1, 1, (9,)), "shear": gym.spaces.Box(-1, 1, (4, 13, 18))}
        if rgb:
            keys["tactile_rgb"] = gym.spaces.Box(0, 255, (2, 104, 144, 3), np.uint8)
        self.observation_space = gym.spaces.Dict(keys)
        self.tactile_mode = tactile
        self.unwrapped = self


def test_identity_saved_and_env_checked(episodes, tmp_path):
    from gromp_policies.diffusion.policy import PolicyIdentity

    ident = PolicyIdentity(
        task="peg",
        env_id="gromp_envs/PegInsertion-v1",
        dataset_id="gromp/peg-insertion/expert-direct-rgb-v0",
        tactile="direct",
        num_demos=2,
    )
    policy = _policy_with(episodes, inhand_input="ihp")
    policy.identity = ident
    policy.set_inhand(FakeEstimator())
    policy.check_env(_Env("gromp_envs/PegInsertion-v1", rgb=True))
    with pytest.raises(ValueError, match="refuses the env 'gromp_envs/USBInsertion-v1'"):
        policy.check_env(_Env("gromp_envs/USBInsertion-v1", rgb=True))
    with pytest.raises(ValueError, match="tactile='flow'"):
        policy.check_env(_Env("gromp_envs/PegInsertion-v1", tactile="flow", rgb=True))
    with pytest.raises(ValueError, match="obs_tactile_rgb=True"):
        policy.check_env(_Env("gromp_envs/PegInsertion-v1"))
    import gymnasium as gym

    delta = _Env("gromp_envs/PegInsertion-v1", rgb=True)
    delta.action_space, delta.action_mode = gym.spaces.Box(-1, 1, (6,)), "delta"
    with pytest.raises(ValueError, match=r"shape \(6,\) \(action_mode='delta'\)"):
        policy.check_env(delta)
    vector = _Env("gromp_envs/PegInsertion-v1", rgb=True)
    vector.action_space = gym.spaces.Box(-1, 1, (3, 9))  # a vector env of three
    policy.check_env(vector)
    policy.save(tmp_path / "p")
    meta = json.loads((tmp_path / "p" / "config.json").read_text())
    assert meta["obs_keys"] == ["proprio", "shear", "tactile_rgb"]
    loaded = DiffusionPolicy.load(tmp_path / "p")
    assert loaded.identity == ident and loaded.config == policy.config
    with pytest.raises(ValueError, match="set_inhand"):  # the estimator is not saved
        loaded.check_env(_Env("gromp_envs/PegInsertion-v1", rgb=True))
    est = FakeEstimator()
    assert DiffusionPolicy.load(tmp_path / "p", inhand=est).inhand is est


@pytest.mark.parametrize(
    "name, what",
    [
        ("config.json", "corrupt DiffusionPolicy config"),
        ("normalizer.json", "corrupt policy normaliser"),
        ("model.safetensors", "corrupt DiffusionPolicy weights"),
    ],
)
@pytest.mark.parametrize("damage", ["cut", "garbage", "empty"])
def test_a_damaged_file_is_named_in_a_value_error(policy, tmp_path, name, what, damage):
    path = tmp_path / "p"
    policy.save(path)
    target = path / name
    good = target.read_bytes()
    bad = {"cut": good[: len(good) // 2], "garbage": b"\xa8\xff" + good[2:40], "empty": b""}
    target.write_bytes(bad[damage])
    with pytest.raises(ValueError, match=rf"{name}: {what} \("):
        DiffusionPolicy.load(path)
    target.write_bytes(good)
    DiffusionPolicy.load(path)  # nothing else was touched


def test_a_config_of_the_wrong_shape_is_named(policy, tmp_path):
    path = tmp_path / "p"
    policy.save(path)
    (path / "config.json").write_text("[1, 2]")
    with pytest.raises(ValueError, match=r"config.json is not a DiffusionPolicy config"):
        DiffusionPolicy.load(path)
    policy.save(path)
    (path / "normalizer.json").write_text('{"proprio": 3}')
    with pytest.raises(ValueError, match=r"normalizer.json: not a policy normaliser"):
        DiffusionPolicy.load(path)


def test_loads_format_version_1(policy, episodes, tmp_path):
    path = tmp_path / "v1"
    policy.save(path)
    meta = json.loads((path / "config.json").read_text())
    for key in ("n_obs_steps", "inhand_input"):
        meta["policy_config"].pop(key)
    meta["policy_config"]["encoder"].pop("kind")
    meta = {k: v for k, v in meta.items() if k not in ("identity", "obs_keys")}
    (path / "config.json").write_text(json.dumps({**meta, "format_version": 1}))
    loaded = DiffusionPolicy.load(path)
    assert loaded.config == policy.config and loaded.identity.env_id is None
    obs = _obs(episodes[0])
    np.testing.assert_array_equal(
        loaded.predict_chunk(obs, deterministic=True), policy.predict_chunk(obs, deterministic=True)
    )


# ------------------------------------------------------------------ object-frame poses
def test_frame_change_matches_scipy_and_round_trips():
    from scipy.spatial.transform import Rotation

    from gromp_policies.diffusion.inhand_input import object_to_tool, tool_to_object
    from gromp_policies.lie import matrix_to_pose9

    rng = np.random.default_rng(3)
    R = Rotation.random(5, random_state=4)
    p = rng.normal(0, 0.2, (5, 3))
    T = np.tile(np.eye(4), (5, 1, 1))
    T[:, :3, :3], T[:, :3, 3] = R.as_matrix(), p
    tool = matrix_to_pose9(T)
    se2 = np.column_stack(
        [rng.normal(0, 0.004, 5), rng.normal(0.012, 0.004, 5), rng.normal(0, 0.3, 5)]
    )
    obj = tool_to_object(tool, se2)
    # independent reference: compose with scipy; T_to = (rotation theta about x, (0, y, z))
    R_to = Rotation.from_rotvec(np.column_stack([se2[:, 2], np.zeros(5), np.zeros(5)]))
    t_to = np.column_stack([np.zeros(5), se2[:, 0], se2[:, 1]])
    ref_R = (R * R_to).as_matrix()
    ref_p = p + R.apply(t_to)
    np.testing.assert_allclose(obj[:, :3], ref_p, atol=1e-12)
    np.testing.assert_allclose(obj[:, 3:6], ref_R[:, :, 0], atol=1e-12)
    np.testing.assert_allclose(obj[:, 6:9], ref_R[:, :, 1], atol=1e-12)
    np.testing.assert_allclose(object_to_tool(obj, se2), tool, atol=1e-12)


def test_object_frame_needs_an_inhand_input():
    import dataclasses

    base = get_profile("tiny").policy
    with pytest.raises(ValueError, match="action_frame='object' needs an in-hand pose input"):
        dataclasses.replace(base, action_frame="object")
    with pytest.raises(ValueError, match="action_frame must be one of"):
        dataclasses.replace(base, inhand_input="oracle", action_frame="world")


def test_object_frame_policy_observes_object_and_returns_tool_commands(episodes):
    """The network gets the object pose as proprio and its chunk (object poses) comes back as
    tool commands through the in-hand pose of the decision step."""
    from gromp_policies.diffusion.inhand_input import (
        object_to_tool,
        to_object_frame,
        tool_to_object,
    )
    from gromp_policies.lie import inhand_se2_to_matrix

    eps = to_object_frame([{**ep, "inhand": ep["inhand_se2"]} for ep in episodes])
    import dataclasses

    cfg = dataclasses.replace(
        get_profile("tiny").policy, inhand_input="oracle", action_frame="object"
    )
    torch.manual_seed(0)
    policy = DiffusionPolicy(cfg, PolicyNormalizer.fit(eps, inhand=True)).eval()
    seen = {}
    fixed = torch.tensor(np.asarray(eps[0]["action"][:8]), dtype=torch.float32)[None]

    def sample(batch, generator=None, noise=None):
        seen["proprio"] = policy.normalizer.proprio.unnormalize(batch["proprio"]).numpy()
        return fixed.clone()

    policy.sample_normalized = sample
    obs = _obs(episodes[0], 3)
    for se2 in (np.array([0.003, 0.012, 0.1]), np.array([-0.004, 0.015, -0.2])):
        chunk = policy.predict_chunk(obs, info={"T_to": inhand_se2_to_matrix(se2)})
        expect_obj = tool_to_object(obs["proprio"], se2)
        np.testing.assert_allclose(seen["proprio"].reshape(-1, 9)[0], expect_obj, atol=1e-5)
        np.testing.assert_allclose(chunk, object_to_tool(fixed[0].numpy(), se2), atol=1e-5)
        # the commanded tool pose puts the object where the network asked, for either grasp
        np.testing.assert_allclose(tool_to_object(chunk, se2), fixed[0].numpy(), atol=1e-5)
    # training episodes: each step mapped with its own in-hand pose, tool arrays kept
    ep0 = eps[0]
    np.testing.assert_allclose(
        ep0["action"], tool_to_object(ep0["action_tool"], ep0["inhand"]), atol=1e-6
    )
    with pytest.raises(ValueError, match="in-hand input 'inhand'"):
        to_object_frame(episodes)


# ------------------------------------------------------------------ step-level sampling
def _with_noise(policy, mode, **changes):
    import dataclasses

    noise = dataclasses.replace(policy.config.noise, sample_noise=mode)
    policy.config = dataclasses.replace(policy.config, noise=noise, **changes)
    return policy


@pytest.mark.parametrize("mode, rho", [("fixed", 1.0), ("fresh", 0.0), ("correlated", 0.9)])
def test_chunk_noise_modes_have_their_correlation(policy, episodes, mode, rho):
    """Initial noise of consecutive chunks of one env: identical (fixed), independent (fresh),
    first-order autoregressive with unit variance (correlated); a new episode starts afresh."""
    _with_noise(policy, mode)
    drawn = []
    original = policy.sample_normalized

    def record(batch, generator=None, noise=None):
        if noise is None:  # fixed / fresh: draw as the policy would (fixed: one per row)
            one = generator[0] if isinstance(generator, list) else generator
            noise = torch.randn((1, 8, 9), generator=one)
        drawn.append(noise.reshape(-1).clone())
        return original(batch, generator, noise)

    policy.sample_normalized = record
    policy.seed(5)
    policy.reset()
    obs = _obs(episodes[0], 2)
    for _ in range(4 * 150):
        policy.predict(obs)
    x = torch.stack(drawn).numpy()
    assert len(x) == 150
    corr = np.corrcoef(x[:-1].ravel(), x[1:].ravel())[0, 1]
    assert abs(corr - rho) < 0.05, corr
    assert abs(x.std() - 1.0) < 0.05
    if mode == "correlated":  # an episode start forgets the previous noise
        before = x[-1]
        policy.predict(obs, episode_start=np.array([True]))
        after = drawn[-1].numpy()
        assert abs(np.corrcoef(before, after)[0, 1]) < 0.3


def test_blend_steps_cross_fade_from_the_last_chunk(policy, episodes):
    """The first executed poses of a new chunk move linearly from the last chunk's tail to the
    new chunk; without blending the new chunk is executed as sampled."""
    base = np.asarray(episodes[0]["action"][:8], dtype=np.float32)
    first, second = base.copy(), base.copy()
    second[:, :3] += 0.01  # the second chunk is 10 mm away
    chunks = [first, second, second]

    def sampler(obs, deterministic, *rest):
        return chunks.pop(0)[None].copy()

    for blend, expect in ((0, [0.0] * 4), (4, [0.8, 0.6, 0.4, 0.2])):
        chunks[:] = [first, second, second]
        _with_noise(policy, "fresh", blend_steps=blend)
        policy._sample_np = sampler
        policy.reset()
        out = [policy.predict(_obs(episodes[0], t))[0] for t in range(8)]
        np.testing.assert_allclose(np.stack(out[:4]), first[:4], atol=1e-6)
        # executed step k of the second chunk: (1 - w) * first[4 + k] + w * second[k]
        for k, old_weight in enumerate(expect):
            want = old_weight * first[4 + k, :3] + (1 - old_weight) * second[k, :3]
            np.testing.assert_allclose(out[4 + k][:3], want, atol=1e-6)
    with pytest.raises(ValueError, match="blend_steps must be an int in 0..horizon"):
        _with_noise(policy, "fresh", blend_steps=5)
