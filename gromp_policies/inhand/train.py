"""Training loop and CLI of the tactile in-hand pose estimator (IHP).

The network (the paper's VAE on its joint loss, reconstruction + KL + pose regression, or the
``"cnn"`` regressor on the Gaussian negative log-likelihood) is trained on a seeded split by
groups (handling sessions, rollouts); the weights with the lowest validation mean absolute pose
error (normalised units) are kept. That validation split *selects* the weights, so its error is
not a test figure: test on frames of seeds never used in training
(``python -m benchmarks.inhand_eval --on rollouts``).

After training, the single-frame uncertainty is calibrated on the validation split (a constant
per coordinate for the VAE, a scale on the predicted std for the CNN) and, when the data hold
frame sequences, the temporal filter (:mod:`gromp_policies.inhand.filter`) is fitted on the
validation sequences (:func:`calibrate_filter`).

The error measures live in :mod:`gromp_policies.inhand.metrics` and the filter's grid search in
:mod:`gromp_policies.inhand.calibration`; this module is the training loop and the command
line, and re-exports their names (and :func:`~gromp_policies.inhand.nominal.auto_nominal`).

CLI::

    python -m gromp_policies.inhand.train --dataset PATH --out DIR [--model cnn] [--epochs N]

``PATH`` is an in-hand dataset (see :func:`gromp_policies.inhand.dataset.load_inhand_dataset`),
or several (``--dataset`` repeated, concatenated); ``--synthetic N`` trains on ``N`` synthetic
samples instead (for a smoke test).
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

from gromp_policies.devices import check_device
from gromp_policies.inhand.calibration import MOTION_GAIN_GRID as MOTION_GAIN_GRID
from gromp_policies.inhand.calibration import OBJECTIVE_UNITS as OBJECTIVE_UNITS
from gromp_policies.inhand.calibration import PROCESS_STD_GRID as PROCESS_STD_GRID
from gromp_policies.inhand.calibration import SLIP_PROB_GRID as SLIP_PROB_GRID
from gromp_policies.inhand.calibration import SLIP_SHEAR_GAIN_GRID as SLIP_SHEAR_GAIN_GRID
from gromp_policies.inhand.calibration import SLIP_STD_SCALE_GRID as SLIP_STD_SCALE_GRID
from gromp_policies.inhand.calibration import SLIP_STD_UNIT as SLIP_STD_UNIT
from gromp_policies.inhand.calibration import calibrate_filter
from gromp_policies.inhand.checkpoint import CONFIG_FILE, HISTORY_FILE, check_save_target
from gromp_policies.inhand.config import INPUT_MODES, MODEL_KINDS, IHPConfig
from gromp_policies.inhand.dataset import (
    InHandDataset,
    TargetNormalizer,
    concatenate,
    load_inhand_dataset,
    preprocess_inputs,
    reference_from_images,
)
from gromp_policies.inhand.estimator import InHandPoseEstimator
from gromp_policies.inhand.filter import FilterParams, wrap_angle
from gromp_policies.inhand.metrics import evaluate, pose_errors, sequence_errors, targets_for
from gromp_policies.inhand.metrics import filtered_estimates as filtered_estimates
from gromp_policies.inhand.metrics import reset_prior as reset_prior
from gromp_policies.inhand.metrics import sequence_motion as sequence_motion
from gromp_policies.inhand.metrics import targets as targets
from gromp_policies.inhand.model import IHPConvNet, IHPNet, build_net, cnn_loss, ihp_loss
from gromp_policies.inhand.nominal import auto_nominal

#: The name :func:`~gromp_policies.inhand.metrics.targets_for` had here before it moved.
_targets = targets_for

#: File with the per-epoch training history, written next to the checkpoint.
#: Batch size used for (no-grad) evaluation passes.
EVAL_BATCH = 512


@dataclass
class TrainResult:
    """Outcome of :func:`train_ihp`.

    Attributes:
        estimator: the estimator with the best-validation weights (and calibrated filter).
        history: one dict per epoch (train/val loss terms, val MAE in mm / deg, lr).
        best_epoch: index of the kept epoch.
        metrics: single-frame errors of the kept weights on the validation split (see
            :func:`pose_errors`); this split selected the weights, so it is not a test figure.
        filter_metrics: errors of the filtered estimates on the validation sequences (empty
            when the data hold no sequences).
        test_metrics: single-frame and filtered errors on ``test_dataset`` (empty without one).
    """

    estimator: InHandPoseEstimator
    history: list[dict[str, float]] = field(default_factory=list)
    best_epoch: int = -1
    metrics: dict[str, float] = field(default_factory=dict)
    filter_metrics: dict[str, float] = field(default_factory=dict)
    test_metrics: dict[str, float] = field(default_factory=dict)


def _batched_eval(
    net: IHPNet | IHPConvNet, x: torch.Tensor, y: torch.Tensor, config: IHPConfig
) -> tuple[dict[str, float], NDArray]:
    """Deterministic loss terms and normalised predictions over a tensor set."""
    totals: dict[str, float] = {}
    preds = []
    net.eval()
    with torch.no_grad():
        for i in range(0, len(x), EVAL_BATCH):
            xb, yb = x[i : i + EVAL_BATCH], y[i : i + EVAL_BATCH]
            if isinstance(net, IHPNet):
                out = net(xb, sample=False)
                terms = ihp_loss(out, xb, yb, config)
            else:
                out = net(xb)
                terms = cnn_loss(out, yb, config)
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
    *,
    filter: FilterParams | Literal["auto"] | None = "auto",
    test_dataset: InHandDataset | None = None,
) -> TrainResult:
    """Train an IHP on ``dataset`` and return the best-validation estimator.

    Args:
        dataset: image pairs and ground-truth ``(y, z, theta)`` (and optionally shear fields,
            sequences and held flags; only held frames are trained on).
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
        filter: temporal filter of the estimator: ``"auto"`` fits it on the validation
            sequences (:func:`calibrate_filter`; disabled when the data hold no sequences),
            a :class:`FilterParams` is used as given, ``None`` disables it.
        test_dataset: optional frames of other seeds, scored after training
            (``TrainResult.test_metrics``).

    Returns:
        :class:`TrainResult`.
    """
    if not isinstance(dataset, InHandDataset):
        raise TypeError(f"dataset must be an InHandDataset, got {type(dataset).__name__}")
    config = (config or IHPConfig()).replace(image_shape=dataset.image_shape)
    if config.use_shear and dataset.shear is None:
        raise ValueError("config.use_shear needs a dataset with shear fields")
    if isinstance(T_nominal, str):
        if T_nominal != "auto":
            raise ValueError(
                f"T_nominal must be a 4x4 transform, None or 'auto', got {T_nominal!r}"
            )
        T_nominal = auto_nominal(dataset)
    if isinstance(filter, str) and filter != "auto":
        raise ValueError(f"filter must be a FilterParams, 'auto' or None, got {filter!r}")
    device = check_device(device)  # before any work: one clear error for a bad device
    prev_threads = torch.get_num_threads()
    torch.set_num_threads(config.num_threads)
    try:
        result = _train(dataset, config, T_nominal, progress, device)
        est = result.estimator
        _, val_set = dataset.split(config.val_fraction, config.seed)
        if filter == "auto":
            if val_set.steps is not None and len(val_set.sequences()) >= 2:
                params, errs = calibrate_filter(est, val_set)
                est.set_filter(params)
                result.filter_metrics = errs
        elif filter is not None:
            est.set_filter(filter)
            if val_set.steps is not None:
                result.filter_metrics = sequence_errors(est, val_set)
        if test_dataset is not None:
            single = evaluate(est, test_dataset)
            result.test_metrics = {f"single_{k}": v for k, v in single.items()}
            if est.filter_params.enabled:
                filt = sequence_errors(est, test_dataset)
                result.test_metrics.update({f"filtered_{k}": v for k, v in filt.items()})
    finally:
        torch.set_num_threads(prev_threads)
    if out_dir is not None:
        out = result.estimator.save(out_dir)
        (out / HISTORY_FILE).write_text(
            json.dumps(
                {
                    "history": result.history,
                    "best_epoch": result.best_epoch,
                    "val_metrics": result.metrics,
                    "val_filter_metrics": result.filter_metrics,
                    "test_metrics": result.test_metrics,
                    "train_frames": int(len(dataset.held_frames())),
                },
                indent=2,
            )
            + "\n",
            encoding="utf-8",
        )
    return result


def _augment(
    xb: torch.Tensor,
    config: IHPConfig,
    reference: torch.Tensor | None,
    gen: torch.Generator,
) -> torch.Tensor:
    """Training-time input augmentation (brightness gain per finger, pixel and shear noise)."""
    x = xb
    device = xb.device
    if config.augment_gain > 0:
        g = 1.0 + config.augment_gain * torch.randn(
            (xb.shape[0], 2, 1, 1, 1), generator=gen, device=device
        )
        img = xb[:, :6]
        if reference is not None:
            img = img + reference
        img = (img.view(xb.shape[0], 2, 3, *xb.shape[2:]) * g).view_as(xb[:, :6])
        if reference is not None:
            img = img - reference
        x = torch.cat([img, xb[:, 6:]], dim=1)
    if config.augment_noise > 0:
        noise = torch.randn(x[:, :6].shape, generator=gen, device=device) * config.augment_noise
        x = torch.cat([x[:, :6] + noise, x[:, 6:]], dim=1)
    if config.use_shear and config.augment_shear > 0:
        noise = torch.randn(x[:, 6:].shape, generator=gen, device=device)
        x = torch.cat([x[:, :6], x[:, 6:] + noise * (config.augment_shear / config.shear_scale)], 1)
    return x


def _train(
    dataset: InHandDataset,
    config: IHPConfig,
    T_nominal: ArrayLike | None,
    progress: bool,
    device: torch.device,
) -> TrainResult:
    train_set, val_set = dataset.split(config.val_fraction, config.seed)
    train_set, val_set = train_set.held_frames(), val_set.held_frames()
    if len(train_set) == 0 or len(val_set) == 0:
        raise ValueError("no held frames on one side of the train/validation split")
    reference = None
    if config.input_mode == "diff":
        ref_images = dataset.reference if dataset.reference is not None else train_set.images
        reference = reference_from_images(ref_images, config.downsample, config.despeckle)
    truth_tr = targets_for(train_set, config.out_dims, T_nominal)
    truth_va = targets_for(val_set, config.out_dims, T_nominal)
    normalizer = TargetNormalizer.fit(truth_tr)

    def tensors(ds: InHandDataset, truth: NDArray) -> tuple[torch.Tensor, torch.Tensor]:
        parts = []
        for i in range(0, len(ds), 1024):
            sh = None if ds.shear is None else ds.shear[i : i + 1024]
            parts.append(preprocess_inputs(ds.images[i : i + 1024], sh, config, reference))
        x = np.concatenate(parts)
        y = normalizer.normalize(truth).astype(np.float32)
        return torch.from_numpy(x).to(device), torch.from_numpy(y).to(device)

    x_tr, y_tr = tensors(train_set, truth_tr)
    x_va, y_va = tensors(val_set, truth_va)
    ref_t = None if reference is None else torch.from_numpy(reference).to(device)

    with torch.random.fork_rng(devices=[]):  # seeded init without touching the global RNG
        torch.manual_seed(config.seed)
        net = build_net(config).to(device)
    is_vae = isinstance(net, IHPNet)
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
        sums: dict[str, float] = {}
        for i in range(0, len(perm), config.batch_size):
            idx = perm[i : i + config.batch_size].to(device)
            xb, yb = x_tr[idx], y_tr[idx]
            x_in = _augment(xb, config, ref_t, noise_gen)
            if is_vae:
                out = net(x_in, sample=True, generator=noise_gen)
                terms = ihp_loss(out, xb, yb, config)
            else:
                terms = cnn_loss(net(x_in), yb, config)
            opt.zero_grad(set_to_none=True)
            terms["loss"].backward()
            opt.step()
            if sched is not None:
                sched.step()
            for k, v in terms.items():
                sums[k] = sums.get(k, 0.0) + v.item() * len(idx)
        val_terms, val_pred = _batched_eval(net, x_va, y_va, config)
        errs = pose_errors(normalizer.denormalize(val_pred), truth_va)
        row = {"epoch": epoch, "lr": opt.param_groups[0]["lr"]}
        row.update({f"train_{k}": v / len(x_tr) for k, v in sums.items()})
        row.update({f"val_{k}": v for k, v in val_terms.items()})
        row.update({f"val_{k}": v for k, v in errs.items()})
        history.append(row)
        # Select by the validation mean absolute error (normalised units): the error the
        # benchmarks report, and less swayed by a few hopeless frames than the squared error.
        if val_terms["l1"] < best_val:
            best_val, best_epoch = val_terms["l1"], epoch
            best_state = copy.deepcopy(net.state_dict())
        bar.set_postfix(
            loss=f"{row['train_loss']:.4f}",
            y_mm=f"{errs['mae_y_mm']:.2f}",
            z_mm=f"{errs['mae_z_mm']:.2f}",
            th_deg=f"{errs['mae_theta_deg']:.2f}",
        )
    net.load_state_dict(best_state)
    net = net.cpu().eval()
    one_task = None if dataset.tasks is None else np.unique(dataset.tasks)
    meta = {"task": str(one_task[0])} if one_task is not None and len(one_task) == 1 else None
    estimator = InHandPoseEstimator(net, normalizer, reference, T_nominal, metadata=meta)
    # Calibrate the single-frame uncertainty on the validation split.
    pred, std = estimator.predict_frames(val_set.images, val_set.shear)
    err = pred - truth_va
    err[:, 2:] = wrap_angle(err[:, 2:])
    if is_vae:
        estimator.measurement_std = np.sqrt(np.mean(err**2, axis=0)) + 1e-9
        scale = (1.0,) * config.out_dims
    else:
        scale = tuple(float(v) for v in np.sqrt(np.mean((err / std) ** 2, axis=0)))
    params = FilterParams(enabled=False, dims=config.out_dims, meas_std_scale=scale)
    estimator.set_filter(params)
    metrics = pose_errors(pred, truth_va)
    return TrainResult(estimator, history, best_epoch, metrics)


def _parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="python -m gromp_policies.inhand.train",
        description="Train the tactile in-hand pose estimator (IHP) on gel images.",
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--dataset",
        action="append",
        help="in-hand dataset: .npz file, directory of them, or a task name (peg, nut, ...); "
        "repeat to concatenate several",
    )
    src.add_argument("--synthetic", type=int, metavar="N", help="train on N synthetic samples")
    p.add_argument("--out", type=Path, required=True, help="checkpoint directory to write")
    p.add_argument(
        "--overwrite", action="store_true", help="replace an estimator already trained in OUT"
    )
    p.add_argument("--data-dir", default=None, help="datasets root for a task name")
    p.add_argument("--test-dataset", action="append", help="frames of other seeds to score")
    p.add_argument("--model", choices=MODEL_KINDS, default=IHPConfig.model)
    p.add_argument("--epochs", type=int, default=IHPConfig.epochs)
    p.add_argument("--seed", type=int, default=IHPConfig.seed)
    p.add_argument("--task", action="append", help="train only on these task names")
    p.add_argument("--downsample", type=int, default=IHPConfig.downsample)
    p.add_argument("--input-mode", choices=INPUT_MODES, default=IHPConfig.input_mode)
    p.add_argument("--despeckle", type=int, default=IHPConfig.despeckle)
    p.add_argument("--use-shear", action="store_true", help="feed the shear field too")
    p.add_argument(
        "--pose-loss", choices=("mse", "l1", "smooth_l1", "nll"), default=IHPConfig.pose_loss
    )
    p.add_argument("--batch-size", type=int, default=IHPConfig.batch_size)
    p.add_argument("--lr", type=float, default=IHPConfig.lr)
    p.add_argument("--w-rec", type=float, default=IHPConfig.w_rec)
    p.add_argument("--w-kl", type=float, default=IHPConfig.w_kl)
    p.add_argument("--w-pose", type=float, default=IHPConfig.w_pose)
    p.add_argument("--augment-noise", type=float, default=IHPConfig.augment_noise)
    p.add_argument("--augment-gain", type=float, default=IHPConfig.augment_gain)
    p.add_argument("--augment-shear", type=float, default=IHPConfig.augment_shear)
    p.add_argument("--no-filter", action="store_true", help="do not fit the temporal filter")
    p.add_argument("--threads", type=int, default=IHPConfig.num_threads)
    p.add_argument("--device", default="cpu", help="torch device for training, e.g. cuda")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return p.parse_args(argv)


def _load_many(paths: Sequence[str], data_dir: str | None) -> InHandDataset:
    parts = [load_inhand_dataset(path, data_dir=data_dir) for path in paths]
    return parts[0] if len(parts) == 1 else concatenate(parts)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """CLI entry point; returns the validation metrics (also printed)."""
    from gromp_envs.atomic_files import refuse_finished_output

    args = _parse_args(argv)
    refuse_finished_output(
        args.out, [CONFIG_FILE], overwrite=args.overwrite, what="estimator output folder"
    )
    check_save_target(args.out)
    if args.dataset is not None:
        dataset = _load_many(args.dataset, args.data_dir)
    else:
        from gromp_policies.inhand.synthetic import make_synthetic_dataset

        dataset = make_synthetic_dataset(args.synthetic, seed=args.seed)
    if args.task:
        dataset = dataset.select_tasks(args.task)
    test = None
    if args.test_dataset:
        test = _load_many(args.test_dataset, args.data_dir)
        if args.task:
            test = test.select_tasks(args.task)
    config = IHPConfig(
        model=args.model,
        image_shape=dataset.image_shape,
        downsample=args.downsample,
        input_mode=args.input_mode,
        despeckle=args.despeckle,
        use_shear=args.use_shear,
        pose_loss=args.pose_loss,
        epochs=args.epochs,
        seed=args.seed,
        batch_size=args.batch_size,
        lr=args.lr,
        w_rec=args.w_rec,
        w_kl=args.w_kl,
        w_pose=args.w_pose,
        augment_noise=args.augment_noise,
        augment_gain=args.augment_gain,
        augment_shear=args.augment_shear,
        num_threads=args.threads,
    )
    result = train_ihp(
        dataset,
        config,
        out_dir=args.out,
        progress=not args.no_progress,
        device=args.device,
        filter=None if args.no_filter else "auto",
        test_dataset=test,
    )
    m = result.metrics
    print(
        f"IHP ({config.model}) trained on {len(dataset.held_frames())} frames; best epoch "
        f"{result.best_epoch}; validation (selection split) MAE y {m['mae_y_mm']:.3f} mm, "
        f"z {m['mae_z_mm']:.3f} mm, theta {m['mae_theta_deg']:.3f} deg; saved to {args.out}"
    )
    if result.filter_metrics:
        f = result.filter_metrics
        print(
            f"  filtered on validation sequences: y {f['mae_y_mm']:.3f} mm, "
            f"z {f['mae_z_mm']:.3f} mm, theta {f['mae_theta_deg']:.3f} deg"
        )
    for k, v in result.test_metrics.items():
        print(f"  test {k}: {v:.3f}")
    return m


def cli(argv: Sequence[str] | None = None) -> int:
    """Console entry point (``gromp-train-ihp``): :func:`main`; a user error prints one line
    and exits with status 2."""
    from gromp_envs.cli_errors import run_cli

    return run_cli(lambda a: (main(a), 0)[1], argv, prog="gromp-train-ihp")


if __name__ == "__main__":
    raise SystemExit(cli())
