"""The projection study's environments, demonstrations, noisy expert and rollouts (resumable,
in a :class:`RolloutStore`).

Part of :mod:`benchmarks.projection_study` (which re-exports every name).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import time
import warnings
from collections import defaultdict
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .projection_study_config import (
    CHUNK,
    DP_CORRELATION,
    HANDOFF_SCALE,
    SPREADS,
    TASK_IDS,
    BanditSpec,
    Block,
    ErrorModel,
    StudyConfig,
    make_study_expert,
    manifold_options,
    split_condition,
)
from .runner import predict_actor, run_episode
from .study_kernel import ResultStore

# ================================================================================ environments


def spread_kwargs(task: str, spread: str) -> dict[str, Any]:
    """``gym.make`` keywords of a spread: ``{}`` for ``"default"``; for ``"handoff"`` every
    start-spread keyword of the task but ``inhand_range`` scaled by :data:`HANDOFF_SCALE`
    (``(lo, hi)`` ranges become ``(lo, lo + scale (hi - lo))``)."""
    spread = split_condition(spread)[0]
    if spread == "default":
        return {}
    if spread != "handoff":
        raise ValueError(f"spread must be one of {SPREADS}, got {spread!r}")
    import importlib

    import gymnasium as gym

    import gromp_envs  # noqa: F401

    module, name = gym.spec(TASK_IDS[task]).entry_point.split(":")
    klass = getattr(importlib.import_module(module), name)
    out: dict[str, Any] = {}
    for key in klass.start_spread_keys:
        if key == "inhand_range":
            continue
        value = getattr(klass, key)
        if isinstance(value, tuple):
            lo, hi = value
            out[key] = (lo, lo + HANDOFF_SCALE * (hi - lo))
        else:
            out[key] = HANDOFF_SCALE * value
    return out


def study_env(task: str, condition: str, horizon: int, tactile: str, realism: str = "ideal"):
    """The study env of a task and condition (cached per reset spread)."""
    return _env_cached(task, split_condition(condition)[0], horizon, tactile, realism)


@functools.lru_cache(maxsize=8)
def _env_cached(task: str, spread: str, horizon: int, tactile: str, realism: str):
    import gymnasium as gym

    import gromp_envs  # noqa: F401

    return gym.make(
        TASK_IDS[task],
        tactile=tactile,
        max_episode_steps=horizon,
        realism=realism,
        **spread_kwargs(task, spread),
    )


def attempt_seeds(base_seed: int, attempt: int) -> tuple[int, int]:
    """The collection seeds of ``gromp_envs.data.collect`` (same base seed, same demos)."""
    from gromp_envs.data.collect import attempt_seeds as seeds

    return seeds(base_seed, attempt)


def trial_seeds(base_seed: int, trial: int) -> tuple[int, int, int]:
    """``(env, expert, error)`` seeds of evaluation trial ``trial`` (disjoint from the demos)."""
    s = np.random.SeedSequence([int(base_seed), 13, int(trial)]).generate_state(3)
    return int(s[0]), int(s[1]), int(s[2])


# ================================================================================ demonstrations


def collect_demos(
    task: str,
    spread: str,
    n: int,
    seed: int,
    tactile: str,
    out: Path,
    log=print,
    realism: str = "ideal",
) -> list[dict[str, np.ndarray]]:
    """``n`` successful expert demonstrations (``T_so``, ``T_st`` per step), cached in
    ``out/demos/<task>_<condition>.npz`` (grown on demand, attempts seeded as the collection
    CLI). ``spread`` is a condition key (:func:`condition_name`): the expert style comes with it.
    """
    path = out / "demos" / f"{task}_{spread}.npz"
    eps: list[dict[str, np.ndarray]] = []
    attempts = 0
    if path.exists():
        with np.load(path) as z:
            ends = np.cumsum(z["lengths"])[:-1]
            eps = [
                {"T_so": a, "T_st": b}
                for a, b in zip(np.split(z["T_so"], ends), np.split(z["T_st"], ends), strict=True)
            ]
            attempts = int(z["attempts"])
    if len(eps) >= n:
        return eps[:n]
    env = study_env(task, spread, 256, tactile, realism)
    expert = make_study_expert(env, split_condition(spread)[1])
    t0 = time.perf_counter()
    while len(eps) < n:
        if attempts > 2 * n + 20:
            raise RuntimeError(f"{task}/{spread}: the expert failed too often ({attempts} tries)")
        env_seed, expert_seed = attempt_seeds(seed, attempts)
        attempts += 1
        so: list = []
        st: list = []

        def record(info: dict, so: list = so, st: list = st) -> None:
            so.append(info["T_so"])
            st.append(info["T_st"])

        ep = run_episode(
            env,
            predict_actor(expert),
            env_seed,
            on_reset=lambda obs, info: (expert.reset(seed=expert_seed), record(info)),  # noqa: B023
            on_step=lambda *step: record(step[-1]),  # noqa: B023
            judge=False,  # a demonstration counts if it ends on success
        )
        if ep.success:
            eps.append({"T_so": np.array(so), "T_st": np.array(st)})
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(
        tmp,
        lengths=np.array([len(e["T_so"]) for e in eps]),
        T_so=np.concatenate([e["T_so"] for e in eps]),
        T_st=np.concatenate([e["T_st"] for e in eps]),
        attempts=np.array(attempts),
    )
    os.replace(tmp, path)
    log(
        f"  {task}/{spread}: {len(eps)} demos from {attempts} attempts "
        f"({time.perf_counter() - t0:.0f} s)"
    )
    return eps[:n]


# ================================================================================ error models


class NoisyExpert:
    """The task's scripted expert with a controlled command error (see the module docstring).

    ``predict(obs)`` returns the expert's pose9 tool command with the error applied to the
    commanded object pose. ``reset(expert_seed, error_seed)`` starts an episode; the error draws
    depend only on ``error_seed`` and the step count, never on the state, so every arm of a trial
    sees the same error sequence.
    """

    def __init__(self, env: Any, error: ErrorModel, style: str = "clean") -> None:
        self.env = env
        self.expert = make_study_expert(env, style)
        self.error = error
        self._rng = np.random.default_rng(0)
        self._t = 0
        self._offset = np.zeros(3)
        self._tilt = np.zeros(3)

    def reset(self, expert_seed: int, error_seed: int) -> None:
        self.expert.reset(seed=expert_seed)
        self._rng = np.random.default_rng(error_seed)
        self._t = 0
        self._offset = np.zeros(3)
        self._tilt = np.zeros(3)

    def _draw_chunk(self) -> None:
        e, rng = self.error, self._rng
        if e.kind == "lateral":
            phi = rng.uniform(0, 2 * np.pi)
            self._offset = e.magnitude * np.array([np.cos(phi), np.sin(phi), 0.0])
        elif e.kind == "tilt":
            phi = rng.uniform(0, 2 * np.pi)
            self._tilt = e.magnitude * np.array([np.cos(phi), np.sin(phi), 0.0])
        elif e.kind == "dp":
            a, b = DP_CORRELATION, math.sqrt(1 - DP_CORRELATION**2)
            new_off = np.r_[rng.normal(0.0, e.magnitude, 2), 0.0]
            new_tilt = np.r_[rng.normal(0.0, math.radians(1.0) * e.magnitude / 1e-3, 2), 0.0]
            self._offset = a * self._offset + b * new_off
            self._tilt = a * self._tilt + b * new_tilt

    def perturb(self, T_so: np.ndarray) -> np.ndarray:
        """The erroneous version of a commanded object pose (advances the error clock)."""
        from gromp_policies.lie import so3_exp

        e = self.error
        if e.kind == "none":
            self._t += 1
            return T_so
        if self._t % CHUNK == 0:
            self._draw_chunk()
        self._t += 1
        out = np.array(T_so, dtype=np.float64)
        if e.kind in ("tilt", "dp"):
            out[:3, :3] = so3_exp(self._tilt) @ out[:3, :3]
        out[:3, 3] += self._offset
        if e.kind == "jitter":
            out[:3, 3] += self._rng.normal(0.0, e.magnitude, 3)
        elif e.kind == "dp":
            out[:3, 3] += self._rng.normal(0.0, 0.25 * e.magnitude, 3)
        return out

    def predict(self, obs: Any) -> np.ndarray:
        from gromp_policies.lie import matrix_to_pose9, object_pose, pose9_to_matrix, tool_pose

        action, _ = self.expert.predict(obs)
        T_to = self.expert.inhand_pose()
        T_so = self.perturb(object_pose(pose9_to_matrix(action), T_to))
        return matrix_to_pose9(tool_pose(T_so, T_to)).astype(np.float32)


# ================================================================================ arms and rollouts


@dataclass(frozen=True)
class Arm:
    """One arm: no projection (``variant is None``) or a fixed-dim projection."""

    variant: str | None = None
    frame: str = "object"
    demos: int = 0
    dim: int = -1

    @property
    def label(self) -> str:
        if self.variant is None:
            return "no projection"
        tool = ", tool" if self.frame == "tool" else ""
        return f"{self.variant}{tool}, {self.demos} demos"


@dataclass(frozen=True)
class Job:
    """One rollout: task, condition (spread and expert style), error, arm, trial index."""

    task: str
    spread: str
    error: ErrorModel
    arm: Arm
    trial: int

    def key(self) -> str:
        a = self.arm
        return (
            f"{self.task}|{self.spread}|{self.error.kind}:{self.error.magnitude:.6g}|"
            f"{a.variant}|{a.frame}|{a.demos}|{a.dim}|{self.trial}"
        )


def block_jobs(config: StudyConfig) -> list[Job]:
    """Every rollout of the profile's blocks (no duplicates; the no-projection arm once)."""
    jobs: dict[str, Job] = {}
    for b in config.blocks:
        arms = [Arm()] + [
            Arm(v, f, n, d)
            for v in b.variants
            for f in b.frames
            for n in b.demo_counts
            for d in b.dims
        ]
        for task in config.tasks:
            for err in b.errors:
                for arm in arms:
                    for trial in range(config.seeds):
                        job = Job(task, b.condition, err, arm, trial)
                        jobs.setdefault(job.key(), job)
    return list(jobs.values())


@functools.lru_cache(maxsize=64)
def study_manifold(
    task: str,
    spread: str,
    variant: str,
    frame: str,
    demos: int,
    out: str,
    seed: int,
    tactile: str,
    realism: str = "ideal",
):
    from gromp_policies.manifold import TaskManifold

    eps = collect_demos(
        task, spread, demos, seed, tactile, Path(out), log=lambda *_: None, realism=realism
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return TaskManifold.fit(eps, frame=frame, tolerance=None, **manifold_options(variant))


def _config_from_json(text: str) -> StudyConfig:
    d = json.loads(text)
    blocks = tuple(
        Block(**{**b, "errors": tuple(ErrorModel(**e) for e in b["errors"])})
        for b in d.pop("blocks")
    )
    bandit = d.pop("bandit")
    if bandit is not None:
        bandit = BanditSpec(**{**bandit, "error": ErrorModel(**bandit["error"])})
    for k in ("tasks", "displacement_demos"):
        d[k] = tuple(d[k])
    blocks = tuple(
        dataclasses.replace(
            b,
            variants=tuple(b.variants),
            frames=tuple(b.frames),
            demo_counts=tuple(b.demo_counts),
            dims=tuple(b.dims),
        )
        for b in blocks
    )
    if bandit is not None:
        bandit = dataclasses.replace(bandit, variants=tuple(bandit.variants))
    return StudyConfig(blocks=blocks, bandit=bandit, **d)


def run_rollout(job: Job, config: StudyConfig, out: Path) -> dict[str, Any]:
    """Run one rollout; returns ``{"key", "success", "steps", "seconds", "cpu_seconds"}``."""
    from gromp_policies.wrapper import GrOMPWrapper

    t0, c0 = time.perf_counter(), time.process_time()
    base = study_env(job.task, job.spread, config.horizon, config.tactile, config.realism)
    env = base
    arm = job.arm
    if arm.variant is not None:
        m = study_manifold(
            job.task,
            job.spread,
            arm.variant,
            arm.frame,
            arm.demos,
            os.fspath(out),
            config.seed,
            config.tactile,
            config.realism,
        )
        env = GrOMPWrapper(base, m, dim=arm.dim, frame=arm.frame)
    policy = NoisyExpert(base, job.error, split_condition(job.spread)[1])
    env_seed, expert_seed, error_seed = trial_seeds(config.seed, job.trial)
    ep = run_episode(
        env,
        lambda obs, info, first: policy.predict(obs),
        env_seed,
        on_reset=lambda obs, info: policy.reset(expert_seed, error_seed),
    )
    success, steps = ep.success, ep.steps
    return {
        "key": job.key(),
        "success": success,
        "steps": steps,
        "seconds": round(time.perf_counter() - t0, 3),
        "cpu_seconds": round(time.process_time() - c0, 3),
    }


def _run_group(args: tuple[list[Job], str, str]) -> list[dict[str, Any]]:
    jobs, cfg, out = args
    set_single_thread()
    config = _config_from_json(cfg)
    return [run_rollout(j, config, Path(out)) for j in jobs]


def set_single_thread() -> None:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


class RolloutStore(ResultStore):
    """The study's ``rollouts.jsonl``: the kernel's :class:`~benchmarks.study_kernel.ResultStore`
    (append-only, keyed by :meth:`Job.key`, resumable) with a job's outcome."""

    def outcome(self, job: Job) -> bool | None:
        row = self.rows.get(job.key())
        return None if row is None else bool(row["success"])


def run_jobs(
    jobs: Sequence[Job], config: StudyConfig, out: Path, store: RolloutStore, workers: int, log
) -> None:
    """Run the jobs missing from ``store``, grouped by (task, spread) so envs are reused."""
    todo = [j for j in jobs if j.key() not in store.rows]
    if not todo:
        return
    groups: dict[tuple[str, str], list[Job]] = defaultdict(list)
    for j in todo:
        groups[(j.task, j.spread)].append(j)
    batches = []
    size = 25
    for g in groups.values():
        batches += [g[i : i + size] for i in range(0, len(g), size)]
    cfg = json.dumps(config.to_dict())
    t0 = time.perf_counter()
    done = 0
    if workers <= 1:
        results: Iterator[list[dict[str, Any]]] = (
            _run_group((b, cfg, os.fspath(out))) for b in batches
        )
        pool = None
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"))
        results = pool.map(_run_group, [(b, cfg, os.fspath(out)) for b in batches])
    try:
        for rows in results:
            store.add(rows)
            done += len(rows)
            rate = done / max(time.perf_counter() - t0, 1e-9)
            log(
                f"  rollouts {done}/{len(todo)} ({rate:.2f}/s, about "
                f"{(len(todo) - done) / max(rate, 1e-9) / 60:.0f} min left)"
            )
    finally:
        if pool is not None:
            pool.shutdown()
