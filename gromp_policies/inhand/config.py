"""Configuration of the tactile in-hand pose estimator (IHP).

One typed dataclass, :class:`IHPConfig`, holds the architecture, the input preprocessing and
the training hyper-parameters. It is written verbatim into every checkpoint directory
(``config.json``), so a saved estimator can be rebuilt exactly.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal

from gromp_envs import layout

#: Version of the on-disk checkpoint layout (``config.json`` + ``weights.pt`` + ...).
#: Bump it whenever the layout or the meaning of a saved field changes. Version 2 added the
#: temporal filter, the measurement uncertainty and the ``"cnn"`` model; version-1 checkpoints
#: (the paper's VAE, no filter) still load.
IHP_FORMAT_VERSION = 2
#: Checkpoint format versions :meth:`InHandPoseEstimator.load` reads.
READABLE_FORMAT_VERSIONS = (1, 2)

#: Raw gel image shape of one finger, ``(H, W, 3)`` (see the env contract: 13 x 18 cells at
#: 8 px per cell).
GEL_IMAGE_SHAPE = layout.GEL_IMAGE_SHAPE

#: Number of fingers (left, right) stacked into the 6-channel network input.
NUM_FINGERS = 2

#: Shear channels (``x_L, y_L, x_R, y_R``) appended to the input when ``use_shear``.
SHEAR_CHANNELS = 4

InputMode = Literal["raw", "diff"]
PoseLoss = Literal["mse", "l1", "smooth_l1", "nll"]
LRSchedule = Literal["constant", "cosine"]
ModelKind = Literal["vae", "cnn"]
MODEL_KINDS = ("vae", "cnn")
#: Network input modes (:attr:`IHPConfig.input_mode`): raw frames or their difference from the
#: reference frame.
INPUT_MODES = ("raw", "diff")


@dataclass
class IHPConfig:
    """Architecture, preprocessing and training settings of the IHP.

    Two networks are available. The defaults are the ``model="cnn"`` recipe: a convolutional
    regressor that also predicts the standard deviation of each estimate (``cnn_channels``,
    ``cnn_hidden``, ``pose_loss="nll"``) on the despeckled gel images area-averaged onto the
    13 x 18 cell grid (``downsample=8``, ``despeckle=7``) plus the shear field
    (``use_shear=True``). :meth:`paper` gives the paper's convolutional VAE + MLP as the
    reference (``model="vae"``, the 26 x 36 input of ``downsample=4``, no despeckling or shear;
    widths from the paper's table, ``conv_channels=(12, 32)``, ``enc_hidden=256``,
    ``latent_dim=256``, ``pred_hidden=84``, ``dec_hidden=256``).

    Args:
        model: ``"cnn"`` (default) or ``"vae"`` (paper).
        spin: also estimate the part's spin about tool z (a fourth output, see
            :mod:`gromp_policies.inhand.filter`), e.g. for the nut, which the thread's torque
            turns about its axis in the grasp.
        image_shape: raw per-finger gel image ``(H, W, 3)`` the estimator accepts.
        downsample: integer factor by which each gel image is area-averaged before the network.
            The paper downsamples its GelSlim camera images 16x; our simulated gel images are
            already small (104 x 144): 8x gives the 13 x 18 grid of the gel's cells (1.75 mm,
            the resolution of the simulated pressure and shear), 4x (the paper preset) a
            26 x 36 input.
        input_mode: ``"raw"`` feeds the images scaled to ``[0, 1]``; ``"diff"`` feeds the
            difference to an undeformed reference frame (range ``[-1, 1]``), which removes the
            static gel appearance and leaves only the contact imprint.
        despeckle: side (px, odd) of a grey-level dilation applied to each raw image before
            downsampling, which fills the gel's dark marker dots with the surrounding light and
            so leaves the contact shading without the marker pattern that moves with the shear;
            ``0`` disables it (the paper's preprocessing).
        use_shear: append the shear field ``obs["shear"]`` (4 channels, resized to the input
            grid, divided by ``shear_scale`` mm) to the network input.
        shear_scale: shear (mm) that maps to 1 in the input.
        conv_channels: output channels of the two encoder convolutions.
        enc_hidden: width of the encoder's linear layer after flattening.
        latent_dim: size of the VAE latent (``mu`` and log-variance heads).
        pred_hidden: hidden width of the pose predictor MLP.
        dec_hidden: hidden width of the decoder's first linear layer.
        w_rec: weight of the image reconstruction loss (mean squared error per pixel).
        w_kl: weight of ``KL(N(mu, sigma) || N(0, 1))`` (summed over latent dims, batch mean).
        w_pose: weight of the pose regression loss on normalised ``(y, z, theta)``.
        pose_loss: ``"mse"``, ``"l1"``, ``"smooth_l1"`` or ``"nll"`` (Gaussian negative
            log-likelihood with the predicted std; ``"cnn"`` only, the VAE uses MSE for it).
        cnn_channels: widths of the three convolutions of ``model="cnn"``.
        cnn_hidden: width of its hidden linear layer.
        epochs: training epochs.
        batch_size: minibatch size.
        lr: Adam learning rate.
        weight_decay: AdamW weight decay.
        lr_schedule: ``"cosine"`` anneals the learning rate to 1 % of ``lr`` over the run;
            ``"constant"`` keeps it.
        val_fraction: held-out fraction of the dataset (paper: 80:20 split).
        seed: seed for the split, initialisation, minibatch order and the VAE noise.
        num_threads: ``torch.set_num_threads`` used during training.
        augment_noise: standard deviation of Gaussian noise (in input units) added to training
            inputs; 0 disables it.
        augment_gain: standard deviation of a random per-sample, per-finger brightness gain
            (relative) applied to the image channels during training (gel and lighting
            variation); 0 disables it.
        augment_shear: standard deviation (mm) of Gaussian noise added to the shear channels
            during training; 0 disables it.
    """

    model: ModelKind = "cnn"
    spin: bool = False
    image_shape: tuple[int, int, int] = GEL_IMAGE_SHAPE
    downsample: int = 8
    input_mode: InputMode = "diff"
    despeckle: int = 7
    use_shear: bool = True
    shear_scale: float = 0.5
    conv_channels: tuple[int, int] = (12, 32)
    enc_hidden: int = 256
    latent_dim: int = 256
    pred_hidden: int = 84
    dec_hidden: int = 256
    cnn_channels: tuple[int, int, int] = (32, 32, 64)
    cnn_hidden: int = 128
    w_rec: float = 1.0
    w_kl: float = 1e-4
    w_pose: float = 1.0
    pose_loss: PoseLoss = "nll"
    epochs: int = 20
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 0.0
    lr_schedule: LRSchedule = "cosine"
    val_fraction: float = 0.2
    seed: int = 0
    num_threads: int = 1
    augment_noise: float = 0.01
    augment_gain: float = 0.03
    augment_shear: float = 0.02

    @classmethod
    def paper(cls, **changes: Any) -> IHPConfig:
        """The paper's IHP (conv-VAE + MLP on the 26 x 36 "diff" input), the reference."""
        base = {
            "model": "vae",
            "downsample": 4,
            "despeckle": 0,
            "use_shear": False,
            "pose_loss": "mse",
            "epochs": 60,
            "augment_noise": 0.0,
            "augment_gain": 0.0,
            "augment_shear": 0.0,
        }
        return cls(**{**base, **changes})

    @property
    def out_dims(self) -> int:
        """Estimated coordinates: 3 ``(y, z, theta)``, 4 with ``spin``."""
        return 4 if self.spin else 3

    def __post_init__(self) -> None:
        self.image_shape = tuple(int(v) for v in self.image_shape)  # type: ignore[assignment]
        self.conv_channels = tuple(int(v) for v in self.conv_channels)  # type: ignore[assignment]
        self.cnn_channels = tuple(int(v) for v in self.cnn_channels)  # type: ignore[assignment]
        self.validate()

    @property
    def in_channels(self) -> int:
        """Network input channels: 6 image channels, plus 4 shear channels with ``use_shear``."""
        return 3 * NUM_FINGERS + (SHEAR_CHANNELS if self.use_shear else 0)

    @property
    def input_hw(self) -> tuple[int, int]:
        """Network input size ``(h, w)`` after downsampling."""
        return self.image_shape[0] // self.downsample, self.image_shape[1] // self.downsample

    def validate(self) -> None:
        """Check every field; raises ``ValueError``/``TypeError`` naming the bad one."""
        if len(self.image_shape) != 3 or self.image_shape[2] != 3:
            raise ValueError(f"image_shape must be (H, W, 3), got {self.image_shape}")
        if isinstance(self.downsample, bool) or not isinstance(self.downsample, int):
            raise TypeError(f"downsample must be an int, got {type(self.downsample).__name__}")
        if self.downsample < 1:
            raise ValueError(f"downsample must be >= 1, got {self.downsample}")
        h, w = self.input_hw
        if h < 4 or w < 4:
            raise ValueError(
                f"downsample={self.downsample} leaves a {h}x{w} input for image_shape "
                f"{self.image_shape}; the two conv+pool stages need at least 4x4"
            )
        if self.model not in MODEL_KINDS:
            raise ValueError(f"model must be one of {MODEL_KINDS}, got {self.model!r}")
        if self.input_mode not in INPUT_MODES:
            raise ValueError(f"input_mode must be one of {INPUT_MODES}, got {self.input_mode!r}")
        if self.pose_loss not in ("mse", "l1", "smooth_l1", "nll"):
            raise ValueError(
                f"pose_loss must be 'mse', 'l1', 'smooth_l1' or 'nll', got {self.pose_loss!r}"
            )
        if isinstance(self.despeckle, bool) or not isinstance(self.despeckle, int):
            raise TypeError(f"despeckle must be an int, got {type(self.despeckle).__name__}")
        if self.despeckle < 0 or (self.despeckle > 0 and self.despeckle % 2 == 0):
            raise ValueError(f"despeckle must be 0 or a positive odd int, got {self.despeckle}")
        if not self.shear_scale > 0:
            raise ValueError(f"shear_scale must be > 0, got {self.shear_scale}")
        if len(self.cnn_channels) != 3 or any(c < 1 for c in self.cnn_channels):
            raise ValueError(f"cnn_channels must be three positive ints, got {self.cnn_channels}")
        if self.lr_schedule not in ("constant", "cosine"):
            raise ValueError(
                f"lr_schedule must be 'constant' or 'cosine', got {self.lr_schedule!r}"
            )
        if len(self.conv_channels) != 2:
            raise ValueError(f"conv_channels must have two entries, got {self.conv_channels}")
        for name in (
            "enc_hidden",
            "latent_dim",
            "pred_hidden",
            "dec_hidden",
            "cnn_hidden",
            "epochs",
        ):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be a positive int, got {v!r}")
        if any(c < 1 for c in self.conv_channels):
            raise ValueError(f"conv_channels must be positive, got {self.conv_channels}")
        if not isinstance(self.batch_size, int) or self.batch_size < 1:
            raise ValueError(f"batch_size must be a positive int, got {self.batch_size!r}")
        for name in (
            "w_rec",
            "w_kl",
            "w_pose",
            "weight_decay",
            "augment_noise",
            "augment_gain",
            "augment_shear",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.lr <= 0:
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if not 0.0 < self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in (0, 1), got {self.val_fraction}")
        if self.num_threads < 1:
            raise ValueError(f"num_threads must be >= 1, got {self.num_threads}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict (tuples become lists)."""
        d = dataclasses.asdict(self)
        d["image_shape"] = list(self.image_shape)
        d["conv_channels"] = list(self.conv_channels)
        d["cnn_channels"] = list(self.cnn_channels)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> IHPConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError``."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown IHPConfig fields: {unknown}")
        return cls(**d)

    def replace(self, **changes: Any) -> IHPConfig:
        """Copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)
