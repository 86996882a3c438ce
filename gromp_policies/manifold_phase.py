"""The ``"phase"`` task-manifold variant: a progress-indexed (local) PGA anchored at the goal.

The paper's limitation section: GrOMP "does not learn a temporal manifold". A demonstration of
an assembly starts scattered (the handoff) and converges to one assembled pose; the directions
that matter change along the way (an approach from anywhere, then a straight insertion or a
screw motion). A single PGA through the mean of all poses is a compromise that passes near,
not through, the goal. This variant keeps the paper's machinery (log map, normalisation, SVD,
loss) but indexes it by progress:

1. Anchor ``G``: the geodesic mean of the demonstrations' final (assembled) poses. Twists
   ``xi = log(G^-1 T)`` and the paper's normalisation ``xi_n = [omega / s_w, v / s_v]`` with
   ``s_w = max ||omega||``, ``s_v = max ||v||`` over all demonstrated poses.
2. Progress: the normalised distance to the goal ``rho(T) = ||xi_n||``, observable from the
   pose alone (no clock: a policy's pace differs from the demonstrator's).
3. Phases: ``K`` bins of ``rho`` with edges at the ``k/K`` quantiles of the demonstrated
   ``rho`` (equal numbers of poses; empty or tied bins are merged), phase ``0`` nearest to the
   goal. Per phase ``k`` the paper's uncentred SVD ``Xi_k = U_k Sigma_k P_k^T`` of the phase's
   normalised twists, and a centre ``c_k``, the median ``rho`` of the phase.
4. Goal zone: ``r_G = max_e rho(F_e)``, the largest normalised distance of a demonstration's
   final pose ``F_e`` from ``G``: inside it the demonstrations agree that the part is assembled
   and carry no structure the projection could use, so the projection leaves poses there alone,
   with weight ``gamma(rho) = clip(2 - rho / r_G, 0, 1)`` (1 inside ``r_G``, 0 beyond ``2 r_G``).
   Without it, the goal phase's axes (which couple rotation and translation: a tilt about the
   contact point) can move an assembled part's origin by a fraction of a millimetre (0.2 mm on
   kinesthetic peg demonstrations at dim 2).
5. Projection: with piecewise-linear weights ``beta_k(rho)`` (``sum_k beta_k = 1``, nonzero
   only for the two phases whose centres bracket ``rho``, constant beyond the first and last
   centre),

       proj_i(T) = G exp(unnorm(gamma xi_n + (1 - gamma) sum_k beta_k P_k,i P_k,i^T xi_n)),

   ``xi_n = xi_n(T)``, ``gamma = gamma(rho(T))``, ``beta_k = beta_k(rho(T))`` and ``P_k,i`` the
   first ``i`` columns of ``P_k``.

Properties (tested): every sub-manifold contains the goal (``xi = 0`` is fixed) and poses within
the goal zone are not moved at all, so the demonstrations' own assembled poses stay exactly
where they are; the map is continuous in ``T`` (no jump between phases); it is a contraction
towards the goal in normalised twist space (``||proj_i(xi_n)|| <= ||xi_n||``: a convex
combination of the identity and orthogonal projections), so projection never moves a pose
further from the goal in that metric; ``i = 6`` is the identity and ``i = 0`` maps every pose
beyond ``2 r_G`` to ``G``; with ``K = 1`` and ``r_G = 0`` it is exactly the ``"goal"`` variant.
Within a phase (``rho`` beyond the outer centres and ``2 r_G``, or at a centre) it is the
orthogonal projection onto that phase's sub-manifold, so it is idempotent there; between centres
a blend of two projections is not idempotent.

The projection loss keeps the paper's definition with this variant's projection,
``L^i = sum_t ||xi_n,t - proj_i(xi_n,t)|| / sum_t ||xi_n,t|| + i/6``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_policies.lie import relative_log_soa
from gromp_policies.manifold import TaskManifold
from gromp_policies.manifold_pga import (
    N_DIMS,
    final_pose_mean,
    loss_from_residuals,
    normalize_twists,
    pga,
    pga_axes,
)

#: Default number of progress phases of :class:`PhaseManifold`.
DEFAULT_PHASES = 4
_PHASE_KEYS = ("phase_components", "phase_singular_values", "phase_centres", "phase_edges")


def progress_phases(
    rho: ArrayLike, n_phases: int
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """Split progress values into phases of (about) equal size, phase 0 nearest to the goal.

    Args:
        rho: ``(N,)`` non-negative progress values (normalised distances to the goal).
        n_phases: requested number of phases ``K >= 1``.

    Returns:
        ``(edges (K'-1,), labels (N,), centres (K',))`` with ``K' <= K`` phases after merging
        empty or tied bins: ``labels[j] = #{edges <= rho[j]}``, ``centres`` the strictly
        increasing medians of ``rho`` per phase.
    """
    rho = np.asarray(rho, dtype=np.float64)
    if isinstance(n_phases, bool) or not isinstance(n_phases, int | np.integer) or n_phases < 1:
        raise ValueError(f"n_phases must be an int >= 1, got {n_phases!r}")
    edges = np.quantile(rho, np.arange(1, n_phases) / n_phases) if n_phases > 1 else np.zeros(0)
    edges = np.unique(edges)  # ties (many equal rho) collapse bins
    while True:
        labels = np.searchsorted(edges, rho, side="right")
        counts = np.bincount(labels, minlength=len(edges) + 1)
        centres = np.array(
            [np.median(rho[labels == k]) if counts[k] else np.nan for k in range(len(edges) + 1)]
        )
        # Drop the edge above an empty phase or between two phases with the same centre.
        bad = [
            k
            for k in range(len(edges))
            if counts[k] == 0 or counts[k + 1] == 0 or not centres[k] < centres[k + 1]
        ]
        if not bad:
            return edges, labels.astype(np.int64), centres
        edges = np.delete(edges, bad[0])


def phase_weights(rho: ArrayLike, centres: ArrayLike) -> NDArray[np.float64]:
    """Blend weights ``beta_k(rho)`` ``(K, n)``: piecewise-linear in ``rho`` between the
    (strictly increasing) phase centres, one-hot beyond the first and last centre; every column
    sums to 1."""
    rho = np.asarray(rho, dtype=np.float64).reshape(-1)
    c = np.asarray(centres, dtype=np.float64)
    K = len(c)
    W = np.zeros((K, rho.shape[0]))
    if K == 1:
        W[0] = 1.0
        return W
    k = np.clip(np.searchsorted(c, rho, side="right"), 1, K - 1)  # segment [c[k-1], c[k]]
    a = np.clip((rho - c[k - 1]) / (c[k] - c[k - 1]), 0.0, 1.0)
    cols = np.arange(rho.shape[0])
    W[k - 1, cols] = 1.0 - a
    W[k, cols] += a
    return W


class PhaseManifold(TaskManifold):
    """Progress-indexed task manifold (variant ``"phase"``), see the module docstring.

    Built by ``TaskManifold.fit(trajectories, variant="phase", n_phases=K)`` or
    :meth:`TaskManifold.load`; the constructor takes computed fields and validates them.

    Attributes (besides those of :class:`TaskManifold`, where ``mean`` is the goal ``G`` and
    ``components`` / ``singular_values`` are those of phase 0, the one at the goal):
        phase_components: ``(K, 6, 6)`` PGA axes of each phase (columns, as ``components``).
        phase_singular_values: ``(K, 6)`` singular values of each phase's twist matrix.
        phase_centres: ``(K,)`` strictly increasing median progress ``rho`` of each phase.
        phase_edges: ``(K - 1,)`` progress values separating the phases of the fit.
        goal_radius: ``r_G``, the goal zone's radius in normalised twist units (0: no zone).
    """

    _fusable = False
    _tube_capable = False

    def __init__(
        self,
        mean: ArrayLike,
        phase_components: ArrayLike,
        phase_singular_values: ArrayLike,
        phase_centres: ArrayLike,
        phase_edges: ArrayLike,
        scale: ArrayLike,
        twists: ArrayLike,
        *,
        goal_radius: float = 0.0,
        variant: str = "phase",
        frame: str = "object",
        episode_ends: ArrayLike | None = None,
        projection: str = "hard",
        tube: Any = None,
        spin_axis: ArrayLike | None = None,
    ) -> None:
        pc = np.array(phase_components, dtype=np.float64)
        if pc.ndim != 3 or pc.shape[0] < 1 or pc.shape[1:] != (6, 6):
            raise ValueError(f"phase_components must be a (K, 6, 6) array, got {pc.shape}")
        K = pc.shape[0]
        pc = np.stack(
            [self._check_components(p, f"phase_components[{k}]") for k, p in enumerate(pc)]
        )
        psv = np.array(phase_singular_values, dtype=np.float64)
        if psv.shape != (K, 6):
            raise ValueError(f"phase_singular_values must be ({K}, 6), got {psv.shape}")
        psv = np.stack([self._check_singular_values(v, "phase_singular_values") for v in psv])
        centres = np.array(phase_centres, dtype=np.float64)
        if (
            centres.shape != (K,)
            or not np.isfinite(centres).all()
            or np.any(centres < 0)
            or np.any(np.diff(centres) <= 0)
        ):
            raise ValueError(
                f"phase_centres must be {K} finite, non-negative, strictly increasing values"
            )
        edges = np.array(phase_edges, dtype=np.float64).reshape(-1)
        if edges.shape != (K - 1,) or not np.isfinite(edges).all() or np.any(np.diff(edges) < 0):
            raise ValueError(f"phase_edges must be {K - 1} finite non-decreasing values")
        goal_radius = float(goal_radius)
        if not (np.isfinite(goal_radius) and goal_radius >= 0):
            raise ValueError(f"goal_radius must be a finite non-negative number, got {goal_radius}")
        super().__init__(
            mean,
            pc[0],
            psv[0],
            scale,
            twists,
            variant=variant,
            frame=frame,
            episode_ends=episode_ends,
            projection=projection,
            tube=tube,
            spin_axis=spin_axis,
        )
        self.phase_components = pc
        self.phase_singular_values = psv
        self.phase_centres = centres
        self.phase_edges = edges
        self.goal_radius = goal_radius
        for a in (pc, psv, centres, edges):
            a.flags.writeable = False
        # (7, K * 6, 6): every phase's projection of a twist in one matrix product per dim.
        self._phase_mats = np.stack([self._projection_matrices(p) for p in pc], axis=1).reshape(
            N_DIMS, K * 6, 6
        )
        self._phase_mats.flags.writeable = False

    @property
    def n_phases(self) -> int:
        """Number of phases ``K``."""
        return int(self.phase_centres.shape[0])

    @classmethod
    def _fit_core(
        cls,
        episodes: list[NDArray[np.float64]],
        variant: str,
        frame: str,
        max_iter: int,
        tol: float,
        options: dict[str, Any],
    ) -> PhaseManifold:
        n_phases = options.get("n_phases")
        n_phases = DEFAULT_PHASES if n_phases is None else n_phases
        T = np.concatenate(episodes, axis=0)
        goal = final_pose_mean(episodes, max_iter, tol)
        logs = relative_log_soa(goal, T)  # (6, N)
        scale, _, _ = pga(logs)
        Xn = normalize_twists(np.ascontiguousarray(logs.T), scale)
        rho = np.sqrt((Xn * Xn).sum(axis=1))
        edges, labels, centres = progress_phases(rho, n_phases)
        ends = np.cumsum([len(e) for e in episodes])
        comps, svs = zip(*(pga_axes(Xn[labels == k]) for k in range(len(centres))), strict=True)
        return cls(
            goal,
            np.stack(comps),
            np.stack(svs),
            centres,
            edges,
            scale,
            np.ascontiguousarray(logs.T),
            goal_radius=float(rho[ends - 1].max()),
            variant=variant,
            frame=frame,
            episode_ends=ends,
        )

    def _options(self) -> dict[str, Any]:
        return {"n_phases": self.n_phases}

    # ------------------------------------------------------------------ projection

    def weights(self, xi: NDArray[np.float64]) -> NDArray[np.float64]:
        """Weights ``(K + 1, n)`` of ``(6, n)`` un-normalised twists at the goal: the goal
        zone's ``gamma`` (row 0), then the phases' ``(1 - gamma) beta_k``; columns sum to 1."""
        xn = xi / self._scale6[:, None]
        rho = np.sqrt(np.add.reduce(xn * xn, axis=0))
        W = np.empty((self.n_phases + 1, rho.shape[0]))
        if self.goal_radius > 0:
            W[0] = np.clip(2.0 - rho / self.goal_radius, 0.0, 1.0)
        else:
            W[0] = 0.0
        W[1:] = phase_weights(rho, self.phase_centres) * (1.0 - W[0])
        return W

    def _project_twists(
        self, xi: NDArray[np.float64], dim: int, W: NDArray[np.float64] | None = None
    ) -> NDArray[np.float64]:
        if W is None:
            W = self.weights(xi)
        Y = (self._phase_mats[dim] @ xi).reshape(self.n_phases, 6, -1)
        Y *= W[1:, None, :]
        return np.add.reduce(Y, axis=0) + W[0] * xi

    def _residual_of(
        self, xi: NDArray[np.float64], dim: int, W: NDArray[np.float64] | None = None
    ) -> NDArray[np.float64]:
        d = (xi - self._project_twists(xi, dim, W)) / self._scale6[:, None]
        return np.sqrt(np.add.reduce(d * d, axis=0))

    def _project_and_residual(
        self, xi: NDArray[np.float64], dim: int, residual: bool
    ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        proj = self._project_twists(xi, dim)
        if not residual:
            return proj, None
        d = (xi - proj) / self._scale6[:, None]
        return proj, np.sqrt(np.add.reduce(d * d, axis=0))

    def projection_loss(self) -> NDArray[np.float64]:
        """The seven losses ``L_proj^i`` with this variant's projection (paper's definition).

        ``L^i = sum_t ||xi_n,t - proj_i(xi_n,t)|| / sum_t ||xi_n,t|| + i / 6``. Poses in the goal
        zone are left alone even at ``i = 0``, so ``L^0`` is slightly below 1.
        """
        if self._losses is None:
            xi = np.ascontiguousarray(self.twists.T)
            W = self.weights(xi)
            resid = np.stack([self._residual_of(xi, i, W) for i in range(N_DIMS)], axis=1)
            xn = xi / self._scale6[:, None]
            self._losses = loss_from_residuals(resid, np.sqrt(np.add.reduce(xn * xn, axis=0)))
        return self._losses.copy()

    # ------------------------------------------------------------------ persistence

    def _arrays(self) -> dict[str, NDArray[Any]]:
        out = super()._arrays()
        out.pop("components")
        out.pop("singular_values")
        return (
            out
            | {k: getattr(self, k) for k in _PHASE_KEYS}
            | {"goal_radius": np.array(self.goal_radius)}
        )

    @classmethod
    def _from_arrays(cls, data: dict[str, NDArray[Any]], variant: str, frame: str):
        keys = ("mean", "scale", "twists") + _PHASE_KEYS
        missing = [k for k in keys if k not in data]
        if missing:
            raise KeyError(missing)
        # files written before the goal zone existed (commit 67f2f98) had none: radius 0
        radius = data.get("goal_radius", np.array(0.0))
        return cls(
            **{k: data[k] for k in keys},
            goal_radius=float(radius),
            variant=variant,
            frame=frame,
            episode_ends=data.get("episode_ends"),
            **cls._projection_kwargs(data),
        )

    def __repr__(self) -> str:
        return (
            super().__repr__()[:-1]
            + f", n_phases={self.n_phases}, goal_radius={self.goal_radius:.3g})"
        )
