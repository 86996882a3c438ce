"""The steps of the sweep, each a thin call into the project's packages.

Data (collected once per task and datasets root, identity-checked on every read):

- :func:`ensure_demos`: the task's pool of expert demonstrations, a Minari dataset whose id
  names everything that decides its contents (task, expert style, tactile mode, raw gel images
  or not, seed and pool size), collected under a file lock;
- :func:`ensure_inhand`: the task's tactile in-hand pose dataset (``collect_inhand``);
- :func:`ensure_estimator`: the tactile in-hand pose estimator trained on it (``train_ihp``),
  cached by the digest of its dataset and its training configuration.

Learning and acting:

- :func:`train_policy`: the Diffusion Policy baseline (``gromp_policies.diffusion``);
- :func:`run_trial`: one trial of one arm (policy, policy through ``GrOMPWrapper``, the hold
  control or the scripted expert), judged by ``env.unwrapped.check_success()`` after the
  policy horizon.

The stages live in :mod:`benchmarks.stage_base` (seeds, digests, reporting),
:mod:`benchmarks.stage_demos` and :mod:`benchmarks.stage_inhand`; this module holds the policy
and the trials and re-exports every stage's public names, so ``pipeline.X`` is the one place a
study looks a step up.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .config import TASK_ENV_IDS, ArmSpec, SweepConfig, resolve_arm
from .runner import run_episode
from .stage_base import (
    N_DIMS,
    TRACE_MAX_STEPS,
    WORKER_THREADS,
    Reporter,
    data_root,
    derive_seed,
    file_digest,
    physics_digest_for,
    quiet_reporter,
    realism_kwargs,
)
from .stage_demos import (
    DemoPool,
    demo_dataset_id,
    demo_identity,
    demos_need_tactile_rgb,
    ensure_demos,
    load_demos,
)
from .stage_inhand import (
    IHP_ROLLOUT_KINDS,
    EstimatorRecord,
    ensure_estimator,
    ensure_inhand,
    ensure_inhand_rollouts,
    estimator_for,
    ihp_config,
    inhand_env_kwargs,
    inhand_path,
    inhand_rollouts_seed,
    load_estimator,
)

__all__ = [
    "IHP_ROLLOUT_KINDS",
    "N_DIMS",
    "TRACE_MAX_STEPS",
    "WORKER_THREADS",
    "DemoPool",
    "EstimatorRecord",
    "HoldPolicy",
    "Reporter",
    "TrialOutcome",
    "attach_estimator",
    "data_root",
    "demo_dataset_id",
    "demo_identity",
    "demos_need_tactile_rgb",
    "derive_seed",
    "diffusion_config",
    "ensure_demos",
    "ensure_estimator",
    "ensure_inhand",
    "ensure_inhand_rollouts",
    "estimator_for",
    "expert_seed",
    "file_digest",
    "ihp_config",
    "inhand_env_kwargs",
    "inhand_path",
    "inhand_rollouts_seed",
    "load_demos",
    "load_estimator",
    "make_env",
    "physics_digest_for",
    "quiet_reporter",
    "realism_kwargs",
    "rollout",
    "run_trial",
    "train_policy",
    "wrapper_options",
]


# ------------------------------------------------------------------------ diffusion policy


def diffusion_config(config: SweepConfig, seed: int, progress: bool = False):
    """The :class:`DiffusionConfig` of the sweep's preset (CPU fallback for CUDA presets),
    with the sweep's in-hand input (``config.dp_inhand``) when it is not ``"none"``, its pose
    frame (``config.dp_frame``) and the
    sweep's executed actions per prediction (``config.actions_per_prediction``).

    Raises:
        ValueError: ``dp_inhand`` set but this ``gromp_policies.diffusion`` has no
            ``PolicyConfig.inhand_input``.
    """
    import dataclasses

    import torch

    from gromp_policies.diffusion import DiffusionConfig

    cfg = DiffusionConfig.preset(
        config.dp_profile,
        seed=seed,
        num_steps=config.dp_train_steps,
        progress=progress,
        num_threads=WORKER_THREADS,
    )
    if cfg.train.device.startswith("cuda") and not torch.cuda.is_available():
        cfg = cfg.with_train(device="cpu")
    preset_inhand = getattr(cfg.policy, "inhand_input", "none")
    if config.dp_inhand != preset_inhand:
        if not hasattr(cfg.policy, "inhand_input"):
            raise ValueError(
                f"dp_inhand={config.dp_inhand!r} needs PolicyConfig.inhand_input, which this "
                "installation's gromp_policies.diffusion does not have"
            )
        cfg = cfg.replace(policy=dataclasses.replace(cfg.policy, inhand_input=config.dp_inhand))
    dp_frame = config.dp_frame
    if dp_frame != getattr(cfg.policy, "action_frame", "tool"):
        if not hasattr(cfg.policy, "action_frame"):
            raise ValueError(
                f"dp_frame={dp_frame!r} needs PolicyConfig.action_frame, which this "
                "installation's gromp_policies.diffusion does not have"
            )
        cfg = cfg.with_policy(action_frame=dp_frame)
    if cfg.policy.n_action_steps != config.actions_per_prediction:  # the sweep's H_e rules
        cfg = cfg.with_policy(n_action_steps=config.actions_per_prediction)
    return cfg


def train_policy(
    episodes: list[dict],
    config: SweepConfig,
    seed: int,
    *,
    reporter: Reporter = quiet_reporter,
    estimator: Any = None,
):
    """Train the Diffusion Policy baseline of the configured preset on ``episodes``.

    A thin call into :func:`gromp_policies.diffusion.train_policy` with the preset's
    configuration (:func:`diffusion_config`); ``reporter`` gets the step and the training
    loss. With ``config.dp_inhand == "ihp"`` the estimator is passed as ``inhand=`` (its
    estimates over the demonstrations' gel images are training inputs, and it is attached to
    the policy). Cells run in parallel worker processes, so each trains on one CPU thread
    (which also makes a cell's numbers independent of the backend it ran on).
    """
    from gromp_policies.diffusion import train_policy as train

    cfg = diffusion_config(config, seed)
    total = cfg.train.num_steps
    every = max(1, total // 200)

    def callback(step: int, metrics: dict[str, float]) -> None:
        if step % every == 0 or step == total:
            reporter("train dp", step, total, loss=float(metrics.get("train_loss", np.nan)))

    if config.dp_inhand == "ihp":
        if estimator is None:
            raise ValueError("dp_inhand='ihp' trains on the in-hand estimator: pass estimator")
        return train(episodes, cfg, callback=callback, inhand=estimator)
    return train(episodes, cfg, callback=callback)


def attach_estimator(policy: Any, estimator: Any) -> None:
    """Give a policy that reads the in-hand pose estimate its estimator (``set_inhand``); the
    same instance drives the GrOMP wrapper of the trial, so the two share its filter."""
    if estimator is None:
        raise ValueError("the Diffusion Policy reads the in-hand estimate: pass estimator")
    policy.set_inhand(estimator)


# ------------------------------------------------------------------------------- rollouts


@dataclass
class TrialOutcome:
    """What one trial produced."""

    success: bool
    steps: int
    dim: int | None
    residual: np.ndarray  # (steps,) off-manifold residual of T_so at ``dim`` (if known)
    residual_by_dim: np.ndarray = field(default_factory=lambda: np.zeros((0, N_DIMS)))
    raw_action: list = field(default_factory=list)
    projected_action: list = field(default_factory=list)
    object_position: list = field(default_factory=list)
    inhand_se2: list = field(default_factory=list)  # true in-hand (y, z, theta): reset, steps

    def residual_at(self, dim: int) -> np.ndarray:
        """Off-manifold residual of the object pose over the trial, at dimension ``dim``."""
        return self.residual_by_dim[:, dim] if self.residual_by_dim.size else np.zeros(0)

    def trace(self) -> dict[str, Any]:
        """A JSON-serialisable trace for the report's plots."""
        n = TRACE_MAX_STEPS
        return {
            "dim": self.dim,
            "residual": self.residual[:n].tolist(),
            "residual_by_dim": self.residual_by_dim[:n].tolist(),
            "raw_action": np.asarray(self.raw_action[:n]).tolist(),
            "projected_action": np.asarray(self.projected_action[:n]).tolist(),
            "object_position": np.asarray(self.object_position[:n]).tolist(),
        }


def make_env(
    task: str, config: SweepConfig, tactile_rgb: bool | None = None, render_mode: str | None = None
):
    """The task's env as the sweep evaluates it (policy horizon as the time limit).

    ``tactile_rgb`` (default: whether some arm needs the estimator) adds the raw gel images;
    ``render_mode="rgb_array"`` renders frames (videos; the physics is the same).
    """
    import gymnasium as gym

    import gromp_envs  # noqa: F401  (registers the envs)

    if tactile_rgb is None:
        tactile_rgb = config.needs_estimator or demos_need_tactile_rgb(config)
    return gym.make(
        TASK_ENV_IDS[task],
        tactile=config.tactile,
        obs_tactile_rgb=bool(tactile_rgb),
        max_episode_steps=config.max_episode_steps,
        render_mode=render_mode,
        **realism_kwargs(config),
    )


class HoldPolicy:
    """The ``hold`` control: commands the tool pose of the reset (the env's reset target)
    at every step, so the hand keeps its handoff pose."""

    def __init__(self, env) -> None:
        self.env = env
        self._action: np.ndarray | None = None

    def reset(self) -> None:
        from gromp_policies.lie import matrix_to_pose9

        self._action = matrix_to_pose9(self.env.unwrapped.target_pose).astype(np.float32)

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        if self._action is None:
            raise RuntimeError("HoldPolicy.reset() must follow env.reset()")
        return self._action.copy(), state


def wrapper_options(arm: ArmSpec, config: SweepConfig) -> dict[str, Any]:
    """``GrOMPWrapper`` keywords of a GrOMP arm: the paper reads the in-hand pose at every step
    and never gates; the default GrOMP holds it over each executed chunk
    (``actions_per_prediction`` steps, as the Diffusion Policy holds its observation) and gates
    the directions the estimator reports as unresolved."""
    from gromp_policies.wrapper import DEFAULT_STD_GATE

    if arm.paper:
        return {"inhand_every": 1, "std_gate": None}
    return {"inhand_every": config.actions_per_prediction, "std_gate": DEFAULT_STD_GATE}


def expert_seed(seed: int) -> int:
    """Seed of the scripted expert in the trial with env seed ``seed``."""
    return int(np.random.SeedSequence([int(seed), 0x6578]).generate_state(1)[0])


def run_trial(
    task: str,
    arm: ArmSpec | str,
    config: SweepConfig,
    seed: int,
    *,
    policy: Any = None,
    manifold: Any = None,
    dim: int | None = None,
    estimator: Any = None,
    score_manifold: Any = None,
    video: str | os.PathLike | None = None,
) -> TrialOutcome:
    """Run one trial of ``arm`` from the env reset with ``seed`` and judge it as the paper does.

    Args:
        task: short task name.
        arm: the arm (or its name under ``config``).
        config: the sweep.
        seed: env reset seed, shared by every arm of the trial; also seeds torch (the
            diffusion noise), so the policy arms start from the same noise.
        policy: the cell's Diffusion Policy (policy arms).
        manifold: the task manifold GrOMP arms project onto.
        score_manifold: the manifold the object pose ``T_so`` is scored against at every
            step and dimension (``residual_by_dim``); default ``manifold``.
        dim: manifold dimension of a GrOMP arm.
        estimator: the in-hand pose estimator of an ``ihp`` arm (``reset()`` is called at the
            start of the trial when it has one).
        video: write the rollout (the task's default camera, after the reset and every step)
            to this MP4 file (needs moviepy, the ``[bench]`` extra).

    Returns:
        The outcome; ``success`` is the in-episode success or, after the policy horizon,
        ``env.unwrapped.check_success()`` (the task's gated success primitive).
    """
    import torch

    if isinstance(arm, str):
        arm = resolve_arm(arm, config)
    torch.set_num_threads(WORKER_THREADS)
    env = make_env(task, config, tactile_rgb=None, render_mode="rgb_array" if video else None)
    frames: list[np.ndarray] | None = [] if video else None
    try:
        if arm.gromp:
            from gromp_policies.wrapper import GrOMPWrapper

            inhand = "oracle" if arm.inhand == "oracle" else estimator
            if inhand is None:
                raise ValueError(f"arm {arm.name!r} runs on the in-hand estimator: pass estimator")
            env = GrOMPWrapper(
                env,
                manifold,
                dim=dim,
                inhand=inhand,
                frame=arm.frame,
                **wrapper_options(arm, config),
            )
        if estimator is not None and hasattr(estimator, "reset"):
            estimator.reset()
        if arm.controller == "policy":
            if policy is None:
                raise ValueError(f"arm {arm.name!r} needs the cell's policy")
            actor = policy
        elif arm.controller == "hold":
            actor = HoldPolicy(env)
        else:
            from gromp_envs.data import make_styled_expert

            actor = make_styled_expert(env, config.demo_style)
        out = TrialOutcome(success=False, steps=0, dim=dim, residual=np.zeros(0))
        scoring = manifold if score_manifold is None else score_manifold
        by_dim: list[np.ndarray] = []

        def record_inhand(info: dict) -> None:
            if "inhand_se2" in info:
                out.inhand_se2.append(np.asarray(info["inhand_se2"], dtype=np.float64).copy())

        def on_reset(obs: Any, info: dict) -> None:
            if frames is not None:
                frames.append(env.render())
            record_inhand(info)
            if arm.controller == "expert":
                actor.reset(seed=expert_seed(seed))
            else:
                actor.reset()

        def act(obs: Any, info: dict, first: bool) -> Any:
            if arm.controller == "expert":
                return actor.predict(obs, episode_start=first)[0]
            return actor.predict(obs)[0]

        def on_step(action: Any, obs: Any, reward: Any, term: bool, trunc: bool, info: dict):
            if frames is not None:
                frames.append(env.render())
            if scoring is not None:
                T_so = np.asarray(info["T_so"])
                by_dim.append(np.array([float(scoring.residual(T_so, d)) for d in range(N_DIMS)]))
            if "gromp" in info:
                out.raw_action.append(np.asarray(info["gromp"]["raw_action"], dtype=float))
                out.projected_action.append(
                    np.asarray(info["gromp"]["projected_action"], dtype=float)
                )
            else:
                out.raw_action.append(np.asarray(action, dtype=float))
                out.projected_action.append(np.asarray(action, dtype=float))
            out.object_position.append(np.asarray(info["T_so"])[:3, 3].copy())
            record_inhand(info)

        # The paper's success test runs after the policy horizon (release-and-fall, lift,
        # straight insertion primitive); an episode that already succeeded keeps its success.
        episode = run_episode(
            env,
            act,
            seed,
            prepare=lambda: torch.manual_seed(seed),
            on_reset=on_reset,
            on_step=on_step,
        )
        out.steps = episode.steps
        out.residual_by_dim = np.asarray(by_dim).reshape(-1, N_DIMS)
        out.residual = out.residual_at(dim) if dim is not None else np.zeros(0)
        out.success = episode.success
        if frames is not None:
            from gromp_envs.core.rendering import write_video

            write_video(frames, video, fps=env.metadata["render_fps"])
        return out
    finally:
        env.close()


def rollout(
    task: str,
    policy,
    config: SweepConfig,
    seed: int,
    manifold=None,
    dim: int | None = None,
    inhand: Any = None,
) -> TrialOutcome:
    """One trial of ``policy``: through ``GrOMPWrapper(env, manifold, dim=dim, inhand=inhand)``
    when ``inhand`` is set (``"oracle"`` or an estimator), else the policy alone."""
    if inhand is None:
        arm = resolve_arm("dp", config)
        estimator = None
    elif isinstance(inhand, str):
        arm = resolve_arm("gromp-oracle", config)
        estimator = None
    else:
        arm = ArmSpec("gromp", "GrOMP + DP (ihp)", "policy", True, "ihp")
        estimator = inhand
    return run_trial(
        task, arm, config, seed, policy=policy, manifold=manifold, dim=dim, estimator=estimator
    )
