"""Accuracy of the tactile in-hand pose estimator where it is used, and its CPU latency.

Usage::

    python -m benchmarks.inhand_eval --on rollouts --task peg           # the default: env images
    python -m benchmarks.inhand_eval --on rollouts --task peg --ckpt DIR
    python -m benchmarks.inhand_eval --on sessions --dataset peg        # handling sessions only
    python -m benchmarks.inhand_eval --on synthetic                     # rendered faces, no env

``--on rollouts`` (default) measures the error of ``(y, z, theta)`` on the frames of whole
policy rollouts on seeds never used in training: the scripted expert (``expert``), the expert
with a controller's command errors (``expert-noisy``: a wrong in-hand pose compensated, command
jitter and shoves, so the part hits rims and slips), a Diffusion Policy (``dp``) and the same
policy through GrOMP with the simulator's ``T_to`` (``gromp-dp``). Each kind is a fixed test set
recorded once (:mod:`gromp_policies.inhand.rollouts`) with ``tactile="flow"`` (the paper's
pipeline). The estimator runs on each rollout causally, from the reset, as it runs online (the
temporal filter of :mod:`gromp_policies.inhand.filter`); the table also gives the single-frame
network error and a control that answers the mean reset pose at every frame (what an estimator
blind to the images scores).

Without ``--ckpt`` the one re-runnable command path is run: the training frames (handling
sessions with pushes against the fixed part, expert and command-error rollouts, and, with
``--train-kinds`` naming them, DP / GrOMP + DP rollouts, all on training seeds) are recorded into
``--data-dir`` unless present, an estimator is trained (validation split for model selection
only), written to ``--out``, and scored. The Diffusion Policy of the ``dp`` kinds is loaded from
``--dp-dir`` or trained (quick preset, ``--demos`` expert demonstrations with flow shear) and
kept under ``--data-dir``. ``--fresh`` records and trains everything again (after a change of
the physics or the gel model).

The latency of single estimates on one CPU thread (goal <= 2 ms) is printed as well.

Size: one benchmark script: profiles, data preparation, scoring and the CLI of the estimator
evaluation.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gromp_envs.cli_args import output_file, positive_int
from gromp_envs.layout import SHEAR_SHAPE
from gromp_envs.tasks.registry import task_names

from .inhand_eval_rollouts import (
    DEFAULT_TEST_KINDS,
    DEFAULT_TRAIN_KINDS,
    ROLLOUT_EPOCHS,
    ROLLOUT_GOALS,
    TEST_EPISODES,
    TRAIN_EPISODES,
    ensure_frames,
    ensure_policy,
    episode_counts,
    format_rollouts,
    goal_status,
    in_range,
    inventory,
    operating_range,
    resolve_policy_dir,
    restrict_to_range,
    run_rollouts,
    score_rollouts,
    train_estimator,
)
from .provenance import reports_provenance

__all__ = [
    "DEFAULT_TEST_KINDS",
    "DEFAULT_TRAIN_KINDS",
    "ROLLOUT_EPOCHS",
    "ROLLOUT_GOALS",
    "TEST_EPISODES",
    "TRAIN_EPISODES",
    "ensure_frames",
    "ensure_policy",
    "episode_counts",
    "format_rollouts",
    "goal_status",
    "in_range",
    "inventory",
    "operating_range",
    "resolve_policy_dir",
    "restrict_to_range",
    "run_rollouts",
    "score_rollouts",
    "train_estimator",
]

#: Accuracy goals of the handling-session / synthetic evaluation and the latency goal.
GOAL_MAE_MM = 0.5
GOAL_MAE_DEG = 1.0
GOAL_LATENCY_MS = 2.0


@dataclass(frozen=True)
class Profile:
    """Benchmark size: synthetic sample count and training epochs (``--on synthetic``)."""

    samples: int
    epochs: int


PROFILES: dict[str, Profile] = {
    "tiny": Profile(samples=200, epochs=3),
    "quick": Profile(samples=2000, epochs=40),
    "full": Profile(samples=6000, epochs=80),
}


# ============================================================================ latency
def measure_latency(
    estimator: Any,
    tactile_rgb: np.ndarray,
    iters: int = 500,
    warmup: int = 50,
    threads: int = 1,
    shear: np.ndarray | None = None,
) -> dict[str, float]:
    """Wall-clock latency of single estimates on one image pair ``(2, H, W, 3)``.

    ``call`` is the filtered ``estimator(obs, info) -> T_to`` on a new frame every time (two
    frames alternate, so the repeat-frame cache never answers).

    Returns:
        ``predict_ms_median``, ``predict_ms_p90``, ``call_ms_median``, ``call_ms_p90`` and
        ``threads``.
    """
    import torch

    prev = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        if shear is None:
            shear = np.zeros(SHEAR_SHAPE, np.float32)
        other = tactile_rgb.copy()
        other[0, 0, 0, 0] ^= 1
        obs_pair = (
            {"tactile_rgb": tactile_rgb, "shear": shear},
            {"tactile_rgb": other, "shear": shear + np.float32(0.01)},
        )
        out: dict[str, float] = {"threads": float(threads)}
        counter = [0]

        def call() -> None:
            counter[0] += 1
            estimator(obs_pair[counter[0] % 2], {})

        reset = getattr(estimator, "reset", None)
        if callable(reset):
            reset()
        for name, fn in (
            ("predict", lambda: estimator.predict(tactile_rgb, shear)),
            ("call", call),
        ):
            for _ in range(warmup):
                fn()
            times = np.empty(iters)
            for i in range(iters):
                t0 = time.perf_counter()
                fn()
                times[i] = time.perf_counter() - t0
            out[f"{name}_ms_median"] = float(np.median(times) * 1e3)
            out[f"{name}_ms_p90"] = float(np.percentile(times, 90) * 1e3)
        return out
    finally:
        torch.set_num_threads(prev)


# ============================================================================ sessions / synthetic
def run(
    dataset_path: str | None = None,
    data_dir: str | None = None,
    profile: str = "quick",
    samples: int | None = None,
    epochs: int | None = None,
    seed: int = 0,
    ckpt: str | None = None,
    out: str | None = None,
    threads: int = 1,
    latency_iters: int = 500,
    input_mode: str | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """``--on sessions`` / ``--on synthetic``: single-frame held-out error and latency.

    Trains an IHP (unless ``ckpt``) on the 80 % split of the dataset and reports the error on
    the held-out 20 %, which is also the split that picks the best epoch (a selection figure,
    not a test); with ``ckpt`` the split is rebuilt from the checkpoint's ``val_fraction`` and
    ``seed``. Without ``dataset_path`` the data are synthetic.
    """
    import torch

    from gromp_policies.inhand import (
        IHPConfig,
        InHandPoseEstimator,
        evaluate,
        load_inhand_dataset,
        pose_errors,
        train_ihp,
    )
    from gromp_policies.inhand.synthetic import make_synthetic_dataset

    if profile not in PROFILES:
        raise ValueError(f"unknown profile {profile!r}; choose from {sorted(PROFILES)}")
    prof = PROFILES[profile]
    torch.set_num_threads(threads)
    if dataset_path is None:
        n = samples or prof.samples
        dataset = make_synthetic_dataset(n, seed=seed)
        source = f"synthetic ({n} samples, seed {seed})"
    else:
        dataset = load_inhand_dataset(dataset_path, data_dir=data_dir)
        source = f"{dataset_path} ({len(dataset)} samples)"

    t0 = time.perf_counter()
    if ckpt is not None:
        estimator = InHandPoseEstimator.load(ckpt)
        config = estimator.config
        train_seconds = 0.0
    else:
        overrides: dict[str, Any] = {"epochs": epochs or prof.epochs, "seed": seed}
        overrides["num_threads"] = threads
        if input_mode is not None:
            overrides["input_mode"] = input_mode
        config = IHPConfig(image_shape=dataset.image_shape, **overrides)
        result = train_ihp(dataset, config, out_dir=out, progress=progress)
        estimator = result.estimator
        train_seconds = time.perf_counter() - t0
    train, val = dataset.split(config.val_fraction, config.seed)
    metrics = evaluate(estimator, val)
    # Reference point: always answering the mean training pose (what an input-blind model does).
    mean_pose = np.broadcast_to(train.se2.mean(axis=0), val.se2.shape)
    baseline = {f"baseline_{k}": v for k, v in pose_errors(mean_pose, val.se2).items()}
    per_task: dict[str, dict[str, float]] = {}
    if val.tasks is not None and len(np.unique(val.tasks)) > 1:
        for task in np.unique(val.tasks):
            per_task[str(task)] = evaluate(estimator, val.select_tasks([str(task)]))
    shear0 = None if val.shear is None else val.shear[0]
    latency = measure_latency(
        estimator, val.images[0], iters=latency_iters, threads=threads, shear=shear0
    )
    return {
        "source": source,
        "train_samples": len(dataset) - len(val),
        "held_out_samples": len(val),
        "input_mode": config.input_mode,
        "downsample": config.downsample,
        "epochs": config.epochs,
        "train_seconds": train_seconds,
        "ckpt": ckpt,
        **metrics,
        **baseline,
        "per_task": per_task,
        **latency,
    }


def format_report(r: dict[str, Any]) -> str:
    """Human-readable summary of :func:`run` with the goals."""

    def mark(ok: bool) -> str:
        return "ok" if ok else "MISSED"

    origin = (
        f"loaded from {r['ckpt']}" if r.get("ckpt") else f"trained in {r['train_seconds']:.0f} s"
    )
    lines = [
        f"IHP validation-split evaluation on {r['source']} (the split also selects the epoch)",
        f"  train / held-out samples: {r['train_samples']} / {r['held_out_samples']}  "
        f"(input {r['input_mode']}, downsample {r['downsample']}x, {r['epochs']} epochs, "
        f"{origin})",
        f"  MAE y     {r['mae_y_mm']:7.3f} mm   (goal <= {GOAL_MAE_MM} mm)  "
        f"{mark(r['mae_y_mm'] <= GOAL_MAE_MM)}",
        f"  MAE z     {r['mae_z_mm']:7.3f} mm   (goal <= {GOAL_MAE_MM} mm)  "
        f"{mark(r['mae_z_mm'] <= GOAL_MAE_MM)}",
        f"  MAE theta {r['mae_theta_deg']:7.3f} deg  (goal <= {GOAL_MAE_DEG} deg)  "
        f"{mark(r['mae_theta_deg'] <= GOAL_MAE_DEG)}",
    ]
    lines.append(
        f"  (mean-pose baseline: y {r['baseline_mae_y_mm']:.3f} mm, "
        f"z {r['baseline_mae_z_mm']:.3f} mm, theta {r['baseline_mae_theta_deg']:.3f} deg)"
    )
    for task, m in r.get("per_task", {}).items():
        lines.append(
            f"    {task:<10} y {m['mae_y_mm']:.3f} mm, z {m['mae_z_mm']:.3f} mm, "
            f"theta {m['mae_theta_deg']:.3f} deg"
        )
    lines += [
        f"  latency per estimate, CPU, {int(r['threads'])} thread(s):",
        f"    predict(img)         median {r['predict_ms_median']:.3f} ms, "
        f"p90 {r['predict_ms_p90']:.3f} ms  (goal <= {GOAL_LATENCY_MS} ms)  "
        f"{mark(r['predict_ms_median'] <= GOAL_LATENCY_MS)}",
        f"    estimator(obs, info) median {r['call_ms_median']:.3f} ms, "
        f"p90 {r['call_ms_p90']:.3f} ms",
    ]
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    from gromp_policies.inhand.config import INPUT_MODES, MODEL_KINDS
    from gromp_policies.inhand.rollouts import ROLLOUT_KINDS

    p = argparse.ArgumentParser(
        prog="python -m benchmarks.inhand_eval",
        description="Accuracy (where it is used) and CPU latency of the in-hand pose estimator.",
    )
    p.add_argument(
        "--on",
        choices=("rollouts", "sessions", "synthetic"),
        default="rollouts",
        help="frames to score: policy rollouts of held-out seeds (default), a handling-session "
        "dataset (--dataset) or synthetic renders",
    )
    p.add_argument("--task", action="append", choices=task_names())
    p.add_argument("--kinds", nargs="+", choices=ROLLOUT_KINDS, default=list(DEFAULT_TEST_KINDS))
    p.add_argument(
        "--train-kinds",
        nargs="+",
        choices=ROLLOUT_KINDS,
        default=list(DEFAULT_TRAIN_KINDS),
        help="rollout kinds the estimator trains on (default: "
        + " ".join(DEFAULT_TRAIN_KINDS)
        + "; the dp kinds train a Diffusion Policy first, the costliest step)",
    )
    p.add_argument("--data-dir", default="outputs/inhand", help="frames, policies, estimators")
    p.add_argument(
        "--test-episodes",
        type=positive_int,
        default=None,
        help="test rollouts per kind (default 20)",
    )
    p.add_argument(
        "--train-episodes",
        type=positive_int,
        default=None,
        help="training rollouts per kind (default: "
        + ", ".join(f"{k} {n}" for k, n in TRAIN_EPISODES.items())
        + ")",
    )
    p.add_argument("--model", choices=MODEL_KINDS, default="cnn")
    p.add_argument("--dp-dir", default=None, help="a trained Diffusion Policy for dp kinds")
    p.add_argument(
        "--demos", type=positive_int, default=20, help="demonstrations of the trained DP"
    )
    p.add_argument("--dim", type=int, default=None, help="GrOMP dimension (default: prior's)")
    p.add_argument("--variant", default="goal", help="task manifold variant of gromp-dp")
    p.add_argument("--max-steps", type=positive_int, default=256, help="time limit of DP rollouts")
    p.add_argument("--fresh", action="store_true", help="record and train everything again")
    p.add_argument(
        "--collect-only", action="store_true", help="record the frames (and the DP), then stop"
    )
    p.add_argument(
        "--inventory", action="store_true", help="list the stored frame files (cost) and stop"
    )
    p.add_argument("--retrain", action="store_true", help="train the estimator again")
    p.add_argument("--dataset", default=None, help="--on sessions: .npz / directory / task")
    p.add_argument("--profile", choices=sorted(PROFILES), default="quick")
    p.add_argument("--samples", type=positive_int, default=None, help="synthetic sample count")
    p.add_argument("--epochs", type=positive_int, default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--input-mode", choices=INPUT_MODES, default=None)
    p.add_argument("--ckpt", default=None, help="evaluate this trained estimator (no training)")
    p.add_argument("--out", default=None, help="save the trained estimator here")
    p.add_argument("--threads", type=positive_int, default=1, help="torch.set_num_threads")
    p.add_argument("--latency-iters", type=positive_int, default=500)
    p.add_argument(
        "--json", type=output_file, default=None, help="also write the results to this JSON file"
    )
    p.add_argument("--no-progress", action="store_true")
    return p


@reports_provenance
def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    args = build_parser().parse_args(argv)
    args.command = "python -m benchmarks.inhand_eval " + " ".join(
        sys.argv[1:] if argv is None else list(argv)
    )
    if args.out is not None and args.ckpt is None:
        from gromp_policies.inhand.checkpoint import check_save_target

        check_save_target(args.out)
    if args.inventory:
        text = inventory(args.data_dir)
        print(text)
        return {"inventory": text}
    if args.on == "rollouts":
        if not args.task:
            args.task = ["peg"]
        if args.epochs is None:
            args.epochs = ROLLOUT_EPOCHS
        if hasattr(os, "getloadavg"):
            print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
        r = run_rollouts(args)
        if args.collect_only:
            print("frames recorded under", args.data_dir)
            return r
        print(format_rollouts(r))
    else:
        if args.on == "sessions" and args.dataset is None:
            raise SystemExit("--on sessions needs --dataset (a handling-session dataset)")
        r = run(
            dataset_path=args.dataset if args.on == "sessions" else None,
            data_dir=None,
            profile=args.profile,
            samples=args.samples,
            epochs=args.epochs,
            seed=args.seed,
            ckpt=args.ckpt,
            out=args.out,
            threads=args.threads,
            latency_iters=args.latency_iters,
            input_mode=args.input_mode,
            progress=not args.no_progress,
        )
        print(format_report(r))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(r, fh, indent=2, default=float)
            fh.write("\n")
    return r


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.inhand_eval"))
