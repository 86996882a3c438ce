"""How far the in-hand pose estimates are from the truth, frame by frame and filtered.

These are the scores the training loop (:mod:`gromp_policies.inhand.train`), the filter
calibration (:mod:`gromp_policies.inhand.calibration`) and the benchmarks compare estimators
by: mean absolute errors of ``(y, z, theta[, spin])`` (:func:`pose_errors`), the ground truth of
an estimator's coordinates for a dataset (:func:`targets`), and the causal filtered estimates of
the dataset's frame sequences run as the estimator runs online (:func:`filtered_estimates`,
:func:`sequence_errors`), with the shear-derived motion (:func:`sequence_motion`) and the reset
prior (:func:`reset_prior`) that the filter reads.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_policies.inhand.dataset import InHandDataset
from gromp_policies.inhand.estimator import InHandPoseEstimator
from gromp_policies.inhand.filter import FilterParams, run_filter
from gromp_policies.inhand.nominal import spin_from_T_to


def pose_errors(pred: ArrayLike, target: ArrayLike) -> dict[str, float]:
    """Mean absolute errors of ``(N, 3)`` ``(y, z, theta)`` (or ``(N, 4)`` with the spin)
    predictions.

    Returns:
        ``mae_y_mm``, ``mae_z_mm``, ``mae_theta_deg``, ``mae_trans_mm`` (mean Euclidean
        in-plane position error) and, for 4 coordinates, ``mae_spin_deg``.
    """
    pred = np.asarray(pred, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if pred.shape != target.shape or pred.ndim != 2 or pred.shape[1] not in (3, 4):
        raise ValueError(
            f"pred and target must both be (N, 3) or (N, 4), got {pred.shape}, {target.shape}"
        )
    err = pred - target
    err[:, 2:] = (err[:, 2:] + math.pi) % (2 * math.pi) - math.pi
    out = {
        "mae_y_mm": float(np.abs(err[:, 0]).mean() * 1e3),
        "mae_z_mm": float(np.abs(err[:, 1]).mean() * 1e3),
        "mae_theta_deg": float(np.rad2deg(np.abs(err[:, 2]).mean())),
        "mae_trans_mm": float(np.linalg.norm(err[:, :2], axis=1).mean() * 1e3),
    }
    if pred.shape[1] == 4:
        out["mae_spin_deg"] = float(np.rad2deg(np.abs(err[:, 3]).mean()))
    return out


def targets(estimator: InHandPoseEstimator, dataset: InHandDataset) -> NDArray[np.float64]:
    """The ground truth of ``estimator``'s coordinates for every frame of ``dataset``:
    ``se2`` ``(N, 3)``, plus the spin about tool z relative to the estimator's ``T_nominal``
    (:func:`~gromp_policies.inhand.estimator.spin_from_T_to`) for an estimator with the spin."""
    return targets_for(dataset, estimator.dims, estimator.T_nominal)


def targets_for(dataset: InHandDataset, dims: int, T_nominal: ArrayLike | None) -> NDArray:
    """:func:`targets` for ``dims`` coordinates and a nominal ``T_nominal`` of the caller's
    choice (no estimator needed: the training loop scores a network before it is one)."""
    if dims == 3:
        return dataset.se2
    if dataset.T_to is None:
        raise ValueError("estimating the spin needs the frames' full in-hand pose T_to")
    return np.concatenate([dataset.se2, spin_from_T_to(dataset.T_to, T_nominal)[:, None]], 1)


def evaluate(estimator: InHandPoseEstimator, dataset: InHandDataset) -> dict[str, float]:
    """Single-frame held-out errors of ``estimator`` on the held frames of ``dataset``."""
    ds = dataset.held_frames()
    pred, _ = estimator.predict_frames(ds.images, ds.shear)
    return pose_errors(pred, targets(estimator, ds))


def filtered_estimates(
    estimator: InHandPoseEstimator,
    dataset: InHandDataset,
    params: FilterParams | None = None,
    frames: tuple[NDArray, NDArray] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Causal filtered estimates ``(N, 3)`` and stds ``(N, 3)`` for every frame of ``dataset``.

    Each of :meth:`InHandDataset.sequences` is filtered from its first frame, as the estimator
    runs online (``params`` overrides the estimator's filter). ``frames`` may pass precomputed
    single-frame ``(estimates, stds)`` of the whole dataset.
    """
    params = estimator.filter_params if params is None else params
    if frames is None:
        frames = estimator.predict_frames(dataset.images, dataset.shear)
    z, s = frames
    motion = sequence_motion(dataset, estimator.dims == 4) if params.uses_motion else None
    mean = np.empty_like(z)
    std = np.empty_like(z)
    for idx in dataset.sequences():
        m, sd = run_filter(params, z[idx], s[idx], None if motion is None else motion[idx])
        mean[idx], std[idx] = m, sd
    return mean, std


def sequence_motion(dataset: InHandDataset, spin: bool = False) -> NDArray[np.float64]:
    """Shear-derived motion of every frame since the previous frame of its sequence ``(N, 3)``
    (``(N, 4)`` with the spin)."""
    from gromp_policies.inhand.filter import shear_increment

    if dataset.shear is None:
        raise ValueError("the dataset has no shear fields; the filter's motion model needs them")
    out = np.zeros((len(dataset), 4 if spin else 3))
    for idx in dataset.sequences():
        if len(idx) > 1:
            out[idx[1:]] = shear_increment(
                dataset.shear[idx[:-1]], dataset.shear[idx[1:]], spin=spin
            )
    return out


def sequence_errors(
    estimator: InHandPoseEstimator,
    dataset: InHandDataset,
    params: FilterParams | None = None,
    frames: tuple[NDArray, NDArray] | None = None,
) -> dict[str, float]:
    """:func:`pose_errors` of the filtered estimates over the held frames of ``dataset``."""
    mean, _ = filtered_estimates(estimator, dataset, params, frames)
    held = np.ones(len(dataset), bool) if dataset.valid is None else dataset.valid
    return pose_errors(mean[held], targets(estimator, dataset)[held])


def reset_prior(
    dataset: InHandDataset, truth: NDArray[np.float64] | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Mean and std of the in-hand pose at the first frame of each sequence (the reset grasp).

    ``truth`` gives the coordinates per frame (default ``dataset.se2``; with the spin see
    :func:`targets`). ``None`` when the dataset holds fewer than 5 sequences with step indices.
    """
    if dataset.steps is None or dataset.groups is None:
        return None
    firsts = [idx[0] for idx in dataset.sequences() if dataset.steps[idx[0]] == 0]
    if len(firsts) < 5:
        return None
    q = (dataset.se2 if truth is None else truth)[firsts]
    floor = np.array([1e-5, 1e-5, 1e-4, 1e-4])[: q.shape[1]]
    return q.mean(axis=0), q.std(axis=0) + floor
