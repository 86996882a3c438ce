"""The sections of the Diffusion Policy configuration, each a frozen dataclass.

Part of :mod:`gromp_policies.diffusion.config`, which re-exports every public name defined here
and adds the whole :class:`~gromp_policies.diffusion.config.DiffusionConfig` and its presets.

- :class:`EncoderConfig`, :class:`UnetConfig`, :class:`NoiseConfig`: the shear encoder, the
  noise-prediction U-Net and the noise schedule with its sampler;
- :class:`PolicyConfig`: chunk shapes and observation options around those three, the part a
  saved policy stores next to its weights;
- :class:`DataConfig`, :class:`TrainConfig`: how demonstrations become training pairs, and the
  optimisation, EMA, validation and checkpoint settings.

Every section validates its own fields when built; the lists of allowed values they check
(:data:`ENCODER_KINDS`, :data:`INHAND_INPUTS`, ...) are defined here, once. No torch import.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from gromp_envs import layout

__all__ = [
    "ACTION_FRAMES",
    "ENCODER_KINDS",
    "INHAND_DIM",
    "INHAND_INPUTS",
    "POSE_DIM",
    "SAMPLE_NOISE_MODES",
    "SELECT_RULES",
    "SHEAR_SHAPE",
    "DataConfig",
    "EncoderConfig",
    "NoiseConfig",
    "PolicyConfig",
    "TrainConfig",
    "UnetConfig",
]

#: Number of pose9 components (translation + two rotation columns).
POSE_DIM = 9
#: Shear field layout of the env contract: ``[x_L, y_L, x_R, y_R]`` x 13 rows x 18 columns.
SHEAR_SHAPE = layout.SHEAR_SHAPE


def _check_positive(obj: Any, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{type(obj).__name__}.{name} must be a positive int, got {value!r}")


#: Shear encoders (:class:`EncoderConfig.kind`).
ENCODER_KINDS = ("cnn", "coord", "keypoints")
#: Sources of the in-hand pose input (:class:`PolicyConfig.inhand_input`).
INHAND_INPUTS = ("none", "ihp", "oracle")
#: Size of the in-hand pose input ``(y, z, theta)``.
INHAND_DIM = 3
#: Initial-noise modes of step-level sampling (:class:`NoiseConfig.sample_noise`).
SAMPLE_NOISE_MODES = ("fixed", "fresh", "correlated")
#: Frames the policy observes and predicts poses in (:class:`PolicyConfig.action_frame`).
ACTION_FRAMES = ("tool", "object")
#: Rules for the weights a training run deploys (:class:`TrainConfig.select`).
SELECT_RULES = ("action_error", "final", "val_loss")


@dataclass(frozen=True)
class EncoderConfig:
    """Shear-field encoder ``VF``.

    ``kind="cnn"`` is the paper's encoder table: two ``Conv2D(k x k) -> ReLU -> MaxPool(pool)``
    stages with ``channels`` output channels (paper: 4 -> 16 -> 64, 4x4 kernels, max-pool 2),
    flatten, ``Linear -> feature_dim`` (128). Two variants keep *where* the contact is
    explicitly:

    - ``"coord"``: the same CNN on the field with two coordinate channels appended (CoordConv:
      column and row position in ``[-1, 1]``), so the filters can respond to absolute position.
    - ``"keypoints"``: the convolutions without pooling, then a spatial softmax per channel
      (Levine et al., 2016, as in Diffusion Policy's image encoder) giving each channel's
      expected ``(u, v)`` position, concatenated with each channel's mean activation and the
      field's per-channel mean, ``Linear -> feature_dim``.

    Args:
        kind: ``"cnn"`` (paper), ``"coord"`` or ``"keypoints"``.
        channels: output channels of the two convolution stages.
        kernel_size: square convolution kernel size.
        pool: max-pool kernel and stride after each convolution.
        padding: ``"same"`` keeps each convolution's output at its input size (for the even
            4x4 kernel PyTorch pads one more row/column at the bottom/right), so the 13 x 18
            field becomes 13x18 -> pool 6x9 -> 6x9 -> pool 3x4 and ``h = 64 * 3 * 4 = 768``;
            ``"valid"`` uses no padding (13x18 -> 10x15 -> 5x7 -> 2x4 -> 1x2, ``h = 128``).
        feature_dim: size of the shear feature (paper: 128).
        shear_shape: ``(C, H, W)`` of the shear input.

    ``pool`` and ``padding`` apply to ``"cnn"`` and ``"coord"``; ``"keypoints"`` always pads
    ``"same"`` and never pools (the softmax needs the full-resolution maps).
    """

    kind: str = "cnn"
    channels: tuple[int, ...] = (16, 64)
    kernel_size: int = 4
    pool: int = 2
    padding: str = "same"
    feature_dim: int = 128
    shear_shape: tuple[int, int, int] = SHEAR_SHAPE

    def __post_init__(self) -> None:
        if self.kind not in ENCODER_KINDS:
            raise ValueError(
                f"EncoderConfig.kind must be one of {ENCODER_KINDS}, got {self.kind!r}"
            )
        object.__setattr__(self, "channels", tuple(int(c) for c in self.channels))
        object.__setattr__(self, "shear_shape", tuple(int(s) for s in self.shear_shape))
        if not self.channels or any(c < 1 for c in self.channels):
            raise ValueError(f"EncoderConfig.channels must be positive ints, got {self.channels}")
        if len(self.shear_shape) != 3 or any(s < 1 for s in self.shear_shape):
            raise ValueError(f"EncoderConfig.shear_shape must be (C, H, W), got {self.shear_shape}")
        if self.padding not in ("same", "valid"):
            raise ValueError(
                f"EncoderConfig.padding must be 'same' or 'valid', got {self.padding!r}"
            )
        _check_positive(self, "kernel_size", "pool", "feature_dim")


@dataclass(frozen=True)
class UnetConfig:
    """Conditional 1D temporal U-Net (Diffusion Policy's ``ConditionalUnet1D``).

    Args:
        down_dims: channels per resolution level; the temporal length halves between levels,
            so the action horizon must be divisible by ``2 ** (len(down_dims) - 1)``.
        kernel_size: temporal convolution kernel size (odd).
        n_groups: GroupNorm groups; must divide every entry of ``down_dims``.
        diffusion_step_embed_dim: size of the sinusoidal diffusion-step embedding.
    """

    down_dims: tuple[int, ...] = (64, 128)
    kernel_size: int = 3
    n_groups: int = 8
    diffusion_step_embed_dim: int = 32

    def __post_init__(self) -> None:
        object.__setattr__(self, "down_dims", tuple(int(d) for d in self.down_dims))
        if not self.down_dims or any(d < 1 for d in self.down_dims):
            raise ValueError(f"UnetConfig.down_dims must be positive ints, got {self.down_dims}")
        _check_positive(self, "kernel_size", "n_groups", "diffusion_step_embed_dim")
        if self.kernel_size % 2 != 1:
            raise ValueError(f"UnetConfig.kernel_size must be odd, got {self.kernel_size}")
        bad = [d for d in self.down_dims if d % self.n_groups]
        if bad:
            raise ValueError(f"UnetConfig.n_groups={self.n_groups} must divide down_dims {bad}")
        if self.diffusion_step_embed_dim % 2:
            raise ValueError(
                "UnetConfig.diffusion_step_embed_dim must be even, got "
                f"{self.diffusion_step_embed_dim}"
            )


@dataclass(frozen=True)
class NoiseConfig:
    """Noise schedule and sampler.

    Args:
        num_train_timesteps: ``K``, forward diffusion steps of the training schedule.
        inference_scale: ``c``; DDIM samples with ``K / c`` reverse steps (must divide ``K``).
        eta: DDIM ``eta`` (0 = deterministic DDIM given the initial noise, 1 = DDPM-like).
        beta_schedule: diffusers schedule name; ``"squaredcos_cap_v2"`` is the cosine schedule
            of Nichol & Dhariwal (2021).
        clip_sample: clip the predicted clean sample to ``[-1, 1]`` during sampling. Valid here
            because every action channel lies in ``[-1, 1]``: normalised translations by
            construction and raw rotation-matrix columns as unit vectors.
        prediction_type: what the network predicts; the paper's loss is on the noise.
        sample_noise: initial noise of the chunks the step-level ``predict`` samples when its
            caller does not say (``deterministic=None``): ``"fixed"`` draws every chunk from
            the same seeded noise, so the policy is a deterministic function of its
            observation; ``"fresh"`` draws new noise per chunk (Diffusion Policy's sampling);
            ``"correlated"`` draws each env's chunk noise as a first-order autoregressive
            process, ``x_k = rho x_{k-1} + sqrt(1 - rho^2) e_k`` with ``rho =
            noise_correlation`` and fresh ``e_k`` (still standard normal at every chunk, so
            each chunk is a proper sample), which keeps consecutive chunks close without
            freezing the policy. Measured on PegInsertion (quick preset, 20 demos, tactile
            in-hand input, object frame; ``benchmarks/README.md``): "fixed" stalls at the
            mouth of the hole on every seed -- the demonstrations dwell there while they line
            up, and a deterministic policy has that dwell as a fixed point -- while "fresh"
            and "correlated" insert; "fresh" jumps between modes at every chunk (jitter of
            executed commands about 2 mm RMS), which :attr:`PolicyConfig.blend_steps` and
            "correlated" noise reduce.
        noise_correlation: ``rho`` of ``"correlated"`` sampling, in ``[0, 1)``.
    """

    num_train_timesteps: int = 100
    inference_scale: int = 10
    eta: float = 0.0
    beta_schedule: str = "squaredcos_cap_v2"
    clip_sample: bool = True
    prediction_type: str = "epsilon"
    sample_noise: str = "fixed"
    noise_correlation: float = 0.9

    def __post_init__(self) -> None:
        _check_positive(self, "num_train_timesteps", "inference_scale")
        if self.sample_noise not in SAMPLE_NOISE_MODES:
            raise ValueError(
                f"NoiseConfig.sample_noise must be one of {SAMPLE_NOISE_MODES}, got "
                f"{self.sample_noise!r}"
            )
        if not 0.0 <= float(self.noise_correlation) < 1.0:
            raise ValueError(
                f"NoiseConfig.noise_correlation must be in [0, 1), got {self.noise_correlation!r}"
            )
        if self.num_train_timesteps % self.inference_scale:
            raise ValueError(
                f"NoiseConfig.inference_scale={self.inference_scale} must divide "
                f"num_train_timesteps={self.num_train_timesteps}"
            )
        if not 0.0 <= self.eta <= 1.0:
            raise ValueError(f"NoiseConfig.eta must be in [0, 1], got {self.eta}")
        if self.prediction_type not in ("epsilon", "sample"):
            raise ValueError(
                f"NoiseConfig.prediction_type must be 'epsilon' or 'sample', "
                f"got {self.prediction_type!r}"
            )

    @property
    def num_inference_steps(self) -> int:
        """``K / c``, the DDIM reverse steps."""
        return self.num_train_timesteps // self.inference_scale


@dataclass(frozen=True)
class PolicyConfig:
    """Everything a trained policy needs to rebuild its network.

    Args:
        horizon: ``H_a``, poses per predicted chunk (paper: 8).
        n_action_steps: ``H_e``, poses executed per prediction (paper: 4).
        action_dim: pose9.
        proprio_dim: pose9 of the measured ``T_st``.
        orthonormalize_actions: Gram-Schmidt the rotation columns of returned actions so each
            is an exact pose9 (the raw sample is only approximately orthonormal).
        n_obs_steps: ``T_o``, observation horizon: the features of the last ``T_o`` steps are
            concatenated into the conditioning (Diffusion Policy uses 2; the paper 1). At an
            episode start the first observation stands in for the missing earlier ones.
        inhand_input: in-hand pose ``(y, z, theta)`` of the object in the grasp as a third
            observation part next to shear and proprioception: ``"none"`` (the paper's
            baseline), ``"ihp"`` (the project's tactile in-hand pose estimator, run causally on
            the gel images; the policy needs the estimator, see
            :meth:`~gromp_policies.diffusion.policy.DiffusionPolicy.set_inhand`) or
            ``"oracle"`` (the simulator's ground truth ``info["T_to"]``; an upper bound, only
            ever reported as an arm labelled oracle).
        action_frame: the frame of the poses the network sees and predicts. ``"tool"`` (the
            paper): proprio and actions are the tool pose ``T_st``. ``"object"``: both are the
            pose of the held object, ``T_so = T_st · T_to(y, z, theta)`` with ``T_to`` built
            from the in-hand input of the same step
            (:func:`~gromp_envs.geometry.inhand_se2_to_matrix`); a predicted object chunk is
            mapped back to tool commands with the in-hand input of the decision step,
            ``a_tool = a_obj · T_to^-1``. The assembled pose is fixed in the world while the
            grasp varies from demonstration to demonstration (on PegInsertion the final tool
            y spreads 1.9 mm across 30 demos, the final object y 0.004 mm), so in the object
            frame the lateral target is one point, and the grasp-dependent part is the
            analytic change of frame rather than something to learn from 20 demos. Needs an
            in-hand input (``inhand_input`` ``"ihp"`` or ``"oracle"``); the returned actions
            are tool poses either way.
        blend_steps: how many of the first executed poses of a new chunk are blended with the
            previous chunk's prediction for the same steps (its unexecuted tail), linearly from
            mostly old to mostly new, ``a_k = (1 - w_k) old_k + w_k new_k`` with
            ``w_k = (k + 1) / (blend_steps + 1)`` (rotation columns re-orthonormalised): a
            two-chunk form of ACT's temporal ensembling (Zhao et al., 2023) that hides the jump
            between chunks sampled from fresh noise at no extra sampling cost. 0 (the paper)
            executes each chunk as sampled; at most ``horizon - n_action_steps``. Blending
            acts on the chunks after ``DiffusionPolicy.chunk_hook`` (e.g. GrOMP's projection),
            and :meth:`~gromp_policies.diffusion.policy.DiffusionPolicy.set_queue` or an
            episode start leaves nothing to blend with.
        encoder, unet, noise: sub-configs.
    """

    horizon: int = 8
    n_action_steps: int = 4
    action_dim: int = POSE_DIM
    proprio_dim: int = POSE_DIM
    orthonormalize_actions: bool = True
    n_obs_steps: int = 1
    inhand_input: str = "none"
    action_frame: str = "tool"
    blend_steps: int = 0
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    unet: UnetConfig = field(default_factory=UnetConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)

    def __post_init__(self) -> None:
        _check_positive(self, "horizon", "n_action_steps", "action_dim", "proprio_dim")
        _check_positive(self, "n_obs_steps")
        if self.inhand_input not in INHAND_INPUTS:
            raise ValueError(
                f"PolicyConfig.inhand_input must be one of {INHAND_INPUTS}, got "
                f"{self.inhand_input!r}"
            )
        if self.action_frame not in ACTION_FRAMES:
            raise ValueError(
                f"PolicyConfig.action_frame must be one of {ACTION_FRAMES}, got "
                f"{self.action_frame!r}"
            )
        if self.action_frame == "object" and self.inhand_input == "none":
            raise ValueError(
                "PolicyConfig.action_frame='object' needs an in-hand pose input (inhand_input "
                "'ihp' or 'oracle'): the object pose is the tool pose times the in-hand pose"
            )
        if (
            not isinstance(self.blend_steps, int)
            or isinstance(self.blend_steps, bool)
            or not 0 <= self.blend_steps <= max(self.horizon - self.n_action_steps, 0)
        ):
            raise ValueError(
                f"PolicyConfig.blend_steps must be an int in 0..horizon - n_action_steps "
                f"({self.horizon - self.n_action_steps}), got {self.blend_steps!r}"
            )
        if self.n_action_steps > self.horizon:
            raise ValueError(
                f"PolicyConfig.n_action_steps={self.n_action_steps} exceeds horizon={self.horizon}"
            )
        factor = 2 ** (len(self.unet.down_dims) - 1)
        if self.horizon % factor:
            raise ValueError(
                f"PolicyConfig.horizon={self.horizon} must be divisible by {factor} "
                f"(2 ** (len(unet.down_dims) - 1))"
            )
        if self.action_dim != POSE_DIM or self.proprio_dim != POSE_DIM:
            raise ValueError("action_dim and proprio_dim must be 9 (pose9)")

    @property
    def inhand_dim(self) -> int:
        """Size of the in-hand pose input per step (0 without one)."""
        return 0 if self.inhand_input == "none" else INHAND_DIM

    @property
    def step_feature_dim(self) -> int:
        """Size of one step's ``VF(shear) (+) proprio (+) inhand``."""
        return self.encoder.feature_dim + self.proprio_dim + self.inhand_dim

    @property
    def obs_feature_dim(self) -> int:
        """Size of the conditioning ``O``: ``n_obs_steps`` step features concatenated."""
        return self.n_obs_steps * self.step_feature_dim


@dataclass(frozen=True)
class DataConfig:
    """Demonstration processing (paper, "Demonstration Processing").

    Args:
        pairs_per_episode: ``H_E``, (observation, chunk) pairs sampled per episode (64).
        augment_copies: copies of every pair in the dataset (8); see ``clean_first_copy``.
        shear_noise_std: std of the Gaussian noise added to the *normalised* shear field (0.1).
        clean_first_copy: keep copy 0 of each pair noise-free (the other copies are noisy), so
            the clean observations seen at test time are in the training set too.
        val_ratio: fraction of *episodes* held out for validation (20 %).
        normalize_rotations: also map the rotation-column channels of proprio and actions to
            ``(-1, 1)`` by their range. Default off, as the paper (and Diffusion Policy's advice
            for 6D rotations): they stay raw unit-vector components.
    """

    pairs_per_episode: int = 64
    augment_copies: int = 8
    shear_noise_std: float = 0.1
    clean_first_copy: bool = True
    val_ratio: float = 0.2
    normalize_rotations: bool = False

    def __post_init__(self) -> None:
        _check_positive(self, "pairs_per_episode", "augment_copies")
        if self.shear_noise_std < 0:
            raise ValueError(f"DataConfig.shear_noise_std must be >= 0, got {self.shear_noise_std}")
        if not 0.0 <= self.val_ratio < 1.0:
            raise ValueError(f"DataConfig.val_ratio must be in [0, 1), got {self.val_ratio}")


@dataclass(frozen=True)
class TrainConfig:
    """Training loop.

    Args:
        num_steps: gradient steps.
        batch_size: samples per step.
        lr: peak learning rate of AdamW.
        weight_decay: AdamW weight decay.
        betas: AdamW betas.
        warmup_steps: linear warmup, then cosine decay to 0 at ``num_steps``.
        ema_power, ema_max_decay: EMA warmup ``decay = 1 - (1 + step) ** -power`` capped at
            ``ema_max_decay`` (as in Diffusion Policy); the EMA weights are the ones evaluated
            and deployed.
        val_every: steps between validation passes (and the final step always validates).
        select: which EMA weights are deployed. ``"action_error"`` (default): the validation
            pass with the lowest held-out *action* error (chunks sampled with fixed noise on
            the clean validation observations against the demonstrations' action chunks,
            position in mm plus rotation in degrees); ``"final"``: the EMA after the last step;
            ``"val_loss"``: the lowest validation diffusion loss (the paper's rule; on a few
            demonstrations the denoiser overfits long before the sampled actions stop
            improving, so this deploys an early, noisy model). Without validation episodes
            (``val_ratio=0`` or one demonstration) every rule deploys the final EMA.
        checkpoint_every: steps between resumable checkpoints when an ``out_dir`` is given.
        seed: seeds the split, the noise augmentation, batches and the diffusion noise.
        num_threads: torch CPU threads during training (``None`` leaves torch's setting alone;
            the previous setting is restored afterwards).
        device: torch device string.
        progress: show a tqdm progress bar.
    """

    num_steps: int = 3000
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 1e-6
    betas: tuple[float, float] = (0.95, 0.999)
    warmup_steps: int = 100
    ema_power: float = 0.75
    ema_max_decay: float = 0.9999
    val_every: int = 250
    select: str = "action_error"
    checkpoint_every: int = 500
    seed: int = 0
    num_threads: int | None = None
    device: str = "cpu"
    progress: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "betas", tuple(float(b) for b in self.betas))
        _check_positive(self, "num_steps", "batch_size", "val_every", "checkpoint_every")
        if self.select not in SELECT_RULES:
            raise ValueError(
                f"TrainConfig.select must be one of {SELECT_RULES}, got {self.select!r}"
            )
        if self.warmup_steps < 0:
            raise ValueError(f"TrainConfig.warmup_steps must be >= 0, got {self.warmup_steps}")
        if self.num_threads is not None and (
            isinstance(self.num_threads, bool)
            or not isinstance(self.num_threads, int)
            or self.num_threads < 1
        ):
            raise ValueError(
                f"TrainConfig.num_threads must be an int >= 1 or None, got {self.num_threads!r}"
            )
        if self.lr <= 0:
            raise ValueError(f"TrainConfig.lr must be > 0, got {self.lr}")
        if not 0.0 < self.ema_max_decay < 1.0:
            raise ValueError(
                f"TrainConfig.ema_max_decay must be in (0, 1), got {self.ema_max_decay}"
            )
