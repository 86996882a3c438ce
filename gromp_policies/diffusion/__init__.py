"""Diffusion Policy baseline (Chi et al., 2023) with the paper's tactile observation encoding.

Importing this subpackage imports torch (the rest of ``gromp_policies`` does not).

Main entry points::

    from gromp_policies.diffusion import DiffusionPolicy, get_profile, train_policy

    policy = train_policy(episodes, get_profile("quick"), out_dir="runs/peg")
    action, _ = policy.predict(obs)              # one pose9 per env step (queue of 4)
    chunk = policy.predict_chunk(obs)            # (8, 9) predicted pose targets
    policy = DiffusionPolicy.load("runs/peg/policy")

Command line: ``python -m gromp_policies.diffusion.train --dataset ... --out ... --profile quick``.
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
from .encoder import ObservationEncoder, ShearEncoder
from .model import ConditionalUnet1D
from .normalizer import ChannelNormalizer, PolicyNormalizer
from .policy import FORMAT_VERSION, DiffusionPolicy


def __getattr__(name: str):
    # ``train_policy`` is imported lazily so that ``python -m gromp_policies.diffusion.train``
    # does not find its own module already imported by the package.
    if name == "train_policy":
        from .train import train_policy

        return train_policy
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
    "PolicyNormalizer",
    "ShearEncoder",
    "TrainConfig",
    "UnetConfig",
    "get_profile",
    "split_episodes",
    "train_policy",
]
