"""Tactile in-hand pose estimator (IHP) on both gel images, with a temporal slip filter.

Two networks: the paper's convolutional VAE + MLP (``IHPConfig(model="vae")``, the reference)
and a convolutional regressor with a per-estimate uncertainty on the despeckled gel images and
the shear field (``model="cnn"``). Either runs inside :class:`InHandPoseEstimator`, which
filters the estimates of an episode (:mod:`gromp_policies.inhand.filter`).

Importing this package imports torch. Typical use::

    from gromp_policies.inhand import InHandPoseEstimator, train_ihp, load_inhand_dataset

    result = train_ihp(load_inhand_dataset("outputs/inhand/peg/train-session.npz"))
    est = result.estimator                 # or InHandPoseEstimator.load("outputs/ihp")
    y, z, theta = est.predict(obs["tactile_rgb"], obs["shear"])   # one frame, no filter
    est.reset()                            # new episode (GrOMPWrapper.reset does it)
    T_to = est(obs, info)                  # filtered; callable for GrOMPWrapper(..., inhand=est)
    std = est.last_std                     # (3,) uncertainty of that estimate
    se2, std = est.estimate_episode(episode["observations"])  # a recorded episode, causally

Frames for training and testing come from :mod:`gromp_policies.inhand.rollouts` (handling
sessions and policy rollouts labelled by the simulator); ``python -m benchmarks.inhand_eval``
runs the whole path.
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

#: Names of :mod:`gromp_policies.inhand.train`, imported on first use so that
#: ``python -m gromp_policies.inhand.train`` does not find its own module already imported.
_TRAIN_NAMES = ("TrainResult", "evaluate", "pose_errors", "train_ihp")


def __getattr__(name: str):
    if name in _TRAIN_NAMES:
        from gromp_policies.inhand import train

        return getattr(train, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
