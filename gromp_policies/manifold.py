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

* ``"paper"``: exactly the steps above (``gromp_policies.manifold.PAPER`` holds the paper's
  fit options).
* ``"goal"`` (the default, :data:`DEFAULT_VARIANT`, with the tube projection): the same PGA
  with the tangent space *anchored at the assembled pose*: ``M`` is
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

:class:`TaskManifold` is put together from this module and its siblings: here the constructor
(the checks of the fitted fields), the derived quantities (losses, best dimension, coverage)
and the tables of variants and projection modes; the fit is in :mod:`gromp_policies.manifold_fit`,
the projection in :mod:`gromp_policies.manifold_projection`, save and load in
:mod:`gromp_policies.manifold_file`, the PGA arithmetic in :mod:`gromp_policies.manifold_pga`
and the checks of the inputs in :mod:`gromp_policies.manifold_inputs`. On short chunks
:meth:`TaskManifold.project` evaluates the same formulas with the fused kernel of
:mod:`gromp_policies.manifold_fused` (a speed path only). Every name this module held before it
was split is still importable from here.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

# ``from M import name as name`` marks a re-export: a name this module defined or imported before
# it was split, kept importable from here (new code imports it from M).
from gromp_policies.lie import KARCHER_MAX_ITER as KARCHER_MAX_ITER
from gromp_policies.lie import KARCHER_TOL as KARCHER_TOL
from gromp_policies.lie import (
    check_rigid,
    left_mult_map,
    relative_features_map,
    se3_exp_soa,
)
from gromp_policies.lie import karcher_mean as karcher_mean
from gromp_policies.lie import matmul_cols as matmul_cols
from gromp_policies.lie import relative_log_soa as relative_log_soa
from gromp_policies.manifold_file import FILE_KIND as FILE_KIND
from gromp_policies.manifold_file import FORMAT_VERSION as FORMAT_VERSION
from gromp_policies.manifold_file import MAX_REACH as MAX_REACH
from gromp_policies.manifold_file import MAX_SCALE as MAX_SCALE
from gromp_policies.manifold_file import READABLE_VERSIONS as READABLE_VERSIONS
from gromp_policies.manifold_file import ManifoldFileMethods
from gromp_policies.manifold_fit import COVERAGE_FOLDS, DEFAULT_TOLERANCE, ManifoldFitMethods
from gromp_policies.manifold_fit import DEFAULT_PROJECTION as DEFAULT_PROJECTION
from gromp_policies.manifold_fit import DEFAULT_VARIANT as DEFAULT_VARIANT
from gromp_policies.manifold_fit import MIN_POSES as MIN_POSES
from gromp_policies.manifold_fit import PAPER as PAPER
from gromp_policies.manifold_fit import ManifoldCoverageWarning as ManifoldCoverageWarning
from gromp_policies.manifold_fit import ManifoldPreconditionWarning as ManifoldPreconditionWarning
from gromp_policies.manifold_fused import FUSED_MAX_BATCH as FUSED_MAX_BATCH
from gromp_policies.manifold_fused import fused_maps
from gromp_policies.manifold_fused import fused_project as fused_project
from gromp_policies.manifold_inputs import FRAMES as FRAMES
from gromp_policies.manifold_inputs import (
    check_episode_ends,
    check_frame,
    check_variant,
    split_spin,
)
from gromp_policies.manifold_pga import N_DIMS, loss_from_residuals, normalize_twists
from gromp_policies.manifold_pga import QR_BLOCK as QR_BLOCK
from gromp_policies.manifold_pga import SCALE_EPS as SCALE_EPS
from gromp_policies.manifold_pga import final_pose_mean as final_pose_mean
from gromp_policies.manifold_pga import pga as pga
from gromp_policies.manifold_pga import pga_axes as pga_axes
from gromp_policies.manifold_pga import tall_qr_r as tall_qr_r
from gromp_policies.manifold_projection import ManifoldProjectionMethods
from gromp_policies.manifold_spin import check_axis as check_axis
from gromp_policies.manifold_spin import despin as despin
from gromp_policies.manifold_spin import respin as respin
from gromp_policies.manifold_spin import spin_spread as spin_spread
from gromp_policies.manifold_tube import (
    DEFAULT_TUBE_BINS,
    DEFAULT_TUBE_MARGIN,
    DEFAULT_TUBE_QUANTILE,
    PROJECTIONS,
    Tube,
    check_projection,
)
from gromp_policies.manifold_tube import fit_tubes as fit_tubes
from gromp_policies.manifold_variants import BUILTIN_VARIANTS, get_variant, variant_names
from gromp_policies.manifold_variants import VARIANTS as _BUILTIN_VARIANT_NAMES

#: Names of the built-in manifold variants, the paper's first (see the module docstring; the
#: registry, with :func:`~gromp_policies.manifold_variants.register_variant` for new ones, is
#: :mod:`gromp_policies.manifold_variants`).
VARIANTS: tuple[str, ...] = _BUILTIN_VARIANT_NAMES
#: Built-in variants with one set of PGA axes, which ``projection="tube"`` applies to
#: (``ManifoldVariant.tube``).
TUBE_VARIANTS: tuple[str, ...] = tuple(v.name for v in BUILTIN_VARIANTS if v.tube)


class TaskManifold(ManifoldFitMethods, ManifoldProjectionMethods, ManifoldFileMethods):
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
    #: ``(tube_bins, tube_margin, tube_quantile)`` a refit uses (set by :meth:`fit`).
    _tube_options: tuple[int, float, float] = (
        DEFAULT_TUBE_BINS,
        DEFAULT_TUBE_MARGIN,
        DEFAULT_TUBE_QUANTILE,
    )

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
        variant = check_variant(variant)
        if get_variant(variant).load_class() is not type(self):
            own = [v for v in variant_names() if get_variant(v).load_class() is type(self)]
            raise ValueError(
                f"{type(self).__name__} holds the variants {own}, "
                f"not {variant!r} (use TaskManifold.fit or TaskManifold.load)"
            )
        frame = check_frame(frame)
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
        ends = check_episode_ends(episode_ends, twists.shape[0])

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
            axis, reference = split_spin(spin_axis)
            self.spin_axis, self.spin_reference = axis, reference
            axis.flags.writeable = False
            reference.flags.writeable = False

    @property
    def spin_frame(self) -> NDArray[np.float64] | None:
        """``(4, 3)``: the spin axis (row 0) and the reference rotation (rows 1-3), or None."""
        if self.spin_axis is None:
            return None
        return np.vstack([self.spin_axis, self.spin_reference])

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

    def __repr__(self) -> str:
        sv = np.array2string(self.singular_values, precision=3)
        return (
            f"{type(self).__name__}(variant={self.variant!r}, frame={self.frame!r}, "
            f"n_episodes={self.n_episodes}, n_poses={self.n_poses}, singular_values={sv}, "
            f"best_dim={self.best_dim})"
        )
