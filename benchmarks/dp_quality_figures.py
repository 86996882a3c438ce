"""The DP quality benchmark's measurements: offline chunk error and closed-loop trials.

:func:`offline_figures` scores the policy's sampled chunks against held-out demonstrations
(with the "repeat the current pose" baseline, the sample spread and the estimator's error);
:func:`rollout` runs one judged closed-loop trial and :func:`closed_loop` runs all the seeds and
turns them into the success rate, its Wilson interval and the jitter of the commands.

Part of :mod:`benchmarks.dp_quality` (which re-exports every name).
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from .stats import rate_interval


# ---------------------------------------------------------------------------- offline
def offline_figures(
    policy, episodes: list[dict], estimator: Any, seed: int, spread_samples: int
) -> dict[str, float]:
    """Held-out chunk error of the policy and of "repeat the current pose", sample spread,
    the expert's jitter and the estimator's error on the held-out frames."""
    import torch

    from gromp_policies.diffusion import (
        chunk_errors,
        command_jitter,
        sample_spread,
        with_inhand_inputs,
    )
    from gromp_policies.diffusion.dataset import action_chunk, observation_indices

    pc = policy.config
    eps = with_inhand_inputs(episodes, pc.inhand_input, estimator)
    keys = ["shear", "proprio"] + (["inhand"] if pc.inhand_dim else [])
    windows: dict[str, list] = {k: [] for k in keys}
    targets, repeat = [], []
    for ep in eps:
        T = len(ep["action"])
        for t in range(0, T, pc.n_action_steps):
            w = observation_indices(t, pc.n_obs_steps)
            for k in keys:
                windows[k].append(np.asarray(ep[k], dtype=np.float32)[w])
            targets.append(action_chunk(np.asarray(ep["action"]), t, pc.horizon))
            repeat.append(np.repeat(np.asarray(ep["proprio"])[t][None], pc.horizon, axis=0))
    obs = {k: torch.from_numpy(np.stack(v)) for k, v in windows.items()}
    target = np.stack(targets)
    gen = torch.Generator().manual_seed(seed)
    samples = [policy.predict_action(obs, gen)["action_pred"].numpy()]
    for _ in range(spread_samples - 1):
        samples.append(policy.predict_action(obs, gen)["action_pred"].numpy())
    pos, rot = chunk_errors(samples[0], target)
    rpos, rrot = chunk_errors(np.stack(repeat), target)
    out = {
        "offline_pairs": int(len(target)),
        "offline_mm": float(pos.mean()),
        "offline_deg": float(rot.mean()),
        "offline_final_mm": float(
            np.linalg.norm(samples[0][:, -1, :3] - target[:, -1, :3], axis=-1).mean() * 1e3
        ),
        "repeat_mm": float(rpos.mean()),
        "repeat_deg": float(rrot.mean()),
    }
    if spread_samples >= 2:
        out["spread_mm"], out["spread_xy_mm"] = sample_spread(np.stack(samples))
    jit = np.concatenate([command_jitter(np.asarray(ep["action"])[:, :3]) for ep in episodes])
    out["expert_jitter_mm"] = float(np.sqrt(np.mean(jit**2))) if jit.size else 0.0
    if pc.inhand_input == "ihp":
        est = np.concatenate([ep["inhand"] for ep in eps])
        gt = np.concatenate([ep["inhand_se2"] for ep in eps])
        err = np.abs(est - gt).mean(axis=0)
        out["ihp_mae_y_mm"] = float(err[0] * 1e3)
        out["ihp_mae_z_mm"] = float(err[1] * 1e3)
        out["ihp_mae_theta_deg"] = float(np.degrees(err[2]))
    return out


# ---------------------------------------------------------------------------- closed loop
def rollout(
    policy, env, seed: int, max_steps: int, deterministic: bool | None = None
) -> dict[str, Any]:
    """One closed-loop trial, judged by ``env.unwrapped.check_success()`` at its end.

    ``deterministic`` is passed to ``policy.predict`` (``None``: the policy's
    ``config.noise.sample_noise``; fresh noise is seeded by the trial seed)."""
    from .runner import run_episode

    commands: list[np.ndarray] = []

    def prepare() -> None:
        policy.reset()
        policy.seed(seed)

    def act(obs: Any, info: dict, first: bool) -> Any:
        action, _ = policy.predict(obs, info=info, deterministic=deterministic)
        commands.append(np.asarray(action, dtype=np.float64)[:3].copy())
        return action

    ep = run_episode(env, act, seed, prepare=prepare, max_steps=max_steps)
    success, steps, lost = ep.success, ep.steps, ep.object_lost
    return {
        "seed": seed,
        "success": success,
        "steps": steps,
        "object_lost": lost,
        "commands": np.asarray(commands).reshape(-1, 3),
    }


def closed_loop(policy, args: argparse.Namespace) -> dict[str, Any]:
    import gymnasium as gym

    import gromp_envs  # noqa: F401
    from gromp_envs.data import get_task
    from gromp_policies.diffusion import command_jitter, step_lengths

    env = gym.make(
        get_task(args.task).env_id,
        tactile=args.tactile,
        obs_tactile_rgb=args.inhand == "ihp",
        max_episode_steps=args.max_steps,
        realism=args.realism,
    )
    policy.check_env(env)
    trials = []
    try:
        for i in range(args.seeds):
            r = rollout(policy, env, args.seed_base + i, args.max_steps)
            trials.append(r)
            if args.verbose:
                print(f"  seed {r['seed']}: success {r['success']}, {r['steps']} steps")
    finally:
        env.close()
    jit = np.concatenate([command_jitter(t["commands"]) for t in trials])
    steps = np.concatenate([step_lengths(t["commands"]) for t in trials])
    wins = sum(t["success"] for t in trials)
    lo, hi = rate_interval(wins, len(trials))
    from gromp_envs.core import base

    return {
        "trials": len(trials),
        "successes": int(wins),
        "success": wins / len(trials),
        "wilson_low": lo,
        "wilson_high": hi,
        "seeds": [t["seed"] for t in trials],
        "per_seed_success": [bool(t["success"]) for t in trials],
        "object_lost": int(sum(t["object_lost"] for t in trials)),
        "mean_steps": float(np.mean([t["steps"] for t in trials])),
        "jitter_mm": float(np.sqrt(np.mean(jit**2))) if jit.size else 0.0,
        "jitter_p95_mm": float(np.percentile(jit, 95)) if jit.size else 0.0,
        "jitter_max_mm": float(jit.max()) if jit.size else 0.0,
        "step_mm": float(steps.mean()) if steps.size else 0.0,
        "judge_version": getattr(base, "JUDGE_VERSION", None),
        "sample_noise": policy.config.noise.sample_noise,
        "noise_correlation": policy.config.noise.noise_correlation,
        "blend_steps": policy.config.blend_steps,
    }
