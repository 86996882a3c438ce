"""The paper's experiment: GrOMP + Diffusion Policy vs vanilla Diffusion Policy as demos grow.

Usage::

    python -m benchmarks.sweep --profile quick --tasks peg --out outputs/sweep-quick
    python -m benchmarks.sweep --profile paper --ray-address auto --out outputs/sweep-paper

A *cell* is ``(task, replication, demo count)``: a Diffusion Policy is trained on the first
``count`` demonstrations of the replication's random order, the task manifold is fitted on the
same demonstrations, and every *arm* runs ``trials_per_count`` trials **on the same seeds**
(trial ``i`` of every arm starts from the same env reset): ``dp`` (the policy alone), ``gromp``
(the policy through ``GrOMPWrapper`` with the package's default GrOMP, on the tactile in-hand
pose estimator by default), ``gromp-paper`` (the paper's GrOMP exactly: its PGA, hard
projection and bandit), ``gromp-oracle`` (the default GrOMP on the simulator's true in-hand
pose: an upper bound), and the controls
``hold`` (the hand keeps its reset pose; it must score 0) and ``expert`` (the scripted expert:
the ceiling). ``--arms`` selects a subset. Each GrOMP arm has its own bandit choosing the
manifold dimension, created from the first ``prior_demos`` demonstrations (``Q0 = 1 -
L_proj``) and carried from cell to cell within a replication.

Only the GrOMP arms chain (their bandit state); so the work is a graph of *jobs*: per task
the demonstrations and the in-hand estimator (collected / trained once, identity-checked);
per cell a training job; per cell and arm an evaluation job, which waits for the cell's
policy and, for a GrOMP arm, for the same arm's previous cell. A local process pool (or Ray
with ``--ray-address``) runs whatever is ready, so the trainings of a chain's cells run in
parallel with the rollouts of earlier cells.

Outputs under ``--out``: ``cells/<key>.json`` (one per finished cell: trial rows of every
arm, each GrOMP arm's bandit state and history, projection-loss priors, rollout traces),
``results.csv`` (every trial of every arm as a row, with its provenance), ``data.json`` (the
datasets and estimators used, with digests) and ``config.json``. A rerun with the same ``--out``
skips finished work (cells, single arms of a cell, trained policies), so a killed sweep resumes
where it stopped; another configuration, judge version or changed data is refused.

Size: the paper's protocol end to end (plan, seeds, arms, resumable execution, results format).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import multiprocessing
import os
import queue as queue_mod
import shutil
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from gromp_envs.atomic_files import atomic_write_bytes, atomic_write_json, read_json
from gromp_envs.configuration import add_set_argument, apply_assignments
from gromp_envs.layout import TACTILE_MODES

from .config import (
    BASE_ARMS,
    PROFILES,
    TASK_ENV_IDS,
    ArmSpec,
    SweepConfig,
    profile,
    resolve_arm,
)
from .pipeline import N_DIMS, WORKER_THREADS, derive_seed
from .provenance import run_provenance

__all__ = [
    "RESULT_COLUMNS",
    "Cell",
    "Job",
    "SweepError",
    "demo_order",
    "derive_seed",
    "main",
    "plan_cells",
    "plan_jobs",
    "run_job",
    "run_sweep",
    "trial_seed",
]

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


_CELL_HINT = "remove it and rerun the same command to recompute it"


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

    ``kind`` is ``"demos"`` (collect/check a task's demonstrations), ``"ihp"`` (collect the
    in-hand dataset and train the estimator), ``"train"`` (a cell's Diffusion Policy) or
    ``"eval"`` (one arm's trials in a cell).
    """

    kind: str
    task: str
    cell: Cell | None = None
    arm: str | None = None

    @property
    def key(self) -> str:
        if self.kind in ("demos", "ihp"):
            return f"{self.kind}/{self.task}"
        assert self.cell is not None
        if self.kind == "train":
            return f"train/{self.cell.key}"
        return f"eval/{self.cell.key}/{self.arm}"

    @property
    def label(self) -> str:
        if self.cell is None:
            return f"{self.task} {self.kind}"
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
            ihp = Job("ihp", task)
            jobs[ihp.key] = (ihp, [])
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


def _priority(job: Job, config: SweepConfig) -> tuple:
    """Order among ready jobs: data first, then trainings, then the chained (GrOMP) arms,
    then the rest; earlier cells first within each."""
    if job.kind == "demos":
        return (0, 0, 0, job.task)
    if job.kind == "ihp":
        return (1, 0, 0, job.task)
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
):
    """``TaskManifold.fit`` on pose trajectories (final poses included): the paper's method
    (``paper``) or the package's default projection and spin handling on ``variant``; the
    held-out coverage check is run separately where it is reported (:func:`_coverage_warning`)."""
    from gromp_policies.manifold import PAPER, TaskManifold

    options = dict(PAPER, variant=variant) if paper else {"variant": variant}
    return TaskManifold.fit(
        list(trajectories), frame=frame, tolerance=None, metadata=metadata, **options
    )


def arm_bandit(prior, config: SweepConfig, spec: ArmSpec, seed: int):
    """The arm's bandit from its prior manifold: the paper's rule for ``gromp-paper``,
    ``config.bandit_rule`` otherwise."""
    from gromp_policies.bandit import ManifoldBandit

    rule = "paper" if spec.paper else config.bandit_rule
    kwargs: dict[str, Any] = {"trials_per_update": config.bandit_trials_per_update}
    if rule == "paper":
        kwargs.update(step_size=config.bandit_step_size, epsilon=config.bandit_epsilon)
    return ManifoldBandit.from_manifold(prior, rule=rule, seed=seed, **kwargs)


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


# --------------------------------------------------------------------------------- workers

_PROGRESS_QUEUE: Any = None


def _watch_parent(parent_pid: int) -> None:
    """Exit the worker as soon as the driver is gone (re-parented process)."""
    while True:
        if os.getppid() != parent_pid:
            os._exit(3)
        time.sleep(0.25)


def _init_worker(parent_pid: int, progress_queue: Any) -> None:
    global _PROGRESS_QUEUE
    _PROGRESS_QUEUE = progress_queue
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()


def _pool_run(job: Job, config: SweepConfig, data_dir: str, inputs: dict, policy: Any) -> dict:
    q = _PROGRESS_QUEUE
    last = [0.0]

    def reporter(stage: str, n: int | None = None, total: int | None = None, **postfix) -> None:
        now = time.monotonic()
        if q is None or (now - last[0] < 0.2 and n is not None and n != total):
            return
        last[0] = now
        with contextlib.suppress(Exception):
            q.put_nowait((job.key, stage, n, total, postfix))

    return run_job(job, config, data_dir, inputs, policy, reporter)


class _Deferred:
    """A job submitted to the inline backend (run when waited for)."""

    def __init__(self, args: tuple) -> None:
        self.args = args
        self.outcome: dict | None = None


class _Inline:
    """One worker: jobs run in the driver process when waited for."""

    def __init__(self, reporter_for: Callable[[Job], Callable[..., None]]) -> None:
        self.reporter_for = reporter_for

    def submit(self, job, config, data_dir, inputs, policy) -> _Deferred:
        return _Deferred((job, config, data_dir, inputs, policy))

    def wait(self, handles, timeout):
        handle = next(iter(handles))  # oldest first
        handle.outcome = run_job(*handle.args, self.reporter_for(handle.args[0]))
        return [handle]

    @staticmethod
    def result(handle: _Deferred) -> dict:
        assert handle.outcome is not None
        return handle.outcome

    def progress(self) -> list:
        return []

    def put(self, obj):
        return obj

    def close(self, abort: bool = False, pending: list | None = None) -> None:
        pass


class _LocalPool:
    """A process pool over the machine's cores ("spawn" workers, one torch thread each).

    Workers watch the driver and exit within a fraction of a second when it dies; an
    interrupted driver terminates them.
    """

    def __init__(self, workers: int) -> None:
        # "spawn": forked workers inherit torch's and OpenCV's thread pools, which can deadlock
        ctx = multiprocessing.get_context("spawn")
        self.queue = ctx.Queue()
        self.pool = ProcessPoolExecutor(
            max_workers=workers,
            mp_context=ctx,
            initializer=_init_worker,
            initargs=(os.getpid(), self.queue),
        )

    def submit(self, job, config, data_dir, inputs, policy) -> Future:
        return self.pool.submit(_pool_run, job, config, data_dir, inputs, policy)

    def wait(self, handles, timeout):
        done, _ = wait(list(handles), timeout=timeout, return_when=FIRST_COMPLETED)
        return done

    @staticmethod
    def result(handle: Future) -> dict:
        return handle.result()

    def progress(self) -> list:
        out = []
        while True:
            try:
                out.append(self.queue.get_nowait())
            except (queue_mod.Empty, OSError, ValueError):
                return out

    def put(self, obj):
        return obj

    def close(self, abort: bool = False, pending: list | None = None) -> None:
        if abort:
            for proc in list(getattr(self.pool, "_processes", {}).values()):
                with contextlib.suppress(Exception):
                    proc.terminate()
        self.pool.shutdown(wait=not abort, cancel_futures=True)


def gpu_preset(config: SweepConfig) -> bool:
    """Whether the sweep's Diffusion Policy preset trains on CUDA (the ``paper`` preset)."""
    from gromp_policies.diffusion import DiffusionConfig

    return str(DiffusionConfig.preset(config.dp_profile).train.device).startswith("cuda")


class _RayBackend:
    """Jobs as Ray tasks (one CPU each; a Diffusion Policy training asks for one GPU as well
    when the cluster has GPUs and the preset trains on CUDA); a dead driver's tasks are killed
    by Ray."""

    def __init__(self, address: str, num_cpus: int | None) -> None:
        import ray

        self.ray = ray
        if not ray.is_initialized():
            if address == "local":
                ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
            else:
                ray.init(address=address, log_to_driver=False)
        self.remote = ray.remote(num_cpus=1, max_retries=0)(run_job)
        self.gpus = int(self.ray.cluster_resources().get("GPU", 0))

    def resources(self, job, config) -> dict[str, float]:
        """What ``job`` asks Ray for: one CPU, and one GPU for a training on a CUDA preset
        when the cluster has one (Ray then places it on a GPU node and sets
        ``CUDA_VISIBLE_DEVICES``; the trainer falls back to the CPU where CUDA is absent)."""
        out = {"num_cpus": 1.0}
        if job.kind == "train" and self.gpus > 0 and gpu_preset(config):
            out["num_gpus"] = 1.0
        return out

    def submit(self, job, config, data_dir, inputs, policy):
        return self.remote.options(**self.resources(job, config)).remote(
            job, config, data_dir, inputs, policy
        )

    def wait(self, handles, timeout):
        done, _ = self.ray.wait(list(handles), num_returns=1, timeout=timeout)
        return done

    def result(self, handle) -> dict:
        return self.ray.get(handle)

    def progress(self) -> list:
        return []

    def put(self, obj):
        return self.ray.put(obj)

    def cpus(self) -> int:
        return max(1, int(self.ray.cluster_resources().get("CPU", 1)))

    def close(self, abort: bool = False, pending: list | None = None) -> None:
        if abort:
            for ref in pending or []:
                with contextlib.suppress(Exception):
                    self.ray.cancel(ref, force=True)


class _Display:
    """The cells bar plus one bar per running job (stage, step, loss or successes)."""

    def __init__(self, total: int, initial: int, enabled: bool) -> None:
        self.enabled = enabled
        self.cells = tqdm(
            total=total, initial=initial, desc="cells", unit="cell", disable=not enabled
        )
        self.bars: dict[str, tqdm] = {}
        self.labels: dict[str, str] = {}
        self.stages: dict[str, str] = {}
        self._free: list[int] = []
        self._next = 1

    def start(self, job: Job) -> None:
        pos = self._free.pop(0) if self._free else self._next
        if pos == self._next:
            self._next += 1
        self.labels[job.key] = job.label
        self.stages[job.key] = job.kind
        self.bars[job.key] = tqdm(
            total=None,
            desc=f"{job.label} {job.kind}",
            position=pos,
            leave=False,
            disable=not self.enabled,
            bar_format="{desc}: {n_fmt}/{total_fmt} {bar} {elapsed}<{remaining}{postfix}",
        )
        self._summary()

    def update(self, key: str, stage: str, n, total, postfix: dict) -> None:
        bar = self.bars.get(key)
        if bar is None:
            return
        self.stages[key] = stage
        bar.set_description_str(f"{self.labels[key]} {stage}", refresh=False)
        if total is not None and bar.total != total:
            bar.reset(total=total)
        if n is not None:
            bar.n = n
        bar.set_postfix(
            {k: (f"{v:.4f}" if isinstance(v, float) else v) for k, v in postfix.items()},
            refresh=False,
        )
        bar.refresh()
        self._summary()

    def reporter(self, job: Job) -> Callable[..., None]:
        def report(stage, n=None, total=None, **postfix):
            self.update(job.key, stage, n, total, postfix)

        return report

    def finish(self, job: Job) -> None:
        bar = self.bars.pop(job.key, None)
        if bar is not None:
            pos = abs(int(getattr(bar, "pos", 0) or 0))
            bar.close()
            if pos > 0:
                self._free.append(pos)
                self._free.sort()
        self.labels.pop(job.key, None)
        self.stages.pop(job.key, None)
        self._summary()

    def _summary(self) -> None:
        running = ", ".join(f"{self.labels[k]}: {self.stages[k]}" for k in self.bars)
        self.cells.set_postfix_str(running[:120], refresh=True)

    def cell_done(self, key: str, seconds: float) -> None:
        self.cells.update(1)

    def close(self) -> None:
        for bar in self.bars.values():
            bar.close()
        self.cells.close()


# ------------------------------------------------------------------------------ results


def _write_json(path: Path, obj: Any) -> None:
    atomic_write_json(path, obj, mode=RESULT_FILE_MODE)


def _run_record(config: SweepConfig) -> dict[str, Any]:
    from gromp_envs.data import judge_version

    record = {
        "format_version": RESULTS_FORMAT_VERSION,
        "judge_version": judge_version(),
        "config": config.to_dict(),
    }
    return json.loads(json.dumps(record))  # JSON turns tuples into lists: compare serialised


def check_or_write_config(out_dir: Path, config: SweepConfig) -> None:
    """Write ``out_dir/config.json`` or, when it exists, refuse a different configuration."""
    path = out_dir / "config.json"
    record = _run_record(config)
    if path.exists():
        try:
            old = read_json(path, "sweep configuration", "remove it or use another --out")
        except ValueError as err:
            raise SweepError(str(err)) from None
        if old != record:
            diff = _dict_diff(old, record)
            raise SweepError(
                f"{out_dir} holds results of another configuration ({diff}); use another --out "
                "or remove it"
            )
    else:
        _write_json(path, record)


def _dict_diff(old: dict, new: dict, prefix: str = "") -> str:
    parts = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k), new.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            sub = _dict_diff(a, b, f"{prefix}{k}.")
            if sub:
                parts.append(sub)
        elif a != b:
            parts.append(f"{prefix}{k}: {a!r} there, {b!r} now")
    return "; ".join(parts)


def _check_data_record(out_dir: Path, task: str, name: str, record: dict) -> None:
    """Record the data a task's results rest on; refuse a resume on other data."""
    path = out_dir / "data.json"
    data = read_json(path, "data record", "remove it or use another --out") if path.exists() else {}
    comparable = {k: v for k, v in record.items() if k not in ("path", "dataset")}
    old = data.get(task, {}).get(name)
    if old is not None:
        old_cmp = {k: v for k, v in old.items() if k not in ("path", "dataset")}
        if old_cmp != json.loads(json.dumps(comparable)):
            raise SweepError(
                f"the {name} of task {task!r} differ from those this sweep's results were "
                f"computed on ({_dict_diff(old_cmp, comparable)}); use another --out"
            )
        return
    data.setdefault(task, {})[name] = record
    _write_json(path, data)


def _scoring_dim(trials_by_arm: dict[str, dict], arm: str, trial: int, best_dim: int) -> int:
    """Dimension at which an arm's residual is reported: a GrOMP arm's own; for the others
    the ``gromp`` arm's on the same seed when it ran, else the manifold's best prior."""
    own = trials_by_arm[arm]["trials"][trial]["dim"]
    if own >= 0:
        return own
    gromp = trials_by_arm.get("gromp")
    if gromp is not None:
        return gromp["trials"][trial]["dim"]
    return best_dim


def assemble_cell(cell: Cell, config: SweepConfig, arms: dict[str, dict]) -> dict[str, Any]:
    """The cell's file: every arm's trial rows (with provenance) and per-arm state."""
    from gromp_envs.data import judge_version

    rows = []
    judge = judge_version()
    for arm in config.arms:
        spec = resolve_arm(arm, config)
        result = arms[arm]
        for t in result["trials"]:
            d = _scoring_dim(arms, arm, t["trial"], result["best_dim"])
            rows.append(
                {
                    "task": cell.task,
                    "replication": cell.replication,
                    "count": cell.count,
                    "trial": t["trial"],
                    "seed": t["seed"],
                    "arm": arm,
                    "success": t["success"],
                    "steps": t["steps"],
                    "dim": t["dim"],
                    "inhand": spec.source
                    if spec.gromp or not spec.needs_policy
                    else config.dp_inhand,
                    "upper_bound": int(spec.upper_bound),
                    "residual_mean": float(t["residual_mean"][d]),
                    "residual_final": float(t["residual_final"][d]),
                    "manifold": spec.variant if spec.gromp else "",
                    "projection": result.get("projection", "") if spec.gromp else "",
                    "bandit_rule": ("paper" if spec.paper else config.bandit_rule)
                    if spec.gromp
                    else "",
                    "frame": spec.frame if spec.gromp else "",
                    "profile": config.name,
                    "tactile": config.tactile,
                    "judge_version": judge,
                    "demo_style": config.demo_style,
                    "dp_profile": config.dp_profile if spec.needs_policy else "",
                    "dp_inhand": config.dp_inhand if spec.needs_policy else "",
                    "dp_frame": config.dp_frame if spec.needs_policy else "",
                    "realism": config.realism,
                }
            )
    return {
        "cell": cell.__dict__,
        "rows": rows,
        "arms": {
            arm: {k: v for k, v in result.items() if k != "trials"} for arm, result in arms.items()
        },
        "seconds": float(sum(r["seconds"] for r in arms.values())),
    }


def write_results_csv(out_dir: Path) -> Path:
    """Merge every finished cell's rows into ``results.csv`` (rewritten atomically)."""
    rows: list[dict] = []
    for cell_file in sorted((out_dir / "cells").glob("*.json")):
        rows.extend(read_json(cell_file, "sweep cell", _CELL_HINT)["rows"])
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=RESULT_COLUMNS)
    writer.writeheader()
    writer.writerows(rows)
    path = out_dir / "results.csv"
    atomic_write_bytes(path, text.getvalue().encode(), mode=RESULT_FILE_MODE)
    return path


# ------------------------------------------------------------------------------- driver


def run_sweep(
    config: SweepConfig,
    out_dir: str | os.PathLike,
    data_dir: str | os.PathLike | None = None,
    workers: int | None = None,
    ray_address: str | None = None,
    on_cell: Callable[[dict], None] | None = None,
    progress: bool = True,
    keep_policies: bool = False,
    video: bool = False,
) -> Path:
    """Run (or resume) a sweep and return the path of ``results.csv``.

    Args:
        config: what to run.
        out_dir: results directory; finished work in it is skipped.
        data_dir: datasets root for demonstrations, in-hand datasets and estimators
            (default ``out_dir/data``); shared safely between sweeps (identity-checked, and
            collections are serialised by file locks).
        workers: local worker processes (default: the machine's cores; 1 runs every job in
            the driver process).
        ray_address: run the jobs as Ray tasks on this cluster (``"auto"``, ``"ray://..."``,
            or ``"local"`` for a fresh local Ray instance) instead of the local pool.
        on_cell: called in the driver with each finished cell's result.
        progress: show progress bars.
        keep_policies: keep each cell's trained policy under ``out_dir/policies`` after the
            cell finished (they are always kept until then, for resuming).
        video: write each arm's first trial of each cell it runs as
            ``out_dir/videos/<cell>-<arm>.mp4`` (the task's default camera; needs moviepy).

    Raises:
        SweepError: ``out_dir`` holds another configuration, or the data changed.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    check_or_write_config(out, config)
    data = str(Path(data_dir).resolve() if data_dir is not None else (out / "data").resolve())
    cells_dir, jobs_dir, policies_dir = out / "cells", out / "jobs", out / "policies"

    from . import pipeline

    if config.needs_policy:
        pipeline.diffusion_config(config, seed=0)  # refuse an unsupported dp_inhand up front
    graph = plan_jobs(config)
    cells = plan_cells(config)
    results: dict[str, dict] = {}

    # finished cells and arms from an earlier run
    finished_cells = {c.key for c in cells if (cells_dir / f"{c.key}.json").exists()}
    for key, (job, _deps) in graph.items():
        if job.kind != "eval":
            continue
        assert job.cell is not None
        if job.cell.key in finished_cells:
            cell_file = read_json(cells_dir / f"{job.cell.key}.json", "sweep cell", _CELL_HINT)
            results[key] = cell_file["arms"][job.arm] | {"from_cell": True}
        elif (jobs_dir / job.cell.key / f"{job.arm}.json").exists():
            results[key] = read_json(
                jobs_dir / job.cell.key / f"{job.arm}.json", "sweep job result", _CELL_HINT
            )

    # what is still needed: unfinished evals and (recursively) their unfinished inputs
    needed: set[str] = set()

    def need(key: str) -> None:
        if key in needed or key in results:
            return
        job = graph[key][0]
        if job.kind == "train":
            assert job.cell is not None
            saved = policies_dir / job.cell.key
            if (saved / "sweep-policy.json").exists():
                return  # loaded below when an eval needs it
        needed.add(key)
        for dep in graph[key][1]:
            need(dep)

    for key, (job, _deps) in graph.items():
        if job.kind == "eval" and key not in results:
            need(key)
    for key, (job, _deps) in graph.items():
        # data jobs run whenever anything of their task runs (cheap when the data exist)
        if job.kind in ("demos", "ihp") and any(
            graph[k][0].task == job.task and k in needed for k in needed
        ):
            needed.add(key)

    n_workers = workers or os.cpu_count() or 1
    display = _Display(len(cells), len(finished_cells), progress)
    backend: Any
    if ray_address is not None:
        backend = _RayBackend(ray_address, num_cpus=workers)
    elif n_workers <= 1:
        backend = _Inline(display.reporter)
    else:
        backend = _LocalPool(n_workers)
    slots = n_workers if ray_address is None else (workers or backend.cpus())

    policies: dict[str, Any] = {}  # cell key -> policy handle (backend.put)

    def policy_for(cell: Cell) -> Any:
        if cell.key not in policies:
            from gromp_policies.diffusion import DiffusionPolicy

            policies[cell.key] = backend.put(DiffusionPolicy.load(policies_dir / cell.key))
        return policies[cell.key]

    def inputs_for(job: Job) -> tuple[dict[str, Any], Any]:
        inputs: dict[str, Any] = {}
        for dep in graph[job.key][1]:
            dj = graph[dep][0]
            if dj.kind == "demos":
                inputs["demos"] = results[dep]["demos"]
            elif dj.kind == "ihp":
                inputs["estimator"] = results[dep]["estimator"]
            elif dj.kind == "eval":
                inputs["bandit_state"] = results[dep]["bandit_state"]
        if video and job.kind == "eval":
            assert job.cell is not None
            inputs["video"] = str((out / "videos" / f"{job.cell.key}-{job.arm}.mp4").resolve())
        policy = None
        if job.kind == "eval" and resolve_arm(job.arm or "", config).needs_policy:
            assert job.cell is not None
            policy = policy_for(job.cell)
        return inputs, policy

    def deps_done(key: str) -> bool:
        for dep in graph[key][1]:
            if dep in results:
                continue
            dj = graph[dep][0]
            if dj.kind == "train" and dj.cell is not None and dj.cell.key in policies:
                continue
            if dj.kind == "train" and dep not in needed:
                continue  # saved policy on disk
            return False
        return True

    def on_done(job: Job, result: dict) -> None:
        if job.kind == "demos":
            _check_data_record(out, job.task, "demos", result["demos"])
            results[job.key] = result
        elif job.kind == "ihp":
            _check_data_record(out, job.task, "estimator", result["estimator"])
            results[job.key] = result
        elif job.kind == "train":
            assert job.cell is not None
            target = policies_dir / job.cell.key
            tmp = policies_dir / f".{job.cell.key}.tmp"
            shutil.rmtree(tmp, ignore_errors=True)
            result["policy"].save(tmp)
            (tmp / "sweep-policy.json").write_text(json.dumps({"seconds": result["seconds"]}))
            shutil.rmtree(target, ignore_errors=True)
            os.replace(tmp, target)
            policies[job.cell.key] = backend.put(result["policy"])
            results[job.key] = {"seconds": result["seconds"]}
        else:
            assert job.cell is not None
            _write_json(jobs_dir / job.cell.key / f"{job.arm}.json", result)
            results[job.key] = result
            finish_cell(job.cell)

    def finish_cell(cell: Cell) -> None:
        """Assemble the cell's file once every arm of it is done."""
        arm_keys = [Job("eval", cell.task, cell, a).key for a in config.arms]
        if cell.key in finished_cells or not all(k in results for k in arm_keys):
            return
        arms = {a: results[k] for a, k in zip(config.arms, arm_keys)}
        cell_result = assemble_cell(cell, config, arms)
        train = results.get(Job("train", cell.task, cell).key)
        if train is None and (policies_dir / cell.key / "sweep-policy.json").exists():
            train = read_json(
                policies_dir / cell.key / "sweep-policy.json", "policy record", _CELL_HINT
            )
        cell_result["train_seconds"] = None if train is None else train["seconds"]
        _write_json(cells_dir / f"{cell.key}.json", cell_result)
        finished_cells.add(cell.key)
        write_results_csv(out)
        shutil.rmtree(jobs_dir / cell.key, ignore_errors=True)
        if not keep_policies:
            shutil.rmtree(policies_dir / cell.key, ignore_errors=True)
            policies.pop(cell.key, None)
        display.cell_done(cell.key, cell_result["seconds"])
        if on_cell is not None:
            on_cell(cell_result)

    pending: dict[Any, Job] = {}
    todo = {k for k in needed}
    timing: dict[str, dict[str, float]] = {}
    t_start = time.perf_counter()
    aborted = True
    try:
        for cell in cells:  # arms all done in an earlier run that stopped before assembling
            finish_cell(cell)
        while todo or pending:
            ready = sorted(
                (graph[k][0] for k in todo if deps_done(k)), key=lambda j: _priority(j, config)
            )
            while ready and len(pending) < slots:
                job = ready.pop(0)
                todo.discard(job.key)
                inputs, policy = inputs_for(job)
                display.start(job)
                timing[job.key] = {"start": time.perf_counter() - t_start}
                pending[backend.submit(job, config, data, inputs, policy)] = job
            if not pending:
                raise RuntimeError(f"sweep jobs cannot start (unmet dependencies): {sorted(todo)}")
            for handle in backend.wait(pending, timeout=0.2):
                job = pending.pop(handle)
                result = backend.result(handle)
                timing[job.key]["end"] = time.perf_counter() - t_start
                timing[job.key]["seconds"] = float(result.get("seconds", 0.0))
                display.finish(job)
                on_done(job, result)
            for key, stage, n, total, postfix in backend.progress():
                display.update(key, stage, n, total, postfix)
        aborted = False
    finally:
        display.close()
        backend.close(abort=aborted, pending=list(pending))
        _write_json(
            out / "timing.json",
            {
                "wall_seconds": time.perf_counter() - t_start,
                "workers": slots,
                "backend": "ray" if ray_address is not None else f"local:{n_workers}",
                "completed": not aborted,
                "jobs": timing,
                "provenance": run_provenance(threads=WORKER_THREADS),
            },
        )
    for d in (jobs_dir, policies_dir):
        with contextlib.suppress(OSError):
            d.rmdir()  # only when empty
    return write_results_csv(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--profile", default="quick", help="paper | quick | tiny")
    parser.add_argument("--tasks", nargs="+", choices=sorted(TASK_ENV_IDS), default=None)
    parser.add_argument(
        "--out", default=None, help="results directory (default outputs/sweep-<profile>)"
    )
    parser.add_argument("--data-dir", default=None, help="datasets root (default <out>/data)")
    parser.add_argument("--workers", type=int, default=None, help="local worker processes")
    parser.add_argument(
        "--ray-address", default=None, help="run jobs on Ray ('auto', 'local', ...)"
    )
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--replications", type=int, default=None)
    parser.add_argument("--trials", type=int, default=None, help="trials per count and arm")
    parser.add_argument("--counts", type=int, nargs="+", default=None, help="demo counts")
    parser.add_argument(
        "--arms",
        nargs="+",
        default=None,
        help=f"arms to run (default {' '.join(BASE_ARMS)}; also gromp-tool, gromp-<variant>)",
    )
    parser.add_argument(
        "--manifold",
        default=None,
        help="manifold variant of the default GrOMP arms (default goal; gromp-paper: paper)",
    )
    parser.add_argument(
        "--bandit-rule",
        default=None,
        help="bandit rule of the default GrOMP arms (default ManifoldBandit.DEFAULT_RULE)",
    )
    parser.add_argument("--inhand", choices=("oracle", "ihp"), default=None)
    parser.add_argument("--ihp-dir", default=None, help="a trained estimator (else trained)")
    parser.add_argument("--ihp-sessions", type=int, default=None)
    parser.add_argument("--ihp-epochs", type=int, default=None)
    parser.add_argument(
        "--ihp-rollouts",
        type=int,
        default=None,
        help="expert, kinesthetic and command-error rollouts (each) added to the estimator's "
        "training frames (0: handling sessions only)",
    )
    parser.add_argument("--tactile", choices=TACTILE_MODES, default=None)
    parser.add_argument("--style", default=None, help="demonstration style (clean|kinesthetic)")
    parser.add_argument("--dp-steps", type=int, default=None, help="DP training steps")
    parser.add_argument(
        "--dp-inhand",
        choices=("none", "ihp"),
        default=None,
        help="in-hand input of the Diffusion Policy itself (profile's default)",
    )
    parser.add_argument(
        "--dp-frame",
        choices=("tool", "object"),
        default=None,
        help="poses the Diffusion Policy sees and predicts (object needs --dp-inhand ihp)",
    )
    parser.add_argument(
        "--realism",
        default=None,
        help="realism rung of every env: ideal (default), lab or field (gromp_envs.core.realism)",
    )
    parser.add_argument("--keep-policies", action="store_true", help="keep trained policies")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    parser.add_argument("--no-report", action="store_true", help="skip the report at the end")
    parser.add_argument(
        "--video",
        action="store_true",
        help="write one rollout per arm and cell to <out>/videos (needs moviepy)",
    )
    add_set_argument(parser, "bandit_epsilon=0.2")
    args = parser.parse_args(argv)

    try:
        config = profile(
            args.profile,
            tasks=tuple(args.tasks) if args.tasks else None,
            seed=args.seed,
            replications=args.replications,
            trials_per_count=args.trials,
            demo_counts=tuple(args.counts) if args.counts else None,
            # the pool must hold the largest count; the prior needs no more than the smallest
            demo_pool=max(args.counts) if args.counts else None,
            prior_demos=min(PROFILES[args.profile].prior_demos, *args.counts)
            if args.counts and args.profile in PROFILES
            else None,
            arms=tuple(args.arms) if args.arms else None,
            manifold=args.manifold,
            bandit_rule=args.bandit_rule,
            inhand=args.inhand,
            ihp_dir=args.ihp_dir,
            ihp_sessions=args.ihp_sessions,
            ihp_rollouts=args.ihp_rollouts,
            ihp_epochs=args.ihp_epochs,
            tactile=args.tactile,
            demo_style=args.style,
            dp_train_steps=args.dp_steps,
            dp_inhand=args.dp_inhand,
            dp_frame=args.dp_frame,
            realism=args.realism,
        )
        config = apply_assignments(config, args.set)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.video:
        import importlib.util

        if importlib.util.find_spec("moviepy") is None:
            print("error: --video needs moviepy (pip install 'gromp-gym[bench]')", file=sys.stderr)
            return 2
    out = Path(args.out or f"outputs/sweep-{args.profile}")
    t0 = time.perf_counter()
    try:
        results = run_sweep(
            config,
            out,
            args.data_dir,
            args.workers,
            args.ray_address,
            progress=not args.no_progress,
            keep_policies=args.keep_policies,
            video=args.video,
        )
    except (ValueError, FileNotFoundError, FileExistsError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            "\ninterrupted: finished work is kept; rerun the same command to resume",
            file=sys.stderr,
        )
        return 130
    print(f"results: {results}  ({time.perf_counter() - t0:.0f} s)")
    if not args.no_report:
        from . import report

        return report.main([str(out)])
    return 0


def cli() -> int:
    """Console entry point (``gromp-sweep``): :func:`main` with one-line errors for bad input."""
    from gromp_envs.cli_errors import run_cli

    return run_cli(main, prog="gromp-sweep")


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.sweep"))
