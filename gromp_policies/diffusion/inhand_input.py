"""The in-hand pose input of the policy on demonstrations (``PolicyConfig.inhand_input``).

Training features are computed the way the deployed policy sees them:

- ``"ihp"``: the estimator (any callable ``(obs, info) -> T_to``, e.g.
  :class:`gromp_policies.inhand.InHandPoseEstimator`) is run *causally* over each
  demonstration's own gel images: ``estimator.reset()`` (when it has one) at the episode start,
  then one call per frame in time order, so a temporal filter sees the same sequence it will
  see in a rollout. The ``info`` it gets is empty (no ground truth reaches it). The
  demonstrations must carry ``"tactile_rgb"`` (collect with ``--tactile-rgb``, read with
  ``load_episodes(..., include_tactile_rgb=True)``).
- ``"oracle"``: the recorded ground truth ``inhand_se2`` (or ``T_to``).

Both give ``(T, 3)`` ``(y, z, theta)`` per episode in metres / radians.

With ``PolicyConfig.action_frame="object"`` the policy sees and predicts the held object's
pose instead of the tool's: :func:`tool_to_object` / :func:`object_to_tool` change the frame of
pose9 arrays with the in-hand input, and :func:`to_object_frame` rewrites the ``proprio`` and
``action`` of training episodes (each step with its own in-hand input).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..lie import (
    inhand_se2_to_matrix,
    matrix_to_inhand_se2,
    matrix_to_pose9,
    object_pose,
    pose9_to_matrix,
    tool_pose,
)
from .config import INHAND_INPUTS
from .normalizer import PolicyNormalizer

#: Observation keys passed to the estimator per demonstration frame (those the episode has).
FRAME_KEYS = ("proprio", "shear", "tactile_rgb")


def inhand_inputs(
    episodes: Sequence[Mapping[str, np.ndarray]], mode: str, estimator: Any = None
) -> list[np.ndarray]:
    """The in-hand input ``(T, 3)`` of every episode for ``mode`` ``"ihp"`` or ``"oracle"``.

    Raises:
        ValueError: on an unknown mode, a missing estimator or missing episode keys.
    """
    if mode not in INHAND_INPUTS or mode == "none":
        raise ValueError(f"mode must be 'ihp' or 'oracle', got {mode!r}")
    out = []
    for e, ep in enumerate(episodes):
        T = len(ep["proprio"])
        if mode == "oracle":
            if "inhand_se2" in ep:
                se2 = np.asarray(ep["inhand_se2"], dtype=np.float64)
            elif "T_to" in ep:
                se2 = matrix_to_inhand_se2(np.asarray(ep["T_to"], dtype=np.float64))
            else:
                raise ValueError(f"episode {e} has neither 'inhand_se2' nor 'T_to' (oracle input)")
        else:
            if estimator is None:
                raise ValueError("inhand_input='ihp' needs the in-hand pose estimator (inhand=...)")
            if "tactile_rgb" not in ep:
                raise ValueError(
                    f"episode {e} has no 'tactile_rgb': the estimator reads the gel images, so "
                    "collect the demonstrations with --tactile-rgb and load them with "
                    "load_episodes(..., include_tactile_rgb=True)"
                )
            reset = getattr(estimator, "reset", None)
            if callable(reset):
                reset()
            keys = [k for k in FRAME_KEYS if k in ep]
            rows = []
            for t in range(T):
                obs = {k: ep[k][t] for k in keys}
                rows.append(matrix_to_inhand_se2(np.asarray(estimator(obs, {}), dtype=np.float64)))
            se2 = np.stack(rows)
        if se2.shape != (T, 3) or not np.all(np.isfinite(se2)):
            raise ValueError(f"episode {e}: in-hand input must be finite ({T}, 3), got {se2.shape}")
        out.append(se2.astype(np.float32))
    return out


def with_inhand_inputs(
    episodes: Sequence[Mapping[str, np.ndarray]], mode: str, estimator: Any = None
) -> list[dict[str, np.ndarray]]:
    """Shallow copies of ``episodes`` with the in-hand input under
    ``PolicyNormalizer.INHAND_KEY`` (``"inhand"``); ``mode="none"`` returns plain copies."""
    if mode == "none":
        return [dict(ep) for ep in episodes]
    feats = inhand_inputs(episodes, mode, estimator)
    return [{**ep, PolicyNormalizer.INHAND_KEY: f} for ep, f in zip(episodes, feats)]


def tool_to_object(pose9: np.ndarray, inhand: np.ndarray) -> np.ndarray:
    """Object poses ``T_st · T_to`` as pose9 ``(..., 9)`` from tool poses ``(..., 9)`` and
    in-hand inputs ``(..., 3)`` ``(y, z, theta)`` (broadcast against each other)."""
    T = pose9_to_matrix(np.asarray(pose9, dtype=np.float64))
    T_to = inhand_se2_to_matrix(np.asarray(inhand, dtype=np.float64))
    return matrix_to_pose9(object_pose(T, T_to))


def object_to_tool(pose9: np.ndarray, inhand: np.ndarray) -> np.ndarray:
    """Tool poses ``T_so · T_to^-1`` as pose9 ``(..., 9)``: the inverse of
    :func:`tool_to_object` for the same in-hand inputs."""
    T = pose9_to_matrix(np.asarray(pose9, dtype=np.float64))
    T_to = inhand_se2_to_matrix(np.asarray(inhand, dtype=np.float64))
    return matrix_to_pose9(tool_pose(T, T_to))


def to_object_frame(episodes: Sequence[Mapping[str, np.ndarray]]) -> list[dict[str, np.ndarray]]:
    """Shallow copies of ``episodes`` whose ``proprio`` and ``action`` are object poses:
    step ``t`` of each is mapped with the episode's in-hand input ``inhand[t]``
    (:func:`tool_to_object`); the tool-frame arrays stay under ``proprio_tool`` and
    ``action_tool``.

    Raises:
        ValueError: when an episode has no ``inhand`` input of its length.
    """
    key = PolicyNormalizer.INHAND_KEY
    out = []
    for e, ep in enumerate(episodes):
        T = len(ep["proprio"])
        se2 = np.asarray(ep.get(key, np.zeros((0, 3))), dtype=np.float64)
        if se2.shape != (T, 3):
            raise ValueError(
                f"episode {e}: the object frame needs the in-hand input '{key}' of shape "
                f"({T}, 3), got {se2.shape}"
            )
        out.append(
            {
                **ep,
                "proprio_tool": ep["proprio"],
                "action_tool": ep["action"],
                "proprio": tool_to_object(ep["proprio"], se2).astype(np.float32),
                "action": tool_to_object(ep["action"], se2).astype(np.float32),
            }
        )
    return out
