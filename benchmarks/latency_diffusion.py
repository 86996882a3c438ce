"""Latency section ``diffusion`` of :mod:`benchmarks.latency` (a plugin module: torch stays out
of ``benchmarks.latency`` itself).

Run with ``python -m benchmarks.latency --section diffusion``. Figures: one ``predict_chunk``
(observation encoding + ``K / c = 10`` DDIM steps of the U-Net + unnormalisation) of the
``quick`` preset on one and two threads (goal: 20 ms on 2 cores), the per-env-step cost of
``predict`` (one chunk every 4 steps), a batch of 8 observations (vector envs), and the
``paper`` preset on CPU (it is sized for a GPU; no goal). Untrained weights: the cost does not
depend on them.

Training time of the quick profile is printed by ``python -m benchmarks.train_time``.
"""

from __future__ import annotations

import numpy as np

from .latency import LatencyConfig, Measurement, Timing, section, time_call

#: Per-chunk goal of the quick preset on CPU (seconds).
QUICK_CHUNK_GOAL_S = 20e-3


def _policy(profile: str, seed: int):
    import torch

    from gromp_policies.diffusion import DiffusionPolicy, PolicyNormalizer, get_profile
    from gromp_policies.testing import make_synthetic_episodes

    episodes = make_synthetic_episodes(2, length=16, seed=seed)
    torch.manual_seed(seed)
    policy = DiffusionPolicy(get_profile(profile).policy, PolicyNormalizer.fit(episodes)).eval()
    ep = episodes[0]
    obs = {"shear": ep["shear"][0], "proprio": ep["proprio"][0]}
    return policy, obs


@section("diffusion", "DiffusionPolicy.predict_chunk (8 poses, 10 DDIM steps), quick/paper")
def diffusion_section(cfg: LatencyConfig) -> list[Measurement]:
    import torch

    prev = torch.get_num_threads()
    out: list[Measurement] = []
    try:
        quick, obs = _policy("quick", cfg.seed)
        batch = {k: np.repeat(v[None], 8, axis=0) for k, v in obs.items()}
        for threads in (1, 2):
            torch.set_num_threads(threads)
            t = time_call(lambda: quick.predict_chunk(obs), cfg.repeats(50), warmup=3)
            out.append(
                Measurement(
                    f"quick chunk, {threads} thread{'s' if threads > 1 else ''}",
                    t,
                    goal_s=QUICK_CHUNK_GOAL_S,
                )
            )
        torch.set_num_threads(1)

        def four_steps():
            quick.reset()
            for _ in range(4):
                quick.predict(obs)

        t4 = time_call(four_steps, cfg.repeats(50), warmup=3)
        out.append(
            Measurement(
                "quick predict per env step",
                Timing(t4.wall / 4, t4.cpu / 4, t4.wall_min / 4),
                note="1 chunk per 4 steps, 1 thread",
            )
        )
        tb = time_call(lambda: quick.predict_chunk(batch), cfg.repeats(20), warmup=2)
        out.append(Measurement("quick chunk, batch of 8 obs", tb, note="1 thread, per call"))

        paper, obs_p = _policy("paper", cfg.seed)
        for threads in (1, 2):
            torch.set_num_threads(threads)
            t = time_call(lambda: paper.predict_chunk(obs_p), cfg.repeats(10), warmup=1)
            out.append(
                Measurement(
                    f"paper chunk, {threads} thread{'s' if threads > 1 else ''}",
                    t,
                    note="65 M params, GPU preset",
                )
            )
    finally:
        torch.set_num_threads(prev)
    return out
