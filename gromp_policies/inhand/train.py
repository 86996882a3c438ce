"""Training loop and CLI of the tactile in-hand pose estimator (IHP).

The network is trained on the paper's joint loss (reconstruction + KL + pose regression) on an
80:20 seeded split; the weights with the lowest validation pose error (deterministic, from the
latent mean) are kept.

CLI::

    python -m gromp_policies.inhand.train --dataset PATH --out DIR [--epochs N] [--seed S]

``PATH`` is an in-hand dataset (see :func:`gromp_policies.inhand.dataset.load_inhand_dataset`);
``--synthetic N`` trains on ``N`` synthetic samples instead (for a smoke test).
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray
from tqdm.auto import tqdm

from gromp_policies.inhand.config import IHPConfig
from gromp_policies.inhand.dataset import (
    InHandDataset,
    TargetNormalizer,
    load_inhand_dataset,
    preprocess_tactile,
    reference_from_images,
)
from gromp_policies.inhand.estimator import InHandPoseEstimator, mean_nominal
from gromp_policies.inhand.model import IHPNet, ihp_loss

#: File with the per-epoch training history, written next to the checkpoint.
HISTORY_FILE = "history.json"
#: Batch size used for (no-grad) evaluation passes.
EVAL_BATCH = 512


@dataclass
class TrainResult:
    """Outcome of :func:`train_ihp`.

    Attributes:
        estimator: the estimator with the best-validation weights.
        history: one dict per epoch (train/val loss terms, val MAE in mm / deg, lr).
        best_epoch: index of the kept epoch.
        metrics: held-out errors of the kept weights (see :func:`pose_errors`).
    """

    estimator: InHandPoseEstimator
    history: list[dict[str, float]] = field(default_factory=list)
    best_epoch: int = -1
    metrics: dict[str, float] = field(default_factory=dict)


def pose_errors(pred: ArrayLike, target: ArrayLike) -> dict[str, float]:
    """Mean absolute errors of ``(N, 3)`` ``(y, z, theta)`` predictions.

    Returns:
        ``mae_y_mm``, ``mae_z_mm``, ``mae_theta_deg`` and ``mae_trans_mm`` (mean Euclidean
        in-plane position error).
    """
    pred = np.asarray(pred, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if pred.shape != target.shape or pred.ndim != 2 or pred.shape[1] != 3:
        raise ValueError(f"pred and target must both be (N, 3), got {pred.shape}, {target.shape}")
    err = pred - target
    err[:, 2] = (err[:, 2] + math.pi) % (2 * math.pi) - math.pi
    return {
        "mae_y_mm": float(np.abs(err[:, 0]).mean() * 1e3),
        "mae_z_mm": float(np.abs(err[:, 1]).mean() * 1e3),
        "mae_theta_deg": float(np.rad2deg(np.abs(err[:, 2]).mean())),
        "mae_trans_mm": float(np.linalg.norm(err[:, :2], axis=1).mean() * 1e3),
    }


def evaluate(estimator: InHandPoseEstimator, dataset: InHandDataset) -> dict[str, float]:
    """Held-out errors of ``estimator`` on ``dataset`` (batched deterministic inference)."""
    preds = [
        estimator.predict(dataset.images[i : i + EVAL_BATCH])
        for i in range(0, len(dataset), EVAL_BATCH)
    ]
    return pose_errors(np.concatenate(preds), dataset.se2)


def _batched_eval(
    net: IHPNet, x: torch.Tensor, y: torch.Tensor, config: IHPConfig
) -> tuple[dict[str, float], NDArray]:
    """Deterministic loss terms (latent mean) and normalised predictions over a tensor set."""
    totals: dict[str, float] = {}
    preds = []
    net.eval()
    with torch.no_grad():
        for i in range(0, len(x), EVAL_BATCH):
            xb, yb = x[i : i + EVAL_BATCH], y[i : i + EVAL_BATCH]
            out = net(xb, sample=False)
            terms = ihp_loss(out, xb, yb, config)
            for k, v in terms.items():
                totals[k] = totals.get(k, 0.0) + float(v) * len(xb)
            preds.append(out["pose"].cpu().numpy())
    return {k: v / len(x) for k, v in totals.items()}, np.concatenate(preds)


def train_ihp(
    dataset: InHandDataset,
    config: IHPConfig | None = None,
    out_dir: str | os.PathLike | None = None,
    T_nominal: ArrayLike | Literal["auto"] | None = "auto",
    progress: bool = True,
    device: str | torch.device = "cpu",
) -> TrainResult:
    """Train an IHP on ``dataset`` and return the best-validation estimator.

    Args:
        dataset: image pairs and ground-truth ``(y, z, theta)``.
        config: architecture and hyper-parameters (default :class:`IHPConfig()`); its
            ``image_shape`` is set from the dataset.
        out_dir: if given, the estimator is saved there (plus ``history.json``).
        T_nominal: nominal out-of-plane in-hand transform stored with the estimator (see
            :mod:`gromp_policies.inhand.estimator`). ``"auto"``: the geodesic mean of the
            dataset's ground-truth ``T_to`` (:func:`~gromp_policies.inhand.estimator.mean_nominal`)
            when it has them and holds a single task, else identity. ``None``: identity.
        progress: show a tqdm bar over epochs.
        device: torch device for training (``"cpu"``, ``"cuda"``); the returned estimator
            runs on the CPU (use :meth:`InHandPoseEstimator.load` with ``device`` to move it).

    Returns:
        :class:`TrainResult`.
    """
    if not isinstance(dataset, InHandDataset):
        raise TypeError(f"dataset must be an InHandDataset, got {type(dataset).__name__}")
    config = (config or IHPConfig()).replace(image_shape=dataset.image_shape)
    if isinstance(T_nominal, str):
        if T_nominal != "auto":
            raise ValueError(
                f"T_nominal must be a 4x4 transform, None or 'auto', got {T_nominal!r}"
            )
        T_nominal = auto_nominal(dataset)
    prev_threads = torch.get_num_threads()
    torch.set_num_threads(config.num_threads)
    try:
        return _train(dataset, config, out_dir, T_nominal, progress, torch.device(device))
    finally:
        torch.set_num_threads(prev_threads)


def auto_nominal(dataset: InHandDataset) -> NDArray[np.float64] | None:
    """``mean_nominal(dataset.T_to)`` for a single-object dataset with ``T_to``, else ``None``."""
    if dataset.T_to is None:
        return None
    if dataset.tasks is not None and len(np.unique(dataset.tasks)) > 1:
        return None  # one nominal per object; set it per task at load time
    return mean_nominal(dataset.T_to)


def _train(
    dataset: InHandDataset,
    config: IHPConfig,
    out_dir: str | os.PathLike | None,
    T_nominal: ArrayLike | None,
    progress: bool,
    device: torch.device,
) -> TrainResult:
    train_set, val_set = dataset.split(config.val_fraction, config.seed)
    reference = None
    if config.input_mode == "diff":
        ref_images = dataset.reference if dataset.reference is not None else train_set.images
        reference = reference_from_images(ref_images, config.downsample)
    normalizer = TargetNormalizer.fit(train_set.se2)

    def tensors(ds: InHandDataset) -> tuple[torch.Tensor, torch.Tensor]:
        x = preprocess_tactile(ds.images, config.downsample, reference)
        y = normalizer.normalize(ds.se2).astype(np.float32)
        return torch.from_numpy(x).to(device), torch.from_numpy(y).to(device)

    x_tr, y_tr = tensors(train_set)
    x_va, y_va = tensors(val_set)

    with torch.random.fork_rng(devices=[]):  # seeded init without touching the global RNG
        torch.manual_seed(config.seed)
        net = IHPNet(config).to(device)
    gen = torch.Generator().manual_seed(config.seed)  # minibatch order (CPU)
    noise_gen = torch.Generator(device=device).manual_seed(config.seed)  # VAE / input noise
    opt = torch.optim.AdamW(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    steps_per_epoch = math.ceil(len(x_tr) / config.batch_size)
    sched = None
    if config.lr_schedule == "cosine":
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(
            opt, T_max=config.epochs * steps_per_epoch, eta_min=0.01 * config.lr
        )

    history: list[dict[str, float]] = []
    best_val, best_epoch, best_state = math.inf, -1, copy.deepcopy(net.state_dict())
    bar = tqdm(range(config.epochs), desc="IHP", disable=not progress, unit="epoch")
    for epoch in bar:
        net.train()
        perm = torch.randperm(len(x_tr), generator=gen)
        sums = {"loss": 0.0, "rec": 0.0, "kl": 0.0, "pose": 0.0}
        for i in range(0, len(perm), config.batch_size):
            idx = perm[i : i + config.batch_size].to(device)
            xb, yb = x_tr[idx], y_tr[idx]
            x_in = xb
            if config.augment_noise > 0:
                noise = torch.randn(xb.shape, generator=noise_gen, device=device)
                noise *= config.augment_noise
                x_in = xb + noise
            out = net(x_in, sample=True, generator=noise_gen)
            terms = ihp_loss(out, xb, yb, config)
            opt.zero_grad(set_to_none=True)
            terms["loss"].backward()
            opt.step()
            if sched is not None:
                sched.step()
            for k in sums:
                sums[k] += terms[k].item() * len(idx)
        val_terms, val_pred = _batched_eval(net, x_va, y_va, config)
        errs = pose_errors(normalizer.denormalize(val_pred), val_set.se2)
        row = {"epoch": epoch, "lr": opt.param_groups[0]["lr"]}
        row.update({f"train_{k}": v / len(x_tr) for k, v in sums.items()})
        row.update({f"val_{k}": v for k, v in val_terms.items()})
        row.update({f"val_{k}": v for k, v in errs.items()})
        history.append(row)
        if val_terms["pose"] < best_val:
            best_val, best_epoch = val_terms["pose"], epoch
            best_state = copy.deepcopy(net.state_dict())
        bar.set_postfix(
            loss=f"{row['train_loss']:.4f}",
            y_mm=f"{errs['mae_y_mm']:.2f}",
            z_mm=f"{errs['mae_z_mm']:.2f}",
            th_deg=f"{errs['mae_theta_deg']:.2f}",
        )
    net.load_state_dict(best_state)
    estimator = InHandPoseEstimator(net.cpu(), normalizer, reference, T_nominal)
    metrics = evaluate(estimator, val_set)
    result = TrainResult(estimator, history, best_epoch, metrics)
    if out_dir is not None:
        out = estimator.save(out_dir)
        (out / HISTORY_FILE).write_text(
            json.dumps(
                {"history": history, "best_epoch": best_epoch, "val_metrics": metrics}, indent=2
            )
            + "\n",
            encoding="utf-8",
        )
    return result


def _parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="python -m gromp_policies.inhand.train",
        description="Train the tactile in-hand pose estimator (IHP) on gel images.",
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--dataset",
        help="in-hand dataset: .npz file, directory of them, or a task name (peg, nut, ...)",
    )
    src.add_argument("--synthetic", type=int, metavar="N", help="train on N synthetic samples")
    p.add_argument("--out", type=Path, required=True, help="checkpoint directory to write")
    p.add_argument("--data-dir", default=None, help="datasets root for a task name")
    p.add_argument("--epochs", type=int, default=IHPConfig.epochs)
    p.add_argument("--seed", type=int, default=IHPConfig.seed)
    p.add_argument("--task", action="append", help="train only on these task names")
    p.add_argument("--downsample", type=int, default=IHPConfig.downsample)
    p.add_argument("--input-mode", choices=("raw", "diff"), default=IHPConfig.input_mode)
    p.add_argument("--batch-size", type=int, default=IHPConfig.batch_size)
    p.add_argument("--lr", type=float, default=IHPConfig.lr)
    p.add_argument("--w-rec", type=float, default=IHPConfig.w_rec)
    p.add_argument("--w-kl", type=float, default=IHPConfig.w_kl)
    p.add_argument("--w-pose", type=float, default=IHPConfig.w_pose)
    p.add_argument("--threads", type=int, default=IHPConfig.num_threads)
    p.add_argument("--device", default="cpu", help="torch device for training, e.g. cuda")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """CLI entry point; returns the held-out metrics (also printed)."""
    args = _parse_args(argv)
    if args.dataset is not None:
        dataset = load_inhand_dataset(args.dataset, data_dir=args.data_dir)
    else:
        from gromp_policies.inhand.synthetic import make_synthetic_dataset

        dataset = make_synthetic_dataset(args.synthetic, seed=args.seed)
    if args.task:
        dataset = dataset.select_tasks(args.task)
    config = IHPConfig(
        image_shape=dataset.image_shape,
        downsample=args.downsample,
        input_mode=args.input_mode,
        epochs=args.epochs,
        seed=args.seed,
        batch_size=args.batch_size,
        lr=args.lr,
        w_rec=args.w_rec,
        w_kl=args.w_kl,
        w_pose=args.w_pose,
        num_threads=args.threads,
    )
    result = train_ihp(
        dataset, config, out_dir=args.out, progress=not args.no_progress, device=args.device
    )
    m = result.metrics
    print(
        f"IHP trained on {len(dataset)} samples; best epoch {result.best_epoch}; held-out MAE "
        f"y {m['mae_y_mm']:.3f} mm, z {m['mae_z_mm']:.3f} mm, theta {m['mae_theta_deg']:.3f} deg"
        f"; saved to {args.out}"
    )
    return m


def cli(argv: Sequence[str] | None = None) -> int:
    """Console entry point (``gromp-train-ihp``): :func:`main`, exit status 0."""
    main(argv)
    return 0


if __name__ == "__main__":
    main()
