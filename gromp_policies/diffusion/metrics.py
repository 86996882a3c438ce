"""Action-quality figures of the Diffusion Policy baseline (pure numpy).

- :func:`chunk_errors`: position (mm) and rotation (deg) error of predicted pose9 chunks
  against the demonstrations' action chunks, averaged over the horizon.
- :func:`command_jitter`: step-to-step jitter of a sequence of commanded positions: how far
  each command sits off the straight line between its two neighbours,
  ``|| a_t - (a_{t-1} + a_{t+1}) / 2 ||``. Zero for any constant-velocity motion (so a fast
  but smooth approach does not count), half the acceleration for a smooth curve, and about
  ``2.1 sigma`` for independent per-axis noise of std ``sigma`` on the commands.
- :func:`sample_spread`: spread of several sampled chunks for the same observation.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..lie import pose9_to_matrix


def _pose9(x: ArrayLike, name: str) -> NDArray[np.float64]:
    a = np.asarray(x, dtype=np.float64)
    if a.shape[-1:] != (9,):
        raise ValueError(f"{name} must be (..., 9) pose9, got {a.shape}")
    return a


def chunk_errors(pred: ArrayLike, target: ArrayLike) -> tuple[NDArray, NDArray]:
    """Per-chunk errors of predicted pose9 chunks against targets.

    Args:
        pred, target: ``(N, H, 9)`` pose9 chunks (metres; rotation columns).

    Returns:
        ``(pos_mm (N,), rot_deg (N,))``: the mean over the ``H`` poses of the Euclidean
        position error in mm and of the geodesic rotation angle in degrees.
    """
    p, t = _pose9(pred, "pred"), _pose9(target, "target")
    if p.shape != t.shape or p.ndim != 3:
        raise ValueError(f"pred and target must both be (N, H, 9), got {p.shape}, {t.shape}")
    pos = np.linalg.norm(p[..., :3] - t[..., :3], axis=-1) * 1e3
    Rp, Rt = pose9_to_matrix(p)[..., :3, :3], pose9_to_matrix(t)[..., :3, :3]
    cos = (np.einsum("...ij,...ij->...", Rp, Rt) - 1.0) / 2.0
    rot = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return pos.mean(axis=1), rot.mean(axis=1)


def command_jitter(positions: ArrayLike) -> NDArray[np.float64]:
    """Midpoint deviations ``|| a_t - (a_{t-1} + a_{t+1}) / 2 ||`` in mm, ``t = 1..T-2``.

    Args:
        positions: ``(T, 3)`` commanded positions (metres) of consecutive executed steps.

    Returns:
        ``(max(T - 2, 0),)`` deviations in mm.
    """
    a = np.asarray(positions, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"positions must be (T, 3), got {a.shape}")
    if a.shape[0] < 3:
        return np.zeros(0)
    mid = 0.5 * (a[:-2] + a[2:])
    return np.linalg.norm(a[1:-1] - mid, axis=-1) * 1e3


def step_lengths(positions: ArrayLike) -> NDArray[np.float64]:
    """``|| a_{t+1} - a_t ||`` in mm of ``(T, 3)`` commanded positions (metres)."""
    a = np.asarray(positions, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"positions must be (T, 3), got {a.shape}")
    return np.linalg.norm(np.diff(a, axis=0), axis=-1) * 1e3


def sample_spread(samples: ArrayLike) -> tuple[float, float]:
    """Spread of ``(S, N, H, 9)`` chunks sampled ``S`` times for each of ``N`` observations.

    Returns:
        ``(pos_mm, xy_mm)``: the RMS distance of the sampled positions from their per-pose
        mean (all three axes, and x-y only), averaged over observations and poses.
    """
    s = _pose9(samples, "samples")
    if s.ndim != 4 or s.shape[0] < 2:
        raise ValueError(f"samples must be (S >= 2, N, H, 9), got {s.shape}")
    dev = s[..., :3] - s[..., :3].mean(axis=0, keepdims=True)
    pos = np.sqrt((np.linalg.norm(dev, axis=-1) ** 2).mean()) * 1e3
    xy = np.sqrt((np.linalg.norm(dev[..., :2], axis=-1) ** 2).mean()) * 1e3
    return float(pos), float(xy)
