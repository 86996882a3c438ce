"""Timing helpers of the Diffusion Policy baseline (used by ``benchmarks/``).

- :func:`chunk_latency`: wall time of one ``predict_chunk`` (observation encoding, ``K / c``
  DDIM steps of the U-Net, unnormalisation) for a preset, on CPU or GPU.
- :func:`train_time`: wall time of :func:`~gromp_policies.diffusion.train.train_policy` for a
  preset on synthetic demonstrations of the env's episode length.

Network weights do not change the compute, so latency is measured on an untrained policy.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch

from .config import get_profile
from .normalizer import PolicyNormalizer
from .policy import DiffusionPolicy
from .synthetic import make_synthetic_episodes
from .train import train_policy


def chunk_latency(
    profile: str = "quick",
    threads: int | None = 1,
    repeats: int = 30,
    warmup: int = 3,
    batch: int = 1,
    device: str = "cpu",
) -> dict[str, Any]:
    """Latency of one chunk prediction.

    Args:
        profile: preset name.
        threads: ``torch.set_num_threads`` for the measurement (``None``: unchanged); restored
            afterwards.
        repeats: timed calls.
        warmup: untimed calls first.
        batch: observations per call (vector envs).
        device: torch device.

    Returns:
        ``{"profile", "device", "threads", "batch", "ddim_steps", "params", "median_ms",
        "p90_ms", "min_ms"}``.
    """
    old_threads = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(threads)
    try:
        cfg = get_profile(profile).policy
        episodes = make_synthetic_episodes(2, length=16, seed=0)
        torch.manual_seed(0)
        policy = DiffusionPolicy(cfg, PolicyNormalizer.fit(episodes)).to(device).eval()
        ep = episodes[0]
        obs = {
            "shear": ep["shear"][:1].repeat(batch, 0),
            "proprio": ep["proprio"][:1].repeat(batch, 0),
        }
        for _ in range(warmup):
            policy.predict_chunk(obs)
        times = []
        for _ in range(repeats):
            if device.startswith("cuda"):
                torch.cuda.synchronize()
            t0 = time.perf_counter()
            policy.predict_chunk(obs)  # returns numpy: includes the device -> host copy
            times.append(time.perf_counter() - t0)
        ms = np.asarray(times) * 1e3
        return {
            "profile": profile,
            "device": device,
            "threads": torch.get_num_threads(),
            "batch": batch,
            "ddim_steps": cfg.noise.num_inference_steps,
            "params": sum(p.numel() for p in policy.parameters()),
            "median_ms": float(np.median(ms)),
            "p90_ms": float(np.percentile(ms, 90)),
            "min_ms": float(ms.min()),
        }
    finally:
        torch.set_num_threads(old_threads)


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
