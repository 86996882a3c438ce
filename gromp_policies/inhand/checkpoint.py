"""The checkpoint folder of an in-hand pose estimator: its files, how they are written and read.

:meth:`~gromp_policies.inhand.estimator.InHandPoseEstimator.save` builds the folder under a
temporary name and swaps it in whole, with :func:`write_checkpoint` filling it;
:meth:`~gromp_policies.inhand.estimator.InHandPoseEstimator.load` checks and reads it through
:func:`read_checkpoint`. One folder holds::

    config.json       {"format": "gromp-ihp", "format_version": 2, "config": {...},
                       "T_nominal": 4x4, "input_hw": [h, w], "filter": {...},
                       "measurement_std": [3] | null}
    normalizer.json   {"mean": [3], "std": [3]}  (targets in metres / radians)
    weights.pt        torch state_dict of the network (IHPNet or IHPConvNet)
    reference.npy     float32 (6, h, w) undeformed reference (input_mode="diff" only)

Version-1 checkpoints (the paper's VAE without filter) load with the filter disabled.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from numpy.typing import ArrayLike

from gromp_policies.inhand.config import (
    IHP_FORMAT_VERSION,
    READABLE_FORMAT_VERSIONS,
    IHPConfig,
)
from gromp_policies.inhand.dataset import TargetNormalizer
from gromp_policies.inhand.filter import FilterParams
from gromp_policies.inhand.model import build_net

if TYPE_CHECKING:
    from gromp_policies.inhand.estimator import InHandPoseEstimator

#: Identifier written into ``config.json``.
CHECKPOINT_FORMAT = "gromp-ihp"
CONFIG_FILE = "config.json"
NORMALIZER_FILE = "normalizer.json"
WEIGHTS_FILE = "weights.pt"
REFERENCE_FILE = "reference.npy"
#: Training history that ``gromp-train-ihp`` writes beside the checkpoint files.
HISTORY_FILE = "history.json"
#: Every name a checkpoint folder holds; only such a folder (or an empty one) is replaced.
CHECKPOINT_FILES = (CONFIG_FILE, NORMALIZER_FILE, WEIGHTS_FILE, REFERENCE_FILE, HISTORY_FILE)
#: How a checkpoint is called in messages.
CHECKPOINT_WHAT = "in-hand estimator checkpoint"


def check_save_target(path: str | os.PathLike) -> None:
    """Refuse a save destination that is neither new, empty, nor an earlier estimator checkpoint.

    Commands call it before training so that a mistyped ``--out`` fails at once.

    Raises:
        FileExistsError: ``path`` is a file or a folder holding anything else (named).
    """
    from gromp_envs.atomic_files import check_replaceable_dir

    check_replaceable_dir(path, CHECKPOINT_FORMAT, CHECKPOINT_FILES, CHECKPOINT_WHAT)


def write_checkpoint(estimator: InHandPoseEstimator, out: Path) -> None:
    """Write the checkpoint files of ``estimator`` into the directory ``out``, which exists.

    Nothing is swapped in here: :meth:`InHandPoseEstimator.save
    <gromp_policies.inhand.estimator.InHandPoseEstimator.save>` writes into a temporary folder
    and renames it.
    """
    meta = {
        "format": CHECKPOINT_FORMAT,
        "format_version": IHP_FORMAT_VERSION,
        "config": estimator.config.to_dict(),
        "input_hw": list(estimator.config.input_hw),
        "T_nominal": estimator.T_nominal.tolist(),
        "filter": estimator.filter_params.to_dict(),
        "measurement_std": estimator.measurement_std.tolist(),
        "metadata": estimator.metadata,
    }
    write_json(out / CONFIG_FILE, meta)
    write_json(out / NORMALIZER_FILE, estimator.normalizer.to_dict())
    state = {k: v.detach().cpu() for k, v in estimator.net.state_dict().items()}
    torch.save(state, out / WEIGHTS_FILE)
    ref_path = out / REFERENCE_FILE
    if estimator.reference is not None:
        np.save(ref_path, estimator.reference)
    elif ref_path.exists():
        ref_path.unlink()


def read_checkpoint(
    cls: type[InHandPoseEstimator],
    path: str | os.PathLike,
    T_nominal: ArrayLike | None = None,
    device: str | torch.device = "cpu",
    filter_params: FilterParams | None = None,
) -> InHandPoseEstimator:
    """The estimator of class ``cls`` stored in the checkpoint folder ``path``.

    The work of :meth:`InHandPoseEstimator.load
    <gromp_policies.inhand.estimator.InHandPoseEstimator.load>`, whose docstring gives the
    arguments and the errors raised.
    """
    root = Path(path)
    if not (root / CONFIG_FILE).is_file():
        raise FileNotFoundError(f"no IHP checkpoint at {root} (missing {CONFIG_FILE})")
    meta = json.loads((root / CONFIG_FILE).read_text(encoding="utf-8"))
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(
            f"{root} is not an IHP checkpoint (format {meta.get('format')!r}, "
            f"expected {CHECKPOINT_FORMAT!r})"
        )
    version = meta.get("format_version")
    if version not in READABLE_FORMAT_VERSIONS:
        raise ValueError(
            f"IHP checkpoint {root} has format_version {version!r}; this version of "
            f"gromp_policies reads format_version {list(READABLE_FORMAT_VERSIONS)}. "
            "Retrain or convert it."
        )
    if version == 1:  # written before the defaults became the cnn recipe
        names = {f.name for f in dataclasses.fields(IHPConfig)}
        unknown = sorted(set(meta["config"]) - names)
        if unknown:
            raise ValueError(f"unknown IHPConfig fields: {unknown}")
        config = IHPConfig.paper(**meta["config"])
    else:
        config = IHPConfig.from_dict(meta["config"])
    if list(config.input_hw) != list(meta.get("input_hw", config.input_hw)):
        raise ValueError(
            f"IHP checkpoint {root}: stored input_hw {meta['input_hw']} does not match "
            f"its config ({list(config.input_hw)})"
        )
    normalizer = TargetNormalizer.from_dict(
        json.loads((root / NORMALIZER_FILE).read_text(encoding="utf-8"))
    )
    net = build_net(config)
    state = torch.load(root / WEIGHTS_FILE, map_location="cpu", weights_only=True)
    expected = net.state_dict()
    if set(state) != set(expected):
        raise ValueError(
            f"IHP checkpoint {root}: weight names do not match the architecture "
            f"(missing {sorted(set(expected) - set(state))}, "
            f"unexpected {sorted(set(state) - set(expected))})"
        )
    bad = [
        f"{k}: saved {tuple(state[k].shape)} vs model {tuple(v.shape)}"
        for k, v in expected.items()
        if tuple(state[k].shape) != tuple(v.shape)
    ]
    if bad:
        raise ValueError(
            f"IHP checkpoint {root}: weight shapes do not match its config: " + "; ".join(bad)
        )
    net.load_state_dict(state)
    reference = None
    if config.input_mode == "diff":
        ref_path = root / REFERENCE_FILE
        if not ref_path.is_file():
            raise FileNotFoundError(f"IHP checkpoint {root}: missing {REFERENCE_FILE}")
        reference = np.load(ref_path)
    if T_nominal is None:
        T_nominal = np.asarray(meta["T_nominal"], dtype=np.float64)
    if filter_params is None and meta.get("filter") is not None:
        filter_params = FilterParams.from_dict(meta["filter"])
    return cls(
        net,
        normalizer,
        reference,
        T_nominal,
        device,
        filter_params=filter_params,
        measurement_std=meta.get("measurement_std"),
        metadata=meta.get("metadata") if isinstance(meta.get("metadata"), dict) else None,
    )


def write_json(path: Path, obj: Any) -> None:
    path.write_text(json.dumps(obj, indent=2, sort_keys=True) + "\n", encoding="utf-8")
