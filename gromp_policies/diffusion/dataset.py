"""Demonstration processing: (observation, action chunk) pairs from contract episode dicts.

Follows the paper's "Demonstration Processing":

- **64 pairs per episode.** Episode ``e`` of length ``T`` contributes the time indices
  ``t_j = floor(j * T / 64)``, ``j = 0..63`` (:func:`sample_time_indices`): evenly spread
  over the whole episode, deterministic, and for the env's 256-step episodes exactly the
  rollout's decision points ``0, 4, 8, ..., 252`` (one prediction every 4 executed actions).
  Episodes shorter than 64 steps repeat indices.
- **Pairs.** Observation = ``(shear, proprio[, inhand])`` at the ``T_o`` steps
  ``t - T_o + 1 .. t`` (observation horizon ``T_o``, the paper's 1 by default; indices before
  the episode start repeat step 0, as a rollout does at its first step); action chunk =
  ``action[t : t + 8]``, padded past the episode end by repeating the last action (the robot
  holds its final command). ``inhand`` is the in-hand pose input ``(T, 3)`` the training code
  adds to the episode when the policy has one.
- **Normalisation** with a :class:`~gromp_policies.diffusion.normalizer.PolicyNormalizer`
  (shear channels and translations to ``(-1, 1)``, 6D rotation raw).
- **8x augmentation.** Every pair appears ``augment_copies`` times; copy ``c`` of pair ``p`` is
  dataset item ``c * n_pairs + p``. Copies add ``N(0, 0.1)`` noise to the *normalised* shear
  field (copy 0 stays clean when ``clean_first_copy``). The noise of item ``i`` is drawn from
  ``numpy.random.default_rng([seed, i])``, so the augmented dataset is a fixed, seeded set
  like the paper's (10 episodes -> 5120 items).
- **80:20 split by episode** (:func:`split_episodes`): whole episodes go to validation, so no
  validation chunk overlaps a training chunk in time.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from numpy.typing import NDArray
from torch.utils.data import Dataset

from .config import SHEAR_SHAPE, DataConfig
from .normalizer import PolicyNormalizer

#: Most bytes of augmentation noise a :class:`ChunkDataset` keeps instead of drawing again.
NOISE_CACHE_BYTES = 256 * 2**20
#: Keys an episode needs for behaviour cloning (the contract has more; they are ignored here).
REQUIRED_KEYS = ("proprio", "shear", "action")


def validate_episode(episode: dict[str, np.ndarray], index: int = 0) -> int:
    """Check one contract episode dict and return its length ``T``.

    Raises:
        TypeError: when ``episode`` is not a dict.
        ValueError: on missing keys, wrong shapes, differing lengths or non-finite values.
    """
    if not isinstance(episode, dict):
        raise TypeError(f"episode {index} must be a dict, got {type(episode).__name__}")
    missing = [k for k in REQUIRED_KEYS if k not in episode]
    if missing:
        raise ValueError(f"episode {index} misses keys {missing}")
    expected = {"proprio": (9,), "shear": SHEAR_SHAPE, "action": (9,)}
    lengths = set()
    for key, tail in expected.items():
        arr = np.asarray(episode[key])
        if arr.ndim != 1 + len(tail) or tuple(arr.shape[1:]) != tail:
            raise ValueError(
                f"episode {index} {key!r} must have shape (T, {', '.join(map(str, tail))}), got "
                f"{arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"episode {index} {key!r} contains NaN or inf")
        lengths.add(arr.shape[0])
    if len(lengths) != 1:
        raise ValueError(f"episode {index} has arrays of different lengths {sorted(lengths)}")
    T = lengths.pop()
    if T < 1:
        raise ValueError(f"episode {index} is empty")
    return T


def sample_time_indices(length: int, num_pairs: int) -> NDArray[np.int64]:
    """Time indices ``floor(j * length / num_pairs)`` for ``j = 0..num_pairs-1``.

    Evenly spread over ``[0, length)``; distinct when ``length >= num_pairs``.
    """
    if length < 1 or num_pairs < 1:
        raise ValueError(f"length and num_pairs must be >= 1, got {length}, {num_pairs}")
    return (np.arange(num_pairs, dtype=np.int64) * length) // num_pairs


def action_chunk(actions: np.ndarray, t: int, horizon: int) -> np.ndarray:
    """``actions[t : t + horizon]``, padded at the end by repeating ``actions[-1]``."""
    T = actions.shape[0]
    idx = np.minimum(np.arange(t, t + horizon), T - 1)
    return actions[idx]


def observation_indices(t: int, n_obs_steps: int) -> NDArray[np.int64]:
    """Steps ``t - n_obs_steps + 1 .. t`` of an observation window, clamped at 0."""
    return np.maximum(np.arange(t - n_obs_steps + 1, t + 1, dtype=np.int64), 0)


def split_episodes(num_episodes: int, val_ratio: float, seed: int) -> tuple[list[int], list[int]]:
    """Seeded split of episode indices into (train, validation).

    ``round(val_ratio * num_episodes)`` episodes (at least one when ``val_ratio > 0`` and there
    are two or more episodes, never all of them) go to validation, chosen by a permutation from
    ``numpy.random.default_rng(seed)``. Both lists are sorted.
    """
    if num_episodes < 1:
        raise ValueError(f"need at least one episode, got {num_episodes}")
    if not 0.0 <= val_ratio < 1.0:
        raise ValueError(f"val_ratio must be in [0, 1), got {val_ratio}")
    n_val = int(round(val_ratio * num_episodes))
    if val_ratio > 0 and num_episodes >= 2:
        n_val = max(n_val, 1)
    n_val = min(n_val, num_episodes - 1)
    perm = np.random.default_rng(seed).permutation(num_episodes)
    return sorted(perm[n_val:].tolist()), sorted(perm[:n_val].tolist())


class ChunkDataset(Dataset):
    """Augmented (observation, action chunk) pairs, normalised, as a torch ``Dataset``.

    Args:
        episodes: contract episode dicts (``proprio (T, 9)``, ``shear (T, 4, 13, 18)``,
            ``action (T, 9)``, and ``inhand (T, 3)`` when ``inhand=True``; other keys ignored).
        normalizer: fitted normaliser (on the training split).
        horizon: action chunk length (8).
        config: pairs per episode, augmentation copies and noise.
        seed: seeds the augmentation noise.
        augment: ``False`` gives one clean copy per pair (``len = n_pairs``).
        n_obs_steps: observation horizon ``T_o``.
        inhand: include the in-hand pose input (needs ``normalizer.inhand``).

    Items are dicts of float32 tensors: ``"shear" (T_o, 4, 13, 18)``, ``"proprio" (T_o, 9)``,
    ``"action" (horizon, 9)`` and, with ``inhand``, ``"inhand" (T_o, 3)``, all normalised.
    """

    def __init__(
        self,
        episodes: Sequence[dict[str, np.ndarray]],
        normalizer: PolicyNormalizer,
        horizon: int = 8,
        config: DataConfig | None = None,
        seed: int = 0,
        augment: bool = True,
        n_obs_steps: int = 1,
        inhand: bool = False,
    ) -> None:
        if len(episodes) == 0:
            raise ValueError("ChunkDataset needs at least one episode")
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        if n_obs_steps < 1:
            raise ValueError(f"n_obs_steps must be >= 1, got {n_obs_steps}")
        if inhand and normalizer.inhand is None:
            raise ValueError("inhand=True needs a normaliser fitted with inhand=True")
        self.config = config or DataConfig()
        self.horizon = int(horizon)
        self.n_obs_steps = int(n_obs_steps)
        self.has_inhand = bool(inhand)
        self.seed = int(seed)
        self.copies = self.config.augment_copies if augment else 1
        self.noise_std = self.config.shear_noise_std if augment else 0.0
        self._noise_cache: dict[int, np.ndarray] = {}
        cols: dict[str, list[np.ndarray]] = {"shear": [], "proprio": [], "action": []}
        if inhand:
            cols["inhand"] = []
        ep_ids, t_ids = [], []
        P = self.config.pairs_per_episode
        for e, ep in enumerate(episodes):
            T = validate_episode(ep, e)
            if inhand:
                arr = np.asarray(ep.get("inhand", np.zeros((0, 0))))
                if arr.shape != (T, 3) or not np.all(np.isfinite(arr)):
                    raise ValueError(
                        f"episode {e} needs a finite 'inhand' input of shape ({T}, 3), got "
                        f"{arr.shape}"
                    )
            ts = sample_time_indices(T, P)
            window = np.stack([observation_indices(int(t), self.n_obs_steps) for t in ts])
            acts = np.asarray(ep["action"], dtype=np.float32)
            for key in ("shear", "proprio") + (("inhand",) if inhand else ()):
                cols[key].append(np.asarray(ep[key], dtype=np.float32)[window])
            cols["action"].append(np.stack([action_chunk(acts, int(t), self.horizon) for t in ts]))
            ep_ids.append(np.full(P, e, dtype=np.int64))
            t_ids.append(ts)
        self.shear = normalizer.shear.normalize(np.concatenate(cols["shear"])).astype(np.float32)
        self.proprio = normalizer.proprio.normalize(np.concatenate(cols["proprio"])).astype(
            np.float32
        )
        self.action = normalizer.action.normalize(np.concatenate(cols["action"])).astype(np.float32)
        self.inhand = (
            normalizer.inhand.normalize(np.concatenate(cols["inhand"])).astype(np.float32)
            if inhand
            else None
        )
        #: Episode index (into ``episodes``) of every pair.
        self.episode_ids = np.concatenate(ep_ids)
        #: Time index of every pair's (latest) observation.
        self.time_indices = np.concatenate(t_ids)
        self.num_pairs = int(self.shear.shape[0])

    def __len__(self) -> int:
        return self.num_pairs * self.copies

    def _resolve(self, index: int) -> tuple[int, int, int]:
        """``(canonical index, pair, copy)`` of item ``index`` (negative indices allowed)."""
        index = int(index)
        if not -len(self) <= index < len(self):
            raise IndexError(f"index {index} out of range for ChunkDataset of length {len(self)}")
        index %= len(self)
        return index, index % self.num_pairs, index // self.num_pairs

    def _noise(self, index: int, copy: int) -> np.ndarray | None:
        if self.noise_std == 0 or (copy == 0 and self.config.clean_first_copy):
            return None
        cached = self._noise_cache.get(index)
        if cached is not None:
            return cached
        rng = np.random.default_rng([self.seed, index])
        noise = rng.normal(0.0, self.noise_std, size=self.shear.shape[1:]).astype(np.float32)
        # Training draws each item some 30 times; its noise is a function of (seed, index), so
        # it is kept (up to NOISE_CACHE_BYTES) rather than drawn again.
        if (len(self._noise_cache) + 1) * noise.nbytes <= NOISE_CACHE_BYTES:
            noise.flags.writeable = False
            self._noise_cache[index] = noise
        return noise

    def get_numpy(self, indices: Sequence[int] | np.ndarray) -> dict[str, np.ndarray]:
        """Items ``indices`` stacked into numpy arrays (the fast path of the training loop)."""
        resolved = [self._resolve(i) for i in np.asarray(indices, dtype=np.int64).reshape(-1)]
        pairs = np.asarray([p for _, p, _ in resolved], dtype=np.int64)
        shear = self.shear[pairs]
        for row, (i, _, c) in enumerate(resolved):
            noise = self._noise(i, c)
            if noise is not None:
                shear[row] += noise
        out = {"shear": shear, "proprio": self.proprio[pairs], "action": self.action[pairs]}
        if self.inhand is not None:
            out["inhand"] = self.inhand[pairs]
        return out

    def get_batch(self, indices: Sequence[int] | np.ndarray) -> dict[str, torch.Tensor]:
        """Items ``indices`` as a batch of float32 tensors."""
        return {k: torch.from_numpy(v) for k, v in self.get_numpy(indices).items()}

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        return {k: v[0] for k, v in self.get_batch([index]).items()}
