"""The PGA arithmetic of the task manifold: twist normalisation, axes, loss and goal anchor.

These functions take and return plain arrays and hold the numbers of the paper's "Deriving Task
Space from Demonstration" section without the bookkeeping of a fitted manifold;
:class:`~gromp_policies.manifold.TaskManifold` and the ``"phase"`` variant of
:mod:`gromp_policies.manifold_phase` build on them:

* :func:`pga`: the normalisation scale ``[max ||omega||, max ||v||]`` of the twists at the
  anchor and their PGA axes (the paper's steps 3 and 4);
* :func:`pga_axes`: sign-fixed right singular vectors and singular values of a normalised
  ``(N, 6)`` twist matrix, taken from the R factor of a blocked QR factorisation;
* :func:`normalize_twists`: the normalised twists of fitted data;
* :func:`loss_from_residuals`: the projection loss ``L_proj^i`` from per-pose residuals (step 5);
* :func:`final_pose_mean`: the goal anchor ``G``, the geodesic mean of the final poses.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from gromp_policies.lie import KARCHER_MAX_ITER, KARCHER_TOL, karcher_mean

_MAX = np.maximum.reduce

#: Number of candidate projection dimensions (arms): ``dim = 0 .. 6``.
N_DIMS = 7
#: A rotation (rad) or translation (m) spread whose maximum norm is below this is degenerate.
SCALE_EPS = 1e-12
#: Rows per block of the tall QR factorisation in :meth:`TaskManifold.fit`.
QR_BLOCK = 1024


def pga(
    logs: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Normalisation scale and PGA axes of ``(6, N)`` twists (paper eqs. normalize_twist, SVD).

    Returns ``(scale (2,), components (6, 6), singular_values (6,))``; see
    :meth:`TaskManifold.fit` for the degenerate cases.
    """
    # Column-wise on the (6, N) twists (contiguous rows); same values as on (N, 6).
    sq = logs * logs
    max_w = np.sqrt(_MAX(sq[0] + sq[1] + sq[2]))
    max_v = np.sqrt(_MAX(sq[3] + sq[4] + sq[5]))
    scale = np.array([max_w if max_w >= SCALE_EPS else 1.0, max_v if max_v >= SCALE_EPS else 1.0])
    XnT = logs / np.repeat(scale, 3)[:, None]
    if max_w < SCALE_EPS:
        XnT[:3] = 0.0
    if max_v < SCALE_EPS:
        XnT[3:] = 0.0
    components, sv = pga_axes(XnT.T)  # (N, 6), Fortran-ordered as LAPACK wants it
    return scale, components, sv


def pga_axes(Xn: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Right singular vectors (sign-fixed) and singular values of an ``(N, 6)`` twist matrix."""
    if not Xn.any():
        return np.eye(6), np.zeros(6)
    X = Xn if Xn.shape[0] >= 6 else np.vstack([Xn, np.zeros((6 - Xn.shape[0], 6))])
    # Xi* = Q R (Householder, backward stable) and R = U' Sigma P^T share Sigma and P with Xi*;
    # this is several times faster than an SVD of the tall matrix.
    _, sv, Vt = np.linalg.svd(tall_qr_r(X))
    return _fix_signs(Vt.T), sv


def normalize_twists(
    twists: NDArray[np.float64], scale: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Normalised twists of fitted data; a degenerate part (max norm < SCALE_EPS) is set to 0."""
    Xn = twists / np.repeat(scale, 3)
    if np.sqrt((twists[:, :3] ** 2).sum(axis=1)).max() < SCALE_EPS:
        Xn[:, :3] = 0.0
    if np.sqrt((twists[:, 3:] ** 2).sum(axis=1)).max() < SCALE_EPS:
        Xn[:, 3:] = 0.0
    return Xn


def tall_qr_r(X: NDArray[np.float64]) -> NDArray[np.float64]:
    """R factor of a tall ``(N, 6)`` matrix (any row signs), by blocks of rows (TSQR).

    Blocks of :data:`QR_BLOCK` rows keep each LAPACK call below OpenBLAS' threading threshold:
    on a busy machine its spinning helper threads make one QR of the whole matrix many times
    slower (and slow down the numpy code after it). Stacking the blocks' R factors and factoring
    again gives the R factor of ``X`` (up to row signs), with the same backward stability.
    """
    if X.shape[0] <= QR_BLOCK:
        return np.linalg.qr(X, mode="r")
    parts = [np.linalg.qr(X[i : i + QR_BLOCK], mode="r") for i in range(0, len(X), QR_BLOCK)]
    return np.linalg.qr(np.vstack(parts), mode="r")


def _fix_signs(P: NDArray[np.float64]) -> NDArray[np.float64]:
    """Make SVD axes deterministic: each column's largest-magnitude entry is positive."""
    idx = np.argmax(np.abs(P), axis=0)
    signs = np.sign(P[idx, np.arange(P.shape[1])])
    signs[signs == 0] = 1.0
    return P * signs


def loss_from_residuals(
    resid: NDArray[np.float64], norms: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``L_proj^i`` from per-pose residual norms ``(N, 7)`` and normalised twist norms ``(N,)``."""
    total = norms.sum()
    ratio = resid.sum(axis=0) / total if total > 0 else np.zeros(N_DIMS)
    return ratio + np.arange(N_DIMS) / 6.0


def final_pose_mean(
    episodes: Sequence[NDArray[np.float64]],
    max_iter: int = KARCHER_MAX_ITER,
    tol: float = KARCHER_TOL,
) -> NDArray[np.float64]:
    """Geodesic mean ``G`` of the final (assembled) pose of each trajectory: the goal anchor."""
    F = np.stack([np.asarray(e)[-1] for e in episodes])
    return karcher_mean(F, np.full(len(F), 1.0 / len(F)), max_iter, tol)[0]
