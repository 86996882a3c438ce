"""The projection study's configuration: tasks, conditions, error models, blocks, profiles.

Part of :mod:`benchmarks.projection_study` (which re-exports every name).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from gromp_envs.data.schema import EXPERT_STYLES
from gromp_envs.tasks.registry import TaskTable, task_names
from gromp_policies.manifold import FRAMES, VARIANTS

from . import stats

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


def make_study_expert(env: Any, style: str):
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
