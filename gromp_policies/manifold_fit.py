"""Fitting a task manifold: :meth:`TaskManifold.fit`, its defaults and its warnings.

:class:`ManifoldFitMethods` holds the fitting methods of
:class:`~gromp_policies.manifold.TaskManifold`, which inherits them (they are called as
``TaskManifold.fit(...)``): ``fit`` itself, ``_fit_core`` (the PGA of the ``"paper"`` and
``"goal"`` variants; another variant's class overrides it) and ``refit``. A fit checks its
options and demonstrations (:mod:`gromp_policies.manifold_inputs`), decides whether a
multi-turn spin is factored out (:func:`_resolve_spin`), fits the variant on the despun episodes
and, for the tube projection, the tubes (:func:`_fit_episodes`), records the metadata, and ends
with the held-out check of :mod:`gromp_policies.manifold_coverage`.

The defaults of a fit are here: the package's GrOMP (:data:`DEFAULT_VARIANT`,
:data:`DEFAULT_PROJECTION`, :data:`DEFAULT_TOLERANCE`) and :data:`PAPER`, the options that give
the paper's method exactly.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_policies.lie import KARCHER_MAX_ITER, KARCHER_TOL, karcher_mean, relative_log_soa
from gromp_policies.manifold_inputs import (
    FRAMES,
    check_frame,
    collect_episodes,
    split_spin,
    variant_class,
)
from gromp_policies.manifold_pga import final_pose_mean, pga
from gromp_policies.manifold_spin import check_axis, despin, spin_spread
from gromp_policies.manifold_tube import (
    DEFAULT_TUBE_BINS,
    DEFAULT_TUBE_MARGIN,
    DEFAULT_TUBE_QUANTILE,
    check_projection,
    check_tube_options,
    fit_tubes,
)
from gromp_policies.manifold_variants import get_variant, variant_names

if TYPE_CHECKING:
    from gromp_policies.manifold import TaskManifold

#: Variant :meth:`TaskManifold.fit` uses unless told otherwise.
DEFAULT_VARIANT = "goal"
#: Projection mode :meth:`TaskManifold.fit` uses unless told otherwise (see
#: :mod:`gromp_policies.manifold_tube`).
DEFAULT_PROJECTION = "tube"
#: The paper's method exactly: ``TaskManifold.fit(demos, **PAPER)``.
PAPER: dict[str, Any] = {"variant": "paper", "projection": "hard", "spin_axis": None}
#: Fewest poses :meth:`TaskManifold.fit` accepts: one per PGA axis.
MIN_POSES = 6
#: Default tolerance (m) of the held-out check in :meth:`TaskManifold.fit`: the smallest radial
#: clearance of the four GrOMP tasks (USB-A, 0.15 mm). Pass your task's clearance instead.
DEFAULT_TOLERANCE = 1.5e-4
#: Folds (by episode) of the held-out check of :meth:`TaskManifold.coverage`.
COVERAGE_FOLDS = 5


class ManifoldCoverageWarning(UserWarning):
    """Raised (as a warning) by :meth:`TaskManifold.fit` when the demonstrations are too few for
    the prior's dimension; the message carries the held-out numbers."""


class ManifoldPreconditionWarning(UserWarning):
    """Issued by :meth:`TaskManifold.fit` when the demonstrations break an assumption of the
    paper's PGA (a rotation spread beyond the log map's range) and nothing handles it."""


def _fit_episodes(
    episodes: list[NDArray[np.float64]],
    variant: str,
    frame: str,
    max_iter: int,
    tol: float,
    options: dict[str, Any],
) -> TaskManifold:
    """Fit ``variant`` on checked episodes; ``options`` holds the variant's own options and
    ``projection``, ``spin_axis`` (resolved: None or an axis), ``tube_bins``, ``tube_margin``,
    ``tube_quantile``."""
    opts = dict(options)
    projection = opts.pop("projection", "hard")
    axis = opts.pop("spin_axis", None)
    bins = opts.pop("tube_bins", DEFAULT_TUBE_BINS)
    margin = opts.pop("tube_margin", DEFAULT_TUBE_MARGIN)
    quantile = opts.pop("tube_quantile", DEFAULT_TUBE_QUANTILE)
    if axis is not None:
        a, reference = split_spin(axis)
        episodes = [despin(e, a, reference)[0] for e in episodes]
    m = variant_class(variant)._fit_core(episodes, variant, frame, max_iter, tol, opts)
    tube = None
    if projection == "tube":
        Y = m.normalized_twists @ m.components
        tube = fit_tubes(Y, Y[m.episode_ends - 1].mean(axis=0), bins, margin, quantile)
    m._set_projection(projection, tube, axis)
    m._tube_options = (bins, margin, quantile)
    m._fit_options = dict(opts)  # the variant's own options, for refit and the coverage check
    return m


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


class ManifoldFitMethods:
    """The fitting methods of :class:`~gromp_policies.manifold.TaskManifold` (see the module
    docstring); not used on its own."""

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
        tube_quantile: float = DEFAULT_TUBE_QUANTILE,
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
                or ``"tube"`` (clamp them to the central ``1 - 2 tube_quantile`` of the
                demonstrations at the pose's progress, see :mod:`gromp_policies.manifold_tube`;
                ``tube_quantile=0``: their full range). Default: ``"tube"`` for the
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
                of its width (``projection="tube"``; default 0).
            tube_quantile: ``q`` in ``[0, 0.5)``: at each progress the tube spans the
                ``[q, 1 - q]`` quantiles of the demonstrated coordinates (default 0.1, the
                central 80 %; ``0``: all of them, the previous default with ``tube_margin=0.25``;
                ``projection="tube"``, see :mod:`gromp_policies.manifold_tube`).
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
                of another task or env id. Trajectories read from a dataset by
                :func:`gromp_envs.data.object_pose_trajectories` bring its task, env id and
                dataset id (``metadata`` given here overrides them).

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
        frame = check_frame(frame)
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
        episodes = collect_episodes(trajectories, FRAMES[frame])
        n = int(sum(len(e) for e in episodes))
        if n < MIN_POSES:
            raise ValueError(
                f"TaskManifold.fit needs at least {MIN_POSES} poses to define its "
                f"{MIN_POSES} PGA axes, got {n} pose(s) in {len(episodes)} trajectory(ies)"
            )
        check_tube_options(tube_bins, tube_margin, tube_quantile)
        axis = _resolve_spin(episodes, spin_axis)
        options.update(
            projection=projection,
            spin_axis=axis,
            tube_bins=tube_bins,
            tube_margin=tube_margin,
            tube_quantile=tube_quantile,
        )
        m = _fit_episodes(episodes, variant, frame, max_iter, tol, options)
        # a dataset's task and env id (``object_pose_trajectories``), then what the caller says
        found = getattr(trajectories, "metadata", None)
        meta = {**(found if isinstance(found, dict) else {}), **dict(metadata or {})}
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
        bins, margin, quantile = self._tube_options
        options = self._options() | {
            "projection": self.projection,
            "spin_axis": self.spin_frame,
            "tube_bins": bins,
            "tube_margin": margin,
            "tube_quantile": quantile,
        }
        return _fit_episodes(
            episodes, self.variant, self.frame, KARCHER_MAX_ITER, KARCHER_TOL, options
        )

    def _options(self) -> dict[str, Any]:
        """Variant options needed to refit: those it was fitted with (none for ``"paper"`` /
        ``"goal"``). A variant whose options can be read back from its own arrays may override
        this (``"phase"`` does); otherwise :meth:`save` stores them."""
        return dict(getattr(self, "_fit_options", None) or {})
