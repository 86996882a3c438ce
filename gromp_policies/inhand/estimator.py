"""``InHandPoseEstimator``: the trained IHP as a tactile-observation -> ``T_to`` function.

The estimator turns the two raw gel images of an observation (and, for some models, the shear
field) into the in-hand pose ``(y, z, theta)`` and into the 4x4 ``T_to`` that
:class:`gromp_policies.wrapper.GrOMPWrapper` needs; it is itself a callable
``(obs, info) -> T_to``, so ``GrOMPWrapper(env, manifold, inhand=estimator)`` runs on estimates
alone.

Single frames and episodes
--------------------------
:meth:`~InHandPoseEstimator.predict` is the single-frame network estimate (stateless, batched).
The callable, :meth:`~InHandPoseEstimator.estimate_se2` and
:meth:`~InHandPoseEstimator.estimate_episode` run the temporal filter of
:mod:`gromp_policies.inhand.filter` across the frames of an episode: call
:meth:`~InHandPoseEstimator.reset` at every episode start (``GrOMPWrapper.reset`` does), then
once per step. Calling it again on the same observation returns the cached estimate without
advancing the filter, so one instance can serve the GrOMP wrapper and a policy that reads the
in-hand pose in the same step. ``last_std`` is the standard deviation of the last estimate.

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

The checkpoint folder (:meth:`~InHandPoseEstimator.save`, :meth:`~InHandPoseEstimator.load`)
is described in :mod:`gromp_policies.inhand.checkpoint`, which writes and reads it; the
nominal-grasp helpers are in :mod:`gromp_policies.inhand.nominal`. Both are re-exported here.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from gromp_policies.inhand.checkpoint import CHECKPOINT_FORMAT as CHECKPOINT_FORMAT
from gromp_policies.inhand.checkpoint import CONFIG_FILE as CONFIG_FILE
from gromp_policies.inhand.checkpoint import NORMALIZER_FILE as NORMALIZER_FILE
from gromp_policies.inhand.checkpoint import REFERENCE_FILE as REFERENCE_FILE
from gromp_policies.inhand.checkpoint import WEIGHTS_FILE as WEIGHTS_FILE
from gromp_policies.inhand.checkpoint import read_checkpoint, write_checkpoint, write_json
from gromp_policies.inhand.config import IHPConfig
from gromp_policies.inhand.dataset import (
    TargetNormalizer,
    check_shear,
    check_tactile_images,
    preprocess_inputs,
)
from gromp_policies.inhand.filter import FilterParams, SlipFilter, run_filter, shear_increment
from gromp_policies.inhand.model import IN_CHANNELS, IHPConvNet, IHPNet
from gromp_policies.inhand.nominal import NOMINAL_INPLANE_TOL as NOMINAL_INPLANE_TOL
from gromp_policies.inhand.nominal import NOMINAL_MIN_Y_PROJECTION as NOMINAL_MIN_Y_PROJECTION
from gromp_policies.inhand.nominal import check_nominal, spin_matrix
from gromp_policies.inhand.nominal import mean_nominal as mean_nominal
from gromp_policies.inhand.nominal import nominal_from_T_to as nominal_from_T_to
from gromp_policies.inhand.nominal import spin_from_T_to as spin_from_T_to
from gromp_policies.lie import inhand_se2_to_matrix

#: The name :func:`~gromp_policies.inhand.checkpoint.write_json` had here before it moved.
_write_json = write_json

#: Frames per network call in :meth:`InHandPoseEstimator.estimate_episode`.
EPISODE_BATCH = 256
#: Measurement standard deviation (m, m, rad) assumed for a network without an uncertainty
#: output when none was calibrated (version-1 checkpoints).
DEFAULT_MEASUREMENT_STD = (5e-4, 5e-4, np.deg2rad(1.0))


class InHandPoseEstimator:
    """Tactile in-hand pose estimator (paper's IHP) for a parallel-jaw gripper with two gels.

    Args:
        net: a trained :class:`~gromp_policies.inhand.model.IHPNet` (the paper's VAE) or
            :class:`~gromp_policies.inhand.model.IHPConvNet`; its ``config`` defines the
            accepted image size, the preprocessing and the inputs.
        normalizer: target normaliser the network was trained with.
        reference: float32 ``(6, h, w)`` undeformed reference frame, required when
            ``net.config.input_mode == "diff"``, ignored otherwise.
        T_nominal: ``(4, 4)`` out-of-plane part of the in-hand pose (default identity; the
            module docstring explains the composition ``T_to = SE2(y, z, theta) @ T_nominal``).
        device: torch device for inference (default CPU).
        filter_params: settings of the temporal filter (default: filter disabled, every
            estimate is the single-frame one).
        measurement_std: ``(3,)`` standard deviation (m, m, rad) of a single-frame estimate,
            for a network that predicts none (the VAE); default
            :data:`DEFAULT_MEASUREMENT_STD`. Ignored for networks with an uncertainty output.

    Attributes:
        last_std: ``(3,)`` standard deviation of the last :meth:`estimate_se2` (``None`` before).
        last_spin: filtered spin (rad, about tool z) of the last estimate, for an estimator
            with ``config.spin`` (else ``None``); ``last_spin_std`` its standard deviation.
        last_measurement: ``(D,)`` single-frame estimate of the last new frame.
        last_measurement_std: its standard deviation.

    Example:
        >>> est = InHandPoseEstimator.load("outputs/ihp")  # doctest: +SKIP
        >>> y, z, theta = est.predict(obs["tactile_rgb"])  # single frame  # doctest: +SKIP
        >>> wrapped = GrOMPWrapper(env, manifold, inhand=est)  # filtered  # doctest: +SKIP
    """

    def __init__(
        self,
        net: IHPNet | IHPConvNet,
        normalizer: TargetNormalizer,
        reference: NDArray[np.float32] | None = None,
        T_nominal: ArrayLike | None = None,
        device: str | torch.device = "cpu",
        filter_params: FilterParams | None = None,
        measurement_std: ArrayLike | None = None,
        metadata: Mapping[str, Any] | None = None,
    ) -> None:
        if not isinstance(net, IHPNet | IHPConvNet):
            raise TypeError(f"net must be an IHPNet or IHPConvNet, got {type(net).__name__}")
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
        self.dims = self.config.out_dims
        if filter_params is None:
            filter_params = FilterParams(enabled=False, dims=self.dims)
        self._check_filter(filter_params)
        self.filter_params = filter_params
        if normalizer.mean.shape != (self.dims,):
            raise ValueError(
                f"normalizer has {normalizer.mean.shape[0]} coordinates, the network {self.dims}"
            )
        default = (*DEFAULT_MEASUREMENT_STD, DEFAULT_MEASUREMENT_STD[2])[: self.dims]
        std = default if measurement_std is None else measurement_std
        self.measurement_std = np.asarray(std, dtype=np.float64).reshape(self.dims)
        if not np.all(self.measurement_std > 0):
            raise ValueError(f"measurement_std must be positive, got {self.measurement_std}")
        self._filter = SlipFilter(self.filter_params)
        #: Facts about the training data (``{"task": "peg"}`` for a single-task dataset), saved
        #: with the checkpoint; :class:`~gromp_policies.wrapper.GrOMPWrapper` refuses an env of
        #: another task.
        self.metadata: dict[str, Any] = dict(metadata or {})
        self.reset()

    # ------------------------------------------------------------------ properties
    @property
    def required_obs_keys(self) -> tuple[str, ...]:
        """Observation keys the callable reads: ``"tactile_rgb"``, and ``"shear"`` when the
        network or the filter uses the shear field (build envs with ``obs_tactile_rgb=True``)."""
        return ("tactile_rgb", "shear") if self._needs_shear else ("tactile_rgb",)

    @property
    def _needs_shear(self) -> bool:
        return self.config.use_shear or self._filter_uses_motion

    @property
    def _filter_uses_motion(self) -> bool:
        return self.filter_params.uses_motion

    def _check_filter(self, params: FilterParams) -> None:
        if not isinstance(params, FilterParams):
            raise TypeError(f"filter_params must be a FilterParams, got {type(params).__name__}")
        if params.dims != self.dims:
            raise ValueError(
                f"filter has {params.dims} coordinates, the estimator estimates {self.dims}"
            )

    def set_filter(self, params: FilterParams) -> None:
        """Replace the temporal filter's settings (resets the episode state)."""
        self._check_filter(params)
        self.filter_params = params
        self._filter = SlipFilter(params)
        self.reset()

    # ------------------------------------------------------------------ single frames
    def preprocess(
        self, tactile_rgb: ArrayLike, shear: ArrayLike | None = None
    ) -> NDArray[np.float32]:
        """Raw images ``(..., 2, H, W, 3)`` uint8 (+ shear) -> network input ``(..., C, h, w)``."""
        images = check_tactile_images(tactile_rgb, self.config.image_shape)
        return preprocess_inputs(images, shear, self.config, self.reference)

    def predict_full(
        self, tactile_rgb: ArrayLike, shear: ArrayLike | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Single-frame estimate of every coordinate, ``(..., D)`` ``(y, z, theta[, spin])``,
        and its standard deviation (see :meth:`predict_with_std`)."""
        x = self.preprocess(tactile_rgb, shear)
        single = x.ndim == 3
        xt = torch.from_numpy(x[None] if single else x).to(self.device)
        with torch.inference_mode():
            z, s = self.net.infer_with_std(xt)
        est = self.normalizer.denormalize(z.cpu().numpy())
        if s is None:
            std = np.broadcast_to(self.measurement_std, est.shape).copy()
        else:
            std = s.cpu().numpy().astype(np.float64) * self.normalizer.std
        return (est[0], std[0]) if single else (est, std)

    def predict_with_std(
        self, tactile_rgb: ArrayLike, shear: ArrayLike | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Single-frame estimate and its standard deviation (no filter).

        Args:
            tactile_rgb: uint8 ``(2, H, W, 3)`` (left, right gel image) or ``(B, 2, H, W, 3)``.
            shear: the matching ``obs["shear"]`` ``(4, 13, 18)`` / ``(B, 4, 13, 18)``; needed
                only by a network trained with ``use_shear``.

        Returns:
            ``(se2, std)``: ``(3,)`` or ``(B, 3)`` float64 ``(y, z, theta)`` (metres / radians,
            tool frame) and the standard deviation in the same units (the network's own for a
            ``"cnn"`` model, the calibrated constant ``measurement_std`` for the VAE).
        """
        est, std = self.predict_full(tactile_rgb, shear)
        return est[..., :3], std[..., :3]

    def predict(self, tactile_rgb: ArrayLike, shear: ArrayLike | None = None) -> NDArray:
        """Deterministic single-frame in-hand pose estimate (no filter, no sampling).

        Args:
            tactile_rgb: uint8 ``(2, H, W, 3)`` (left, right gel image) or a batch
                ``(B, 2, H, W, 3)``.
            shear: matching shear field(s), for a network trained with ``use_shear``.

        Returns:
            ``(3,)`` or ``(B, 3)`` float64 ``(y, z, theta)`` in metres / radians (tool frame).
        """
        return self.predict_with_std(tactile_rgb, shear)[0]

    def T_to(self, tactile_rgb: ArrayLike, shear: ArrayLike | None = None) -> NDArray[np.float64]:
        """Single-frame ``T_to = inhand_se2_to_matrix(predict(img)) @ T_nominal`` (with the
        spin, if estimated, turning ``T_nominal`` about tool z).

        Returns ``(4, 4)`` for one image pair, ``(B, 4, 4)`` for a batch.
        """
        return self.se2_to_T_to(self.predict_full(tactile_rgb, shear)[0])

    def se2_to_T_to(self, se2: ArrayLike) -> NDArray[np.float64]:
        """``(..., 3)`` in-hand poses (or ``(..., 4)`` with the spin) -> ``(..., 4, 4)``
        ``T_to = SE2(y, z, theta) @ N`` with ``N = T_nominal`` turned by the spin about tool z."""
        q = np.asarray(se2, dtype=np.float64)
        if q.shape[-1] == 4:
            return inhand_se2_to_matrix(q[..., :3]) @ spin_matrix(q[..., 3], self.T_nominal)
        return inhand_se2_to_matrix(q) @ self.T_nominal

    # ------------------------------------------------------------------ episodes (filtered)
    def reset(self) -> None:
        """Start a new episode: forget the filter's track and the cached frame."""
        self._filter.reset()
        self._last_frame: NDArray | None = None
        self._last_shear: NDArray | None = None
        self._last_se2: NDArray[np.float64] | None = None
        self._last_full_std: NDArray[np.float64] | None = None
        self.last_std: NDArray[np.float64] | None = None
        self.last_spin: float | None = None
        self.last_spin_std: float | None = None
        self.last_measurement: NDArray[np.float64] | None = None
        self.last_measurement_std: NDArray[np.float64] | None = None

    def _obs_arrays(self, obs: Any) -> tuple[NDArray, NDArray | None]:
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
        img = check_tactile_images(obs["tactile_rgb"], self.config.image_shape)
        if img.ndim != 4:
            raise ValueError(f"expected one observation's images (2, H, W, 3), got {img.shape}")
        shear = None
        if self._needs_shear:
            if "shear" not in obs:
                raise ValueError(
                    f"observation has no 'shear'; this estimator reads {self.required_obs_keys}"
                )
            shear = check_shear(obs["shear"])
        return img, shear

    def estimate_full(self, obs: Mapping[str, Any]) -> NDArray[np.float64]:
        """Filtered estimate of every coordinate ``(D,)`` ``(y, z, theta[, spin])`` for the
        episode's next observation (see :meth:`estimate_se2`)."""
        img, shear = self._obs_arrays(obs)
        if (
            self._last_se2 is not None
            and np.array_equal(img, self._last_frame)
            and (shear is None or np.array_equal(shear, self._last_shear))
        ):
            return self._last_se2.copy()
        z, s = self.predict_full(img, shear if self.config.use_shear else None)
        motion = None
        if self._filter_uses_motion and self._last_shear is not None:
            motion = shear_increment(self._last_shear, shear, spin=self.dims == 4)
        mean, std = self._filter.step(z, s, motion)
        self._last_frame = img.copy()
        self._last_shear = None if shear is None else shear.copy()
        self._last_se2 = mean
        self._last_full_std = std
        self.last_std = std[:3]
        if self.dims == 4:
            self.last_spin, self.last_spin_std = float(mean[3]), float(std[3])
        self.last_measurement, self.last_measurement_std = z, s
        return mean.copy()

    def estimate_se2(self, obs: Mapping[str, Any]) -> NDArray[np.float64]:
        """Filtered in-hand pose ``(3,)`` ``(y, z, theta)`` for the episode's next observation.

        Updates ``last_std`` (and ``last_spin``, ``last_measurement``). The same observation
        twice in a row (same images and shear) returns the cached estimate and leaves the
        filter as it is.

        Raises:
            TypeError: if ``obs`` is not a dict-like observation.
            ValueError: if a required key (:attr:`required_obs_keys`) is missing.
        """
        return self.estimate_full(obs)[:3]

    def __call__(self, obs: Mapping[str, Any], info: Mapping[str, Any] | None = None) -> NDArray:
        """``(obs, info) -> T_to`` (filtered, see :meth:`estimate_se2`) for
        ``GrOMPWrapper(..., inhand=estimator)``.

        Reads only :attr:`required_obs_keys` of ``obs`` (``info`` is accepted for the interface
        and unused, so no ground truth leaks into the estimate).

        Raises:
            TypeError: if ``obs`` is not a dict-like observation.
            ValueError: if the observation lacks a required key.
        """
        return self.se2_to_T_to(self.estimate_full(obs))

    def estimate_episode(
        self,
        frames: Mapping[str, ArrayLike] | Sequence[Mapping[str, Any]],
        spin: bool = False,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Run the estimator causally over one episode's frames, as it runs online.

        Row ``t`` of the result is what :meth:`estimate_se2` returns at step ``t`` after a
        :meth:`reset` (frames ``0..t`` seen), computed with batched network calls. The online
        state of this instance is not touched.

        Args:
            frames: the episode's observations, either stacked (a mapping with
                ``"tactile_rgb"`` ``(T, 2, H, W, 3)`` and, when required, ``"shear"``
                ``(T, 4, 13, 18)``, e.g. a Minari episode's ``observations``) or a sequence of
                per-step observation dicts.
            spin: also return the spin (an estimator with ``config.spin`` only).

        Returns:
            ``(se2, std)``, each ``(T, 3)`` float64 ``(y, z, theta)`` (metres / radians), or
            ``(T, 4)`` with ``spin``.
        """
        if spin and self.dims != 4:
            raise ValueError("this estimator does not estimate the spin (config.spin=False)")
        if isinstance(frames, Mapping):
            stacked = frames
        else:
            frames = list(frames)
            if not frames:
                raise ValueError("estimate_episode needs at least one frame")
            stacked = {
                k: np.stack([np.asarray(f[k]) for f in frames])
                for k in self.required_obs_keys
                if k in frames[0]
            }
        if "tactile_rgb" not in stacked:
            raise ValueError(
                "frames have no 'tactile_rgb'; record the episode with obs_tactile_rgb=True"
            )
        images = check_tactile_images(stacked["tactile_rgb"], self.config.image_shape)
        if images.ndim != 5:
            raise ValueError(f"frames['tactile_rgb'] must be (T, 2, H, W, 3), got {images.shape}")
        shear = None
        if self._needs_shear:
            if "shear" not in stacked:
                raise ValueError(
                    f"frames have no 'shear'; this estimator reads {self.required_obs_keys}"
                )
            shear = check_shear(stacked["shear"])
            if shear.shape[0] != images.shape[0]:
                raise ValueError(
                    f"{shear.shape[0]} shear frames for {images.shape[0]} image frames"
                )
        z, s = self.predict_frames(images, shear)
        motion = None
        if self._filter_uses_motion:
            motion = np.zeros_like(z)
            if len(z) > 1:
                motion[1:] = shear_increment(shear[:-1], shear[1:], spin=self.dims == 4)
        # Repeated frames do not advance the online filter: drop them here too.
        keep = np.ones(len(z), bool)
        if len(z) > 1:
            same = np.all(images[1:] == images[:-1], axis=(1, 2, 3, 4))
            if shear is not None:
                same &= np.all(shear[1:] == shear[:-1], axis=(1, 2, 3))
            keep[1:] = ~same
        idx = np.flatnonzero(keep)
        m, sd = run_filter(
            self.filter_params, z[idx], s[idx], None if motion is None else motion[idx]
        )
        pos = np.cumsum(keep) - 1
        cols = slice(None) if spin else slice(0, 3)
        return m[pos][:, cols], sd[pos][:, cols]

    def predict_frames(
        self, images: ArrayLike, shear: ArrayLike | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`predict_full` over ``(T, 2, H, W, 3)`` frames in batches: ``(T, D)`` each."""
        images = np.asarray(images)
        use = shear if self.config.use_shear else None
        out_z, out_s = [], []
        for i in range(0, len(images), EPISODE_BATCH):
            sl = slice(i, i + EPISODE_BATCH)
            z, s = self.predict_full(images[sl], None if use is None else use[sl])
            out_z.append(z)
            out_s.append(s)
        if not out_z:
            return np.zeros((0, self.dims)), np.zeros((0, self.dims))
        return np.concatenate(out_z), np.concatenate(out_s)

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike) -> Path:
        """Write the estimator to directory ``path`` (created if needed); returns it.

        The folder is built under a temporary name and swapped in whole
        (:func:`gromp_envs.atomic_files.atomic_dir`): an interrupted save leaves the previous
        checkpoint (or nothing), never a mix. ``path`` must be new, empty or an earlier
        checkpoint: a file or a folder of other things raises :class:`FileExistsError` before
        anything is written (see :func:`~gromp_policies.inhand.checkpoint.check_save_target`)."""
        from gromp_envs.atomic_files import atomic_dir
        from gromp_policies.inhand.checkpoint import CHECKPOINT_FILES, CHECKPOINT_WHAT

        with atomic_dir(path, CHECKPOINT_FORMAT, CHECKPOINT_FILES, CHECKPOINT_WHAT) as tmp:
            self._write(Path(tmp))
        return Path(path)

    def _write(self, out: Path) -> None:
        write_checkpoint(self, out)

    @classmethod
    def load(
        cls,
        path: str | os.PathLike,
        T_nominal: ArrayLike | None = None,
        device: str | torch.device = "cpu",
        filter_params: FilterParams | None = None,
    ) -> InHandPoseEstimator:
        """Load an estimator written by :meth:`save`.

        Args:
            path: checkpoint directory.
            T_nominal: override of the saved nominal out-of-plane transform (e.g. to reuse one
                network for another object); ``None`` keeps the saved one.
            device: torch device.
            filter_params: override of the saved temporal filter; ``None`` keeps it.

        Raises:
            FileNotFoundError: if the directory or one of its files is missing.
            ValueError: on another format / format version, or weights whose shapes do not
                match the saved configuration.
        """
        from gromp_policies.devices import check_device

        device = check_device(device)  # a device this torch cannot use is refused by name
        return read_checkpoint(cls, path, T_nominal, device, filter_params)
