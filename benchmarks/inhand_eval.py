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
import math
import os
import sys
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gromp_envs.layout import SHEAR_SHAPE
from gromp_envs.tasks.registry import task_names

from .provenance import reports_provenance

#: Accuracy goals on rollout frames of held-out seeds, per task: coordinate -> MAE goal (mm for
#: y/z, degrees for theta).
ROLLOUT_GOALS: dict[str, dict[str, float]] = {
    "peg": {"y": 0.3, "theta": 0.5},
    "usb": {"y": 0.3, "z": 0.3},
    "battery": {"y": 0.5, "z": 0.5},
    "nut": {"spin": 3.0},
}
_KEYS = {"y": "mae_y_mm", "z": "mae_z_mm", "theta": "mae_theta_deg", "spin": "mae_spin_deg"}
#: Accuracy goals of the handling-session / synthetic evaluation and the latency goal.
GOAL_MAE_MM = 0.5
GOAL_MAE_DEG = 1.0
GOAL_LATENCY_MS = 2.0
#: Rollout kinds scored by default and recorded for training by default.
DEFAULT_TEST_KINDS = ("expert", "kinesthetic", "expert-noisy", "dp", "gromp-dp")
DEFAULT_TRAIN_KINDS = ("session", "expert", "kinesthetic", "expert-noisy", "dp", "gromp-dp")
#: Rollouts (handling sessions) recorded per kind: training and test splits. Policy rollouts
#: run 256 steps, the expert's end at success after 30-75 steps, a session has 41 frames.
TRAIN_EPISODES = {
    "session": 80,
    "expert": 40,
    "kinesthetic": 40,
    "expert-noisy": 60,
    "dp": 40,
    "gromp-dp": 10,
}
#: Training epochs of the command path (the validation error stops improving after 10-15).
ROLLOUT_EPOCHS = 20
TEST_EPISODES = {k: 20 for k in TRAIN_EPISODES}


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


# ============================================================================ rollouts
def _errors(pred: np.ndarray, target: np.ndarray) -> dict[str, float]:
    from gromp_policies.inhand.train import pose_errors

    if len(pred) == 0:
        out = {"mae_y_mm": math.nan, "mae_z_mm": math.nan, "mae_theta_deg": math.nan}
        if pred.shape[-1] == 4:
            out["mae_spin_deg"] = math.nan
        return out
    return pose_errors(pred, target)


def operating_range(task: str) -> tuple[np.ndarray, np.ndarray]:
    """``(centre, half_width)`` of the in-hand poses the estimator is built for on ``task``.

    The reset spread of the task widened like the handling sessions' regrasps
    (:data:`gromp_envs.experts.inhand.REGRASP_WIDEN`, e.g. peg ``y +-6 mm``, ``z 12 +-6 mm``,
    ``theta +-30 deg``). A policy that turns the part further in the grasp has lost the task
    (the part no longer sits between the pads as intended); such frames are scored separately.
    """
    import importlib

    import gymnasium as gym

    import gromp_envs  # noqa: F401
    from gromp_envs.experts.inhand import REGRASP_WIDEN

    from .config import TASK_ENV_IDS

    module, cls = gym.spec(TASK_ENV_IDS[task]).entry_point.split(":")
    env_cls = getattr(importlib.import_module(module), cls)
    centre = np.asarray(env_cls.inhand_nominal, dtype=np.float64)
    half = np.asarray(REGRASP_WIDEN) * np.asarray(env_cls.inhand_range, dtype=np.float64)
    return centre, half


def in_range(task: str, se2: np.ndarray) -> np.ndarray:
    """Which in-hand poses ``(N, 3)`` lie in the task's :func:`operating_range`."""
    centre, half = operating_range(task)
    dev = np.asarray(se2, dtype=np.float64) - centre
    dev[:, 2] = (dev[:, 2] + math.pi) % (2 * math.pi) - math.pi
    return np.all(np.abs(dev) <= half, axis=1)


def restrict_to_range(frames: Any, task: str) -> Any:
    """Training frames: mark frames outside the operating range as not to be trained on.

    They stay in the sequences (the filter is calibrated on whole rollouts), but neither train
    the network nor count in the validation error that selects its weights, so that a few
    frames of a part turned 80 deg in the grasp do not dominate either.
    """
    held = np.ones(len(frames), bool) if frames.valid is None else frames.valid
    frames.valid = held & in_range(task, frames.se2)
    return frames


def score_rollouts(estimator: Any, frames: Any, task: str | None = None) -> dict[str, Any]:
    """Errors of ``estimator`` on a rollout frame set (an ``InHandDataset`` of sequences).

    Every rollout is filtered from its reset; frames are scored where the part is held by both
    pads and, with ``task``, its true in-hand pose lies in :func:`operating_range`.

    Returns a dict with ``rollouts``, ``frames`` (frames scored), ``filtered``, ``single`` and
    ``reset_mean`` (each :func:`~gromp_policies.inhand.train.pose_errors`), ``held_frames``,
    ``all_held`` (filtered errors over every held frame, in range or not), the mean in-hand
    travel per rollout (``slip_mm``/``slip_deg``: range of the true pose), and ``mean_std``
    (the estimator's average reported std over the scored frames, mm / mm / deg).
    """
    from gromp_policies.inhand.train import filtered_estimates, reset_prior, targets

    truth_all = targets(estimator, frames)
    single, single_std = estimator.predict_frames(frames.images, frames.shear)
    if estimator.filter_params.enabled:
        mean, std = filtered_estimates(estimator, frames, frames=(single, single_std))
    else:
        mean, std = single, single_std
    held = np.ones(len(frames), bool) if frames.valid is None else frames.valid
    scored = held.copy()
    if task is not None:
        scored &= in_range(task, frames.se2)
    prior = reset_prior(frames, truth_all)
    base = truth_all[held].mean(axis=0) if prior is None else prior[0]
    seqs = frames.sequences()
    travel = np.array([np.ptp(truth_all[idx], axis=0) for idx in seqs])
    truth = truth_all[scored]
    units = np.array([1e3, 1e3, 180 / math.pi, 180 / math.pi])[: truth_all.shape[1]]
    return {
        "rollouts": len(seqs),
        "frames": int(scored.sum()),
        "held_frames": int(held.sum()),
        "filtered": _errors(mean[scored], truth),
        "single": _errors(single[scored], truth),
        "reset_mean": _errors(np.broadcast_to(base, truth.shape), truth),
        "all_held": _errors(mean[held], truth_all[held]),
        "slip_mm": (travel[:, :2].mean(axis=0) * 1e3).tolist(),
        "slip_deg": float(np.rad2deg(travel[:, 2].mean())),
        "spin_travel_deg": float(np.rad2deg(travel[:, 3].mean())) if len(units) == 4 else None,
        "mean_std": (std[scored].mean(axis=0) * units).tolist(),
    }


def _pooled(parts: list[tuple[dict[str, Any], Any, Any]]) -> dict[str, float]:
    """Frame-weighted mean of the filtered errors over kinds."""
    total = sum(p[0]["frames"] for p in parts)
    out = {}
    for key in _KEYS.values():
        if all(key in p[0]["filtered"] for p in parts):
            out[key] = sum(p[0]["filtered"][key] * p[0]["frames"] for p in parts) / max(total, 1)
    out["frames"] = total
    return out


def goal_status(task: str, errors: dict[str, float]) -> tuple[bool, str]:
    """Whether ``errors`` (a :func:`pose_errors` dict) meet the task's rollout goals."""
    goals = ROLLOUT_GOALS.get(task, {})
    unit = {"y": "mm", "z": "mm", "theta": "deg", "spin": "deg"}
    ok = all(errors.get(_KEYS[c], math.inf) <= g for c, g in goals.items())
    text = ", ".join(f"{c} <= {g} {unit[c]}" for c, g in goals.items())
    return ok, text


def resolve_policy_dir(path: str | os.PathLike) -> Path:
    """The saved Diffusion Policy at ``path``: the policy directory itself, or a training run
    directory (``python -m gromp_policies.diffusion.train --out RUN``) that holds it under
    ``policy/``.

    Raises:
        FileNotFoundError: naming ``path`` when neither holds a saved policy.
    """
    root = Path(path)
    for candidate in (root, root / "policy"):
        if (candidate / "config.json").is_file():
            return candidate
    raise FileNotFoundError(
        f"--dp-dir {root}: no saved Diffusion Policy there (no config.json in it or in its "
        "policy/ folder); pass the folder DiffusionPolicy.save wrote, or leave --dp-dir out "
        "to train one under --data-dir"
    )


def ensure_policy(task: str, args: argparse.Namespace) -> tuple[Any, Any, int]:
    """The Diffusion Policy, task manifold and GrOMP dimension of the policy kinds.

    The policy is loaded from ``--dp-dir`` when given (:func:`resolve_policy_dir`; a folder
    without a saved policy is an error, never trained into); else trained once (quick preset,
    ``--demos`` expert demonstrations collected with flow shear) and stored under
    ``--data-dir/<task>/dp``. The manifold is fitted on the same demonstrations
    (``--variant``, default ``"goal"``, which holds the assembled pose; the paper's variant holds
    the peg short of seated, so its rollouts would show that contact state mostly); the
    dimension is ``--dim`` or the prior's best.
    """
    from gromp_policies.diffusion import DiffusionPolicy
    from gromp_policies.manifold import TaskManifold

    from . import pipeline
    from .config import profile
    from .sweep import derive_seed

    # checked before any demonstration is collected
    user_dp = resolve_policy_dir(args.dp_dir) if args.dp_dir else None
    config = profile(
        "quick",
        tasks=(task,),
        demo_counts=(args.demos,),
        demo_pool=args.demos,
        prior_demos=min(10, args.demos),
        seed=args.seed,
        tactile="flow",
        # this DP drives the "dp" / "gromp-dp" rollout kinds, whose in-hand poses the
        # estimator is measured on; it reads no estimate itself (tool-frame poses)
        dp_inhand="none",
    )
    data_dir = Path(args.data_dir) / "demos"
    demos = pipeline.load_demos(task, config, str(data_dir))
    with warnings.catch_warnings():  # a thin manifold warns; the dim is reported anyway
        warnings.simplefilter("ignore")
        manifold = TaskManifold.fit([ep["T_so"] for ep in demos], variant=args.variant)
    dim = int(manifold.best_dim) if args.dim is None else int(args.dim)
    if args.dp_dir:
        # a user's policy is loaded, never trained over
        return DiffusionPolicy.load(user_dp), manifold, dim
    dp_dir = Path(args.data_dir) / task / "dp"
    if (dp_dir / "config.json").is_file() and not args.fresh:
        policy = DiffusionPolicy.load(dp_dir)
    else:
        t0 = time.perf_counter()
        policy = pipeline.train_policy(demos, config, seed=derive_seed(config, "train", task))
        policy.save(dp_dir)
        print(f"trained the {task} Diffusion Policy in {time.perf_counter() - t0:.0f} s")
    return policy, manifold, dim


def ensure_frames(
    task: str,
    kinds: Sequence[str],
    split: str,
    episodes: dict[str, int],
    args: argparse.Namespace,
) -> list[Path]:
    """Record (unless stored) the frame files of ``kinds`` in ``split``; returns their paths."""
    from gromp_policies.inhand.rollouts import POLICY_KINDS, collect_kind

    policy = manifold = dim = None
    if any(k in POLICY_KINDS for k in kinds):
        policy, manifold, dim = ensure_policy(task, args)
    paths = []
    for kind in kinds:
        t0 = time.perf_counter()
        path = collect_kind(
            task,
            kind,
            episodes[kind],
            split,
            args.data_dir,
            policy=policy,
            manifold=manifold,
            dim=dim,
            tactile="flow",
            max_episode_steps=args.max_steps if kind in POLICY_KINDS else None,
            overwrite=args.fresh,
            progress=not args.no_progress,
        )
        dt = time.perf_counter() - t0
        if dt > 1.0:
            size = path.stat().st_size / 2**20
            print(f"recorded {split} {kind} frames of {task}: {dt:.0f} s, {size:.0f} MiB")
        paths.append(path)
    return paths


def train_estimator(task: str, train_paths: list[Path], args: argparse.Namespace):
    """Train the estimator of ``task`` on the training frames (``--out``)."""
    from gromp_policies.inhand import IHPConfig, train_ihp
    from gromp_policies.inhand.rollouts import load_frames

    dataset = restrict_to_range(load_frames(train_paths), task)
    make = IHPConfig.paper if args.model == "vae" else IHPConfig
    from gromp_envs.data import get_task

    config = make(epochs=args.epochs, seed=args.seed, **get_task(task).inhand_options())
    t0 = time.perf_counter()
    out = Path(args.out) if args.out else Path(args.data_dir) / task / f"ihp-{args.model}"
    result = train_ihp(dataset, config, out_dir=out, progress=not args.no_progress)
    print(
        f"trained the {task} estimator ({args.model}) on {len(dataset.held_frames())} frames in "
        f"{time.perf_counter() - t0:.0f} s -> {out}"
    )
    return result.estimator, str(out)


def inventory(data_dir: str | os.PathLike) -> str:
    """Markdown table of the stored frame files: rollouts, frames, recording time, disk."""
    rows = [
        "| task | split | kind | rollouts | frames | recording s | MiB |",
        "|---|---|---|---|---|---|---|",
    ]
    totals: dict[str, list[float]] = {}
    for path in sorted(Path(data_dir).glob("*/*-*.npz")):
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta_json"]))
            frames = int(z["inhand_se2"].shape[0])
        task, (split, kind) = path.parent.name, path.stem.split("-", 1)
        secs = float(meta.get("collection_seconds", math.nan))
        mib = path.stat().st_size / 2**20
        rows.append(
            f"| {task} | {split} | {kind} | {len(meta.get('session_seeds', []))} | {frames} | "
            f"{secs:.0f} | {mib:.0f} |"
        )
        t = totals.setdefault(task, [0.0, 0.0, 0.0])
        t[0] += frames
        t[1] += secs
        t[2] += mib
    for task, (frames, secs, mib) in totals.items():
        rows.append(f"| {task} | all | all | | {frames:.0f} | {secs:.0f} | {mib:.0f} |")
    return "\n".join(rows)


def episode_counts(kinds: Sequence[str], override: int | None, default: dict[str, int]):
    return {k: default[k] if override is None else int(override) for k in kinds}


def run_rollouts(args: argparse.Namespace) -> dict[str, Any]:
    """``--on rollouts``: score (and, without ``--ckpt``, build) the estimator of each task."""
    import torch

    from gromp_policies.inhand import InHandPoseEstimator
    from gromp_policies.inhand.rollouts import check_disjoint, load_frames

    torch.set_num_threads(args.threads)
    results: dict[str, Any] = {"tasks": {}, "command": args.command}
    for task in args.task:
        test_eps = episode_counts(args.kinds, args.test_episodes, TEST_EPISODES)
        test_paths = ensure_frames(task, args.kinds, "test", test_eps, args)
        train_paths: list[Path] = []
        train_eps = episode_counts(args.train_kinds, args.train_episodes, TRAIN_EPISODES)
        if args.collect_only:
            ensure_frames(task, args.train_kinds, "train", train_eps, args)
            continue
        if args.ckpt:
            estimator = InHandPoseEstimator.load(args.ckpt)
            ckpt = args.ckpt
        else:
            train_paths = ensure_frames(task, args.train_kinds, "train", train_eps, args)
            out = Path(args.out) if args.out else Path(args.data_dir) / task / f"ihp-{args.model}"
            if (out / "config.json").is_file() and not args.fresh and not args.retrain:
                estimator, ckpt = InHandPoseEstimator.load(out), str(out)
            else:
                estimator, ckpt = train_estimator(task, train_paths, args)
        train_seed_files = [
            p for p in Path(args.data_dir, task).glob("train-*.npz") if p.name.endswith(".npz")
        ]
        check_disjoint(train_seed_files, test_paths)
        rows = {}
        for kind, path in zip(args.kinds, test_paths, strict=True):
            frames = load_frames([path])
            rows[kind] = score_rollouts(estimator, frames, task)
            del frames
        pooled = _pooled([(r, None, None) for r in rows.values()])
        ok, goal_text = goal_status(task, pooled)
        probe = load_frames([test_paths[0]])
        latency = measure_latency(
            estimator,
            probe.images[0],
            iters=args.latency_iters,
            threads=1,
            shear=None if probe.shear is None else probe.shear[0],
        )
        results["tasks"][task] = {
            "ckpt": ckpt,
            "kinds": rows,
            "pooled": pooled,
            "goal": goal_text,
            "goal_met": ok,
            "latency": latency,
            "filter": estimator.filter_params.to_dict(),
            "model": estimator.config.model,
        }
    return results


def format_rollouts(r: dict[str, Any]) -> str:
    """Markdown table (one row per task and rollout kind) plus the goal lines."""
    lines = [
        "| task | kind | rollouts | frames scored / held | travel y, z mm / theta, spin deg "
        "| y mm | z mm | theta deg | spin deg | single-frame y / z / theta / spin "
        "| reset-mean control | all held frames y / z / theta / spin |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def spin(e: dict[str, float], fmt: str = ".2f") -> str:
        return "-" if "mae_spin_deg" not in e else format(e["mae_spin_deg"], fmt)

    for task, t in r["tasks"].items():
        for kind, k in t["kinds"].items():
            f, s, b, a = k["filtered"], k["single"], k["reset_mean"], k["all_held"]
            turn = "-" if k.get("spin_travel_deg") is None else f"{k['spin_travel_deg']:.1f}"
            lines.append(
                f"| {task} | {kind} | {k['rollouts']} | {k['frames']} / {k['held_frames']} | "
                f"{k['slip_mm'][0]:.2f}, {k['slip_mm'][1]:.2f} / {k['slip_deg']:.1f}, {turn} | "
                f"{f['mae_y_mm']:.3f} | {f['mae_z_mm']:.3f} | {f['mae_theta_deg']:.2f} | "
                f"{spin(f)} | "
                f"{s['mae_y_mm']:.3f} / {s['mae_z_mm']:.3f} / {s['mae_theta_deg']:.2f} / "
                f"{spin(s)} | "
                f"{b['mae_y_mm']:.2f} / {b['mae_z_mm']:.2f} / {b['mae_theta_deg']:.1f} / "
                f"{spin(b, '.1f')} | "
                f"{a['mae_y_mm']:.2f} / {a['mae_z_mm']:.2f} / {a['mae_theta_deg']:.1f} / "
                f"{spin(a, '.1f')} |"
            )
        p = t["pooled"]
        lines.append(
            f"| {task} | **all kinds** | | {p['frames']} | | **{p['mae_y_mm']:.3f}** | "
            f"**{p['mae_z_mm']:.3f}** | **{p['mae_theta_deg']:.2f}** | **{spin(p)}** | | | |"
        )
    lines.append("")
    for task, t in r["tasks"].items():
        lat = t["latency"]
        status = "met" if t["goal_met"] else "MISSED"
        lines.append(
            f"{task}: goal {t['goal']} on all kinds pooled: {status}; model {t['model']}, "
            f"estimator(obs, info) median {lat['call_ms_median']:.3f} ms (p90 "
            f"{lat['call_ms_p90']:.3f} ms) on 1 thread; checkpoint {t['ckpt']}"
        )
    lines.append(
        "MAE over the frames of held-out seeds with the part held by both pads and within the "
        "operating range (reset spread widened 2x in y, z and 6x in theta); y, z, theta "
        "filtered causally from each rollout's reset, as online. Last column: every held frame."
    )
    return "\n".join(lines)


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
        "--train-kinds", nargs="+", choices=ROLLOUT_KINDS, default=list(DEFAULT_TRAIN_KINDS)
    )
    p.add_argument("--data-dir", default="outputs/inhand", help="frames, policies, estimators")
    p.add_argument(
        "--test-episodes", type=int, default=None, help="test rollouts per kind (default 20)"
    )
    p.add_argument(
        "--train-episodes",
        type=int,
        default=None,
        help="training rollouts per kind (default: sessions 80, expert kinds 60, dp 20, "
        "gromp-dp 10)",
    )
    p.add_argument("--model", choices=MODEL_KINDS, default="cnn")
    p.add_argument("--dp-dir", default=None, help="a trained Diffusion Policy for dp kinds")
    p.add_argument("--demos", type=int, default=20, help="demonstrations of the trained DP")
    p.add_argument("--dim", type=int, default=None, help="GrOMP dimension (default: prior's)")
    p.add_argument("--variant", default="goal", help="task manifold variant of gromp-dp")
    p.add_argument("--max-steps", type=int, default=256, help="time limit of DP rollouts")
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
    p.add_argument("--samples", type=int, default=None, help="synthetic sample count")
    p.add_argument("--epochs", type=int, default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--input-mode", choices=INPUT_MODES, default=None)
    p.add_argument("--ckpt", default=None, help="evaluate this trained estimator (no training)")
    p.add_argument("--out", default=None, help="save the trained estimator here")
    p.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    p.add_argument("--latency-iters", type=int, default=500)
    p.add_argument("--json", default=None, help="also write the results to this JSON file")
    p.add_argument("--no-progress", action="store_true")
    return p


@reports_provenance
def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    args = build_parser().parse_args(argv)
    args.command = "python -m benchmarks.inhand_eval " + " ".join(
        sys.argv[1:] if argv is None else list(argv)
    )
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
