"""Batched SE(3) / SO(3) helpers as pure numpy functions (the lowest layer: numpy only).

The envs, the experts and :mod:`gromp_policies` all import the SE(3) math from this module;
:mod:`gromp_policies.lie` re-exports it under the names it always had.

Conventions (see DESIGN.md): ``T_ab`` is a ``(..., 4, 4)`` homogeneous transform of frame b
in frame a; twists are ``(..., 6)`` arrays ordered ``[omega, v]``; a *pose9* is
``[x, y, z, r1(3), r2(3)]`` with ``r1, r2`` the first two columns of the rotation matrix;
``inhand_se2 = (y, z, theta)`` is a grasped object's offset in the tool's y-z (finger) plane
and its rotation about tool x.

The conversions between these formats and the rigid inverse (:func:`se3_inv`, pose9, in-hand
SE(2), :func:`rot_xyz`, :data:`GRAM_SCHMIDT_EPS`) live in :mod:`gromp_envs.geometry_poses`
and are re-exported here, so every name of :data:`__all__` imports from this module.

Exponential / logarithm maps (:func:`so3_exp`, :func:`so3_log`, :func:`se3_exp`,
:func:`se3_log`), :func:`check_rigid` and the Karcher mean :func:`geodesic_mean` follow the same
conventions and accept any leading batch shape. Their tolerances are the module constants
``TAYLOR_ANGLE_TOL``, ``NEAR_PI_TOL``, ``RIGID_TOL`` and ``KARCHER_*``.

The ``*_soa`` functions, :func:`matmul_cols`, :func:`left_mult_map`,
:func:`relative_features_map` and :func:`karcher_mean` are the unchecked
structure-of-arrays building blocks of the public maps (no validation; ``(6, n)`` / ``(3, n)``
component-row layout); the task manifold's fast paths use them directly.

Size: the exp / log maps, the rigidity check and the Karcher mean are thin checked wrappers
around one set of structure-of-arrays kernels and the private index tables and constants those
kernels share; keeping them in one module keeps those internals private and the fast paths
numerically identical to the checked maps.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_envs.geometry_poses import (
    GRAM_SCHMIDT_EPS,
    inhand_pose,
    inhand_se2_to_matrix,
    matrix_to_inhand_se2,
    matrix_to_pose9,
    object_pose,
    pose9_to_matrix,
    pose9_to_matrix_single,
    rot_xyz,
    se3_inv,
    tool_pose,
)

#: Largest rotation-vector entry (rad) :func:`so3_exp` / :func:`se3_exp` accept: beyond it the
#: squared norm overflows float64 and the rotation would come out as NaN.
MAX_ROTATION_VECTOR = 1e150


def _as_float(x: ArrayLike) -> NDArray[np.float64]:
    return np.asarray(x, dtype=np.float64)


# ---------------------------------------------------------------------------------------------
# Exponential / logarithm maps
# ---------------------------------------------------------------------------------------------

#: Below this rotation angle (rad) the cancellation-prone coefficients ``(t - sin t) / t^3`` (exp)
#: and ``(1 - (t/2) cot(t/2)) / t^2`` (log) use their Taylor series, kept to the ``t^4`` term
#: (truncation error below 1e-17 relative at this angle). ``sin t / t`` and
#: ``(1 - cos t) / t^2 = (sin(t/2) / (t/2))^2 / 2`` have no cancellation and are exact at 0.
TAYLOR_ANGLE_TOL = 1e-2

#: When ``pi - theta`` is below this (rad), the rotation axis is extracted from the symmetric part
#: ``(R + R^T) / 2`` instead of dividing the skew part by ``sin(theta)``.
NEAR_PI_TOL = 1e-2

#: Largest deviation of ``R^T R`` from the identity (and of the bottom row from ``[0, 0, 0, 1]``)
#: accepted by :func:`check_rigid`. Loose enough for transforms stored as float32.
RIGID_TOL = 1e-5

#: Default iteration cap and convergence tolerance (norm of the tangent update, rad / m mixed)
#: of :func:`geodesic_mean`.
KARCHER_MAX_ITER = 50
KARCHER_TOL = 1e-10
#: Acceleration guard of :func:`geodesic_mean`: extrapolate only when two consecutive updates
#: point the same way (cosine above ``_ALIGN_COS``) and shrink at a rate below this.
KARCHER_MAX_RATE = 0.9
_ALIGN_COS = 0.9

_TINY = 1e-300
_SMALL_BATCH = 64
_BLAS_BLOCK = 2048
#: Large batches are processed in column blocks of this many poses so that the intermediates of
#: the element-wise kernels stay in cache (the results do not depend on the block size).
_CACHE_BLOCK = 4096
_EYE3 = np.eye(3)
_BOTTOM = np.array([0.0, 0.0, 0.0, 1.0])
_MIN = np.minimum.reduce
_MAX = np.maximum.reduce
_ADD = np.add.reduce
_ALL = np.logical_and.reduce
# Row-major (3, 3) skew matrix of w as a gather with signs: K.flat = w[_K_IDX] * _K_SIGN.
_K_IDX = np.array([0, 2, 1, 2, 0, 0, 1, 0, 0])
_K_SIGN = np.array([0.0, -1.0, 1.0, 1.0, 0.0, -1.0, -1.0, 1.0, 0.0])
_K_SIGN_COL = _K_SIGN[:, None]
_C1 = np.array([1, 2, 0])
_C2 = np.array([2, 0, 1])
# Flat (4x4) indices of R21, R02, R10 and R12, R20, R01 (vee(R - R^T) = T[_W_A] - T[_W_B]),
# of the diagonal of R and of the translation.
_W_A = np.array([9, 2, 4])
_W_B = np.array([6, 8, 1])
_TR_IDX = np.array([0, 5, 10])
_P_IDX = np.array([3, 7, 11])
# (7, 16) linear map from a flat transform to its log "features" [vee(R - R^T), tr R, p].
_FEAT = np.zeros((7, 16))
_FEAT[[0, 1, 2], _W_A] = 1.0
_FEAT[[0, 1, 2], _W_B] = -1.0
_FEAT[3, _TR_IDX] = 1.0
_FEAT[[4, 5, 6], _P_IDX] = 1.0

# The kernels below work on "structure of arrays": a batch of n vectors is a (3, n) / (6, n)
# array whose rows are the components. Small batches then cost few numpy calls and large ones
# stream through contiguous rows.


def matmul_cols(A: NDArray[np.float64], B: NDArray[np.float64]) -> NDArray[np.float64]:
    """``A (k, m) @ B (m, n)`` for small ``k, m``, in column blocks of :data:`_BLAS_BLOCK`.

    Tall-skinny products like these gain nothing from BLAS threads, and on a shared machine
    (e.g. next to vectorised envs) OpenBLAS' busy-waiting threads make them several times slower;
    blocks below its threading threshold keep each call single-threaded.
    """
    n = B.shape[1]
    if n <= _BLAS_BLOCK:
        return A @ B
    out = np.empty((A.shape[0], n))
    for i in range(0, n, _BLAS_BLOCK):
        out[:, i : i + _BLAS_BLOCK] = A @ B[:, i : i + _BLAS_BLOCK]
    return out


def skew(w: ArrayLike) -> NDArray[np.float64]:
    """Skew-symmetric ``(..., 3, 3)`` matrices ``[w]_x`` of ``(..., 3)`` vectors."""
    w = _as_float(w)
    if w.shape[-1:] != (3,):
        raise ValueError(f"skew expects (..., 3) vectors, got shape {w.shape}")
    return (w[..., _K_IDX] * _K_SIGN).reshape(w.shape[:-1] + (3, 3))


def _sinc(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """``sin(t) / t`` for ``t >= 0``, exactly 1 at 0 (``sin(x) == x`` in floating point there)."""
    t = np.maximum(t, _TINY)
    return np.sin(t) / t


def _cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cross products of ``(3, n)`` column batches."""
    return a.take(_C1, 0) * b.take(_C2, 0) - a.take(_C2, 0) * b.take(_C1, 0)


def _so3_exp_soa(w: NDArray[np.float64], with_jacobian: bool = False):
    """``(3, n)`` rotation vectors to ``R9`` (9, n), the row-major entries of ``exp([w])``.

    With ``with_jacobian`` also returns the left Jacobian ``V9`` (9, n). ``A = sin t / t`` and
    ``B = (1 - cos t) / t^2 = sinc(t/2)^2 / 2`` are exact at 0; ``C = (t - sin t) / t^3`` uses
    its Taylor series below :data:`TAYLOR_ANGLE_TOL`.
    """
    th2 = _ADD(w * w, axis=0)
    theta = np.sqrt(th2)
    A = _sinc(theta)
    half = _sinc(0.5 * theta)
    B = 0.5 * half * half
    # R = I + A [w] + B [w]^2 and V = I + B [w] + C [w]^2, with [w]^2 = w w^T - |w|^2 I.
    K9 = w.take(_K_IDX, 0) * _K_SIGN_COL
    O9 = (w[:, None, :] * w[None, :, :]).reshape(9, -1)
    R9 = A * K9 + B * O9
    R9[::4] += 1.0 - B * th2
    if not with_jacobian:
        return R9
    C = (1.0 - A) / np.maximum(th2, _TINY)
    if _MIN(theta, initial=np.inf) < TAYLOR_ANGLE_TOL:
        C = np.where(theta < TAYLOR_ANGLE_TOL, 1.0 / 6.0 - th2 / 120.0 + th2 * th2 / 5040.0, C)
    V9 = B * K9 + C * O9
    V9[::4] += 1.0 - C * th2
    return R9, V9


def left_mult_map(M: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(16, 13)`` map from ``[R9 (9), t (3), 1]`` of ``X = [[R, t], [0, 1]]`` to ``(M X).flat``.

    Folds the left multiplication by ``M`` and the output layout into one matrix product.
    """
    H = np.zeros((16, 13))
    for i in range(4):
        for j in range(3):
            H[4 * i + j, [j, 3 + j, 6 + j]] = M[i, :3]
        H[4 * i + 3, 9:12] = M[i, :3]
        H[4 * i + 3, 12] = M[i, 3]
    return H


_H_IDENTITY = left_mult_map(np.eye(4))


def se3_exp_soa(xi: NDArray[np.float64], H: NDArray[np.float64] = _H_IDENTITY):
    """``(6, n)`` twists to ``(n, 4, 4)`` transforms ``M @ exp(xi)``, ``H = left_mult_map(M)``."""
    R9, V9 = _so3_exp_soa(xi[:3], with_jacobian=True)
    t = _ADD(V9.reshape(3, 3, -1) * xi[None, 3:], axis=1)  # V v
    S = np.concatenate([R9, t, np.ones((1, xi.shape[1]))])
    return matmul_cols(H, S).T.reshape(-1, 4, 4)


def _se3_exp(xi: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unchecked :func:`se3_exp`."""
    lead = xi.shape[:-1]
    return se3_exp_soa(xi.reshape(-1, 6).T).reshape(lead + (4, 4))


def _log_from_features(
    F: NDArray[np.float64],
    rotations: Callable[[NDArray[np.bool_]], NDArray[np.float64]],
    with_translation: bool = True,
) -> NDArray[np.float64]:
    """Log map from features ``F`` (7, n) = ``[vee(R - R^T) (3), trace R, p (3)]``.

    ``rotations(mask)`` returns the full ``(m, 3, 3)`` rotations of the columns in ``mask``; it
    is only called for angles within :data:`NEAR_PI_TOL` of ``pi``. Returns ``(6, n)`` twists
    (``(3, n)`` rotation vectors if not ``with_translation``).
    """
    w2 = F[0:3]  # = 2 sin(theta) a
    s = 0.5 * np.sqrt(_ADD(w2 * w2, axis=0))  # sin(theta)
    c = 0.5 * F[3] - 0.5  # cos(theta)
    theta = np.arctan2(s, c)
    # theta / (2 sin theta), exact at 0; sin is taken from theta (|(s, c)| = 1 for a rotation).
    omega = (0.5 / _sinc(theta)) * w2
    if _MAX(theta, initial=0.0) > np.pi - NEAR_PI_TOL:
        near = theta > np.pi - NEAR_PI_TOL
        R = rotations(near)
        cn = c[near][:, None, None]
        # (R + R^T) / 2 = cos(t) I + (1 - cos t) a a^T
        S = (0.5 * (R + np.swapaxes(R, -1, -2)) - cn * _EYE3) / (1.0 - cn)
        diag = np.diagonal(S, axis1=-2, axis2=-1)
        k = np.argmax(diag, axis=-1)
        idx = np.arange(len(k))
        axis = S[idx, :, k] / np.sqrt(diag[idx, k])[:, None]  # (m, 3)
        sign = np.where((axis.T * w2[:, near]).sum(axis=0) < 0.0, -1.0, 1.0)
        omega[:, near] = (sign * theta[near]) * axis.T
    if not with_translation:
        return omega
    p = F[4:7]
    # v = V^-1 p, D = (1 - (t/2) cot(t/2)) / t^2
    th2 = theta * theta
    half = np.maximum(0.5 * theta, _TINY)
    D = (1.0 - half / np.tan(half)) / np.maximum(th2, _TINY)
    if _MIN(theta, initial=np.inf) < TAYLOR_ANGLE_TOL:
        D = np.where(theta < TAYLOR_ANGLE_TOL, 1.0 / 12.0 + th2 / 720.0 + th2 * th2 / 30240.0, D)
    # V^-1 = I - [w]/2 + D [w]^2 with [w]^2 = w w^T - |w|^2 I
    Vi = D * (omega[:, None, :] * omega[None, :, :]).reshape(9, -1)
    Vi -= 0.5 * (omega.take(_K_IDX, 0) * _K_SIGN_COL)
    Vi[::4] += 1.0 - D * th2
    out = np.empty((6, F.shape[1]))
    out[:3] = omega
    out[3:] = _ADD(Vi.reshape(3, 3, -1) * p[None], axis=1)
    return out


def _se3_log(T: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unchecked :func:`se3_log`."""
    lead = T.shape[:-2]
    T3 = T.reshape(-1, 4, 4)
    xi = _log_from_features(matmul_cols(_FEAT, T3.reshape(-1, 16).T), lambda m: T3[m, :3, :3])
    return xi.T.reshape(lead + (6,))


def relative_features_map(M: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(7, 16)`` map taking flat ``T`` to the log features of ``M^-1 T``.

    ``(M^-1 T).flat = kron(M^-1, I_4) @ T.flat`` for transforms with bottom row ``[0,0,0,1]``.
    """
    return _FEAT @ np.kron(se3_inv(M), np.eye(4))


def relative_log_soa(
    M: NDArray[np.float64], T3: NDArray[np.float64], G: NDArray[np.float64] | None = None
) -> NDArray[np.float64]:
    """Unchecked ``se3_log(se3_inv(M) @ T3)`` as ``(6, n)``; ``G = relative_features_map(M)``."""
    if G is None:
        G = relative_features_map(M)
    n = T3.shape[0]
    if n > 2 * _CACHE_BLOCK:
        out = np.empty((6, n))
        for i in range(0, n, _CACHE_BLOCK):
            out[:, i : i + _CACHE_BLOCK] = relative_log_soa(M, T3[i : i + _CACHE_BLOCK], G)
        return out
    RmT = M[:3, :3].T
    F = matmul_cols(G, T3.reshape(-1, 16).T)
    return _log_from_features(F, lambda m: RmT @ T3[m, :3, :3])


def _check_finite(x: NDArray[np.float64], what: str) -> None:
    if not _ALL(np.isfinite(x), axis=None):
        raise ValueError(f"{what} contains NaN or inf")


def _check_rotation_vector(w: NDArray[np.float64], what: str) -> None:
    """Refuse rotation vectors whose squared norm would overflow (the exp would be NaN)."""
    if w.size and _MAX(np.abs(w), axis=None) > MAX_ROTATION_VECTOR:
        raise ValueError(
            f"{what} has an entry above {MAX_ROTATION_VECTOR:g} rad in magnitude (its norm "
            "overflows float64)"
        )


def so3_exp(omega: ArrayLike) -> NDArray[np.float64]:
    """Rodrigues' formula: rotation vectors ``(..., 3)`` to rotation matrices ``(..., 3, 3)``.

    Raises:
        ValueError: on a wrong last dimension, non-finite entries or a rotation entry above
            :data:`MAX_ROTATION_VECTOR` (whose norm overflows).
    """
    omega = _as_float(omega)
    if omega.shape[-1:] != (3,):
        raise ValueError(f"so3_exp expects (..., 3) rotation vectors, got shape {omega.shape}")
    _check_finite(omega, "so3_exp: rotation vector")
    _check_rotation_vector(omega, "so3_exp: rotation vector")
    R9 = _so3_exp_soa(omega.reshape(-1, 3).T)
    return R9.T.reshape(omega.shape[:-1] + (3, 3))


def so3_log(R: ArrayLike) -> NDArray[np.float64]:
    """Logarithm of rotation matrices ``(..., 3, 3)``: rotation vectors ``(..., 3)``, ``|w| <= pi``.

    The angle is ``atan2(|vee(R - R^T)| / 2, (tr R - 1) / 2)``, accurate over the whole range;
    ``theta / sin(theta)`` is evaluated without division by a small ``sin``. Within
    :data:`NEAR_PI_TOL` of ``pi`` the axis is read from ``(R + R^T) / 2 = cos(t) I + (1 - cos t)
    a a^T`` (its largest-diagonal column) with the sign taken from the skew part. At exactly
    ``pi`` either sign is a valid logarithm; the one returned is deterministic.

    Raises:
        ValueError: on a wrong shape or non-finite entries. Orthogonality is not checked here
            (see :func:`check_rigid`).
    """
    R = _as_float(R)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"so3_log expects (..., 3, 3) rotations, got shape {R.shape}")
    _check_finite(R, "so3_log: rotation")
    R3 = R.reshape(-1, 3, 3)
    T = np.zeros((R3.shape[0], 4, 4))
    T[:, :3, :3] = R3
    omega = _log_from_features(
        matmul_cols(_FEAT, T.reshape(-1, 16).T), lambda m: R3[m], with_translation=False
    ).T
    return omega.reshape(R.shape[:-2] + (3,))


def se3_exp(xi: ArrayLike) -> NDArray[np.float64]:
    """Exponential map: twists ``(..., 6)`` = ``[omega, v]`` to transforms ``(..., 4, 4)``.

    ``T = [[exp([w]), V v], [0, 1]]`` with the left Jacobian ``V = I + B [w] + C [w]^2``,
    ``B = (1 - cos t) / t^2``, ``C = (t - sin t) / t^3`` (Taylor series near ``t = 0``).

    Raises:
        ValueError: on a wrong last dimension, non-finite entries or a rotation entry above
            :data:`MAX_ROTATION_VECTOR` (whose norm overflows).
    """
    xi = _as_float(xi)
    if xi.shape[-1:] != (6,):
        raise ValueError(f"se3_exp expects (..., 6) twists [omega, v], got shape {xi.shape}")
    _check_finite(xi, "se3_exp: twist")
    _check_rotation_vector(xi[..., :3], "se3_exp: twist rotation part")
    return _se3_exp(xi)


def se3_log(T: ArrayLike) -> NDArray[np.float64]:
    """Logarithm map: transforms ``(..., 4, 4)`` to twists ``(..., 6)`` = ``[omega, v]``.

    The exact inverse of :func:`se3_exp` for rotation angles below ``pi``: ``omega = log(R)`` and
    ``v = V^{-1} p`` with the inverse left Jacobian
    ``V^{-1} = I - [w]/2 + (1 - (t/2) cot(t/2)) / t^2 [w]^2`` (Taylor series near ``t = 0``).
    Only the rotation block and translation are read; rigidity is not checked here (see
    :func:`check_rigid`).

    Raises:
        ValueError: on a wrong shape or non-finite entries.
    """
    T = _as_float(T)
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"se3_log expects (..., 4, 4) transforms, got shape {T.shape}")
    _check_finite(T, "se3_log: transform")
    return _se3_log(T)


def check_rigid(T: ArrayLike, name: str = "T", tol: float = RIGID_TOL) -> NDArray[np.float64]:
    """Validate ``(..., 4, 4)`` rigid transforms and return them as float64.

    Raises:
        ValueError: naming ``name`` if the shape is wrong, an entry is NaN/inf, the rotation block
            is not orthonormal with determinant +1 (to ``tol``) or the bottom row is not
            ``[0, 0, 0, 1]``.
    """
    T = _as_float(T)
    if T.ndim < 2 or T.shape[-2:] != (4, 4):
        raise ValueError(f"{name} must have shape (..., 4, 4), got {T.shape}")
    if T.size == 0:
        return T
    _check_finite(T, name)
    T3 = T.reshape(-1, 4, 4)
    R = T3[:, :3, :3]
    if T3.shape[0] <= _SMALL_BATCH:  # few poses: batched matmul + LAPACK det
        err = _MAX(np.abs(R @ np.swapaxes(R, -1, -2) - _EYE3), axis=None)
        det = np.linalg.det(R)
    else:  # many poses: the same quantities from the rows r_i of R, component-wise
        err, det = 0.0, np.inf
        for i in range(0, T3.shape[0], _CACHE_BLOCK):  # blocks: intermediates stay in cache
            e_i, d_i = _rigid_errors(T3[i : i + _CACHE_BLOCK])
            err, det = max(err, e_i), min(det, d_i)
    if err > tol:
        raise ValueError(f"{name} is not a rigid transform: |R R^T - I| = {err:.3g} > {tol:g}")
    if _MIN(det, axis=None) < 0.0:
        raise ValueError(f"{name} is not a rigid transform: rotation block has det -1")
    if _MAX(np.abs(T3[:, 3] - _BOTTOM), axis=None) > tol:
        raise ValueError(f"{name} is not a homogeneous transform: bottom row != [0, 0, 0, 1]")
    return T


def _rigid_errors(T3: NDArray[np.float64]) -> tuple[float, float]:
    """``(max |R R^T - I|, min det R)`` of ``(n, 4, 4)`` transforms, from the rows of R."""
    C = np.ascontiguousarray(T3[:, :3, :3].reshape(-1, 9).T)  # (9, n): rows r0, r1, r2
    r0, r1, r2 = C[0:3], C[3:6], C[6:9]
    gram = ((r0, r0, 1.0), (r1, r1, 1.0), (r2, r2, 1.0), (r0, r1, 0), (r0, r2, 0), (r1, r2, 0))
    err = max(float(_MAX(np.abs(_ADD(a * b, axis=0) - e))) for a, b, e in gram)
    det = float(_MIN(_ADD(_cross(r0, r1) * r2, axis=0)))
    return err, det


def geodesic_mean(
    T: ArrayLike,
    weights: ArrayLike | None = None,
    max_iter: int = KARCHER_MAX_ITER,
    tol: float = KARCHER_TOL,
) -> NDArray[np.float64]:
    """Iterative (Karcher / exponential-barycentre) mean of rigid transforms on SE(3).

    Starting from the chordal mean (rotation: SVD projection of the weighted mean rotation
    matrix onto SO(3); translation: weighted mean), iterate
    ``M <- M @ exp(sum_i w_i log(M^-1 T_i))`` until the norm of the update twist is below
    ``tol`` or ``max_iter`` updates were applied. For pure translations this is the weighted
    arithmetic mean; for poses symmetric around ``M`` (pairs ``M exp(+-xi)``) it returns ``M``.
    The plain iteration converges linearly (its rate grows with the rotational spread); when two
    consecutive updates are aligned, the next step is extrapolated to the geometric sum
    ``xi / (1 - r)`` (Aitken-style). The stopping test always uses the plain update at the
    current ``M``, so the result satisfies ``|sum_i w_i log(M^-1 T_i)| < tol`` whenever
    ``max_iter`` was not reached.

    Args:
        T: transforms ``(..., 4, 4)``; every leading index is one sample.
        weights: non-negative weights of shape ``T.shape[:-2]`` (normalised to sum 1), or None
            for equal weights.
        max_iter: maximum number of updates (>= 1).
        tol: convergence threshold on the update twist norm.

    Returns:
        The ``(4, 4)`` mean transform.

    Raises:
        ValueError: on no samples, bad shapes, NaN/inf, negative / all-zero weights, or a
            ``max_iter`` below 1 or ``tol`` not a positive number.
    """
    T = _as_float(T)
    if T.ndim < 2 or T.shape[-2:] != (4, 4):
        raise ValueError(f"geodesic_mean expects (..., 4, 4) transforms, got shape {T.shape}")
    _check_finite(T, "geodesic_mean: transforms")
    if max_iter < 1:
        raise ValueError(f"geodesic_mean: max_iter must be >= 1, got {max_iter}")
    if not (np.isfinite(tol) and tol > 0.0):
        raise ValueError(f"geodesic_mean: tol must be a positive number, got {tol!r}")
    lead = T.shape[:-2]
    Ts = T.reshape(-1, 4, 4)
    n = Ts.shape[0]
    if n == 0:
        raise ValueError("geodesic_mean: no transforms given")
    if weights is None:
        w = np.full(n, 1.0 / n)
    else:
        w = _as_float(weights)
        if w.shape != lead:
            raise ValueError(f"geodesic_mean: weights must have shape {lead}, got {w.shape}")
        w = w.reshape(-1)
        if not np.isfinite(w).all() or np.any(w < 0.0):
            raise ValueError("geodesic_mean: weights must be finite and non-negative")
        total = w.sum()
        if total <= 0.0:
            raise ValueError("geodesic_mean: weights sum to zero")
        w = w / total
    return karcher_mean(Ts, w, max_iter, tol)[0]


def karcher_mean(
    Ts: NDArray[np.float64], w: NDArray[np.float64], max_iter: int, tol: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Unchecked :func:`geodesic_mean` of ``(n, 4, 4)`` ``Ts`` with normalised weights ``w``.

    Returns ``(M, xi)`` with ``xi`` (6, n) the twists ``log(M^-1 T_i)`` at the returned ``M``
    (the last iteration's, so no extra log map is needed by callers such as the PGA fit).
    """
    T16 = Ts.reshape(-1, 16)
    # Chordal initialisation: one SVD; usually leaves only a few Karcher updates to do.
    mean16 = _ADD(T16 * w[:, None], axis=0)
    U, _, Vt = np.linalg.svd(mean16.reshape(4, 4)[:3, :3])
    D = np.diag([1.0, 1.0, -1.0 if np.linalg.det(U @ Vt) < 0 else 1.0])
    M = np.eye(4)
    M[:3, :3] = U @ D @ Vt
    M[:3, 3] = mean16[_P_IDX]
    prev = None
    for _ in range(max_iter):
        logs = relative_log_soa(M, Ts)
        xi = _ADD(logs * w, axis=1)
        norm = np.sqrt(xi @ xi)
        if norm < tol:
            return M, logs
        step = xi
        pn2 = 0.0 if prev is None else prev @ prev
        if pn2 > 0.0:
            # Linear convergence xi_{k+1} ~ r xi_k: jump by the geometric sum xi / (1 - r) when two
            # consecutive plain updates are aligned (Aitken-style acceleration).
            r = (xi @ prev) / pn2
            if 0.0 < r < KARCHER_MAX_RATE and (xi @ prev) > _ALIGN_COS * norm * np.sqrt(pn2):
                step = xi / (1.0 - r)
                xi = None
        prev = xi
        M = M @ _se3_exp(step)
    return M, relative_log_soa(M, Ts)


__all__ = [
    "GRAM_SCHMIDT_EPS",
    "KARCHER_MAX_ITER",
    "KARCHER_MAX_RATE",
    "KARCHER_TOL",
    "MAX_ROTATION_VECTOR",
    "NEAR_PI_TOL",
    "RIGID_TOL",
    "TAYLOR_ANGLE_TOL",
    "check_rigid",
    "geodesic_mean",
    "inhand_se2_to_matrix",
    "karcher_mean",
    "left_mult_map",
    "matmul_cols",
    "matrix_to_inhand_se2",
    "matrix_to_pose9",
    "inhand_pose",
    "object_pose",
    "pose9_to_matrix",
    "pose9_to_matrix_single",
    "relative_features_map",
    "relative_log_soa",
    "rot_xyz",
    "se3_exp",
    "se3_exp_soa",
    "se3_inv",
    "se3_log",
    "skew",
    "so3_exp",
    "so3_log",
    "tool_pose",
]
