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

Variants (``TaskManifold.fit(trajectories, variant=NAME)``, names in :data:`VARIANTS`; the
registry, where a new variant is one ``register_variant`` call, is
:mod:`gromp_policies.manifold_variants`):

* ``"paper"`` (default): exactly the steps above.
* ``"goal"``: the same PGA with the tangent space *anchored at the assembled pose*: ``M`` is
  replaced by ``G``, the geodesic mean of the demonstrations' final poses, so
  ``xi* = log(G^-1 T_so)`` and ``proj(T) = G exp(unnorm(norm(log(G^-1 T)) P_i P_i^T))``. The goal
  ``G`` lies on every sub-manifold (``xi = 0`` projects to itself), and the projection is an
  orthogonal projection in normalised twist coordinates, so it never moves a pose further
  from ``G`` in that metric.
* ``"phase"``: a progress-indexed (local) manifold, see
  :class:`gromp_policies.manifold_phase.PhaseManifold`: the goal-anchored PGA computed per
  phase of progress (normalised distance to the goal), blended between neighbouring phases,
  and the identity inside the demonstrations' own scatter of assembled poses.

Every variant keeps the paper's normalisation, its projection loss ``L_proj^i`` (the ratio of
summed residuals of the variant's own projection over the summed twist norms, plus ``i/6``)
and therefore the bandit's prior ``Q_0 = 1 - L_proj``.

The manifold may be fitted on object poses ``T_so`` (``frame="object"``, the paper) or on tool
poses ``T_st`` (``frame="tool"``, the ablation the paper argues against); the frame is
recorded so that :class:`~gromp_policies.wrapper.GrOMPWrapper` can refuse a mismatch.

:meth:`TaskManifold.coverage` checks on held-out demonstrations whether there are enough of
them for each dimension; :meth:`TaskManifold.fit` warns (:class:`ManifoldCoverageWarning`) with
the numbers when the prior's dimension moves held-out assembled poses by more than a tolerance.

Twists are only meaningful inside the injectivity radius of the log map: object rotations more
than ``pi`` away from the mean wrap around (a multi-turn screw is not a straight line in the
tangent space). Keep the demonstrated rotation spread below ``pi`` about the mean.

:meth:`TaskManifold.project` on short chunks runs the same formulas through the fused kernel of
:mod:`gromp_policies.manifold_fused` (a speed path only; this module is the definition).

Size: the paper's PGA (fit, projection, loss, save/load) in one class; the fused fast path is in
:mod:`gromp_policies.manifold_fused`.
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_policies.lie import (
    KARCHER_MAX_ITER,
    KARCHER_TOL,
    check_rigid,
    karcher_mean,
    left_mult_map,
    matmul_cols,
    relative_features_map,
    relative_log_soa,
    se3_exp_soa,
)
from gromp_policies.manifold_fused import FUSED_MAX_BATCH, fused_maps, fused_project
from gromp_policies.manifold_spin import check_axis, despin, respin, spin_spread
from gromp_policies.manifold_tube import (
    DEFAULT_TUBE_BINS,
    DEFAULT_TUBE_MARGIN,
    PROJECTIONS,
    Tube,
    check_projection,
    fit_tubes,
)
from gromp_policies.manifold_variants import BUILTIN_VARIANTS, get_variant, variant_names
from gromp_policies.manifold_variants import VARIANTS as _BUILTIN_VARIANT_NAMES

_MAX = np.maximum.reduce

#: Version of the ``.npz`` layout written by :meth:`TaskManifold.save` (1: paper variant only;
#: 2: variants and frames; 3: projection mode, tube and spin axis).
FORMAT_VERSION = 3
#: Layout versions :meth:`TaskManifold.load` reads.
READABLE_VERSIONS = (1, 2, 3)
#: A loaded manifold whose mean lies farther than this from the world origin (metres) is refused.
MAX_REACH = 10.0
#: A loaded manifold with a twist scale above this (metres or radians) is refused.
MAX_SCALE = 10.0
#: Value of the ``kind`` entry identifying a task-manifold file.
FILE_KIND = "gromp.TaskManifold"
#: Number of candidate projection dimensions (arms): ``dim = 0 .. 6``.
N_DIMS = 7
#: A rotation (rad) or translation (m) spread whose maximum norm is below this is degenerate.
SCALE_EPS = 1e-12

#: Names of the built-in manifold variants, the paper's first (see the module docstring; the
#: registry, with :func:`~gromp_policies.manifold_variants.register_variant` for new ones, is
#: :mod:`gromp_policies.manifold_variants`).
VARIANTS: tuple[str, ...] = _BUILTIN_VARIANT_NAMES
#: Variant :meth:`TaskManifold.fit` uses unless told otherwise.
DEFAULT_VARIANT = "goal"
#: Projection mode :meth:`TaskManifold.fit` uses unless told otherwise (see
#: :mod:`gromp_policies.manifold_tube`).
DEFAULT_PROJECTION = "tube"
#: The paper's method exactly: ``TaskManifold.fit(demos, **PAPER)``.
PAPER: dict[str, Any] = {"variant": "paper", "projection": "hard", "spin_axis": None}
#: Fewest poses :meth:`TaskManifold.fit` accepts: one per PGA axis.
MIN_POSES = 6
#: Built-in variants with one set of PGA axes, which ``projection="tube"`` applies to
#: (``ManifoldVariant.tube``).
TUBE_VARIANTS: tuple[str, ...] = tuple(v.name for v in BUILTIN_VARIANTS if v.tube)
#: Pose frames a manifold can be fitted in, and the episode-dict key each one reads.
FRAMES: dict[str, str] = {"object": "T_so", "tool": "T_st"}
#: Default tolerance (m) of the held-out check in :meth:`TaskManifold.fit`: the smallest radial
#: clearance of the four GrOMP tasks (USB-A, 0.15 mm). Pass your task's clearance instead.
DEFAULT_TOLERANCE = 1.5e-4
#: Folds (by episode) of the held-out check of :meth:`TaskManifold.coverage`.
COVERAGE_FOLDS = 5

_ARRAY_KEYS = ("mean", "components", "singular_values", "scale", "twists")
_TUBE_KEYS = ("centres", "lower", "upper", "goal")
#: Rows per block of the tall QR factorisation in :meth:`TaskManifold.fit`.
_QR_BLOCK = 1024


def _as_pose_array(arr: Any, what: str) -> NDArray[np.float64]:
    a = np.asarray(arr, dtype=np.float64)
    if a.ndim < 2 or a.shape[-2:] != (4, 4):
        raise ValueError(f"TaskManifold.fit: {what} must be (..., 4, 4) poses, got {a.shape}")
    return a


def _collect_episodes(trajectories: Any, key: str) -> list[NDArray[np.float64]]:
    """Split the accepted containers into per-episode ``(T_e, 4, 4)`` pose arrays.

    An ``(N, 4, 4)`` array (or a single ``(4, 4)`` pose) is one trajectory; an array with more
    leading axes, ``(E, T, 4, 4)`` or deeper, holds ``E`` (flattened) trajectories of ``T``
    poses; a sequence holds one trajectory (array or episode dict with ``key``) per entry.
    """
    if isinstance(trajectories, np.ndarray):
        a = _as_pose_array(trajectories, "poses")
        if a.ndim <= 3:
            eps = [a.reshape(-1, 4, 4)]
        else:
            eps = list(a.reshape(-1, a.shape[-3], 4, 4))
    elif isinstance(trajectories, Mapping):
        if key not in trajectories:
            raise ValueError(f"TaskManifold.fit: the episode dict has no {key!r} entry")
        eps = [_as_pose_array(trajectories[key], f"episode {key!r}").reshape(-1, 4, 4)]
    elif isinstance(trajectories, Sequence) and not isinstance(trajectories, str | bytes):
        if len(trajectories) == 0:
            raise ValueError("TaskManifold.fit: no episodes given")
        eps = []
        for k, ep in enumerate(trajectories):
            if isinstance(ep, Mapping):
                if key not in ep:
                    raise ValueError(f"TaskManifold.fit: episode {k} has no {key!r} entry")
                ep = ep[key]
            arr = np.asarray(ep, dtype=np.float64)
            if arr.shape[-2:] != (4, 4) or arr.ndim not in (2, 3):
                raise ValueError(
                    f"TaskManifold.fit: episode {k} must be (T_i, 4, 4) poses, got {arr.shape}"
                )
            eps.append(arr.reshape(-1, 4, 4))
    else:
        raise TypeError(
            "TaskManifold.fit expects an (N, 4, 4) or (E, T, 4, 4) array, a list of (T_i, 4, 4) "
            f"arrays or a list of episode dicts with {key!r}, got {type(trajectories).__name__}"
        )
    eps = [e for e in eps if e.shape[0] > 0]
    if not eps:
        raise ValueError("TaskManifold.fit: no poses given")
    return [check_rigid(e, name="poses") for e in eps]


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
    _, sv, Vt = np.linalg.svd(_tall_qr_r(X))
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


def _tall_qr_r(X: NDArray[np.float64]) -> NDArray[np.float64]:
    """R factor of a tall ``(N, 6)`` matrix (any row signs), by blocks of rows (TSQR).

    Blocks of :data:`_QR_BLOCK` rows keep each LAPACK call below OpenBLAS' threading threshold:
    on a busy machine its spinning helper threads make one QR of the whole matrix many times
    slower (and slow down the numpy code after it). Stacking the blocks' R factors and factoring
    again gives the R factor of ``X`` (up to row signs), with the same backward stability.
    """
    if X.shape[0] <= _QR_BLOCK:
        return np.linalg.qr(X, mode="r")
    parts = [np.linalg.qr(X[i : i + _QR_BLOCK], mode="r") for i in range(0, len(X), _QR_BLOCK)]
    return np.linalg.qr(np.vstack(parts), mode="r")


def _fix_signs(P: NDArray[np.float64]) -> NDArray[np.float64]:
    """Make SVD axes deterministic: each column's largest-magnitude entry is positive."""
    idx = np.argmax(np.abs(P), axis=0)
    signs = np.sign(P[idx, np.arange(P.shape[1])])
    signs[signs == 0] = 1.0
    return P * signs


class ManifoldCoverageWarning(UserWarning):
    """Raised (as a warning) by :meth:`TaskManifold.fit` when the demonstrations are too few for
    the prior's dimension; the message carries the held-out numbers."""


def _check_variant(variant: Any) -> str:
    return get_variant(variant).name


def _check_frame(frame: Any) -> str:
    if not isinstance(frame, str) or frame not in FRAMES:
        raise ValueError(f"frame must be one of {list(FRAMES)}, got {frame!r}")
    return frame


def _episode_ends(episode_ends: Any, n: int) -> NDArray[np.int64]:
    """Validated end indices (exclusive, increasing, last == n) of the episodes of n poses."""
    if episode_ends is None:
        ends = np.array([n], dtype=np.int64)
    else:
        ends = np.array(episode_ends)
        if ends.ndim != 1 or ends.size == 0 or not np.issubdtype(ends.dtype, np.integer):
            raise ValueError(f"episode_ends must be a non-empty 1-D int array, got {ends!r}")
        ends = ends.astype(np.int64)
        if ends[0] < 1 or np.any(np.diff(ends) < 1) or ends[-1] != n:
            raise ValueError(
                f"episode_ends must increase strictly from >= 1 to the number of poses {n}"
            )
    return ends


class TaskManifold:
    """PGA task manifold of grasped-object poses, fitted with :meth:`fit`.

    ``TaskManifold.fit(trajectories, variant=...)`` is a classmethod returning a new instance
    (of :class:`~gromp_policies.manifold_phase.PhaseManifold` for ``variant="phase"``); the
    constructor takes already-computed fields (as :meth:`load` does) and validates them.

    Attributes:
        mean: ``(4, 4)`` anchor of the tangent space: the geodesic mean ``M`` of all the
            demonstrated poses (``"paper"``), or ``G``, the geodesic mean of the demonstrations'
            final (assembled) poses (``"goal"``, ``"phase"``).
        components: ``(6, 6)`` PGA axes, columns ``p_1 .. p_6`` in normalised twist space,
            sorted by decreasing singular value; each column's largest entry is positive.
        singular_values: ``(6,)`` singular values of the normalised twist matrix (descending).
        scale: ``(2,)`` ``[max ||omega||, max ||v||]`` used for normalisation (1.0 for a
            degenerate part, see :meth:`fit`).
        twists: ``(N, 6)`` un-normalised twists ``log(mean^-1 T)`` of the fitted poses.
        variant: name of the variant (one of :data:`VARIANTS`).
        frame: ``"object"`` (fitted on ``T_so``) or ``"tool"`` (fitted on ``T_st``).
        episode_ends: ``(E,)`` exclusive end index in ``twists`` of each fitted trajectory.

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
        >>> TaskManifold.VARIANTS
        ('paper', 'goal', 'phase')
    """

    #: Names of the variants :meth:`fit` accepts (the paper's first; the default is
    #: :data:`DEFAULT_VARIANT`).
    VARIANTS: tuple[str, ...] = VARIANTS
    #: Projection modes :meth:`fit` accepts (the default is :data:`DEFAULT_PROJECTION`).
    PROJECTIONS: tuple[str, ...] = PROJECTIONS
    #: Whether the fused small-batch projection kernel applies (one projection per dim).
    _fusable = True
    #: Whether ``projection="tube"`` applies (single-chart PGA variants).
    _tube_capable = True
    #: ``(tube_bins, tube_margin)`` a refit uses (set by :meth:`fit`).
    _tube_options: tuple[int, float] = (DEFAULT_TUBE_BINS, DEFAULT_TUBE_MARGIN)

    def __init__(
        self,
        mean: ArrayLike,
        components: ArrayLike,
        singular_values: ArrayLike,
        scale: ArrayLike,
        twists: ArrayLike,
        *,
        variant: str = "paper",
        frame: str = "object",
        episode_ends: ArrayLike | None = None,
        projection: str = "hard",
        tube: Sequence[Tube] | None = None,
        spin_axis: ArrayLike | None = None,
    ) -> None:
        variant = _check_variant(variant)
        if get_variant(variant).load_class() is not type(self):
            own = [v for v in variant_names() if get_variant(v).load_class() is type(self)]
            raise ValueError(
                f"{type(self).__name__} holds the variants {own}, "
                f"not {variant!r} (use TaskManifold.fit or TaskManifold.load)"
            )
        frame = _check_frame(frame)
        mean = check_rigid(np.array(mean, dtype=np.float64), name="mean")
        if mean.shape != (4, 4):
            raise ValueError(f"mean must be a (4, 4) transform, got {mean.shape}")
        components = self._check_components(components, "components")
        singular_values = self._check_singular_values(singular_values, "singular_values")
        scale = np.array(scale, dtype=np.float64)
        if scale.shape != (2,) or not np.isfinite(scale).all() or np.any(scale <= 0):
            raise ValueError(f"scale must be 2 finite positive values, got {scale!r}")
        twists = np.array(twists, dtype=np.float64)
        if twists.ndim != 2 or twists.shape[1] != 6 or twists.shape[0] == 0:
            raise ValueError(f"twists must be a non-empty (N, 6) array, got {twists.shape}")
        if not np.isfinite(twists).all():
            raise ValueError("twists contain NaN or inf")
        ends = _episode_ends(episode_ends, twists.shape[0])

        self.mean = mean
        self.components = components
        self.singular_values = singular_values
        self.scale = scale
        self.twists = twists
        self.variant = variant
        self.frame = frame
        self.episode_ends = ends
        #: Facts about the fitted data (task, env id, dataset id, pose count; see :meth:`fit`).
        self.metadata: dict[str, Any] = {}
        for a in (mean, components, singular_values, scale, twists, ends):
            a.flags.writeable = False

        self._feat_map = relative_features_map(mean)  # flat T -> log features of M^-1 T
        self._mean_map = left_mult_map(mean)  # [R9, t, 1] of X -> (M X).flat
        self._scale6 = np.repeat(scale, 3)
        self._proj_mats = self._projection_matrices(components)
        self._fused = None
        if self._fusable and tube is None and spin_axis is None:
            # Off-manifold coordinates (rows dim..5 of P^T diag(1/s)) for the residual.
            res_mats = [(components.T / self._scale6[None, :])[i:] for i in range(N_DIMS)]
            self._fused = fused_maps(mean, self._proj_mats, res_mats)
        self._set_projection(projection, tube, spin_axis)
        self._losses: NDArray[np.float64] | None = None

    def _set_projection(
        self, projection: str, tube: Sequence[Tube] | None, spin_axis: ArrayLike | None
    ) -> None:
        """Validate and set the projection mode, its tubes (one per dim 0..5) and the spin
        axis."""
        projection = check_projection(projection)
        if projection == "tube":
            if tube is None or len(tube) != 6 or not all(isinstance(t, Tube) for t in tube):
                raise ValueError(
                    "projection='tube' needs its six Tubes, one per dim 0..5 (TaskManifold.fit "
                    "builds them)"
                )
            tube = tuple(tube)
            if not self._tube_capable:
                raise ValueError(
                    f"projection='tube' applies to the variants {list(TUBE_VARIANTS)}, "
                    f"not {self.variant!r}"
                )
        elif tube is not None:
            raise ValueError("a tube is given but projection is 'hard'")
        #: ``"hard"`` (the paper: the off-manifold coordinates are zeroed) or ``"tube"``.
        self.projection = projection
        #: The :class:`~gromp_policies.manifold_tube.Tube` of each dim 0..5 of
        #: ``projection="tube"`` (else None).
        self.tube = tube
        if tube is not None or spin_axis is not None:
            self._fused = None  # the fused kernel is the hard, spin-free projection only
        #: ``(3,)`` body-frame axis whose spin the manifold ignores, or None (see
        #: :mod:`gromp_policies.manifold_spin`).
        self.spin_axis = None
        #: ``(3, 3)`` reference rotation of the spin decomposition (None without a spin axis).
        self.spin_reference = None
        if spin_axis is not None:
            axis, reference = _split_spin(spin_axis)
            self.spin_axis, self.spin_reference = axis, reference
            axis.flags.writeable = False
            reference.flags.writeable = False

    @property
    def spin_frame(self) -> NDArray[np.float64] | None:
        """``(4, 3)``: the spin axis (row 0) and the reference rotation (rows 1-3), or None."""
        if self.spin_axis is None:
            return None
        return np.vstack([self.spin_axis, self.spin_reference])

    def _prepare(
        self, T: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """``(n, 4, 4)`` poses the manifold works on (spin factored out) and the spin removed."""
        T = T.reshape(-1, 4, 4)
        if self.spin_axis is None:
            return T, None
        return despin(T, self.spin_axis, self.spin_reference)

    @staticmethod
    def _check_components(components: ArrayLike, name: str) -> NDArray[np.float64]:
        components = np.array(components, dtype=np.float64)
        if components.shape != (6, 6) or not np.isfinite(components).all():
            raise ValueError(f"{name} must be a finite (6, 6) array, got {components.shape}")
        if np.abs(components.T @ components - np.eye(6)).max() > 1e-8:
            raise ValueError(f"{name} must be orthonormal (P^T P = I)")
        return components

    @staticmethod
    def _check_singular_values(sv: ArrayLike, name: str) -> NDArray[np.float64]:
        sv = np.array(sv, dtype=np.float64)
        if sv.shape != (6,) or not np.isfinite(sv).all() or np.any(sv < 0):
            raise ValueError(f"{name} must be 6 finite non-negative values")
        return sv

    def _projection_matrices(self, components: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(7, 6, 6)`` projections in un-normalised twist space, one per dim:
        ``xi' = diag(s) P_i P_i^T diag(1/s) xi`` (normalise, project, un-normalise)."""
        mats = np.zeros((N_DIMS, 6, 6))
        for i in range(N_DIMS):
            Pi = components[:, :i]
            mats[i] = (Pi @ Pi.T) * (self._scale6[:, None] / self._scale6[None, :])
        mats.flags.writeable = False
        return mats

    # ------------------------------------------------------------------ fitting

    @classmethod
    def fit(
        cls,
        trajectories: Any,
        variant: str = DEFAULT_VARIANT,
        *,
        frame: str = "object",
        projection: str | None = None,
        spin_axis: str | ArrayLike | None = "auto",
        n_phases: int | None = None,
        variant_options: Mapping[str, Any] | None = None,
        tube_bins: int = DEFAULT_TUBE_BINS,
        tube_margin: float = DEFAULT_TUBE_MARGIN,
        tolerance: float | None = DEFAULT_TOLERANCE,
        max_iter: int = KARCHER_MAX_ITER,
        tol: float = KARCHER_TOL,
        metadata: Mapping[str, Any] | None = None,
    ) -> TaskManifold:
        """Fit the manifold to demonstrated poses (object poses ``T_so`` by default).

        The defaults are this package's GrOMP: the goal-anchored PGA with the tube projection
        and multi-turn spins factored out. ``TaskManifold.fit(demos, **PAPER)``
        (``variant="paper", projection="hard", spin_axis=None``) is the paper's method exactly.

        Args:
            trajectories: the demonstrations: an ``(N, 4, 4)`` array (one trajectory), an
                ``(E, T, 4, 4)`` array (``E`` trajectories), a list of per-episode
                ``(T_i, 4, 4)`` arrays, or a list of episode dicts (the dataset format of
                ``gromp_envs.data``) read at ``"T_so"`` (``frame="object"``) or ``"T_st"``
                (``frame="tool"``). The last pose of each trajectory is its assembled pose
                (used by the ``"goal"`` and ``"phase"`` variants).
            variant: one of :data:`VARIANTS`: ``"paper"`` (PGA at the Karcher mean of all
                poses), ``"goal"`` (PGA at the geodesic mean of the final poses, the default) or
                ``"phase"`` (progress-indexed PGA at the final poses, see
                :class:`~gromp_policies.manifold_phase.PhaseManifold`).
            frame: ``"object"`` or ``"tool"``: which pose the trajectories hold (recorded).
            projection: ``"hard"`` (the paper: zero every coordinate off the first ``dim`` axes)
                or ``"tube"`` (clamp them to the demonstrations' own range at the pose's
                progress, see :mod:`gromp_policies.manifold_tube`). Default: ``"tube"`` for the
                ``"paper"`` and ``"goal"`` variants, ``"hard"`` for ``"phase"``.
            spin_axis: multi-turn motions (see :mod:`gromp_policies.manifold_spin`).
                ``"auto"`` (default): when the demonstrations turn the part through more than
                180 deg about one body axis, the spin about that axis is factored out (the
                manifold holds tilt and position; the commanded spin passes untouched), else
                nothing changes. ``None``: never factored (the paper); a multi-turn motion then
                gives a :class:`ManifoldPreconditionWarning` with the numbers. A 3-vector: that
                body-frame axis is factored out.
            n_phases: number of progress phases of the ``"phase"`` variant (default
                :data:`~gromp_policies.manifold_phase.DEFAULT_PHASES`); only for that variant.
            variant_options: fit options of the variant's own (its
                :attr:`~gromp_policies.manifold_variants.ManifoldVariant.options`; a variant
                added with :func:`~gromp_policies.manifold_variants.register_variant` takes its
                options here); a key it does not take is refused.
            tube_bins: progress bins of the tube (``projection="tube"``).
            tube_margin: widening of the tube beyond the demonstrations' range, as a fraction
                of its width (``projection="tube"``).
            tolerance: held-out check (see :meth:`coverage`): with two or more trajectories, a
                :class:`ManifoldCoverageWarning` is issued when the prior's dimension
                (:attr:`best_dim`) moves held-out final poses by more than ``tolerance``
                metres. ``None`` skips the check (and its cost: one refit per fold).
            max_iter: iteration cap of the geodesic mean.
            tol: convergence tolerance of the geodesic mean (norm of the tangent update).
            metadata: facts about the data to keep with the manifold (JSON-serialisable), e.g.
                ``{"task": "peg", "env_id": ..., "dataset_id": ...}``; the fit adds
                ``n_episodes``, ``n_poses``, ``variant``, ``frame``, ``projection`` and
                ``spin_axis``. Saved by :meth:`save` and read back by :meth:`load` as
                :attr:`metadata`; :class:`~gromp_policies.wrapper.GrOMPWrapper` refuses an env
                of another task or env id.

        Returns:
            A new :class:`TaskManifold`.

        Degenerate data has a defined result. If every pose has the same rotation as the anchor
        (``max ||omega|| < SCALE_EPS``) the rotation scale is 1, the rotational twist part is
        exactly zero and its three directions get zero singular values, so any projection with
        ``dim < 6`` that keeps only the non-zero axes removes rotation changes. The same holds for
        a zero translation spread. With identical poses every twist is zero, all singular values
        are 0, ``components`` is the identity and the loss ratio is defined as 0, so
        ``L^i = i / 6``.

        Raises:
            ValueError: on fewer than :data:`MIN_POSES` poses, NaN/inf entries, non-rigid
                matrices, an unknown variant, frame or projection, ``projection="tube"`` with
                ``"phase"``, ``n_phases`` given for another variant than ``"phase"``, or a
                multi-turn motion whose remaining (swing) rotation still spans more than 90 deg.
            TypeError: on an unsupported container.
        """
        spec = get_variant(variant)
        variant = spec.name
        frame = _check_frame(frame)
        if projection is None:
            projection = DEFAULT_PROJECTION if spec.tube else "hard"
        projection = check_projection(projection)
        if projection == "tube" and not spec.tube:
            tubes = [v for v in variant_names() if get_variant(v).tube]
            raise ValueError(
                f"projection='tube' applies to the variants {tubes}, not "
                f"{variant!r} (use projection='hard')"
            )
        own = dict(variant_options or {})
        if n_phases is not None:
            own["n_phases"] = n_phases
        options: dict[str, Any] = spec.check_options(own)
        if max_iter < 1:
            raise ValueError(f"TaskManifold.fit: max_iter must be >= 1, got {max_iter}")
        if tolerance is not None and not (np.isfinite(tolerance) and tolerance > 0):
            raise ValueError(f"tolerance must be a positive number or None, got {tolerance!r}")
        episodes = _collect_episodes(trajectories, FRAMES[frame])
        n = int(sum(len(e) for e in episodes))
        if n < MIN_POSES:
            raise ValueError(
                f"TaskManifold.fit needs at least {MIN_POSES} poses to define its "
                f"{MIN_POSES} PGA axes, got {n} pose(s) in {len(episodes)} trajectory(ies)"
            )
        axis = _resolve_spin(episodes, spin_axis)
        options.update(
            projection=projection, spin_axis=axis, tube_bins=tube_bins, tube_margin=tube_margin
        )
        m = _fit_episodes(episodes, variant, frame, max_iter, tol, options)
        meta = dict(metadata or {})
        try:
            json.dumps(meta)
        except TypeError as e:
            raise ValueError(f"metadata must be JSON-serialisable: {e}") from e
        meta.update(
            n_episodes=len(episodes),
            n_poses=n,
            variant=variant,
            frame=frame,
            projection=projection,
            spin_axis=None if axis is None else [float(x) for x in axis[0]],
        )
        m.metadata = meta
        if tolerance is not None and len(episodes) >= 2:
            from gromp_policies.manifold_coverage import manifold_coverage

            cov = manifold_coverage(m, tolerance, COVERAGE_FOLDS, heldout_loss=False)
            msg = cov.warning(m.best_dim)
            if msg:
                import warnings

                warnings.warn(msg, ManifoldCoverageWarning, stacklevel=2)
        return m

    @classmethod
    def _fit_core(
        cls,
        episodes: list[NDArray[np.float64]],
        variant: str,
        frame: str,
        max_iter: int,
        tol: float,
        options: dict[str, Any],
    ) -> TaskManifold:
        """Fit the ``"paper"`` or ``"goal"`` variant on checked per-episode poses."""
        T = np.concatenate(episodes, axis=0)
        n = T.shape[0]
        if get_variant(variant).anchor == "mean":
            mean, logs = karcher_mean(T, np.full(n, 1.0 / n), max_iter, tol)  # (6, N)
        else:
            mean = final_pose_mean(episodes, max_iter, tol)
            logs = relative_log_soa(mean, T)
        scale, components, sv = pga(logs)
        return cls(
            mean,
            components,
            sv,
            scale,
            np.ascontiguousarray(logs.T),
            variant=variant,
            frame=frame,
            episode_ends=np.cumsum([len(e) for e in episodes]),
        )

    def refit(self, episodes: list[NDArray[np.float64]]) -> TaskManifold:
        """The same variant, frame and options fitted on other episodes (no held-out check).

        ``episodes`` are ``(T_i, 4, 4)`` pose arrays (the coverage check's training folds).
        """
        bins, margin = self._tube_options
        options = self._options() | {
            "projection": self.projection,
            "spin_axis": self.spin_frame,
            "tube_bins": bins,
            "tube_margin": margin,
        }
        return _fit_episodes(
            episodes, self.variant, self.frame, KARCHER_MAX_ITER, KARCHER_TOL, options
        )

    def _options(self) -> dict[str, Any]:
        """Variant options needed to refit (none for ``"paper"`` / ``"goal"``)."""
        return {}

    # ------------------------------------------------------------------ derived quantities

    @property
    def n_poses(self) -> int:
        """Number of poses the manifold was fitted on."""
        return int(self.twists.shape[0])

    @property
    def n_episodes(self) -> int:
        """Number of trajectories the manifold was fitted on."""
        return int(self.episode_ends.shape[0])

    def episodes(self) -> list[NDArray[np.float64]]:
        """The fitted trajectories, ``(T_e, 4, 4)`` each, rebuilt as ``mean exp(twist)`` (with a
        :attr:`spin_axis`, the poses without their spin about it, as fitted)."""
        T = se3_exp_soa(self.twists.T, self._mean_map)
        return np.split(T, self.episode_ends[:-1])

    @property
    def normalized_twists(self) -> NDArray[np.float64]:
        """``(N, 6)`` normalised twists ``xi*_n`` of the fitted poses."""
        return normalize_twists(self.twists, self.scale)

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
            self._losses = loss_from_residuals(resid, resid[:, 0])  # dim 0 removes all
        return self._losses.copy()

    @property
    def best_dim(self) -> int:
        """``argmin_i L_proj^i`` (lowest index on ties): the prior's preferred dimension."""
        return int(np.argmin(self.projection_loss()))

    def coverage(self, tolerance: float | None = DEFAULT_TOLERANCE, folds: int = COVERAGE_FOLDS):
        """Whether the fitted demonstrations suffice for each dimension, checked on held-out ones.

        The trajectories are split by episode into ``min(folds, E)`` folds (episode ``k`` in fold
        ``k mod folds``); for each fold the same variant is refitted on the other folds and the
        final (assembled) poses of the held-out trajectories are projected at every dim
        ``0..6``. Reported per dim: how far the projection moves them (translation, mean and
        max), how much further from the training goal (the mean position of the training
        trajectories' final poses) it puts them, and the paper's loss ``L_proj^i`` evaluated on
        all held-out poses. A manifold whose projection moves an assembled pose by more than the
        task's clearance cannot keep the part in the hole, whatever the policy does.

        Args:
            tolerance: distance (m) above which a dimension is reported as too thin (the task's
                radial clearance; :data:`DEFAULT_TOLERANCE` by default); ``None``: no verdict.
            folds: number of folds (>= 2).

        Returns:
            A :class:`~gromp_policies.manifold_coverage.ManifoldCoverage` (``.format()`` prints
            it). With a single trajectory nothing can be held out: ``checked`` is false and the
            per-dim arrays are NaN.
        """
        from gromp_policies.manifold_coverage import manifold_coverage

        return manifold_coverage(self, tolerance=tolerance, folds=folds)

    # ------------------------------------------------------------------ projection

    @staticmethod
    def check_dim(dim: Any) -> int:
        """``dim`` as an int in ``0..6``; ``TypeError`` / ``ValueError`` otherwise."""
        if isinstance(dim, bool) or not isinstance(dim, int | np.integer):
            raise TypeError(f"dim must be an int in 0..6, got {type(dim).__name__}")
        if not 0 <= dim <= 6:
            raise ValueError(f"dim must be in 0..6, got {dim}")
        return int(dim)

    def project(self, T: ArrayLike, dim: int) -> NDArray[np.float64]:
        """Project poses onto the ``dim``-dimensional task manifold.

        ``proj(T) = M exp(((log(M^-1 T) / s) P_dim P_dim^T) * s)`` (paper, "Trajectory
        Rollout"; ``M`` is the variant's anchor, see :attr:`mean`; the ``"phase"`` variant blends
        per-phase axes, see its class). ``dim = 6`` is the identity up to round-off. ``dim = 0``
        maps every pose to the anchor ``M``: this is what the paper's formula gives
        (``Xi^0_P = 0``), although one sentence of the paper calls ``i = 0`` "a case of no
        projection"; the mathematics is implemented here.

        Args:
            T: poses ``(..., 4, 4)`` in the world frame (of the manifold's :attr:`frame`).
            dim: number of PGA axes kept, 0..6.

        Returns:
            Projected poses, same shape as ``T``, float64.

        Raises:
            ValueError: on a bad shape, NaN/inf, a non-rigid matrix or ``dim`` out of range.
            TypeError: if ``dim`` is not an int.
        """
        dim = self.check_dim(dim)
        T = np.asarray(T, dtype=np.float64)
        if (
            self._fused is not None
            and T.ndim >= 2
            and T.shape[-2:] == (4, 4)
            and 0 < T.size <= 16 * FUSED_MAX_BATCH
        ):
            # Short chunk: fused kernel with a built-in rigidity check; on failure (or a
            # near-pi relative rotation) the generic path below raises or computes.
            got = fused_project(self._fused, T.reshape(-1, 4, 4), dim, False, True)
            if got is not None:
                return got[0].reshape(T.shape)
        return self.project_unchecked(check_rigid(T, name="T"), dim, residual=False)[0]

    def residual(self, T: ArrayLike, dim: int) -> NDArray[np.float64]:
        """Norm of the off-manifold part of ``T`` in normalised twist space.

        ``||xi_n - proj_dim(xi_n)||`` with ``xi_n = log(M^-1 T) / s``; for the ``"paper"`` and
        ``"goal"`` variants this is ``|| (xi_n P)[dim:] ||``, the distance the projection onto
        ``dim`` axes removes. Zero for poses on the manifold.

        Returns:
            ``T.shape[:-2]`` float64 array.
        """
        dim = self.check_dim(dim)
        T = check_rigid(T, name="T")
        xi = relative_log_soa(self.mean, self._prepare(T)[0], self._feat_map)
        return self._residual_of(xi, dim).reshape(T.shape[:-2])

    @property
    def twist_scale(self) -> NDArray[np.float64]:
        """``(6,)`` per-component normalisation of twists, ``[s_omega] * 3 + [s_v] * 3``."""
        return self._scale6.copy()

    def anchor_twists(self, T: NDArray[np.float64]) -> NDArray[np.float64]:
        """Unchecked ``log(M^-1 T)`` of ``(n, 4, 4)`` rigid ``T`` at the anchor ``M = mean``, as
        ``(6, n)`` twists (structure of arrays; the input of :meth:`twist_residuals`); with a
        :attr:`spin_axis` the spin about it is factored out first."""
        return relative_log_soa(self.mean, self._prepare(T)[0], self._feat_map)

    def twist_residuals(self, xi: NDArray[np.float64], dim: int) -> NDArray[np.float64]:
        """Residuals ``(n,)`` (as :meth:`residual`) of ``(6, n)`` twists at the anchor."""
        return self._residual_of(xi, dim)

    def _residual_of(self, xi: NDArray[np.float64], dim: int) -> NDArray[np.float64]:
        """Residuals ``(n,)`` of ``(6, n)`` twists at the anchor."""
        Y = self.components.T @ (xi / self._scale6[:, None])
        return np.sqrt(np.add.reduce(Y[dim:] ** 2, axis=0))

    def _project_twists(self, xi: NDArray[np.float64], dim: int) -> NDArray[np.float64]:
        """Projected ``(6, n)`` twists (un-normalised) of ``(6, n)`` twists at the anchor."""
        if self.tube is None:
            return matmul_cols(self._proj_mats[dim], xi)
        if dim >= 6:
            return xi.copy()
        Y = self.components.T @ (xi / self._scale6[:, None])
        return (self.components @ self.tube[dim].clamp(Y, dim)) * self._scale6[:, None]

    def project_unchecked(
        self, T: NDArray[np.float64], dim: int, residual: bool
    ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """:meth:`project` (and optionally :meth:`residual` from the same log map) without
        input checks, for callers whose poses are rigid by construction (the wrapper)."""
        lead = T.shape[:-2]
        if self._fused is not None and 0 < T.size <= 16 * FUSED_MAX_BATCH:
            got = fused_project(self._fused, T.reshape(-1, 4, 4), dim, residual, False)
            if got is not None:
                out, res = got
                return out.reshape(lead + (4, 4)), None if res is None else res.reshape(lead)
        T_work, R_spin = self._prepare(T)
        xi = relative_log_soa(self.mean, T_work, self._feat_map)
        proj, res = self._project_and_residual(xi, dim, residual)
        out = se3_exp_soa(proj, self._mean_map)
        if R_spin is not None:
            out = respin(out, R_spin)
        return out.reshape(lead + (4, 4)), None if res is None else res.reshape(lead)

    def _project_and_residual(
        self, xi: NDArray[np.float64], dim: int, residual: bool
    ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """Projected twists and (optionally) residuals of ``(6, n)`` twists at the anchor."""
        return self._project_twists(xi, dim), self._residual_of(xi, dim) if residual else None

    # ------------------------------------------------------------------ persistence

    def _arrays(self) -> dict[str, NDArray[Any]]:
        """Array entries of the ``.npz`` file (besides kind, version, variant and frame)."""
        out = {k: getattr(self, k) for k in _ARRAY_KEYS} | {"episode_ends": self.episode_ends}
        out["projection"] = np.array(self.projection)
        out["spin_axis"] = np.zeros(0) if self.spin_axis is None else self.spin_frame
        if self.tube is not None:
            for i, t in enumerate(self.tube):
                for k in _TUBE_KEYS:
                    out[f"tube{i}_{k}"] = getattr(t, k)
        return out

    @staticmethod
    def _projection_kwargs(data: dict[str, NDArray[Any]]) -> dict[str, Any]:
        """``projection``, ``tube`` and ``spin_axis`` from file arrays (a version-1/2 file:
        hard projection, no spin axis)."""
        projection = str(data["projection"]) if "projection" in data else "hard"
        tube = None
        if projection == "tube":
            names = [f"tube{i}_{k}" for i in range(6) for k in _TUBE_KEYS]
            missing = [n for n in names if n not in data]
            if missing:
                raise KeyError(missing)
            tube = [
                Tube(**{k: data[f"tube{i}_{k}"] for k in _TUBE_KEYS}, n_lead=i) for i in range(6)
            ]
        axis = data.get("spin_axis")
        return {
            "projection": projection,
            "tube": tube,
            "spin_axis": None if axis is None or axis.size == 0 else axis,
        }

    @classmethod
    def _from_arrays(cls, data: dict[str, NDArray[Any]], variant: str, frame: str):
        missing = [k for k in _ARRAY_KEYS if k not in data]
        if missing:
            raise KeyError(missing)
        return cls(
            **{k: data[k] for k in _ARRAY_KEYS},
            variant=variant,
            frame=frame,
            episode_ends=data.get("episode_ends"),
            **cls._projection_kwargs(data),
        )

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the manifold to ``path`` as an uncompressed ``.npz`` (exact path, no suffix added).

        Layout (``format_version`` 2): ``kind`` (str ``"gromp.TaskManifold"``),
        ``format_version`` (int), ``variant`` and ``frame`` (str), ``mean`` (4, 4),
        ``components`` (6, 6), ``singular_values`` (6,), ``scale`` (2,), ``twists`` (N, 6),
        ``episode_ends`` (E,) int64, plus the variant's own arrays (``"phase"``:
        ``phase_components`` (K, 6, 6), ``phase_singular_values`` (K, 6), ``phase_centres``
        (K,), ``phase_edges`` (K - 1,), ``goal_radius`` ()). Version-1 files (paper variant,
        object frame, one trajectory) are still read.

        The file is written under a temporary name and renamed into place
        (:func:`gromp_envs.atomic_files.atomic_open`): an interrupted save leaves the previous file
        (or none), never a truncated one.
        """
        from gromp_envs.atomic_files import atomic_open

        with atomic_open(path, "wb") as f:
            np.savez(
                f,
                kind=np.array(FILE_KIND),
                format_version=np.array(FORMAT_VERSION),
                variant=np.array(self.variant),
                frame=np.array(self.frame),
                metadata=np.array(json.dumps(self.metadata, sort_keys=True)),
                **self._arrays(),
            )

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> TaskManifold:
        """Read a manifold written by :meth:`save` (any variant; the right class is returned).

        Raises:
            ValueError: if the file is not a readable ``.npz`` (corrupt/truncated), is not a
                task-manifold file, has an unsupported ``format_version``, misses an entry or
                holds inconsistent arrays.
            FileNotFoundError: if ``path`` does not exist.
        """
        try:
            # the file is opened here so that it is closed when numpy refuses it (np.load on a
            # path leaves the file open on a corrupt zip)
            with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except FileNotFoundError:
            raise
        except (zipfile.BadZipFile, OSError, EOFError, ValueError, KeyError) as e:
            raise ValueError(f"{path}: not a readable task-manifold .npz file ({e})") from e
        kind = data.get("kind")
        if kind is None or kind.shape != () or str(kind) != FILE_KIND:
            raise ValueError(f"{path}: not a task-manifold file (kind={kind!r})")
        version = data.get("format_version")
        if version is None or version.shape != () or int(version) not in READABLE_VERSIONS:
            raise ValueError(
                f"{path}: unsupported task-manifold format_version {version!r} "
                f"(this code reads versions {list(READABLE_VERSIONS)})"
            )
        variant, frame = "paper", "object"
        if int(version) >= 2:
            for name in ("variant", "frame"):
                if name not in data or data[name].shape != ():
                    raise ValueError(f"{path}: task-manifold file misses entries [{name!r}]")
            variant, frame = str(data["variant"]), str(data["frame"])
            if variant not in variant_names():
                raise ValueError(f"{path}: unknown manifold variant {variant!r}")
        klass = _variant_class(variant)
        try:
            m = klass._from_arrays(data, variant, frame)
        except KeyError as e:
            raise ValueError(f"{path}: task-manifold file misses entries {e.args[0]}") from e
        except ValueError as e:
            raise ValueError(f"{path}: invalid task-manifold data: {e}") from e
        # Magnitudes: a manifold of a table-top task lies within metres of the origin and its
        # twists (scaled log coordinates) are bounded; anything else is a corrupt or foreign file.
        reach = float(np.linalg.norm(m.mean[:3, 3]))
        if reach > MAX_REACH:
            raise ValueError(
                f"{path}: implausible task manifold: its mean lies {reach:.3g} m from the world "
                f"origin (more than {MAX_REACH} m)"
            )
        if float(np.max(m.scale)) > MAX_SCALE:
            raise ValueError(
                f"{path}: implausible task manifold: scale {m.scale.tolist()} (more than "
                f"{MAX_SCALE} m or rad)"
            )
        if "metadata" in data:
            try:
                meta = json.loads(str(data["metadata"]))
            except json.JSONDecodeError as e:
                raise ValueError(f"{path}: task-manifold metadata is not JSON ({e})") from e
            if not isinstance(meta, dict):
                raise ValueError(f"{path}: task-manifold metadata must be a JSON object")
            m.metadata = meta
        return m

    def __repr__(self) -> str:
        sv = np.array2string(self.singular_values, precision=3)
        return (
            f"{type(self).__name__}(variant={self.variant!r}, frame={self.frame!r}, "
            f"n_episodes={self.n_episodes}, n_poses={self.n_poses}, singular_values={sv}, "
            f"best_dim={self.best_dim})"
        )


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


def _variant_class(variant: str) -> type[TaskManifold]:
    return get_variant(variant).load_class()


def _fit_episodes(
    episodes: list[NDArray[np.float64]],
    variant: str,
    frame: str,
    max_iter: int,
    tol: float,
    options: dict[str, Any],
) -> TaskManifold:
    """Fit ``variant`` on checked episodes; ``options`` holds the variant's own options and
    ``projection``, ``spin_axis`` (resolved: None or an axis), ``tube_bins``, ``tube_margin``."""
    opts = dict(options)
    projection = opts.pop("projection", "hard")
    axis = opts.pop("spin_axis", None)
    bins = opts.pop("tube_bins", DEFAULT_TUBE_BINS)
    margin = opts.pop("tube_margin", DEFAULT_TUBE_MARGIN)
    if axis is not None:
        a, reference = _split_spin(axis)
        episodes = [despin(e, a, reference)[0] for e in episodes]
    m = _variant_class(variant)._fit_core(episodes, variant, frame, max_iter, tol, opts)
    tube = None
    if projection == "tube":
        Y = m.normalized_twists @ m.components
        tube = fit_tubes(Y, Y[m.episode_ends - 1].mean(axis=0), bins, margin)
    m._set_projection(projection, tube, axis)
    m._tube_options = (bins, margin)
    return m


class ManifoldPreconditionWarning(UserWarning):
    """Issued by :meth:`TaskManifold.fit` when the demonstrations break an assumption of the
    paper's PGA (a rotation spread beyond the log map's range) and nothing handles it."""


def _resolve_spin(
    episodes: list[NDArray[np.float64]], spin_axis: str | ArrayLike | None
) -> NDArray[np.float64] | None:
    """The body axis whose spin :meth:`TaskManifold.fit` factors out (None: none)."""
    from gromp_policies.manifold_spin import MAX_SWING

    if isinstance(spin_axis, str):
        if spin_axis != "auto":
            raise ValueError(f"spin_axis must be 'auto', None or a 3-vector, got {spin_axis!r}")
        spread = spin_spread(episodes)
        if spread is None or not spread.wraps:
            return None
        if spread.swing > MAX_SWING:
            raise ValueError(
                f"TaskManifold.fit: {spread.describe()}, and with that spin factored out the "
                f"remaining rotation still spans {np.degrees(spread.swing):.0f} deg (more than "
                f"{np.degrees(MAX_SWING):.0f}): no single screw axis explains the motion; fit "
                "the phases of the motion separately"
            )
        return np.vstack([spread.axis, spread.reference])
    if spin_axis is None:
        spread = spin_spread(episodes)
        if spread is not None and spread.wraps:
            import warnings

            warnings.warn(
                f"TaskManifold.fit: {spread.describe()}: twists wrap and the projection is not "
                "meaningful there (spin_axis='auto' factors the spin out)",
                ManifoldPreconditionWarning,
                stacklevel=3,
            )
        return None
    return np.vstack([check_axis(spin_axis), episodes[0][-1, :3, :3]])


def _split_spin(spin: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(axis (3,), reference (3, 3))`` of a ``(4, 3)`` spin frame (a bare ``(3,)`` axis: the
    identity reference)."""
    s = np.array(spin, dtype=np.float64)
    if s.shape == (3,):
        return check_axis(s), np.eye(3)
    if s.shape != (4, 3) or not np.isfinite(s).all():
        raise ValueError(
            f"spin frame must be a (3,) axis or a (4, 3) axis + reference, got {s.shape}"
        )
    reference = check_rigid(np.pad(s[1:], ((0, 1), (0, 1))) + np.diag([0, 0, 0, 1.0]))[:3, :3]
    return check_axis(s[0]), reference
