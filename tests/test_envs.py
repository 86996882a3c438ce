"""Shared test suite run on every registered ``gromp_envs/*`` environment id."""

from __future__ import annotations

import gc
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest

import gromp_envs  # noqa: F401  (registers the envs)

ENV_IDS = sorted(k for k in gym.registry if k.startswith("gromp_envs/"))
INFO_KEYS = ("T_st", "T_so", "T_to", "inhand_se2", "is_success")


def _hold_action(obs: dict) -> np.ndarray:
    return obs["proprio"].astype(np.float32)


def _check_info(info: dict) -> None:
    for key in INFO_KEYS:
        assert key in info, key
    for key in ("T_st", "T_so", "T_to"):
        assert info[key].shape == (4, 4) and info[key].dtype == np.float64
        assert np.allclose(info[key][3], [0, 0, 0, 1])
    assert info["inhand_se2"].shape == (3,) and info["inhand_se2"].dtype == np.float64
    assert isinstance(info["is_success"], bool)
    assert isinstance(info["object_lost"], bool)  # in the reset's info too: the same keys
    np.testing.assert_allclose(info["T_so"], info["T_st"] @ info["T_to"], atol=1e-9)


def test_env_ids_registered():
    assert "gromp_envs/PegInsertion-v1" in ENV_IDS


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_spec(env_id):
    spec = gym.spec(env_id)
    assert spec.max_episode_steps == 256


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_check_env(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env.unwrapped, skip_render_check=False)
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_sb3_check_env(env_id):
    from stable_baselines3.common.env_checker import check_env

    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env.unwrapped, warn=False, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_contract_spaces_and_info(env_id):
    env = gym.make(env_id)
    obs, info = env.reset(seed=0)
    assert env.action_space.shape == (9,) and env.action_space.dtype == np.float32
    assert set(obs) == {"proprio", "shear"}
    assert obs["proprio"].shape == (9,) and obs["proprio"].dtype == np.float32
    assert obs["shear"].shape == (4, 13, 18) and obs["shear"].dtype == np.float32
    assert obs in env.observation_space
    _check_info(info)
    # proprio is the measured tool pose
    np.testing.assert_allclose(obs["proprio"][:3], info["T_st"][:3, 3], atol=1e-6)
    obs, reward, terminated, truncated, info = env.step(_hold_action(obs))
    assert obs in env.observation_space
    assert isinstance(reward, float)
    _check_info(info)
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_reset_and_step_infos_have_the_same_keys(env_id):
    for dense in (False, True):
        env = gym.make(env_id, tactile="direct", dense_reward=dense)
        obs, info = env.reset(seed=0)
        step_info = env.step(_hold_action(obs))[4]
        assert set(info) == set(step_info), (dense, set(info) ^ set(step_info))
        env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_handoff_grasp_holds_when_hand_holds_still(env_id):
    env = gym.make(env_id, tactile="direct")
    obs, info0 = env.reset(seed=7)
    assert env.unwrapped.physics.pads_touching_object() == 2
    action = _hold_action(obs)
    for _ in range(10):
        obs, _, terminated, truncated, info = env.step(action)
        assert not info.get("object_lost", False) and not truncated
    drift = np.abs(info["inhand_se2"] - info0["inhand_se2"])
    assert drift[0] < 1e-3 and drift[1] < 1e-3 and drift[2] < np.radians(1.0)
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_tactile_rgb_and_delta_mode(env_id):
    env = gym.make(env_id, obs_tactile_rgb=True, action_mode="delta", tactile="direct")
    assert env.action_space.shape == (6,)
    obs, _ = env.reset(seed=1)
    assert obs["tactile_rgb"].shape == (2, 104, 144, 3) and obs["tactile_rgb"].dtype == np.uint8
    obs, *_ = env.step(np.zeros(6, dtype=np.float32))
    assert obs in env.observation_space
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_seeded_determinism_100_steps(env_id):
    def rollout() -> list[np.ndarray]:
        env = gym.make(env_id)
        obs, _ = env.reset(seed=123)
        rng = np.random.default_rng(0)
        base = _hold_action(obs)
        out = [np.concatenate([obs["proprio"], obs["shear"].ravel()])]
        for _ in range(100):
            action = base.copy()
            action[:3] += rng.normal(0.0, 0.002, 3).astype(np.float32)
            obs, _, terminated, truncated, _ = env.step(action)
            out.append(np.concatenate([obs["proprio"], obs["shear"].ravel()]))
            if terminated or truncated:
                obs, _ = env.reset()
        env.close()
        return out

    a, b = rollout(), rollout()
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_pickle_roundtrip_continues_identically(env_id):
    env = gym.make(env_id).unwrapped
    obs, _ = env.reset(seed=5)
    action = _hold_action(obs)
    action[2] -= 0.003
    env.step(action)
    clone = pickle.loads(pickle.dumps(env))
    # before its next step the copy reads out (and renders) what the original does
    for name in ("xpos", "xquat", "geom_xpos", "geom_xmat", "site_xpos", "qacc_warmstart"):
        np.testing.assert_array_equal(getattr(clone.data, name), getattr(env.data, name), name)
    assert clone.data.ncon == env.data.ncon
    o1, r1, t1, tr1, i1 = env.step(action)
    o2, r2, t2, tr2, i2 = clone.step(action)
    np.testing.assert_array_equal(o1["proprio"], o2["proprio"])
    assert o2["shear"].shape == (4, 13, 18)
    try:
        pickle.dumps(env.tactile)
    except TypeError:
        pass  # the sensor's stick-slip state is re-referenced on load (documented in base.py)
    else:
        np.testing.assert_allclose(o1["shear"], o2["shear"], atol=1e-5)
    np.testing.assert_array_equal(i1["T_so"], i2["T_so"])
    assert (r1, t1, tr1) == (r2, t2, tr2)
    env.close()
    clone.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_async_vector_env(env_id):
    envs = gym.vector.AsyncVectorEnv([lambda: gym.make(env_id)] * 2)
    try:
        obs, infos = envs.reset(seed=[0, 1])
        assert obs["proprio"].shape == (2, 9)
        assert obs["shear"].shape == (2, 4, 13, 18)
        assert not np.allclose(obs["proprio"][0], obs["proprio"][1])
        obs, rewards, terminated, truncated, infos = envs.step(obs["proprio"].copy())
        assert rewards.shape == (2,)
        assert infos["T_st"].shape == (2, 4, 4)
    finally:
        envs.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize(
    "bad, match",
    [
        (np.full(9, np.nan, dtype=np.float32), "NaN or inf"),
        (np.full(9, np.inf, dtype=np.float32), "NaN or inf"),
        (np.zeros(7, dtype=np.float32), "shape"),
        (np.zeros((1, 9), dtype=np.float32), "shape"),
        (np.array([0, 0, 0.1, 0, 0, 0, 0, 0, 0], dtype=np.float32), "r1"),
    ],
)
def test_bad_action_raises_and_leaves_state(env_id, bad, match):
    env = gym.make(env_id).unwrapped
    env.reset(seed=2)
    qpos, qvel, t = env.data.qpos.copy(), env.data.qvel.copy(), env.data.time
    target = env.target_pose
    with pytest.raises(ValueError, match=match):
        env.step(bad)
    assert np.array_equal(env.data.qpos, qpos) and np.array_equal(env.data.qvel, qvel)
    assert env.data.time == t
    assert np.array_equal(env.target_pose, target)
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_physics_blowup_truncates(env_id):
    env = gym.make(env_id).unwrapped
    obs, _ = env.reset(seed=3)
    env.data.qvel[:] = 1e12  # a blown-up state: MuJoCo would silently reset it
    obs, reward, terminated, truncated, info = env.step(_hold_action(obs))
    assert truncated and not terminated
    assert "physics_error" in info and "MuJoCo" in info["physics_error"]
    obs, info = env.reset(seed=3)
    obs, reward, terminated, truncated, info = env.step(_hold_action(obs))
    assert "physics_error" not in info
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_render_rgb_array(env_id):
    env = gym.make(env_id, render_mode="rgb_array", render_width=96, render_height=64)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (64, 96, 3) and frame.dtype == np.uint8
    assert frame.std() > 1.0  # not a blank frame
    env.close()


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_memory_stable_over_10k_steps(env_id):
    import resource

    env = gym.make(env_id, render_mode="rgb_array", render_width=64, render_height=48)
    rng = np.random.default_rng(0)

    def run(n: int) -> None:
        obs, _ = env.reset(seed=int(rng.integers(1 << 31)))
        for k in range(n):
            action = _hold_action(obs)
            action[:3] += rng.normal(0.0, 0.003, 3).astype(np.float32)
            obs, _, terminated, truncated, _ = env.step(action)
            if k % 50 == 0:
                env.render()
            if terminated or truncated:
                obs, _ = env.reset()

    run(1000)
    gc.collect()
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    run(9000)
    gc.collect()
    after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    env.close()
    assert after - before < 50 * 1024, f"max RSS grew by {(after - before) / 1024:.1f} MiB"


def _spread_defaults(env_id: str) -> dict:
    env = gym.make(env_id, tactile="direct")
    u = env.unwrapped
    defaults = {k: getattr(u, k) for k in u.start_spread_keys}
    env.close()
    return defaults


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_start_spread_keywords_narrow_the_handoff(env_id):
    defaults = _spread_defaults(env_id)
    assert "inhand_range" in defaults and len(defaults) >= 4

    def reset_poses(**kwargs):
        env = gym.make(env_id, tactile="direct", **kwargs)
        poses = [env.reset(seed=seed)[1] for seed in range(6)]
        env.close()
        return np.stack([i["T_st"][:3, 3] for i in poses]), np.stack(
            [i["inhand_se2"] for i in poses]
        )

    wide_pos, wide_se2 = reset_poses()
    narrow = {k: 0.0 for k, v in defaults.items() if isinstance(v, float)}
    narrow.update({k: (v[0], v[0]) for k, v in defaults.items() if isinstance(v, tuple)})
    narrow["inhand_range"] = (0.0, 0.0, 0.0)
    tight_pos, tight_se2 = reset_poses(**narrow)
    # the in-hand pose no longer varies (settling moves it a little), the hand pose less
    assert np.ptp(tight_se2, axis=0).max() < 1e-4 < np.ptp(wide_se2, axis=0).max()
    assert np.ptp(tight_pos, axis=0).max() < np.ptp(wide_pos, axis=0).max()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_start_spread_keywords_are_validated(env_id):
    defaults = _spread_defaults(env_id)
    with pytest.raises(TypeError, match="unexpected keyword"):
        gym.make(env_id, start_spin_range=0.1)
    with pytest.raises(ValueError, match="inhand_range"):
        gym.make(env_id, inhand_range=(0.001, -0.001, 0.0))
    with pytest.raises(ValueError, match="start_yaw_range"):
        gym.make(env_id, start_yaw_range=float("nan"))
    with pytest.raises(ValueError, match="start_yaw_range"):
        gym.make(env_id, start_yaw_range=True)
    interval = next(k for k, v in defaults.items() if isinstance(v, tuple) and len(v) == 2)
    with pytest.raises(ValueError, match="low <= high"):
        gym.make(env_id, **{interval: (0.02, 0.01)})


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_physics_digest_tracks_what_rollouts_depend_on(env_id):
    def digest(**kwargs):
        env = gym.make(env_id, **kwargs)
        d = env.unwrapped.physics_digest
        env.close()
        return d

    base = digest(tactile="direct")
    assert len(base) == 16 and int(base, 16) >= 0
    assert digest(tactile="direct") == base  # deterministic across instances
    assert digest(tactile="direct", render_mode="rgb_array", render_width=64) == base
    assert digest(tactile="flow") != base
    assert digest(tactile="direct", grip_force=3.0) != base
    assert digest(tactile="direct", inhand_range=(0.0, 0.0, 0.0)) != base
    env = gym.make(env_id, tactile="direct")
    assert pickle.loads(pickle.dumps(env.unwrapped)).physics_digest == base
    env.close()


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec_honours_the_declared_autoreset_mode(mode):
    """The envs declare Gymnasium 1.x's ``NEXT_STEP`` autoreset; ``gym.make_vec`` keeps it in
    both vectorisation modes and resets a finished sub-env on its next step."""
    from gymnasium.vector import AutoresetMode

    PEG = "gromp_envs/PegInsertion-v1"
    assert gym.make(PEG).metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    envs = gym.make_vec(
        PEG, num_envs=2, vectorization_mode=mode, max_episode_steps=2, tactile="direct"
    )
    try:
        assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
        obs, _ = envs.reset(seed=0)
        hold = obs["proprio"]
        trunc = np.zeros(2, dtype=bool)
        for _ in range(2):
            obs, _r, _term, trunc, _info = envs.step(hold)
        assert trunc.all()  # the time limit ended both episodes
        obs, reward, term, trunc, _ = envs.step(hold)  # NEXT_STEP: this step is the reset
        assert not trunc.any() and not term.any() and (reward == 0).all()
    finally:
        envs.close()
