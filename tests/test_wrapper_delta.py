"""GrOMPWrapper around delta (twist-increment) action spaces, and Gymnasium's env checker."""

from __future__ import annotations

import copy
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import TimeLimit

import gromp_envs  # noqa: F401
from gromp_policies.lie import matrix_to_pose9, pose9_to_matrix, se3_exp, se3_inv, so3_log
from gromp_policies.manifold import PAPER, TaskManifold
from gromp_policies.testing import FakeAssemblyEnv
from gromp_policies.wrapper import GrOMPWrapper


@pytest.fixture(scope="module")
def line_manifold() -> TaskManifold:
    """A 1-D manifold: object poses on a vertical line through the fake env's goal."""
    s = np.linspace(-0.06, 0.06, 49)[:, None]
    return paper_fit(FakeAssemblyEnv.GOAL @ se3_exp(s * np.array([0, 0, 0, 0, 0, 1.0])))


def paper_fit(*args, **kwargs):
    """``TaskManifold.fit`` with the paper's method (these tests check the wrapper's mechanics
    against the paper's projection)."""
    return TaskManifold.fit(*args, **{**PAPER, **kwargs})


def fake(**kw) -> FakeAssemblyEnv:
    return FakeAssemblyEnv(action_mode="delta", **kw)


def test_delta_composition_matches_the_env(line_manifold):
    """The absolute command the wrapper composes is the one the env executes for that delta."""
    env = GrOMPWrapper(fake(slip_std=0.0), line_manifold, dim=6)
    env.reset(seed=1)
    twin = copy.deepcopy(env.env)
    a = np.array([0.3, -0.5, 0.2, 0.9, -0.4, 0.1])
    T_pred = env._compose(env.env.target_pose, a)
    twin.step(a)
    np.testing.assert_allclose(T_pred, twin.target_pose, atol=1e-12)


def test_full_dimension_passes_delta_through(line_manifold):
    """dim=6 projects nothing away: the sent delta is the policy's (float32 round-off)."""
    env = GrOMPWrapper(fake(), line_manifold, dim=6)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(5):
        a = rng.uniform(-0.9, 0.9, 6)
        _, _, _, _, info = env.step(a)
        g = info["gromp"]
        assert not g["clipped"]
        np.testing.assert_allclose(g["projected_action"], a, atol=2e-5)
        np.testing.assert_allclose(g["projected_pose"], g["raw_pose"], atol=1e-6)


def test_delta_realises_the_projected_pose(line_manifold):
    """Off-manifold deltas: the env's new command, with the T_to used, lies on the manifold."""
    env = GrOMPWrapper(fake(slip_std=0.0), line_manifold, dim=1)
    obs, info = env.reset(seed=3)
    # Start the command on the manifold, so one step's correction stays within [-1, 1].
    T_to = info["T_to"]
    env.env._T_st = FakeAssemblyEnv.GOAL @ se3_exp(np.array([0, 0, 0, 0, 0, 0.03])) @ se3_inv(T_to)
    rng = np.random.default_rng(1)
    for _ in range(6):
        T_to = env.current_T_to()
        a = rng.uniform(-0.5, 0.5, 6)
        _, _, _, _, info = env.step(a)
        g = info["gromp"]
        assert not g["clipped"]
        assert np.all(np.abs(g["projected_action"]) <= 1.0)
        T_obj = env.env.target_pose @ T_to
        assert line_manifold.residual(T_obj, 1) < 1e-5
        # the composed command was off the manifold: the projection changed something
        assert g["residual"] > 1e-3
        np.testing.assert_allclose(
            matrix_to_pose9(env.env.target_pose), g["projected_pose"], atol=1e-5
        )


def test_far_correction_is_scaled_and_moves_towards_the_projection(line_manifold):
    """A projected pose beyond one step: both parts are scaled to [-1, 1], directions kept."""
    env = GrOMPWrapper(fake(slip_std=0.0), line_manifold, dim=1)
    env.reset(seed=0)  # the fake env starts 3-5 cm above the goal, up to 5 mm off the line
    env.env._T_st[:3, 3] += [0.03, -0.02, 0.0]  # 3.6 cm off the line: several steps away
    T_c = env.env.target_pose
    _, _, _, _, info = env.step(np.zeros(6))
    g = info["gromp"]
    assert g["clipped"]
    sent = g["projected_action"].astype(np.float64)
    assert np.abs(sent).max() == pytest.approx(1.0, abs=1e-6)
    T_star = pose9_to_matrix(g["projected_pose"])
    want_v = T_star[:3, 3] - T_c[:3, 3]
    got_v = env.env.target_pose[:3, 3] - T_c[:3, 3]
    # translation goes straight towards the projected pose, by the largest step allowed
    cos = want_v @ got_v / np.linalg.norm(want_v) / np.linalg.norm(got_v)
    assert cos == pytest.approx(1.0, abs=1e-6)
    assert np.abs(got_v).max() == pytest.approx(env.env.delta_pos_scale, rel=1e-5)
    want_w = so3_log(T_star[:3, :3] @ T_c[:3, :3].T)
    got_w = so3_log(env.env.target_pose[:3, :3] @ T_c[:3, :3].T)
    if np.linalg.norm(want_w) > 1e-9:
        assert want_w @ got_w > 0
    # repeated zero-deltas converge onto the manifold
    for _ in range(12):
        T_to = env.current_T_to()
        env.step(np.zeros(6))
    assert line_manifold.residual(env.env.target_pose @ T_to, 1) < 1e-4


def test_delta_chunk_equals_sequential_steps(line_manifold):
    a = np.random.default_rng(2).uniform(-1, 1, (5, 6))
    env = GrOMPWrapper(fake(slip_std=0.0), line_manifold, dim=1)
    env.reset(seed=4)
    chunk = env.project_chunk(a)
    assert chunk.shape == (5, 6) and chunk.dtype == np.float32
    sent = []
    for a_k in a:
        sent.append(env.step(a_k)[4]["gromp"]["projected_action"])
    np.testing.assert_allclose(chunk, np.array(sent), atol=1e-6)
    with pytest.raises(ValueError, match=r"\(\.\.\., 6\)"):
        env.project_chunk(np.zeros((5, 9)))
    with pytest.raises(ValueError, match=r"\(6,\)"):
        env.step(np.zeros(9))


def test_delta_needs_the_command_and_scales():
    class NoTarget(gym.Env):
        action_space = gym.spaces.Box(-1, 1, (6,))
        observation_space = gym.spaces.Box(-1, 1, (3,))

    s = np.linspace(-0.05, 0.05, 20)[:, None]
    m = paper_fit(se3_exp(s * np.array([0, 0, 0, 0, 0, 1.0])))
    with pytest.raises(TypeError, match="target_pose"):
        GrOMPWrapper(NoTarget(), m)


def test_check_env_on_wrapped_fake_env_and_spec_recreation(line_manifold):
    for mode in ("absolute", "delta"):
        env = GrOMPWrapper(TimeLimit(FakeAssemblyEnv(action_mode=mode), 8), line_manifold, dim=2)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            check_env(env)
        assert env._saved_kwargs["dim"] == 2 and env._saved_kwargs["manifold"] is line_manifold


def test_check_env_on_wrapped_registered_env():
    """``check_env`` re-creates the wrapped env from its spec (render modes included)."""
    base = gym.make("gromp_envs/PegInsertion-v1", tactile="direct", render_mode="rgb_array")
    _, info = base.reset(seed=0)
    s = np.linspace(-0.03, 0.03, 25)[:, None]
    m = paper_fit(info["T_so"] @ se3_exp(s * np.array([0, 0, 0, 0, 0, 1.0])))
    env = GrOMPWrapper(base, m, dim=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env)
    again = env.spec.make()
    assert isinstance(again, GrOMPWrapper) and again.fixed_dim == 1 and again.manifold is m
    again.close()
    env.close()


def test_recorded_arguments_copy_the_bandit(line_manifold):
    from gromp_policies.bandit import ManifoldBandit

    bandit = ManifoldBandit.from_manifold(line_manifold, seed=0)
    env = GrOMPWrapper(TimeLimit(FakeAssemblyEnv(), 4), line_manifold, bandit=bandit)
    saved = env._saved_kwargs
    assert saved["manifold"] is line_manifold
    assert saved["bandit"].obj is not bandit and isinstance(saved["bandit"].obj, ManifoldBandit)
    # every env built from the spec learns with its own bandit, starting from the recorded one
    a, b = (GrOMPWrapper(TimeLimit(FakeAssemblyEnv(), 4), **saved) for _ in range(2))
    assert a.bandit is not b.bandit and a.bandit is not saved["bandit"].obj
    assert a.bandit.state_dict() == b.bandit.state_dict() == bandit.state_dict()


def test_a_vector_env_from_the_spec_runs_one_bandit_per_env(line_manifold):
    from gromp_policies.bandit import ManifoldBandit

    bandit = ManifoldBandit.from_manifold(line_manifold, seed=0)
    gym.register("gromp_tests/FakeAssembly-v0", entry_point=FakeAssemblyEnv, max_episode_steps=3)
    try:
        env = GrOMPWrapper(gym.make("gromp_tests/FakeAssembly-v0"), line_manifold, bandit=bandit)
        vec = gym.make_vec(env.spec, num_envs=2, vectorization_mode="sync")
        obs, _ = vec.reset(seed=0)
        for _ in range(7):  # two episode ends per env: each records into its own bandit
            obs, *_ = vec.step(vec.action_space.sample())
        bandits = [e.bandit for e in vec.envs]
        assert bandits[0] is not bandits[1]
        assert [len(b.updates) for b in bandits] == [2, 2]
        assert bandit.updates == []  # the one passed in is the template, untouched
        vec.close()
    finally:
        gym.registry.pop("gromp_tests/FakeAssembly-v0")


def test_one_bandit_shared_by_two_running_wrappers_is_refused(line_manifold):
    from gromp_policies.bandit import ManifoldBandit

    bandit = ManifoldBandit.from_manifold(line_manifold, seed=0)
    a, b = (
        GrOMPWrapper(TimeLimit(FakeAssemblyEnv(), 4), line_manifold, bandit=bandit)
        for _ in range(2)
    )
    a.reset(seed=0)
    with pytest.raises(RuntimeError, match="running an episode of another GrOMPWrapper"):
        b.reset(seed=1)
    a.end_episode(False)
    b.reset(seed=1)  # one at a time is how a bandit learns: fine
    b.close()
    a.reset(seed=2)  # b closed: its episode ended unrecorded


def _expert_object_poses(env_id: str, episodes: int) -> list[np.ndarray]:
    from gromp_envs.experts import make_expert

    env = gym.make(env_id, tactile="direct")
    expert = make_expert(env)
    trajs = []
    for seed in range(episodes):
        obs, info = env.reset(seed=seed)
        if hasattr(expert, "reset"):
            expert.reset(seed=seed)
        poses = [info["T_so"]]
        for _ in range(120):
            obs, _, terminated, truncated, info = env.step(expert.predict(obs)[0])
            poses.append(info["T_so"])
            if terminated or truncated:
                break
        trajs.append(np.array(poses))
    env.close()
    return trajs


def test_trained_sb3_delta_agent_wrapped_end_to_end():
    """A PPO agent trained in delta mode drives the env through GrOMP, unchanged (SB3 API)."""
    torch = pytest.importorskip("torch")
    sb3 = pytest.importorskip("stable_baselines3")
    torch.set_num_threads(1)
    env_id = "gromp_envs/PegInsertion-v1"
    kw = dict(tactile="direct", action_mode="delta", max_episode_steps=16)
    agent = sb3.PPO(
        "MultiInputPolicy", gym.make(env_id, **kw), n_steps=32, batch_size=32, n_epochs=1, seed=0
    )
    agent.learn(total_timesteps=32)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # three demos are a thin manifold: fine for this check
        manifold = paper_fit(_expert_object_poses(env_id, 3))
    env = GrOMPWrapper(gym.make(env_id, **kw), manifold, dim=2)
    obs, info = env.reset(seed=5)
    steps = 0
    on_manifold = 0
    while True:
        T_to = env.current_T_to()
        action, _ = agent.predict(obs, deterministic=True)
        assert action.shape == (6,)
        obs, reward, terminated, truncated, info = env.step(action)
        g = info["gromp"]
        sent = g["projected_action"]
        assert sent.shape == (6,) and np.all(np.abs(sent) <= 1.0)
        np.testing.assert_allclose(g["raw_action"], action, atol=1e-7)
        if not g["clipped"]:
            # the env's new command carries the object pose onto the 2-D manifold
            assert manifold.residual(env.unwrapped.target_pose @ T_to, 2) < 1e-4
            on_manifold += 1
        steps += 1
        if terminated or truncated:
            break
    assert steps == 16 or terminated
    print(f"{on_manifold} of {steps} steps unclipped")
    assert on_manifold >= 1
    assert isinstance(reward, float)
