"""Tests of the rollout frame collection for the in-hand estimator (env-level, small)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import gromp_envs  # noqa: F401  (registers the envs)
from gromp_envs.data.inhand import collect_inhand, load_inhand
from gromp_envs.experts import make_expert
from gromp_envs.experts.inhand import CommandErrorExpert, InhandHandler, _pose9_to_matrix
from gromp_policies.inhand.rollouts import (
    check_disjoint,
    collect_kind,
    load_frames,
    rollout_path,
    split_seed,
)
from gromp_policies.lie import inhand_se2_to_matrix, pose9_to_matrix


def test_command_error_expert_applies_the_belief_error_exactly():
    env = gym.make("gromp_envs/PegInsertion-v1", tactile="direct")
    try:
        obs, _ = env.reset(seed=0)
        clean = make_expert(env)
        noisy = CommandErrorExpert(make_expert(env), jitter=(0.0, 0.0), shove_prob=0.0)
        noisy.reset(seed=5)
        clean.reset(seed=int(np.random.SeedSequence(5).spawn(2)[1].generate_state(1)[0]))
        assert np.all(np.abs(noisy.error) <= np.array([0.0015, 0.0015, math.radians(3.0)]))
        a_clean, _ = clean.predict(obs, deterministic=True)
        a_noisy, _ = noisy.predict(obs, deterministic=True)
        E = inhand_se2_to_matrix(noisy.error)
        expected = pose9_to_matrix(a_clean.astype(np.float64)) @ np.linalg.inv(E)
        np.testing.assert_allclose(_pose9_to_matrix(a_noisy), expected, atol=1e-6)
        # the same seed gives the same episode errors
        again = CommandErrorExpert(make_expert(env))
        again.reset(seed=5)
        np.testing.assert_array_equal(again.error, noisy.error)
    finally:
        env.close()
    with pytest.raises(ValueError, match="shove_prob"):
        CommandErrorExpert(clean, shove_prob=2.0)


def test_policy_rollouts_keep_every_frame_with_shear_and_held_flags(tmp_path):
    path = collect_kind(
        "peg",
        "expert-noisy",
        2,
        "train",
        tmp_path,
        tactile="direct",
        max_episode_steps=6,
        progress=False,
    )
    assert path == rollout_path(tmp_path, "peg", "expert-noisy", "train")
    images, se2, meta = load_inhand(path)
    n = len(se2)
    assert meta["shear"].shape == (n, 4, 13, 18) and meta["shear"].dtype == np.float32
    assert meta["held"].dtype == bool and set(meta["kind"]) == {"expert-noisy"}
    # every step of each rollout is there, in order, from the reset frame
    for s in np.unique(meta["session"]):
        steps = meta["step"][meta["session"] == s]
        np.testing.assert_array_equal(steps, np.arange(len(steps)))
        assert len(steps) == 7  # reset + 6 steps (time limit)
    ds = load_frames([path])
    assert len(ds.sequences()) == 2 and ds.kinds[0] == "expert-noisy"
    # stored seeds: the test split never reuses a training seed
    test = collect_kind(
        "peg",
        "expert-noisy",
        1,
        "test",
        tmp_path,
        tactile="direct",
        max_episode_steps=2,
        progress=False,
    )
    check_disjoint([path], [test])
    with pytest.raises(ValueError, match="reuses"):
        check_disjoint([path], [path])
    assert split_seed("expert", "train") != split_seed("expert", "test")
    from benchmarks.inhand_eval import inventory

    table = inventory(tmp_path)
    assert "| peg | train | expert-noisy | 2 | 14 |" in table and "| peg | all | all |" in table
    with pytest.raises(ValueError, match="needs a policy"):
        collect_kind("peg", "dp", 1, "train", tmp_path, progress=False)


def test_handling_sessions_cover_the_widened_pose_range(tmp_path):
    summary = collect_inhand(
        "peg",
        3,
        0,
        path=tmp_path / "s.npz",
        env_kwargs={"tactile": "direct"},
        handler_factory=lambda env: InhandHandler(env, steps=12),
        progress=False,
    )
    _, se2, meta = load_inhand(summary.path)
    assert meta["held"].all() and set(meta["kind"]) == {"session"}
    assert summary.frames == len(se2) > 10
    with pytest.raises(ValueError, match="regrasp_widen"):
        InhandHandler(None, regrasp_widen=(1.0, 1.0))


@pytest.mark.slow
def test_rollout_benchmark_command_path(tmp_path, capsys):
    """The whole path on a miniature: record, train, filter, score (expert kinds only)."""
    from benchmarks.inhand_eval import main

    args = ["--on", "rollouts", "--task", "peg", "--data-dir", str(tmp_path), "--no-progress"]
    args += ["--kinds", "expert", "--train-kinds", "session", "expert", "--epochs", "2"]
    args += ["--train-episodes", "3", "--test-episodes", "2", "--latency-iters", "5"]
    r = main(args)
    row = r["tasks"]["peg"]["kinds"]["expert"]
    assert row["rollouts"] == 2 and row["frames"] > 0
    assert (tmp_path / "peg" / "ihp-cnn" / "config.json").is_file()
    assert "| peg | expert | 2 |" in capsys.readouterr().out


def test_policy_kinds_load_a_given_dp_and_never_train_into_it(tmp_path):
    """``--dp-dir`` names a saved policy (or a training run holding it under ``policy/``); a
    folder without one is refused before any demonstration is collected, and left untouched."""
    import argparse

    from benchmarks.inhand_eval import build_parser, ensure_policy, resolve_policy_dir

    run = tmp_path / "run"
    (run / "policy").mkdir(parents=True)
    (run / "policy" / "config.json").write_text("{}", encoding="utf-8")
    assert resolve_policy_dir(run) == run / "policy"
    assert resolve_policy_dir(run / "policy") == run / "policy"

    empty = tmp_path / "empty"
    empty.mkdir()
    args = build_parser().parse_args(
        ["--task", "peg", "--data-dir", str(tmp_path / "data"), "--dp-dir", str(empty)]
    )
    assert isinstance(args, argparse.Namespace)
    with pytest.raises(FileNotFoundError, match=r"--dp-dir .*empty.*no saved Diffusion Policy"):
        ensure_policy("peg", args)
    assert list(empty.iterdir()) == []
    assert not (tmp_path / "data").exists()  # nothing collected


def test_inhand_commands_report_a_missing_policy_in_one_line(tmp_path, capsys):
    from benchmarks import inhand_vs_oracle
    from gromp_envs.cli_errors import run_cli

    argv = ["--task", "peg", "--trials", "1", "--data-dir", str(tmp_path)]
    status = run_cli(inhand_vs_oracle.main, argv + ["--dp-dir", str(tmp_path / "nope")], prog="x")
    err = capsys.readouterr().err.strip()
    assert status == 2
    assert err.startswith("x: error: --dp-dir ") and "\n" not in err


def test_shifted_truth_arm_reads_the_in_plane_pose_plus_its_offset():
    from benchmarks.inhand_vs_oracle import ShiftedTruth, main

    se2 = np.array([1.0e-3, 12.0e-3, 0.05])
    offset = np.array([0.0, -1.1e-3, np.deg2rad(0.5)])
    arm = ShiftedTruth(offset)
    arm.reset()
    np.testing.assert_allclose(
        arm(None, {"inhand_se2": se2}), inhand_se2_to_matrix(se2 + offset), atol=1e-12
    )
    with pytest.raises(SystemExit):
        main(["--truth-offset", "0", "nan", "0"])
