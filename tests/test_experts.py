"""Tests for gromp_envs.experts: SE(3) helpers, factory, success and variation on real tasks."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import gromp_envs  # noqa: F401
from gromp_envs.data import attempt_seeds
from gromp_envs.experts import EXPERTS, make_expert
from gromp_envs.experts.base import pose_error, so3_exp, so3_log, step_towards
from gromp_policies.lie import pose9_to_matrix

ALL_TASKS = sorted(EXPERTS)


def _make(env_id: str, **kw):
    try:
        return gym.make(env_id, **kw)
    except (gym.error.Error, ImportError, AttributeError) as err:  # task not landed yet
        pytest.skip(f"{env_id} unavailable: {err}")


def _run(env, expert, env_seed: int, expert_seed: int, max_steps: int | None = None):
    obs, info = env.reset(seed=env_seed)
    expert.reset(seed=expert_seed)
    actions, steps = [], 0
    while True:
        action, _ = expert.predict(obs)
        actions.append(action)
        obs, _r, term, trunc, info = env.step(action)
        steps += 1
        if term or trunc or (max_steps is not None and steps >= max_steps):
            return np.asarray(actions), info


def test_so3_log_exp_round_trip():
    rng = np.random.default_rng(0)
    for w in [*rng.normal(0, 1, (20, 3)), np.zeros(3), np.array([0.0, 0.0, np.pi - 1e-6])]:
        R = so3_exp(w)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(so3_exp(so3_log(R)), R, atol=1e-8)


def test_step_towards_respects_speed_limits_and_arrives():
    A = np.eye(4)
    B = np.eye(4)
    B[:3, :3] = so3_exp([0.0, 0.3, 0.4])
    B[:3, 3] = [0.1, 0.0, 0.0]
    T = A
    for _ in range(200):
        nxt = step_towards(T, B, 0.002, 0.01)
        dp, dr = pose_error(T, nxt)
        assert dp <= 0.002 + 1e-12 and dr <= 0.01 + 1e-9
        T = nxt
    np.testing.assert_allclose(T, B, atol=1e-9)
    with pytest.raises(ValueError):
        step_towards(A, B, -1.0, 0.1)


def test_make_expert_rejects_unknown_env_and_delta_mode():
    with pytest.raises(ValueError, match="no scripted expert"):
        make_expert(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="action_mode='absolute'"):
        make_expert(_make("gromp_envs/PegInsertion-v1", action_mode="delta"))


@pytest.mark.parametrize("env_id", ALL_TASKS)
def test_expert_commands_compensate_the_grasp(env_id):
    env = _make(env_id)
    env.reset(seed=0)
    expert = make_expert(env)
    expert.reset(seed=0)
    T_so = np.eye(4)
    T_so[:3, 3] = [0.01, -0.02, 0.08]
    T_st = pose9_to_matrix(expert.command(T_so))
    np.testing.assert_allclose(T_st @ expert.inhand_pose(), T_so, atol=1e-6)


@pytest.mark.parametrize("env_id", ALL_TASKS)
def test_expert_succeeds_on_seeded_episodes(env_id):
    env = _make(env_id)
    expert = make_expert(env)
    for k in range(3):
        _, info = _run(env, expert, *attempt_seeds(0, k))
        assert info["is_success"], f"{env_id} attempt {k} failed"


@pytest.mark.parametrize("env_id", ALL_TASKS)
def test_expert_is_reproducible_and_varies_with_seed(env_id):
    env = _make(env_id)
    expert = make_expert(env)
    a1, _ = _run(env, expert, 3, 10, max_steps=12)
    a2, _ = _run(env, expert, 3, 10, max_steps=12)
    np.testing.assert_array_equal(a1, a2)
    b, _ = _run(env, expert, 3, 11, max_steps=12)  # same start, another demonstrator mood
    n = min(len(a1), len(b))
    assert np.abs(a1[:n, :3] - b[:n, :3]).max() > 5e-4
    c, _ = _run(env, expert, 4, 10, max_steps=12)  # another start
    n = min(len(a1), len(c))
    assert np.abs(a1[:n, :3] - c[:n, :3]).max() > 1e-3


def test_an_expert_reused_without_its_reset_plans_each_new_episode():
    """Used like an SB3 policy (only the env is reset), the expert re-plans at the first call
    of every episode instead of following the previous episode's plan."""
    env = _make("gromp_envs/PegInsertion-v1", tactile="direct")
    expert = make_expert(env)
    for seed in (10**6 + 1, 2**31 - 1, 5):
        obs, info = env.reset(seed=seed)
        action, _ = expert.predict(obs, deterministic=True)
        # the first command starts near the new episode's hand (within 5 mm here), not at the
        # old plan's goal at the hole (3-4 cm away when the old plan is followed)
        assert np.linalg.norm(action[:3] - obs["proprio"][:3]) < 0.01, seed
        steps, done = 1, False
        while not done:
            obs, _r, term, trunc, info = env.step(action)
            done = term or trunc
            action, _ = expert.predict(obs, deterministic=True)
            steps += 1
        assert info["is_success"] and steps > 10, seed


@pytest.mark.slow
@pytest.mark.parametrize("style", ["clean", "kinesthetic"])
@pytest.mark.parametrize("env_id", ALL_TASKS)
def test_expert_success_rate_over_100_episodes(env_id, style):
    env = _make(env_id)
    expert = make_expert(env, style=style)
    wins = sum(bool(_run(env, expert, *attempt_seeds(0, k))[1]["is_success"]) for k in range(100))
    assert wins >= 95


def test_make_expert_styles():
    env = _make("gromp_envs/PegInsertion-v1")
    assert make_expert(env).style == "clean"
    kin = make_expert(env, style="kinesthetic")
    assert kin.style == "kinesthetic" and kin.label == "peg-insertion-expert/kinesthetic"
    with pytest.raises(ValueError, match="style"):
        make_expert(env, style="sloppy")
    # the press is sized from the grasp: 1.1 x the slip load 2 mu F_grip over the stiffness
    assert kin.slip_load() == pytest.approx(2.0 * 1.0 * env.unwrapped.grip_force)
    expected = 1.1 * kin.slip_load() / env.unwrapped.gains.stiffness_trans
    assert kin.press_depth() == pytest.approx(expected)


def _pad_fixture_contact(u) -> bool:
    pads = set(u.physics.pad_geoms.tolist())
    body = u.model.geom_bodyid
    for c in u.data.contact[: u.data.ncon]:
        g0, g1 = int(c.geom[0]), int(c.geom[1])
        if (g0 in pads and body[g1] != u.physics.object_body) or (
            g1 in pads and body[g0] != u.physics.object_body
        ):
            return True
    return False


@pytest.mark.parametrize(
    "env_id",
    ["gromp_envs/PegInsertion-v1", "gromp_envs/USBInsertion-v1", "gromp_envs/BatteryCover-v1"],
)
def test_kinesthetic_demos_touch_slip_and_still_succeed(env_id):
    """The kinesthetic expert presses the part on the fixed part until the grasp shifts (>= 1 mm
    or 2 deg net change of T_to over the demo, vs. almost none for the clean expert), never
    touches the fixed part with a pad, and still succeeds."""
    env = _make(env_id, tactile="direct")
    u = env.unwrapped
    for style in ("clean", "kinesthetic"):
        expert = make_expert(env, style=style)
        for k in range(2):
            obs, info = env.reset(seed=attempt_seeds(0, k)[0])
            expert.reset(seed=attempt_seeds(0, k)[1])
            T0, tags = info["T_to"], set()
            for _ in range(256):
                action, _ = expert.predict(obs)
                tags.add(expert._plan[min(expert._i, len(expert._plan) - 1)].tag)
                obs, _, term, trunc, info = env.step(action)
                assert not _pad_fixture_contact(u)
                if term or trunc:
                    break
            assert info["is_success"], f"{style} attempt {k} failed"
            shift, turn = pose_error(T0, info["T_to"])
            if style == "kinesthetic":
                assert {"touch", "press", "push", "correct"} <= tags
                assert shift >= 1e-3 or turn >= np.radians(2.0)
            else:
                assert shift < 2e-4 and turn < np.radians(0.5)


def test_inhand_handler_moves_the_object_in_the_grasp():
    from gromp_envs.data.inhand import record_session
    from gromp_envs.experts.inhand import InhandHandler

    env = _make("gromp_envs/PegInsertion-v1", obs_tactile_rgb=True)
    handler = InhandHandler(env, steps=12)
    frames = record_session(env, handler, *attempt_seeds(0, 0))
    n = len(frames["inhand_se2"])
    assert 0 < n <= 13
    assert frames["tactile_rgb"].shape == (n, 2, 104, 144, 3)
    np.testing.assert_allclose(frames["inhand_se2"][:, :2], frames["T_to"][:, 1:3, 3], atol=1e-12)
    span = frames["inhand_se2"].max(axis=0) - frames["inhand_se2"].min(axis=0)
    assert span[0] > 5e-4 or span[1] > 5e-4 or span[2] > 0.01  # it moved in the grasp
    again = record_session(env, InhandHandler(env, steps=12), *attempt_seeds(0, 0))
    np.testing.assert_array_equal(again["inhand_se2"], frames["inhand_se2"])
    with pytest.raises(ValueError):
        InhandHandler(env, steps=0)


def test_collect_real_peg_demos_round_trip(tmp_path):
    from gromp_envs.data import collect_demos, load_episodes, object_pose_trajectories

    s = collect_demos("peg", 2, seed=0, data_dir=tmp_path, progress=False)
    assert s.episodes == 2 and s.failed_attempts == 0
    eps = load_episodes("gromp/peg-insertion/expert-v0", data_dir=tmp_path)
    for ep in eps:
        T = len(ep["action"])
        assert ep["shear"].shape == (T, 4, 13, 18) and ep["proprio"].dtype == np.float32
        np.testing.assert_allclose(ep["T_st"] @ ep["T_to"], ep["T_so"], atol=1e-9)
        np.testing.assert_allclose(pose9_to_matrix(ep["proprio"]), ep["T_st"], atol=1e-5)
    trajs = object_pose_trajectories("gromp/peg-insertion/expert-v0", data_dir=tmp_path)
    assert [len(t) for t in trajs] == [len(e["action"]) + 1 for e in eps]
    # the dataset's task travels with its trajectories into the manifold, so the wrapper
    # refuses it on another task (the README's own path)
    assert trajs.metadata == {
        "task": "peg",
        "env_id": "gromp_envs/PegInsertion-v1",
        "dataset_id": "gromp/peg-insertion/expert-v0",
    }
    from gromp_policies.manifold import TaskManifold
    from gromp_policies.wrapper import GrOMPWrapper

    manifold = TaskManifold.fit(trajs, tolerance=None)
    assert manifold.metadata["task"] == "peg"
    with pytest.raises(ValueError, match="made for task 'peg'"):
        GrOMPWrapper(gym.make("gromp_envs/NutThreading-v1", tactile="direct"), manifold, dim=2)
    assert TaskManifold.fit(trajs, tolerance=None, metadata={"task": "x"}).metadata["task"] == "x"


def _run_with_slip(env, expert, seed: int, freeze_grasp: bool, max_steps: int = 70) -> bool:
    """Episode in which the peg is shifted and turned in the grasp at step 4 (a sudden slip of
    2 mm and 7 deg: more than the expert's bounded true-pose correction and the mouth's 0.5 mm
    chamfer can absorb without using the new grasp).

    The expert normally succeeds within about 45 steps, so ``max_steps`` bounds a failing run.
    """
    import mujoco

    from gromp_policies.lie import inhand_se2_to_matrix

    u = env.unwrapped
    obs, info = env.reset(seed=seed)
    expert.reset(seed=seed)
    if freeze_grasp:  # an expert that ignores slip: keeps the handoff grasp
        T0 = u.physics.inhand_pose().copy()
        expert.inhand_pose = lambda: T0
    for t in range(max_steps):
        if t == 4:
            se2 = info["inhand_se2"] + [0.002, -0.002, np.radians(7.0)]
            u.physics.set_object_pose(u.physics.tool_pose() @ inhand_se2_to_matrix(se2))
            mujoco.mj_forward(u.model, u.data)
        obs, _r, term, trunc, info = env.step(expert.predict(obs)[0])
        if term or trunc:
            break
    return bool(info["is_success"])


def test_expert_compensates_slip_in_the_grasp():
    env = _make("gromp_envs/PegInsertion-v1", tactile="direct")
    for seed in (0, 1):
        assert _run_with_slip(env, make_expert(env), seed, freeze_grasp=False)
    assert not _run_with_slip(env, make_expert(env), 0, freeze_grasp=True)
