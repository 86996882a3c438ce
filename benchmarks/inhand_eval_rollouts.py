"""In-hand pose estimates on whole policy rollouts: goals, the operating range, scoring, the
frames and policies the scored rollouts come from, and their Markdown table.

Part of :mod:`benchmarks.inhand_eval` (``--on rollouts``, the default), which re-exports it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: Accuracy goals on rollout frames of held-out seeds, per task: coordinate -> MAE goal (mm for
#: y/z, degrees for theta).
ROLLOUT_GOALS: dict[str, dict[str, float]] = {
    "peg": {"y": 0.3, "theta": 0.5},
    "usb": {"y": 0.3, "z": 0.3},
    "battery": {"y": 0.5, "z": 0.5},
    "nut": {"spin": 3.0},
}
_KEYS = {"y": "mae_y_mm", "z": "mae_z_mm", "theta": "mae_theta_deg", "spin": "mae_spin_deg"}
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


# ============================================================================ rollouts
def _errors(pred: np.ndarray, target: np.ndarray) -> dict[str, float]:
    from gromp_policies.inhand.train import pose_errors

    if len(pred) == 0:
        out = {"mae_y_mm": math.nan, "mae_z_mm": math.nan, "mae_theta_deg": math.nan}
        if pred.shape[-1] == 4:
            out["mae_spin_deg"] = math.nan
        return out
    return pose_errors(pred, target)


def operating_range(
    task: str, widen: tuple[float, float, float] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """``(centre, half_width)`` of the in-hand poses the estimator is built for on ``task``.

    The reset spread of the task widened like the handling sessions' regrasps (``widen``,
    default :data:`gromp_envs.experts.inhand.REGRASP_WIDEN`, e.g. peg ``y +-6 mm``,
    ``z 12 +-6 mm``, ``theta +-30 deg``). A policy that turns the part further in the grasp has
    lost the task (the part no longer sits between the pads as intended); such frames are
    scored separately.
    """
    import importlib

    import gymnasium as gym

    import gromp_envs  # noqa: F401
    from gromp_envs.experts.inhand import REGRASP_WIDEN

    from .config import TASK_ENV_IDS

    module, cls = gym.spec(TASK_ENV_IDS[task]).entry_point.split(":")
    env_cls = getattr(importlib.import_module(module), cls)
    centre = np.asarray(env_cls.inhand_nominal, dtype=np.float64)
    factors = REGRASP_WIDEN if widen is None else widen
    half = np.asarray(factors) * np.asarray(env_cls.inhand_range, dtype=np.float64)
    return centre, half


def in_range(
    task: str, se2: np.ndarray, widen: tuple[float, float, float] | None = None
) -> np.ndarray:
    """Which in-hand poses ``(N, 3)`` lie in the task's :func:`operating_range`."""
    centre, half = operating_range(task, widen)
    dev = np.asarray(se2, dtype=np.float64) - centre
    dev[:, 2] = (dev[:, 2] + math.pi) % (2 * math.pi) - math.pi
    return np.all(np.abs(dev) <= half, axis=1)


def restrict_to_range(
    frames: Any, task: str, widen: tuple[float, float, float] | None = None
) -> Any:
    """Training frames: mark frames outside the operating range (``widen``: that of
    :func:`operating_range`) as not to be trained on.

    They stay in the sequences (the filter is calibrated on whole rollouts), but neither train
    the network nor count in the validation error that selects its weights, so that a few
    frames of a part turned 80 deg in the grasp do not dominate either.
    """
    held = np.ones(len(frames), bool) if frames.valid is None else frames.valid
    frames.valid = held & in_range(task, frames.se2, widen)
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


def resolve_policy_dir(path: str | os.PathLike, option: str = "--dp-dir") -> Path:
    """The saved Diffusion Policy at ``path``: the policy directory itself, or a training run
    directory (``python -m gromp_policies.diffusion.train --out RUN``) that holds it under
    ``policy/``.

    Args:
        path: the folder given.
        option: the command-line option that gave it, for the message.

    Raises:
        FileNotFoundError: naming ``path`` and ``option`` when neither holds a saved policy.
    """
    root = Path(path)
    for candidate in (root, root / "policy"):
        if (candidate / "config.json").is_file():
            return candidate
    raise FileNotFoundError(
        f"{option}{'' if option.endswith('=') else ' '}{root}: no saved Diffusion Policy "
        "there (no config.json in it or in its policy/ folder); pass the folder "
        "DiffusionPolicy.save wrote"
        + ("" if option.endswith("=") else f", or leave {option} out to train one")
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
        from .inhand_eval import measure_latency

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
