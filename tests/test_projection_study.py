"""Tests of benchmarks.projection_study: error models, spreads, statistics, the goal-displacement
criterion on real demonstrations, and a resumable end-to-end run."""

import dataclasses
import json
import math

import gymnasium as gym
import numpy as np
import pytest

import gromp_envs  # noqa: F401
from benchmarks import projection_study as ps
from gromp_policies.lie import se3_inv, so3_log
from gromp_policies.manifold import TaskManifold


def test_format_rate_shows_the_wilson_interval():
    assert ps.format_rate(5, 10) == "5/10 [0.24, 0.76]"
    assert ps.format_rate(0, 0) == "0/0 [0.00, 1.00]"


def test_error_model_parsing():
    assert ps.ErrorModel.parse("lateral:1mm") == ps.ErrorModel("lateral", 1e-3)
    tilt = ps.ErrorModel.parse("tilt:2deg")
    assert tilt.magnitude == pytest.approx(math.radians(2)) and tilt.name == "tilt 2 deg"
    assert ps.ErrorModel.parse("none").name == "none"
    with pytest.raises(ValueError, match="unit"):
        ps.ErrorModel.parse("jitter:1")
    with pytest.raises(ValueError, match="unknown error kind"):
        ps.ErrorModel("wobble", 1.0)


def _perturbations(error, steps=40, seed=3):
    env = gym.make("gromp_envs/PegInsertion-v1", tactile="direct")
    noisy = ps.NoisyExpert(env, error)
    noisy.reset(0, seed)
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.2, 0.3]
    return [noisy.perturb(T) for _ in range(steps)], T


def test_error_models_have_the_stated_statistics():
    lat, T = _perturbations(ps.ErrorModel("lateral", 1e-3))
    d = np.array([P[:3, 3] - T[:3, 3] for P in lat])
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1e-3)  # magnitude exact
    np.testing.assert_allclose(d[:, 2], 0.0)  # horizontal
    for c in range(0, 40, ps.CHUNK):  # constant within a chunk, redrawn between chunks
        np.testing.assert_allclose(d[c : c + ps.CHUNK], np.broadcast_to(d[c], (ps.CHUNK, 3)))
    assert np.linalg.norm(d[0] - d[ps.CHUNK]) > 1e-5
    tilt, _ = _perturbations(ps.ErrorModel("tilt", math.radians(2)))
    for P in tilt:
        w = so3_log(P[:3, :3])
        assert np.linalg.norm(w) == pytest.approx(math.radians(2)) and abs(w[2]) < 1e-12
        np.testing.assert_allclose(P[:3, 3], T[:3, 3])  # about the part's own origin
    jit, _ = _perturbations(ps.ErrorModel("jitter", 1e-3), steps=2000)
    d = np.array([P[:3, 3] - T[:3, 3] for P in jit])
    assert d.std(axis=0) == pytest.approx([1e-3] * 3, rel=0.1)
    none, _ = _perturbations(ps.ErrorModel("none"))
    assert all(np.array_equal(P, T) for P in none)
    # dp: chunk offsets correlated from chunk to chunk
    dp, _ = _perturbations(ps.ErrorModel("dp", 1e-3), steps=4 * 800)
    off = np.array([P[:2, 3] - T[:2, 3] for P in dp[:: ps.CHUNK]])
    r = np.corrcoef(off[:-1, 0], off[1:, 0])[0, 1]
    assert r == pytest.approx(ps.DP_CORRELATION, abs=0.1)
    # same error seed, same draws
    again, _ = _perturbations(ps.ErrorModel("dp", 1e-3), steps=4 * 800)
    assert all(np.array_equal(a, b) for a, b in zip(dp, again, strict=True))


def test_noisy_expert_applies_the_error_to_the_object_pose():
    env = gym.make("gromp_envs/PegInsertion-v1", tactile="direct")
    clean = ps.NoisyExpert(env, ps.ErrorModel("none"))
    lateral = ps.NoisyExpert(env, ps.ErrorModel("lateral", 2e-3))
    obs, _ = env.reset(seed=0)
    clean.reset(1, 2)
    lateral.reset(1, 2)
    from gromp_policies.lie import pose9_to_matrix

    a0 = pose9_to_matrix(clean.predict(obs).astype(np.float64))
    a1 = pose9_to_matrix(lateral.predict(obs).astype(np.float64))
    T_to = env.unwrapped.physics.inhand_pose()
    d = (a1 @ T_to)[:3, 3] - (a0 @ T_to)[:3, 3]
    assert np.linalg.norm(d) == pytest.approx(2e-3, rel=1e-4) and abs(d[2]) < 1e-6
    np.testing.assert_allclose((se3_inv(a0) @ a1)[:3, :3], np.eye(3), atol=1e-6)


def test_handoff_spread_is_narrower():
    kw = ps.spread_kwargs("peg", "handoff")
    assert "inhand_range" not in kw and set(kw) >= {"start_xy_range", "start_yaw_range"}
    assert kw["start_height_range"] == pytest.approx((0.01, 0.015))
    assert ps.spread_kwargs("peg", "default") == {}
    spreads = {}
    for name, kwargs in (("default", {}), ("handoff", kw)):
        env = gym.make("gromp_envs/PegInsertion-v1", tactile="direct", **kwargs)
        xy = [env.reset(seed=s)[1]["T_so"][:2, 3] for s in range(12)]
        spreads[name] = float(np.std(xy, axis=0).max())
    assert spreads["handoff"] < 0.5 * spreads["default"]
    for task in ps.TASK_IDS:  # every task accepts its handoff keywords
        gym.make(ps.TASK_IDS[task], tactile="direct", **ps.spread_kwargs(task, "handoff")).close()


@pytest.fixture(scope="module")
def peg_demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    return ps.collect_demos("peg", "default", 10, 0, "direct", out, log=lambda *_: None), out


def test_demos_are_cached_and_match_the_collection_seeds(peg_demos):
    demos, out = peg_demos
    assert len(demos) == 10 and all(d["T_so"].shape[1:] == (4, 4) for d in demos)
    again = ps.collect_demos("peg", "default", 4, 0, "direct", out, log=print)
    for a, b in zip(demos, again):
        np.testing.assert_array_equal(a["T_so"], b["T_so"])


def test_phase_variant_never_pushes_assembled_pegs_away(peg_demos):
    """The study's acceptance measure on the real peg task (10 demonstrations): the paper's
    variant pushes the assembled poses away from their mean by well over 0.05 mm at some dim
    >= 1, the phase variant by at most 0.05 mm at every dim >= 1."""
    demos, _ = peg_demos
    push = {}
    for v in ("paper", "phase", "goal"):
        m = TaskManifold.fit(demos, tolerance=None, **ps.manifold_options(v))
        push[v] = ps.goal_displacement(m, demos)["push_max"]
    assert max(push["paper"][1:]) > 0.2e-3  # the paper's method exactly
    assert max(push["phase"][1:]) <= ps.PUSH_BOUND
    # the default (goal-anchored tube) leaves the demonstrations' assembled poses where they are
    assert max(abs(p) for p in push["goal"]) < 1e-9


def test_study_runs_resumes_and_refuses_other_settings(tmp_path):
    block = ps.Block(
        "main", "default", ("phase",), ("object",), (2,), (1,), (ps.ErrorModel("none"),)
    )
    config = ps.StudyConfig(
        tasks=("peg",),
        blocks=(block,),
        seeds=1,
        horizon=50,
        bandit=ps.BanditSpec(trials=2, demos=2, variants=("phase",), error=ps.ErrorModel("none")),
        displacement_demos=(2,),
    )
    summary = ps.run_study(config, tmp_path, log=lambda *_: None)
    rows = (tmp_path / "rollouts.jsonl").read_text().splitlines()
    assert len(rows) >= 2  # no projection + phase dim 1 (+ the bandit's other arms)
    assert set(summary["success"]) == {
        "peg|default|none|none|object|0|-1",
        "peg|default|none|phase|object|2|1",
    }
    assert (tmp_path / "tables.md").read_text().startswith("## Projection study")
    for name in ("success_vs_dim.png", "goal_displacement.png", "bandit_q.png"):
        assert (tmp_path / name).stat().st_size > 1000
    assert len(summary["bandit"][0]["history"]) == 3
    # a rerun does no new rollouts
    ps.run_study(config, tmp_path, log=lambda *_: None)
    assert (tmp_path / "rollouts.jsonl").read_text().splitlines() == rows
    # other settings are refused
    with pytest.raises(ValueError, match="horizon: 50 -> 60"):
        ps.run_study(dataclasses.replace(config, horizon=60), tmp_path, log=lambda *_: None)
    ident = json.loads((tmp_path / "identity.json").read_text())
    ident["physics"]["peg/expert"] = "0" * 16
    (tmp_path / "identity.json").write_text(json.dumps(ident))
    with pytest.raises(ValueError, match="simulator changed"):
        ps.run_study(config, tmp_path, log=lambda *_: None)


def test_profiles_are_valid():
    for name, config in ps.PROFILES.items():
        assert config.tactile == "direct", name
        jobs = ps.block_jobs(config)
        assert len({j.key() for j in jobs}) == len(jobs)
    with pytest.raises(ValueError, match="unknown variant"):
        ps.StudyConfig(
            tasks=("peg",),
            blocks=(ps.Block("b", "default", ("nope",), ("object",), (1,), (1,), ()),),
            seeds=1,
        )


def test_mcnemar_exact_reference_values():
    # 6 discordant pairs all one way: p = 2 / 2^6
    a = [True] * 6 + [False] * 4
    b = [False] * 6 + [False] * 4
    assert ps.mcnemar_exact(a, b) == pytest.approx(2 / 64)
    assert ps.mcnemar_exact(a, a) == 1.0
    # 3 vs 1 discordant: p = 2 * (1 + 4) / 16
    x = [True, True, True, False, True]
    y = [False, False, False, True, True]
    assert ps.mcnemar_exact(x, y) == pytest.approx(10 / 16)


def test_conditions_name_spread_and_style():
    assert ps.condition_name("default") == "default"
    assert ps.condition_name("handoff", "kinesthetic") == "handoff+kinesthetic"
    assert ps.split_condition("handoff+kinesthetic") == ("handoff", "kinesthetic")
    assert ps.split_condition("default") == ("default", "clean")
    assert ps.spread_kwargs("peg", "handoff+kinesthetic") == ps.spread_kwargs("peg", "handoff")
    with pytest.raises(ValueError, match="style"):
        ps.StudyConfig(
            tasks=("peg",),
            blocks=(ps.Block("b", "default", ("paper",), ("object",), (1,), (1,), (), "lazy"),),
            seeds=1,
        )


def test_kinesthetic_demos_are_their_own_condition(tmp_path):
    import inspect

    from gromp_envs.experts import make_expert

    if "style" not in inspect.signature(make_expert).parameters:
        pytest.skip("make_expert has no expert styles on this branch yet")
    demos = ps.collect_demos("peg", "default+kinesthetic", 2, 0, "direct", tmp_path)
    clean = ps.collect_demos("peg", "default", 2, 0, "direct", tmp_path)
    assert (tmp_path / "demos" / "peg_default+kinesthetic.npz").exists()
    assert not np.array_equal(demos[0]["T_so"][-1], clean[0]["T_so"][-1])
