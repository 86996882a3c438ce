"""The out-of-plane part of an in-hand pose: the nominal grasp and the part's spin about tool z.

The tactile estimator sees only the planar in-hand pose ``(y, z, theta)``; the rest of ``T_to``
comes from a fixed ``T_nominal`` (``T_to = inhand_se2_to_matrix((y, z, theta)) @ T_nominal``,
see :mod:`gromp_policies.inhand.estimator`). This module gets that transform from ground-truth
poses (:func:`nominal_from_T_to`, :func:`mean_nominal`, :func:`auto_nominal` for a dataset),
checks one (:func:`check_nominal`), and reads or applies the spin of the part about tool z
relative to it (:func:`spin_from_T_to`, :func:`spin_matrix`), for estimators that track it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_policies.lie import (
    check_rigid,
    geodesic_mean,
    inhand_se2_to_matrix,
    matrix_to_inhand_se2,
    se3_inv,
)

if TYPE_CHECKING:
    from gromp_policies.inhand.dataset import InHandDataset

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


def spin_from_T_to(T_to: ArrayLike, T_nominal: ArrayLike | None = None) -> NDArray[np.float64]:
    """Spin of the part about tool z, ``(...)`` radians, relative to ``T_nominal``.

    The rotation left after the in-plane part (:func:`matrix_to_inhand_se2`) and the nominal
    rotation are removed, ``M = R_N R_nominal^T`` with ``N = SE2(y, z, theta)^-1 T_to``, read
    as the angle of ``M`` about tool z: ``atan2(M[1, 0], M[0, 0])``. For the nut (its thread
    axis along tool z at the handoff) this is its turn about its own axis in the grasp.
    """
    T_to = check_rigid(T_to, "T_to")
    S = inhand_se2_to_matrix(matrix_to_inhand_se2(T_to))
    R_N = (se3_inv(S) @ T_to)[..., :3, :3]
    R0 = np.eye(3) if T_nominal is None else np.asarray(T_nominal, dtype=np.float64)[:3, :3]
    M = R_N @ R0.T
    return np.arctan2(M[..., 1, 0], M[..., 0, 0])


def spin_matrix(spin: ArrayLike, T_nominal: ArrayLike) -> NDArray[np.float64]:
    """``T_nominal`` with its rotation turned by ``spin`` ``(...)`` about tool z (translation
    kept), the inverse of :func:`spin_from_T_to` for a pose without in-plane part."""
    spin = np.asarray(spin, dtype=np.float64)
    c, s = np.cos(spin), np.sin(spin)
    Rz = np.zeros(spin.shape + (3, 3))
    Rz[..., 0, 0], Rz[..., 0, 1], Rz[..., 1, 0], Rz[..., 1, 1] = c, -s, s, c
    Rz[..., 2, 2] = 1.0
    N = np.broadcast_to(np.asarray(T_nominal, dtype=np.float64), spin.shape + (4, 4)).copy()
    N[..., :3, :3] = Rz @ N[..., :3, :3]
    return N


def check_nominal(T_nominal: ArrayLike | None) -> NDArray[np.float64]:
    """Validate ``T_nominal`` (``None`` -> identity); see the in-hand frame model in
    :mod:`gromp_policies.inhand.estimator`."""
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


def auto_nominal(dataset: InHandDataset) -> NDArray[np.float64] | None:
    """``mean_nominal`` of the ground-truth ``T_to`` for a single-object dataset, else ``None``.

    With sequences, only their first frames (the handoff grasps, step 0) are averaged: the
    nominal is the grasp as it is handed over, so that a spin estimate starts from the reset
    pose and the part's later turns in the grasp do not bias the reference.
    """
    if dataset.T_to is None:
        return None
    if dataset.tasks is not None and len(np.unique(dataset.tasks)) > 1:
        return None  # one nominal per object; set it per task at load time
    if dataset.steps is not None:
        first = dataset.steps == 0
        if first.sum() >= 5:
            return mean_nominal(dataset.T_to[first])
    return mean_nominal(dataset.T_to)
