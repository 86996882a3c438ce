"""Checks of what a task manifold is given: demonstrations, episode ends, names, spin frames.

:meth:`TaskManifold.fit <gromp_policies.manifold.TaskManifold.fit>` takes its demonstrations in
several containers (one pose array, a stack of trajectories, a list of arrays or a list of
episode dicts); :func:`collect_episodes` turns any of them into checked per-episode
``(T_e, 4, 4)`` rigid poses. The other checks are shared by the constructor, the fit and
:meth:`~gromp_policies.manifold.TaskManifold.load`: the episode end indices, the variant and
frame names (:data:`FRAMES`), the class that holds a variant, and the ``(4, 3)`` spin frame
(axis and reference rotation) of a manifold that factors a spin out.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_policies.lie import check_rigid
from gromp_policies.manifold_spin import check_axis
from gromp_policies.manifold_variants import get_variant

if TYPE_CHECKING:
    from gromp_policies.manifold import TaskManifold

#: Pose frames a manifold can be fitted in, and the episode-dict key each one reads.
FRAMES: dict[str, str] = {"object": "T_so", "tool": "T_st"}


def _as_pose_array(arr: Any, what: str) -> NDArray[np.float64]:
    a = np.asarray(arr, dtype=np.float64)
    if a.ndim < 2 or a.shape[-2:] != (4, 4):
        raise ValueError(f"TaskManifold.fit: {what} must be (..., 4, 4) poses, got {a.shape}")
    return a


def collect_episodes(trajectories: Any, key: str) -> list[NDArray[np.float64]]:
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
    empty = [k for k, e in enumerate(eps) if e.shape[0] == 0]
    eps = [e for e in eps if e.shape[0] > 0]
    if not eps:
        raise ValueError("TaskManifold.fit: no poses given")
    if empty:
        warnings.warn(
            f"TaskManifold.fit: {len(empty)} empty episode(s) ignored (indices {empty[:10]})",
            stacklevel=3,
        )
    return [check_rigid(e, name="poses") for e in eps]


def check_variant(variant: Any) -> str:
    return get_variant(variant).name


def check_frame(frame: Any) -> str:
    if not isinstance(frame, str) or frame not in FRAMES:
        raise ValueError(f"frame must be one of {list(FRAMES)}, got {frame!r}")
    return frame


def check_episode_ends(episode_ends: Any, n: int) -> NDArray[np.int64]:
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


def variant_class(variant: str) -> type[TaskManifold]:
    return get_variant(variant).load_class()


def split_spin(spin: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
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
