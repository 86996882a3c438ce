"""Where the sweep's jobs run: the driver's own process, a local process pool (one torch thread
per worker, workers that exit when the driver dies) or Ray (one CPU per job, one GPU as well
for a CUDA training); and the terminal's progress bars.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import queue as queue_mod
import threading
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any

from tqdm import tqdm

from .config import (
    SweepConfig,
)
from .sweep_jobs import Job, run_job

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


class InlineBackend:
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


class LocalPool:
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


class RayBackend:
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
                try:
                    ray.init(address=address, log_to_driver=False)
                except ConnectionError as err:  # no cluster at that address
                    from gromp_envs.cli_errors import UsageError

                    raise UsageError(
                        f"--ray-address {address}: no Ray cluster to connect to ({err}); start "
                        "one (ray start --head) or use --ray-address local"
                    ) from None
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


class ProgressDisplay:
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
