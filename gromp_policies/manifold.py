"""The PGA task manifold of GrOMP: principal geodesic analysis of grasped-object poses on SE(3).

Implements the paper's "Deriving Task Space from Demonstration" and "Trajectory Rollout"
sections (see ``paper/gromp-paper.tex``):

1. the geodesic (Karcher) mean ``M`` of all demonstrated object poses ``T_so``;
2. twists ``xi* = log(M^-1 T_so)`` at the mean, ordered ``[omega, v]``;
3. normalisation by the dataset maxima, ``xi*_n = [omega / max||omega||, v / max||v||]``;
4. SVD of the ``(N, 6)`` twist matrix ``Xi* = U Sigma P^T`` (not centred: the geodesic mean
   puts the twists' mean at the origin), giving the PGA axes ``P = [p_1 .. p_6]``;
5. the projection loss ``L^i = sum_t ||xi*_n - xi^i_n|| / sum_t ||xi*_n|| + i / 6`` for
   ``i = 0..6``, with ``xi^i_n = xi*_n P_i P_i^T`` (``P_i`` = first ``i`` columns);
6. the rollout projection ``proj(T) = M exp(unnorm(norm(log(M^-1 T)) P_i P_i^T))``.

Twists are only meaningful inside the injectivity radius of the log map: object rotations more
than ``pi`` away from the mean wrap around (a multi-turn screw is not a straight line in the
tangent space). Keep the demonstrated rotation spread below ``pi`` about the mean.
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_policies.lie import (
    KARCHER_MAX_ITER,
    KARCHER_TOL,
    _karcher_mean,
    _left_mult_map,
    _matmul_cols,
    _relative_features_map,
    _relative_log_soa,
    _se3_exp_soa,
    check_rigid,
)

#: Version of the ``.npz`` layout written by :meth:`TaskManifold.save`.
FORMAT_VERSION = 1
#: Value of the ``kind`` entry identifying a task-manifold file.
FILE_KIND = "gromp.TaskManifold"
#: Number of candidate projection dimensions (arms): ``dim = 0 .. 6``.
N_DIMS = 7
#: A rotation (rad) or translation (m) spread whose maximum norm is below this is degenerate.
SCALE_EPS = 1e-12

_ARRAY_KEYS = ("mean", "components", "singular_values", "scale", "twists")


def _collect_poses(object_poses: Any) -> NDArray[np.float64]:
    """Stack ``(N, 4, 4)`` / list of ``(T_i, 4, 4)`` / list of episode dicts into ``(N, 4, 4)``."""
    if isinstance(object_poses, np.ndarray):
        parts = [object_poses]
    elif isinstance(object_poses, Mapping):
        parts = [object_poses["T_so"]]
    elif isinstance(object_poses, Sequence) and not isinstance(object_poses, str | bytes):
        if len(object_poses) == 0:
            raise ValueError("TaskManifold.fit: no episodes given")
        parts = []
        for k, ep in enumerate(object_poses):
            if isinstance(ep, Mapping):
                if "T_so" not in ep:
                    raise ValueError(f"TaskManifold.fit: episode {k} has no 'T_so' entry")
                ep = ep["T_so"]
            arr = np.asarray(ep, dtype=np.float64)
            if arr.shape[-2:] != (4, 4) or arr.ndim not in (2, 3):
                raise ValueError(
                    f"TaskManifold.fit: episode {k} must be (T_i, 4, 4) poses, got {arr.shape}"
                )
            parts.append(arr.reshape(-1, 4, 4))
    else:
        raise TypeError(
            "TaskManifold.fit expects an (N, 4, 4) array, a list of (T_i, 4, 4) arrays or a list "
            f"of episode dicts with 'T_so', got {type(object_poses).__name__}"
        )
    parts = [np.asarray(p, dtype=np.float64) for p in parts]
    for p in parts:
        if p.shape[-2:] != (4, 4):
            raise ValueError(f"TaskManifold.fit: poses must be (..., 4, 4), got {p.shape}")
    T = np.concatenate([p.reshape(-1, 4, 4) for p in parts], axis=0)
    if T.shape[0] == 0:
        raise ValueError("TaskManifold.fit: no poses given")
    return check_rigid(T, name="object_poses")


def _normalize(twists: NDArray[np.float64], scale: NDArray[np.float64]) -> NDArray[np.float64]:
    """Normalised twists of fitted data; a degenerate part (max norm < SCALE_EPS) is set to 0."""
    Xn = twists / np.repeat(scale, 3)
    if np.sqrt((twists[:, :3] ** 2).sum(axis=1)).max() < SCALE_EPS:
        Xn[:, :3] = 0.0
    if np.sqrt((twists[:, 3:] ** 2).sum(axis=1)).max() < SCALE_EPS:
        Xn[:, 3:] = 0.0
    return Xn


def _fix_signs(P: NDArray[np.float64]) -> NDArray[np.float64]:
    """Make SVD axes deterministic: each column's largest-magnitude entry is positive."""
    idx = np.argmax(np.abs(P), axis=0)
    signs = np.sign(P[idx, np.arange(P.shape[1])])
    signs[signs == 0] = 1.0
    return P * signs


class TaskManifold:
    """PGA task manifold of grasped-object poses, fitted with :meth:`fit`.

    ``TaskManifold.fit(object_poses)`` is a classmethod returning a new instance; the
    constructor takes already-computed fields (as :meth:`load` does) and validates them.

    Attributes:
        mean: ``(4, 4)`` geodesic mean ``M`` of the demonstrated ``T_so``.
        components: ``(6, 6)`` PGA axes, columns ``p_1 .. p_6`` in normalised twist space,
            sorted by decreasing singular value; each column's largest entry is positive.
        singular_values: ``(6,)`` singular values of the normalised twist matrix (descending).
        scale: ``(2,)`` ``[max ||omega||, max ||v||]`` used for normalisation (1.0 for a
            degenerate part, see :meth:`fit`).
        twists: ``(N, 6)`` un-normalised twists ``log(M^-1 T_so)`` of the fitted poses.

    Example:
        >>> import numpy as np
        >>> from gromp_policies.lie import se3_exp
        >>> s = np.linspace(-1.0, 1.0, 50)[:, None]
        >>> screw = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0025 / (2 * np.pi)])
        >>> m = TaskManifold.fit(se3_exp(s * screw))
        >>> int(np.argmin(m.projection_loss()))
        1
        >>> off = se3_exp(np.array([0.01, 0.0, 0.5, 0.0, 0.001, 0.0]))
        >>> bool(m.residual(m.project(off, 1), 1) < 1e-9)
        True
    """

    def __init__(
        self,
        mean: ArrayLike,
        components: ArrayLike,
        singular_values: ArrayLike,
        scale: ArrayLike,
        twists: ArrayLike,
    ) -> None:
        mean = check_rigid(np.array(mean, dtype=np.float64), name="mean")
        if mean.shape != (4, 4):
            raise ValueError(f"mean must be a (4, 4) transform, got {mean.shape}")
        components = np.array(components, dtype=np.float64)
        if components.shape != (6, 6) or not np.isfinite(components).all():
            raise ValueError(f"components must be a finite (6, 6) array, got {components.shape}")
        if np.abs(components.T @ components - np.eye(6)).max() > 1e-8:
            raise ValueError("components must be orthonormal (P^T P = I)")
        singular_values = np.array(singular_values, dtype=np.float64)
        if (
            singular_values.shape != (6,)
            or not np.isfinite(singular_values).all()
            or np.any(singular_values < 0)
        ):
            raise ValueError("singular_values must be 6 finite non-negative values")
        scale = np.array(scale, dtype=np.float64)
        if scale.shape != (2,) or not np.isfinite(scale).all() or np.any(scale <= 0):
            raise ValueError(f"scale must be 2 finite positive values, got {scale!r}")
        twists = np.array(twists, dtype=np.float64)
        if twists.ndim != 2 or twists.shape[1] != 6 or twists.shape[0] == 0:
            raise ValueError(f"twists must be a non-empty (N, 6) array, got {twists.shape}")
        if not np.isfinite(twists).all():
            raise ValueError("twists contain NaN or inf")

        self.mean = mean
        self.components = components
        self.singular_values = singular_values
        self.scale = scale
        self.twists = twists
        for a in (mean, components, singular_values, scale, twists):
            a.flags.writeable = False

        self._feat_map = _relative_features_map(mean)  # flat T -> log features of M^-1 T
        self._mean_map = _left_mult_map(mean)  # [R9, t, 1] of X -> (M X).flat
        self._scale6 = np.repeat(scale, 3)
        # Column-vector projection in un-normalised twist space, one matrix per dim:
        #   xi' = diag(s) P_i P_i^T diag(1/s) xi   (normalise, project, un-normalise)
        mats = np.zeros((N_DIMS, 6, 6))
        for i in range(N_DIMS):
            Pi = components[:, :i]
            mats[i] = (Pi @ Pi.T) * (self._scale6[:, None] / self._scale6[None, :])
        mats.flags.writeable = False
        self._proj_mats = mats
        self._losses: NDArray[np.float64] | None = None

    # ------------------------------------------------------------------ fitting

    @classmethod
    def fit(
        cls,
        object_poses: Any,
        max_iter: int = KARCHER_MAX_ITER,
        tol: float = KARCHER_TOL,
    ) -> TaskManifold:
        """Fit the manifold to demonstrated object poses ``T_so``.

        Args:
            object_poses: ``(N, 4, 4)`` poses (any leading shape is flattened), a list of
                per-episode ``(T_i, 4, 4)`` arrays, or a list of episode dicts with a ``"T_so"``
                entry (the dataset format of ``gromp_envs.data``).
            max_iter: iteration cap of the geodesic mean.
            tol: convergence tolerance of the geodesic mean (norm of the tangent update).

        Returns:
            A new :class:`TaskManifold`.

        Degenerate data has a defined result. If every pose has the same rotation as the mean
        (``max ||omega|| < SCALE_EPS``) the rotation scale is 1, the rotational twist part is
        exactly zero and its three directions get zero singular values, so any projection with
        ``dim < 6`` that keeps only the non-zero axes removes rotation changes. The same holds for
        a zero translation spread. With a single pose (or identical poses) every twist is zero,
        all singular values are 0, ``components`` is the identity and the loss ratio is defined
        as 0, so ``L^i = i / 6``.

        Raises:
            ValueError: on no poses, NaN/inf entries, or non-rigid matrices.
            TypeError: on an unsupported container.
        """
        T = _collect_poses(object_poses)
        if max_iter < 1:
            raise ValueError(f"TaskManifold.fit: max_iter must be >= 1, got {max_iter}")
        n = T.shape[0]
        mean, twists = _karcher_mean(T, np.full(n, 1.0 / n), max_iter, tol)
        twists = np.ascontiguousarray(twists.T)  # (N, 6)
        max_w = np.sqrt((twists[:, :3] ** 2).sum(axis=1)).max()
        max_v = np.sqrt((twists[:, 3:] ** 2).sum(axis=1)).max()
        scale = np.array(
            [max_w if max_w >= SCALE_EPS else 1.0, max_v if max_v >= SCALE_EPS else 1.0]
        )
        Xn = _normalize(twists, scale)
        if not Xn.any():
            components = np.eye(6)
            sv = np.zeros(6)
        else:
            X = Xn if Xn.shape[0] >= 6 else np.vstack([Xn, np.zeros((6 - Xn.shape[0], 6))])
            # Xi* = Q R (Householder, backward stable) and R = U' Sigma P^T share Sigma and P
            # with Xi*; this is several times faster than an SVD of the tall matrix.
            _, sv, Vt = np.linalg.svd(np.linalg.qr(X, mode="r"))
            components = _fix_signs(Vt.T)
        return cls(mean, components, sv, scale, twists)

    # ------------------------------------------------------------------ derived quantities

    @property
    def n_poses(self) -> int:
        """Number of poses the manifold was fitted on."""
        return int(self.twists.shape[0])

    @property
    def normalized_twists(self) -> NDArray[np.float64]:
        """``(N, 6)`` normalised twists ``xi*_n`` of the fitted poses."""
        return _normalize(self.twists, self.scale)

    def projection_loss(self) -> NDArray[np.float64]:
        """The seven projection losses ``L_proj^i``, ``i = 0..6`` (paper eq. ``proj_loss``).

        ``L^i = sum_t ||xi*_n,t - xi^i_n,t|| / sum_t ||xi*_n,t|| + i / 6``; the ratio is 0 when
        every twist is zero. ``L^0 = 1`` and ``L^6 = 1`` (up to round-off) by construction.

        Returns:
            A fresh ``(7,)`` float64 array.
        """
        if self._losses is None:
            Y = self.normalized_twists @ self.components  # coordinates on the PGA axes
            sq = Y * Y
            # ||xi_n - xi_n P_i P_i^T|| = norm of the coordinates i..5 (P is orthonormal).
            tail = np.cumsum(sq[:, ::-1], axis=1)[:, ::-1]  # tail[:, i] = sum_{j >= i}
            resid = np.sqrt(np.concatenate([tail, np.zeros((len(Y), 1))], axis=1))
            total = resid[:, 0].sum()
            ratio = resid.sum(axis=0) / total if total > 0 else np.zeros(N_DIMS)
            self._losses = ratio + np.arange(N_DIMS) / 6.0
        return self._losses.copy()

    @property
    def best_dim(self) -> int:
        """``argmin_i L_proj^i`` (lowest index on ties): the prior's preferred dimension."""
        return int(np.argmin(self.projection_loss()))

    # ------------------------------------------------------------------ projection

    @staticmethod
    def _check_dim(dim: Any) -> int:
        if isinstance(dim, bool) or not isinstance(dim, int | np.integer):
            raise TypeError(f"dim must be an int in 0..6, got {type(dim).__name__}")
        if not 0 <= dim <= 6:
            raise ValueError(f"dim must be in 0..6, got {dim}")
        return int(dim)

    def project(self, T: ArrayLike, dim: int) -> NDArray[np.float64]:
        """Project object poses onto the ``dim``-dimensional task manifold.

        ``proj(T) = M exp(((log(M^-1 T) / s) P_dim P_dim^T) * s)`` (paper, "Trajectory
        Rollout"). ``dim = 6`` is the identity up to round-off. ``dim = 0`` maps every pose to
        the mean ``M``: this is what the paper's formula gives (``Xi^0_P = 0``), although one
        sentence of the paper calls ``i = 0`` "a case of no projection"; the mathematics is
        implemented here.

        Args:
            T: object poses ``(..., 4, 4)`` in the world frame.
            dim: number of PGA axes kept, 0..6.

        Returns:
            Projected poses, same shape as ``T``, float64.

        Raises:
            ValueError: on a bad shape, NaN/inf, a non-rigid matrix or ``dim`` out of range.
            TypeError: if ``dim`` is not an int.
        """
        dim = self._check_dim(dim)
        return self._project_unchecked(check_rigid(T, name="T"), dim, residual=False)[0]

    def residual(self, T: ArrayLike, dim: int) -> NDArray[np.float64]:
        """Norm of the off-manifold part of ``T`` in normalised twist space.

        ``|| (xi_n P)[dim:] ||`` with ``xi_n = log(M^-1 T) / s``: the distance the projection
        onto ``dim`` axes removes. Zero for poses on the manifold.

        Returns:
            ``T.shape[:-2]`` float64 array.
        """
        dim = self._check_dim(dim)
        T = check_rigid(T, name="T")
        xi = _relative_log_soa(self.mean, T.reshape(-1, 4, 4), self._feat_map)
        return self._residual_of(xi, dim).reshape(T.shape[:-2])

    def _residual_of(self, xi: NDArray[np.float64], dim: int) -> NDArray[np.float64]:
        """Residuals ``(n,)`` of ``(6, n)`` twists at the mean."""
        Y = self.components.T @ (xi / self._scale6[:, None])
        return np.sqrt(np.add.reduce(Y[dim:] ** 2, axis=0))

    def _project_unchecked(
        self, T: NDArray[np.float64], dim: int, residual: bool
    ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """:meth:`project` (and optionally :meth:`residual` from the same log map) without
        input checks, for callers whose poses are rigid by construction (the wrapper)."""
        lead = T.shape[:-2]
        xi = _relative_log_soa(self.mean, T.reshape(-1, 4, 4), self._feat_map)
        out = _se3_exp_soa(_matmul_cols(self._proj_mats[dim], xi), self._mean_map)
        res = self._residual_of(xi, dim).reshape(lead) if residual else None
        return out.reshape(lead + (4, 4)), res

    # ------------------------------------------------------------------ persistence

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the manifold to ``path`` as an uncompressed ``.npz`` (exact path, no suffix added).

        Layout (``format_version`` 1): ``kind`` (str ``"gromp.TaskManifold"``),
        ``format_version`` (int), ``mean`` (4, 4), ``components`` (6, 6),
        ``singular_values`` (6,), ``scale`` (2,), ``twists`` (N, 6), all float64.
        """
        with open(path, "wb") as f:
            np.savez(
                f,
                kind=np.array(FILE_KIND),
                format_version=np.array(FORMAT_VERSION),
                mean=self.mean,
                components=self.components,
                singular_values=self.singular_values,
                scale=self.scale,
                twists=self.twists,
            )

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> TaskManifold:
        """Read a manifold written by :meth:`save`.

        Raises:
            ValueError: if the file is not a readable ``.npz`` (corrupt/truncated), is not a
                task-manifold file, has another ``format_version``, misses an entry or holds
                inconsistent arrays.
            FileNotFoundError: if ``path`` does not exist.
        """
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except FileNotFoundError:
            raise
        except (zipfile.BadZipFile, OSError, EOFError, ValueError, KeyError) as e:
            raise ValueError(f"{path}: not a readable task-manifold .npz file ({e})") from e
        kind = data.get("kind")
        if kind is None or kind.shape != () or str(kind) != FILE_KIND:
            raise ValueError(f"{path}: not a task-manifold file (kind={kind!r})")
        version = data.get("format_version")
        if version is None or version.shape != () or int(version) != FORMAT_VERSION:
            raise ValueError(
                f"{path}: unsupported task-manifold format_version {version!r} "
                f"(this code reads version {FORMAT_VERSION})"
            )
        missing = [k for k in _ARRAY_KEYS if k not in data]
        if missing:
            raise ValueError(f"{path}: task-manifold file misses entries {missing}")
        try:
            return cls(**{k: data[k] for k in _ARRAY_KEYS})
        except ValueError as e:
            raise ValueError(f"{path}: invalid task-manifold data: {e}") from e

    def __repr__(self) -> str:
        sv = np.array2string(self.singular_values, precision=3)
        return (
            f"TaskManifold(n_poses={self.n_poses}, singular_values={sv}, best_dim={self.best_dim})"
        )
