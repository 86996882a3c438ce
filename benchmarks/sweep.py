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

The plan and the jobs are in :mod:`benchmarks.sweep_jobs`, where they run in
:mod:`benchmarks.sweep_backends`, the output folder in :mod:`benchmarks.sweep_store`; this
module is the driver and the command line, and re-exports their public names.

Size: the driver (scheduling, resuming and recording the job graph) and its command line.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from gromp_envs.atomic_files import read_json
from gromp_envs.configuration import add_set_argument, apply_assignments
from gromp_envs.layout import TACTILE_MODES

from .config import (
    BASE_ARMS,
    PROFILES,
    TASK_ENV_IDS,
    SweepConfig,
    profile,
    resolve_arm,
)
from .pipeline import WORKER_THREADS, derive_seed
from .provenance import run_provenance
from .sweep_backends import InlineBackend, LocalPool, ProgressDisplay, RayBackend, gpu_preset
from .sweep_jobs import (
    CELL_HINT,
    RESULT_COLUMNS,
    Cell,
    Job,
    SweepError,
    demo_order,
    job_priority,
    plan_cells,
    plan_jobs,
    run_job,
    trial_seed,
)
from .sweep_store import (
    assemble_cell,
    check_data_record,
    check_or_write_config,
    read_cell,
    write_result_json,
    write_results_csv,
)

__all__ = [
    "RESULT_COLUMNS",
    "Cell",
    "InlineBackend",
    "Job",
    "LocalPool",
    "ProgressDisplay",
    "RayBackend",
    "SweepError",
    "assemble_cell",
    "check_or_write_config",
    "demo_order",
    "derive_seed",
    "gpu_preset",
    "main",
    "plan_cells",
    "plan_jobs",
    "run_job",
    "run_sweep",
    "trial_seed",
    "write_results_csv",
]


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
        SweepError: ``out_dir`` holds another configuration, the data changed, or another
            sweep is running in it (:func:`output_lock`).
    """
    out = Path(out_dir)
    _check_run_arguments(out, data_dir, workers, config)  # before anything is written
    out.mkdir(parents=True, exist_ok=True)
    with output_lock(out):
        return _run_sweep(
            config, out, data_dir, workers, ray_address, on_cell, progress, keep_policies, video
        )


@contextlib.contextmanager
def output_lock(out: Path) -> Iterator[None]:
    """Hold ``out/.sweep.lock`` for a sweep's run: a second sweep on the same folder is
    refused at once, naming the holder (the kernel drops the lock when its holder dies).

    Raises:
        SweepError: another process holds the lock.
    """
    import fcntl

    from gromp_envs.data.writer import lock_holder, sign_lock

    path = out / ".sweep.lock"
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = lock_holder(fd)
            os.close(fd)
            raise SweepError(
                f"another sweep is writing {out} ({holder}); wait for it to finish or use "
                "another --out"
            ) from None
        try:  # the file a finishing holder removed is not a lock: take the one now there
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        sign_lock(fd)
        yield
    finally:
        with contextlib.suppress(OSError):
            path.unlink()  # no lock file is left in the results folder
        os.close(fd)  # releases the lock


def _run_sweep(
    config: SweepConfig,
    out: Path,
    data_dir: str | os.PathLike | None,
    workers: int | None,
    ray_address: str | None,
    on_cell: Callable[[dict], None] | None,
    progress: bool,
    keep_policies: bool,
    video: bool,
) -> Path:
    """:func:`run_sweep` after its checks, with the output folder locked."""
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
            cell_file = read_cell(cells_dir / f"{job.cell.key}.json", config)
            results[key] = cell_file["arms"][job.arm] | {"from_cell": True}
        elif (jobs_dir / job.cell.key / f"{job.arm}.json").exists():
            results[key] = read_json(
                jobs_dir / job.cell.key / f"{job.arm}.json", "sweep job result", CELL_HINT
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
        if job.kind in ("demos", "frames", "ihp") and any(
            graph[k][0].task == job.task and k in needed for k in needed
        ):
            needed.add(key)

    n_workers = workers or os.cpu_count() or 1
    display = ProgressDisplay(len(cells), len(finished_cells), progress)
    backend: Any
    if ray_address is not None:
        backend = RayBackend(ray_address, num_cpus=workers)
    elif n_workers <= 1:
        backend = InlineBackend(display.reporter)
    else:
        backend = LocalPool(n_workers)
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
            check_data_record(out, job.task, "demos", result["demos"])
            results[job.key] = result
        elif job.kind == "ihp":
            check_data_record(out, job.task, "estimator", result["estimator"])
            results[job.key] = result
        elif job.kind == "frames":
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
            write_result_json(jobs_dir / job.cell.key / f"{job.arm}.json", result)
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
                policies_dir / cell.key / "sweep-policy.json", "policy record", CELL_HINT
            )
        cell_result["train_seconds"] = None if train is None else train["seconds"]
        write_result_json(cells_dir / f"{cell.key}.json", cell_result)
        finished_cells.add(cell.key)
        write_results_csv(out, config)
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
                (graph[k][0] for k in todo if deps_done(k)), key=lambda j: job_priority(j, config)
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
        # The record of the run that computed the results: a rerun that found everything done,
        # or one refused before a job finished, leaves the earlier record (and its provenance).
        if any("end" in t for t in timing.values()) or not (out / "timing.json").exists():
            write_result_json(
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
    return write_results_csv(out, config)


def _check_run_arguments(
    out: Path, data_dir: str | os.PathLike | None, workers: int | None, config: SweepConfig
) -> None:
    """Refuse folders and counts that cannot work, before a file is written."""
    for what, path in (("--out", out), ("--data-dir", data_dir)):
        if path is not None and Path(path).exists() and not Path(path).is_dir():
            raise SweepError(f"{what} {path} exists and is not a folder")
    if workers is not None and (isinstance(workers, bool) or workers < 1):
        raise SweepError(f"--workers must be >= 1, got {workers}")
    if config.ihp_dir and not Path(config.ihp_dir).is_dir():
        raise SweepError(f"--ihp-dir {config.ihp_dir}: no such folder (a trained estimator)")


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
    parser.add_argument(
        "--ihp-wide-sessions",
        type=int,
        default=None,
        help="extra handling sessions over twice the range along the pads, with the estimator's "
        "training range widened to match (default 0)",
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
            ihp_wide_sessions=args.ihp_wide_sessions,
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
