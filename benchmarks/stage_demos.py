"""The sweep's demonstrations: a pool per task, a Minari dataset whose id names everything that
decides its contents (task, expert style, tactile mode, raw gel images or not, seed, pool size,
judge and physics digest), collected once under a file lock and identity-checked on every read.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .config import TASK_ENV_IDS, SweepConfig
from .stage_base import (
    Reporter,
    data_root,
    physics_digest_for,
    quiet_reporter,
    realism_kwargs,
)


def demos_need_tactile_rgb(config: SweepConfig) -> bool:
    """Whether the demonstrations must carry raw gel images (a DP that reads the in-hand
    pose estimate is trained on the estimator run over the demonstrations' own frames)."""
    return config.dp_inhand == "ihp"


def _demo_env_kwargs(config: SweepConfig) -> dict[str, Any]:
    kwargs: dict[str, Any] = {"tactile": config.tactile, **realism_kwargs(config)}
    if demos_need_tactile_rgb(config):
        kwargs["obs_tactile_rgb"] = True
    return kwargs


def demo_identity(task: str, config: SweepConfig):
    """The :class:`~gromp_envs.data.DatasetIdentity` the sweep requires of ``task``'s pool."""
    from gromp_envs.data import DatasetIdentity, judge_version

    kwargs = _demo_env_kwargs(config)
    return DatasetIdentity(
        task=task,
        env_id=TASK_ENV_IDS[task],
        seed=config.seed,
        n_episodes=config.demo_pool,
        tactile=config.tactile,
        tactile_rgb=demos_need_tactile_rgb(config),
        style=config.demo_style,
        judge_version=judge_version(),
        env_kwargs=kwargs,
        physics_digest=physics_digest_for(task, kwargs),
        realism=config.realism,
    )


def demo_dataset_id(task: str, config: SweepConfig) -> str:
    """Minari id of the sweep's demonstration pool of ``task``.

    Everything that decides the contents is in the id: expert style, tactile mode, raw gel
    images, seed, pool size, the judge version that decided which attempts became
    demonstrations and the env's physics digest (model, configuration, gel and simulation
    source, which can change under the same env id). Sweeps with other settings or another
    revision of the envs never share (let alone overwrite) a dataset; the metadata records the
    same identity and is checked on every read. The same seed makes a smaller pool the prefix
    of a larger one, but the sweep does not rely on it.
    """
    from gromp_envs.data import get_task, judge_version

    rgb = "-rgb" if demos_need_tactile_rgb(config) else ""
    digest = physics_digest_for(task, _demo_env_kwargs(config))[:8]
    return (
        f"gromp/{get_task(task).slug}/sweep-{config.demo_style}-{config.tactile}{rgb}"
        f"-s{config.seed}-n{config.demo_pool}-j{judge_version()}-p{digest}-v0"
    )


@dataclass(frozen=True)
class DemoPool:
    """A task's demonstration pool as the sweep uses it.

    Attributes:
        dataset_id, path, digest: the Minari dataset and the digest of its episodes.
        episodes: the episode dicts of :func:`gromp_envs.data.load_episodes` (Diffusion
            Policy training).
        trajectories: per episode ``{"T_so", "T_st"}`` pose arrays *with* the final
            (assembled) pose (``TaskManifold.fit``).
    """

    dataset_id: str
    path: str
    digest: str
    episodes: tuple[dict[str, np.ndarray], ...] = field(repr=False)
    trajectories: tuple[dict[str, np.ndarray], ...] = field(repr=False, default=())

    def record(self) -> dict[str, Any]:
        """What results record about the pool (id, path, digest, size)."""
        return {
            "dataset_id": self.dataset_id,
            "path": self.path,
            "digest": self.digest,
            "episodes": len(self.episodes),
        }


def _open_pool(task: str, config: SweepConfig, root: Path):
    from gromp_envs.data import open_dataset

    return open_dataset(
        demo_dataset_id(task, config), data_dir=root, expect=demo_identity(task, config)
    )


@functools.lru_cache(maxsize=4)
def _read_pool(path: str, digest: str, tactile_rgb: bool) -> tuple[tuple, tuple]:
    from gromp_envs.data import load_episodes, pose_trajectories

    episodes = tuple(load_episodes(path, include_tactile_rgb=tactile_rgb))
    return episodes, tuple(pose_trajectories(path, ("T_so", "T_st")))


def ensure_demos(
    task: str,
    config: SweepConfig,
    data_dir: str | os.PathLike,
    *,
    expect_digest: str | None = None,
    reporter: Reporter = quiet_reporter,
) -> DemoPool:
    """``task``'s pool of ``config.demo_pool`` expert demonstrations, collected if absent.

    The check and the collection run under the dataset's collection lock, so concurrent
    sweeps (processes, Ray workers, machines sharing ``data_dir``) collect it once.

    Args:
        task: short task name.
        config: the sweep (pool size, seed, tactile mode, expert style).
        data_dir: datasets root.
        expect_digest: refuse the pool unless its episodes have this digest (the one this
            sweep's results were computed on).
        reporter: progress reporter.

    Raises:
        DatasetMismatchError: a dataset under the pool's id that is another one (names both).
        ValueError: the pool's digest is not ``expect_digest``.
    """
    from gromp_envs.data import collect_demos, collection_lock

    root = data_root(data_dir)
    dataset_id = demo_dataset_id(task, config)
    identity = demo_identity(task, config)
    with collection_lock(root, dataset_id, announce=False):
        if not (root / dataset_id).exists():
            reporter(f"collect {config.demo_pool} demos")
            collect_demos(
                task,
                config.demo_pool,
                config.seed,
                data_dir=root,
                dataset_id=dataset_id,
                tactile_rgb=bool(identity.tactile_rgb),
                style=config.demo_style,
                resume=True,  # an interrupted collection continues where it stopped
                env_kwargs={"tactile": config.tactile, **realism_kwargs(config)},
                progress=False,
            )
        handle = _open_pool(task, config, root)
    digest = handle.pool_digest()
    if digest is None:
        raise ValueError(f"{dataset_id} at {handle.data_path.parent} records no episode digests")
    if expect_digest is not None and digest != expect_digest:
        raise ValueError(
            f"the demonstrations {dataset_id} at {handle.data_path.parent} changed since this "
            f"sweep used them (digest {digest[:12]} != {expect_digest[:12]}); use another --out"
        )
    episodes, trajectories = _read_pool(str(handle.data_path), digest, bool(identity.tactile_rgb))
    return DemoPool(dataset_id, str(handle.data_path.parent), digest, episodes, trajectories)


def load_demos(task: str, config: SweepConfig, data_dir: str | os.PathLike) -> list[dict]:
    """The task's pool of ``config.demo_pool`` expert demonstrations (collected on first use)."""
    return list(ensure_demos(task, config, data_dir).episodes)
