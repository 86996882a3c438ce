"""Physical plausibility of stored demonstrations: what a reader refuses even when the file is
intact.

Digests (:func:`gromp_envs.data.writer.episode_digest`) catch bytes changed after writing;
these checks catch values no simulation of the task can produce, whoever wrote them (a buggy
collector, a dataset from before digests, a hand-made file): every float finite, tool poses
(measured ``obs/proprio`` and ``info/T_st``, commanded ``action``) inside the task's workspace
plus :data:`WORKSPACE_MARGIN`, rotation columns orthonormal, stored transforms rigid, the
measured ``proprio`` equal to ``info/T_st`` (it is the same pose, stored twice), in-hand
offsets below :data:`MAX_INHAND_OFFSET`, gel shear below :data:`MAX_SHEAR_MM`.

The first violation raises :class:`~gromp_envs.data.schema.DatasetError` naming the source
(dataset and episode), the field (``obs/proprio``, ``info/T_st``, ...), the step and the
offending value. Everything here is numpy only (no MuJoCo model is built; the workspace is
read from the registered environment class).
"""

from __future__ import annotations

import functools
import importlib
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gromp_envs.data.schema import DatasetError

__all__ = [
    "MAX_INHAND_OFFSET",
    "MAX_SHEAR_MM",
    "POSE9_TOL",
    "RIGID_TOL",
    "WORKSPACE_MARGIN",
    "Workspace",
    "check_plausible",
    "workspace_of",
]

#: Distance (m) outside the workspace box a stored tool position may lie (commands are
#: clipped to the box; the measured pose lags and overshoots it by millimetres).
WORKSPACE_MARGIN = 0.05
#: Largest in-hand offset ``|p(T_to)|`` (m): the object is held between the pads.
MAX_INHAND_OFFSET = 0.1
#: Largest object distance (m) outside the workspace box (it is held or sits on the fixture).
OBJECT_MARGIN = 0.2
#: Largest magnitude of a gel shear entry (mm or pixels; the gel caps at a few mm).
MAX_SHEAR_MM = 1e3
#: Tolerance on the unit norm and orthogonality of pose9 rotation columns stored as float32.
POSE9_TOL = 1e-3
#: Tolerance on ``R R^T = I`` and the bottom row of stored float64 transforms.
RIGID_TOL = 1e-5
#: Largest difference between ``obs/proprio`` and the pose9 of ``info/T_st`` (float32 rounding).
PROPRIO_TOL = 1e-4

#: ``(low, high)`` corners of a workspace box (m).
Workspace = tuple[NDArray[np.float64], NDArray[np.float64]]


@functools.cache
def _workspace_cached(env_id: str) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    import gymnasium as gym

    import gromp_envs  # noqa: F401  (registers the ids)

    try:
        spec = gym.spec(env_id)
    except gym.error.Error:
        return None
    ep = spec.entry_point
    if isinstance(ep, str):
        module, _, name = ep.partition(":")
        try:
            ep = getattr(importlib.import_module(module), name)
        except (ImportError, AttributeError):
            return None
    low, high = getattr(ep, "workspace_low", None), getattr(ep, "workspace_high", None)
    if low is None or high is None:
        return None
    return tuple(map(float, low)), tuple(map(float, high))


def workspace_of(env_id: str) -> Workspace | None:
    """The workspace box of a registered GrOMP env id (class attributes ``workspace_low`` /
    ``workspace_high``), or ``None`` for an unknown id or an env without one."""
    ws = _workspace_cached(env_id)
    if ws is None:
        return None
    return np.asarray(ws[0], dtype=np.float64), np.asarray(ws[1], dtype=np.float64)


def _fail(source: str, key: str, step: int | None, what: str) -> DatasetError:
    where = f"{source}: {key!r}" + (f" step {step}" if step is not None else "")
    return DatasetError(f"{where}: {what} (corrupt or physically implausible data)")


def _first(mask: NDArray[np.bool_]) -> int:
    """Index of the first step (leading axis) where ``mask`` has a True entry."""
    flat = mask.reshape(mask.shape[0], -1).any(axis=1) if mask.ndim > 1 else mask
    return int(np.flatnonzero(flat)[0])


def _check_finite(a: NDArray, source: str, key: str) -> None:
    if a.dtype.kind != "f":
        return
    bad = ~np.isfinite(a)
    if bad.any():
        t = _first(bad)
        raise _fail(source, key, t, f"non-finite value {a[t].reshape(-1)[bad[t].reshape(-1)][0]}")


def _check_position(
    p: NDArray[np.float64], source: str, key: str, ws: Workspace | None, margin: float
) -> None:
    if ws is None:
        return
    low, high = ws[0] - margin, ws[1] + margin
    bad = (p < low) | (p > high)
    if bad.any():
        t = _first(bad)
        raise _fail(
            source,
            key,
            t,
            f"position {np.round(p[t], 4).tolist()} m is outside the workspace "
            f"{ws[0].tolist()}..{ws[1].tolist()} + {margin} m",
        )


def _check_pose9(a: NDArray, source: str, key: str, ws: Workspace | None) -> None:
    a = np.asarray(a, dtype=np.float64)
    _check_position(a[:, :3], source, key, ws, WORKSPACE_MARGIN)
    r1, r2 = a[:, 3:6], a[:, 6:9]
    n1 = np.sqrt(np.sum(r1 * r1, axis=1))
    n2 = np.sqrt(np.sum(r2 * r2, axis=1))
    dot = np.sum(r1 * r2, axis=1)
    err = np.maximum(np.maximum(np.abs(n1 - 1.0), np.abs(n2 - 1.0)), np.abs(dot))
    bad = err > POSE9_TOL
    if bad.any():
        t = _first(bad)
        raise _fail(
            source,
            key,
            t,
            f"rotation columns are not orthonormal (|r1| = {n1[t]:.6g}, |r2| = {n2[t]:.6g}, "
            f"r1.r2 = {dot[t]:.3g})",
        )


def _check_transforms(T: NDArray, source: str, key: str) -> NDArray[np.float64]:
    T = np.asarray(T, dtype=np.float64)
    R = T[:, :3, :3]
    err = np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)).max(axis=(1, 2))
    err = np.maximum(err, np.abs(T[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1))
    bad = err > RIGID_TOL
    if bad.any():
        t = _first(bad)
        raise _fail(source, key, t, f"not a rigid transform (|R R^T - I| = {err[t]:.3g})")
    det = np.linalg.det(R)
    if (det < 0).any():
        t = _first(det < 0)
        raise _fail(source, key, t, "rotation block has det -1 (a reflection)")
    return T


def proprio_tolerance(gromp_meta: Mapping[str, Any]) -> float:
    """How far (pose9 units: m, and unitless rotation columns) ``obs/proprio`` may lie from
    ``info/T_st`` in a dataset with the ``"gromp"`` metadata ``gromp_meta``.

    :data:`PROPRIO_TOL` at the ideal rung; at a rung with a calibration bias or report noise
    (:mod:`gromp_envs.core.realism`) the robot reports its own frame, so six standard
    deviations of bias plus noise, the rotation's lever arm over a 0.3 m workspace included.
    """
    from gromp_envs.core.realism import REALISM_KEYS, resolve_realism

    kwargs = dict(gromp_meta.get("env_kwargs") or {})
    overrides = {k: kwargs[k] for k in REALISM_KEYS if k in kwargs}
    try:
        _, r = resolve_realism(kwargs.get("realism", "ideal"), overrides)
    except (TypeError, ValueError) as err:
        raise DatasetError(f"the dataset records an invalid realism setting: {err}") from None
    pos = r.proprio_bias_pos + r.proprio_noise_pos
    rot = r.proprio_bias_rot + r.proprio_noise_rot
    return PROPRIO_TOL + 6.0 * (pos + rot * 1.3)


def check_plausible(
    arrays: Mapping[str, np.ndarray],
    *,
    source: str = "episode",
    workspace: Workspace | None = None,
    proprio_tol: float = PROPRIO_TOL,
) -> None:
    """Refuse an episode (stored layout, or any subset of its keys) that no run of the task
    could have produced.

    Checked, for the keys present: every float array finite; ``obs/proprio`` and ``action``
    (pose9): position within ``workspace`` plus :data:`WORKSPACE_MARGIN`, rotation columns
    orthonormal to :data:`POSE9_TOL`; ``info/T_st``, ``info/T_so``, ``info/T_to``: rigid to
    :data:`RIGID_TOL`, ``T_st`` within the workspace plus the margin, ``T_so`` within
    :data:`OBJECT_MARGIN` of it, ``|p(T_to)|`` and ``|inhand_se2[:2]|`` below
    :data:`MAX_INHAND_OFFSET`; ``obs/proprio`` equal to the pose9 of ``info/T_st`` to
    :data:`PROPRIO_TOL`; ``|obs/shear|`` below :data:`MAX_SHEAR_MM`.

    Args:
        arrays: the episode's arrays (``obs/<key>``, ``info/<key>``, ``action``, ...).
        source: how to name the episode in messages (dataset id and episode).
        workspace: ``(low, high)`` of the task's workspace (:func:`workspace_of`); ``None``
            skips the position checks.
        proprio_tol: the tolerance of ``obs/proprio`` against ``info/T_st``
            (:func:`proprio_tolerance` of the dataset's realism rung).

    Raises:
        DatasetError: naming ``source``, the field, the step and the value of the first
            violation.
    """
    for key, a in arrays.items():
        if isinstance(a, np.ndarray) and a.dtype.kind == "f":
            _check_finite(a, source, key)
    for key in ("obs/proprio", "action"):
        if key in arrays:
            _check_pose9(np.asarray(arrays[key]), source, key, workspace)
    T_st = None
    for key in ("info/T_st", "info/T_so", "info/T_to"):
        if key not in arrays:
            continue
        T = _check_transforms(arrays[key], source, key)
        p = T[:, :3, 3]
        if key == "info/T_st":
            T_st = T
            _check_position(p, source, key, workspace, WORKSPACE_MARGIN)
        elif key == "info/T_so":
            _check_position(p, source, key, workspace, OBJECT_MARGIN)
        else:
            d = np.sqrt(np.sum(p * p, axis=1))
            if (d > MAX_INHAND_OFFSET).any():
                t = _first(d > MAX_INHAND_OFFSET)
                raise _fail(source, key, t, f"in-hand offset {d[t]:.4g} m > {MAX_INHAND_OFFSET} m")
    if "info/inhand_se2" in arrays:
        se2 = np.asarray(arrays["info/inhand_se2"], dtype=np.float64)
        d = np.abs(se2[:, :2]).max(axis=1)
        if (d > MAX_INHAND_OFFSET).any():
            t = _first(d > MAX_INHAND_OFFSET)
            raise _fail(
                source, "info/inhand_se2", t, f"in-hand offset {d[t]:.4g} m > {MAX_INHAND_OFFSET} m"
            )
    if T_st is not None and "obs/proprio" in arrays:
        proprio = np.asarray(arrays["obs/proprio"], dtype=np.float64)
        ref = np.concatenate([T_st[:, :3, 3], T_st[:, :3, 0], T_st[:, :3, 1]], axis=1)
        if proprio.shape == ref.shape:
            diff = np.abs(proprio - ref).max(axis=1)
            if (diff > proprio_tol).any():
                t = _first(diff > proprio_tol)
                raise _fail(
                    source,
                    "obs/proprio",
                    t,
                    f"differs from the pose9 of info/T_st by {diff[t]:.3g} > {proprio_tol:.3g} "
                    "(the same measured tool pose, stored twice, up to the realism rung's "
                    "calibration)",
                )
    if "obs/shear" in arrays:
        s = np.abs(np.asarray(arrays["obs/shear"]))
        if s.size and (s > MAX_SHEAR_MM).any():
            t = _first(s > MAX_SHEAR_MM)
            raise _fail(source, "obs/shear", t, f"shear entry {s[t].max():.3g} > {MAX_SHEAR_MM}")
