"""Figures of the Diffusion Policy quality benchmark: metrics, Wilson interval, offline and
closed-loop evaluation on tiny policies."""

import math

import numpy as np
import pytest
import torch

from benchmarks import dp_quality
from gromp_policies.diffusion import (
    DiffusionPolicy,
    PolicyNormalizer,
    chunk_errors,
    command_jitter,
    get_profile,
    sample_spread,
    step_lengths,
)
from gromp_policies.lie import matrix_to_pose9, rot_xyz
from gromp_policies.testing import make_synthetic_episodes

torch.set_num_threads(1)


def _pose9(pos, R=None):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = np.eye(3) if R is None else R, pos
    return matrix_to_pose9(T)


def test_rate_interval_matches_the_formula():
    from benchmarks.stats import rate_interval

    lo, hi = rate_interval(10, 20)
    assert (round(lo, 4), round(hi, 4)) == (0.2993, 0.7007)
    lo, hi = rate_interval(0, 20)
    assert lo == 0.0 and round(hi, 4) == 0.1611
    lo, hi = rate_interval(20, 20)
    assert round(lo, 4) == 0.8389 and hi == 1.0
    assert rate_interval(0, 0) == (0.0, 1.0)


def test_chunk_errors_against_known_offsets():
    base = np.stack([_pose9([0.1 * i, 0.0, 0.2]) for i in range(8)])
    shifted = base.copy()
    shifted[:, 1] += 0.001  # 1 mm in y
    R = rot_xyz(np.array([0.0, 0.0, math.radians(2.0)]))
    turned = np.stack([_pose9([0.1 * i, 0.0, 0.2], R) for i in range(8)])
    pos, rot = chunk_errors(np.stack([shifted, turned]), np.stack([base, base]))
    np.testing.assert_allclose(pos, [1.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(rot, [0.0, 2.0], atol=1e-6)
    with pytest.raises(ValueError):
        chunk_errors(base, base)


def test_command_jitter_zero_on_lines_and_known_on_zigzag():
    t = np.arange(10)[:, None]
    line = 0.003 * t * np.array([[1.0, 0.5, -0.2]])  # fast but constant velocity
    np.testing.assert_allclose(command_jitter(line), 0.0, atol=1e-9)
    zig = np.zeros((10, 3))
    zig[1::2, 0] = 0.002  # +-2 mm alternation: each point 2 mm off its neighbours' midpoint
    np.testing.assert_allclose(command_jitter(zig), 2.0, atol=1e-9)
    np.testing.assert_allclose(step_lengths(zig), 2.0, atol=1e-9)
    assert command_jitter(line[:2]).shape == (0,)
    rng = np.random.default_rng(0)
    noise = rng.normal(0.0, 1e-3, size=(20000, 3))  # sigma 1 mm per axis
    rms = np.sqrt(np.mean(command_jitter(noise) ** 2))
    assert abs(rms - math.sqrt(4.5)) < 0.05  # 2.1 sigma, as documented


def test_sample_spread():
    rng = np.random.default_rng(1)
    base = np.tile(_pose9([0.0, 0.0, 0.2]), (3, 8, 1))
    samples = np.repeat(base[None], 400, axis=0)
    samples[..., 2] += rng.normal(0.0, 1e-3, size=samples.shape[:-1])  # 1 mm in z only
    pos, xy = sample_spread(samples)
    assert abs(pos - 1.0) < 0.05 and xy == 0.0


@pytest.fixture(scope="module")
def oracle_policy():
    episodes = make_synthetic_episodes(3, length=24, seed=0)
    import dataclasses

    cfg = dataclasses.replace(get_profile("tiny").policy, inhand_input="oracle", n_obs_steps=2)
    eps = [{**ep, "inhand": ep["inhand_se2"]} for ep in episodes]
    torch.manual_seed(0)
    return DiffusionPolicy(cfg, PolicyNormalizer.fit(eps, inhand=True)).eval(), episodes


def test_offline_figures(oracle_policy):
    policy, episodes = oracle_policy
    r = dp_quality.offline_figures(policy, episodes, None, seed=0, spread_samples=3)
    assert r["offline_pairs"] == 3 * 6  # decision points 0, 4, ..., 20 of 24 steps
    for key in ("offline_mm", "offline_deg", "repeat_mm", "spread_mm", "expert_jitter_mm"):
        assert np.isfinite(r[key]) and r[key] >= 0
    assert r["repeat_deg"] > 0  # the synthetic tool turns
    again = dp_quality.offline_figures(policy, episodes, None, seed=0, spread_samples=3)
    assert again == r  # fixed noise: reproducible


def test_rollout_is_judged_by_check_success_and_records_commands(oracle_policy):
    policy, _ = oracle_policy

    class Env:
        """Kinematic stand-in: success is whatever check_success says at the end."""

        def __init__(self, judge):
            self.judge, self.steps = judge, 0
            self.unwrapped = self

        def reset(self, seed=None):
            from gromp_policies.lie import inhand_se2_to_matrix

            self.steps = 0
            ep = make_synthetic_episodes(1, length=24, seed=seed)[0]
            self.obs = {"shear": ep["shear"][0], "proprio": ep["proprio"][0]}
            self.info = {"T_to": inhand_se2_to_matrix(np.array([0.0, 0.01, 0.0]))}
            return self.obs, self.info

        def step(self, action):
            self.steps += 1
            return self.obs, 0.0, False, self.steps >= 6, {**self.info, "is_success": True}

        def check_success(self):
            return self.judge

    r = dp_quality.rollout(policy, Env(judge=False), seed=3, max_steps=100)
    assert r["steps"] == 6 and r["commands"].shape == (6, 3)
    assert r["success"] is False  # info["is_success"] does not count, only the judge
    assert dp_quality.rollout(policy, Env(judge=True), seed=3, max_steps=4)["steps"] == 4
    a = dp_quality.rollout(policy, Env(judge=True), seed=3, max_steps=100)
    np.testing.assert_array_equal(a["commands"], r["commands"])  # seeded sampling


def test_format_result_labels_the_oracle():
    r = {
        "task": "peg",
        "demos": 20,
        "inhand": "oracle",
        "n_obs_steps": 1,
        "encoder": "cnn",
        "tactile": "direct",
        "jitter_mm": 0.5,
        "jitter_p95_mm": 0.9,
        "jitter_max_mm": 1.5,
        "step_mm": 1.0,
        "successes": 10,
        "trials": 20,
        "success": 0.5,
        "wilson_low": 0.3,
        "wilson_high": 0.7,
        "seeds": list(range(500, 520)),
        "object_lost": 0,
        "judge_version": 2,
        "train_seconds": None,
    }
    text = dp_quality.format_result(r)
    assert "ORACLE" in text and "10/20" in text and "500-519" in text
    r.update(offline_mm=3.0, offline_deg=0.5, repeat_mm=4.0, repeat_deg=0.6, spread_mm=1.0)
    r["train_cpu_seconds"] = 250.0
    table = dp_quality.markdown_table([r, {**r, "inhand": "ihp", "train_cpu_seconds": None}])
    lines = table.splitlines()
    assert len(lines) == 4 and lines[0].count("|") == lines[2].count("|")
    assert "oracle T_to (upper bound)" in lines[2] and "10/20 [0.30, 0.70]" in lines[2]
    assert "| 250 |" in lines[2] and "| - |" in lines[3]
    assert lines[2].endswith("| (reference) |") and lines[3].endswith("| - |")
    # the last column pairs each row with the first on the same seeds (exact McNemar)
    wins = [True] * 10 + [False] * 10
    a = {**r, "per_seed_success": wins, "train_steps": 4000, "train_batch_size": 128}
    better = {
        **a,
        "per_seed_success": [True] * 16 + [False] * 4,
        "train_batch_size": 64,
        "train_seed": 1,
    }
    other = {**a, "seeds": list(range(600, 620))}
    rows = dp_quality.markdown_table([a, better, other]).splitlines()
    assert "| 4000 x 128 |" in rows[2] and "| 4000 x 64, seed 1 |" in rows[3]
    assert rows[3].endswith("| +0.30 [+0.07, +0.49], p = 0.031 (6:0) |")
    assert rows[4].endswith("| other seeds |")


def test_a_second_run_reuses_its_training_and_other_settings_train_anew(tmp_path, capsys):
    """``dp_quality`` twice with the same settings trains once: the second run loads the
    selected policy from the checkpoint and repeats every closed-loop outcome; another
    ``--steps`` trains into a folder of its own."""
    from benchmarks import dp_quality

    base = ["--task", "peg", "--demos", "2", "--heldout", "0", "--seeds", "2", "--inhand"]
    base += ["none", "--profile", "tiny", "--max-steps", "6", "--out", str(tmp_path)]
    first = dp_quality.run(dp_quality.build_parser().parse_args(base))
    second = dp_quality.run(dp_quality.build_parser().parse_args(base))
    assert not first["train_reused"] and first["train_seconds"] > 0
    assert second["train_reused"] and second["train_seconds"] is None
    assert second["policy_dir"] == first["policy_dir"]
    for key in ("per_seed_success", "selected_step", "mean_steps", "jitter_mm"):
        assert second[key] == first[key]
    assert "reused from its checkpoint" in dp_quality.format_result(second)
    other = dp_quality.run(dp_quality.build_parser().parse_args(base + ["--steps", "30"]))
    assert not other["train_reused"] and other["policy_dir"] != first["policy_dir"]
    assert len(list((tmp_path / "runs").iterdir())) == 2
