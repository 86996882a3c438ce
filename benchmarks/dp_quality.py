"""Quality of the Diffusion Policy baseline: offline action error, jitter, closed-loop success.

Usage::

    python -m benchmarks.dp_quality --task peg --demos 20 --seeds 20 --inhand ihp [--json PATH]
    python -m benchmarks.dp_quality --task peg --inhand none --policy runs/peg/policy

One re-runnable command: it collects what it lacks (expert demonstrations with gel images, and
for ``--inhand ihp`` an in-hand dataset and the tactile in-hand pose estimator trained on it,
all under ``--out``; reused by later runs, collected and trained anew with ``--recollect``, e.g.
after a physics change), trains the quick preset on the first ``--demos`` demonstrations (or
loads ``--policy DIR``; a training of the same settings on the same demonstrations already in
``OUT/runs`` is reused, an interrupted one continued from its checkpoint) and prints:

- **offline held-out chunk error**: on ``--heldout`` further demonstrations that training never
  saw, one chunk sampled (fixed noise) at every decision point ``t = 0, 4, 8, ...`` against the
  demonstration's action chunk ``action[t : t + 8]``: mean position error (mm) and rotation
  error (deg) over the 8 poses; the same for the trivial baseline "repeat the current pose"
  (the chunk is the measured tool pose, 8 times);
- **sample spread**: RMS distance of ``--spread-samples`` chunks sampled for the same
  observation from their mean (mm, all axes and x-y);
- **jitter of executed commands** in the rollouts: the midpoint deviation
  ``|| a_t - (a_{t-1} + a_{t+1}) / 2 ||`` of consecutive commanded positions (RMS, 95th
  percentile and maximum, mm; zero for any constant-velocity motion), next to the same figure
  for the expert's commands in the held-out demonstrations;
- **closed-loop success** on ``--seeds`` env seeds (``--seed-base`` onwards), each run to the
  end of the episode (success, object lost, or ``--max-steps``) and judged only by
  ``env.unwrapped.check_success()`` afterwards, with its 95% Wilson interval;
- **training time**: wall time and process CPU time of ``train_policy`` and the machine's load
  average (other processes share the CPU on a busy machine; the CPU time is the robust figure).

``--inhand`` selects the in-hand pose input of the policy: ``none`` (the paper's baseline),
``ihp`` (the tactile estimator, run causally on the demonstrations' gel images for training
and on the live gel images in the rollouts) or ``oracle`` (the simulator's ground truth
``T_to``; an upper bound, labelled as such). The three arms use the same demonstrations and
the same seeds. ``--json PATH`` writes every figure (keys ``success``, ``wilson_low``,
``wilson_high``, ``jitter_mm``, ``train_seconds``, ``offline_mm``, ...);
``python -m benchmarks.dp_quality --table A.json B.json ...`` prints them as the Markdown table
of ``benchmarks/README.md``.

The demonstration pool and the in-hand estimator are prepared in
:mod:`benchmarks.dp_quality_data`, the offline and closed-loop figures measured in
:mod:`benchmarks.dp_quality_figures` and written out in :mod:`benchmarks.dp_quality_report`;
this module holds the command line and the run that ties them together, and re-exports every
name of the three.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from gromp_envs.cli_args import nonnegative_int, output_file, positive_int
from gromp_envs.layout import TACTILE_MODES
from gromp_envs.tasks.registry import task_names

from .dp_quality_data import dataset_id, load_or_train_estimator, load_pool, rung_suffix
from .dp_quality_figures import closed_loop, offline_figures, rollout
from .dp_quality_report import TABLE_COLUMNS, format_result, markdown_table
from .provenance import reports_provenance
from .stats import rate_interval as rate_interval

#: The public names re-exported from the parts (``rate_interval``, which only the figures use
#: now, is imported above as ``name as name`` so that it stays importable from here too).
__all__ = [
    "TABLE_COLUMNS",
    "closed_loop",
    "dataset_id",
    "format_result",
    "load_or_train_estimator",
    "load_pool",
    "markdown_table",
    "offline_figures",
    "rollout",
]


#: Task short names (from the task registry).
TASKS = task_names()


# ---------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    from gromp_envs.core.realism import RUNGS
    from gromp_policies.diffusion.config import (
        ACTION_FRAMES,
        ENCODER_KINDS,
        INHAND_INPUTS,
        SAMPLE_NOISE_MODES,
        SELECT_RULES,
    )
    from gromp_policies.diffusion.config import PROFILES as DP_PROFILES

    p = argparse.ArgumentParser(
        prog="python -m benchmarks.dp_quality", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("--task", default="peg", choices=TASKS)
    p.add_argument("--demos", type=positive_int, default=20, help="training demonstrations")
    p.add_argument(
        "--heldout", type=nonnegative_int, default=10, help="held-out demonstrations (offline)"
    )
    p.add_argument("--seeds", type=positive_int, default=20, help="closed-loop trials (env seeds)")
    p.add_argument("--seed-base", type=int, default=500, help="first env seed of the trials")
    p.add_argument("--inhand", choices=INHAND_INPUTS, default="ihp")
    p.add_argument("--policy", default=None, help="evaluate this saved policy (no training)")
    p.add_argument("--ihp-dir", default=None, help="in-hand estimator (default OUT/ihp-TASK)")
    p.add_argument(
        "--ihp-sessions", type=positive_int, default=100, help="in-hand sessions to train on"
    )
    p.add_argument(
        "--ihp-epochs", type=positive_int, default=None, help="estimator epochs (its default)"
    )
    p.add_argument("--tactile", choices=TACTILE_MODES, default="direct")
    p.add_argument("--realism", choices=tuple(RUNGS), default="ideal", help="realism rung")
    p.add_argument("--profile", default="quick", choices=tuple(DP_PROFILES))
    p.add_argument("--steps", type=positive_int, default=None, help="override the preset's steps")
    p.add_argument("--n-obs-steps", type=positive_int, default=None)
    p.add_argument("--encoder", choices=ENCODER_KINDS, default=None)
    p.add_argument(
        "--action-frame",
        choices=ACTION_FRAMES,
        default=None,
        help="poses the policy sees and predicts: tool (paper) or object (needs --inhand)",
    )
    p.add_argument("--select", choices=SELECT_RULES, default=None)
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="PATH=VALUE",
        help="change any config field, e.g. --set data.normalize_rotations=true (JSON values)",
    )
    p.add_argument("--train-seed", type=int, default=0)
    p.add_argument("--collect-seed", type=int, default=0, help="seed of the demonstration pool")
    p.add_argument(
        "--threads", type=int, default=1, help="torch threads for training (1 on a shared machine)"
    )
    p.add_argument("--max-steps", type=positive_int, default=256, help="env steps per trial")
    p.add_argument("--spread-samples", type=positive_int, default=8)
    p.add_argument(
        "--sample-noise",
        choices=SAMPLE_NOISE_MODES,
        default=None,
        help="initial noise of the rollouts' chunks (default: the policy's config)",
    )
    p.add_argument(
        "--noise-correlation",
        type=float,
        default=None,
        help="rho of --sample-noise correlated (default: the policy's config)",
    )
    p.add_argument(
        "--blend-steps",
        type=int,
        default=None,
        help="blend this many executed poses of a new chunk with the last one's (default: config)",
    )
    p.add_argument("--out", default="outputs/dp_quality", help="data, estimator and policies")
    p.add_argument(
        "--recollect",
        action="store_true",
        help="collect the demonstrations (and retrain the default estimator) anew, e.g. after "
        "the physics changed; otherwise what OUT holds is reused",
    )
    p.add_argument(
        "--json", type=output_file, default=None, help="write the figures to this JSON file"
    )
    p.add_argument("--name", default=None, help="run folder under OUT/runs (default from args)")
    p.add_argument("--verbose", action="store_true", help="print every trial")
    return p


def _config(args: argparse.Namespace):
    from gromp_policies.diffusion import DiffusionConfig

    cfg = DiffusionConfig.preset(
        args.profile,
        n_obs_steps=args.n_obs_steps,
        inhand_input=args.inhand,
        encoder=args.encoder,
        action_frame=args.action_frame,
        seed=args.train_seed,
        num_steps=args.steps,
        num_threads=args.threads,
        select=args.select,
        progress=False,
    )
    if args.set:
        from gromp_envs.configuration import parse_assignment

        cfg = cfg.updated(dict(parse_assignment(a) for a in args.set))
    import torch

    if cfg.train.device.startswith("cuda") and not torch.cuda.is_available():
        cfg = cfg.with_train(device="cpu")
    return cfg


def run_name(args: argparse.Namespace, cfg) -> str:
    """The default run folder of a training: task, in-hand input, action frame, demonstrations,
    training seed and a digest of the rest of the configuration (so that other settings, e.g.
    ``--steps`` or ``--set``, train into a folder of their own instead of resuming another's)."""
    import hashlib

    from gromp_policies.diffusion.train_loop import comparable_config

    frame = "" if cfg.policy.action_frame == "tool" else f"-{cfg.policy.action_frame}"
    digest = hashlib.sha256(
        json.dumps(comparable_config(cfg.to_dict()), sort_keys=True).encode()
    ).hexdigest()[:8]
    return f"{args.task}-{args.inhand}{frame}-n{args.demos}-s{args.train_seed}-c{digest}"


def execution_config(
    config, sample_noise: str | None, blend_steps: int | None, rho: float | None = None
):
    """``config`` (a ``PolicyConfig``) with the rollout's sampling noise, its correlation
    ``rho`` and chunk blending changed where given (none of them changes the network)."""
    import dataclasses

    noise = {"sample_noise": sample_noise, "noise_correlation": rho}
    noise = {k: v for k, v in noise.items() if v is not None}
    if noise:
        config = dataclasses.replace(config, noise=dataclasses.replace(config.noise, **noise))
    if blend_steps is not None:
        config = dataclasses.replace(config, blend_steps=blend_steps)
    return config


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Everything the CLI prints, as a dict."""
    import torch

    from gromp_policies.diffusion import DiffusionPolicy, identity_from_dataset, train_policy
    from gromp_policies.diffusion.train_loop import CHECKPOINT_FILE

    out = Path(args.out)
    data_dir = out / "data"
    data_dir.mkdir(parents=True, exist_ok=True)
    pool = load_pool(
        args.task,
        args.demos + args.heldout,
        args.collect_seed,
        args.tactile,
        data_dir,
        recollect=args.recollect,
        realism=args.realism,
    )
    train_eps, heldout = pool[: args.demos], pool[args.demos :]
    estimator = None
    if args.inhand == "ihp":
        ihp_dir = (
            Path(args.ihp_dir)
            if args.ihp_dir
            else out / f"ihp-{args.task}{rung_suffix(args.realism)}"
        )
        estimator = load_or_train_estimator(
            args.task,
            ihp_dir,
            args.ihp_sessions,
            args.collect_seed,
            data_dir,
            retrain=args.recollect and not args.ihp_dir,
            epochs=args.ihp_epochs,
            realism=args.realism,
        )
    result: dict[str, Any] = {
        "task": args.task,
        "inhand": args.inhand,
        "oracle": args.inhand == "oracle",
        "demos": args.demos,
        "profile": args.profile,
        "heldout": len(heldout),
        "tactile": args.tactile,
        "realism": args.realism,
        "dataset_id": dataset_id(args.task, args.tactile, args.realism),
    }
    load_before = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    if args.policy:
        policy = DiffusionPolicy.load(args.policy, inhand=estimator)
        result.update(policy_dir=args.policy, train_seconds=None, train_cpu_seconds=None)
    else:
        cfg = _config(args)
        identity = identity_from_dataset(result["dataset_id"], data_dir=data_dir)
        run_dir = out / "runs" / (args.name or run_name(args, cfg))
        # A finished (or interrupted) training of these settings on these demonstrations is
        # continued from its checkpoint: finished, it is loaded as it was selected; train_policy
        # refuses a checkpoint of another configuration or other data.
        resume = (run_dir / CHECKPOINT_FILE).is_file() and not args.recollect
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            policy = train_policy(
                train_eps, cfg, run_dir, inhand=estimator, identity=identity, resume=resume
            )
        except ValueError as e:
            if not resume:
                raise
            raise SystemExit(
                f"{run_dir} holds a training of other settings or data ({e}); "
                "pass --name for a new run folder, or --recollect to train anew"
            ) from None
        result["train_reused"] = resume
        # a reused training's time is not measured here (it is the run's that trained it)
        result["train_seconds"] = None if resume else time.perf_counter() - t0
        result["train_cpu_seconds"] = None if resume else time.process_time() - c0
        result["train_threads"] = args.threads
        result["train_steps"] = cfg.train.num_steps
        result["train_batch_size"] = cfg.train.batch_size
        result["train_seed"] = cfg.train.seed
        result["selected_step"] = policy.selected_step
        result["select"] = cfg.train.select
        result["config_changes"] = list(args.set)
        result["policy_dir"] = str(run_dir / "policy")
    result["load_average"] = [
        load_before,
        os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan"),
    ]
    policy.config = execution_config(
        policy.config, args.sample_noise, args.blend_steps, args.noise_correlation
    )
    pc = policy.config
    result.update(
        n_obs_steps=pc.n_obs_steps,
        encoder=pc.encoder.kind,
        action_frame=pc.action_frame,
        profile=args.profile,
        cpus=os.cpu_count(),
    )
    torch.set_num_threads(1)
    if heldout:
        result.update(offline_figures(policy, heldout, estimator, 0, args.spread_samples))
    t0 = time.perf_counter()
    result.update(closed_loop(policy, args))
    result["eval_seconds"] = time.perf_counter() - t0
    return result


@reports_provenance
def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--table"]:
        if len(argv) < 2:
            raise SystemExit("--table needs JSON files written by --json")
        print(markdown_table([json.loads(Path(p).read_text()) for p in argv[1:]]))
        return 0
    args = build_parser().parse_args(argv)
    result = run(args)
    print(format_result(result))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.dp_quality"))
