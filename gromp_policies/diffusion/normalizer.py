"""Per-channel linear normalisation to ``(-1, 1)`` from dataset statistics.

The paper normalises each shear component channel (``x_L, y_L, x_R, y_R``) and each
translation component of the proprioception and of the actions linearly to ``(-1, 1)`` using
the range found in the dataset, and leaves the 6D rotation (two rotation-matrix columns)
un-normalised, as suggested for Diffusion Policy. :class:`ChannelNormalizer` does exactly
that for one array layout; :class:`PolicyNormalizer` bundles the three the policy needs.

``normalize(x) = x * scale + offset`` with ``scale = 2 / (max - min)``,
``offset = -1 - min * scale``. Channels listed in ``identity_channels`` get ``scale = 1``,
``offset = 0``. A constant channel (``max - min < range_eps``) gets ``scale = 1`` and an
offset that maps its value to 0, so it stays finite and round-trips exactly. Both methods
accept numpy arrays and torch tensors (any leading batch dims).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from gromp_envs.atomic_files import read_json

#: Channel ranges below this are treated as constant (mm for shear, metres for translations).
RANGE_EPS = 1e-6

Array = NDArray[np.floating] | torch.Tensor


class ChannelNormalizer:
    """Affine per-channel map to ``(-1, 1)``.

    Args:
        scale: ``(C,)`` multiplicative factors.
        offset: ``(C,)`` additive offsets.
        channel_axis: negative axis of the channel dimension in the arrays it is applied to
            (``-1`` for ``(..., 9)`` poses, ``-3`` for ``(..., 4, 13, 18)`` shear fields).
    """

    def __init__(self, scale: ArrayLike, offset: ArrayLike, channel_axis: int = -1) -> None:
        scale = np.asarray(scale, dtype=np.float64)
        offset = np.asarray(offset, dtype=np.float64)
        if scale.ndim != 1 or scale.shape != offset.shape:
            raise ValueError(
                f"scale and offset must be matching 1-D arrays, got {scale.shape} and "
                f"{offset.shape}"
            )
        if not (np.all(np.isfinite(scale)) and np.all(np.isfinite(offset))):
            raise ValueError("scale and offset must be finite")
        if np.any(scale == 0):
            raise ValueError("scale must be non-zero")
        if channel_axis >= 0:
            raise ValueError(f"channel_axis must be negative, got {channel_axis}")
        self.scale = scale
        self.offset = offset
        self.channel_axis = int(channel_axis)

    @classmethod
    def fit(
        cls,
        data: ArrayLike,
        channel_axis: int = -1,
        identity_channels: Sequence[int] = (),
        range_eps: float = RANGE_EPS,
    ) -> ChannelNormalizer:
        """Fit min/max per channel over every axis but ``channel_axis``.

        Args:
            data: array with the channel dimension at ``channel_axis``.
            channel_axis: negative channel axis.
            identity_channels: channels left unnormalised (scale 1, offset 0).
            range_eps: ranges below this count as constant.

        Raises:
            ValueError: on empty or non-finite data or an out-of-range identity channel.
        """
        x = np.asarray(data, dtype=np.float64)
        if x.ndim < -channel_axis or x.size == 0:
            raise ValueError(f"cannot fit a normaliser on data of shape {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("cannot fit a normaliser on data with NaN or inf")
        x = np.moveaxis(x, channel_axis, 0).reshape(x.shape[channel_axis], -1)
        lo, hi = x.min(axis=1), x.max(axis=1)
        rng = hi - lo
        const = rng < range_eps
        scale = np.where(const, 1.0, 2.0 / np.where(const, 1.0, rng))
        offset = np.where(const, -0.5 * (lo + hi), -1.0 - lo * scale)
        ident = np.asarray(list(identity_channels), dtype=int)
        if ident.size and (ident.min() < 0 or ident.max() >= x.shape[0]):
            raise ValueError(f"identity_channels {list(identity_channels)} out of range")
        scale[ident] = 1.0
        offset[ident] = 0.0
        return cls(scale, offset, channel_axis)

    @property
    def num_channels(self) -> int:
        return int(self.scale.shape[0])

    def _params(self, x: Array) -> tuple[Any, Any]:
        if x.ndim < -self.channel_axis or x.shape[self.channel_axis] != self.num_channels:
            raise ValueError(
                f"expected {self.num_channels} channels at axis {self.channel_axis}, got shape "
                f"{tuple(x.shape)}"
            )
        shape = (self.num_channels,) + (1,) * (-self.channel_axis - 1)
        if isinstance(x, torch.Tensor):
            dtype = x.dtype if x.is_floating_point() else torch.float32
            s = torch.as_tensor(self.scale, dtype=dtype, device=x.device).reshape(shape)
            o = torch.as_tensor(self.offset, dtype=dtype, device=x.device).reshape(shape)
            return s, o
        dtype = x.dtype if np.issubdtype(x.dtype, np.floating) else np.float64
        return self.scale.astype(dtype).reshape(shape), self.offset.astype(dtype).reshape(shape)

    def normalize(self, x: Array) -> Array:
        """Map raw values to the normalised domain (same type, dtype and shape)."""
        x = x if isinstance(x, torch.Tensor) else np.asarray(x)
        s, o = self._params(x)
        return x * s + o

    def unnormalize(self, y: Array) -> Array:
        """Inverse of :meth:`normalize`."""
        y = y if isinstance(y, torch.Tensor) else np.asarray(y)
        s, o = self._params(y)
        return (y - o) / s

    def to_dict(self) -> dict[str, Any]:
        return {
            "scale": self.scale.tolist(),
            "offset": self.offset.tolist(),
            "channel_axis": self.channel_axis,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ChannelNormalizer:
        try:
            return cls(d["scale"], d["offset"], int(d["channel_axis"]))
        except KeyError as e:
            raise ValueError(f"normaliser dict misses key {e}") from None

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, ChannelNormalizer)
            and self.channel_axis == other.channel_axis
            and np.array_equal(self.scale, other.scale)
            and np.array_equal(self.offset, other.offset)
        )

    def __repr__(self) -> str:
        return f"ChannelNormalizer(channels={self.num_channels}, channel_axis={self.channel_axis})"


#: pose9 channels left unnormalised: the 6D rotation (two rotation-matrix columns).
ROTATION_CHANNELS = tuple(range(3, 9))


class PolicyNormalizer:
    """The normalisers of the policy: ``shear`` (4 channels), ``proprio`` and ``action``
    (pose9, translations normalised, rotation columns raw) and, for a policy with an in-hand
    pose input, ``inhand`` (``(y, z, theta)``, all three normalised).

    Args:
        shear: normaliser with ``channel_axis=-3``.
        proprio: normaliser with ``channel_axis=-1`` over 9 channels.
        action: normaliser with ``channel_axis=-1`` over 9 channels.
        inhand: normaliser with ``channel_axis=-1`` over 3 channels, or ``None``.
    """

    KEYS = ("shear", "proprio", "action")
    #: Episode key of the in-hand pose input (filled by the training code).
    INHAND_KEY = "inhand"

    def __init__(
        self,
        shear: ChannelNormalizer,
        proprio: ChannelNormalizer,
        action: ChannelNormalizer,
        inhand: ChannelNormalizer | None = None,
    ) -> None:
        self.shear = shear
        self.proprio = proprio
        self.action = action
        self.inhand = inhand

    @classmethod
    def fit(
        cls,
        episodes: Sequence[dict[str, np.ndarray]],
        inhand: bool = False,
        normalize_rotations: bool = False,
    ) -> PolicyNormalizer:
        """Fit on every time step of ``episodes`` (contract episode dicts).

        Args:
            episodes: the episodes to fit on (the training split only, so that nothing about
                the validation episodes leaks into the model).
            inhand: also fit the in-hand input normaliser on ``episode["inhand"] (T, 3)``.
            normalize_rotations: map the six rotation-column channels of proprio and action
                to ``(-1, 1)`` by their range too, instead of leaving them raw.

        Raises:
            ValueError: on an empty list or missing keys.
        """
        if len(episodes) == 0:
            raise ValueError("cannot fit a normaliser on zero episodes")
        keys = cls.KEYS + ((cls.INHAND_KEY,) if inhand else ())
        for i, ep in enumerate(episodes):
            missing = [k for k in keys if k not in ep]
            if missing:
                raise ValueError(f"episode {i} misses keys {missing}")
        cat = {k: np.concatenate([np.asarray(ep[k]) for ep in episodes]) for k in keys}
        raw = () if normalize_rotations else ROTATION_CHANNELS
        return cls(
            shear=ChannelNormalizer.fit(cat["shear"], channel_axis=-3),
            proprio=ChannelNormalizer.fit(cat["proprio"], identity_channels=raw),
            action=ChannelNormalizer.fit(cat["action"], identity_channels=raw),
            inhand=ChannelNormalizer.fit(cat[cls.INHAND_KEY]) if inhand else None,
        )

    def to_dict(self) -> dict[str, Any]:
        d = {k: getattr(self, k).to_dict() for k in self.KEYS}
        if self.inhand is not None:
            d[self.INHAND_KEY] = self.inhand.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PolicyNormalizer:
        missing = [k for k in cls.KEYS if k not in d]
        if missing:
            raise ValueError(f"normaliser file misses sections {missing}")
        inhand = d.get(cls.INHAND_KEY)
        return cls(
            **{k: ChannelNormalizer.from_dict(d[k]) for k in cls.KEYS},
            inhand=None if inhand is None else ChannelNormalizer.from_dict(inhand),
        )

    def save(self, path: str) -> None:
        """Write as JSON (floats written with full precision, so loading is exact)."""
        with open(path, "w") as f:
            json.dump(self.to_dict(), f, indent=1)

    @classmethod
    def load(cls, path: str) -> PolicyNormalizer:
        """Read a normaliser written by :meth:`save`.

        Raises:
            FileNotFoundError: if ``path`` does not exist.
            ValueError: naming ``path``, on a corrupt file or one that is not a normaliser.
        """
        d = read_json(path, "policy normaliser", "save the policy again or train it anew")
        try:
            return cls.from_dict(d)
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            raise ValueError(f"{path}: not a policy normaliser ({e!r})") from None

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, PolicyNormalizer)
            and all(getattr(self, k) == getattr(other, k) for k in self.KEYS)
            and self.inhand == other.inhand
        )
