"""Frames from the states the estimator meets in use: policy rollouts labelled by the simulator.

An in-hand pose estimator trained and scored on handling sessions alone is scored on the wrong
distribution: GrOMP and a Diffusion Policy push the part into chamfers and rims, which changes
the gel imprint and makes the part slip. This module records frame sequences of whole rollouts
of several *kinds* of policy, each with the simulator's in-hand pose as the label, in the
in-hand dataset format of :mod:`gromp_envs.data.inhand` (every frame kept, ``held`` marking the
frames with the part between both pads):

==================  ============================================================================
kind                rollouts of
==================  ============================================================================
``session``         the scripted in-hand handler (regrasps, pushes against the fixed part,
                    twists; :class:`gromp_envs.experts.inhand.InhandHandler`), kept frames only
``expert``          the task's scripted expert (``style="clean"``)
``kinesthetic``     the expert in the kinesthetic style (touches the fixed part off target,
                    presses until the grasp slips, pushes along, corrects, inserts)
``expert-noisy``    the expert with a controller's command errors (a wrong in-hand pose, jitter,
                    shoves; :class:`gromp_envs.experts.inhand.CommandErrorExpert`)
``dp``              a Diffusion Policy (passed in)
``gromp-dp``        the same policy through ``GrOMPWrapper`` with the simulator's ``T_to``
==================  ============================================================================

Seeds come from one base seed per ``(kind, split)`` (:func:`split_seed`); the ``"train"`` and
``"test"`` splits use different bases, and :func:`check_disjoint` verifies on the stored
per-rollout seeds that no test rollout starts from a training seed.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: Rollout kinds, in report order.
ROLLOUT_KINDS = ("session", "expert", "kinesthetic", "expert-noisy", "dp", "gromp-dp")
#: Kinds that need a trained policy.
POLICY_KINDS = ("dp", "gromp-dp")
#: Data splits and the offset of their base seeds.
SPLITS = {"train": 1_000, "test": 7_000_000}


def split_seed(kind: str, split: str) -> int:
    """Base seed of the rollouts of ``kind`` in ``split`` (``"train"`` or ``"test"``)."""
    if kind not in ROLLOUT_KINDS:
        raise ValueError(f"unknown rollout kind {kind!r}; choose from {ROLLOUT_KINDS}")
    if split not in SPLITS:
        raise ValueError(f"split must be one of {sorted(SPLITS)}, got {split!r}")
    return SPLITS[split] + ROLLOUT_KINDS.index(kind)


def rollout_path(root: str | os.PathLike, task: str, kind: str, split: str) -> Path:
    """Where the frames of ``task``/``kind``/``split`` are stored under ``root``."""
    return Path(root) / task / f"{split}-{kind}.npz"


class PolicyHandler:
    """A policy with the SB3 API as a rollout handler (``reset(seed=...)`` seeds torch)."""

    def __init__(self, policy: Any, name: str) -> None:
        self.policy = policy
        self.name = name
        self.version = 1

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            import torch

            torch.manual_seed(int(seed) % (2**63))
        reset = getattr(self.policy, "reset", None)
        if callable(reset):
            reset()

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None, **kw: Any):
        return self.policy.predict(obs)


def expert_factory(kind: str) -> Callable[[Any], Any]:
    """``env -> handler`` of a scripted rollout kind (``expert``, ``kinesthetic`` or
    ``expert-noisy``), the ``handler_factory`` of :func:`gromp_envs.data.collect_inhand`."""
    if kind == "expert":
        return _expert_factory(False)
    if kind == "expert-noisy":
        return _expert_factory(True)
    if kind == "kinesthetic":
        return _expert_factory(False, style="kinesthetic")
    raise ValueError(
        f"{kind!r} is not a scripted rollout kind; choose expert, kinesthetic or expert-noisy"
    )


def _expert_factory(noisy: bool, style: str = "clean") -> Callable[[Any], Any]:
    def make(env: Any) -> Any:
        from gromp_envs.experts import make_expert
        from gromp_envs.experts.inhand import CommandErrorExpert

        expert = make_expert(env, style=style)
        return CommandErrorExpert(expert) if noisy else expert

    return make


def collect_kind(
    task: str,
    kind: str,
    n_episodes: int,
    split: str,
    root: str | os.PathLike,
    *,
    policy: Any = None,
    manifold: Any = None,
    dim: int | None = None,
    tactile: str = "flow",
    max_episode_steps: int | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> Path:
    """Record ``n_episodes`` rollouts of ``kind`` on ``task`` (skipped when already stored).

    Args:
        task: short task name (``peg``, ``nut``, ``usb``, ``battery``).
        kind: one of :data:`ROLLOUT_KINDS`.
        n_episodes: rollouts (handling sessions) to record.
        split: ``"train"`` or ``"test"`` (picks the base seed, :func:`split_seed`).
        root: folder of the frame files (:func:`rollout_path`).
        policy: the policy of the ``dp`` / ``gromp-dp`` kinds.
        manifold, dim: the task manifold and its dimension for ``gromp-dp``.
        tactile: tactile mode of the env.
        max_episode_steps: time limit of policy rollouts (default: the env's).
        overwrite: record again even if the file exists.
        progress: tqdm bar.

    Returns:
        The path of the frame file.
    """
    from gromp_envs.data.inhand import collect_inhand

    path = rollout_path(root, task, kind, split)
    if path.exists() and not overwrite:
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    env_kwargs: dict[str, Any] = {"tactile": tactile}
    if max_episode_steps is not None:
        env_kwargs["max_episode_steps"] = int(max_episode_steps)
    wrapper = None
    keep_all = True
    if kind == "session":
        factory = None
        keep_all = False
    elif kind in ("expert", "expert-noisy", "kinesthetic"):
        factory = expert_factory(kind)
    else:
        if policy is None:
            raise ValueError(f"rollout kind {kind!r} needs a policy")
        factory = lambda env: PolicyHandler(policy, kind)  # noqa: E731
        if kind == "gromp-dp":
            if manifold is None:
                raise ValueError("rollout kind 'gromp-dp' needs the task manifold")
            from gromp_policies.wrapper import GrOMPWrapper

            wrapper = lambda env: GrOMPWrapper(env, manifold, dim=dim, inhand="oracle")  # noqa: E731
    summary = collect_inhand(
        task,
        n_episodes,
        split_seed(kind, split),
        path=path,
        overwrite=True,
        env_kwargs=env_kwargs,
        handler_factory=factory,
        progress=progress,
        env_wrapper=wrapper,
        keep_all=keep_all,
        kind=kind,
    )
    if progress:
        print(summary.format())
    return path


def load_frames(paths: Sequence[str | os.PathLike]):
    """The frames of several files as one :class:`~gromp_policies.inhand.InHandDataset`."""
    from gromp_policies.inhand.dataset import concatenate, load_inhand_dataset

    parts = [load_inhand_dataset(p) for p in paths]
    return parts[0] if len(parts) == 1 else concatenate(parts)


def stored_seeds(path: str | os.PathLike) -> set[int]:
    """Env seeds of the rollouts stored in a frame file."""
    import json

    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["meta_json"]))
    return {int(s) for s in meta.get("session_seeds", [])}


def check_disjoint(train: Sequence[str | os.PathLike], test: Sequence[str | os.PathLike]) -> None:
    """Raise ``ValueError`` if a test file holds a rollout seed of a training file."""
    seen: set[int] = set()
    for p in train:
        seen |= stored_seeds(p)
    for p in test:
        common = seen & stored_seeds(p)
        if common:
            raise ValueError(f"{p} reuses {len(common)} training seed(s), e.g. {min(common)}")
