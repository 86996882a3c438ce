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

The configuration is in :mod:`benchmarks.projection_study_config`, the rollouts in
:mod:`benchmarks.projection_study_rollouts`, the analyses and tables in
:mod:`benchmarks.projection_study_report`; this module is the driver and the command line and
re-exports all of them.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from gromp_envs.cli_args import positive_int
from gromp_envs.configuration import add_set_argument, apply_assignments
from gromp_policies.manifold import VARIANTS

from .projection_study_config import (
    CHUNK,
    CLEARANCE,
    DP_CORRELATION,
    ERROR_KINDS,
    HANDOFF_SCALE,
    PROFILES,
    PUSH_BOUND,
    SPREADS,
    STYLES,
    TASK_IDS,
    BanditSpec,
    Block,
    ErrorModel,
    StudyConfig,
    condition_name,
    format_rate,
    make_study_expert,
    manifold_options,
    mcnemar_exact,
    split_condition,
)
from .projection_study_report import (
    bandit_markdown,
    coverage_markdown,
    displacement_markdown,
    goal_displacement,
    plot_bandit,
    plot_displacement,
    plot_success,
    prior_dim_markdown,
    run_bandit,
    success_markdown,
    success_table,
)
from .projection_study_rollouts import (
    Arm,
    Job,
    NoisyExpert,
    RolloutStore,
    attempt_seeds,
    block_jobs,
    collect_demos,
    run_jobs,
    run_rollout,
    set_single_thread,
    spread_kwargs,
    study_env,
    study_manifold,
    trial_seeds,
)
from .provenance import reports_provenance
from .study_kernel import check_identity as check_study_identity

__all__ = [
    "Arm",
    "BanditSpec",
    "Block",
    "CHUNK",
    "CLEARANCE",
    "DP_CORRELATION",
    "ERROR_KINDS",
    "ErrorModel",
    "HANDOFF_SCALE",
    "Job",
    "NoisyExpert",
    "PROFILES",
    "PUSH_BOUND",
    "RolloutStore",
    "SPREADS",
    "STYLES",
    "StudyConfig",
    "TASK_IDS",
    "attempt_seeds",
    "bandit_markdown",
    "block_jobs",
    "check_identity",
    "collect_demos",
    "condition_name",
    "coverage_markdown",
    "displacement_markdown",
    "format_rate",
    "goal_displacement",
    "main",
    "make_study_expert",
    "manifold_options",
    "mcnemar_exact",
    "physics_fingerprint",
    "plot_bandit",
    "plot_displacement",
    "plot_success",
    "prior_dim_markdown",
    "run_bandit",
    "run_jobs",
    "run_rollout",
    "run_study",
    "set_single_thread",
    "split_condition",
    "spread_kwargs",
    "study_env",
    "study_manifold",
    "success_markdown",
    "success_table",
    "trial_seeds",
]


# ================================================================================ driver


def physics_fingerprint(task: str, seed: int, tactile: str, realism: str = "ideal") -> str:
    """Behavioural fingerprint of the study's simulator: one seeded, noiseless expert episode
    in the study's env, hashed step by step (:func:`benchmarks.behaviour_digest.
    expert_episode_digest`); cached rollouts are only valid for the simulator that produced
    them."""
    from gromp_envs.experts import make_expert

    from .behaviour_digest import expert_episode_digest

    env = study_env(task, "default", 256, tactile, realism)
    try:
        return expert_episode_digest(env, make_expert(env), *attempt_seeds(seed, 0))[:16]
    finally:
        env.close()


def check_identity(config: StudyConfig, out: Path, log=print) -> dict[str, Any]:
    """Refuse an ``out`` whose cached demonstrations and rollouts came from other settings.

    The identity is what a rollout's outcome depends on besides its key: base seed, horizon,
    tactile mode, judge version, the error models' constants, the handoff scale, the envs'
    ``physics_digest`` per task and spread, and a behavioural fingerprint per task (one seeded
    expert episode, which also covers the expert's code). The grid (tasks, blocks, seeds) may
    change between runs: rollouts already done are reused, missing ones are run.
    """
    from gromp_envs.core.base import JUDGE_VERSION

    ident: dict[str, Any] = {
        "seed": config.seed,
        "horizon": config.horizon,
        "tactile": config.tactile,
        "realism": config.realism,
        "judge_version": JUDGE_VERSION,
        "handoff_scale": HANDOFF_SCALE,
        "chunk": CHUNK,
        "dp_correlation": DP_CORRELATION,
        "physics": {},
    }
    spreads = sorted({split_condition(b.condition)[0] for b in config.blocks} | {"default"})
    for task in config.tasks:
        # the env's own digest (model, configuration incl. reset spread, gel, judge, simulation
        # source) per spread, and a behavioural one (a seeded expert episode: covers the expert)
        for spread in spreads:
            env = study_env(task, spread, config.horizon, config.tactile, config.realism)
            ident["physics"][f"{task}/{spread}"] = getattr(env.unwrapped, "physics_digest", "n/a")
        ident["physics"][f"{task}/expert"] = physics_fingerprint(
            task, config.seed, config.tactile, config.realism
        )
    # the kernel's one identity check: a grown grid adds fingerprints, a changed one is refused
    return check_study_identity(out, ident, merge=("physics",))


def run_study(
    config: StudyConfig, out: Path, workers: int = 1, log=print, rollouts: bool = True
) -> dict[str, Any]:
    """Run (or resume) the study into ``out`` and write its tables and figures.

    With ``rollouts=False`` only the demonstrations are collected and the goal-displacement and
    held-out coverage tables written (minutes instead of CPU-hours); the success, prior-dim and
    bandit tables need the rollouts."""
    from gromp_envs.core.base import JUDGE_VERSION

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
        m = study_manifold(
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
    parser.add_argument("--seeds", type=positive_int, default=None, help="trials per cell")
    parser.add_argument(
        "--workers", type=positive_int, default=1, help="parallel rollout processes"
    )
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
    set_single_thread()
    run_study(
        config,
        out,
        workers=args.workers,
        log=lambda *a: print(*a, file=sys.stderr),
        rollouts=not args.tables_only,
    )
    return 0


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.projection_study"))
