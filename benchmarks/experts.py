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
import time
from dataclasses import dataclass

import numpy as np

from .provenance import reports_provenance
from .runner import predict_actor, run_episode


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


def evaluate_expert(
    task: str, episodes: int = 100, seed: int = 0, style: str = "clean", **env_kwargs
) -> ExpertStats:
    """Run the task's expert (``style``) for ``episodes`` seeded episodes and summarise them."""
    import gymnasium as gym

    import gromp_envs  # noqa: F401
    from gromp_envs.data import attempt_seeds, get_task
    from gromp_envs.experts import make_expert

    info = get_task(task)
    env = gym.make(info.env_id, **env_kwargs)
    expert = make_expert(env, style=style)
    lengths, success = [], []
    t0 = time.perf_counter()
    try:
        for k in range(episodes):
            env_seed, expert_seed = attempt_seeds(seed, k)
            ep = run_episode(
                env,
                predict_actor(expert),
                env_seed,
                on_reset=lambda obs, info, s=expert_seed: expert.reset(seed=s),
                judge=False,  # success at termination, as a demonstration counts
            )
            lengths.append(ep.steps)
            success.append(ep.success)
    finally:
        env.close()
    seconds = time.perf_counter() - t0
    lengths_a, success_a = np.asarray(lengths, float), np.asarray(success)
    return ExpertStats(
        task=info.name,
        episodes=episodes,
        success_rate=float(success_a.mean()),
        mean_length=float(lengths_a.mean()),
        std_length=float(lengths_a.std()),
        mean_success_length=float(lengths_a[success_a].mean()) if success_a.any() else float("nan"),
        seconds=seconds,
        style=style,
        realism=str(getattr(env.unwrapped, "realism_name", "ideal")),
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
    p.add_argument("--episodes", type=int, default=100)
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
    raise SystemExit(main())
