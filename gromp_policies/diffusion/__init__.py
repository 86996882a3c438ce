"""Diffusion Policy baseline (Chi et al., 2023) with the paper's tactile observation encoding.

Importing this subpackage imports torch (the rest of ``gromp_policies`` does not).

Main entry points::

    from gromp_policies.diffusion import DiffusionConfig, DiffusionPolicy, train_policy

    policy = train_policy(episodes, DiffusionConfig.preset("quick"), out_dir="runs/peg")
    policy.check_env(env)                        # refuses another task / tactile mode / obs keys
    action, _ = policy.predict(obs)              # one pose9 per env step (queue of 4)
    chunk = policy.predict_chunk(obs)            # (8, 9) predicted pose targets
    policy = DiffusionPolicy.load("runs/peg/policy")

    # with the tactile in-hand pose estimate as an extra input
    cfg = DiffusionConfig.preset("quick", inhand_input="ihp")
    policy = train_policy(episodes_with_rgb, cfg, inhand=estimator, identity=identity)
    policy = DiffusionPolicy.load("runs/peg/policy", inhand=estimator)

Command line: ``python -m gromp_policies.diffusion.train --dataset ... --out ... --profile quick``;
the quality benchmark is ``python -m benchmarks.dp_quality``.
"""

from .config import (
    DataConfig,
    DiffusionConfig,
    EncoderConfig,
    NoiseConfig,
    PolicyConfig,
    TrainConfig,
    UnetConfig,
    get_profile,
)
from .dataset import ChunkDataset, split_episodes
from .encoder import ObservationEncoder, ShearEncoder, SpatialSoftmax
from .inhand_input import inhand_inputs, with_inhand_inputs
from .metrics import chunk_errors, command_jitter, sample_spread, step_lengths
from .model import ConditionalUnet1D
from .normalizer import ChannelNormalizer, PolicyNormalizer
from .policy import FORMAT_VERSION, DiffusionPolicy, PolicyIdentity


def __getattr__(name: str):
    # ``train_policy`` is imported lazily so that ``python -m gromp_policies.diffusion.train``
    # does not find its own module already imported by the package.
    if name in ("train_policy", "identity_from_dataset"):
        from . import train

        return getattr(train, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "FORMAT_VERSION",
    "ChannelNormalizer",
    "ChunkDataset",
    "ConditionalUnet1D",
    "DataConfig",
    "DiffusionConfig",
    "DiffusionPolicy",
    "EncoderConfig",
    "NoiseConfig",
    "ObservationEncoder",
    "PolicyConfig",
    "PolicyIdentity",
    "PolicyNormalizer",
    "ShearEncoder",
    "SpatialSoftmax",
    "TrainConfig",
    "UnetConfig",
    "chunk_errors",
    "command_jitter",
    "get_profile",
    "identity_from_dataset",
    "inhand_inputs",
    "sample_spread",
    "split_episodes",
    "step_lengths",
    "train_policy",
    "with_inhand_inputs",
]
