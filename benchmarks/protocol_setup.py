"""What a protocol-style study runs on: one sweep cell's configuration, its demonstrations,
estimator, Diffusion Policy and task manifolds, outside the sweep.

The bandit protocol (:mod:`benchmarks.bandit_protocol`) and the closed-loop in-hand study
(:mod:`benchmarks.inhand_closed_loop`) run single trials of one trained policy with the sweep's
trial function; :func:`protocol_config` is the sweep configuration of such a study (a sweep
profile reduced to one task and one demonstration count, in one of the two settings of
:data:`SETTINGS`, at a realism rung) and :func:`protocol_setup` builds, or loads, what its
trials need from the sweep's own stages (the same data folder a sweep uses is reused).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: The two settings of the headline table: ``ours`` (the quick profile's object-frame DP on the
#: tactile estimate, clean demonstrations) and ``paper`` (the paper's DP on shear and
#: proprioception in the tool frame, kinesthetic demonstrations).
SETTINGS = {
    "ours": {},
    "paper": {"dp_inhand": "none", "demo_style": "kinesthetic"},
}


def protocol_config(
    task: str,
    setting: str,
    demos: int,
    trials: int,
    seed: int,
    profile_name: str = "quick",
    realism: str = "ideal",
    ihp_wide_sessions: int = 0,
):
    """The sweep configuration of the protocol (a sweep profile, one cell of ``demos``;
    ``ihp_wide_sessions``: that of :class:`~benchmarks.config.SweepConfig`, for the
    estimator)."""
    from .config import profile

    if setting not in SETTINGS:
        raise ValueError(f"unknown setting {setting!r}; choose from {sorted(SETTINGS)}")
    return profile(
        profile_name,
        tasks=(task,),
        demo_counts=(demos,),
        demo_pool=demos,
        prior_demos=min(10, demos),
        trials_per_count=trials,
        seed=seed,
        arms=("dp", "gromp"),
        realism=realism,
        ihp_wide_sessions=ihp_wide_sessions,
        **SETTINGS[setting],
    )


@dataclass
class ProtocolSetup:
    """What the protocol's trials run on (:func:`protocol_setup`)."""

    policy: Any
    estimator: Any
    spec: Any
    manifold: Any
    prior: Any
    paper: bool
    estimator_digest: str | None = None


def protocol_setup(
    config: Any,
    task: str,
    method: str,
    fit_options: dict[str, Any],
    dp: str | None,
    data_dir: str,
    policy_dir: Path | None = None,
    log: Any = print,
) -> ProtocolSetup:
    """The demonstrations, estimator, policy and manifolds of one protocol configuration.

    The Diffusion Policy is loaded from ``dp`` (a saved policy or a sweep's kept cell), else from
    ``policy_dir`` if one is saved there, else trained on the demonstrations and saved there
    (``policy_dir=None`` refuses to train). The task manifold of the arm (``method`` ``"paper"``:
    the paper's exactly; ``"default"``: the package's with ``fit_options``) is fitted on every
    demonstration, the bandit's prior on the first ``config.prior_demos``.

    Raises:
        ValueError: no ``dp`` and no ``policy_dir`` to train into.
    """
    from gromp_policies.diffusion import DiffusionPolicy

    from . import pipeline
    from .config import TASK_ENV_IDS, resolve_arm
    from .sweep_jobs import derive_seed, fit_arm_manifold

    pool = pipeline.ensure_demos(task, config, data_dir)
    estimator = estimator_digest = None
    if config.needs_estimator:
        rec = pipeline.ensure_estimator(task, config, data_dir)
        estimator = pipeline.estimator_for(rec.record(), task, config, data_dir)
        estimator_digest = rec.digest
    if dp:
        from .inhand_eval import resolve_policy_dir

        policy = DiffusionPolicy.load(resolve_policy_dir(dp))
    elif policy_dir is not None and (policy_dir / "config.json").is_file():
        policy = DiffusionPolicy.load(policy_dir)
    elif policy_dir is None:
        raise ValueError("no Diffusion Policy given: name a saved one (a sweep's kept cell)")
    else:
        t0 = time.perf_counter()
        policy = pipeline.train_policy(
            list(pool.episodes),
            config,
            seed=derive_seed(config, "train", task, 0, config.demo_counts[0]),
            estimator=estimator,
        )
        policy.save(policy_dir)
        log(f"trained the DP in {time.perf_counter() - t0:.0f} s")
    if config.dp_inhand == "ihp":
        pipeline.attach_estimator(policy, estimator)
    paper = method == "paper"
    spec = resolve_arm("gromp-paper" if paper else "gromp", config)
    meta_task = {"task": task, "env_id": TASK_ENV_IDS[task]}
    trajectories = list(pool.trajectories)
    manifold = fit_arm_manifold(trajectories, spec.variant, "object", paper, meta_task, fit_options)
    prior = fit_arm_manifold(
        trajectories[: config.prior_demos], spec.variant, "object", paper, None, fit_options
    )
    return ProtocolSetup(policy, estimator, spec, manifold, prior, paper, estimator_digest)
