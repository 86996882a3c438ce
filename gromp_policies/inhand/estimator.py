"""``InHandPoseEstimator``: the trained IHP as a tactile-image -> ``T_to`` function.

The estimator turns the two raw gel images of an observation into the in-hand pose
``(y, z, theta)`` and into the 4x4 ``T_to`` that :class:`gromp_policies.wrapper.GrOMPWrapper`
needs; it is itself a callable ``(obs, info) -> T_to``, so
``GrOMPWrapper(env, manifold, inhand=estimator)`` runs on estimates alone.

In-hand frame model
-------------------
The IHP only observes the planar part of the in-hand pose (paper: ``T_to in SE(2)``), so the
estimate is composed with a fixed *nominal* transform that carries the out-of-plane part::

    T_to = inhand_se2_to_matrix((y, z, theta)) @ T_nominal

``T_nominal`` holds the object's offset along tool x (the closing direction) and the fixed
rotation of the object's body frame in the hand (e.g. a peg whose body z points along the
fingers, or a battery cover held flat). It must have no in-plane part itself
(``matrix_to_inhand_se2(T_nominal) == 0``), which is what keeps
``matrix_to_inhand_se2(estimator.T_to(img)) == estimator.predict(img)``. Use
:func:`nominal_from_T_to` on one ground-truth ``T_to`` of the object in the hand (e.g.
``info["T_to"]`` after a reset) to get it.

Checkpoint layout (one directory, see :meth:`InHandPoseEstimator.save`)::

    config.json       {"format": "gromp-ihp", "format_version": 1, "config": {...},
                       "T_nominal": 4x4, "input_hw": [h, w]}
    normalizer.json   {"mean": [3], "std": [3]}  (targets in metres / radians)
    weights.pt        torch state_dict of IHPNet
    reference.npy     float32 (6, h, w) undeformed reference (input_mode="diff" only)
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from gromp_policies.inhand.config import IHP_FORMAT_VERSION, IHPConfig
from gromp_policies.inhand.dataset import TargetNormalizer, check_tactile_images, preprocess_tactile
from gromp_policies.inhand.model import IN_CHANNELS, IHPNet
from gromp_policies.lie import (
    check_rigid,
    geodesic_mean,
    inhand_se2_to_matrix,
    matrix_to_inhand_se2,
    se3_inv,
)

#: Identifier written into ``config.json``.
CHECKPOINT_FORMAT = "gromp-ihp"
CONFIG_FILE = "config.json"
NORMALIZER_FILE = "normalizer.json"
WEIGHTS_FILE = "weights.pt"
REFERENCE_FILE = "reference.npy"

#: Tolerance on the in-plane part of ``T_nominal`` (metres / radians).
NOMINAL_INPLANE_TOL = 1e-6
#: ``T_nominal`` must not map tool y (nearly) onto tool x: the planar angle would be undefined.
NOMINAL_MIN_Y_PROJECTION = 1e-3


def nominal_from_T_to(T_to: ArrayLike) -> NDArray[np.float64]:
    """The out-of-plane part of in-hand poses: ``T_nominal`` with
    ``T_to = inhand_se2_to_matrix(matrix_to_inhand_se2(T_to)) @ T_nominal``.

    Args:
        T_to: ground-truth ``(..., 4, 4)`` in-hand poses (e.g. ``info["T_to"]``).

    Returns:
        ``(..., 4, 4)`` transforms: translation ``(x, 0, 0)`` and the rotation that remains
        after the in-plane rotation about tool x is removed.
    """
    T_to = check_rigid(T_to, "T_to")
    S = inhand_se2_to_matrix(matrix_to_inhand_se2(T_to))
    N = se3_inv(S) @ T_to
    N[..., 1:3, 3] = 0.0  # exactly zero (it is zero up to round-off)
    return N


def mean_nominal(T_to: ArrayLike) -> NDArray[np.float64]:
    """One ``T_nominal`` for many ground-truth in-hand poses ``(N, 4, 4)`` of one object.

    The geodesic mean of the per-frame out-of-plane parts (:func:`nominal_from_T_to`), with
    its own (round-off) in-plane part removed again.
    """
    N = nominal_from_T_to(T_to)
    if N.ndim != 3 or N.shape[0] < 1:
        raise ValueError(f"T_to must be (N, 4, 4) with N >= 1, got {np.shape(T_to)}")
    return nominal_from_T_to(geodesic_mean(N))


def check_nominal(T_nominal: ArrayLike | None) -> NDArray[np.float64]:
    """Validate ``T_nominal`` (``None`` -> identity); see the module docstring."""
    if T_nominal is None:
        return np.eye(4)
    N = check_rigid(T_nominal, "T_nominal")
    if N.shape != (4, 4):
        raise ValueError(f"T_nominal must be a single (4, 4) transform, got {N.shape}")
    y_axis = N[:3, 1]
    if np.hypot(y_axis[1], y_axis[2]) < NOMINAL_MIN_Y_PROJECTION:
        raise ValueError(
            "T_nominal maps tool y onto tool x: the in-plane angle theta would be undefined"
        )
    inplane = matrix_to_inhand_se2(N)
    if np.max(np.abs(inplane)) > NOMINAL_INPLANE_TOL:
        raise ValueError(
            f"T_nominal has an in-plane part (y, z, theta) = {inplane.tolist()}; it must carry "
            "only the out-of-plane offset/rotation. Build it with nominal_from_T_to(T_to)."
        )
    return N.copy()


class InHandPoseEstimator:
    """Tactile in-hand pose estimator (paper's IHP) for a parallel-jaw gripper with two gels.

    Args:
        net: a trained :class:`~gromp_policies.inhand.model.IHPNet` (its ``config`` defines the
            accepted image size, the downsampling and the input mode).
        normalizer: target normaliser the network was trained with.
        reference: float32 ``(6, h, w)`` undeformed reference frame, required when
            ``net.config.input_mode == "diff"``, ignored otherwise.
        T_nominal: ``(4, 4)`` out-of-plane part of the in-hand pose (default identity; the
            module docstring explains the composition ``T_to = SE2(y, z, theta) @ T_nominal``).
        device: torch device for inference (default CPU).

    Example:
        >>> est = InHandPoseEstimator.load("outputs/ihp")  # doctest: +SKIP
        >>> y, z, theta = est.predict(obs["tactile_rgb"])  # doctest: +SKIP
        >>> wrapped = GrOMPWrapper(env, manifold, inhand=est)  # doctest: +SKIP
    """

    def __init__(
        self,
        net: IHPNet,
        normalizer: TargetNormalizer,
        reference: NDArray[np.float32] | None = None,
        T_nominal: ArrayLike | None = None,
        device: str | torch.device = "cpu",
    ) -> None:
        if not isinstance(net, IHPNet):
            raise TypeError(f"net must be an IHPNet, got {type(net).__name__}")
        if not isinstance(normalizer, TargetNormalizer):
            raise TypeError(f"normalizer must be a TargetNormalizer, got {type(normalizer)}")
        self.config: IHPConfig = net.config
        self.device = torch.device(device)
        self.net = net.to(self.device).eval()
        self.normalizer = normalizer
        expected = (IN_CHANNELS, *self.config.input_hw)
        if self.config.input_mode == "diff":
            if reference is None:
                raise ValueError("input_mode='diff' needs the undeformed reference frame")
            reference = np.asarray(reference, dtype=np.float32)
            if reference.shape != expected:
                raise ValueError(f"reference must have shape {expected}, got {reference.shape}")
            self.reference: NDArray[np.float32] | None = reference
        else:
            self.reference = None
        self.T_nominal = check_nominal(T_nominal)

    # ------------------------------------------------------------------ inference
    def preprocess(self, tactile_rgb: ArrayLike) -> NDArray[np.float32]:
        """Raw images ``(..., 2, H, W, 3)`` uint8 -> network input ``(..., 6, h, w)``."""
        images = check_tactile_images(tactile_rgb, self.config.image_shape)
        return preprocess_tactile(images, self.config.downsample, self.reference)

    def predict(self, tactile_rgb: ArrayLike) -> NDArray[np.float64]:
        """Deterministic in-hand pose estimate (the latent mean ``mu``, no sampling).

        Args:
            tactile_rgb: uint8 ``(2, H, W, 3)`` (left, right gel image) or a batch
                ``(B, 2, H, W, 3)``.

        Returns:
            ``(3,)`` or ``(B, 3)`` float64 ``(y, z, theta)`` in metres / radians (tool frame).
        """
        x = self.preprocess(tactile_rgb)
        single = x.ndim == 3
        xt = torch.from_numpy(x[None] if single else x).to(self.device)
        with torch.inference_mode():
            z = self.net.infer(xt).cpu().numpy()
        se2 = self.normalizer.denormalize(z)
        return se2[0] if single else se2

    def T_to(self, tactile_rgb: ArrayLike) -> NDArray[np.float64]:
        """In-hand pose ``T_to = inhand_se2_to_matrix(predict(img)) @ T_nominal``.

        Returns ``(4, 4)`` for one image pair, ``(B, 4, 4)`` for a batch.
        """
        return inhand_se2_to_matrix(self.predict(tactile_rgb)) @ self.T_nominal

    def __call__(self, obs: Mapping[str, Any], info: Mapping[str, Any] | None = None) -> NDArray:
        """``(obs, info) -> T_to`` for ``GrOMPWrapper(..., inhand=estimator)``.

        Reads only ``obs["tactile_rgb"]`` (``info`` is accepted for the interface and unused,
        so no ground truth leaks into the estimate).

        Raises:
            TypeError: if ``obs`` is not a dict-like observation.
            ValueError: if the observation has no ``"tactile_rgb"`` entry.
        """
        if not isinstance(obs, Mapping):
            raise TypeError(
                f"InHandPoseEstimator expects a Dict observation, got {type(obs).__name__}"
            )
        if "tactile_rgb" not in obs:
            raise ValueError(
                "observation has no 'tactile_rgb' (raw gel images); the IHP needs them: make "
                "the env with gym.make(env_id, obs_tactile_rgb=True). Available keys: "
                f"{sorted(obs)}"
            )
        return self.T_to(obs["tactile_rgb"])

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike) -> Path:
        """Write the estimator to directory ``path`` (created if needed); returns it."""
        out = Path(path)
        out.mkdir(parents=True, exist_ok=True)
        meta = {
            "format": CHECKPOINT_FORMAT,
            "format_version": IHP_FORMAT_VERSION,
            "config": self.config.to_dict(),
            "input_hw": list(self.config.input_hw),
            "T_nominal": self.T_nominal.tolist(),
        }
        _write_json(out / CONFIG_FILE, meta)
        _write_json(out / NORMALIZER_FILE, self.normalizer.to_dict())
        state = {k: v.detach().cpu() for k, v in self.net.state_dict().items()}
        torch.save(state, out / WEIGHTS_FILE)
        ref_path = out / REFERENCE_FILE
        if self.reference is not None:
            np.save(ref_path, self.reference)
        elif ref_path.exists():
            ref_path.unlink()
        return out

    @classmethod
    def load(
        cls,
        path: str | os.PathLike,
        T_nominal: ArrayLike | None = None,
        device: str | torch.device = "cpu",
    ) -> InHandPoseEstimator:
        """Load an estimator written by :meth:`save`.

        Args:
            path: checkpoint directory.
            T_nominal: override of the saved nominal out-of-plane transform (e.g. to reuse one
                network for another object); ``None`` keeps the saved one.
            device: torch device.

        Raises:
            FileNotFoundError: if the directory or one of its files is missing.
            ValueError: on another format / format version, or weights whose shapes do not
                match the saved configuration.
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
        if version != IHP_FORMAT_VERSION:
            raise ValueError(
                f"IHP checkpoint {root} has format_version {version!r}; this version of "
                f"gromp_policies reads format_version {IHP_FORMAT_VERSION}. Retrain or convert it."
            )
        config = IHPConfig.from_dict(meta["config"])
        if list(config.input_hw) != list(meta.get("input_hw", config.input_hw)):
            raise ValueError(
                f"IHP checkpoint {root}: stored input_hw {meta['input_hw']} does not match "
                f"its config ({list(config.input_hw)})"
            )
        normalizer = TargetNormalizer.from_dict(
            json.loads((root / NORMALIZER_FILE).read_text(encoding="utf-8"))
        )
        net = IHPNet(config)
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
        return cls(net, normalizer, reference, T_nominal, device)


def _write_json(path: Path, obj: Any) -> None:
    path.write_text(json.dumps(obj, indent=2, sort_keys=True) + "\n", encoding="utf-8")
