"""Held-out accuracy and CPU latency of the tactile in-hand pose estimator (IHP).

Usage::

    python -m benchmarks.inhand_eval                          # synthetic data, quick profile
    python -m benchmarks.inhand_eval --dataset peg            # collected in-hand dataset
    python -m benchmarks.inhand_eval --dataset D --ckpt DIR   # evaluate a trained estimator

Trains an IHP (unless ``--ckpt`` is given) on the 80 % split of the dataset, reports the mean
absolute error of ``(y, z, theta)`` on the held-out 20 % (millimetres / degrees; goals
<= 0.5 mm and <= 1 degree), then times single estimates on the CPU (goal <= 2 ms per image pair,
``torch.set_num_threads(--threads)``): ``predict`` (preprocessing + network) and the full
``estimator(obs, info) -> T_to`` call used by ``GrOMPWrapper``.

With ``--ckpt`` the held-out split is rebuilt from the checkpoint's ``val_fraction`` and
``seed``, so it is the training run's own held-out set only when the same dataset is given.
Without ``--dataset`` the data are synthetic (:mod:`gromp_policies.inhand.synthetic`: the
env's gel renderer imaging a pressed rectangular face).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Accuracy and latency goals of the IHP.
GOAL_MAE_MM = 0.5
GOAL_MAE_DEG = 1.0
GOAL_LATENCY_MS = 2.0


@dataclass(frozen=True)
class Profile:
    """Benchmark size: synthetic sample count and training epochs."""

    samples: int
    epochs: int


PROFILES: dict[str, Profile] = {
    "tiny": Profile(samples=200, epochs=3),
    "quick": Profile(samples=2000, epochs=40),
    "full": Profile(samples=6000, epochs=80),
}


def measure_latency(
    estimator: Any,
    tactile_rgb: np.ndarray,
    iters: int = 500,
    warmup: int = 50,
    threads: int = 1,
) -> dict[str, float]:
    """Wall-clock latency of single estimates on one image pair ``(2, H, W, 3)``.

    Returns:
        ``predict_ms_median``, ``predict_ms_p90``, ``call_ms_median``, ``call_ms_p90``
        (``estimator(obs, info) -> T_to``), and ``threads``.
    """
    import torch

    prev = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        obs = {"tactile_rgb": tactile_rgb}
        out: dict[str, float] = {"threads": float(threads)}
        for name, fn in (
            ("predict", lambda: estimator.predict(tactile_rgb)),
            ("call", lambda: estimator(obs, {})),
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
    """Run the benchmark and return its results (see the module docstring)."""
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
    latency = measure_latency(estimator, val.images[0], iters=latency_iters, threads=threads)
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
    """Human-readable summary with the goals."""

    def mark(ok: bool) -> str:
        return "ok" if ok else "MISSED"

    origin = (
        f"loaded from {r['ckpt']}" if r.get("ckpt") else f"trained in {r['train_seconds']:.0f} s"
    )
    lines = [
        f"IHP held-out evaluation on {r['source']}",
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


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.inhand_eval",
        description="Held-out accuracy and CPU latency of the tactile in-hand pose estimator.",
    )
    p.add_argument(
        "--dataset", default=None, help=".npz / directory / task name; default synthetic"
    )
    p.add_argument("--data-dir", default=None, help="datasets root for a task name")
    p.add_argument("--profile", choices=sorted(PROFILES), default="quick")
    p.add_argument("--samples", type=int, default=None, help="synthetic sample count")
    p.add_argument("--epochs", type=int, default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--input-mode", choices=("raw", "diff"), default=None)
    p.add_argument("--ckpt", default=None, help="evaluate this trained estimator (no training)")
    p.add_argument("--out", default=None, help="save the trained estimator here")
    p.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    p.add_argument("--latency-iters", type=int, default=500)
    p.add_argument("--json", default=None, help="also write the results to this JSON file")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    r = run(
        dataset_path=args.dataset,
        data_dir=args.data_dir,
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
            json.dump(r, fh, indent=2)
            fh.write("\n")
    return r


if __name__ == "__main__":
    main()
