"""In-hand pose data: the :class:`InHandDataset` container, file loading, preprocessing.

The training input of the IHP is a pair of arrays:

- ``images``: uint8 ``(N, 2, H, W, 3)`` raw gel images (left finger, right finger), as in the
  env's ``obs["tactile_rgb"]``;
- ``se2``: float ``(N, 3)`` ground-truth in-hand pose ``(y, z, theta)`` in metres / radians,
  as in ``info["inhand_se2"]``;

plus optional per-sample task names, shear fields (``obs["shear"]``), and, for frames recorded
as sequences (handling sessions, policy rollouts), the group (episode) and step index of each
frame, its kind (``"session"``, ``"expert"``, ...) and whether the object was held. Everything
here is numpy only; torch is used by the model and the training loop.

Size: the in-hand data container with its preprocessing; every model input is defined here once.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_envs import layout
from gromp_policies.inhand.config import NUM_FINGERS

#: Keys of the ``.npz`` in-hand dataset format (see :func:`load_inhand_dataset`).
NPZ_IMAGES_KEY = "tactile_rgb"
NPZ_SE2_KEY = "inhand_se2"
NPZ_TASK_KEY = "task"
NPZ_REFERENCE_KEY = "reference"
NPZ_GROUP_KEY = "group"
NPZ_T_TO_KEY = "T_to"
NPZ_SHEAR_KEY = "shear"
NPZ_STEP_KEY = "step"
NPZ_KIND_KEY = "kind"
NPZ_VALID_KEY = "held"
#: Shear field shape of one frame (the env's ``obs["shear"]``).
SHEAR_SHAPE = layout.SHEAR_SHAPE

#: Smallest per-dimension target spread used by :class:`TargetNormalizer` (avoids dividing by
#: zero on a dataset where one coordinate never changes).
MIN_TARGET_STD = 1e-6


def check_tactile_images(images: ArrayLike, image_shape: Sequence[int] | None = None) -> NDArray:
    """Validate raw gel images and return them as a uint8 array ``(..., 2, H, W, 3)``.

    Args:
        images: ``(2, H, W, 3)`` or ``(B, 2, H, W, 3)`` uint8 images (left, right finger).
        image_shape: expected per-finger ``(H, W, 3)``; ``None`` accepts any size.

    Raises:
        TypeError: if the images are not uint8.
        ValueError: on a wrong number of dimensions, fingers, channels or image size.
    """
    arr = np.asarray(images)
    if arr.dtype != np.uint8:
        raise TypeError(f"tactile images must be uint8 (raw gel RGB), got dtype {arr.dtype}")
    if arr.ndim not in (4, 5):
        raise ValueError(
            f"tactile images must be (2, H, W, 3) or (B, 2, H, W, 3), got shape {arr.shape}"
        )
    if arr.shape[-4] != NUM_FINGERS or arr.shape[-1] != 3:
        raise ValueError(
            f"tactile images must have 2 fingers and 3 colour channels (..., 2, H, W, 3), "
            f"got shape {arr.shape}"
        )
    if image_shape is not None and tuple(arr.shape[-3:]) != tuple(image_shape):
        raise ValueError(
            f"tactile image size {tuple(arr.shape[-3:])} does not match the estimator's "
            f"image_shape {tuple(image_shape)}"
        )
    return arr


def downsample_images(images: NDArray, factor: int) -> NDArray[np.float32]:
    """Area-average ``(..., H, W, C)`` images by an integer ``factor`` (float32 output).

    OpenCV's ``INTER_AREA`` resize to ``(H // factor, W // factor)`` on float32 copies: exact
    ``factor x factor`` block means when ``factor`` divides ``H`` and ``W`` (about 20 us per
    104 x 144 image, several times faster than a numpy reshape-mean).
    """
    images = np.asarray(images)
    *lead, H, W, C = images.shape
    if factor == 1:
        return images.astype(np.float32)
    h, w = H // factor, W // factor
    flat = images.reshape(-1, H, W, C)
    out = np.empty((flat.shape[0], h, w, C), dtype=np.float32)
    for i, im in enumerate(flat):
        out[i] = cv2.resize(im.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA).reshape(
            h, w, C
        )
    return out.reshape(*lead, h, w, C)


def despeckle_images(images: NDArray, size: int) -> NDArray[np.uint8]:
    """Grey-level dilation (``size x size`` square) of each ``(..., H, W, 3)`` uint8 image.

    The gel's printed markers are dark dots (a few pixels across) on a smooth, lit background;
    the local maximum fills every dot with the light around it, leaving the contact shading
    (the object's imprint) without the marker pattern, which moves with the shear.
    """
    images = np.asarray(images)
    if size <= 1:
        return images
    kernel = np.ones((size, size), np.uint8)
    *lead, H, W, C = images.shape
    flat = images.reshape(-1, H, W, C)
    out = np.empty_like(flat)
    for i, im in enumerate(flat):
        out[i] = cv2.dilate(im, kernel).reshape(H, W, C)
    return out.reshape(*lead, H, W, C)


def preprocess_tactile(
    images: ArrayLike,
    downsample: int,
    reference: NDArray[np.float32] | None = None,
    despeckle: int = 0,
) -> NDArray[np.float32]:
    """Turn raw gel images into the IHP's 6-channel network input.

    Args:
        images: uint8 ``(..., 2, H, W, 3)`` (left, right finger).
        downsample: integer area-averaging factor.
        reference: optional float32 ``(6, h, w)`` undeformed reference in the same units
            (see :func:`reference_from_images`); when given it is subtracted ("diff" input).
        despeckle: side of the marker-removing dilation (:func:`despeckle_images`), applied
            before downsampling; ``0`` skips it.

    Returns:
        float32 ``(..., 6, h, w)`` with channels ``[L_r, L_g, L_b, R_r, R_g, R_b]``, scaled to
        ``[0, 1]`` (or ``[-1, 1]`` as a difference).
    """
    arr = check_tactile_images(images)
    if despeckle > 1:
        arr = despeckle_images(arr, despeckle)
    x = downsample_images(arr, downsample)  # (..., 2, h, w, 3)
    x = np.moveaxis(x, -1, -3)  # (..., 2, 3, h, w)
    x = x.reshape(*x.shape[:-4], 2 * 3, *x.shape[-2:])
    x = np.multiply(x, np.float32(1.0 / 255.0), out=np.empty(x.shape, np.float32))  # C order
    if reference is not None:
        if reference.shape != x.shape[-3:]:
            raise ValueError(
                f"reference frame has shape {reference.shape}, expected {x.shape[-3:]}"
            )
        x -= reference
    return x


def check_shear(shear: ArrayLike) -> NDArray[np.float32]:
    """Validate shear fields ``(..., 4, 13, 18)`` (mm) and return them as float32.

    Raises:
        ValueError: a wrong shape or dtype, or NaN / infinite values (counted in the message).
    """
    arr = np.asarray(shear)
    if arr.shape[-3:] != SHEAR_SHAPE or not np.issubdtype(arr.dtype, np.floating):
        raise ValueError(
            f"shear must be float (..., 4, 13, 18) (the env's obs['shear']), got "
            f"{arr.shape} {arr.dtype}"
        )
    bad = arr.size - int(np.count_nonzero(np.isfinite(arr)))
    if bad:
        raise ValueError(f"shear holds {bad} NaN or infinite value(s) of {arr.size}")
    return arr.astype(np.float32, copy=False)


def shear_channels(shear: ArrayLike, hw: tuple[int, int], scale: float) -> NDArray[np.float32]:
    """Shear fields ``(..., 4, 13, 18)`` resized (bilinear) to ``(..., 4, h, w)``, / ``scale``."""
    s = check_shear(shear)
    h, w = hw
    if (h, w) != SHEAR_SHAPE[1:]:
        lead = s.shape[:-3]
        flat = s.reshape(-1, *SHEAR_SHAPE)
        out = np.empty((flat.shape[0], 4, h, w), np.float32)
        for i, f in enumerate(flat):
            r = cv2.resize(np.moveaxis(f, 0, -1), (w, h), interpolation=cv2.INTER_LINEAR)
            out[i] = np.moveaxis(r, -1, 0)
        s = out.reshape(*lead, 4, h, w)
    return np.multiply(s, np.float32(1.0 / scale), dtype=np.float32)


def preprocess_inputs(
    images: ArrayLike,
    shear: ArrayLike | None,
    config: Any,
    reference: NDArray[np.float32] | None = None,
) -> NDArray[np.float32]:
    """The network input ``(..., C, h, w)`` for an :class:`~gromp_policies.inhand.IHPConfig`.

    The six image channels of :func:`preprocess_tactile` (with ``config.downsample``,
    ``config.despeckle`` and ``reference`` for ``input_mode="diff"``), followed by the four
    :func:`shear_channels` when ``config.use_shear`` (then ``shear`` is required).
    """
    x = preprocess_tactile(images, config.downsample, reference, config.despeckle)
    if not config.use_shear:
        return x
    if shear is None:
        raise ValueError(
            "this estimator reads the shear field too (use_shear=True): pass obs['shear']"
        )
    s = shear_channels(shear, config.input_hw, config.shear_scale)
    if s.shape[:-3] != x.shape[:-3]:
        raise ValueError(f"shear {s.shape[:-3]} and images {x.shape[:-3]} have different batches")
    return np.concatenate([x, s], axis=-3)


def reference_from_images(
    images: ArrayLike, downsample: int, despeckle: int = 0
) -> NDArray[np.float32]:
    """Undeformed reference frame ``(6, h, w)`` for ``input_mode="diff"``.

    Given one ``(2, H, W, 3)`` frame of the unloaded gel, that frame is used. Given a batch
    ``(N, 2, H, W, 3)``, the per-pixel median is used: contact imprints move around between
    samples, so the median is the static gel appearance (and, if some pixel is always in
    contact, a constant offset that the network absorbs).
    """
    arr = check_tactile_images(images)
    x = preprocess_tactile(arr, downsample, despeckle=despeckle)
    if x.ndim == 4:
        x = np.median(x, axis=0)
    return np.ascontiguousarray(x, dtype=np.float32)


@dataclass(frozen=True)
class TargetNormalizer:
    """Per-dimension affine normaliser of ``(y, z, theta[, spin])`` targets:
    ``(x - mean) / std``."""

    mean: NDArray[np.float64]
    std: NDArray[np.float64]

    @classmethod
    def fit(cls, se2: ArrayLike) -> TargetNormalizer:
        """Fit mean and standard deviation over ``(N, 3)`` targets."""
        se2 = np.asarray(se2, dtype=np.float64)
        if se2.ndim != 2 or se2.shape[1] not in (3, 4) or se2.shape[0] < 1:
            raise ValueError(f"targets must be (N, 3) or (N, 4) with N >= 1, got {se2.shape}")
        return cls(se2.mean(axis=0), np.maximum(se2.std(axis=0), MIN_TARGET_STD))

    def normalize(self, se2: ArrayLike) -> NDArray[np.float64]:
        return (np.asarray(se2, dtype=np.float64) - self.mean) / self.std

    def denormalize(self, z: ArrayLike) -> NDArray[np.float64]:
        return np.asarray(z, dtype=np.float64) * self.std + self.mean

    def to_dict(self) -> dict[str, Any]:
        return {"mean": self.mean.tolist(), "std": self.std.tolist()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TargetNormalizer:
        mean = np.asarray(d["mean"], dtype=np.float64)
        std = np.asarray(d["std"], dtype=np.float64)
        if mean.shape not in ((3,), (4,)) or std.shape != mean.shape or np.any(std <= 0):
            raise ValueError(f"invalid target normaliser: mean {mean}, std {std}")
        return cls(mean, std)


class InHandDataset:
    """Gel image pairs with their ground-truth in-hand poses.

    Args:
        images: uint8 ``(N, 2, H, W, 3)`` raw gel images (left, right finger).
        se2: ``(N, 3)`` in-hand poses ``(y, z, theta)`` in metres / radians.
        tasks: optional length-``N`` task names (e.g. ``"peg"``).
        reference: optional uint8 ``(2, H, W, 3)`` frame of the undeformed gel; used by
            ``input_mode="diff"`` training when present (otherwise the per-pixel median).
        groups: optional length-``N`` integer ids of correlated runs of frames (e.g. one handling
            session, one grasp). When given, :meth:`split` keeps each group on one side, so the
            held-out error is measured on unseen grasps rather than on neighbours of training
            frames.
        T_to: optional ``(N, 4, 4)`` full ground-truth in-hand poses (for the nominal
            out-of-plane part, see :func:`gromp_policies.inhand.estimator.mean_nominal`).
        shear: optional float32 ``(N, 4, 13, 18)`` shear fields of the same frames.
        steps: optional ``(N,)`` step index of each frame within its group; frames of a group in
            increasing step order form a sequence (for the temporal filter).
        kinds: optional ``(N,)`` names of how each frame was recorded (``"session"``,
            ``"expert"``, ``"expert-noisy"``, ``"dp"``, ``"gromp-dp"``, ...).
        valid: optional ``(N,)`` bools: the object was held by both pads (labels of other frames
            are kept for sequences but not trained or scored on).

    Raises:
        TypeError / ValueError: on wrong dtypes, shapes or lengths, or non-finite poses.
    """

    def __init__(
        self,
        images: ArrayLike,
        se2: ArrayLike,
        tasks: Sequence[str] | NDArray | None = None,
        reference: ArrayLike | None = None,
        groups: ArrayLike | None = None,
        T_to: ArrayLike | None = None,
        shear: ArrayLike | None = None,
        steps: ArrayLike | None = None,
        kinds: Sequence[str] | NDArray | None = None,
        valid: ArrayLike | None = None,
    ) -> None:
        self.images = check_tactile_images(images)
        if self.images.ndim != 5:
            raise ValueError(f"images must be (N, 2, H, W, 3), got shape {self.images.shape}")
        n = len(self.images)
        self.se2 = np.asarray(se2, dtype=np.float64)
        if self.se2.shape != (n, 3):
            raise ValueError(f"se2 must be (N, 3) with N = {n} images, got {self.se2.shape}")
        if not np.all(np.isfinite(self.se2)):
            raise ValueError("se2 contains NaN or inf")
        self.tasks: NDArray | None = None
        if tasks is not None:
            self.tasks = np.asarray(tasks, dtype=str)
            if self.tasks.shape != (n,):
                raise ValueError(
                    f"tasks must have one name per sample ({n}), got shape {self.tasks.shape}"
                )
        self.reference: NDArray | None = None
        if reference is not None:
            self.reference = check_tactile_images(reference, self.images.shape[-3:])
            if self.reference.ndim != 4:
                raise ValueError(f"reference must be (2, H, W, 3), got {self.reference.shape}")
        self.groups: NDArray | None = None
        if groups is not None:
            self.groups = np.asarray(groups)
            if self.groups.shape != (n,) or not np.issubdtype(self.groups.dtype, np.integer):
                raise ValueError(
                    f"groups must be ({n},) integers, got {self.groups.shape} {self.groups.dtype}"
                )
        self.T_to: NDArray | None = None
        if T_to is not None:
            self.T_to = np.asarray(T_to, dtype=np.float64)
            if self.T_to.shape != (n, 4, 4):
                raise ValueError(f"T_to must be ({n}, 4, 4), got {self.T_to.shape}")
        self.shear: NDArray | None = None
        if shear is not None:
            self.shear = check_shear(shear)
            if self.shear.shape != (n, *SHEAR_SHAPE):
                raise ValueError(f"shear must be ({n}, 4, 13, 18), got {self.shear.shape}")
        self.steps: NDArray | None = None
        if steps is not None:
            self.steps = np.asarray(steps)
            if self.steps.shape != (n,) or not np.issubdtype(self.steps.dtype, np.integer):
                raise ValueError(f"steps must be ({n},) integers, got {self.steps.shape}")
        self.kinds: NDArray | None = None
        if kinds is not None:
            self.kinds = np.asarray(kinds, dtype=str)
            if self.kinds.shape != (n,):
                raise ValueError(
                    f"kinds must have one name per sample ({n}), got {self.kinds.shape}"
                )
        self.valid: NDArray | None = None
        if valid is not None:
            self.valid = np.asarray(valid, dtype=bool)
            if self.valid.shape != (n,):
                raise ValueError(f"valid must be ({n},) bools, got {self.valid.shape}")

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, idx: Any) -> tuple[NDArray, NDArray]:
        return self.images[idx], self.se2[idx]

    @property
    def image_shape(self) -> tuple[int, int, int]:
        """Per-finger image shape ``(H, W, 3)``."""
        return tuple(self.images.shape[-3:])  # type: ignore[return-value]

    def subset(self, idx: ArrayLike) -> InHandDataset:
        """A new dataset holding the samples ``idx`` (integer indices or a boolean mask)."""
        idx = np.asarray(idx)

        def pick(a: NDArray | None) -> NDArray | None:
            return None if a is None else a[idx]

        return InHandDataset(
            self.images[idx],
            self.se2[idx],
            pick(self.tasks),
            self.reference,
            pick(self.groups),
            pick(self.T_to),
            pick(self.shear),
            pick(self.steps),
            pick(self.kinds),
            pick(self.valid),
        )

    def select_kinds(self, names: Sequence[str]) -> InHandDataset:
        """Frames whose kind is in ``names``."""
        if self.kinds is None:
            raise ValueError("this dataset has no frame kinds to select from")
        mask = np.isin(self.kinds, list(names))
        if not mask.any():
            have = sorted({str(k) for k in self.kinds})
            raise ValueError(f"no frames of kinds {list(names)}; available: {have}")
        return self.subset(mask)

    def held_frames(self) -> InHandDataset:
        """Frames with the object held (all of them when ``valid`` is unknown)."""
        return self if self.valid is None else self.subset(self.valid)

    def sequences(self) -> list[NDArray[np.int64]]:
        """Index arrays of the frame sequences: one per group, in step order.

        Without ``groups`` the whole dataset is one sequence (in stored order).
        """
        if self.groups is None:
            return [np.arange(len(self))]
        order = (
            np.arange(len(self)) if self.steps is None else np.argsort(self.steps, kind="stable")
        )
        out = []
        for g in np.unique(self.groups):
            idx = order[self.groups[order] == g]
            out.append(idx.astype(np.int64))
        return out

    def select_tasks(self, names: Sequence[str]) -> InHandDataset:
        """Samples whose task name is in ``names``."""
        if self.tasks is None:
            raise ValueError("this dataset has no task names to select from")
        mask = np.isin(self.tasks, list(names))
        if not mask.any():
            have = sorted({str(t) for t in self.tasks})
            raise ValueError(f"no samples for tasks {list(names)}; available: {have}")
        return self.subset(mask)

    def split(self, val_fraction: float, seed: int) -> tuple[InHandDataset, InHandDataset]:
        """Seeded random ``(train, val)`` split with about ``val_fraction`` held out.

        Without ``groups`` samples are split individually (``round(N * val_fraction)`` held
        out). With ``groups``, whole groups are held out, drawn in random order until at least
        ``val_fraction`` of the samples are held out (at least one group on each side).
        """
        if not 0.0 < val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in (0, 1), got {val_fraction}")
        n = len(self)
        rng = np.random.default_rng(seed)
        if self.groups is not None and len(np.unique(self.groups)) >= 2:
            ids = rng.permutation(np.unique(self.groups))
            counts = np.array([np.count_nonzero(self.groups == g) for g in ids])
            k = int(np.searchsorted(np.cumsum(counts), val_fraction * n)) + 1
            val_mask = np.isin(self.groups, ids[: min(k, len(ids) - 1)])
            return self.subset(~val_mask), self.subset(val_mask)
        n_val = int(round(n * val_fraction))
        if n_val < 1 or n_val >= n:
            raise ValueError(f"cannot split {n} samples with val_fraction={val_fraction}")
        perm = rng.permutation(n)
        return self.subset(np.sort(perm[n_val:])), self.subset(np.sort(perm[:n_val]))

    def save_npz(self, path: str | os.PathLike) -> None:
        """Write the plain ``.npz`` format read by :func:`load_inhand_dataset`."""
        arrays: dict[str, NDArray] = {NPZ_IMAGES_KEY: self.images, NPZ_SE2_KEY: self.se2}
        optional = {
            NPZ_TASK_KEY: self.tasks,
            NPZ_REFERENCE_KEY: self.reference,
            NPZ_GROUP_KEY: self.groups,
            NPZ_T_TO_KEY: self.T_to,
            NPZ_SHEAR_KEY: self.shear,
            NPZ_STEP_KEY: self.steps,
            NPZ_KIND_KEY: self.kinds,
            NPZ_VALID_KEY: self.valid,
        }
        arrays.update({k: v for k, v in optional.items() if v is not None})
        np.savez_compressed(path, **arrays)


def load_inhand_dataset(
    path: str | os.PathLike, data_dir: str | os.PathLike | None = None
) -> InHandDataset:
    """Read an in-hand pose dataset. This is the one place that knows the file formats.

    Accepted ``path``:

    - a file written by ``python -m gromp_envs.data.collect --kind inhand`` (an ``.npz`` with a
      ``meta_json`` entry): read through :func:`gromp_envs.data.load_inhand`, which checks the
      schema and env versions; its handling sessions become the split ``groups`` (per task);
    - a task name (``"peg"``, ``"peg-insertion"`` or the env id): that task's collected
      dataset at its default location under ``data_dir`` (see :mod:`gromp_envs.data`);
    - a plain ``.npz`` with keys ``"tactile_rgb"`` (uint8 ``(N, 2, H, W, 3)``) and
      ``"inhand_se2"`` (``(N, 3)``), optionally ``"task"``, ``"reference"``, ``"group"``,
      ``"T_to"`` (what :meth:`InHandDataset.save_npz` writes);
    - a directory of such files, concatenated in name order.

    Raises:
        FileNotFoundError: if nothing is found at ``path``.
        ValueError: on a file without the expected keys (``gromp_envs.data.DatasetError`` is
            a ``ValueError`` too).
    """
    p = os.fspath(path)
    if os.path.isdir(p):
        files = sorted(f for f in os.listdir(p) if f.endswith(".npz"))
        if not files:
            raise ValueError(f"no .npz files in dataset directory {p}")
        return concatenate([_load_file(os.path.join(p, f), data_dir) for f in files])
    return _load_file(p, data_dir)


def concatenate(parts: Sequence[InHandDataset]) -> InHandDataset:
    """Concatenate datasets; groups are renumbered so that they stay distinct per part."""
    if not parts:
        raise ValueError("nothing to concatenate")

    def cat(name: str) -> NDArray | None:
        arrays = [getattr(q, name) for q in parts]
        return None if any(a is None for a in arrays) else np.concatenate(arrays)

    groups = None
    if all(q.groups is not None for q in parts):
        offset, renumbered = 0, []
        for q in parts:
            _, inv = np.unique(q.groups, return_inverse=True)
            renumbered.append(inv.astype(np.int64) + offset)
            offset += int(inv.max(initial=-1)) + 1
        groups = np.concatenate(renumbered)
    return InHandDataset(
        np.concatenate([q.images for q in parts]),
        np.concatenate([q.se2 for q in parts]),
        cat("tasks"),
        parts[0].reference,
        groups,
        cat("T_to"),
        cat("shear"),
        cat("steps"),
        cat("kinds"),
        cat("valid"),
    )


def _load_file(path: str, data_dir: str | os.PathLike | None) -> InHandDataset:
    from gromp_envs.data.inhand import load_inhand

    if not os.path.exists(path):
        # Maybe a task name: the collector's default location (FileNotFoundError otherwise).
        return _from_collected(*load_inhand(path, data_dir=data_dir))
    from gromp_envs.atomic_files import open_npz

    with open_npz(path, "in-hand dataset") as f:
        if "meta_json" in f.files:
            collected = True
        else:
            collected = False
            missing = [k for k in (NPZ_IMAGES_KEY, NPZ_SE2_KEY) if k not in f.files]
            if missing:
                raise ValueError(
                    f"{path} is not an in-hand dataset: missing keys {missing} "
                    f"(has {sorted(f.files)})"
                )
            keys = (
                NPZ_TASK_KEY,
                NPZ_REFERENCE_KEY,
                NPZ_GROUP_KEY,
                NPZ_T_TO_KEY,
                NPZ_SHEAR_KEY,
                NPZ_STEP_KEY,
                NPZ_KIND_KEY,
                NPZ_VALID_KEY,
            )
            opt = {k: (f[k] if k in f.files else None) for k in keys}
            plain = InHandDataset(
                f[NPZ_IMAGES_KEY],
                f[NPZ_SE2_KEY],
                tasks=opt[NPZ_TASK_KEY],
                reference=opt[NPZ_REFERENCE_KEY],
                groups=opt[NPZ_GROUP_KEY],
                T_to=opt[NPZ_T_TO_KEY],
                shear=opt[NPZ_SHEAR_KEY],
                steps=opt[NPZ_STEP_KEY],
                kinds=opt[NPZ_KIND_KEY],
                valid=opt[NPZ_VALID_KEY],
            )
    if collected:
        return _from_collected(*load_inhand(path))
    return plain


def _from_collected(images: NDArray, se2: NDArray, meta: dict[str, Any]) -> InHandDataset:
    """Dataset from :func:`gromp_envs.data.load_inhand`'s ``(images, se2, meta)``."""
    tasks = np.asarray(meta["task"]).astype(str)
    session = np.asarray(meta["session"], dtype=np.int64)
    # One group per (task, session): session numbers restart for every task.
    keys = np.char.add(np.char.add(tasks, "/"), session.astype(str))
    _, groups = np.unique(keys, return_inverse=True)
    return InHandDataset(
        images,
        se2,
        tasks,
        groups=groups.astype(np.int64),
        T_to=meta.get("T_to"),
        shear=meta.get("shear"),
        steps=meta.get("step"),
        kinds=meta.get("kind"),
        valid=meta.get("held"),
    )
