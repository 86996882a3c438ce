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
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..lie import matrix_to_inhand_se2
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
