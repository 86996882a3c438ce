"""Misuse cases on the learning pipeline: DP trainer, manifolds, the GrOMP wrapper, the sweep.

Training over a finished policy, an interrupted policy save, edited or degenerate manifolds, a
manifold wrapping the wrong task, a command outside the workspace, and sweeps rerun with
another configuration or over a corrupt cell. The cases register themselves, after those of
:mod:`benchmarks.misuse_cases_data`, when the module is imported.

Part of :mod:`benchmarks.misuse` (which re-exports every name).
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any

import numpy as np

from .misuse_cases_data import angle_deg
from .misuse_checks import (
    NotHandled,
    case,
    expect_cli_refusal,
    expect_refusal,
    snapshot,
    state_changes,
)

# ---------------------------------------------------------------------- trainers


def _finished_policy(tmp: Path) -> Path:
    """A folder holding a trained DP policy (tiny, untrained weights suffice)."""
    from gromp_policies.diffusion.config import DiffusionConfig
    from gromp_policies.diffusion.train import POLICY_DIR, train_policy
    from gromp_policies.testing import make_synthetic_episodes

    out = tmp / "run"
    config = DiffusionConfig.preset("tiny", num_steps=2)
    train_policy(make_synthetic_episodes(2, length=20, seed=0), config, out, progress=False)
    if not (out / POLICY_DIR / "config.json").is_file():
        raise NotHandled("the tiny training wrote no policy")
    return out


@case("dp-train-over-finished", "`gromp-train-dp --out DIR` where DIR holds a trained policy")
def _dp_over_finished(tmp: Path) -> str:
    from gromp_policies.diffusion.train import main as train_main

    out = _finished_policy(tmp)
    argv = ["--dataset", str(tmp / "missing.npz"), "--out", str(out), "--profile", "tiny"]
    return expect_cli_refusal(
        train_main, argv, prog="gromp-train-dp", names=["--overwrite", str(out)], unchanged=[out]
    )


@case(
    "dp-save-interrupted", "DP policy save interrupted (weights fail to serialise) over an old one"
)
def _dp_save_interrupted(tmp: Path) -> str:
    import gromp_policies.diffusion.policy as policy_mod
    from gromp_policies.diffusion.policy import DiffusionPolicy
    from gromp_policies.diffusion.train import POLICY_DIR

    folder = _finished_policy(tmp) / POLICY_DIR
    policy = DiffusionPolicy.load(folder)
    before = snapshot([folder])
    original = policy_mod.save_file

    def failing(*a: Any, **k: Any) -> None:
        raise OSError("disk full (simulated)")

    policy_mod.save_file = failing
    try:
        with contextlib.suppress(OSError):
            policy.save(folder)
    finally:
        policy_mod.save_file = original
    if state_changes(before, snapshot([folder])):
        raise NotHandled("the old policy was changed")
    DiffusionPolicy.load(folder)
    left = sorted(p.name for p in folder.parent.iterdir() if p.name.startswith("."))
    if left:
        raise NotHandled(f"left behind {left}")
    return "old policy intact and loadable, no temporary folder left"


# ---------------------------------------------------------------------- manifold and wrapper


def _line_manifold(**kw: Any):
    from gromp_policies.lie import se3_exp
    from gromp_policies.manifold import TaskManifold

    s = np.linspace(0.0, 1.0, 30)[:, None]
    eps = [
        se3_exp(np.c_[0.02 * s, 0 * s, 0 * s, 0 * s, 0.01 * i + 0 * s, 0.1 - 0.05 * s])
        for i in range(3)
    ]
    return TaskManifold.fit(eps, tolerance=None, **kw)


@case("manifold-far-mean", "manifold file edited: mean 10 km from the origin")
def _manifold_far(tmp: Path) -> str:
    from gromp_policies.manifold import TaskManifold

    path = tmp / "m.npz"
    _line_manifold().save(path)
    data = dict(np.load(path))
    data["mean"] = data["mean"].copy()
    data["mean"][:3, 3] = [1e4, 0.0, 0.0]
    with open(path, "wb") as f:
        np.savez(f, **data)
    return expect_refusal(lambda: TaskManifold.load(path), names=["m.npz", "origin"])


@case("manifold-metadata", "manifold saved with its fit metadata, loaded back")
def _manifold_metadata(tmp: Path) -> str:
    from gromp_policies.manifold import TaskManifold

    path = tmp / "m.npz"
    meta = {"task": "peg", "env_id": "gromp_envs/PegInsertion-v1", "dataset_id": "d/e-v0"}
    _line_manifold(metadata=meta).save(path)
    got = TaskManifold.load(path).metadata
    if any(got.get(k) != v for k, v in meta.items()) or "n_poses" not in got:
        raise NotHandled(f"metadata lost: {got}")
    return (
        f"kept: task, env_id, dataset_id, n_episodes {got['n_episodes']}, n_poses {got['n_poses']}"
    )


@case("manifold-one-pose", "`TaskManifold.fit` on a single one-pose trajectory")
def _manifold_one_pose(tmp: Path) -> str:
    from gromp_policies.manifold import TaskManifold

    return expect_refusal(lambda: TaskManifold.fit(np.eye(4)[None]), names=["6 poses", "got 1"])


@case("wrapper-foreign-manifold", "a peg manifold (metadata task peg) wrapping USBInsertion")
def _wrapper_foreign(tmp: Path) -> str:
    import gymnasium as gym

    import gromp_envs  # noqa: F401
    from gromp_policies.wrapper import GrOMPWrapper

    meta = {"task": "peg", "env_id": "gromp_envs/PegInsertion-v1"}
    m = _line_manifold(metadata=meta)
    env = gym.make("gromp_envs/USBInsertion-v1", tactile="direct")
    try:
        return expect_refusal(lambda: GrOMPWrapper(env, m, dim=1), names=["'peg'", "'usb'"])
    finally:
        env.close()


@case("wrapper-out-of-workspace", "GrOMPWrapper given a command 0.5 m outside the workspace")
def _wrapper_outside(tmp: Path) -> str:
    import gymnasium as gym

    import gromp_envs  # noqa: F401
    from gromp_policies.lie import matrix_to_pose9, object_pose, pose9_to_matrix, se3_exp, tool_pose
    from gromp_policies.manifold import TaskManifold
    from gromp_policies.wrapper import GrOMPWrapper

    env = gym.make("gromp_envs/PegInsertion-v1", tactile="direct")
    _, info = env.reset(seed=0)
    # demonstrations that tilt about y while they move along x: the manifold couples the two
    s = np.linspace(-1.0, 1.0, 21)
    demo = np.stack([info["T_so"] @ se3_exp([0, 0.1 * t, 0, 0.01 * t, 0, 0]) for t in s])
    m = TaskManifold.fit([demo], "paper", tolerance=None)
    wrapped = GrOMPWrapper(env, m, dim=1)
    _, info = wrapped.reset(seed=0)
    T_to = info["T_to"]
    a = matrix_to_pose9(info["T_st"])
    a[:3] += [0.5, 0.0, 0.0]
    _, _, _, _, info = wrapped.step(a)
    sent = pose9_to_matrix(info["gromp"]["projected_action"])
    low, high = wrapped.action_space.low[:3], wrapped.action_space.high[:3]
    clipped = pose9_to_matrix(a)
    clipped[:3, 3] = np.clip(clipped[:3, 3], low, high)
    want = tool_pose(m.project(object_pose(clipped, T_to), 1), T_to)
    raw_first = tool_pose(m.project(object_pose(pose9_to_matrix(a), T_to), 1), T_to)
    env.close()
    off = angle_deg(sent[:3, :3], want[:3, :3])
    if off > 0.01:
        raise NotHandled(f"sent pose is not the projection of the clipped command ({off:.2f} deg)")
    avoided = angle_deg(raw_first[:3, :3], want[:3, :3])
    return (
        "clipped to the workspace, then projected (the env executes the projection of what it "
        f"can reach; projecting first would have turned the hand {avoided:.0f} deg more)"
    )


# ---------------------------------------------------------------------- sweep

_SWEEP_ARGS = ["--profile", "tiny", "--tasks", "peg", "--no-progress", "--no-report"]


def _sweep_out(out: Path):
    from .config import profile
    from .sweep import check_or_write_config

    cfg = profile("tiny", tasks=("peg",))
    check_or_write_config(out, cfg)
    return cfg


@case(
    "sweep-changed-config", "`python -m benchmarks.sweep` rerun into `--out` with another `--seed`"
)
def _sweep_changed(tmp: Path) -> str:
    from .sweep import main as sweep_main

    _sweep_out(tmp)
    return expect_cli_refusal(
        sweep_main,
        [*_SWEEP_ARGS, "--out", str(tmp), "--seed", "7"],
        prog="sweep",
        names=["another configuration", "seed"],
        unchanged=[tmp],
    )


@case("sweep-corrupt-cell", "`python -m benchmarks.sweep` resumed over a corrupt cell JSON")
def _sweep_corrupt_cell(tmp: Path) -> str:
    from .sweep import main as sweep_main
    from .sweep import plan_cells

    cfg = _sweep_out(tmp)
    cell = tmp / "cells" / f"{plan_cells(cfg)[0].key}.json"
    cell.parent.mkdir()
    cell.write_text('{"rows": [1, 2')
    return expect_cli_refusal(
        sweep_main,
        [*_SWEEP_ARGS, "--out", str(tmp), "--workers", "1"],
        prog="sweep",
        names=[str(cell)],
        unchanged=[cell, tmp / "config.json"],
    )
