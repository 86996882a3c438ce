"""The training loop of the Diffusion Policy baseline, :func:`train_policy`.

Part of :mod:`gromp_policies.diffusion.train`, which re-exports every public name here and holds
the command line and the loading of demonstrations.

What the loop does (paper, "Demonstration Processing"; Chi et al. 2023 for the rest):

1. with an in-hand input, add it to every episode (:mod:`~gromp_policies.diffusion.inhand_input`:
   the estimator run causally over the demonstration's gel images, or the oracle); with
   ``action_frame="object"`` rewrite proprio and actions as object poses with it; split
   episodes 80:20 (seeded); fit the normaliser on the *training* split; build the augmented
   :class:`~gromp_policies.diffusion.dataset.ChunkDataset` of each split;
2. AdamW with linear warmup + cosine decay (diffusers' ``get_cosine_schedule_with_warmup``), an
   EMA of the weights (diffusers' ``EMAModel`` with power-0.75 warmup);
3. every ``val_every`` steps, the EMA weights are scored on the validation episodes: the
   diffusion loss with fixed noise, and the *action error* of chunks sampled with fixed noise
   from the clean validation observations against the demonstrations' action chunks
   (position mm + rotation deg, mean over the horizon). ``TrainConfig.select`` picks what is
   deployed: the lowest action error (default), the final EMA, or the lowest diffusion loss
   (the paper's rule; with 10-20 demonstrations the loss rises from a few hundred steps on as
   the denoiser overfits while the sampled actions keep improving, so it deploys an early,
   noisy model). Without validation episodes the final EMA is deployed;
4. with ``out_dir``: ``checkpoint.pt`` every ``checkpoint_every`` steps and at the end (model,
   EMA, optimiser, LR schedule, RNG state, best weights, history), ``metrics.json``,
   ``train_config.json`` and the selected policy in ``policy/`` (see
   :meth:`DiffusionPolicy.save`). ``resume=True`` continues from ``checkpoint.pt`` exactly:
   batches are a function of ``(seed, epoch)``, the augmentation noise of ``(seed, item)``, and
   the diffusion noise generator's state is checkpointed.
"""

from __future__ import annotations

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

from ..devices import check_device
from .config import DiffusionConfig, get_profile
from .dataset import ChunkDataset, split_episodes, validate_episode
from .inhand_input import to_object_frame, with_inhand_inputs
from .metrics import chunk_errors
from .normalizer import PolicyNormalizer
from .policy import DiffusionPolicy, PolicyIdentity

__all__ = [
    "CHECKPOINT_FILE",
    "METRICS_FILE",
    "POLICY_DIR",
    "TRAIN_CONFIG_FILE",
    "Callback",
    "evaluate_action_error",
    "evaluate_loss",
    "train_policy",
]

CHECKPOINT_FILE = "checkpoint.pt"
METRICS_FILE = "metrics.json"
TRAIN_CONFIG_FILE = "train_config.json"
POLICY_DIR = "policy"
#: Offset of the seed of the fixed validation noise.
_VAL_SEED_OFFSET = 7919
#: Offset of the seed of the fixed sampling noise of the validation action error.
_ACTION_SEED_OFFSET = 104729
#: Sampled chunks per batch in :func:`evaluate_action_error`.
_SAMPLE_BATCH = 512

#: ``callback(step, metrics) -> stop?`` called after every gradient step.
Callback = Callable[[int, dict[str, float]], bool | None]


@dataclasses.dataclass
class _State:
    step: int = 0
    best_val: float = math.inf  # best score under TrainConfig.select
    best_step: int = -1
    best_state: dict[str, torch.Tensor] | None = None
    history: list[dict[str, float]] = dataclasses.field(default_factory=list)
    running: float = 0.0  # train-loss sum since the last validation (a resumed run continues it)
    n_running: int = 0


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


@torch.no_grad()
def evaluate_action_error(
    policy: DiffusionPolicy, dataset: ChunkDataset, seed: int
) -> dict[str, float]:
    """Held-out action error of ``policy`` on the clean pairs of ``dataset``.

    One chunk is sampled per distinct (episode, time) pair with noise fixed by ``seed`` and
    compared with the demonstration's action chunk (:func:`~.metrics.chunk_errors`).

    Returns:
        ``{"action_mm", "action_deg", "action_score"}`` (means over pairs; the score is
        ``mm + deg``, the selection criterion).
    """
    keys = dataset.episode_ids * (int(dataset.time_indices.max()) + 1) + dataset.time_indices
    _, first = np.unique(keys, return_index=True)
    gen = torch.Generator().manual_seed(seed)
    pos, rot = [], []
    for start in range(0, len(first), _SAMPLE_BATCH):
        idx = first[start : start + _SAMPLE_BATCH]
        batch = dataset.get_batch(idx)  # copy 0 of each pair: clean when clean_first_copy
        target = policy.normalizer.action.unnormalize(batch.pop("action"))
        pred = policy.sample_normalized(batch, gen).cpu()
        p, r = chunk_errors(pred.numpy(), target.numpy())
        pos.append(p)
        rot.append(r)
    mm, deg = float(np.concatenate(pos).mean()), float(np.concatenate(rot).mean())
    return {"action_mm": mm, "action_deg": deg, "action_score": mm + deg}


def comparable_config(d: dict[str, Any]) -> dict[str, Any]:
    """Config dict (``DiffusionConfig.to_dict()``) without the fields a resumed run may change
    (progress bar, threads, device, checkpoint interval): what ``resume`` requires to match."""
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
    inhand: Any = None,
    identity: PolicyIdentity | dict[str, Any] | None = None,
) -> DiffusionPolicy:
    """Train a :class:`DiffusionPolicy` on demonstration episodes.

    Args:
        episodes: contract episode dicts (``proprio``, ``shear``, ``action`` at least; with
            ``inhand_input="ihp"`` also ``tactile_rgb``, with ``"oracle"`` ``inhand_se2`` or
            ``T_to``).
        config: full configuration (default: the ``quick`` preset).
        out_dir: where checkpoints, metrics and the selected policy go (``None``: nothing is
            written and ``resume`` is unavailable).
        resume: continue from ``out_dir/checkpoint.pt`` (the configuration and the data must
            be the same; ``progress``, ``num_threads``, ``device`` and ``checkpoint_every`` may
            differ).
        progress: override ``config.train.progress`` (tqdm bar).
        callback: ``callback(step, metrics)`` after each step (``step`` counts completed steps);
            returning ``True`` stops training early (a checkpoint is written first).
        inhand: the in-hand pose estimator for ``inhand_input="ihp"`` (run over the
            demonstrations for the training inputs, and attached to the returned policy).
        identity: what the demonstrations are (:func:`identity_from_dataset`); saved with the
            policy so that :meth:`DiffusionPolicy.check_env` can refuse other envs.
            ``num_demos`` is filled in.

    Returns:
        The policy with the EMA weights chosen by ``config.train.select``, in eval mode, on
        ``config.train.device``. ``policy.train_history`` holds the validation records
        (``val_loss``, ``action_mm``, ``action_deg``, ...) and ``policy.selected_step`` the
        step of the deployed weights.

    Raises:
        ValueError: on bad episodes, a missing estimator, or when resuming against another
            config or dataset.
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
    mode = config.policy.inhand_input
    if mode == "ihp" and inhand is None:
        raise ValueError("inhand_input='ihp' needs the in-hand pose estimator: pass inhand=...")
    if mode != "ihp" and inhand is not None:
        raise ValueError(f"inhand= is only for inhand_input='ihp' (this config: {mode!r})")
    ident = identity if isinstance(identity, PolicyIdentity) else PolicyIdentity.from_dict(identity)
    if ident.num_demos is None:
        ident = dataclasses.replace(ident, num_demos=len(episodes))
    check_device(config.train.device)  # before any work: one clear error for a bad device
    old_threads = torch.get_num_threads()
    if config.train.num_threads is not None:
        torch.set_num_threads(config.train.num_threads)
    try:
        episodes = with_inhand_inputs(episodes, mode, inhand)
        if config.policy.action_frame == "object":
            episodes = to_object_frame(episodes)
        return _train(episodes, config, out_dir, resume, progress, callback, inhand, ident)
    finally:
        torch.set_num_threads(old_threads)


def _train(
    episodes: Sequence[dict[str, np.ndarray]],
    config: DiffusionConfig,
    out_dir: str | os.PathLike | None,
    resume: bool,
    progress: bool | None,
    callback: Callback | None,
    inhand: Any,
    identity: PolicyIdentity,
) -> DiffusionPolicy:
    tc, dc, pc = config.train, config.data, config.policy
    show = tc.progress if progress is None else progress
    device = torch.device(tc.device)
    has_inhand = pc.inhand_dim > 0

    train_ids, val_ids = split_episodes(len(episodes), dc.val_ratio, tc.seed)
    train_eps = [episodes[i] for i in train_ids]
    normalizer = PolicyNormalizer.fit(
        train_eps, inhand=has_inhand, normalize_rotations=dc.normalize_rotations
    )
    shape = {"n_obs_steps": pc.n_obs_steps, "inhand": has_inhand}
    train_ds = ChunkDataset(train_eps, normalizer, pc.horizon, dc, tc.seed, **shape)
    if val_ids:
        val_eps, val_augment = [episodes[i] for i in val_ids], True
    else:  # a single demonstration or val_ratio=0: clean training pairs stand in
        val_eps, val_augment = train_eps, False
    val_ds = ChunkDataset(
        val_eps, normalizer, pc.horizon, dc, tc.seed + 1, augment=val_augment, **shape
    )
    # Selection needs held-out episodes; without them the final EMA is deployed.
    select = tc.select if val_ids else "final"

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
    if resume:
        if not os.path.isfile(ckpt_path):
            raise FileNotFoundError(f"no checkpoint to resume at {ckpt_path!r}")
        ckpt = torch.load(ckpt_path, map_location=device, weights_only=True)
        if comparable_config(ckpt["config"]) != comparable_config(config.to_dict()):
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
            running=float(ckpt.get("running", 0.0)),
            n_running=int(ckpt.get("n_running", 0)),
        )
    if out_dir is not None:  # after the resume checks: a refused resume writes nothing
        os.makedirs(out_dir, exist_ok=True)
        with open(os.path.join(out_dir, TRAIN_CONFIG_FILE), "w") as f:
            json.dump(config.to_dict(), f, indent=1)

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
                "running": state.running,
                "n_running": state.n_running,
                "config": config.to_dict(),
                "normalizer": normalizer.to_dict(),
            },
            tmp,
        )
        os.replace(tmp, ckpt_path)
        with open(os.path.join(out_dir, METRICS_FILE), "w") as f:
            json.dump(
                {
                    "select": select,
                    "best_val": state.best_val,
                    "best_step": state.best_step,
                    "history": state.history,
                },
                f,
                indent=1,
            )

    bar = tqdm(total=tc.num_steps, initial=state.step, disable=not show, desc="diffusion")
    t0 = time.perf_counter()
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
        state.running += loss_value
        state.n_running += 1
        metrics = {"train_loss": loss_value, "lr": lr_schedule.get_last_lr()[0]}
        if state.step % tc.val_every == 0 or state.step == tc.num_steps:
            ema.copy_to(ema_policy.parameters())
            ema_policy.eval()
            val = evaluate_loss(ema_policy, val_ds, tc.batch_size, tc.seed + _VAL_SEED_OFFSET)
            record = {
                "step": state.step,
                "train_loss": state.running / state.n_running,
                "val_loss": val,
                "lr": metrics["lr"],
            }
            if select == "action_error":
                record.update(
                    evaluate_action_error(ema_policy, val_ds, tc.seed + _ACTION_SEED_OFFSET)
                )
            record["elapsed_s"] = time.perf_counter() - t0
            state.history.append(record)
            state.running, state.n_running = 0.0, 0
            metrics["val_loss"] = val
            score = {"val_loss": val, "final": -float(state.step)}.get(
                select, record.get("action_score", math.inf)
            )
            if score < state.best_val:
                state.best_val, state.best_step = score, state.step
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

    final = DiffusionPolicy(
        pc, normalizer, inhand=inhand if pc.inhand_input == "ihp" else None, identity=identity
    )
    if state.best_state is not None:
        final.load_state_dict(state.best_state)
        final.selected_step = state.best_step
    else:  # stopped before the first validation: deploy the current EMA weights
        ema.copy_to(ema_policy.parameters())
        final.load_state_dict(ema_policy.state_dict())
        final.selected_step = state.step
    final = final.to(device).eval()
    final.train_history = list(state.history)
    if out_dir is not None and not stopped:
        final.save(os.path.join(out_dir, POLICY_DIR))
    return final
