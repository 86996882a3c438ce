"""Tests of gromp_policies.wrapper.GrOMPWrapper on the contract-following fake env."""

import doctest

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import TimeLimit

import gromp_policies.wrapper
from gromp_policies.bandit import ManifoldBandit
from gromp_policies.lie import inhand_se2_to_matrix, matrix_to_pose9, pose9_to_matrix, se3_inv
from gromp_policies.manifold import PAPER, TaskManifold
from gromp_policies.testing import FakeAssemblyEnv
from gromp_policies.wrapper import GrOMPWrapper

MAX_STEPS = 16


def paper_fit(*args, **kwargs):
    """``TaskManifold.fit`` with the paper's method (these tests check the wrapper's mechanics
    against the paper's projection)."""
    return TaskManifold.fit(*args, **{**PAPER, **kwargs})


def make_env(**kw):
    return TimeLimit(FakeAssemblyEnv(**kw), MAX_STEPS)


@pytest.fixture(scope="module")
def manifold():
    return paper_fit(expert_object_poses(make_env()), tolerance=None)


def expert_object_poses(env, seeds=range(6)):
    """The fake env's expert demonstrations: one ``(T, 4, 4)`` object-pose array per seed."""
    eps = []
    for seed in seeds:
        _, info = env.reset(seed=seed)
        poses = [info["T_so"]]
        for _ in range(MAX_STEPS):
            _, _, term, trunc, info = env.step(env.unwrapped.expert_action())
            poses.append(info["T_so"])
            if term or trunc:
                break
        eps.append(np.stack(poses))
    return eps


def rollout(env, policy, seed, n=MAX_STEPS):
    obs, info = env.reset(seed=seed)
    infos = [info]
    for _ in range(n):
        obs, _, term, trunc, info = env.step(policy(obs, info))
        infos.append(info)
        if term or trunc:
            break
    return infos


def expert(env):
    return lambda obs, info: env.unwrapped.expert_action()


def test_doctests():
    for mod in (gromp_policies.wrapper,):
        assert doctest.testmod(mod).failed == 0


def test_rejects_non_pose_action_spaces(manifold):
    env = FakeAssemblyEnv()
    env.action_space = spaces.Box(-1, 1, (7,))
    with pytest.raises(TypeError, match=r"Box\(9,\)"):
        GrOMPWrapper(env, manifold)
    env.action_space = spaces.Discrete(3)
    with pytest.raises(TypeError, match=r"Box\(9,\)"):
        GrOMPWrapper(env, manifold)
    with pytest.raises(TypeError, match="TaskManifold"):
        GrOMPWrapper(FakeAssemblyEnv(), "manifold")
    with pytest.raises(ValueError, match="not both"):
        GrOMPWrapper(FakeAssemblyEnv(), manifold, ManifoldBandit([0.0] * 7), dim=2)
    with pytest.raises(ValueError, match="dim"):
        GrOMPWrapper(FakeAssemblyEnv(), manifold, dim=9)
    with pytest.raises(TypeError, match="inhand"):
        GrOMPWrapper(FakeAssemblyEnv(), manifold, inhand="tactile")


def test_default_dim_is_prior_best(manifold):
    env = GrOMPWrapper(make_env(), manifold)
    assert env.dim == manifold.best_dim == int(np.argmin(manifold.projection_loss()))
    _, info = env.reset(seed=0)
    assert info["gromp"] == {"dim": manifold.best_dim}


def test_dim6_passes_actions_through(manifold):
    env = GrOMPWrapper(make_env(action_dtype=np.float64), manifold, dim=6)
    infos = rollout(env, expert(env), seed=1)
    assert len(infos) > 3
    for info in infos[1:]:
        g = info["gromp"]
        np.testing.assert_allclose(g["projected_action"], g["raw_action"], atol=1e-9)
        np.testing.assert_allclose(info["T_st"], pose9_to_matrix(g["raw_action"]), atol=1e-9)
        assert g["residual"] == pytest.approx(0.0, abs=1e-9)
    env32 = GrOMPWrapper(make_env(), manifold, dim=6)
    for info in rollout(env32, expert(env32), seed=1)[1:]:
        g = info["gromp"]
        assert g["projected_action"].dtype == np.float32
        np.testing.assert_allclose(g["projected_action"], g["raw_action"], atol=1e-6)


def test_dim0_puts_object_at_manifold_mean(manifold):
    env = GrOMPWrapper(make_env(action_dtype=np.float64, slip_std=0.0), manifold, dim=0)
    obs, info = env.reset(seed=2)
    T_to = info["T_to"]
    rng = np.random.default_rng(0)
    for _ in range(3):
        a = matrix_to_pose9(info["T_st"] @ inhand_se2_to_matrix(rng.normal(size=3) * 0.01))
        obs, _, _, _, info = env.step(a)
        sent = pose9_to_matrix(info["gromp"]["projected_action"])
        np.testing.assert_allclose(sent @ T_to, manifold.mean, atol=1e-9)
        np.testing.assert_allclose(info["T_so"], manifold.mean, atol=1e-9)  # no slip


def test_projection_math_matches_paper(manifold):
    env = GrOMPWrapper(make_env(action_dtype=np.float64), manifold, dim=2)
    _, info = env.reset(seed=3)
    T_to = info["T_to"]
    a = env.unwrapped.expert_action() + np.r_[0.01, -0.01, 0.0, np.zeros(6)]
    _, _, _, _, info = env.step(a)
    T_so = pose9_to_matrix(a) @ T_to
    expected = manifold.project(T_so, 2) @ se3_inv(T_to)
    np.testing.assert_allclose(
        pose9_to_matrix(info["gromp"]["projected_action"]), expected, atol=1e-12
    )
    assert info["gromp"]["residual"] == pytest.approx(float(manifold.residual(T_so, 2)))


@pytest.mark.parametrize("dim", [1, 3])
def test_out_of_workspace_command_is_clipped_then_projected(manifold, dim):
    env = GrOMPWrapper(make_env(action_dtype=np.float64, slip_std=0.0), manifold, dim=dim)
    _, info = env.reset(seed=4)
    T_to = info["T_to"]
    low, high = env.action_space.low[:3], env.action_space.high[:3]
    a = matrix_to_pose9(info["T_st"])
    a[:3] = high + np.array([0.4, 0.0, 0.3])  # far outside the workspace
    _, _, _, _, info = env.step(a)
    clipped = pose9_to_matrix(a)
    clipped[:3, 3] = high
    expected = manifold.project(clipped @ T_to, dim) @ se3_inv(T_to)
    expected[:3, 3] = np.clip(expected[:3, 3], low, high)
    sent = pose9_to_matrix(info["gromp"]["projected_action"])
    np.testing.assert_allclose(sent, expected, atol=1e-9)
    # projecting the raw command instead gives a different rotation
    raw_first = manifold.project(pose9_to_matrix(a) @ T_to, dim) @ se3_inv(T_to)
    assert not np.allclose(raw_first[:3, :3], sent[:3, :3], atol=1e-6)


def test_oracle_vs_estimator(manifold):
    oracle = GrOMPWrapper(make_env(), manifold, dim=2)
    same = GrOMPWrapper(make_env(), manifold, dim=2, inhand=lambda obs, info: info["T_to"])
    a = rollout(oracle, expert(oracle), seed=4)
    b = rollout(same, expert(same), seed=4)
    for ia, ib in zip(a[1:], b[1:]):
        np.testing.assert_array_equal(
            ia["gromp"]["projected_action"], ib["gromp"]["projected_action"]
        )

    calls = []

    def biased(obs, info):
        calls.append((obs, info))
        return info["T_to"] @ inhand_se2_to_matrix([2e-3, 0.0, 0.0])

    est = GrOMPWrapper(make_env(), manifold, dim=2, inhand=biased)
    obs0, _ = est.reset(seed=4)
    oracle.reset(seed=4)
    act = oracle.unwrapped.expert_action()
    _, _, _, _, i_est = est.step(act)
    _, _, _, _, i_orc = oracle.step(act)
    assert calls and calls[0][0] is obs0 and "T_to" in calls[0][1]
    diff = i_est["gromp"]["projected_action"] - i_orc["gromp"]["projected_action"]
    assert np.abs(diff).max() > 1e-4

    bad = GrOMPWrapper(make_env(), manifold, dim=2, inhand=lambda obs, info: np.eye(3))
    bad.reset(seed=0)
    with pytest.raises(ValueError, match="estimator"):
        bad.step(act)


def test_invalid_actions_raise_before_sending(manifold):
    env = GrOMPWrapper(make_env(), manifold, dim=2)
    env.reset(seed=0)
    before = env.unwrapped._T_st.copy()
    for a in (np.zeros(8), np.zeros((2, 9)), np.full(9, np.nan), np.r_[np.zeros(8), np.inf]):
        with pytest.raises(ValueError):
            env.step(a)
    with pytest.raises(ValueError, match="parallel|zero norm"):
        env.step(np.zeros(9))  # degenerate rotation columns
    np.testing.assert_array_equal(env.unwrapped._T_st, before)
    fresh = GrOMPWrapper(make_env(), manifold, dim=2)
    with pytest.raises(RuntimeError, match="reset"):
        fresh.step(np.zeros(9))


def test_bandit_select_and_record_over_episodes(manifold):
    q0 = 1.0 - manifold.projection_loss()
    bandit = ManifoldBandit(q0, step_size=0.5, epsilon=0.0, seed=0)
    env = GrOMPWrapper(make_env(), manifold, bandit=bandit)
    q = q0.copy()
    hold = lambda obs, info: obs["proprio"]  # noqa: E731 - never reaches the goal
    for ep, policy in enumerate([expert(env), hold, expert(env), hold, hold]):
        arm = int(np.argmax(q))
        infos = rollout(env, policy, seed=10 + ep)
        assert env.dim == arm
        assert all(i["gromp"]["dim"] == arm for i in infos)
        success = bool(infos[-1]["is_success"])
        assert success == (policy is not hold)
        q[arm] += 0.5 * (float(success) - q[arm])
        np.testing.assert_allclose(bandit.values, q)
    assert len(bandit.history) == 6
    # an episode reset before it ended is not recorded, and a warning says so
    env.reset(seed=0)
    env.step(env.unwrapped.expert_action())
    with pytest.warns(gromp_policies.wrapper.UnrecordedEpisodeWarning, match="1 step"):
        env.reset(seed=1)
    np.testing.assert_allclose(bandit.values, q)
    assert len(bandit.history) == 6


def test_an_outer_time_limit_ends_episodes_through_end_episode(manifold):
    """A TimeLimit stacked outside the wrapper truncates episodes the wrapper never sees end:
    end_episode() gives the bandit their outcome (the judge on the final state)."""
    import warnings

    q0 = 1.0 - manifold.projection_loss()
    bandit = ManifoldBandit(q0, step_size=0.5, epsilon=0.0, seed=0)
    gromp = GrOMPWrapper(FakeAssemblyEnv(), manifold, bandit=bandit)
    env = TimeLimit(gromp, 3)
    with warnings.catch_warnings():
        warnings.simplefilter("error", gromp_policies.wrapper.UnrecordedEpisodeWarning)
        for seed in range(3):
            obs, info = env.reset(seed=seed)
            done = False
            while not done:
                obs, _r, term, trunc, info = env.step(obs["proprio"])  # held still: fails
                done = term or trunc
            assert trunc and not term
            gromp.end_episode()
            gromp.end_episode()  # a second call is a no-op
    assert len(bandit.updates) == 3 and all(r == 0.0 for _, r in bandit.updates)


def test_project_chunk_equals_per_action(manifold):
    env = GrOMPWrapper(make_env(), manifold, dim=1)
    _, info = env.reset(seed=5)
    rng = np.random.default_rng(1)
    base = env.unwrapped.expert_action().astype(np.float64)
    chunk = base + rng.normal(size=(8, 9)) * 0.01
    out = env.project_chunk(chunk)
    assert out.shape == (8, 9) and out.dtype == np.float32
    for k in range(8):
        np.testing.assert_allclose(out[k], env.project_chunk(chunk[k]), atol=1e-7)
    np.testing.assert_allclose(env.project_chunk(chunk, T_to=info["T_to"]), out, atol=0)
    np.testing.assert_allclose(
        env.project_chunk(chunk, T_to=np.broadcast_to(info["T_to"], (8, 4, 4))), out, atol=1e-7
    )
    _, _, _, _, step_info = env.step(chunk[0])
    np.testing.assert_allclose(step_info["gromp"]["projected_action"], out[0], atol=1e-7)
    with pytest.raises(ValueError, match="shape"):
        env.project_chunk(np.zeros((8, 7)))


@pytest.mark.filterwarnings("ignore:.*different from the unwrapped version")
def test_check_env_passes(manifold):
    check_env(GrOMPWrapper(FakeAssemblyEnv(), manifold, dim=2), skip_render_check=True)
    bandit = ManifoldBandit.from_manifold(manifold, seed=0)
    check_env(GrOMPWrapper(FakeAssemblyEnv(), manifold, bandit=bandit), skip_render_check=True)
    check_env(FakeAssemblyEnv(), skip_render_check=True)


def test_sb3_model_drives_wrapped_env(manifold):
    torch = pytest.importorskip("torch")
    sb3 = pytest.importorskip("stable_baselines3")
    torch.set_num_threads(1)
    env = GrOMPWrapper(make_env(), manifold, dim=2)
    model = sb3.PPO(
        "MultiInputPolicy",
        env,
        n_steps=8,
        batch_size=8,
        policy_kwargs={"net_arch": [8]},
        device="cpu",
        seed=0,
    )
    obs, _ = env.reset(seed=0)
    for _ in range(4):
        action, _ = model.predict(obs, deterministic=True)
        assert action.shape == (9,)
        obs, _, term, trunc, info = env.step(action)
        assert env.observation_space.contains(obs)
        assert info["gromp"]["dim"] == 2
        if term or trunc:
            obs, _ = env.reset()


def test_plain_callable_policy(manifold):
    env = GrOMPWrapper(make_env(), manifold)

    def policy(obs, info):
        return env.unwrapped.expert_action()

    infos = rollout(env, policy, seed=6)
    assert infos[-1]["is_success"]
    assert gym.Wrapper in type(env).__mro__


def _fit_tool_frame(slip_std=2e-4):
    env = make_env(slip_std=slip_std)
    eps = []
    for seed in range(6):
        _, info = env.reset(seed=seed)
        ep = [{"T_so": info["T_so"], "T_st": info["T_st"]}]
        for _ in range(MAX_STEPS):
            _, _, term, trunc, info = env.step(env.unwrapped.expert_action())
            ep.append({"T_so": info["T_so"], "T_st": info["T_st"]})
            if term or trunc:
                break
        eps.append({k: np.stack([p[k] for p in ep]) for k in ("T_so", "T_st")})
    return eps


def test_tool_frame_projects_the_tool_pose_and_ignores_T_to():
    eps = _fit_tool_frame()
    tool = paper_fit(eps, frame="tool", tolerance=None)
    assert tool.frame == "tool"
    np.testing.assert_allclose(
        tool.mean, paper_fit([e["T_st"] for e in eps], tolerance=None).mean, atol=1e-12
    )

    def no_estimate(obs, info):
        raise AssertionError("the tool frame must not read T_to")

    env = GrOMPWrapper(
        make_env(action_dtype=np.float64), tool, dim=2, inhand=no_estimate, frame="tool"
    )
    env.reset(seed=3)
    a = env.unwrapped.expert_action() + np.r_[0.01, -0.01, 0.0, np.zeros(6)]
    _, _, _, _, info = env.step(a)
    expected = tool.project(pose9_to_matrix(a), 2)
    np.testing.assert_allclose(
        pose9_to_matrix(info["gromp"]["projected_action"]), expected, atol=1e-12
    )
    assert info["gromp"]["residual"] == pytest.approx(float(tool.residual(pose9_to_matrix(a), 2)))
    chunk = np.stack([a, a + 0.001])
    out = env.project_chunk(chunk)
    np.testing.assert_allclose(pose9_to_matrix(out), tool.project(pose9_to_matrix(chunk), 2))


def test_frame_must_match_the_manifold(manifold):
    with pytest.raises(ValueError, match="tool frame.*object frame"):
        GrOMPWrapper(FakeAssemblyEnv(), manifold, dim=1, frame="tool")
    tool = paper_fit(_fit_tool_frame(), frame="tool", tolerance=None)
    with pytest.raises(ValueError, match="object frame.*tool frame"):
        GrOMPWrapper(FakeAssemblyEnv(), tool, dim=1)
    with pytest.raises(ValueError, match="frame must be one of"):
        GrOMPWrapper(FakeAssemblyEnv(), manifold, dim=1, frame="world")


def test_object_frame_holds_the_part_under_slip_and_tool_frame_does_not():
    """The paper's argument: with dim 0 the object frame keeps the part still while it slips in
    the grasp; projecting the tool pose keeps the tool still and lets the part drift."""
    eps = _fit_tool_frame(slip_std=0.0)
    obj = paper_fit(eps, tolerance=None)
    tool = paper_fit(eps, frame="tool", tolerance=None)
    errors = {}
    for name, m in (("object", obj), ("tool", tool)):
        env = GrOMPWrapper(make_env(slip_std=2e-3, action_dtype=np.float64), m, dim=0, frame=name)
        err = []
        for seed in range(3):
            infos = rollout(env, lambda obs, info: obs["proprio"], seed=20 + seed)
            err += [np.linalg.norm(i["T_so"][:3, 3] - obj.mean[:3, 3]) for i in infos[8:]]
        errors[name] = float(np.mean(err))
    # one step of slip (~2 mm) vs the accumulated random walk
    assert errors["object"] < 0.4 * errors["tool"]


# ------------------------------------------------------------------ beyond the paper


class CountingEstimator:
    """An estimator whose in-hand pose drifts by 1 mm in tool y per call; it reports ``std``."""

    def __init__(self, std=(1e-4, 1e-4, 1e-3)):
        self.calls = 0
        self.last_std = np.array(std, dtype=float)

    def reset(self):
        self.calls = 0

    def __call__(self, obs, info):
        self.calls += 1
        T = np.array(info["T_to"], dtype=float)
        T[1, 3] += 1e-3 * self.calls
        return T


def test_inhand_every_holds_the_estimate_over_a_chunk_and_still_feeds_the_filter(manifold):
    est = CountingEstimator()
    env = GrOMPWrapper(make_env(slip_std=0.0), manifold, dim=2, inhand=est, inhand_every=4)
    obs, info = env.reset(seed=0)
    used = []
    for _ in range(9):
        obs, _, term, trunc, info = env.step(env.unwrapped.expert_action())
        used.append(env._held_T_to[1, 3] - info["T_to"][1, 3])
        if term or trunc:
            break
    assert est.calls == len(used)  # evaluated at every step
    # held for 4 steps, then re-read (the drift jumps by 4 mm at steps 4 and 8)
    d = np.round(np.array(used) * 1e3).astype(int)
    assert list(d[:4]) == [d[0]] * 4 and list(d[4:8]) == [d[0] + 4] * 4
    with pytest.raises(ValueError, match="inhand_every must be an int >= 1"):
        GrOMPWrapper(make_env(), manifold, dim=2, inhand_every=0)


def test_std_gate_leaves_unresolved_directions_alone(manifold):
    action = None
    sent = {}
    for name, std in (("sure", (1e-4, 1e-4, 1e-3)), ("blind_y", (5e-3, 1e-4, 1e-3))):
        env = GrOMPWrapper(make_env(slip_std=0.0), manifold, dim=1, inhand=CountingEstimator(std))
        env.reset(seed=1)
        if action is None:
            action = env.unwrapped.expert_action().astype(np.float64)
            action[:3] += [0.004, 0.006, -0.003]  # off the manifold
        _, _, _, _, info = env.step(action)
        sent[name] = pose9_to_matrix(info["gromp"]["projected_action"].astype(np.float64))
    T_raw = pose9_to_matrix(action)
    C_sure = se3_inv(T_raw) @ sent["sure"]
    C_blind = se3_inv(T_raw) @ sent["blind_y"]
    assert abs(C_sure[1, 3]) > 1e-4  # the projection corrects along tool y ...
    assert abs(C_blind[1, 3]) < 1e-6  # ... unless the estimator cannot see it
    np.testing.assert_allclose(C_blind[2, 3], C_sure[2, 3], atol=1e-6)  # z is still corrected
    with pytest.raises(ValueError, match="std_gate must be 3 positive numbers"):
        GrOMPWrapper(make_env(), manifold, dim=1, std_gate=(1e-3, 0.0, 1.0))


def test_std_gate_treats_an_unknown_uncertainty_as_unresolved(manifold):
    def corrections(std):
        env = GrOMPWrapper(make_env(slip_std=0.0), manifold, dim=1, inhand=CountingEstimator())
        env.inhand.last_std = std
        env.reset(seed=1)
        action = env.unwrapped.expert_action().astype(np.float64)
        action[:3] += [0.004, 0.006, -0.003]
        info = env.step(action)[4]
        sent = pose9_to_matrix(info["gromp"]["projected_action"].astype(np.float64))
        return se3_inv(pose9_to_matrix(action)) @ sent

    sure = corrections(np.array([1e-4, 1e-4, 1e-3]))
    blind = corrections(np.array([5e-3, 5e-3, 1.0]))  # every direction above the gate
    assert abs(sure[1, 3]) > 1e-4
    for std in ([np.inf] * 3, [np.nan] * 3, 1.0):  # infinite, unknown, a scalar for all three
        np.testing.assert_allclose(corrections(np.array(std))[:3, 3], blind[:3, 3], atol=1e-9)
    np.testing.assert_allclose(corrections(1e-5)[:3, 3], sure[:3, 3], atol=1e-9)
    for bad, match in (([1e-4, 1e-4], "must be \\(3,\\)"), ([-1.0, 0, 0], "negative")):
        with pytest.raises(ValueError, match=match):
            corrections(np.array(bad))


def test_an_action_wrapper_inside_that_changes_the_bounds_is_refused(manifold):
    from gymnasium.wrappers import ClipAction, RescaleAction

    with pytest.raises(ValueError, match="RescaleAction\\): put that wrapper outside"):
        GrOMPWrapper(RescaleAction(make_env(), 0.0, 1.0), manifold, dim=1)
    GrOMPWrapper(ClipAction(make_env()), manifold, dim=1)  # same bounds: fine
    outside = RescaleAction(GrOMPWrapper(make_env(), manifold, dim=1), 0.0, 1.0)
    outside.reset(seed=0)
    outside.step((outside.unwrapped.expert_action() + 1.0) / 2.0)  # [-1, 1] -> [0, 1]


def test_a_manifold_of_another_task_or_env_is_refused_naming_both():
    import gromp_envs  # noqa: F401

    eps = [np.stack([FakeAssemblyEnv.GOAL] * 8)]
    m = TaskManifold.fit(eps, tolerance=None, metadata={"task": "peg"})
    usb = gym.make("gromp_envs/USBInsertion-v1", tactile="direct")
    try:
        with pytest.raises(ValueError, match=r"made for task 'peg'.*env is task 'usb'"):
            GrOMPWrapper(usb, m, dim=1)
        est = CountingEstimator()
        est.metadata = {"task": "battery"}
        ok = TaskManifold.fit(eps, tolerance=None, metadata={"task": "usb"})
        with pytest.raises(ValueError, match=r"in-hand estimator was made for task 'battery'"):
            GrOMPWrapper(usb, ok, dim=1, inhand=est)
        m2 = TaskManifold.fit(eps, tolerance=None, metadata={"env_id": "gromp_envs/Peg-v9"})
        with pytest.raises(ValueError, match=r"made for env 'gromp_envs/Peg-v9'.*USBInsertion"):
            GrOMPWrapper(usb, m2, dim=1)
    finally:
        usb.close()


def test_a_manifold_without_metadata_far_from_the_env_warns(manifold):
    far = manifold.episodes()
    far = [e.copy() for e in far]
    for e in far:
        e[:, :3, 3] += [0.5, -0.4, 0.3]  # another workspace
    m = TaskManifold.fit(far, tolerance=None)
    env = GrOMPWrapper(make_env(), m, dim=1)
    with pytest.warns(gromp_policies.wrapper.ManifoldMismatchWarning, match="times the demo"):
        env.reset(seed=0)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        GrOMPWrapper(make_env(), manifold, dim=1).reset(seed=0)  # its own demos: no warning


def test_default_gromp_keeps_the_expert_it_was_fitted_on_successful():
    eps = expert_object_poses(make_env(slip_std=0.0))
    m = TaskManifold.fit(eps, tolerance=None)  # the default: goal-anchored tube, central 80 %
    full = TaskManifold.fit(eps, tube_quantile=0.0, tolerance=None)
    hard = paper_fit(eps, tolerance=None)
    for dim in range(7):
        for seed in (3, 11, 12):  # a demonstration's seed and two unseen ones
            env = GrOMPWrapper(make_env(slip_std=0.0), m, dim=dim)
            infos = rollout(env, expert(env), seed=seed)
            raw = np.array([i["gromp"]["raw_action"] for i in infos[1:]])
            sent = np.array([i["gromp"]["projected_action"] for i in infos[1:]], dtype=float)
            assert infos[-1]["is_success"], (dim, seed)
            assert np.abs(sent - raw)[:, :3].max() < 4e-3  # at most the demos' outer scatter
            if seed == 3 and dim in (1, 6):  # the full-range tube leaves a demonstration alone
                env = GrOMPWrapper(make_env(slip_std=0.0), full, dim=dim)
                infos = rollout(env, expert(env), seed=seed)
                raw = np.array([i["gromp"]["raw_action"] for i in infos[1:]])
                sent = np.array([i["gromp"]["projected_action"] for i in infos[1:]], dtype=float)
                np.testing.assert_allclose(sent, raw, atol=1e-6)
    # the paper's hard projection does move it at low dims
    env = GrOMPWrapper(make_env(slip_std=0.0), hard, dim=1)
    infos = rollout(env, expert(env), seed=3)
    raw = np.array([i["gromp"]["raw_action"] for i in infos[1:]])
    sent = np.array([i["gromp"]["projected_action"] for i in infos[1:]], dtype=float)
    assert np.abs(sent - raw)[:, :3].max() > 1e-4


def test_project_chunk_applies_the_gate_step_applies(manifold):
    env = GrOMPWrapper(
        make_env(slip_std=0.0), manifold, dim=1, inhand=CountingEstimator((5e-3, 1e-4, 1e-3))
    )
    env.reset(seed=1)
    action = env.unwrapped.expert_action().astype(np.float64)
    action[:3] += [0.004, 0.006, -0.003]
    chunk = env.project_chunk(np.stack([action, action]))
    _, _, _, _, info = env.step(action)
    # the estimator advanced once more in step(); the y correction is gated in both
    for sent in (chunk[0], info["gromp"]["projected_action"]):
        C = se3_inv(pose9_to_matrix(action)) @ pose9_to_matrix(np.asarray(sent, float))
        assert abs(C[1, 3]) < 1e-6
