"""Multi-turn motions and the task manifold: the spin about a screw axis, factored out.

The manifold's log map ``log(M^-1 T)`` is single-valued only for rotations within ``pi`` of the
anchor ``M``. A motion that turns the part further (a nut threaded on by 600 deg) wraps: two
neighbouring poses get twists that differ by about ``2 pi`` and a straight line in the tangent
space is no longer the motion. :func:`spin_spread` measures this on the demonstrations;
:meth:`~gromp_policies.manifold.TaskManifold.fit` checks it and, with ``spin_axis="auto"``,
factors the spin out.

Factoring uses the swing-twist decomposition about a unit axis ``a`` of the part's body frame,
taken relative to a reference rotation ``R_ref`` of the demonstrations (the first one's final
pose; relative to the identity the decomposition is singular for a part held upside down),

    R = R_ref S Rot(a, phi),   R_swing = R_ref S,

so the manifold is fitted on, and projects, the *swing* pose ``(R_swing, p)`` (tilt and position)
and hands the commanded spin ``phi`` back untouched: the projection keeps a nut coaxial and on its
thread line but never turns it (the threads couple the turn to the descent, the policy commands
the turn). The axis is the dominant direction of the demonstrations' body-frame rotation
increments ``log(R_k^T R_{k+1})``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

#: A demonstrated spin range (rad) about one axis above this breaks the log map's precondition.
MAX_SPIN_RANGE = np.pi
#: After the spin is factored out, the swing rotations must stay within this (rad) of each other.
MAX_SWING = np.pi / 2


def check_axis(axis: ArrayLike) -> NDArray[np.float64]:
    """A unit 3-vector from ``axis`` (``ValueError`` on a wrong shape, NaN or zero length)."""
    a = np.asarray(axis, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.isfinite(a).all() or np.linalg.norm(a) < 1e-9:
        raise ValueError(f"spin_axis must be a finite non-zero 3-vector, got {axis!r}")
    return a / np.linalg.norm(a)


def swing_twist(
    R: NDArray[np.float64], axis: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Split rotations ``(n, 3, 3)`` as ``R = R_swing Rot(axis, phi)`` (``axis`` in the body frame).

    Returns ``(R_swing (n, 3, 3), phi (n,))`` with ``phi`` in ``(-pi, pi]``.
    """
    q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()  # (x, y, z, w)
    proj = q[:, :3] @ axis
    phi = 2.0 * np.arctan2(proj, q[:, 3])
    phi = np.where(phi > np.pi, phi - 2 * np.pi, phi)
    phi = np.where(phi <= -np.pi, phi + 2 * np.pi, phi)
    R_swing = R.reshape(-1, 3, 3) @ np.swapaxes(spin_rotations(axis, phi), -1, -2)
    return R_swing, phi


def spin_rotations(axis: NDArray[np.float64], phi: ArrayLike) -> NDArray[np.float64]:
    """``Rot(axis, phi)`` ``(n, 3, 3)`` for angles ``phi`` ``(n,)``."""
    phi = np.asarray(phi, dtype=np.float64).reshape(-1)
    return Rotation.from_rotvec(phi[:, None] * axis[None, :]).as_matrix()


def despin(
    T: NDArray[np.float64], axis: NDArray[np.float64], reference: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Poses ``(n, 4, 4)`` without their spin about ``axis`` (relative to the rotation
    ``reference``), and the spin rotations removed.

    Returns ``(T_swing (n, 4, 4), R_spin (n, 3, 3))`` with ``T = T_swing diag(R_spin, 1)``.
    """
    T = T.reshape(-1, 4, 4)
    S, phi = swing_twist(reference.T @ T[:, :3, :3], axis)
    out = T.copy()
    out[:, :3, :3] = reference @ S
    return out, spin_rotations(axis, phi)


def respin(T_swing: NDArray[np.float64], R_spin: NDArray[np.float64]) -> NDArray[np.float64]:
    """Inverse of :func:`despin`: ``T_swing diag(R_spin, 1)``, ``(n, 4, 4)`` from ``(n, 4, 4)``
    and ``(n, 3, 3)``."""
    out = T_swing.reshape(-1, 4, 4).copy()
    out[:, :3, :3] = out[:, :3, :3] @ R_spin
    return out


@dataclass(frozen=True)
class SpinSpread:
    """How far the demonstrations turn about their dominant body axis.

    Attributes:
        axis: ``(3,)`` unit axis (body frame) of the demonstrations' rotation increments.
        reference: ``(3, 3)`` the reference rotation (the first trajectory's final one).
        spin_range: range (rad) of the unwrapped spin about ``axis`` over all poses (the
            trajectories aligned at their final poses, modulo full turns).
        max_turn: the largest spin range (rad) within one trajectory.
        swing: the largest angle (rad) between a swing rotation and the first trajectory's final
            swing rotation.
    """

    axis: NDArray[np.float64]
    reference: NDArray[np.float64]
    spin_range: float
    max_turn: float
    swing: float

    @property
    def wraps(self) -> bool:
        """Whether the spin breaks the log map's precondition (range above
        :data:`MAX_SPIN_RANGE`)."""
        return self.spin_range > MAX_SPIN_RANGE

    def describe(self) -> str:
        a = np.array2string(self.axis, precision=2, suppress_small=True)
        return (
            f"the demonstrations turn the part through {np.degrees(self.spin_range):.0f} deg "
            f"about its body axis {a} (up to {np.degrees(self.max_turn):.0f} deg within one "
            f"trajectory); the log map at the anchor is single-valued only within "
            f"{np.degrees(MAX_SPIN_RANGE):.0f} deg"
        )


def dominant_axis(episodes: Sequence[NDArray[np.float64]]) -> NDArray[np.float64] | None:
    """Dominant body-frame direction of the rotation increments along the trajectories, or None
    when no trajectory rotates."""
    incs = []
    for e in episodes:
        if len(e) > 1:
            rel = np.swapaxes(e[:-1, :3, :3], -1, -2) @ e[1:, :3, :3]
            incs.append(Rotation.from_matrix(rel).as_rotvec())
    if not incs:
        return None
    W = np.concatenate(incs)
    S = W.T @ W
    if np.trace(S) < 1e-18:
        return None
    vals, vecs = np.linalg.eigh(S)
    a = vecs[:, -1]
    return a * np.sign(a[np.argmax(np.abs(a))])


def spin_spread(
    episodes: Sequence[NDArray[np.float64]], axis: ArrayLike | None = None
) -> SpinSpread | None:
    """Measure the demonstrations' spin about ``axis`` (default: :func:`dominant_axis`).

    Returns None when no trajectory rotates (and no axis is given).
    """
    a = dominant_axis(episodes) if axis is None else check_axis(axis)
    if a is None:
        return None
    reference = np.asarray(episodes[0][-1, :3, :3], dtype=np.float64)
    phis, swings, turns = [], [], []
    for e in episodes:
        S, phi = swing_twist(reference.T @ e[:, :3, :3], a)
        phi = np.unwrap(phi)
        phi = phi - 2 * np.pi * np.round(phi[-1] / (2 * np.pi))  # final poses near the reference
        phis.append(phi)
        turns.append(float(phi.max() - phi.min()))
        swings.append(float(np.linalg.norm(Rotation.from_matrix(S).as_rotvec(), axis=1).max()))
    allp = np.concatenate(phis)
    return SpinSpread(a, reference, float(allp.max() - allp.min()), max(turns), max(swings))
