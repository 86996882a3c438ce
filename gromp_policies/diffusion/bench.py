"""Timing helpers of the Diffusion Policy baseline (used by ``benchmarks/``).

:func:`train_time`: wall time of :func:`~gromp_policies.diffusion.train.train_policy` for a
  preset on synthetic demonstrations of the env's episode length (chunk latency is measured by
``benchmarks/latency_diffusion.py``).
"""

from __future__ import annotations

import time
from typing import Any

import torch

from ..testing import make_synthetic_episodes
from .config import get_profile
from .train import train_policy


def train_time(
    profile: str = "quick",
    num_demos: int = 10,
    length: int = 256,
    threads: int | None = None,
    num_steps: int | None = None,
    device: str | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """Wall time of training a preset on ``num_demos`` synthetic demonstrations.

    Returns:
        ``{"profile", "num_demos", "steps", "batch_size", "seconds", "cpu_seconds",
        "s_per_step", "best_val_loss", "threads"}``: ``seconds`` is wall time, ``cpu_seconds``
        the process CPU time (robust on a machine shared with other processes; with ``threads``
        torch threads it is up to ``threads`` times the wall time of an unloaded machine).
    """
    cfg = get_profile(profile).with_train(
        num_steps=num_steps, num_threads=threads, device=device, seed=seed, progress=False
    )
    episodes = make_synthetic_episodes(num_demos, length=length, seed=seed)
    t0, c0 = time.perf_counter(), time.process_time()
    policy = train_policy(episodes, cfg)
    seconds = time.perf_counter() - t0
    cpu_seconds = time.process_time() - c0
    best = min((r["val_loss"] for r in policy.train_history), default=float("nan"))
    return {
        "profile": profile,
        "num_demos": num_demos,
        "steps": cfg.train.num_steps,
        "batch_size": cfg.train.batch_size,
        "seconds": seconds,
        "cpu_seconds": cpu_seconds,
        "s_per_step": seconds / cfg.train.num_steps,
        "best_val_loss": best,
        "threads": threads if threads is not None else torch.get_num_threads(),
    }
