"""Success rate and episode lengths of the scripted experts.

Usage::

    python -m benchmarks.experts [--tasks peg nut usb battery] [--episodes 100] [--seed 0]
                                 [--styles clean kinesthetic] [--collect-dir DIR]
                                 [--realism ideal|lab|field] [--tactile flow|direct]

Episode ``k`` uses the same seeds as attempt ``k`` of ``python -m gromp_envs.data.collect``
with the same ``--seed``, so the printed success rate is the fraction of collection attempts
that become demonstrations. ``--collect-dir`` additionally collects ``--episodes`` successful
demonstrations per task into ``DIR`` (a fresh datasets root) and reports the collection time
and the dataset size on disk. Tasks whose environment is not available are reported and skipped.
``--styles`` picks the expert styles (default both; see :func:`gromp_envs.experts.make_expert`);
each line gives the success rate with its 95 % Wilson interval. ``--realism`` runs the experts
at a rung of the realism ladder (:mod:`gromp_envs.core.realism`): they act on the privileged
state, so they stay the ceiling there.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gromp_envs.cli_args import positive_int

from .provenance import reports_provenance
from .runner import predict_actor, run_episode
from .study_kernel import Study, register_study


@dataclass(frozen=True)
class ExpertStats:
    """Outcome of :func:`evaluate_expert`."""

    task: str
    episodes: int
    success_rate: float
    mean_length: float
    std_length: float
    mean_success_length: float
    seconds: float

    style: str = "clean"
    realism: str = "ideal"

    def format(self) -> str:
        from .stats import rate_interval

        lo, hi = rate_interval(round(self.success_rate * self.episodes), self.episodes)
        return (
            f"{self.task:8s} {self.style:11s} {self.realism:6s} "
            f"success {self.success_rate * 100:5.1f}% "
            f"({100 * lo:.0f}-{100 * hi:.0f}%) over {self.episodes} "
            f"episodes | length {self.mean_length:6.1f} +- {self.std_length:5.1f} steps "
            f"(successful: {self.mean_success_length:6.1f}) | {self.seconds / self.episodes:.2f}"
            " s/episode"
        )


def expert_episode(env: Any, expert: Any, seed: int, k: int) -> tuple[bool, int]:
    """Episode ``k`` of collection seed ``seed`` with ``expert`` on ``env``: (success at
    termination, steps), on the seeds of attempt ``k`` of ``gromp_envs.data.collect``."""
    from gromp_envs.data import attempt_seeds

    env_seed, expert_seed = attempt_seeds(seed, k)
    ep = run_episode(
        env,
        predict_actor(expert),
        env_seed,
        on_reset=lambda obs, info: expert.reset(seed=expert_seed),
        judge=False,  # success at termination, as a demonstration counts
    )
    return bool(ep.success), int(ep.steps)


def evaluate_expert(
    task: str, episodes: int = 100, seed: int = 0, style: str = "clean", **env_kwargs
) -> ExpertStats:
    """Run the task's expert (``style``) for ``episodes`` seeded episodes and summarise them."""
    import gymnasium as gym

    import gromp_envs  # noqa: F401
    from gromp_envs.data import get_task
    from gromp_envs.experts import make_expert

    info = get_task(task)
    env = gym.make(info.env_id, **env_kwargs)
    expert = make_expert(env, style=style)
    lengths, success = [], []
    t0 = time.perf_counter()
    try:
        for k in range(episodes):
            ok, steps = expert_episode(env, expert, seed, k)
            lengths.append(steps)
            success.append(ok)
    finally:
        env.close()
    seconds = time.perf_counter() - t0
    return _stats(
        info.name, success, lengths, seconds, style, getattr(env.unwrapped, "realism_name", "")
    )


def _stats(task, success, lengths, seconds, style, realism) -> ExpertStats:
    lengths_a, success_a = np.asarray(lengths, float), np.asarray(success, bool)
    return ExpertStats(
        task=task,
        episodes=len(success),
        success_rate=float(success_a.mean()),
        mean_length=float(lengths_a.mean()),
        std_length=float(lengths_a.std()),
        mean_success_length=float(lengths_a[success_a].mean()) if success_a.any() else float("nan"),
        seconds=seconds,
        style=style,
        realism=str(realism or "ideal"),
    )


# ---------------------------------------------------------------- the study on the kernel
@dataclass(frozen=True)
class ExpertStudyConfig:
    """Preset of the registered study ``experts`` (``python -m benchmarks.study experts``)."""

    tasks: tuple[str, ...] = ("peg", "nut", "usb", "battery")
    styles: tuple[str, ...] = ("clean", "kinesthetic")
    episodes: int = 100
    seed: int = 0
    realism: str = "ideal"
    tactile: str = "flow"

    def __post_init__(self) -> None:
        from gromp_envs.data.schema import EXPERT_STYLES
        from gromp_envs.tasks.registry import task_names

        object.__setattr__(self, "tasks", tuple(self.tasks))
        object.__setattr__(self, "styles", tuple(self.styles))
        for t in self.tasks:
            if t not in task_names():
                raise ValueError(f"unknown task {t!r}; choices: {list(task_names())}")
        for st in self.styles:
            if st not in EXPERT_STYLES:
                raise ValueError(f"unknown expert style {st!r}; choices: {list(EXPERT_STYLES)}")
        if self.episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {self.episodes}")


@dataclass(frozen=True)
class ExpertUnit:
    """One expert episode of the study: task, style and episode index."""

    task: str
    style: str
    episode: int

    def key(self) -> str:
        return f"{self.task}/{self.style}/{self.episode}"


_ENVS: dict[tuple, tuple[Any, Any]] = {}


def _env_and_expert(task: str, style: str, realism: str, tactile: str) -> tuple[Any, Any]:
    """One env and expert per (task, style, rung, tactile) in this process, reused by units."""
    key = (task, style, realism, tactile)
    if key not in _ENVS:
        import gymnasium as gym

        import gromp_envs  # noqa: F401
        from gromp_envs.data import get_task
        from gromp_envs.experts import make_expert

        env = gym.make(get_task(task).env_id, realism=realism, tactile=tactile)
        _ENVS[key] = (env, make_expert(env, style=style))
    return _ENVS[key]


def _plan(config: ExpertStudyConfig) -> list[ExpertUnit]:
    return [
        ExpertUnit(t, st, k)
        for t in config.tasks
        for st in config.styles
        for k in range(config.episodes)
    ]


def _run_unit(unit: ExpertUnit, config: ExpertStudyConfig) -> dict[str, Any]:
    env, expert = _env_and_expert(unit.task, unit.style, config.realism, config.tactile)
    t0 = time.perf_counter()
    ok, steps = expert_episode(env, expert, config.seed, unit.episode)
    return {"success": ok, "steps": steps, "seconds": time.perf_counter() - t0}


def _report(config: ExpertStudyConfig, rows: list[dict[str, Any]]) -> str:
    lines = []
    for t in config.tasks:
        for st in config.styles:
            mine = [r for r in rows if r["key"].startswith(f"{t}/{st}/")]
            stats = _stats(
                t,
                [r["success"] for r in mine],
                [r["steps"] for r in mine],
                sum(r["seconds"] for r in mine),
                st,
                config.realism,
            )
            lines.append(stats.format())
    return "\n".join(lines)


def _identity(config: ExpertStudyConfig) -> dict[str, Any]:
    from gromp_envs.core.base import JUDGE_VERSION

    digests = {}
    for t in config.tasks:
        env, _ = _env_and_expert(t, config.styles[0], config.realism, config.tactile)
        digests[t] = env.unwrapped.physics_digest
    return {
        "seed": config.seed,
        "realism": config.realism,
        "tactile": config.tactile,
        "judge_version": JUDGE_VERSION,
        "physics": digests,
    }


EXPERT_STUDY = register_study(
    Study(
        name="experts",
        description="success rate and episode lengths of the scripted experts",
        config_cls=ExpertStudyConfig,
        plan=_plan,
        run_unit=_run_unit,
        report=_report,
        identity=_identity,
        unit_from_dict=lambda d: ExpertUnit(**d),
        merge=("physics",),  # a folder may gain a task; its recorded tasks must not change
    )
)


def _available(task: str) -> str | None:
    """``None`` if the task's env and expert can be built, else the reason."""
    import gymnasium as gym

    import gromp_envs  # noqa: F401
    from gromp_envs.data import get_task
    from gromp_envs.experts import make_expert

    try:
        env = gym.make(get_task(task).env_id)
    except Exception as err:  # env not landed / not registered
        return f"env unavailable ({type(err).__name__}: {err})"
    try:
        make_expert(env)
    except Exception as err:
        return f"expert unavailable ({type(err).__name__}: {err})"
    finally:
        env.close()
    return None


@reports_provenance
def main(argv: list[str] | None = None) -> int:
    from gromp_envs.core.realism import RUNGS
    from gromp_envs.data import TASKS
    from gromp_envs.data.schema import EXPERT_STYLES
    from gromp_envs.layout import TACTILE_MODES

    p = argparse.ArgumentParser(
        prog="python -m benchmarks.experts", description=__doc__.split("\n")[0]
    )
    p.add_argument("--tasks", nargs="+", choices=sorted(TASKS), default=list(TASKS))
    p.add_argument("--episodes", type=positive_int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--styles", nargs="+", choices=EXPERT_STYLES, default=list(EXPERT_STYLES))
    p.add_argument(
        "--collect-dir",
        default=None,
        help="also collect --episodes demos per task into this (fresh) datasets root",
    )
    p.add_argument("--realism", choices=sorted(RUNGS), default="ideal", help="realism rung")
    p.add_argument("--tactile", choices=TACTILE_MODES, default=None, help="tactile pipeline")
    args = p.parse_args(argv)
    if args.collect_dir is not None:
        root = Path(args.collect_dir)
        if root.exists() and (not root.is_dir() or any(root.iterdir())):
            p.error(f"--collect-dir {args.collect_dir!r} is not a fresh folder (absent or empty)")
    env_kwargs = {"realism": args.realism}
    if args.tactile:
        env_kwargs["tactile"] = args.tactile
    for task in args.tasks:
        reason = _available(task)
        if reason is not None:
            print(f"{task:8s} skipped: {reason}")
            continue
        for style in args.styles:
            stats = evaluate_expert(task, args.episodes, args.seed, style, **env_kwargs)
            print(stats.format(), flush=True)
        if args.collect_dir is not None:
            from gromp_envs.data import collect_demos

            s = collect_demos(
                task,
                args.episodes,
                args.seed,
                data_dir=args.collect_dir,
                progress=False,
                env_kwargs=env_kwargs,
            )
            print(f"{'':8s} collected: {s.format()}", flush=True)
    return 0


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.experts"))
