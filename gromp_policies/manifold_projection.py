"""The rollout projection of a task manifold: ``proj(T)``, its residual and the twist helpers.

:class:`ManifoldProjectionMethods` holds the methods of
:class:`~gromp_policies.manifold.TaskManifold` (which inherits them) that move poses onto the
``dim``-dimensional sub-manifold of the paper's "Trajectory Rollout" section,

    proj(T) = M exp(unnorm(norm(log(M^-1 T)) P_i P_i^T)),

and that measure what this removes (``residual``). A short chunk goes through the fused kernel
of :mod:`gromp_policies.manifold_fused`; the generic path here factors a spin out
(:mod:`gromp_policies.manifold_spin`), takes the log map at the anchor, projects the twists
(with the hard projection's matrices, or the clamp of :mod:`gromp_policies.manifold_tube`),
maps them back with the exponential and puts the spin back. The ``"phase"`` variant replaces
the twist-level steps (``_project_twists``, ``_residual_of``, ``_project_and_residual``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_policies.lie import check_rigid, matmul_cols, relative_log_soa, se3_exp_soa
from gromp_policies.manifold_fused import FUSED_MAX_BATCH, fused_project
from gromp_policies.manifold_pga import N_DIMS
from gromp_policies.manifold_spin import despin, respin


class ManifoldProjectionMethods:
    """The projection methods of :class:`~gromp_policies.manifold.TaskManifold` (see the module
    docstring); not used on its own."""

    def _prepare(
        self, T: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """``(n, 4, 4)`` poses the manifold works on (spin factored out) and the spin removed."""
        T = T.reshape(-1, 4, 4)
        if self.spin_axis is None:
            return T, None
        return despin(T, self.spin_axis, self.spin_reference)

    def _projection_matrices(self, components: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(7, 6, 6)`` projections in un-normalised twist space, one per dim:
        ``xi' = diag(s) P_i P_i^T diag(1/s) xi`` (normalise, project, un-normalise)."""
        mats = np.zeros((N_DIMS, 6, 6))
        for i in range(N_DIMS):
            Pi = components[:, :i]
            mats[i] = (Pi @ Pi.T) * (self._scale6[:, None] / self._scale6[None, :])
        mats.flags.writeable = False
        return mats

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
