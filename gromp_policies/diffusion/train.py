"""Training loop and command line of the Diffusion Policy baseline.

Python API::

    from gromp_policies.diffusion import get_profile, train_policy

    policy = train_policy(episodes, get_profile("quick"), out_dir="runs/peg-dp")

Command line::

    python -m gromp_policies.diffusion.train --dataset gromp/peg-insertion/expert-v0 \\
        --out runs/peg-dp --profile quick [--max-demos N] [--seed S] [--resume]

What the loop does (paper, "Demonstration Processing"; Chi et al. 2023 for the rest):

1. fit the normaliser on all episodes; split episodes 80:20 (seeded); build the augmented
   :class:`~gromp_policies.diffusion.dataset.ChunkDataset` of each split;
2. AdamW with linear warmup + cosine decay (diffusers' ``get_cosine_schedule_with_warmup``), an
   EMA of the weights (diffusers' ``EMAModel`` with power-0.75 warmup);
3. every ``val_every`` steps, the validation diffusion loss of the EMA weights with fixed noise
   (so successive values are comparable); the EMA weights with the lowest validation loss are
   kept (the paper selects the weights with the lowest ``L_D``). Without validation episodes
   (a single demonstration) the clean training pairs stand in for them;
4. with ``out_dir``: ``checkpoint.pt`` every ``checkpoint_every`` steps and at the end (model,
   EMA, optimiser, LR schedule, RNG state, best weights, history), ``metrics.json``,
   ``train_config.json`` and the selected policy in ``policy/`` (see
   :meth:`DiffusionPolicy.save`). ``resume=True`` continues from ``checkpoint.pt`` exactly:
   batches are a function of ``(seed, epoch)``, the augmentation noise of ``(seed, item)``, and
   the diffusion noise generator's state is checkpointed.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from diffusers.optimization import get_cosine_schedule_with_warmup
from diffusers.training_utils import EMAModel
from tqdm.auto import tqdm

from .config import DiffusionConfig, get_profile
from .dataset import ChunkDataset, split_episodes, validate_episode
from .normalizer import PolicyNormalizer
from .policy import DiffusionPolicy

CHECKPOINT_FILE = "checkpoint.pt"
METRICS_FILE = "metrics.json"
TRAIN_CONFIG_FILE = "train_config.json"
POLICY_DIR = "policy"
#: Offset of the seed of the fixed validation noise.
_VAL_SEED_OFFSET = 7919

#: ``callback(step, metrics) -> stop?`` called after every gradient step.
Callback = Callable[[int, dict[str, float]], bool | None]


# ---------------------------------------------------------------------------- data loading
def load_episodes(dataset: str | os.PathLike, max_demos: int | None = None) -> list[dict]:
    """Load demonstration episodes for training: the single switch point of the CLI.

    ``dataset`` ending in ``.npz`` is read with :func:`load_episodes_npz`; anything else is a
    Minari dataset id or path read by :func:`gromp_envs.data.load_episodes`.
    """
    path = os.fspath(dataset)
    if path.endswith(".npz"):
        episodes = load_episodes_npz(path)
        return episodes[:max_demos] if max_demos is not None else episodes
    from gromp_envs.data import load_episodes as load_minari

    return load_minari(path, max_episodes=max_demos)


def save_episodes_npz(path: str | os.PathLike, episodes: Sequence[dict[str, np.ndarray]]) -> None:
    """Write episode dicts to one ``.npz`` (keys ``"<field>__<episode index>"``)."""
    arrays = {f"{k}__{i}": np.asarray(v) for i, ep in enumerate(episodes) for k, v in ep.items()}
    np.savez_compressed(path, **arrays)


def load_episodes_npz(path: str | os.PathLike) -> list[dict[str, np.ndarray]]:
    """Read episodes written by :func:`save_episodes_npz`.

    Raises:
        ValueError: when the file holds no ``"<field>__<index>"`` arrays.
    """
    with np.load(path) as data:
        episodes: dict[int, dict[str, np.ndarray]] = {}
        for key in data.files:
            field, sep, idx = key.rpartition("__")
            if not sep or not idx.isdigit():
                raise ValueError(f"{os.fspath(path)!r}: key {key!r} is not '<field>__<index>'")
            episodes.setdefault(int(idx), {})[field] = data[key]
    if not episodes:
        raise ValueError(f"{os.fspath(path)!r} holds no episodes")
    return [episodes[i] for i in sorted(episodes)]


# ---------------------------------------------------------------------------- training
@dataclasses.dataclass
class _State:
    step: int = 0
    best_val: float = math.inf
    best_step: int = -1
    best_state: dict[str, torch.Tensor] | None = None
    history: list[dict[str, float]] = dataclasses.field(default_factory=list)


def _batch_indices(n_items: int, batch_size: int, seed: int, step: int) -> np.ndarray:
    """Item indices of gradient step ``step``: epoch-wise seeded permutations, last partial
    batch dropped unless the dataset is smaller than one batch."""
    per_epoch = max(1, n_items // batch_size)
    epoch, pos = divmod(step, per_epoch)
    perm = np.random.default_rng([seed, epoch]).permutation(n_items)
    return perm[pos * batch_size : (pos + 1) * batch_size]


@torch.no_grad()
def evaluate_loss(
    policy: DiffusionPolicy, dataset: ChunkDataset, batch_size: int, seed: int
) -> float:
    """Mean diffusion loss over all items of ``dataset`` with noise fixed by ``seed``."""
    gen = torch.Generator().manual_seed(seed)
    total, count = 0.0, 0
    for start in range(0, len(dataset), batch_size):
        idx = np.arange(start, min(start + batch_size, len(dataset)))
        loss = policy.compute_loss(dataset.get_batch(idx), generator=gen)
        total += float(loss) * len(idx)
        count += len(idx)
    return total / max(count, 1)


def _comparable(d: dict[str, Any]) -> dict[str, Any]:
    """Config dict without the fields a resumed run may change."""
    d = copy.deepcopy(d)
    for key in ("progress", "num_threads", "device", "checkpoint_every"):
        d["train"].pop(key, None)
    return json.loads(json.dumps(d))


def train_policy(
    episodes: Sequence[dict[str, np.ndarray]],
    config: DiffusionConfig | None = None,
    out_dir: str | os.PathLike | None = None,
    *,
    resume: bool = False,
    progress: bool | None = None,
    callback: Callback | None = None,
) -> DiffusionPolicy:
    """Train a :class:`DiffusionPolicy` on demonstration episodes.

    Args:
        episodes: contract episode dicts (``proprio``, ``shear``, ``action`` at least).
        config: full configuration (default: the ``quick`` preset).
        out_dir: where checkpoints, metrics and the selected policy go (``None``: nothing is
            written and ``resume`` is unavailable).
        resume: continue from ``out_dir/checkpoint.pt`` (the configuration and the data must
            be the same; ``progress``, ``num_threads``, ``device`` and ``checkpoint_every`` may
            differ).
        progress: override ``config.train.progress`` (tqdm bar).
        callback: ``callback(step, metrics)`` after each step (``step`` counts completed steps);
            returning ``True`` stops training early (a checkpoint is written first).

    Returns:
        The policy with the EMA weights of lowest validation loss, in eval mode, on
        ``config.train.device``. ``policy.train_history`` holds the validation records.

    Raises:
        ValueError: on bad episodes, or when resuming against another config or dataset.
    """
    config = config or get_profile("quick")
    if not isinstance(config, DiffusionConfig):
        raise TypeError(f"config must be a DiffusionConfig, got {type(config).__name__}")
    if len(episodes) == 0:
        raise ValueError("train_policy needs at least one episode")
    for i, ep in enumerate(episodes):
        validate_episode(ep, i)
    if resume and out_dir is None:
        raise ValueError("resume=True needs out_dir")
    old_threads = torch.get_num_threads()
    if config.train.num_threads is not None:
        torch.set_num_threads(config.train.num_threads)
    try:
        return _train(episodes, config, out_dir, resume, progress, callback)
    finally:
        torch.set_num_threads(old_threads)


def _train(
    episodes: Sequence[dict[str, np.ndarray]],
    config: DiffusionConfig,
    out_dir: str | os.PathLike | None,
    resume: bool,
    progress: bool | None,
    callback: Callback | None,
) -> DiffusionPolicy:
    tc, dc, pc = config.train, config.data, config.policy
    show = tc.progress if progress is None else progress
    device = torch.device(tc.device)

    normalizer = PolicyNormalizer.fit(episodes)
    train_ids, val_ids = split_episodes(len(episodes), dc.val_ratio, tc.seed)
    train_ds = ChunkDataset([episodes[i] for i in train_ids], normalizer, pc.horizon, dc, tc.seed)
    if val_ids:
        val_eps, val_augment = [episodes[i] for i in val_ids], True
    else:  # a single demonstration: its clean pairs stand in for validation
        val_eps, val_augment = [episodes[i] for i in train_ids], False
    val_ds = ChunkDataset(val_eps, normalizer, pc.horizon, dc, tc.seed + 1, augment=val_augment)

    torch.manual_seed(tc.seed)
    policy = DiffusionPolicy(pc, normalizer).to(device)
    ema_policy = copy.deepcopy(policy)
    ema = EMAModel(
        policy.parameters(), decay=tc.ema_max_decay, use_ema_warmup=True, power=tc.ema_power
    )
    optimizer = torch.optim.AdamW(
        policy.parameters(), lr=tc.lr, betas=tc.betas, weight_decay=tc.weight_decay
    )
    lr_schedule = get_cosine_schedule_with_warmup(optimizer, tc.warmup_steps, tc.num_steps)
    gen = torch.Generator().manual_seed(tc.seed)
    state = _State()

    ckpt_path = os.path.join(out_dir, CHECKPOINT_FILE) if out_dir is not None else None
    if out_dir is not None:
        os.makedirs(out_dir, exist_ok=True)
        with open(os.path.join(out_dir, TRAIN_CONFIG_FILE), "w") as f:
            json.dump(config.to_dict(), f, indent=1)
    if resume:
        if not os.path.isfile(ckpt_path):
            raise FileNotFoundError(f"no checkpoint to resume at {ckpt_path!r}")
        ckpt = torch.load(ckpt_path, map_location=device, weights_only=True)
        if _comparable(ckpt["config"]) != _comparable(config.to_dict()):
            raise ValueError(f"{ckpt_path!r} was written with another configuration")
        if PolicyNormalizer.from_dict(ckpt["normalizer"]) != normalizer:
            raise ValueError(f"{ckpt_path!r} was trained on other data (normaliser differs)")
        policy.load_state_dict(ckpt["model"])
        ema.load_state_dict(ckpt["ema"])
        ema.to(device)
        optimizer.load_state_dict(ckpt["optimizer"])
        lr_schedule.load_state_dict(ckpt["lr_schedule"])
        gen.set_state(ckpt["generator"])
        state = _State(
            step=ckpt["step"],
            best_val=ckpt["best_val"],
            best_step=ckpt["best_step"],
            best_state=ckpt["best_state"],
            history=ckpt["history"],
        )

    def save_checkpoint() -> None:
        if ckpt_path is None:
            return
        tmp = ckpt_path + ".tmp"
        torch.save(
            {
                "step": state.step,
                "model": policy.state_dict(),
                "ema": ema.state_dict(),
                "optimizer": optimizer.state_dict(),
                "lr_schedule": lr_schedule.state_dict(),
                "generator": gen.get_state(),
                "best_val": state.best_val,
                "best_step": state.best_step,
                "best_state": state.best_state,
                "history": state.history,
                "config": config.to_dict(),
                "normalizer": normalizer.to_dict(),
            },
            tmp,
        )
        os.replace(tmp, ckpt_path)
        with open(os.path.join(out_dir, METRICS_FILE), "w") as f:
            json.dump(
                {
                    "best_val": state.best_val,
                    "best_step": state.best_step,
                    "history": state.history,
                },
                f,
                indent=1,
            )

    bar = tqdm(total=tc.num_steps, initial=state.step, disable=not show, desc="diffusion")
    running, n_running, t0 = 0.0, 0, time.perf_counter()
    stopped = False
    policy.train()
    while state.step < tc.num_steps and not stopped:
        idx = _batch_indices(len(train_ds), tc.batch_size, tc.seed, state.step)
        loss = policy.compute_loss(train_ds.get_batch(idx), generator=gen)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        lr_schedule.step()
        ema.step(policy.parameters())
        state.step += 1
        loss_value = float(loss.detach())
        running += loss_value
        n_running += 1
        metrics = {"train_loss": loss_value, "lr": lr_schedule.get_last_lr()[0]}
        if state.step % tc.val_every == 0 or state.step == tc.num_steps:
            ema.copy_to(ema_policy.parameters())
            val = evaluate_loss(ema_policy, val_ds, tc.batch_size, tc.seed + _VAL_SEED_OFFSET)
            record = {
                "step": state.step,
                "train_loss": running / n_running,
                "val_loss": val,
                "lr": metrics["lr"],
                "elapsed_s": time.perf_counter() - t0,
            }
            state.history.append(record)
            running, n_running = 0.0, 0
            metrics["val_loss"] = val
            if val < state.best_val:
                state.best_val, state.best_step = val, state.step
                state.best_state = {
                    k: v.detach().cpu().clone() for k, v in ema_policy.state_dict().items()
                }
            bar.set_postfix(
                loss=f"{loss_value:.4f}", val=f"{val:.4f}", best=f"{state.best_val:.4f}"
            )
        elif state.step % 10 == 0:
            bar.set_postfix(loss=f"{loss_value:.4f}", best=f"{state.best_val:.4f}")
        bar.update(1)
        if callback is not None and callback(state.step, metrics):
            stopped = True
        if state.step % tc.checkpoint_every == 0 or state.step == tc.num_steps or stopped:
            save_checkpoint()
    bar.close()

    final = DiffusionPolicy(pc, normalizer)
    if state.best_state is not None:
        final.load_state_dict(state.best_state)
    else:  # stopped before the first validation: deploy the current EMA weights
        ema.copy_to(ema_policy.parameters())
        final.load_state_dict(ema_policy.state_dict())
    final = final.to(device).eval()
    final.train_history = list(state.history)
    if out_dir is not None and not stopped:
        final.save(os.path.join(out_dir, POLICY_DIR))
    return final


# ---------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m gromp_policies.diffusion.train",
        description="Train the Diffusion Policy baseline on GrOMP demonstrations.",
    )
    p.add_argument(
        "--dataset",
        required=True,
        help="Minari dataset id or path (gromp_envs.data), or an .npz of episodes",
    )
    p.add_argument("--out", required=True, help="output directory (checkpoints, policy/)")
    p.add_argument("--profile", choices=("quick", "paper", "tiny"), default="quick")
    p.add_argument("--max-demos", type=int, default=None, help="use the first N demonstrations")
    p.add_argument("--seed", type=int, default=None, help="training seed (default: preset's)")
    p.add_argument("--steps", type=int, default=None, help="override the number of steps")
    p.add_argument("--device", default=None, help="torch device (default: preset's)")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.max_demos is not None and args.max_demos < 1:
        raise SystemExit("--max-demos must be >= 1")
    config = get_profile(args.profile).with_train(
        seed=args.seed, num_steps=args.steps, device=args.device, num_threads=args.threads
    )
    episodes = load_episodes(args.dataset, args.max_demos)
    print(f"training on {len(episodes)} episodes, profile {args.profile!r} -> {args.out}")
    policy = train_policy(
        episodes, config, args.out, resume=args.resume, progress=not args.no_progress
    )
    best = min(policy.train_history, key=lambda r: r["val_loss"], default=None)
    if best is not None:
        print(f"best validation loss {best['val_loss']:.5f} at step {best['step']}")
    print(f"policy saved to {os.path.join(args.out, POLICY_DIR)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
