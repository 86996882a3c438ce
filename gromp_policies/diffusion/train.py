"""Command line of the Diffusion Policy baseline, and the loading of its demonstrations.

Python API::

    from gromp_policies.diffusion import DiffusionConfig, train_policy

    policy = train_policy(episodes, DiffusionConfig.preset("quick"), out_dir="runs/peg-dp")
    cfg = DiffusionConfig.preset("quick", inhand_input="ihp")     # + the tactile in-hand pose
    policy = train_policy(episodes_with_rgb, cfg, inhand=estimator, identity=identity)

Command line::

    python -m gromp_policies.diffusion.train --dataset gromp/peg-insertion/expert-v0 \
        --out runs/peg-dp --profile quick [--max-demos N] [--seed S] [--resume] \
        [--n-obs-steps 1|2] [--inhand none|ihp|oracle --ihp-dir DIR] [--encoder cnn|coord|keypoints]
        [--action-frame tool|object]

The training loop itself (:func:`train_policy`: validation, the choice of the deployed
weights, checkpoints and resuming) is in :mod:`~gromp_policies.diffusion.train_loop`, and this
module re-exports its public names. What stays here is what the command needs around it:
:func:`load_episodes` (a Minari dataset or an ``.npz`` of episodes, written by
:func:`save_episodes_npz`), :func:`identity_from_dataset` (what a policy is trained on, from
the dataset's metadata) and the ``gromp-train-dp`` entry point (:func:`main`, :func:`cli`).
"""

from __future__ import annotations

import argparse
import os
import shutil
from collections.abc import Sequence
from typing import Any

import numpy as np

from gromp_envs.configuration import add_set_argument, parse_assignment

from .config import (
    ACTION_FRAMES,
    ENCODER_KINDS,
    INHAND_INPUTS,
    PROFILES,
    SELECT_RULES,
    DiffusionConfig,
)
from .policy import PolicyIdentity
from .train_loop import (  # noqa: F401 (re-exported: the training loop and its file names)
    CHECKPOINT_FILE,
    METRICS_FILE,
    POLICY_DIR,
    TRAIN_CONFIG_FILE,
    Callback,
    evaluate_action_error,
    evaluate_loss,
    train_policy,
)


# ---------------------------------------------------------------------------- data loading
def load_episodes(
    dataset: str | os.PathLike,
    max_demos: int | None = None,
    *,
    data_dir: str | os.PathLike | None = None,
    include_tactile_rgb: bool = False,
    verify: bool | None = None,
) -> list[dict]:
    """Load demonstration episodes for training: the single switch point of the CLI.

    ``dataset`` ending in ``.npz`` is read with :func:`load_episodes_npz`; anything else is a
    Minari dataset id or path read by :func:`gromp_envs.data.load_episodes` (under
    ``data_dir``; with the gel images when ``include_tactile_rgb``; ``verify=False`` skips the
    check of the arrays against the digests recorded when they were written).
    """
    path = os.fspath(dataset)
    if path.endswith(".npz"):
        episodes = load_episodes_npz(path)
        if max_demos is not None and max_demos > len(episodes):
            raise ValueError(f"max_demos={max_demos} but {path} holds {len(episodes)} episode(s)")
        return episodes[:max_demos] if max_demos is not None else episodes
    from gromp_envs.data import load_episodes as load_minari

    return load_minari(
        path,
        max_episodes=max_demos,
        data_dir=data_dir,
        include_tactile_rgb=include_tactile_rgb,
        verify=verify,
    )


def identity_from_dataset(
    dataset: str | os.PathLike, *, data_dir: str | os.PathLike | None = None, **extra: Any
) -> PolicyIdentity:
    """:class:`PolicyIdentity` of a Minari demonstration dataset: task, env id, dataset id and
    tactile mode from its metadata (the env's default tactile mode when it was not set)."""
    import inspect

    from gromp_envs.core.base import GrompEnv
    from gromp_envs.data import TASKS, open_dataset

    handle = open_dataset(dataset, data_dir=data_dir)
    g = handle.gromp
    env_id = g.get("env_id")
    task = next((t.name for t in TASKS.values() if t.env_id == env_id), None)
    tactile = g.get("tactile") or (g.get("env_kwargs") or {}).get("tactile")
    if tactile is None:
        tactile = inspect.signature(GrompEnv.__init__).parameters["tactile"].default
    keys = ("base_seed", "expert_name", "expert_style", "judge_version", "physics_digest")
    facts = {k: g[k] for k in keys if g.get(k) is not None}
    facts.update(extra)
    return PolicyIdentity(
        task=task, env_id=env_id, dataset_id=handle.dataset_id, tactile=tactile, extra=facts
    )


def save_episodes_npz(path: str | os.PathLike, episodes: Sequence[dict[str, np.ndarray]]) -> None:
    """Write episode dicts to one ``.npz`` (keys ``"<field>__<episode index>"``)."""
    arrays = {f"{k}__{i}": np.asarray(v) for i, ep in enumerate(episodes) for k, v in ep.items()}
    np.savez_compressed(path, **arrays)


def load_episodes_npz(path: str | os.PathLike) -> list[dict[str, np.ndarray]]:
    """Read episodes written by :func:`save_episodes_npz`.

    Raises:
        ValueError: naming the file, when it is corrupt or truncated or holds no
            ``"<field>__<index>"`` arrays.
    """
    from gromp_envs.atomic_files import read_npz

    data = read_npz(path, "episodes file")
    episodes: dict[int, dict[str, np.ndarray]] = {}
    for key, value in data.items():
        field, sep, idx = key.rpartition("__")
        if not sep or not idx.isdigit():
            raise ValueError(f"{os.fspath(path)!r}: key {key!r} is not '<field>__<index>'")
        episodes.setdefault(int(idx), {})[field] = value
    if not episodes:
        raise ValueError(f"{os.fspath(path)!r} holds no episodes")
    return [episodes[i] for i in sorted(episodes)]


# ---------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m gromp_policies.diffusion.train",
        description="Train the Diffusion Policy baseline on GrOMP demonstrations.",
    )
    p.add_argument(
        "--dataset",
        required=True,
        action="append",
        help="Minari dataset id or path (gromp_envs.data), or an .npz of episodes (one: the "
        "policy records its dataset's identity)",
    )
    p.add_argument("--data-dir", default=None, help="datasets root for a dataset id")
    p.add_argument("--out", required=True, help="output directory (checkpoints, policy/)")
    p.add_argument("--profile", choices=tuple(PROFILES), default="quick")
    p.add_argument("--max-demos", type=int, default=None, help="use the first N demonstrations")
    p.add_argument(
        "--no-verify",
        action="store_true",
        help="read the demonstrations without checking them against their recorded digests",
    )
    p.add_argument("--seed", type=int, default=None, help="training seed (default: preset's)")
    p.add_argument("--steps", type=int, default=None, help="override the number of steps")
    p.add_argument("--device", default=None, help="torch device (default: preset's)")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--n-obs-steps", type=int, default=None, help="observation horizon T_o")
    p.add_argument(
        "--inhand",
        choices=INHAND_INPUTS,
        default=None,
        help="in-hand pose input (ihp needs --ihp-dir and a dataset with --tactile-rgb)",
    )
    p.add_argument("--ihp-dir", default=None, help="trained in-hand pose estimator (for ihp)")
    p.add_argument("--encoder", choices=ENCODER_KINDS, default=None)
    p.add_argument(
        "--action-frame",
        choices=ACTION_FRAMES,
        default=None,
        help="poses the network sees and predicts: tool (paper) or object (needs --inhand)",
    )
    p.add_argument(
        "--select",
        choices=SELECT_RULES,
        default=None,
        help="which EMA weights to deploy (default: preset's)",
    )
    add_set_argument(p, "data.val_ratio=0")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    p.add_argument(
        "--overwrite", action="store_true", help="replace a policy already trained in OUT"
    )
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    from gromp_envs.atomic_files import refuse_finished_output
    from gromp_envs.cli_errors import UsageError
    from gromp_policies.devices import check_device

    args = build_parser().parse_args(argv)
    if args.max_demos is not None and args.max_demos < 1:
        raise UsageError("--max-demos must be >= 1")
    if args.resume and args.overwrite:
        raise UsageError("--resume and --overwrite exclude each other")
    if len(args.dataset) > 1:
        raise UsageError(
            f"--dataset given {len(args.dataset)} times: a policy trains on one dataset (its "
            "identity is recorded); to mix several, load their episodes and call train_policy"
        )
    args.dataset = args.dataset[0]
    if not args.resume:
        refuse_finished_output(
            args.out,
            [os.path.join(POLICY_DIR, "config.json")],
            overwrite=args.overwrite,
            what="training output folder",
        )
        if not args.overwrite and os.path.isfile(os.path.join(args.out, CHECKPOINT_FILE)):
            raise UsageError(
                f"training output folder {args.out!r} holds an unfinished run "
                f"({CHECKPOINT_FILE}); pass --resume to continue it or --overwrite to start again"
            )
    config = DiffusionConfig.preset(
        args.profile,
        n_obs_steps=args.n_obs_steps,
        inhand_input=args.inhand,
        encoder=args.encoder,
        action_frame=args.action_frame,
        seed=args.seed,
        num_steps=args.steps,
        device=args.device,
        num_threads=args.threads,
        select=args.select,
    )
    if args.set:
        config = config.updated(dict(parse_assignment(a) for a in args.set))
    check_device(config.train.device)  # before the data are read
    estimator = None
    if config.inhand_input == "ihp":
        if args.ihp_dir is None:
            raise UsageError("--inhand ihp needs --ihp-dir (a trained in-hand pose estimator)")
        from gromp_policies.inhand import InHandPoseEstimator

        estimator = InHandPoseEstimator.load(args.ihp_dir)
    episodes = load_episodes(
        args.dataset,
        args.max_demos,
        data_dir=args.data_dir,
        include_tactile_rgb=config.inhand_input == "ihp",
        verify=False if args.no_verify else None,
    )
    identity = None
    if not os.fspath(args.dataset).endswith(".npz"):
        identity = identity_from_dataset(args.dataset, data_dir=args.data_dir)
    if args.overwrite:  # the old run goes now: an interrupted new one never sits beside it
        for name in (POLICY_DIR, CHECKPOINT_FILE, CHECKPOINT_FILE + ".tmp", METRICS_FILE):
            old = os.path.join(args.out, name)
            if os.path.isdir(old):
                shutil.rmtree(old)
            elif os.path.exists(old):
                os.remove(old)
    print(f"training on {len(episodes)} episodes, profile {args.profile!r} -> {args.out}")
    policy = train_policy(
        episodes,
        config,
        args.out,
        resume=args.resume,
        progress=not args.no_progress,
        inhand=estimator,
        identity=identity,
    )
    chosen = next((r for r in policy.train_history if r["step"] == policy.selected_step), None)
    if chosen is not None:
        extra = ""
        if "action_mm" in chosen:
            extra = f", held-out action error {chosen['action_mm']:.2f} mm"
            extra += f" / {chosen['action_deg']:.2f} deg"
        print(
            f"deployed the EMA of step {chosen['step']} ({config.train.select}): validation "
            f"loss {chosen['val_loss']:.5f}{extra}"
        )
    print(f"policy saved to {os.path.join(args.out, POLICY_DIR)}")
    return 0


def cli() -> int:
    """Console entry point: :func:`main` with one-line errors for bad input (exit status 2)."""
    from gromp_envs.cli_errors import run_cli

    return run_cli(main, prog="gromp-train-dp")


if __name__ == "__main__":
    raise SystemExit(cli())
