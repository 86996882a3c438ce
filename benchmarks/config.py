"""Typed configuration of the paper's experiment (GrOMP vs Diffusion Policy as demos grow).

Three presets:

- ``paper``: the protocol of the paper's "Experiments and Results" — demonstration counts
  10, 20, 40, 60, 80, 100; 10 trials per count and method; 4 replications, each adding the
  demonstrations in a new random order; bandit prior from the first 10 demonstrations; K = 1,
  gamma = 0.025, epsilon = 0.1; at most 64 action predictions per trial. Sized for a GPU
  cluster (the paper-size diffusion network).
- ``quick``: the same protocol shrunk for a laptop CPU (fewer counts, trials and training steps,
  the CPU-sized network).
- ``tiny``: a miniature sweep for tests (seconds per cell, no statistical meaning).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from gromp_envs.data.schema import TASKS

#: Short task names used on the command line, mapped to registered env ids.
TASK_ENV_IDS: dict[str, str] = {name: task.env_id for name, task in TASKS.items()}


@dataclass(frozen=True)
class SweepConfig:
    """One benchmark sweep.

    Args:
        tasks: short task names (keys of :data:`TASK_ENV_IDS`).
        demo_counts: demonstration counts at which a policy is trained and evaluated, in order.
        trials_per_count: trials per count *and* method (DP and GrOMP run on the same seeds).
        replications: independent repetitions, each with its own random demonstration order.
        prior_demos: demonstrations used for the bandit prior ``Q0 = 1 - L_proj``.
        max_predictions: action predictions per trial (each executes ``actions_per_prediction``).
        actions_per_prediction: executed actions per predicted chunk (the paper's 4 of 8).
        bandit_step_size: gamma of the bandit's value update.
        bandit_epsilon: exploration probability of the epsilon-greedy selection.
        bandit_trials_per_update: K, trials between value updates.
        dp_profile: diffusion policy preset (``"quick"`` or ``"paper"``).
        dp_train_steps: overrides the preset's number of gradient steps when set.
        demo_pool: demonstrations collected per task (the largest count must fit).
        seed: master seed; every trial, order and training seed derives from it.
        tactile: tactile mode of the evaluation envs (``"flow"`` or ``"direct"``).
        inhand: ``"oracle"`` (the env's ground truth ``T_to``) or ``"ihp"`` (tactile estimator).
        ihp_dir: directory of a trained in-hand pose estimator, for ``inhand="ihp"``.
    """

    tasks: tuple[str, ...] = ("peg", "nut", "usb", "battery")
    demo_counts: tuple[int, ...] = (10, 20, 40, 60, 80, 100)
    trials_per_count: int = 10
    replications: int = 4
    prior_demos: int = 10
    max_predictions: int = 64
    actions_per_prediction: int = 4
    bandit_step_size: float = 0.025
    bandit_epsilon: float = 0.1
    bandit_trials_per_update: int = 1
    dp_profile: str = "paper"
    dp_train_steps: int | None = None
    demo_pool: int = 100
    seed: int = 0
    tactile: str = "flow"
    inhand: str = "oracle"
    ihp_dir: str | None = None

    def __post_init__(self) -> None:
        unknown = [t for t in self.tasks if t not in TASK_ENV_IDS]
        if unknown:
            raise ValueError(f"unknown task(s) {unknown}; choose from {sorted(TASK_ENV_IDS)}")
        if not self.demo_counts or list(self.demo_counts) != sorted(set(self.demo_counts)):
            raise ValueError(f"demo_counts must be strictly increasing, got {self.demo_counts}")
        if self.demo_counts[0] < 1 or self.demo_counts[-1] > self.demo_pool:
            raise ValueError(
                f"demo_counts {self.demo_counts} must lie in 1..demo_pool ({self.demo_pool})"
            )
        if not 1 <= self.prior_demos <= self.demo_counts[0]:
            raise ValueError(
                f"prior_demos ({self.prior_demos}) must be in 1..first demo count "
                f"({self.demo_counts[0]})"
            )
        for name in ("trials_per_count", "replications", "max_predictions"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.inhand not in ("oracle", "ihp"):
            raise ValueError(f"inhand must be 'oracle' or 'ihp', got {self.inhand!r}")
        if self.inhand == "ihp" and not self.ihp_dir:
            raise ValueError("inhand='ihp' needs ihp_dir, a trained estimator's directory")
        if self.tactile not in ("flow", "direct"):
            raise ValueError(f"tactile must be 'flow' or 'direct', got {self.tactile!r}")

    @property
    def max_episode_steps(self) -> int:
        """Env steps per trial: predictions times executed actions per prediction."""
        return self.max_predictions * self.actions_per_prediction

    def replace(self, **changes) -> SweepConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


PROFILES: dict[str, SweepConfig] = {
    "paper": SweepConfig(),
    "quick": SweepConfig(
        demo_counts=(10, 20),
        trials_per_count=10,
        replications=1,
        dp_profile="quick",
        demo_pool=20,
        tactile="direct",
    ),
    "tiny": SweepConfig(
        demo_counts=(2, 3),
        trials_per_count=1,
        replications=1,
        prior_demos=2,
        max_predictions=4,
        dp_profile="quick",
        dp_train_steps=4,
        demo_pool=3,
        tactile="direct",
    ),
}


def profile(name: str, **overrides) -> SweepConfig:
    """The named preset with ``overrides`` applied (``None`` values are ignored)."""
    if name not in PROFILES:
        raise ValueError(f"unknown profile {name!r}; choose from {sorted(PROFILES)}")
    changes = {k: v for k, v in overrides.items() if v is not None}
    return PROFILES[name].replace(**changes) if changes else PROFILES[name]
