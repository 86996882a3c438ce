"""Typed configuration of the Diffusion Policy baseline, with ``quick`` and ``paper`` presets.

The configuration is split the way the original Diffusion Policy splits it:

- :class:`EncoderConfig` — the shear-field CNN (the paper's ``VF encoder`` table).
- :class:`UnetConfig` — the noise-prediction network, a 1D temporal CNN U-Net with FiLM.
- :class:`NoiseConfig` — the cosine noise schedule (``K`` forward steps) and DDIM sampling
  (``K / c`` reverse steps, ``eta``).
- :class:`PolicyConfig` — shapes (horizon 8, 4 executed actions, pose9 actions) plus the three
  above. This is what a saved policy stores.
- :class:`DataConfig` — demonstration processing (64 pairs per episode, 8x augmentation with
  ``N(0, 0.1)`` noise on the normalised shear field, 80:20 split by episode).
- :class:`TrainConfig` — optimiser, cosine LR with warmup, EMA, validation and checkpointing.
- :class:`DiffusionConfig` — all of it; :func:`get_profile` returns a preset.

Presets:

- ``quick``: CPU-sized network (two levels, ``down_dims=(64, 128)``, kernel 3) that trains on 10
  demonstrations in minutes on a laptop CPU and samples a chunk (10 DDIM steps) in about 15 ms
  on one core.
- ``paper``: the Diffusion Policy network size (``down_dims=(256, 512, 1024)``, kernel 5,
  step embedding 128) with a GPU-sized training budget.
- ``tiny``: a miniature network and dataset for tests.

Everything here is plain Python (no torch import), so configs can be built and serialised
without touching the network code.

The six section classes are defined in :mod:`~gromp_policies.diffusion.config_sections`; this
module holds :class:`DiffusionConfig`, the rebuilding of configs from plain dicts, the presets,
and re-exports the sections with their lists of allowed values.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from .config_sections import (  # noqa: F401 (re-exported: the sections and their choice lists)
    ACTION_FRAMES,
    ENCODER_KINDS,
    INHAND_DIM,
    INHAND_INPUTS,
    POSE_DIM,
    SAMPLE_NOISE_MODES,
    SELECT_RULES,
    SHEAR_SHAPE,
    DataConfig,
    EncoderConfig,
    NoiseConfig,
    PolicyConfig,
    TrainConfig,
    UnetConfig,
)


@dataclass(frozen=True)
class DiffusionConfig:
    """Full configuration: policy (saved with the weights), data processing and training."""

    policy: PolicyConfig = field(default_factory=PolicyConfig)
    data: DataConfig = field(default_factory=DataConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def replace(self, **changes: Any) -> DiffusionConfig:
        """Copy with top-level sections replaced, e.g. ``cfg.replace(train=...)``."""
        return dataclasses.replace(self, **changes)

    def with_train(self, **changes: Any) -> DiffusionConfig:
        """Copy with some :class:`TrainConfig` fields changed (``None`` values ignored)."""
        changes = {k: v for k, v in changes.items() if v is not None}
        return dataclasses.replace(self, train=dataclasses.replace(self.train, **changes))

    def with_policy(self, **changes: Any) -> DiffusionConfig:
        """Copy with some :class:`PolicyConfig` fields changed (``None`` values ignored)."""
        changes = {k: v for k, v in changes.items() if v is not None}
        return dataclasses.replace(self, policy=dataclasses.replace(self.policy, **changes))

    def with_obs(
        self,
        *,
        n_obs_steps: int | None = None,
        inhand_input: str | None = None,
        encoder: str | None = None,
        action_frame: str | None = None,
    ) -> DiffusionConfig:
        """Copy with the observation options changed (``None`` keeps the current value):
        observation horizon, in-hand pose input, shear encoder kind and the frame of the
        poses (:attr:`PolicyConfig.action_frame`)."""
        cfg = self.with_policy(
            n_obs_steps=n_obs_steps, inhand_input=inhand_input, action_frame=action_frame
        )
        if encoder is not None:
            enc = dataclasses.replace(cfg.policy.encoder, kind=encoder)
            cfg = cfg.with_policy(encoder=enc)
        return cfg

    def updated(self, changes: dict[str, Any]) -> DiffusionConfig:
        """Copy with fields changed by dotted path, e.g.
        ``cfg.updated({"data.normalize_rotations": True, "policy.noise.eta": 0.5})``.

        Raises:
            ValueError: on an unknown section or field (the message lists the valid names).
        """
        d = self.to_dict()
        for path, value in changes.items():
            *parents, leaf = path.split(".")
            node = d
            for name in parents:
                if (
                    not isinstance(node, dict)
                    or name not in node
                    or not isinstance(node[name], dict)
                ):
                    raise ValueError(f"unknown config section {path!r}")
                node = node[name]
            if leaf not in node:
                raise ValueError(f"unknown config field {path!r}; fields here: {sorted(node)}")
            node[leaf] = value
        return DiffusionConfig.from_dict(d)

    @property
    def n_obs_steps(self) -> int:
        """Observation horizon (:attr:`PolicyConfig.n_obs_steps`)."""
        return self.policy.n_obs_steps

    @property
    def inhand_input(self) -> str:
        """In-hand pose input (:attr:`PolicyConfig.inhand_input`)."""
        return self.policy.inhand_input

    @property
    def encoder(self) -> str:
        """Shear encoder kind (:attr:`EncoderConfig.kind`)."""
        return self.policy.encoder.kind

    @property
    def action_frame(self) -> str:
        """Frame of the observed and predicted poses (:attr:`PolicyConfig.action_frame`)."""
        return self.policy.action_frame

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def preset(
        cls,
        name: str,
        *,
        n_obs_steps: int | None = None,
        inhand_input: str | None = None,
        encoder: str | None = None,
        action_frame: str | None = None,
        **train_overrides: Any,
    ) -> DiffusionConfig:
        """The preset ``name`` with observation options and some :class:`TrainConfig` fields
        changed, e.g. ``DiffusionConfig.preset("quick", inhand_input="ihp", seed=3)`` (``None``
        values ignored)."""
        cfg = get_profile(name).with_obs(
            n_obs_steps=n_obs_steps,
            inhand_input=inhand_input,
            encoder=encoder,
            action_frame=action_frame,
        )
        return cfg.with_train(**train_overrides)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DiffusionConfig:
        return cls(
            policy=policy_config_from_dict(d.get("policy", {})),
            data=_build(DataConfig, d.get("data", {})),
            train=_build(TrainConfig, d.get("train", {})),
        )


def _build(cls: type, d: dict[str, Any]) -> Any:
    if not isinstance(d, dict):
        raise TypeError(f"{cls.__name__} section must be a dict, got {type(d).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise ValueError(f"unknown {cls.__name__} field(s): {unknown}")
    return cls(**d)


def policy_config_from_dict(d: dict[str, Any]) -> PolicyConfig:
    """Rebuild a :class:`PolicyConfig` from ``dataclasses.asdict`` output (e.g. JSON)."""
    d = dict(d)
    sub = {
        "encoder": _build(EncoderConfig, d.pop("encoder", {})),
        "unet": _build(UnetConfig, d.pop("unet", {})),
        "noise": _build(NoiseConfig, d.pop("noise", {})),
    }
    return _build(PolicyConfig, {**d, **sub})


def quick() -> DiffusionConfig:
    """CPU preset: small U-Net, 100 forward / 10 DDIM steps, 4,000 training steps of 64 chunks
    (385-411 s of CPU time on one thread for 20 demonstrations with other jobs beside it,
    where the earlier 128-chunk batch took 619-676 s); rotation channels normalised by
    their range (``DataConfig.normalize_rotations``); chunks sampled from fresh noise and
    blended over the four executed steps (``blend_steps=4``).

    Chosen by ``python -m benchmarks.dp_quality`` on PegInsertion (20 demos, tactile in-hand
    input, object frame; seeds 500-539): 2,000 steps with fixed noise 0/20 (it stalls at the
    mouth of the hole), with fresh noise 18/20 but 2.1 mm RMS jitter; 4,000 steps with fresh
    noise 16/20 and 1.2 mm, with fresh noise and ``blend_steps=4`` 28/40 and 0.80 mm. The
    batch was then halved from 128 to 64 chunks: over two training seeds, on the same 40
    trial seeds each (flow shear), 69/80 either way (4 : 4 discordant pairs) at 0.6 of the
    CPU time, with the same jitter (0.43 / 0.45 mm RMS against 0.41); 2,000 steps instead
    lose the offline fit (held-out chunk error 3.9-4.2 mm against the 4.0 mm of repeating the
    current pose) and double the jitter, 32 chunks keep success (34/40, one training seed)
    but not the offline fit (3.9 mm). ``benchmarks/README.md``, "Diffusion Policy quality".
    """
    return DiffusionConfig(
        policy=PolicyConfig(
            blend_steps=4,
            unet=UnetConfig(down_dims=(64, 128), kernel_size=3, diffusion_step_embed_dim=32),
            noise=NoiseConfig(num_train_timesteps=100, inference_scale=10, sample_noise="fresh"),
        ),
        data=DataConfig(normalize_rotations=True),
        train=TrainConfig(num_steps=4000, batch_size=64, lr=1e-3, warmup_steps=100, val_every=250),
    )


def paper() -> DiffusionConfig:
    """GPU preset: Diffusion Policy's U-Net size (256/512/1024, kernel 5, step embedding 128)
    and the paper's data processing (rotation columns raw).

    65 M parameters; one training step (256 chunks, forward + backward) is 231 GFLOP, so the
    20,000 steps are 4.6 PFLOP. It trains on ``device="cuda"`` (callers fall back to the CPU
    when no GPU is present: about 6 s of CPU time per step on one core, some 30 hours). The GPU
    time has not been measured in this project yet; from the FLOP count expect on the order of
    10-30 minutes on one current data-centre GPU (``python -m benchmarks.train_time --profile
    paper --device cuda --steps 200`` measures it). Nothing is downloaded: the network, the
    schedulers and the data all come from this package and the local datasets.
    """
    return DiffusionConfig(
        policy=PolicyConfig(
            unet=UnetConfig(
                down_dims=(256, 512, 1024), kernel_size=5, diffusion_step_embed_dim=128
            ),
            # Diffusion Policy's sampling: fresh noise per chunk (fixed noise stalls, see quick)
            noise=NoiseConfig(num_train_timesteps=100, inference_scale=10, sample_noise="fresh"),
        ),
        train=TrainConfig(
            num_steps=20000,
            batch_size=256,
            lr=1e-4,
            weight_decay=1e-6,
            warmup_steps=500,
            val_every=1000,
            checkpoint_every=2000,
            device="cuda",
        ),
    )


def tiny() -> DiffusionConfig:
    """Test preset: a miniature network and dataset (seconds on one core, no quality)."""
    return DiffusionConfig(
        policy=PolicyConfig(
            encoder=EncoderConfig(channels=(4, 8), feature_dim=16),
            unet=UnetConfig(down_dims=(16, 32), n_groups=4, diffusion_step_embed_dim=8),
            noise=NoiseConfig(num_train_timesteps=20, inference_scale=4),
        ),
        data=DataConfig(pairs_per_episode=16, augment_copies=2),
        train=TrainConfig(
            num_steps=50, batch_size=32, warmup_steps=5, val_every=25, progress=False
        ),
    )


PROFILES = {"quick": quick, "paper": paper, "tiny": tiny}


def get_profile(name: str) -> DiffusionConfig:
    """The preset ``"quick"``, ``"paper"`` or ``"tiny"``.

    Raises:
        ValueError: on an unknown name.
    """
    if name not in PROFILES:
        raise ValueError(f"unknown profile {name!r}; choose from {sorted(PROFILES)}")
    return PROFILES[name]()
