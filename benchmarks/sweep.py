"""The paper's experiment: GrOMP + Diffusion Policy vs vanilla Diffusion Policy as demos grow.

Usage::

    python -m benchmarks.sweep --profile quick --tasks peg --out outputs/sweep-quick
    python -m benchmarks.sweep --profile paper --ray-address auto --out outputs/sweep-paper

The unit of work is a *cell* ``(task, replication, demo count)``: train a Diffusion Policy on
the first ``count`` demonstrations of the replication's random order, fit the task manifold on
the same demonstrations, then run ``trials_per_count`` trials of vanilla DP and as many of
GrOMP + DP on the same seeds. The bandit that picks GrOMP's manifold dimension is created from
the first ``prior_demos`` demonstrations (``Q0 = 1 - L_proj``) and carries over from cell to
cell within a replication, so the cells of one replication form a chain; chains of different
tasks and replications run in parallel (a local process pool, or Ray tasks with
``--ray-address``). The driver passes the bandit state from cell to cell, so workers need no
shared disk.

Outputs under ``--out``: ``cells/<key>.json`` (one per finished cell: trial rows, bandit state
and history, projection-loss prior, rollout traces), ``results.csv`` (every trial as a row:
task, replication, count, method, arm, success, steps, seed, mean/final off-manifold residual),
and ``config.json``. A rerun with the same ``--out`` skips finished cells, so a killed sweep
resumes where it stopped; a different configuration in the same directory is refused.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from benchmarks.config import PROFILES, TASK_ENV_IDS, SweepConfig, profile
from gromp_envs.data.writer import atomic_write_bytes, atomic_write_json

#: Columns of ``results.csv``, in order.
RESULT_COLUMNS = (
    "task",
    "replication",
    "count",
    "trial",
    "method",
    "arm",
    "success",
    "steps",
    "seed",
    "residual_mean",
    "residual_final",
)

#: Written into ``config.json``; a results directory of another format is refused.
RESULTS_FORMAT_VERSION = 1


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


def derive_seed(config: SweepConfig, *keys: int | str) -> int:
    """A 32-bit seed derived from the master seed and ``keys`` (stable across runs)."""
    words = [config.seed] + [
        int.from_bytes(k.encode(), "little") % (2**32) if isinstance(k, str) else int(k)
        for k in keys
    ]
    return int(np.random.SeedSequence(words).generate_state(1)[0])


def demo_order(config: SweepConfig, task: str, replication: int) -> np.ndarray:
    """The replication's random order of the task's demonstration pool."""
    rng = np.random.default_rng(derive_seed(config, "order", task, replication))
    return rng.permutation(config.demo_pool)


def trial_seed(config: SweepConfig, cell: Cell, trial: int) -> int:
    """Env reset seed of a trial; DP and GrOMP share it so their outcomes pair up."""
    return derive_seed(config, "trial", cell.task, cell.replication, cell.count, trial)


def run_cell(
    cell: Cell,
    config: SweepConfig,
    bandit_state: dict | None,
    data_dir: str,
    progress: bool = False,
) -> dict[str, Any]:
    """Train, fit and evaluate one cell. Pure in its inputs: safe to run in any worker.

    Returns:
        A JSON-serialisable dict with ``rows`` (trial rows), ``bandit_state`` (to hand to the
        next cell of the chain), ``bandit_history``, ``prior_losses`` (``L_proj`` of the prior),
        ``losses`` (``L_proj`` of this cell's manifold), ``traces`` and ``seconds``.
    """
    from benchmarks import pipeline
    from gromp_policies.bandit import ManifoldBandit
    from gromp_policies.manifold import TaskManifold

    start = time.perf_counter()
    order = demo_order(config, cell.task, cell.replication)
    demos = pipeline.load_demos(cell.task, config, data_dir)
    episodes = [demos[i] for i in order[: cell.count]]

    prior_losses: list[float] | None = None
    if bandit_state is None:
        prior = TaskManifold.fit([ep["T_so"] for ep in episodes[: config.prior_demos]])
        prior_losses = [float(x) for x in prior.projection_loss()]
        bandit = ManifoldBandit.from_manifold(
            prior,
            step_size=config.bandit_step_size,
            epsilon=config.bandit_epsilon,
            trials_per_update=config.bandit_trials_per_update,
            seed=derive_seed(config, "bandit", cell.task, cell.replication),
        )
    else:
        bandit = ManifoldBandit.from_state_dict(bandit_state)

    manifold = TaskManifold.fit([ep["T_so"] for ep in episodes])
    policy = pipeline.train_policy(
        episodes, config, seed=derive_seed(config, "train", cell.task, cell.replication, cell.count)
    )
    estimator = pipeline.load_estimator(config)

    rows: list[dict[str, Any]] = []
    traces: dict[str, Any] = {}
    trials = range(config.trials_per_count)
    for trial in tqdm(trials, desc=cell.key, leave=False, disable=not progress):
        seed = trial_seed(config, cell, trial)
        arm = int(bandit.select())
        gromp = pipeline.rollout(
            cell.task, policy, config, seed, manifold=manifold, dim=arm, inhand=estimator
        )
        bandit.record(bool(gromp.success))
        # The DP trial is scored against the same manifold and arm, so that its off-manifold
        # error is comparable with GrOMP's (the projection is *not* applied to it).
        vanilla = pipeline.rollout(cell.task, policy, config, seed, manifold=manifold, dim=arm)
        for method, out in (("dp", vanilla), ("gromp", gromp)):
            rows.append(
                {
                    "task": cell.task,
                    "replication": cell.replication,
                    "count": cell.count,
                    "trial": trial,
                    "method": method,
                    "arm": arm if method == "gromp" else -1,
                    "success": int(out.success),
                    "steps": out.steps,
                    "seed": seed,
                    "residual_mean": float(np.mean(out.residual)) if out.residual.size else 0.0,
                    "residual_final": float(out.residual[-1]) if out.residual.size else 0.0,
                }
            )
            if trial == 0:
                traces[method] = out.trace()

    return {
        "cell": cell.__dict__,
        "rows": rows,
        "bandit_state": bandit.state_dict(),
        "bandit_history": np.asarray(bandit.history).tolist(),
        "prior_losses": prior_losses,
        "losses": [float(x) for x in manifold.projection_loss()],
        "traces": traces,
        "seconds": time.perf_counter() - start,
    }


#: Permission bits of result files: results are for everyone to read.
RESULT_FILE_MODE = 0o644


def _write_json(path: Path, obj: Any) -> None:
    atomic_write_json(path, obj, mode=RESULT_FILE_MODE)


def write_results_csv(out_dir: Path) -> Path:
    """Merge every finished cell's rows into ``results.csv`` (rewritten atomically)."""
    rows: list[dict] = []
    for cell_file in sorted((out_dir / "cells").glob("*.json")):
        rows.extend(json.loads(cell_file.read_text())["rows"])
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=RESULT_COLUMNS)
    writer.writeheader()
    writer.writerows(rows)
    path = out_dir / "results.csv"
    atomic_write_bytes(path, text.getvalue().encode(), mode=RESULT_FILE_MODE)
    return path


def _check_or_write_config(out_dir: Path, config: SweepConfig) -> None:
    path = out_dir / "config.json"
    record = {"format_version": RESULTS_FORMAT_VERSION, "config": config.to_dict()}
    # JSON turns tuples into lists: compare in the serialised form.
    record = json.loads(json.dumps(record))
    if path.exists():
        try:
            old = json.loads(path.read_text())
        except json.JSONDecodeError as err:
            raise ValueError(f"{path} is corrupt ({err}); remove it or use another --out") from err
        if old != record:
            raise ValueError(
                f"{out_dir} holds results of another configuration or format; use another --out "
                "or remove it (see config.json there)"
            )
    else:
        _write_json(path, record)


class _InlineCell:
    """A cell run in the driver process when it is waited for (the one-worker backend)."""

    def __init__(self, args: tuple) -> None:
        self.args = args
        self.outcome: dict | None = None

    def run(self) -> None:
        if self.outcome is None:
            self.outcome = run_cell(*self.args, progress=True)


class _LocalBackend:
    """A process pool over the machine's cores; with one worker, cells run in the driver."""

    def __init__(self, workers: int) -> None:
        # "spawn": forked workers inherit torch's and OpenCV's thread pools, which can deadlock
        spawn = multiprocessing.get_context("spawn")
        self.pool = (
            ProcessPoolExecutor(max_workers=workers, mp_context=spawn) if workers > 1 else None
        )

    def submit(self, *args: Any) -> Future | _InlineCell:
        if self.pool is None:
            return _InlineCell(args)
        return self.pool.submit(run_cell, *args)

    def wait_any(self, pending: Iterable[Any]) -> set:
        if self.pool is None:
            cell = next(iter(pending))  # oldest first
            cell.run()
            return {cell}
        done, _ = wait(list(pending), return_when=FIRST_COMPLETED)
        return done

    @staticmethod
    def result(handle: Future | _InlineCell) -> dict:
        return handle.outcome if isinstance(handle, _InlineCell) else handle.result()

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(cancel_futures=True)


class _RayBackend:
    def __init__(self, address: str, num_cpus: int | None) -> None:
        import ray

        self.ray = ray
        if not ray.is_initialized():
            if address == "local":
                ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
            else:
                ray.init(address=address, log_to_driver=False)
        self.remote = ray.remote(num_cpus=1)(run_cell)

    def submit(self, *args: Any) -> Any:
        return self.remote.remote(*args)

    def wait_any(self, pending: Iterable[Any]) -> set:
        done, _ = self.ray.wait(list(pending), num_returns=1)
        return set(done)

    def result(self, handle: Any) -> dict:
        return self.ray.get(handle)

    def close(self) -> None:
        pass


def run_sweep(
    config: SweepConfig,
    out_dir: str | os.PathLike,
    data_dir: str | os.PathLike | None = None,
    workers: int | None = None,
    ray_address: str | None = None,
    on_cell: Callable[[dict], None] | None = None,
) -> Path:
    """Run (or resume) a sweep and return the path of ``results.csv``.

    Args:
        config: what to run.
        out_dir: results directory; finished cells in it are skipped.
        data_dir: where demonstration datasets are collected/cached (default ``out_dir/data``).
        workers: local worker processes (default: the machine's cores, at most one per chain).
        ray_address: run the cells as Ray tasks on this cluster (``"auto"``, ``"ray://..."``,
            or ``"local"`` for a fresh local Ray instance) instead of the local pool.
        on_cell: called in the driver with each finished cell's result.
    """
    from benchmarks import pipeline

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _check_or_write_config(out, config)
    data = str(Path(data_dir) if data_dir is not None else out / "data")
    cells_dir = out / "cells"

    cells = plan_cells(config)
    finished = {
        c.key: json.loads((cells_dir / f"{c.key}.json").read_text())
        for c in cells
        if (cells_dir / f"{c.key}.json").exists()
    }
    todo = [c for c in cells if c.key not in finished]

    # Demonstrations are collected once per task in the driver (workers only read them).
    if ray_address is None:
        for task in sorted({c.task for c in todo}):
            pipeline.load_demos(task, config, data)

    chains: dict[tuple[str, int], list[Cell]] = {}
    for c in todo:
        chains.setdefault(c.chain, []).append(c)

    def previous_state(cell: Cell) -> dict | None:
        if cell.index == 0:
            return None
        prev = Cell(cell.task, cell.replication, cell.index - 1, config.demo_counts[cell.index - 1])
        return finished[prev.key]["bandit_state"]

    n_workers = workers or os.cpu_count() or 1
    backend: _LocalBackend | _RayBackend
    if ray_address is not None:
        backend = _RayBackend(ray_address, num_cpus=workers)
    else:
        backend = _LocalBackend(min(n_workers, max(1, len(chains))))

    pending: dict[Any, Cell] = {}
    bar = tqdm(total=len(cells), initial=len(cells) - len(todo), desc="cells", unit="cell")
    try:
        for chain in chains.values():
            first = chain.pop(0)
            pending[backend.submit(first, config, previous_state(first), data)] = first
        while pending:
            for handle in backend.wait_any(pending):
                cell = pending.pop(handle)
                result = backend.result(handle)
                _write_json(cells_dir / f"{cell.key}.json", result)
                finished[cell.key] = result
                write_results_csv(out)
                bar.update(1)
                bar.set_postfix_str(f"{cell.key} {result['seconds']:.0f}s")
                if on_cell is not None:
                    on_cell(result)
                rest = chains[cell.chain]
                if rest:
                    nxt = rest.pop(0)
                    pending[backend.submit(nxt, config, previous_state(nxt), data)] = nxt
    finally:
        bar.close()
        backend.close()
    return write_results_csv(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--profile", default="quick", help="paper | quick | tiny")
    parser.add_argument("--tasks", nargs="+", choices=sorted(TASK_ENV_IDS), default=None)
    parser.add_argument(
        "--out", default=None, help="results directory (default outputs/sweep-<profile>)"
    )
    parser.add_argument("--data-dir", default=None, help="demonstration cache (default <out>/data)")
    parser.add_argument("--workers", type=int, default=None, help="local worker processes")
    parser.add_argument(
        "--ray-address", default=None, help="run cells on Ray ('auto', 'local', ...)"
    )
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--replications", type=int, default=None)
    parser.add_argument("--trials", type=int, default=None, help="trials per count and method")
    parser.add_argument("--counts", type=int, nargs="+", default=None, help="demo counts")
    parser.add_argument("--inhand", choices=("oracle", "ihp"), default=None)
    parser.add_argument("--ihp-dir", default=None)
    parser.add_argument("--no-report", action="store_true", help="skip the report at the end")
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
            inhand=args.inhand,
            ihp_dir=args.ihp_dir,
        )
    except ValueError as err:
        parser.error(str(err))
    out = Path(args.out or f"outputs/sweep-{args.profile}")
    t0 = time.perf_counter()
    results = run_sweep(config, out, args.data_dir, args.workers, args.ray_address)
    print(f"results: {results}  ({time.perf_counter() - t0:.0f} s)")
    if not args.no_report:
        from benchmarks import report

        report.main([str(out)])
    return 0


if __name__ == "__main__":
    sys.exit(main())
