"""Where does GrOMP's projection help? A study that needs no trained policy.

``python -m benchmarks.projection_study --profile quick|full [--out DIR] [--workers N]``

The policy is the scripted expert (``gromp_envs.experts.make_expert``; it reads privileged state:
the true object and in-hand poses) with *controlled command errors* added to its tool-pose
commands, standing in for an imitation policy's mistakes:

* ``lateral``: a world-frame horizontal offset of the commanded part, magnitude ``m`` (m) in a
  random direction, redrawn every chunk of 4 steps (the sweep's executed actions per prediction);
* ``tilt``: a rotation of the commanded part about a random horizontal axis through it, angle ``m``
  (rad), redrawn every chunk;
* ``jitter``: isotropic Gaussian noise on the commanded position, ``sigma = m`` per axis, every
  step;
* ``dp``: a Diffusion-Policy-like error: chunk offsets (``sigma = m`` per horizontal axis) and tilts
  (``sigma = m`` x 1 deg/mm) that are correlated from chunk to chunk (AR(1), coefficient 0.7),
  plus per-step jitter ``sigma = m / 4``.

Errors are applied to the commanded *object* pose (``T_so^cmd = T_st^cmd T_to``, true ``T_to``)
and converted back to a tool command, then (in the projected arms) handed to
:class:`~gromp_policies.wrapper.GrOMPWrapper` at a fixed dim with the oracle ``T_to``. Arms: no
projection, and every ``(variant, frame, demonstrations, dim)`` of the profile's blocks, all on
the same seeds (env, expert and error draws). Success is ``env.unwrapped.check_success()`` (the
one judge; the step loop's ``info["is_success"]`` is the same judge) and every rate is printed
with its trial count and a 95% Wilson interval. The study envs use ``tactile="direct"``: the
expert reads privileged state, the study is about the projection, not about tactile sensing.

Besides success it prints the goal-displacement table (the demonstrations' own final, assembled
poses projected at every dim: distance moved and the increase of their distance to their mean
position), the held-out coverage of each manifold (:meth:`TaskManifold.coverage`) and success
at the dim the loss prior picks, paired with no projection (exact McNemar p), and it runs the
bandit sanity check: from the paper's prior (``ManifoldBandit.from_manifold``, gamma 0.025,
epsilon 0.1, K = 1) does the greedy arm move to a dimension that succeeds within 60 trials?

Expert style: ``"clean"`` by default; a block may use ``"kinesthetic"`` demonstrations and
rollouts (the expert presses until the grasp slips, as a person guiding the arm), where the
in-hand pose changes during the task: the condition under which the object frame should matter.

Two reset spreads: the task's default and a narrower "handoff" (every start-spread keyword but
the in-hand range scaled by :data:`HANDOFF_SCALE`, as ``gym.make`` keywords), since the paper's
demonstrations start from a handoff near the part. Demonstrations are collected per spread with
the same seeds as ``gromp_envs.data.collect`` and cached in ``OUT/demos``.

Everything is resumable: rollouts are appended to ``OUT/rollouts.jsonl`` as they finish and a
rerun with the same ``--out`` skips the ones already there, also after the grid changed (a
rerun with other settings, or after the simulator changed, is refused: see
:func:`check_identity`). ``OUT/summary.json`` holds the tables' numbers, ``OUT/tables.md``
the Markdown and ``OUT/*.png`` the figures.

Size: one study: error models, blocks, rollouts, tables and CLI, kept together so the tables it
prints come from one file.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
import os
import sys
import time
import warnings
from collections import defaultdict
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gromp_envs.configuration import add_set_argument, apply_assignments
from gromp_envs.data.schema import EXPERT_STYLES
from gromp_envs.tasks.registry import TaskTable, task_names
from gromp_policies.manifold import FRAMES, VARIANTS

from . import stats
from .provenance import reports_provenance
from .runner import predict_actor, run_episode

#: Tasks of the study: short name -> registered env id (live view of the task registry).
TASK_IDS: TaskTable[str] = TaskTable(lambda t: t.env_id)
#: Radial clearance of each task (m), the tolerance of the held-out coverage check
#: (``TaskSpec.clearance``): peg 0.25 mm, USB-A shell 0.15 mm per side, battery cover 0.2 mm to
#: its grooves, nut 0.15 mm (difference of the bolt and nut ridge helix radii).
CLEARANCE: TaskTable[float] = TaskTable(lambda t: t.clearance)
#: Scale of the start-spread keywords in the "handoff" spread (``(lo, hi)`` ranges keep ``lo``).
HANDOFF_SCALE = 0.25
#: Steps per chunk of the chunked error models (the sweep executes 4 of 8 predicted poses).
CHUNK = 4
#: AR(1) coefficient of the ``dp`` error model's chunk offsets and tilts.
DP_CORRELATION = 0.7
#: The acceptance bound of the goal-displacement criterion (m).
PUSH_BOUND = 5e-5
ERROR_KINDS = ("none", "lateral", "tilt", "jitter", "dp")
SPREADS = ("default", "handoff")
#: Expert styles (``gromp_envs.experts.make_expert(env, style=...)``) of demos and rollouts.
STYLES = EXPERT_STYLES


def condition_name(spread: str, style: str = "clean") -> str:
    """Key of a (spread, expert style) condition: ``"default"``, ``"handoff+kinesthetic"``..."""
    return spread if style == "clean" else f"{spread}+{style}"


def split_condition(condition: str) -> tuple[str, str]:
    """``(spread, style)`` of a condition key (see :func:`condition_name`)."""
    spread, _, style = condition.partition("+")
    return spread, style or "clean"


def _make_expert(env: Any, style: str):
    from gromp_envs.experts import make_expert

    return make_expert(env) if style == "clean" else make_expert(env, style=style)


# ================================================================================ statistics


def format_rate(successes: int, n: int) -> str:
    """``k/n [lo, hi]`` with the Wilson interval."""
    lo, hi = stats.rate_interval(successes, n)
    return f"{successes}/{n} [{lo:.2f}, {hi:.2f}]"


def mcnemar_exact(a: Sequence[bool], b: Sequence[bool]) -> float:
    """Two-sided exact McNemar p-value of paired outcomes (binomial test on discordant pairs)."""
    if len(a) != len(b):
        raise ValueError("paired outcomes must have the same length")
    only_a = sum(1 for x, y in zip(a, b, strict=True) if x and not y)
    only_b = sum(1 for x, y in zip(a, b, strict=True) if y and not x)
    return stats.mcnemar_exact(only_a, only_b)


# ================================================================================ configuration


@dataclass(frozen=True)
class ErrorModel:
    """A controlled command error: ``kind`` in :data:`ERROR_KINDS`, ``magnitude`` in m or rad."""

    kind: str
    magnitude: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in ERROR_KINDS:
            raise ValueError(f"unknown error kind {self.kind!r}; choose from {ERROR_KINDS}")
        if not (math.isfinite(self.magnitude) and self.magnitude >= 0):
            raise ValueError(f"error magnitude must be >= 0, got {self.magnitude}")

    @property
    def name(self) -> str:
        if self.kind == "none":
            return "none"
        if self.kind == "tilt":
            return f"tilt {math.degrees(self.magnitude):g} deg"
        return f"{self.kind} {self.magnitude * 1e3:g} mm"

    @classmethod
    def parse(cls, text: str) -> ErrorModel:
        """``"none"``, ``"lateral:1mm"``, ``"tilt:2deg"``, ``"jitter:0.5mm"``, ``"dp:1mm"``."""
        if text == "none":
            return cls("none")
        kind, _, value = text.partition(":")
        units = {"mm": 1e-3, "m": 1.0, "deg": math.pi / 180, "rad": 1.0}
        for unit in sorted(units, key=len, reverse=True):
            if value.endswith(unit):
                return cls(kind, float(value[: -len(unit)]) * units[unit])
        raise ValueError(f"error {text!r}: give a unit (mm, m, deg, rad), e.g. lateral:1mm")


@dataclass(frozen=True)
class Block:
    """A product of arms run under ``errors`` on one ``spread``: every ``(variant, frame,
    demonstrations, dim)``, plus the no-projection arm."""

    name: str
    spread: str
    variants: tuple[str, ...]
    frames: tuple[str, ...]
    demo_counts: tuple[int, ...]
    dims: tuple[int, ...]
    errors: tuple[ErrorModel, ...]
    #: Expert style of the block's demonstrations and rollouts (see :data:`STYLES`).
    style: str = "clean"

    @property
    def condition(self) -> str:
        return condition_name(self.spread, self.style)


@dataclass(frozen=True)
class BanditSpec:
    """The bandit sanity check: per task and variant, ``trials`` rollouts under ``error`` with
    the arm the bandit selects (prior from the ``demos``-demonstration manifold)."""

    trials: int = 60
    demos: int = 10
    error: ErrorModel = ErrorModel("dp", 1e-3)
    step_size: float = 0.025
    epsilon: float = 0.1
    variants: tuple[str, ...] = VARIANTS
    spread: str = "default"


@dataclass(frozen=True)
class StudyConfig:
    """One study (see the module docstring and :data:`PROFILES`)."""

    tasks: tuple[str, ...]
    blocks: tuple[Block, ...]
    seeds: int
    horizon: int = 256
    bandit: BanditSpec | None = field(default_factory=BanditSpec)
    seed: int = 0
    tactile: str = "direct"
    realism: str = "ideal"
    #: Demonstration counts of the goal-displacement and coverage tables (no rollouts: cheap).
    displacement_demos: tuple[int, ...] = (10, 20, 100)

    def __post_init__(self) -> None:
        unknown = [t for t in self.tasks if t not in TASK_IDS]
        if unknown:
            raise ValueError(f"unknown task(s) {unknown}; choose from {sorted(TASK_IDS)}")
        from gromp_envs.core.realism import RUNGS

        if self.realism not in RUNGS:
            raise ValueError(f"unknown realism rung {self.realism!r}; choose from {list(RUNGS)}")
        for b in self.blocks:
            if b.spread not in SPREADS:
                raise ValueError(f"block {b.name}: spread must be one of {SPREADS}")
            if b.style not in STYLES:
                raise ValueError(f"block {b.name}: style must be one of {STYLES}")
            for v in b.variants:
                try:
                    manifold_options(v)
                except ValueError as err:
                    raise ValueError(f"block {b.name}: {err}") from None
            if any(d not in range(7) for d in b.dims):
                raise ValueError(f"block {b.name}: dims must lie in 0..6")
            if any(f not in FRAMES for f in b.frames):
                raise ValueError(f"block {b.name}: frames must be 'object' or 'tool'")
        if self.seeds < 1 or self.horizon < 1:
            raise ValueError("seeds and horizon must be >= 1")

    @property
    def max_demos(self) -> dict[str, int]:
        """Demonstrations needed per condition (spread and expert style)."""
        need: dict[str, int] = defaultdict(int)
        for b in self.blocks:
            need[b.condition] = max(need[b.condition], *b.demo_counts)
        if self.bandit is not None:
            need[self.bandit.spread] = max(need[self.bandit.spread], self.bandit.demos)
        if self.displacement_demos:
            need["default"] = max(need["default"], *self.displacement_demos)
        return dict(need)

    def to_dict(self) -> dict[str, Any]:
        return json.loads(json.dumps(dataclasses.asdict(self)))


def manifold_options(name: str) -> dict[str, Any]:
    """``TaskManifold.fit`` keywords of an arm's manifold name.

    ``"paper"`` is the paper's method exactly (``PAPER``); another variant name (``"goal"``,
    ``"phase"``) is the package's default GrOMP on it (its default projection, spin handling);
    ``"<variant>-hard"`` / ``"<variant>-tube"`` name the projection explicitly.

    Raises:
        ValueError: an unknown variant or projection.
    """
    from gromp_policies.manifold import PAPER, PROJECTIONS

    if name == "paper":
        return dict(PAPER)
    variant, _, projection = name.partition("-")
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant in manifold {name!r}; choose from {list(VARIANTS)}")
    if projection and projection not in PROJECTIONS:
        raise ValueError(f"unknown projection in manifold {name!r}; choose from {PROJECTIONS}")
    return {"variant": variant} | ({"projection": projection} if projection else {})


def _errors(*texts: str) -> tuple[ErrorModel, ...]:
    return tuple(ErrorModel.parse(t) for t in texts)


_ALL_DIMS = tuple(range(7))
_VARIANTS = VARIANTS

PROFILES: dict[str, StudyConfig] = {
    # About 1.5 CPU-hours (0.5 CPU-s per rollout on average; see benchmarks/README.md).
    "quick": StudyConfig(
        tasks=task_names(),
        blocks=(
            Block(
                "main",
                "default",
                _VARIANTS,
                ("object",),
                (10, 20),
                _ALL_DIMS,
                _errors("none", "lateral:1mm", "dp:1mm", "dp:2mm"),
            ),
            Block(
                "frame",
                "default",
                ("paper", "phase"),
                ("tool",),
                (20,),
                (1, 2, 3),
                _errors("none", "dp:1mm"),
            ),
            Block(
                "handoff",
                "handoff",
                ("paper", "phase"),
                ("object",),
                (20,),
                (1, 2, 3),
                _errors("none", "dp:1mm"),
            ),
            Block(
                "slip",
                "default",
                ("paper", "phase"),
                tuple(FRAMES),
                (20,),
                (1, 2, 3),
                _errors("none", "dp:1mm"),
                style="kinesthetic",
            ),
        ),
        seeds=10,
        bandit=BanditSpec(trials=60, demos=10, variants=("paper", "phase")),
    ),
    # About 5 CPU-hours: use --workers (estimate in benchmarks/README.md).
    "full": StudyConfig(
        tasks=task_names(),
        blocks=(
            Block(
                "main",
                "default",
                _VARIANTS,
                ("object",),
                (10, 20, 100),
                _ALL_DIMS,
                _errors(
                    "none",
                    "lateral:1mm",
                    "lateral:2mm",
                    "tilt:2deg",
                    "jitter:1mm",
                    "dp:0.5mm",
                    "dp:1mm",
                    "dp:2mm",
                ),
            ),
            Block(
                "frame",
                "default",
                _VARIANTS,
                ("tool",),
                (20, 100),
                _ALL_DIMS,
                _errors("none", "lateral:1mm", "dp:1mm"),
            ),
            Block(
                "handoff",
                "handoff",
                _VARIANTS,
                ("object",),
                (10, 20, 100),
                _ALL_DIMS,
                _errors("none", "lateral:1mm", "dp:1mm"),
            ),
            Block(
                "slip",
                "default",
                _VARIANTS,
                tuple(FRAMES),
                (20, 100),
                _ALL_DIMS,
                _errors("none", "lateral:1mm", "dp:1mm"),
                style="kinesthetic",
            ),
        ),
        seeds=10,
        bandit=BanditSpec(trials=60, demos=10),
    ),
    # The scripted expert through the default GrOMP and the paper's at every dim (clean expert,
    # 20 clean demos, true in-hand pose), alone and with a Diffusion-Policy-like drift.
    "default-check": StudyConfig(
        tasks=task_names(),
        blocks=(
            Block(
                "check",
                "default",
                ("paper", "goal", "paper-tube", "goal-hard", "phase"),
                ("object",),
                (20,),
                (1, 2, 3, 4, 5, 6),
                _errors("none", "dp:1mm", "dp:2mm"),
            ),
        ),
        seeds=4,
        bandit=None,
        displacement_demos=(20,),
    ),
    # Seconds; for tests only (no statistical meaning).
    "tiny": StudyConfig(
        tasks=("peg",),
        blocks=(
            Block(
                "main", "default", _VARIANTS, ("object",), (3,), (1, 6), _errors("none", "dp:1mm")
            ),
            Block(
                "frame",
                "default",
                ("paper",),
                ("tool",),
                (3,),
                (1,),
                _errors(
                    "none",
                ),
            ),
        ),
        seeds=1,
        horizon=60,
        bandit=BanditSpec(trials=2, demos=3, variants=("phase",)),
        displacement_demos=(3,),
    ),
}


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


def _env(task: str, condition: str, horizon: int, tactile: str, realism: str = "ideal"):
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
    env = _env(task, spread, 256, tactile, realism)
    expert = _make_expert(env, split_condition(spread)[1])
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
        self.expert = _make_expert(env, style)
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
def _manifold(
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
    base = _env(job.task, job.spread, config.horizon, config.tactile, config.realism)
    env = base
    arm = job.arm
    if arm.variant is not None:
        m = _manifold(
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
    _set_single_thread()
    config = _config_from_json(cfg)
    return [run_rollout(j, config, Path(out)) for j in jobs]


def _set_single_thread() -> None:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


class RolloutStore:
    """Append-only ``rollouts.jsonl`` of finished rollouts, keyed by :meth:`Job.key`."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.rows: dict[str, dict[str, Any]] = {}
        if path.exists():
            for line in path.read_text().splitlines():
                try:
                    row = json.loads(line)
                except json.JSONDecodeError:
                    continue  # a line cut by a kill
                self.rows[row["key"]] = row

    def add(self, rows: Iterable[dict[str, Any]]) -> None:
        with self.path.open("a") as f:
            for row in rows:
                self.rows[row["key"]] = row
                f.write(json.dumps(row) + "\n")
            f.flush()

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


# ================================================================================ analyses


def goal_displacement(manifold: Any, demos: Sequence[dict[str, np.ndarray]]) -> dict[str, list]:
    """Project the demonstrations' own final object poses at every dim.

    Returns ``moved_mean`` / ``moved_max`` (distance the projection moves them) and
    ``push_mean`` / ``push_max`` (increase of their distance to their mean position), per dim
    0..6, in metres.
    """
    F = np.stack([d["T_so"][-1] for d in demos])
    if manifold.frame == "tool":
        raise ValueError("goal_displacement measures object-frame manifolds")
    c = F[:, :3, 3].mean(axis=0)
    before = np.linalg.norm(F[:, :3, 3] - c, axis=1)
    out: dict[str, list] = {"moved_mean": [], "moved_max": [], "push_mean": [], "push_max": []}
    for dim in range(7):
        P = manifold.project(F, dim)
        moved = np.linalg.norm(P[:, :3, 3] - F[:, :3, 3], axis=1)
        push = np.linalg.norm(P[:, :3, 3] - c, axis=1) - before
        out["moved_mean"].append(float(moved.mean()))
        out["moved_max"].append(float(moved.max()))
        out["push_mean"].append(float(push.mean()))
        out["push_max"].append(float(push.max()))
    return out


def run_bandit(
    task: str, variant: str, config: StudyConfig, out: Path, store: RolloutStore, log
) -> dict[str, Any]:
    """The bandit sanity check for one task and variant (rollouts shared with the grid)."""
    from gromp_policies.bandit import ManifoldBandit

    spec = config.bandit
    assert spec is not None
    m = _manifold(
        task,
        spec.spread,
        variant,
        "object",
        spec.demos,
        os.fspath(out),
        config.seed,
        config.tactile,
        config.realism,
    )
    seed = int(
        np.random.SeedSequence([config.seed, 29, list(TASK_IDS).index(task)]).generate_state(1)[0]
    )
    bandit = ManifoldBandit.from_manifold(
        m,
        rule="paper",
        step_size=spec.step_size,
        epsilon=spec.epsilon,
        trials_per_update=1,
        seed=seed,
    )
    arms, outcomes = [], []
    for trial in range(spec.trials):
        dim = bandit.select()
        job = Job(task, spec.spread, spec.error, Arm(variant, "object", spec.demos, dim), trial)
        got = store.outcome(job)
        if got is None:
            store.add([run_rollout(job, config, out)])
            got = store.outcome(job)
        bandit.record(bool(got))
        arms.append(dim)
        outcomes.append(bool(got))
    return {
        "task": task,
        "variant": variant,
        "prior": (1.0 - m.projection_loss()).tolist(),
        "history": bandit.history.tolist(),
        "arms": arms,
        "successes": outcomes,
        "greedy_start": int(np.argmax(1.0 - m.projection_loss())),
        "greedy_end": bandit.greedy_arm,
    }


def success_table(
    config: StudyConfig, store: RolloutStore
) -> dict[tuple[str, str, str, str, str, int, int], tuple[int, int]]:
    """``{(task, spread, error, variant|"none", frame, demos, dim): (successes, trials)}``
    over the profile's seeds (dim -1 for no projection)."""
    table: dict = {}
    for job in block_jobs(config):
        got = store.outcome(job)
        if got is None:
            continue
        a = job.arm
        key = (job.task, job.spread, job.error.name, a.variant or "none", a.frame, a.demos, a.dim)
        s, n = table.get(key, (0, 0))
        table[key] = (s + int(got), n + 1)
    return table


# ================================================================================ report


def _md_table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def displacement_markdown(disp: dict, config: StudyConfig) -> list[str]:
    lines = [
        "### Goal displacement: the demonstrations' own final poses, projected",
        "",
        "Per cell: distance the projection moves the assembled poses (mean, mm) / increase of "
        "their distance to their mean position (max over demonstrations, mm). Criterion: "
        f"increase <= {PUSH_BOUND * 1e3:.2f} mm at every dim >= 1.",
        "",
    ]
    for spread in sorted({k[1] for k in disp}):
        lines.append(f"Spread `{spread}`:")
        lines.append("")
        rows = []
        for (task, sp, variant, n), d in sorted(disp.items()):
            if sp != spread:
                continue
            cells = [
                f"{d['moved_mean'][i] * 1e3:.2f} / {d['push_max'][i] * 1e3:+.2f}"
                for i in range(1, 7)
            ]
            worst = max(d["push_max"][1:])
            ok = "yes" if worst <= PUSH_BOUND else "no"
            rows.append([task, variant, str(n), *cells, f"{worst * 1e3:+.3f} ({ok})"])
        lines += _md_table(
            ["task", "variant", "demos", *[f"dim {i}" for i in range(1, 7)], "worst push (meets)"],
            rows,
        )
        lines.append("")
        for variant in sorted({k[2] for k in disp if k[1] == spread}):
            worst = {
                (k[0], k[3]): max(d["push_max"][1:])
                for k, d in disp.items()
                if k[1] == spread and k[2] == variant
            }
            (task, n), w = max(worst.items(), key=lambda kv: kv[1])
            verdict = "meets" if w <= PUSH_BOUND else "misses"
            lines.append(
                f"- `{variant}` {verdict} the criterion on {len(worst)} task/demo-count cells: "
                f"worst increase {w * 1e3:+.3f} mm ({task}, {n} demos)."
            )
        lines.append("")
    return lines


def coverage_markdown(cov: dict) -> list[str]:
    lines = [
        "### Held-out coverage (TaskManifold.coverage, 5-fold by demonstration)",
        "",
        "Largest distance a held-out demonstration's final pose is moved by the projection (mm) "
        "per dim; the tolerance is the task's clearance. `prior` = the loss prior's dim.",
        "",
    ]
    rows = []
    for (task, spread, variant, n), c in sorted(cov.items()):
        rows.append(
            [task, spread, variant, str(n), str(c["best_dim"])]
            + [f"{x * 1e3:.2f}" for x in c["shift_max"][1:6]]
            + [f"{c['tolerance'] * 1e3:.2f}", ",".join(map(str, c["thin_dims"])) or "-"]
        )
    lines += _md_table(
        [
            "task",
            "spread",
            "variant",
            "demos",
            "prior",
            "dim 1",
            "dim 2",
            "dim 3",
            "dim 4",
            "dim 5",
            "clearance",
            "dims over",
        ],
        rows,
    )
    return lines + [""]


def success_markdown(table: dict, config: StudyConfig) -> list[str]:
    lines: list[str] = []
    for b in config.blocks:
        lines += [
            f"### Success, block `{b.name}` (`{b.condition}`, frame {'/'.join(b.frames)}, "
            f"{config.seeds} trials per cell, same seeds across arms)",
            "",
            "Cells: successes/trials [95% Wilson interval]; `no proj.` is the same expert with the "
            "same errors driving the env directly.",
            "",
        ]
        for task in config.tasks:
            rows = []
            for err in b.errors:
                base = table.get((task, b.condition, err.name, "none", "object", 0, -1))
                for v in b.variants:
                    for f in b.frames:
                        for n in b.demo_counts:
                            cells = []
                            for d in b.dims:
                                got = table.get((task, b.condition, err.name, v, f, n, d))
                                cells.append(format_rate(*got) if got else "n/a")
                            rows.append(
                                [
                                    err.name,
                                    Arm(v, f, n, 0).label,
                                    format_rate(*base) if base else "n/a",
                                    *cells,
                                ]
                            )
            lines.append(f"**{task}**")
            lines.append("")
            lines += _md_table(["error", "arm", "no proj.", *[f"dim {d}" for d in b.dims]], rows)
            lines.append("")
    return lines


def prior_dim_markdown(config: StudyConfig, store: RolloutStore, cov: dict) -> list[str]:
    """Success at the dimension the loss prior picks (``best_dim``), per variant, against no
    projection on the same seeds (difference and exact McNemar p)."""
    lines = [
        "### Success at the prior's dimension (`argmin L_proj`, what the bandit starts from)",
        "",
        "Per cell: successes/trials [95% Wilson] at the prior's dim (in brackets after the "
        "variant), and the paired difference to no projection with its exact McNemar p.",
        "",
    ]
    for b in config.blocks:
        if "object" not in b.frames:
            continue
        rows = []
        for task in config.tasks:
            for err in b.errors:
                base_jobs = [Job(task, b.condition, err, Arm(), t) for t in range(config.seeds)]
                base = [store.outcome(j) for j in base_jobs]
                if any(x is None for x in base):
                    continue
                cells = []
                for v in b.variants:
                    for n in b.demo_counts:
                        c = cov.get((task, b.condition, v, n))
                        if c is None or c["best_dim"] not in b.dims:
                            cells.append("n/a")
                            continue
                        d = c["best_dim"]
                        got = [
                            store.outcome(Job(task, b.condition, err, Arm(v, "object", n, d), t))
                            for t in range(config.seeds)
                        ]
                        if any(x is None for x in got):
                            cells.append("n/a")
                            continue
                        diff = (sum(got) - sum(base)) / len(base)
                        cells.append(
                            f"(dim {d}) {format_rate(sum(got), len(got))}, "
                            f"{diff:+.1f} p={mcnemar_exact(got, base):.2f}"
                        )
                rows.append([task, err.name, format_rate(sum(base), len(base)), *cells])
        if not rows:
            continue
        header = [f"{v}, {n}" for v in b.variants for n in b.demo_counts]
        lines.append(f"Block `{b.name}` (`{b.condition}`):")
        lines.append("")
        lines += _md_table(["task", "error", "no proj.", *header], rows)
        lines.append("")
    return lines


def bandit_markdown(results: list[dict], table: dict, config: StudyConfig) -> list[str]:
    spec = config.bandit
    if not results or spec is None:
        return []
    lines = [
        f"### Bandit sanity ({spec.trials} trials, error {spec.error.name}, prior from "
        f"{spec.demos} demonstrations, gamma {spec.step_size}, epsilon {spec.epsilon}, K = 1)",
        "",
        "`succeeds` = the final greedy dim's rate in the success grid (same error and demos, "
        "if measured there).",
        "",
    ]
    rows = []
    for r in results:
        got = table.get(
            (
                r["task"],
                spec.spread,
                spec.error.name,
                r["variant"],
                "object",
                spec.demos,
                r["greedy_end"],
            )
        )
        rows.append(
            [
                r["task"],
                r["variant"],
                str(r["greedy_start"]),
                str(r["greedy_end"]),
                format_rate(sum(r["successes"]), len(r["successes"])),
                format_rate(*got) if got else "n/a",
                " ".join(str(x) for x in np.bincount(r["arms"], minlength=7)),
            ]
        )
    lines += _md_table(
        [
            "task",
            "variant",
            "prior's arm",
            "greedy after",
            "bandit trials",
            "succeeds",
            "pulls per arm 0..6",
        ],
        rows,
    )
    return lines + [""]


def plot_success(table: dict, config: StudyConfig, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    b = config.blocks[0]
    errs = list(b.errors)
    fig, axes = plt.subplots(
        len(errs),
        len(config.tasks),
        figsize=(4 * len(config.tasks), 3.0 * len(errs)),
        squeeze=False,
    )
    colors = {"paper": "tab:blue", "goal": "tab:green", "phase": "tab:purple"}
    styles = ["o-", "s--", "^:"]
    series = [(v, n) for v in b.variants for n in b.demo_counts]
    for r, err in enumerate(errs):
        for c, task in enumerate(config.tasks):
            ax = axes[r][c]
            base = table.get((task, b.condition, err.name, "none", "object", 0, -1))
            if base:
                ax.axhline(base[0] / base[1], color="k", ls="--", lw=1, label="no projection")
            for j, (v, n) in enumerate(series):
                k = b.demo_counts.index(n)
                pts = [
                    (d, table[(task, b.condition, err.name, v, "object", n, d)])
                    for d in b.dims
                    if (task, b.condition, err.name, v, "object", n, d) in table
                ]
                if not pts:
                    continue
                # spread the series sideways so that equal rates stay visible
                x = np.array([p[0] for p in pts]) + 0.5 * (j - (len(series) - 1) / 2) / len(series)
                rate = np.array([s / m for _, (s, m) in pts])
                ci = np.array([stats.rate_interval(s, m) for _, (s, m) in pts])
                ax.errorbar(
                    x,
                    rate,
                    yerr=[rate - ci[:, 0], ci[:, 1] - rate],
                    fmt=styles[k % 3],
                    color=colors.get(v, "gray"),
                    capsize=1.5,
                    ms=3.5,
                    lw=1,
                    elinewidth=0.6,
                    alpha=0.9,
                    label=f"{v}, {n} demos",
                )
            ax.set(
                title=f"{task}, error {err.name}",
                xlabel="manifold dimension i",
                ylabel="success rate",
                ylim=(-0.05, 1.05),
                xticks=range(7),
            )
            ax.grid(alpha=0.3)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8)
    fig.suptitle(
        f"success vs fixed manifold dimension, {config.seeds} trials per point "
        "(95% Wilson intervals); dashed: no projection",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0.05, 1, 0.97))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_bandit(results: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(dict.fromkeys(r["task"] for r in results))
    variants = list(dict.fromkeys(r["variant"] for r in results))
    fig, axes = plt.subplots(
        len(variants), len(tasks), figsize=(4 * len(tasks), 3.0 * len(variants)), squeeze=False
    )
    for r in results:
        ax = axes[variants.index(r["variant"])][tasks.index(r["task"])]
        hist = np.asarray(r["history"])
        for arm in range(hist.shape[1]):
            ax.plot(np.arange(len(hist)), hist[:, arm], label=f"i={arm}")
        ax.set(title=f"{r['task']}, {r['variant']}", xlabel="trial", ylabel="Q(i)")
        ax.grid(alpha=0.3)
    axes[0][-1].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_displacement(disp: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = [t for t in TASK_IDS if any(k[0] == t for k in disp)]
    fig, axes = plt.subplots(1, len(tasks), figsize=(4 * len(tasks), 3.2), squeeze=False)
    colors = {"paper": "tab:blue", "goal": "tab:green", "phase": "tab:purple"}
    for (task, spread, variant, n), d in sorted(disp.items()):
        if spread != "default":
            continue
        ax = axes[0][tasks.index(task)]
        ax.plot(
            range(1, 7),
            np.array(d["push_max"][1:]) * 1e3,
            "o-",
            color=colors.get(variant, "gray"),
            alpha=0.4 + 0.6 * (n == max(k[3] for k in disp if k[0] == task and k[2] == variant)),
            label=f"{variant}, {n}",
        )
    for ax, task in zip(axes[0], tasks, strict=True):
        ax.axhline(PUSH_BOUND * 1e3, color="k", ls="--", lw=1)
        ax.set_yscale("symlog", linthresh=0.01)
        ax.set(
            title=task,
            xlabel="manifold dimension i",
            ylabel="final poses pushed from goal, max (mm)",
        )
        ax.grid(alpha=0.3)
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ================================================================================ driver


def physics_fingerprint(task: str, seed: int, tactile: str, realism: str = "ideal") -> str:
    """Digest of one seeded, noiseless expert episode (steps and final object pose to 0.1 um):
    cached rollouts are only valid for the simulator that produced them."""
    import hashlib

    from gromp_envs.experts import make_expert

    env = _env(task, "default", 256, tactile, realism)
    expert = make_expert(env)
    env_seed, expert_seed = attempt_seeds(seed, 0)
    ep = run_episode(
        env,
        predict_actor(expert),
        env_seed,
        on_reset=lambda obs, info: expert.reset(seed=expert_seed),
        judge=False,
    )
    final = np.round(np.asarray(ep.info["T_so"]) * 1e7).astype(np.int64)
    return hashlib.sha256(final.tobytes() + str(ep.steps).encode()).hexdigest()[:16]


def check_identity(config: StudyConfig, out: Path, log=print) -> dict[str, Any]:
    """Refuse an ``out`` whose cached demonstrations and rollouts came from other settings.

    The identity is what a rollout's outcome depends on besides its key: base seed, horizon,
    tactile mode, judge version, the error models' constants, the handoff scale, the envs'
    ``physics_digest`` per task and spread, and a behavioural fingerprint per task (one seeded
    expert episode, which also covers the expert's code). The grid (tasks, blocks, seeds) may
    change between runs: rollouts already done are reused, missing ones are run.
    """
    from gromp_envs.core.base import JUDGE_VERSION

    path = out / "identity.json"
    old = json.loads(path.read_text()) if path.exists() else {}
    ident = {
        "seed": config.seed,
        "horizon": config.horizon,
        "tactile": config.tactile,
        "realism": config.realism,
        "judge_version": JUDGE_VERSION,
        "handoff_scale": HANDOFF_SCALE,
        "chunk": CHUNK,
        "dp_correlation": DP_CORRELATION,
        "physics": dict(old.get("physics", {})),
    }
    spreads = sorted({split_condition(b.condition)[0] for b in config.blocks} | {"default"})
    for task in config.tasks:
        # the env's own digest (model, configuration incl. reset spread, gel, judge, simulation
        # source) per spread, and a behavioural one (a seeded expert episode: covers the expert)
        fps = {
            f"{task}/{spread}": getattr(
                _env(task, spread, config.horizon, config.tactile, config.realism).unwrapped,
                "physics_digest",
                "n/a",
            )
            for spread in spreads
        }
        fps[f"{task}/expert"] = physics_fingerprint(
            task, config.seed, config.tactile, config.realism
        )
        for key, fp in fps.items():
            if ident["physics"].get(key, fp) != fp:
                raise ValueError(
                    f"{out}: the simulator changed since its rollouts were recorded ({key} "
                    f"fingerprint {ident['physics'][key]} -> {fp}); use a fresh --out"
                )
            ident["physics"][key] = fp
    diff = [k for k in ident if k != "physics" and k in old and old[k] != ident[k]]
    if diff:
        changes = ", ".join(f"{k}: {old[k]!r} -> {ident[k]!r}" for k in diff)
        raise ValueError(f"{out} holds a study with other settings ({changes}); use another --out")
    path.write_text(json.dumps(ident, indent=1))
    return ident


def run_study(
    config: StudyConfig, out: Path, workers: int = 1, log=print, rollouts: bool = True
) -> dict[str, Any]:
    """Run (or resume) the study into ``out`` and write its tables and figures.

    With ``rollouts=False`` only the demonstrations are collected and the goal-displacement and
    held-out coverage tables written (minutes instead of CPU-hours); the success, prior-dim and
    bandit tables need the rollouts."""
    from gromp_envs.core.base import JUDGE_VERSION
    from gromp_policies.manifold import VARIANTS

    out.mkdir(parents=True, exist_ok=True)
    check_identity(config, out, log)
    (out / "config.json").write_text(json.dumps(config.to_dict(), indent=1))

    log(
        f"projection study: tasks {list(config.tasks)}, {config.seeds} trials per cell, horizon "
        f"{config.horizon} steps, tactile={config.tactile!r}, realism={config.realism!r} (the "
        "expert reads privileged state: "
        f"this study is about projection, not sensing), oracle T_to, judge v{JUDGE_VERSION}"
    )
    t0 = time.perf_counter()
    log("demonstrations:")
    for spread, n in sorted(config.max_demos.items()):
        for task in config.tasks:
            collect_demos(task, spread, n, config.seed, config.tactile, out, log, config.realism)

    # goal displacement and held-out coverage (cheap, no rollouts)
    disp: dict = {}
    cov: dict = {}
    cells = [
        (task, b.condition, v, n)
        for b in config.blocks
        for task in config.tasks
        for v in b.variants
        for n in b.demo_counts
    ]
    cells += [
        (task, "default", v, n)
        for task in config.tasks
        for v in VARIANTS
        for n in config.displacement_demos
    ]
    for key in sorted(set(cells)):
        task, spread, v, n = key
        m = _manifold(
            task,
            spread,
            v,
            "object",
            n,
            os.fspath(out),
            config.seed,
            config.tactile,
            config.realism,
        )
        demos = collect_demos(
            task, spread, n, config.seed, config.tactile, out, log, config.realism
        )
        disp[key] = goal_displacement(m, demos)
        c = m.coverage(tolerance=CLEARANCE[task])
        cov[key] = {
            "best_dim": c.best_dim,
            "shift_max": c.shift_max.tolist(),
            "shift_mean": c.shift_mean.tolist(),
            "tolerance": c.tolerance,
            "thin_dims": list(c.thin_dims),
        }

    store = RolloutStore(out / "rollouts.jsonl")
    jobs = block_jobs(config) if rollouts else []
    log(f"rollouts: {len(jobs)} in the grid, {sum(j.key() in store.rows for j in jobs)} done")
    run_jobs(jobs, config, out, store, workers, log)
    bandit_results = []
    if config.bandit is not None and rollouts:
        log("bandit sanity:")
        for task in config.tasks:
            for v in config.bandit.variants:
                r = run_bandit(task, v, config, out, store, log)
                log(
                    f"  {task}/{v}: greedy arm {r['greedy_start']} -> {r['greedy_end']}, "
                    f"{sum(r['successes'])}/{len(r['successes'])} successes"
                )
                bandit_results.append(r)
    table = success_table(config, store) if rollouts else {}

    lines = [
        "## Projection study",
        "",
        f"Profile: {config.seeds} trials per cell on the same seeds across arms; horizon "
        f"{config.horizon} steps; scripted expert with controlled command errors; oracle T_to; "
        f"tactile={config.tactile!r}; realism={config.realism!r} (the expert reads privileged "
        "state; the study is about "
        f"projection); judge v{JUDGE_VERSION} (`check_success()`).",
        "",
    ]
    lines += displacement_markdown(disp, config)
    lines += coverage_markdown(cov)
    if rollouts:
        lines += prior_dim_markdown(config, store, cov)
        lines += success_markdown(table, config)
        lines += bandit_markdown(bandit_results, table, config)
    text = "\n".join(lines)
    (out / "tables.md").write_text(text + "\n")
    summary = {
        "judge_version": JUDGE_VERSION,
        "displacement": {"|".join(map(str, k)): v for k, v in disp.items()},
        "coverage": {"|".join(map(str, k)): v for k, v in cov.items()},
        "success": {"|".join(map(str, k)): list(v) for k, v in table.items()},
        "bandit": bandit_results,
        "seconds": time.perf_counter() - t0,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    if rollouts:
        plot_success(table, config, out / "success_vs_dim.png")
    plot_displacement(disp, out / "goal_displacement.png")
    if bandit_results:
        plot_bandit(bandit_results, out / "bandit_q.png")
    print(text)
    log(f"wrote {out}/tables.md, summary.json and figures ({time.perf_counter() - t0:.0f} s)")
    return summary


@reports_provenance
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.projection_study",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--profile", choices=sorted(PROFILES), default="quick")
    parser.add_argument(
        "--out", type=Path, default=None, help="default outputs/projection-<profile>"
    )
    parser.add_argument("--tasks", nargs="+", choices=sorted(TASK_IDS), default=None)
    parser.add_argument("--seeds", type=int, default=None, help="trials per cell")
    parser.add_argument("--workers", type=int, default=1, help="parallel rollout processes")
    parser.add_argument("--seed", type=int, default=None, help="base seed (demos and trials)")
    parser.add_argument("--realism", default=None, help="realism rung: ideal, lab or field")
    parser.add_argument(
        "--tables-only",
        action="store_true",
        help="only the goal-displacement and coverage tables (no rollouts, no bandit)",
    )
    add_set_argument(parser, "seeds=5")
    args = parser.parse_args(argv)
    config = PROFILES[args.profile]
    changes = {
        k: v
        for k, v in (
            ("tasks", tuple(args.tasks) if args.tasks else None),
            ("seeds", args.seeds),
            ("seed", args.seed),
            ("realism", args.realism),
        )
        if v is not None
    }
    if changes:
        config = dataclasses.replace(config, **changes)
    try:
        config = apply_assignments(config, args.set)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    out = args.out or Path("outputs") / f"projection-{args.profile}"
    _set_single_thread()
    run_study(
        config,
        out,
        workers=args.workers,
        log=lambda *a: print(*a, file=sys.stderr),
        rollouts=not args.tables_only,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
