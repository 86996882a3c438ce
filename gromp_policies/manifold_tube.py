"""The tube projection: remove only the part of the residual beyond the demonstrations' spread.

The paper's projection is *hard*: it sets every coordinate off the first ``i`` PGA axes to zero,
``xi^i_n = xi_n P_i P_i^T``. The demonstrations themselves are not on that sub-manifold (their
own residual is what the loss ``L_proj^i`` sums), so a hard projection moves a policy that
reproduces a demonstration exactly, and it moves it most along the low-variance directions, which
in an assembly are the precision-critical ones (the battery cover's lowering onto its rails is
its fourth axis). The tube keeps what the demonstrations agree on and lets alone what they
scatter over:

1. coordinates ``y = P^T xi_n`` of every demonstrated pose on the PGA axes, and, per dim ``i``,
   its progress *along the sub-manifold* ``rho_i = ||y_{<i} - y_G,<i||``: the normalised distance
   to the goal ``y_G`` (the mean coordinates of the demonstrations' final poses; ``0`` for a
   goal-anchored manifold) in the kept coordinates only, so a pose pushed off the manifold keeps
   its progress (and its tube) instead of sliding into the wider tube of an earlier phase;
2. ``K`` progress bins of equal size (:func:`~gromp_policies.manifold_phase.progress_phases`),
   and per bin and axis the demonstrations' range ``[lo, hi]``: the ``quantile`` ``q`` and
   ``1 - q`` of their coordinates in the bin and its two neighbours (``q = 0``: all of them),
   widened to contain 0, so the sub-manifold itself is inside, then on each side by ``margin``
   times its width (one tube per dim; ``i = 0`` has one bin, the whole motion, and spans all of
   it);
3. the bounds at a pose's progress, piecewise-linear between bin centres (constant beyond);
4. projection at dim ``i``: coordinates ``0..i-1`` are kept, coordinates ``i..5`` are clamped into
   their bounds, ``y'_j = clip(y_j, lo_j(rho_i), hi_j(rho_i))``.

Properties (tested): with ``q = 0`` every demonstrated pose is left exactly where it is at every
dim (each lies inside the bounds of its own and its neighbours' bins, and the bounds interpolate
between bins that both contain it); with ``q > 0`` the outer ``q`` of the demonstrations on each
side of every axis are pulled in, so scatter that few demonstrations share (a slip, an outlier)
does not widen the tube, and the bounds nest inside those of every smaller ``q``; with
zero-width bounds it is the hard projection; a pose is never moved
further from the sub-manifold (each clamped coordinate moves towards 0 or stays); it is
continuous in the pose; ``i = 6`` is the identity.

The default, ``q = 0.1`` with no margin (the central 80 %), was measured against the full range
(``q = 0``, margin 0.25, the previous default), ``q = 0.25``, ``q = 0.4`` and the hard
projection on trained Diffusion Policies (``benchmarks/README.md``, "The tube's width"): a
policy trained on slip-rich demonstrations drifts inside their full range, so the full-range
tube leaves it alone where pulling it towards their consensus makes the insertions succeed;
``q = 0.25`` and above act nearly as the hard projection does on clean demonstrations and
cost the battery cover its lowering.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Progress bins of the tube.
DEFAULT_TUBE_BINS = 8
#: Widening of each bin's range on each side, as a fraction of its width.
DEFAULT_TUBE_MARGIN = 0.0
#: Quantile ``q`` of the demonstrated coordinates a bin's range spans (``[q, 1 - q]``; 0: all).
DEFAULT_TUBE_QUANTILE = 0.1
#: Projection modes of a task manifold: the paper's hard projection and the tube.
PROJECTIONS: tuple[str, ...] = ("hard", "tube")


@dataclass(frozen=True)
class Tube:
    """Bounds of the tube in PGA coordinates (normalised twist units).

    Attributes:
        centres: ``(K,)`` strictly increasing progress of the bin centres.
        lower: ``(K, 6)`` lower bound of each coordinate at each centre (<= 0).
        upper: ``(K, 6)`` upper bound (>= 0).
        goal: ``(6,)`` coordinates ``y_G`` of the goal.
        n_lead: progress is ``||y[:n_lead] - y_G[:n_lead]||`` (the dim the tube belongs to).
    """

    centres: NDArray[np.float64]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    goal: NDArray[np.float64]
    n_lead: int = 6

    def __post_init__(self) -> None:
        c = np.array(self.centres, dtype=np.float64).reshape(-1)
        lo = np.array(self.lower, dtype=np.float64)
        hi = np.array(self.upper, dtype=np.float64)
        g = np.array(self.goal, dtype=np.float64).reshape(-1)
        K = c.shape[0]
        if K < 1 or not np.isfinite(c).all() or np.any(np.diff(c) <= 0):
            raise ValueError("tube centres must be finite and strictly increasing")
        if lo.shape != (K, 6) or hi.shape != (K, 6):
            raise ValueError(f"tube bounds must be ({K}, 6), got {lo.shape} and {hi.shape}")
        if (
            not (np.isfinite(lo).all() and np.isfinite(hi).all())
            or np.any(lo > 0)
            or np.any(hi < 0)
        ):
            raise ValueError("tube bounds must be finite with lower <= 0 <= upper")
        if g.shape != (6,) or not np.isfinite(g).all():
            raise ValueError(f"tube goal must be 6 finite values, got {g.shape}")
        n_lead = int(self.n_lead)
        if not 0 <= n_lead <= 6:
            raise ValueError(f"tube n_lead must be in 0..6, got {self.n_lead!r}")
        object.__setattr__(self, "n_lead", n_lead)
        for name, a in (("centres", c), ("lower", lo), ("upper", hi), ("goal", g)):
            a.flags.writeable = False
            object.__setattr__(self, name, a)

    def bounds(self, Y: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(lo, hi)`` ``(6, n)`` at the progress of coordinates ``Y`` ``(6, n)``."""
        k = self.n_lead
        rho = np.sqrt(np.add.reduce((Y[:k] - self.goal[:k, None]) ** 2, axis=0))
        c = self.centres
        if len(c) == 1:
            return (np.repeat(self.lower[0][:, None], Y.shape[1], 1),) + (
                np.repeat(self.upper[0][:, None], Y.shape[1], 1),
            )
        k = np.clip(np.searchsorted(c, rho, side="right"), 1, len(c) - 1)
        t = np.clip((rho - c[k - 1]) / (c[k] - c[k - 1]), 0.0, 1.0)
        lo = self.lower[k - 1].T * (1 - t) + self.lower[k].T * t
        hi = self.upper[k - 1].T * (1 - t) + self.upper[k].T * t
        return lo, hi

    def clamp(self, Y: NDArray[np.float64], dim: int) -> NDArray[np.float64]:
        """Coordinates ``Y`` ``(6, n)`` with rows ``dim..5`` clamped into the tube."""
        if dim >= 6:
            return Y
        lo, hi = self.bounds(Y)
        out = Y.copy()
        out[dim:] = np.minimum(np.maximum(Y[dim:], lo[dim:]), hi[dim:])
        return out


def check_tube_options(n_bins: Any, margin: Any, quantile: Any) -> None:
    """Refuse a tube's bin count, margin or quantile out of range, naming it.

    Raises:
        ValueError: ``n_bins`` not an int >= 1, ``margin`` not a finite number >= 0, or
            ``quantile`` not a number in ``[0, 0.5)``.
    """
    if isinstance(n_bins, bool) or not isinstance(n_bins, int | np.integer) or n_bins < 1:
        raise ValueError(f"tube_bins must be an int >= 1, got {n_bins!r}")
    if isinstance(margin, bool) or not (
        isinstance(margin, int | float | np.integer | np.floating)
        and np.isfinite(margin)
        and margin >= 0
    ):
        raise ValueError(f"tube margin must be a non-negative number, got {margin!r}")
    if isinstance(quantile, bool) or not (
        isinstance(quantile, int | float | np.floating) and 0.0 <= quantile < 0.5
    ):
        raise ValueError(f"tube quantile must be a number in [0, 0.5), got {quantile!r}")


def fit_tubes(
    Y: ArrayLike,
    goal: ArrayLike,
    n_bins: int = DEFAULT_TUBE_BINS,
    margin: float = DEFAULT_TUBE_MARGIN,
    quantile: float = DEFAULT_TUBE_QUANTILE,
) -> tuple[Tube, ...]:
    """The tubes of dims ``0..5`` (progress in their kept coordinates), see :func:`fit_tube`.

    Dim 0 keeps no coordinate, so its one bin holds the whole motion and its tube spans all of
    it (``quantile`` 0): trimming there would cut off the motion's ends, not the demonstrations'
    scatter."""
    return tuple(
        fit_tube(Y, goal, n_bins, margin, n_lead=i, quantile=quantile if i else 0.0)
        for i in range(6)
    )


def fit_tube(
    Y: ArrayLike,
    goal: ArrayLike,
    n_bins: int = DEFAULT_TUBE_BINS,
    margin: float = DEFAULT_TUBE_MARGIN,
    n_lead: int = 6,
    quantile: float = DEFAULT_TUBE_QUANTILE,
) -> Tube:
    """The tube of demonstrated coordinates ``Y`` ``(N, 6)`` around the goal ``goal`` ``(6,)``,
    progress measured in the first ``n_lead`` coordinates.

    A bin's range on each axis is ``[Q_q, Q_{1-q}]`` of the coordinates in the bin and its two
    neighbours (``quantile = q``; ``q = 0`` is their minimum and maximum), widened to contain 0
    and then by ``margin`` times its width on each side.

    Raises:
        ValueError: on a bad ``n_bins``, ``margin`` or ``quantile``.
    """
    from gromp_policies.manifold_phase import progress_phases

    check_tube_options(n_bins, margin, quantile)
    Y = np.asarray(Y, dtype=np.float64)
    goal = np.asarray(goal, dtype=np.float64)
    rho = np.linalg.norm(Y[:, :n_lead] - goal[:n_lead], axis=1)
    _, labels, centres = progress_phases(rho, n_bins if n_lead > 0 else 1)
    K = len(centres)
    lo_n = np.zeros((K, 6))
    hi_n = np.zeros((K, 6))
    for k in range(K):
        sel = Y[np.abs(labels - k) <= 1]  # the bin and its two neighbours
        lo_n[k] = np.minimum(np.quantile(sel, quantile, axis=0), 0.0)
        hi_n[k] = np.maximum(np.quantile(sel, 1.0 - quantile, axis=0), 0.0)
    width = hi_n - lo_n
    return Tube(centres, lo_n - margin * width, hi_n + margin * width, goal, n_lead)


def check_projection(projection: object) -> str:
    """``projection`` if it is one of :data:`PROJECTIONS` (``ValueError`` naming them otherwise)."""
    if not isinstance(projection, str) or projection not in PROJECTIONS:
        raise ValueError(f"unknown projection {projection!r}; choose from {list(PROJECTIONS)}")
    return projection
