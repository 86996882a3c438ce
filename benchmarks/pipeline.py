"""The steps of one sweep cell, each a thin call into the project's packages.

``load_demos`` (collect once, then read the Minari dataset), ``train_policy`` (the Diffusion
Policy baseline), ``load_estimator`` (oracle or tactile in-hand pose estimator) and
``rollout`` (one trial of a policy, optionally through ``GrOMPWrapper``, followed by the task's
success check after the policy horizon).
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from benchmarks.config import TASK_ENV_IDS, SweepConfig

#: Steps of a rollout trace kept for the report (every step up to this many).
TRACE_MAX_STEPS = 512
#: Torch CPU threads per sweep worker (workers run in parallel, one per core).
WORKER_THREADS = 1


@dataclass
class TrialOutcome:
    """What one trial produced."""

    success: bool
    steps: int
    dim: int | None
    residual: np.ndarray  # (steps,) off-manifold residual of the object pose T_so
    raw_action: list = field(default_factory=list)
    projected_action: list = field(default_factory=list)
    object_position: list = field(default_factory=list)

    def trace(self) -> dict[str, Any]:
        """A JSON-serialisable trace for the report's plots."""
        n = TRACE_MAX_STEPS
        return {
            "dim": self.dim,
            "residual": self.residual[:n].tolist(),
            "raw_action": np.asarray(self.raw_action[:n]).tolist(),
            "projected_action": np.asarray(self.projected_action[:n]).tolist(),
            "object_position": np.asarray(self.object_position[:n]).tolist(),
        }


def demo_dataset_id(task: str, tactile: str) -> str:
    """Minari id of the sweep's demonstration pool (the tactile mode is part of the data)."""
    from gromp_envs.data import get_task

    return f"gromp/{get_task(task).slug}/expert-{tactile}-v0"


@functools.lru_cache(maxsize=8)
def _cached_demos(task: str, pool: int, seed: int, tactile: str, data_dir: str) -> tuple:
    from gromp_envs import data

    dataset_id = demo_dataset_id(task, tactile)
    try:
        episodes = data.load_episodes(dataset_id, data_dir=data_dir)
    except FileNotFoundError:
        episodes = None  # not collected yet (an interrupted collection is resumed)
    if episodes is None or len(episodes) < pool:
        summary = data.collect_demos(
            task,
            pool,
            seed,
            data_dir=data_dir,
            dataset_id=dataset_id,
            resume=episodes is None,
            overwrite=episodes is not None,  # a smaller pool of an earlier run is replaced
            env_kwargs={"tactile": tactile},
        )
        print(summary.format())
        episodes = data.load_episodes(dataset_id, data_dir=data_dir)
    return tuple(episodes[:pool])


def load_demos(task: str, config: SweepConfig, data_dir: str) -> list[dict]:
    """The task's pool of ``config.demo_pool`` expert demonstrations (collected on first use)."""
    return list(
        _cached_demos(task, config.demo_pool, config.seed, config.tactile, os.fspath(data_dir))
    )


def train_policy(episodes: list[dict], config: SweepConfig, seed: int):
    """Train the Diffusion Policy baseline of the configured preset on ``episodes``.

    A preset that asks for CUDA falls back to the CPU when no GPU is present. Cells run in
    parallel worker processes, so each trains on one CPU thread (which also makes a cell's
    numbers independent of the backend it ran on).
    """
    import torch

    from gromp_policies.diffusion import DiffusionConfig
    from gromp_policies.diffusion import train_policy as train

    cfg = DiffusionConfig.preset(
        config.dp_profile,
        seed=seed,
        num_steps=config.dp_train_steps,
        progress=False,
        num_threads=WORKER_THREADS,
    )
    if cfg.train.device.startswith("cuda") and not torch.cuda.is_available():
        cfg = cfg.with_train(device="cpu")
    return train(episodes, cfg)


@functools.lru_cache(maxsize=2)
def _estimator(path: str):
    from gromp_policies.inhand import InHandPoseEstimator

    return InHandPoseEstimator.load(path)


def load_estimator(config: SweepConfig):
    """``"oracle"`` or the trained tactile in-hand pose estimator of ``config.ihp_dir``."""
    if config.inhand == "oracle":
        return "oracle"
    return _estimator(os.fspath(config.ihp_dir))


def make_env(task: str, config: SweepConfig):
    """The task's env as the sweep evaluates it (policy horizon as the time limit)."""
    import gymnasium as gym

    import gromp_envs  # noqa: F401  (registers the envs)

    return gym.make(
        TASK_ENV_IDS[task],
        tactile=config.tactile,
        obs_tactile_rgb=config.inhand == "ihp",
        max_episode_steps=config.max_episode_steps,
    )


def rollout(
    task: str,
    policy,
    config: SweepConfig,
    seed: int,
    manifold=None,
    dim: int | None = None,
    inhand: Any = None,
) -> TrialOutcome:
    """Run one trial and judge it as the paper does.

    With ``inhand`` set the policy's actions go through ``GrOMPWrapper(env, manifold, dim=dim,
    inhand=inhand)``; without it the policy drives the env directly (vanilla DP) and ``manifold``
    and ``dim`` only score the object's off-manifold residual.
    """
    import torch

    from gromp_policies.wrapper import GrOMPWrapper

    torch.set_num_threads(WORKER_THREADS)
    env = make_env(task, config)
    if inhand is not None:
        env = GrOMPWrapper(env, manifold, dim=dim, inhand=inhand)
    try:
        torch.manual_seed(seed)
        policy.reset()
        obs, info = env.reset(seed=seed)
        out = TrialOutcome(success=False, steps=0, dim=dim, residual=np.zeros(0))
        residual = []
        terminated = truncated = False
        while not (terminated or truncated):
            action, _ = policy.predict(obs)
            obs, _, terminated, truncated, info = env.step(action)
            out.steps += 1
            if manifold is not None and dim is not None:
                residual.append(float(manifold.residual(info["T_so"], dim)))
            if "gromp" in info:
                out.raw_action.append(np.asarray(info["gromp"]["raw_action"], dtype=float))
                out.projected_action.append(
                    np.asarray(info["gromp"]["projected_action"], dtype=float)
                )
            else:
                out.raw_action.append(np.asarray(action, dtype=float))
                out.projected_action.append(np.asarray(action, dtype=float))
            out.object_position.append(np.asarray(info["T_so"])[:3, 3].copy())
        out.residual = np.asarray(residual)
        # The paper's success test runs after the policy horizon (release-and-fall, lift,
        # straight insertion primitive); an episode that already succeeded keeps its success.
        out.success = bool(info.get("is_success", False)) or bool(env.unwrapped.check_success())
        return out
    finally:
        env.close()
