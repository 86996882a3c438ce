"""The sweep's plan and its jobs: cells, seeds, the job graph, and what one job computes.

A *cell* is ``(task, replication, demo count)``; its trials share their seeds across arms
(:func:`trial_seed`). :func:`plan_jobs` builds the graph (per task the demonstrations and the
estimator, per cell a training, per cell and arm an evaluation chained to the same arm's
previous cell) and :func:`run_job` runs one job wherever a backend puts it
(:mod:`benchmarks.sweep_backends`). The driver is :func:`benchmarks.sweep.run_sweep`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .config import (
    TASK_ENV_IDS,
    ArmSpec,
    SweepConfig,
    resolve_arm,
)
from .pipeline import N_DIMS, derive_seed
from .stage_inhand import ensure_frame_part, frame_parts

#: Columns of ``results.csv``, in order.
RESULT_COLUMNS = (
    "task",
    "replication",
    "count",
    "trial",
    "seed",
    "arm",
    "success",
    "steps",
    "dim",
    "inhand",
    "upper_bound",
    "residual_mean",
    "residual_final",
    "manifold",
    "projection",
    "bandit_rule",
    "frame",
    "profile",
    "tactile",
    "judge_version",
    "demo_style",
    "dp_profile",
    "dp_inhand",
    "dp_frame",
    "realism",
)

#: Written into ``config.json``; a results directory of another format is refused.
RESULTS_FORMAT_VERSION = 2
#: Permission bits of result files: results are for everyone to read.
RESULT_FILE_MODE = 0o644


class SweepError(ValueError):
    """A sweep cannot run as asked (another configuration or changed data in ``--out``)."""


CELL_HINT = "remove it and rerun the same command to recompute it"


@dataclass(frozen=True)
class Cell:
    """One (task, replication, demo count) cell of the sweep."""

    task: str
    replication: int
    index: int
    count: int

    @property
    def key(self) -> str:
        return f"{self.task}_r{self.replication}_n{self.count:03d}"

    @property
    def chain(self) -> tuple[str, int]:
        return (self.task, self.replication)


def plan_cells(config: SweepConfig) -> list[Cell]:
    """All cells of the sweep, chain by chain, counts in increasing order."""
    return [
        Cell(task, rep, i, n)
        for task in config.tasks
        for rep in range(config.replications)
        for i, n in enumerate(config.demo_counts)
    ]


def demo_order(config: SweepConfig, task: str, replication: int) -> np.ndarray:
    """The replication's random order of the task's demonstration pool."""
    rng = np.random.default_rng(derive_seed(config, "order", task, replication))
    return rng.permutation(config.demo_pool)


def trial_seed(config: SweepConfig, cell: Cell, trial: int) -> int:
    """Env reset seed of a trial; every arm of the cell shares it, so outcomes pair up."""
    return derive_seed(config, "trial", cell.task, cell.replication, cell.count, trial)


# ------------------------------------------------------------------------------------ jobs


@dataclass(frozen=True)
class Job:
    """One unit of work.

    ``kind`` is ``"demos"`` (collect/check a task's demonstrations), ``"frames"`` (record or
    check one ``part`` of the estimator's frames, :func:`benchmarks.stage_inhand.frame_parts`),
    ``"ihp"`` (train the estimator on them), ``"train"`` (a cell's Diffusion Policy) or
    ``"eval"`` (one arm's trials in a cell).
    """

    kind: str
    task: str
    cell: Cell | None = None
    arm: str | None = None
    part: str | None = None

    @property
    def key(self) -> str:
        if self.kind in ("demos", "ihp"):
            return f"{self.kind}/{self.task}"
        if self.kind == "frames":
            return f"frames/{self.task}/{self.part}"
        assert self.cell is not None
        if self.kind == "train":
            return f"train/{self.cell.key}"
        return f"eval/{self.cell.key}/{self.arm}"

    @property
    def label(self) -> str:
        if self.cell is None:
            return f"{self.task} {self.kind}" + (f" {self.part}" if self.part else "")
        return self.cell.key + (f" {self.arm}" if self.arm else "")


def _arm_needs_estimator(config: SweepConfig, arm: str) -> bool:
    spec = resolve_arm(arm, config)
    return spec.needs_estimator or (spec.needs_policy and config.dp_inhand == "ihp")


def plan_jobs(config: SweepConfig) -> dict[str, tuple[Job, list[str]]]:
    """Every job of the sweep with the keys of the jobs it waits for (with
    ``config.dp_inhand == "ihp"`` the trainings and every policy arm wait for the estimator).
    """
    dp_inhand = config.dp_inhand
    jobs: dict[str, tuple[Job, list[str]]] = {}
    needs_ihp_task = config.needs_estimator
    for task in config.tasks:
        demos = Job("demos", task)
        jobs[demos.key] = (demos, [])
        if needs_ihp_task:
            parts = [Job("frames", task, part=p) for p in frame_parts(config)]
            for part in parts:
                jobs[part.key] = (part, [])
            ihp = Job("ihp", task)
            jobs[ihp.key] = (ihp, [p.key for p in parts])
    for cell in plan_cells(config):
        demos_key, ihp_key = f"demos/{cell.task}", f"ihp/{cell.task}"
        train = Job("train", cell.task, cell)
        if config.needs_policy:
            jobs[train.key] = (train, [demos_key] + ([ihp_key] if dp_inhand == "ihp" else []))
        for arm in config.arms:
            spec = resolve_arm(arm, config)
            deps = [demos_key]
            if spec.needs_policy:
                deps.append(train.key)
            if _arm_needs_estimator(config, arm):
                deps.append(ihp_key)
            if spec.gromp and cell.index > 0:
                prev = Cell(
                    cell.task, cell.replication, cell.index - 1, config.demo_counts[cell.index - 1]
                )
                deps.append(Job("eval", cell.task, prev, arm).key)
            job = Job("eval", cell.task, cell, arm)
            jobs[job.key] = (job, deps)
    return jobs


def job_priority(job: Job, config: SweepConfig) -> tuple:
    """Order among ready jobs: data first, then trainings, then the chained (GrOMP) arms,
    then the rest; earlier cells first within each."""
    if job.kind == "demos":
        return (0, 0, 0, job.task)
    if job.kind == "frames":  # the largest file (the handling sessions) first
        return (1, 0, frame_parts(config).index(job.part or ""), job.task)
    if job.kind == "ihp":
        return (1, 1, 0, job.task)
    assert job.cell is not None
    pos = (job.cell.index, job.cell.replication, job.task)
    if job.kind == "train":
        return (2, *pos)
    spec = resolve_arm(job.arm or "", config)
    rank = 3 if spec.gromp else (4 if spec.needs_policy else 5)
    return (rank, *pos, config.arms.index(job.arm))


#: Manifold on which every arm's object pose is scored (the residual columns): the paper's.
SCORING_VARIANT = "paper"


def fit_arm_manifold(
    trajectories: list[dict[str, np.ndarray]],
    variant: str,
    frame: str = "object",
    paper: bool = True,
    metadata: dict[str, Any] | None = None,
    fit_options: dict[str, Any] | None = None,
):
    """``TaskManifold.fit`` on pose trajectories (final poses included): the paper's method
    (``paper``) or the package's default projection and spin handling on ``variant``, changed by
    ``fit_options`` (e.g. ``{"tube_quantile": 0.0}``; not with ``paper``); the held-out coverage
    check is run separately where it is reported (:func:`_coverage_warning`)."""
    from gromp_policies.manifold import PAPER, TaskManifold

    if paper and fit_options:
        raise ValueError(f"the paper's method is exact: no fit options ({fit_options})")
    options = dict(PAPER, variant=variant) if paper else {"variant": variant, **(fit_options or {})}
    return TaskManifold.fit(
        list(trajectories), frame=frame, tolerance=None, metadata=metadata, **options
    )


def arm_bandit(prior, config: SweepConfig, spec: ArmSpec, seed: int):
    """The arm's bandit from its prior manifold: the paper's rule for ``gromp-paper``,
    ``config.bandit_rule`` otherwise."""
    q0 = 1.0 - np.asarray(prior.projection_loss(), dtype=np.float64)
    return bandit_from_prior(q0, config, spec.paper, seed)


def bandit_from_prior(q0, config: SweepConfig, paper: bool, seed: int):
    """:func:`arm_bandit` from the prior values ``Q_0 = 1 - L_proj`` themselves (what a
    study's summary records, so that its bandit runs can be replayed without the manifold)."""
    from gromp_policies.bandit import ManifoldBandit

    rule = "paper" if paper else config.bandit_rule
    kwargs: dict[str, Any] = {"trials_per_update": config.bandit_trials_per_update}
    if rule == "paper":
        kwargs.update(step_size=config.bandit_step_size, epsilon=config.bandit_epsilon)
    return ManifoldBandit.from_prior(q0, rule=rule, seed=seed, **kwargs)


def _coverage_warning(manifold) -> str | None:
    """The manifold's held-out coverage warning at its prior's dimension, if any."""
    message = manifold.coverage().warning(manifold.best_dim)
    return message or None


def _eval_arm(
    job: Job,
    config: SweepConfig,
    data_dir: str,
    inputs: dict[str, Any],
    policy: Any,
    reporter: Callable[..., None],
) -> dict[str, Any]:
    from gromp_policies.bandit import ManifoldBandit

    from . import pipeline

    cell, arm = job.cell, job.arm
    assert cell is not None and arm is not None
    spec = resolve_arm(arm, config)
    start = time.perf_counter()
    pool = pipeline.ensure_demos(
        cell.task, config, data_dir, expect_digest=inputs["demos"]["digest"]
    )
    order = demo_order(config, cell.task, cell.replication)
    trajectories = [pool.trajectories[i] for i in order[: cell.count]]
    # every arm's object pose is scored against the cell's paper manifold (object frame)
    meta = {"task": cell.task, "env_id": TASK_ENV_IDS[cell.task]}
    scoring = fit_arm_manifold(trajectories, SCORING_VARIANT, metadata=meta)

    estimator = None
    if inputs.get("estimator") is not None:
        estimator = pipeline.estimator_for(inputs["estimator"], cell.task, config, data_dir)
        if policy is not None and config.dp_inhand == "ihp":
            pipeline.attach_estimator(policy, estimator)
    if spec.needs_policy and policy is None:
        raise RuntimeError(f"{job.key}: the cell's policy was not passed")

    bandit = None
    prior_losses = None
    coverage = None
    manifold = scoring
    if spec.gromp:
        variant = spec.variant or config.manifold
        if not (spec.paper and (variant, spec.frame) == (SCORING_VARIANT, "object")):
            manifold = fit_arm_manifold(trajectories, variant, spec.frame, spec.paper, meta)
        coverage = _coverage_warning(manifold)
        if inputs.get("bandit_state") is None:
            prior = fit_arm_manifold(
                trajectories[: config.prior_demos], variant, spec.frame, spec.paper
            )
            prior_losses = [float(x) for x in prior.projection_loss()]
            bandit = arm_bandit(
                prior,
                config,
                spec,
                derive_seed(config, "bandit", cell.task, cell.replication, arm),
            )
        else:
            bandit = ManifoldBandit.from_state_dict(inputs["bandit_state"])

    trials: list[dict[str, Any]] = []
    trace = None
    wins = 0
    for trial in range(config.trials_per_count):
        reporter(f"rollout {arm}", trial, config.trials_per_count, success=wins)
        seed = trial_seed(config, cell, trial)
        dim = int(bandit.select()) if bandit is not None else None
        out = pipeline.run_trial(
            cell.task,
            spec,
            config,
            seed,
            policy=policy if spec.needs_policy else None,
            manifold=manifold,
            dim=dim,
            estimator=estimator if spec.needs_estimator or spec.needs_policy else None,
            score_manifold=scoring,  # every arm's object pose on the object-frame manifold
            video=inputs.get("video") if trial == 0 else None,
        )
        if bandit is not None:
            bandit.record(bool(out.success))
        res = out.residual_by_dim
        wins += int(out.success)
        trials.append(
            {
                "trial": trial,
                "seed": seed,
                "success": int(out.success),
                "steps": out.steps,
                "dim": -1 if dim is None else dim,
                "residual_mean": res.mean(0).tolist() if res.size else [0.0] * N_DIMS,
                "residual_final": res[-1].tolist() if res.size else [0.0] * N_DIMS,
            }
        )
        if trial == 0:
            trace = out.trace()
    reporter(f"rollout {arm}", config.trials_per_count, config.trials_per_count, success=wins)
    return {
        "arm": arm,
        "trials": trials,
        "best_dim": int(scoring.best_dim),
        "projection": manifold.projection if spec.gromp else "",
        "losses": [float(x) for x in scoring.projection_loss()],
        "prior_losses": prior_losses,
        "coverage_warning": coverage,
        "bandit_state": None if bandit is None else bandit.state_dict(),
        "bandit_history": None if bandit is None else np.asarray(bandit.history).tolist(),
        "trace": trace,
        "seconds": time.perf_counter() - start,
    }


def run_job(
    job: Job,
    config: SweepConfig,
    data_dir: str,
    inputs: dict[str, Any],
    policy: Any = None,
    reporter: Callable[..., None] | None = None,
) -> dict[str, Any]:
    """Run one job; pure in its inputs, so any worker (process pool, Ray, the driver) can.

    Args:
        job: what to do.
        config: the sweep.
        data_dir: datasets root (demonstrations, in-hand datasets, estimator cache).
        inputs: results of the jobs it waited for (``demos``: the pool's record with its
            digest; ``estimator``: the estimator record; ``bandit_state`` of the arm's
            previous cell).
        policy: the cell's trained Diffusion Policy (``eval`` jobs of policy arms).
        reporter: ``reporter(stage, n, total, **postfix)`` progress callback.

    Returns:
        A picklable dict (``train``: ``{"policy": DiffusionPolicy, "seconds"}``).
    """
    from . import pipeline

    report = reporter or pipeline.quiet_reporter
    start = time.perf_counter()
    if job.kind == "demos":
        pool = pipeline.ensure_demos(job.task, config, data_dir, reporter=report)
        return {"demos": pool.record(), "seconds": time.perf_counter() - start}
    if job.kind == "frames":
        path = ensure_frame_part(job.task, config, data_dir, job.part or "", reporter=report)
        return {"frames": str(path), "seconds": time.perf_counter() - start}
    if job.kind == "ihp":
        record = pipeline.ensure_estimator(job.task, config, data_dir, reporter=report)
        return {"estimator": record.record(), "seconds": time.perf_counter() - start}
    if job.kind == "train":
        cell = job.cell
        assert cell is not None
        report("load demos")
        pool = pipeline.ensure_demos(
            cell.task, config, data_dir, expect_digest=inputs["demos"]["digest"]
        )
        order = demo_order(config, cell.task, cell.replication)
        episodes = [pool.episodes[i] for i in order[: cell.count]]
        estimator = None
        if inputs.get("estimator") is not None:
            estimator = pipeline.estimator_for(inputs["estimator"], cell.task, config, data_dir)
        trained = pipeline.train_policy(
            episodes,
            config,
            seed=derive_seed(config, "train", cell.task, cell.replication, cell.count),
            reporter=report,
            estimator=estimator,
        )
        return {"policy": trained, "seconds": time.perf_counter() - start}
    if job.kind == "eval":
        return _eval_arm(job, config, data_dir, inputs, policy, report)
    raise ValueError(f"unknown job kind {job.kind!r}")
