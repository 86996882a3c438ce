"""Held-out check of a task manifold: are there enough demonstrations for each dimension?

A manifold fitted on too few demonstrations (or of an ill-suited variant) can move the part
away from the assembled pose by more than the task's clearance; then no policy succeeds through
the projection, however good. :func:`manifold_coverage` (called by
:meth:`TaskManifold.coverage <gromp_policies.manifold.TaskManifold.coverage>`) measures this on
demonstrations left out of the fit, episode-wise K-fold:

for every fold ``f``, refit the same variant on the other folds' trajectories, then for each
held-out trajectory's final pose ``F`` and each dim ``i``:

* ``shift = ||p(proj_i(F)) - p(F)||`` (translation the projection applies, m);
* ``push = ||p(proj_i(F)) - g|| - ||p(F) - g||`` with ``g`` the mean final position of the
  training folds (how much further from the goal the projection puts it, m);
* the paper's loss ``L_proj^i`` evaluated on all held-out poses (the prior's generalisation).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from gromp_policies.manifold import TaskManifold

_N_DIMS = 7


@dataclass(frozen=True)
class ManifoldCoverage:
    """Held-out numbers of a manifold, per dim ``0..6`` (see the module docstring).

    Attributes:
        variant, frame: of the checked manifold.
        n_episodes, n_poses: data the manifold was fitted on.
        folds: folds used (0: not checked, a single trajectory cannot be held out).
        tolerance: distance (m) above which a dim counts as too thin, or None.
        best_dim: the prior's dimension of the checked manifold.
        shift_mean, shift_max: ``(7,)`` translation applied to held-out final poses (m).
        push_max: ``(7,)`` largest increase of a held-out final pose's distance to the goal (m).
        heldout_loss: ``(7,)`` ``L_proj^i`` of the held-out poses under the fold manifolds.
        train_loss: ``(7,)`` ``L_proj^i`` of the checked manifold on its own data.
    """

    variant: str
    frame: str
    n_episodes: int
    n_poses: int
    folds: int
    tolerance: float | None
    best_dim: int
    shift_mean: NDArray[np.float64]
    shift_max: NDArray[np.float64]
    push_max: NDArray[np.float64]
    heldout_loss: NDArray[np.float64]
    train_loss: NDArray[np.float64]

    @property
    def checked(self) -> bool:
        """Whether held-out numbers exist (at least two trajectories)."""
        return self.folds > 0

    @property
    def thin_dims(self) -> tuple[int, ...]:
        """Dims whose projection moves some held-out final pose by more than ``tolerance``."""
        if not self.checked or self.tolerance is None:
            return ()
        return tuple(int(i) for i in np.flatnonzero(self.shift_max > self.tolerance))

    def ok(self, dim: int) -> bool | None:
        """Whether ``dim`` keeps held-out final poses within ``tolerance`` (None: unknown)."""
        if not self.checked or self.tolerance is None:
            return None
        return bool(self.shift_max[dim] <= self.tolerance)

    def warning(self, dim: int) -> str:
        """The warning text for ``dim`` if it is too thin, else ``""``."""
        if self.ok(dim) is not False:
            return ""
        mm = ", ".join(f"{x:.2f}" for x in self.shift_max * 1e3)
        return (
            f"task manifold (variant {self.variant!r}, {self.frame} frame) is too thin at the "
            f"prior's dim {dim}: projecting held-out demonstrations' final poses moves them by "
            f"up to {self.shift_max[dim] * 1e3:.2f} mm (mean {self.shift_mean[dim] * 1e3:.2f} mm)"
            f", more than the tolerance {self.tolerance * 1e3:.2f} mm ({self.folds}-fold over "
            f"{self.n_episodes} demonstrations, {self.n_poses} poses). Max shift per dim 0..6 "
            f"(mm): [{mm}]. Add demonstrations, choose a dim that passes, or another variant "
            "(TaskManifold.VARIANTS); see TaskManifold.coverage()."
        )

    def format(self) -> str:
        """A Markdown table of the numbers, one row per dim."""
        tol = "none" if self.tolerance is None else f"{self.tolerance * 1e3:.3f} mm"
        head = (
            f"Coverage of variant {self.variant!r} ({self.frame} frame): {self.n_episodes} "
            f"demonstrations, {self.n_poses} poses, {self.folds}-fold held out, tolerance {tol}, "
            f"prior's dim {self.best_dim}"
        )
        if not self.checked:
            return head + "\n(not checked: a single trajectory cannot be held out)"
        lines = [
            head,
            "",
            "| dim | shift mean (mm) | shift max (mm) | push max (mm) | L_proj held out "
            "| L_proj fit | within tolerance |",
            "|---|---|---|---|---|---|---|",
        ]
        for i in range(_N_DIMS):
            ok = self.ok(i)
            lines.append(
                f"| {i} | {self.shift_mean[i] * 1e3:.3f} | {self.shift_max[i] * 1e3:.3f} | "
                f"{self.push_max[i] * 1e3:+.3f} | {self.heldout_loss[i]:.3f} | "
                f"{self.train_loss[i]:.3f} | {'-' if ok is None else ('yes' if ok else 'NO')} |"
            )
        return "\n".join(lines)


def manifold_coverage(
    manifold: TaskManifold, tolerance: float | None, folds: int, heldout_loss: bool = True
) -> ManifoldCoverage:
    """Episode-wise K-fold check of ``manifold`` (see :meth:`TaskManifold.coverage`).

    ``heldout_loss=False`` skips the held-out ``L_proj`` (NaN then), the part that needs every
    held-out pose; :meth:`TaskManifold.fit`'s check only needs the final poses.
    """
    if isinstance(folds, bool) or not isinstance(folds, int | np.integer) or folds < 2:
        raise ValueError(f"folds must be an int >= 2, got {folds!r}")
    if tolerance is not None and not (np.isfinite(tolerance) and tolerance > 0):
        raise ValueError(f"tolerance must be a positive number or None, got {tolerance!r}")
    E = manifold.n_episodes
    nan = np.full(_N_DIMS, np.nan)
    common = dict(
        variant=manifold.variant,
        frame=manifold.frame,
        n_episodes=E,
        n_poses=manifold.n_poses,
        tolerance=None if tolerance is None else float(tolerance),
        best_dim=manifold.best_dim,
        train_loss=manifold.projection_loss(),
    )
    if E < 2:
        return ManifoldCoverage(
            folds=0,
            shift_mean=nan,
            shift_max=nan,
            push_max=nan,
            heldout_loss=nan,
            **common,
        )
    k = min(int(folds), E)
    episodes = manifold.episodes()
    fold_of = np.arange(E) % k
    shifts, pushes, resid, norms = [], [], [], []
    for f in range(k):
        train = [e for e, g in zip(episodes, fold_of, strict=True) if g != f]
        test = [e for e, g in zip(episodes, fold_of, strict=True) if g == f]
        m = manifold.refit(train)
        goal = np.mean([e[-1, :3, 3] for e in train], axis=0)
        F = np.stack([e[-1] for e in test])
        before = np.linalg.norm(F[:, :3, 3] - goal, axis=1)
        T = np.concatenate(test)
        for i in range(_N_DIMS):
            P = m.project(F, i)
            shifts.append((i, np.linalg.norm(P[:, :3, 3] - F[:, :3, 3], axis=1)))
            pushes.append((i, np.linalg.norm(P[:, :3, 3] - goal, axis=1) - before))
        if heldout_loss:
            xi = m.anchor_twists(T)  # one log map for all dims
            xn = xi / m.twist_scale[:, None]
            norms.append(np.sqrt(np.add.reduce(xn * xn, axis=0)))
            resid.append(np.stack([m.twist_residuals(xi, i) for i in range(_N_DIMS)], axis=1))
    by_dim = [np.concatenate([s for d, s in shifts if d == i]) for i in range(_N_DIMS)]
    push = [np.concatenate([p for d, p in pushes if d == i]) for i in range(_N_DIMS)]
    if heldout_loss:
        R = np.concatenate(resid)  # (N, 7)
        total = np.concatenate(norms).sum()  # normalised twist norms at the fold anchors
        loss = (R.sum(axis=0) / total if total > 0 else np.zeros(_N_DIMS)) + np.arange(_N_DIMS) / 6
    else:
        loss = nan
    return ManifoldCoverage(
        folds=k,
        shift_mean=np.array([s.mean() for s in by_dim]),
        shift_max=np.array([s.max() for s in by_dim]),
        push_max=np.array([p.max() for p in push]),
        heldout_loss=loss,
        **common,
    )
