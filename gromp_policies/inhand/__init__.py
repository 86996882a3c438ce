"""Tactile in-hand pose estimator (IHP): a convolutional VAE + MLP on both gel images.

Importing this package imports torch. Typical use::

    from gromp_policies.inhand import InHandPoseEstimator, train_ihp, load_inhand_dataset

    result = train_ihp(load_inhand_dataset("datasets/gromp/inhand/peg-insertion-v0.npz"))
    est = result.estimator                 # or InHandPoseEstimator.load("outputs/ihp")
    y, z, theta = est.predict(obs["tactile_rgb"])
    T_to = est(obs, info)                  # callable for GrOMPWrapper(env, manifold, inhand=est)
"""

from gromp_policies.inhand.config import IHP_FORMAT_VERSION, IHPConfig
from gromp_policies.inhand.dataset import (
    InHandDataset,
    TargetNormalizer,
    concatenate,
    load_inhand_dataset,
    preprocess_tactile,
)
from gromp_policies.inhand.estimator import InHandPoseEstimator, mean_nominal, nominal_from_T_to
from gromp_policies.inhand.model import IHPNet, ihp_loss
from gromp_policies.inhand.train import TrainResult, evaluate, pose_errors, train_ihp

__all__ = [
    "IHP_FORMAT_VERSION",
    "IHPConfig",
    "IHPNet",
    "InHandDataset",
    "InHandPoseEstimator",
    "TargetNormalizer",
    "TrainResult",
    "concatenate",
    "evaluate",
    "ihp_loss",
    "load_inhand_dataset",
    "mean_nominal",
    "nominal_from_T_to",
    "pose_errors",
    "preprocess_tactile",
    "train_ihp",
]
