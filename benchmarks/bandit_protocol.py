"""The paper's bandit protocol: one trained Diffusion Policy inside GrOMP for many consecutive
trials, the bandit learning the manifold dimension across them.

``python -m benchmarks.bandit_protocol --task peg --trials 60 --runs 4 [--dp DIR] [--setting
ours|paper] [--method default|paper] [--projection hard|tube] [--tube-quantile Q] [--tube-margin
M] [--workers 2] [--out DIR]``

``python -m benchmarks.bandit_protocol --versus-dp DIR ... [--horizon 20]``: the bandit runs of
finished protocols against the DP alone on the same seeds, per task and pooled over them.

The paper's right-hand plots: ``Q(i)`` over the trials, and success over the horizon, next to
the Diffusion Policy alone and every fixed dimension on the same seeds.

How it runs: one Diffusion Policy is trained on ``--demos`` demonstrations of the setting
(``ours``: the quick profile's object-frame DP on the tactile estimate, clean demonstrations;
``paper``: the paper's DP on shear and proprioception in the tool frame, kinesthetic
demonstrations), or loaded with ``--dp``. The task manifold is fitted on the same
demonstrations (``--method default``: the package's GrOMP, its projection changed by
``--projection``, ``--tube-quantile`` or ``--tube-margin`` to compare others on the same seeds;
``paper``: the paper's method and bandit exactly), and the bandit's prior on the first
``prior_demos``. Every fixed dimension ``0..6`` and the policy alone then run on the
``--trials`` seeds with
:func:`benchmarks.pipeline.run_trial` (the sweep's one trial function). A trial is a
deterministic function of its seed and dimension (the env, the estimator and the diffusion
noise are seeded by the trial seed), so a bandit run is *replayed* exactly from that table: at
trial ``t`` the bandit's arm ``d`` gets the outcome of dimension ``d`` on seed ``t``. ``--runs``
replays use their own bandit seeds and their own order of the seeds. (A live bandit would run
the same trials one at a time; the replay is the same experiment without running every trial
once per run.)

Outputs under ``--out``: ``outcomes.jsonl`` (every trial, resumable), ``summary.json``,
``tables.md`` and ``bandit_protocol.png``. Every rate comes with its trial count and a 95 %
Wilson interval; the bandit's end is compared with the best fixed dimension (its greedy arm's
rate, and its success over the last third of the horizon).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from gromp_envs.cli_args import positive_int

from . import stats
from .bandit_protocol_report import markdown as markdown
from .bandit_protocol_report import plot as plot
from .bandit_protocol_report import versus_dp_markdown as versus_dp_markdown
from .projection_study import RolloutStore
from .protocol_setup import SETTINGS, protocol_config, protocol_setup
from .provenance import run_provenance
from .study_kernel import check_identity

#: Arms of the outcome table: the policy alone (``None``) and every fixed dimension.
DIMS: tuple[int, ...] = (0, 1, 2, 3, 4, 5, 6)
_STATE: dict[str, Any] = {}


def _trial(job: tuple[int | None, int, int]) -> dict[str, Any]:
    """One trial in a worker: ``(dim or None, trial index, seed)`` -> its outcome row."""
    from . import pipeline

    dim, index, seed = job
    s = _STATE
    arm = s["dp_arm"] if dim is None else s["gromp_arm"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = pipeline.run_trial(
            s["task"],
            arm,
            s["config"],
            seed,
            policy=s["policy"],
            manifold=s["manifold"],
            dim=dim,
            estimator=s["estimator"],
        )
    return {
        "key": trial_key(dim, index, seed),
        "dim": dim,
        "trial": index,
        "seed": seed,
        "success": bool(out.success),
    }


def trial_key(dim: int | None, index: int, seed: int) -> str:
    """Key of one trial in ``outcomes.jsonl`` (a rerun with other seeds finds none of them)."""
    return f"{dim}|{index}|{seed}"


def replay_bandit(outcomes: np.ndarray, make_bandit, runs: int, seed: int) -> list[dict[str, Any]]:
    """Replay ``runs`` bandit runs on an outcome table ``(7, trials)`` of fixed dims.

    Run ``r`` visits the trials in its own random order and draws its own bandit seed; at each
    step the arm the bandit selects gets that dimension's outcome on the trial's seed.

    Returns:
        Per run: ``arms``, ``successes``, ``order`` (trial indices), ``values`` (``(trials + 1,
        7)``: ``Q`` before the first trial and after each) and ``greedy`` (the final greedy arm).
    """
    n = outcomes.shape[1]
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0xBA]))
    out = []
    for _ in range(runs):
        order = rng.permutation(n)
        bandit = make_bandit(int(rng.integers(2**31)))
        arms, wins, values = [], [], [bandit.values]
        for t in order:
            d = int(bandit.select())
            ok = bool(outcomes[d, t])
            bandit.record(ok)
            arms.append(d)
            wins.append(ok)
            values.append(bandit.values)
        out.append(
            {
                "arms": arms,
                "successes": wins,
                "order": order.tolist(),
                "values": np.array(values).tolist(),
                "greedy": int(bandit.greedy_arm),
            }
        )
    return out


def summarise(
    table: dict[Any, list[bool]], runs: list[dict[str, Any]], tail: float = 1 / 3
) -> dict[str, Any]:
    """Rates of every fixed arm and of the bandit runs, and the bandit's gap to the best dim."""
    rates = {str(k): stats.proportion(sum(v), len(v)) for k, v in table.items()}
    fixed = {d: sum(table[d]) / len(table[d]) for d in DIMS}
    best = max(fixed.values())
    n = len(runs[0]["successes"])
    k = max(1, int(round(n * tail)))
    bandit_total = [sum(r["successes"]) for r in runs]
    bandit_tail = [sum(r["successes"][-k:]) / k for r in runs]
    greedy_rate = [fixed[r["greedy"]] for r in runs]
    return {
        "rates": {
            a: {
                "successes": p.successes,
                "trials": p.trials,
                "low": p.low,
                "high": p.high,
                "rate": p.rate,
            }
            for a, p in rates.items()
        },
        "best_fixed_dim": int(max(fixed, key=lambda d: (fixed[d], -d))),
        "best_fixed_rate": best,
        "bandit_success": [t / n for t in bandit_total],
        "bandit_tail_success": bandit_tail,
        "bandit_greedy": [r["greedy"] for r in runs],
        "bandit_greedy_rate": greedy_rate,
        "greedy_gap": [best - g for g in greedy_rate],
        "tail_gap": [best - t for t in bandit_tail],
        "tail_trials": k,
    }


def versus_dp(
    summaries: list[dict[str, Any]], horizon: int | None = None
) -> list[tuple[str, int, stats.PairedComparison]]:
    """The bandit runs against the Diffusion Policy alone on the same seeds.

    Each replayed run visits the seeds in its own order; its outcome on a seed is paired with
    the DP alone on that seed. ``horizon`` keeps the first trials of each run's order only (20:
    the sweep's chain, on seeds of the protocol's own). Rows: per task and run, then pooled over
    the tasks per run (``"all"``), each a :func:`stats.paired_comparison` (bandit minus DP).

    Raises:
        ValueError: a summary without its outcome table (written before it was recorded).
    """
    rows = []
    pooled: dict[int, tuple[list[bool], list[bool]]] = {}
    for s in summaries:
        if "table" not in s:
            raise ValueError(f"{s.get('task')}: summary.json has no outcome table; rerun it")
        dp = s["table"]["None"]
        for r, run in enumerate(s["runs_detail"]):
            k = len(run["order"]) if horizon is None else min(horizon, len(run["order"]))
            mine = [bool(x) for x in run["successes"][:k]]
            base = [bool(dp[t]) for t in run["order"][:k]]
            rows.append((s["task"], r, stats.paired_comparison(mine, base)))
            a, b = pooled.setdefault(r, ([], []))
            a += mine
            b += base
    rows += [("all", r, stats.paired_comparison(a, b)) for r, (a, b) in sorted(pooled.items())]
    return rows


def method_options(args: argparse.Namespace) -> dict[str, Any]:
    """``TaskManifold.fit`` options that ``--projection``, ``--tube-quantile`` and
    ``--tube-margin`` change in the default method (empty: the package's default GrOMP)."""
    options: dict[str, Any] = {}
    if args.projection is not None:
        options["projection"] = args.projection
    if args.tube_quantile is not None:
        options["tube_quantile"] = float(args.tube_quantile)
    if args.tube_margin is not None:
        options["tube_margin"] = float(args.tube_margin)
    if options and args.method == "paper":
        raise ValueError(
            "--projection, --tube-quantile and --tube-margin change the default method, not 'paper'"
        )
    from gromp_policies.manifold_tube import (
        DEFAULT_TUBE_BINS,
        DEFAULT_TUBE_MARGIN,
        DEFAULT_TUBE_QUANTILE,
        check_tube_options,
    )

    check_tube_options(
        DEFAULT_TUBE_BINS,
        options.get("tube_margin", DEFAULT_TUBE_MARGIN),
        options.get("tube_quantile", DEFAULT_TUBE_QUANTILE),
    )
    return options


def protocol_identity(
    args: argparse.Namespace, config: Any, policy: Any, fit_options: dict[str, Any]
) -> dict[str, Any]:
    """What an outcome of the protocol depends on besides its key: the task, setting, method
    and its ``fit_options`` (:func:`method_options`), demonstrations, seed, profile, rung, judge
    version, the env's physics digest and the policy's weights (a digest of its
    ``state_dict``)."""
    from gromp_envs.core.base import JUDGE_VERSION

    from .stage_base import physics_digest_for, realism_kwargs, weights_digest

    return {
        "study": "bandit_protocol",
        "task": args.task,
        "setting": args.setting,
        "method": args.method,
        "fit_options": fit_options,
        "demos": args.demos,
        "seed": args.seed,
        "profile": args.profile,
        "realism": config.realism,
        "judge_version": JUDGE_VERSION,
        "physics": physics_digest_for(
            args.task, {"tactile": config.tactile, **realism_kwargs(config)}
        ),
        "policy": weights_digest(policy),
    }


def main(argv: list[str] | None = None) -> int:
    from gromp_policies.manifold_tube import PROJECTIONS

    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.bandit_protocol", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("--task", default=None)
    parser.add_argument(
        "--versus-dp",
        nargs="+",
        default=None,
        metavar="DIR",
        help="print the bandit runs of these protocol outputs against the DP alone, pooled",
    )
    parser.add_argument("--horizon", type=positive_int, default=None, help="with --versus-dp")
    parser.add_argument("--trials", type=int, default=60)
    parser.add_argument("--runs", type=int, default=4)
    parser.add_argument("--demos", type=int, default=20)
    parser.add_argument("--setting", choices=sorted(SETTINGS), default="ours")
    parser.add_argument("--method", choices=("default", "paper"), default="default")
    parser.add_argument(
        "--projection",
        choices=PROJECTIONS,
        default=None,
        help="the default method with this projection (default: the package's)",
    )
    parser.add_argument(
        "--tube-quantile",
        type=float,
        default=None,
        help="the default method with this tube quantile (default: the package's)",
    )
    parser.add_argument(
        "--tube-margin",
        type=float,
        default=None,
        help="the default method with this tube margin (default: the package's)",
    )
    parser.add_argument("--dp", default=None, help="a saved Diffusion Policy (else trained)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--profile", default="quick", help="sweep profile (tiny: for tests)")
    parser.add_argument("--workers", type=positive_int, default=1)
    parser.add_argument("--realism", default="ideal", help="realism rung (ideal, lab, field)")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--data-dir", default="outputs/data")
    args = parser.parse_args(argv)
    if args.versus_dp:
        summaries = [json.loads((Path(d) / "summary.json").read_text()) for d in args.versus_dp]
        print(versus_dp_markdown(versus_dp(summaries, args.horizon), args.horizon))
        return 0
    if args.horizon is not None:
        parser.error("--horizon goes with --versus-dp")
    if args.task is None:
        parser.error("--task is required (or --versus-dp DIR ...)")
    from .config import TASK_ENV_IDS, resolve_arm
    from .sweep_jobs import arm_bandit, derive_seed

    if args.task not in TASK_ENV_IDS:
        raise ValueError(f"unknown task {args.task!r}; choose from {sorted(TASK_ENV_IDS)}")
    if args.trials < 2 or args.runs < 1:
        raise ValueError("--trials must be >= 2 and --runs >= 1")
    fit_options = method_options(args)
    if args.dp is not None:  # a wrong path fails now, not after the demos and the estimator
        from .inhand_eval import resolve_policy_dir

        args.dp = str(resolve_policy_dir(args.dp, option="--dp"))
    config = protocol_config(
        args.task, args.setting, args.demos, args.trials, args.seed, args.profile, args.realism
    )
    rung = "" if config.realism == "ideal" else f"-{config.realism}"
    label = args.method + "".join(f"-{k}{v}" for k, v in sorted(fit_options.items()))
    out = args.out or Path("outputs") / f"bandit-{args.task}-{args.setting}-{label}{rung}"
    out.mkdir(parents=True, exist_ok=True)
    log = lambda *a: print(*a, file=sys.stderr, flush=True)  # noqa: E731
    setup = protocol_setup(
        config, args.task, args.method, fit_options, args.dp, args.data_dir, out / "policy", log
    )
    policy, estimator, spec = setup.policy, setup.estimator, setup.spec
    manifold, prior, paper = setup.manifold, setup.prior, setup.paper
    seeds = [derive_seed(config, "protocol", args.task, t) for t in range(args.trials)]
    _STATE.update(
        task=args.task,
        config=config,
        policy=policy,
        manifold=manifold,
        estimator=estimator,
        dp_arm=resolve_arm("dp", config),
        gromp_arm=spec,
    )
    # the kernel's identity check: outcomes are keyed by (dim, trial, seed) only, so a folder
    # of another policy, method, rung or simulator must be refused, not silently reused
    check_identity(out, protocol_identity(args, config, policy, fit_options))
    store = RolloutStore(out / "outcomes.jsonl")
    jobs = [
        (d, t, seeds[t])
        for d in (None, *DIMS)
        for t in range(args.trials)
        if trial_key(d, t, seeds[t]) not in store.rows
    ]
    log(f"{len(jobs)} trials to run ({len(store.rows)} stored) with {args.workers} worker(s)")
    t0 = time.perf_counter()
    if args.workers > 1:
        ctx = multiprocessing.get_context("fork")
        with ProcessPoolExecutor(args.workers, mp_context=ctx) as ex:
            for k, r in enumerate(ex.map(_trial, jobs, chunksize=1)):
                store.add([r])
                if k % 20 == 0:
                    log(f"  {k + 1}/{len(jobs)} ({time.perf_counter() - t0:.0f} s)")
    else:
        for job in jobs:
            store.add([_trial(job)])
    table = {
        d: [bool(store.rows[trial_key(d, t, seeds[t])]["success"]) for t in range(args.trials)]
        for d in (None, *DIMS)
    }
    outcomes = np.array([table[d] for d in DIMS])
    runs = replay_bandit(
        outcomes,
        lambda s: arm_bandit(prior, config, spec, s),
        args.runs,
        derive_seed(config, "protocol-bandit", args.task, args.method),
    )
    summary = summarise(table, runs)
    meta = {
        "task": args.task,
        "setting": args.setting,
        "method": args.method,
        "fit_options": fit_options,
        "realism": config.realism,
        "rule": "paper" if paper else config.bandit_rule,
        "trials": args.trials,
        "runs": args.runs,
        "demos": args.demos,
        "provenance": run_provenance(threads=1),
    }
    record = {
        **meta,
        **summary,
        # the outcome table and the prior, for replaying other rules on it (bandit_rules)
        "table": {str(d): [bool(x) for x in table[d]] for d in (None, *DIMS)},
        "q0": (1.0 - np.asarray(prior.projection_loss(), dtype=np.float64)).tolist(),
        "runs_detail": runs,
    }
    (out / "summary.json").write_text(json.dumps(record))
    text = markdown(summary, meta)
    (out / "tables.md").write_text(text)
    plot(runs, summary, out / "bandit_protocol.png")
    print(text)
    return 0


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.bandit_protocol"))
