"""Observation encoder: the shear-field encoder ``VF`` and ``O = [VF(shear), proprio, inhand]``.

``VF`` of the paper (table "VF encoder layers", ``EncoderConfig(kind="cnn")``):

=========  =========================================
Layer      Description
=========  =========================================
Conv2D     In 4, out 16, 4x4, (ReLU), MaxPool(2)
Conv2D     In 16, out 64, 4x4, (ReLU), MaxPool(2)
Flatten    to size ``h``
Linear     In ``h``, out 128
=========  =========================================

The table lists no activations; a ReLU follows each convolution (a stack of linear maps
would otherwise collapse into one). With ``padding="same"`` (default) a 13 x 18 field maps
to ``13x18 -> pool 6x9 -> 6x9 -> pool 3x4``, so ``h = 64 * 3 * 4 = 768``; with ``"valid"``
``h = 64 * 1 * 2 = 128``. ``h`` is computed from ``shear_shape`` at construction, so other
field sizes work as long as both poolings keep at least one cell.

Two variants keep the contact location explicit (``EncoderConfig.kind``): ``"coord"``
appends the pixel coordinates as two input channels (CoordConv), ``"keypoints"`` replaces
pooling + flatten by a spatial softmax (expected ``(u, v)`` of every feature map).

:class:`ObservationEncoder` encodes each of the ``T_o`` observation steps and concatenates
the step features ``[VF(shear_t), proprio_t, inhand_t]`` in time order.
"""

from __future__ import annotations

import torch
from torch import nn

from .config import EncoderConfig


def _coord_grid(H: int, W: int) -> torch.Tensor:
    """``(2, H, W)``: column coordinate ``u`` and row coordinate ``v``, each in ``[-1, 1]``."""
    v, u = torch.meshgrid(torch.linspace(-1, 1, H), torch.linspace(-1, 1, W), indexing="ij")
    return torch.stack([u, v])


class SpatialSoftmax(nn.Module):
    """Expected image position of every feature map: ``(B, K, H, W) -> (B, K, 2)``.

    ``p_k(u, v) = softmax_{u,v}(x_k(u, v) / T)`` with a learned temperature ``T`` (initially
    1); the output is ``sum_{u,v} p_k(u, v) * (u, v)`` with ``u, v in [-1, 1]`` (columns, rows).
    """

    def __init__(self, H: int, W: int) -> None:
        super().__init__()
        self.register_buffer("grid", _coord_grid(H, W).reshape(2, H * W).T, persistent=False)
        self.log_temperature = nn.Parameter(torch.zeros(()))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        B, K = x.shape[:2]
        logits = x.reshape(B, K, -1) * torch.exp(-self.log_temperature)
        return torch.softmax(logits, dim=-1) @ self.grid  # (B, K, 2)


class ShearEncoder(nn.Module):
    """Shear-field encoder, ``(B, 4, 13, 18) -> (B, feature_dim)``.

    Args:
        config: kind and layer sizes (:class:`~gromp_policies.diffusion.config.EncoderConfig`).

    Raises:
        ValueError: when ``shear_shape`` is too small for the convolutions and poolings.
    """

    def __init__(self, config: EncoderConfig) -> None:
        super().__init__()
        self.config = config
        c_in, H, W = config.shear_shape
        kind = config.kind
        if kind == "coord":
            self.register_buffer("coords", _coord_grid(H, W), persistent=False)
            c_in += 2
        layers: list[nn.Module] = []
        k = config.kernel_size
        # "same" as PyTorch defines it for even kernels (the extra row/column at the end),
        # written as an explicit pad so no padded copy warning is raised per call.
        lo, hi = (k - 1) // 2, k - 1 - (k - 1) // 2
        same = config.padding == "same" or kind == "keypoints"
        for c_out in config.channels:
            if same:
                layers.append(nn.ZeroPad2d((lo, hi, lo, hi)))
            layers += [nn.Conv2d(c_in, c_out, k), nn.ReLU()]
            if kind != "keypoints":
                layers.append(nn.MaxPool2d(config.pool))
            c_in = c_out
        self.conv = nn.Sequential(*layers)
        if kind == "keypoints":
            self.softmax = SpatialSoftmax(H, W)
            # keypoint (u, v) and mean activation of every map, plus the raw field's channel means
            self.flat_dim = 3 * c_in + config.shear_shape[0]
        else:
            h, w = H, W
            for _ in config.channels:
                if not same:
                    h, w = h - k + 1, w - k + 1
                h, w = h // config.pool, w // config.pool
                if h < 1 or w < 1:
                    raise ValueError(
                        f"shear_shape {config.shear_shape} is too small for "
                        f"{len(config.channels)} conv({k}, {config.padding}) + "
                        f"maxpool({config.pool}) stages"
                    )
            self.flat_dim = c_in * h * w
        self.proj = nn.Linear(self.flat_dim, config.feature_dim)

    def forward(self, shear: torch.Tensor) -> torch.Tensor:
        if tuple(shear.shape[1:]) != self.config.shear_shape:
            raise ValueError(
                f"shear must be (B, {', '.join(map(str, self.config.shear_shape))}), got "
                f"{tuple(shear.shape)}"
            )
        x = shear
        if self.config.kind == "coord":
            x = torch.cat([x, self.coords.expand(x.shape[0], -1, -1, -1)], dim=1)
        h = self.conv(x)
        if self.config.kind == "keypoints":
            feats = [self.softmax(h).flatten(1), h.mean(dim=(2, 3)), shear.mean(dim=(2, 3))]
            return self.proj(torch.cat(feats, dim=-1))
        return self.proj(h.flatten(1))


class ObservationEncoder(nn.Module):
    """``O = [VF(shear_t), proprio_t, inhand_t]`` for ``t`` over the ``T_o`` observation steps.

    Forward: normalised ``shear (B, T_o, 4, 13, 18)``, ``proprio (B, T_o, 9)`` and, when
    ``inhand_dim > 0``, ``inhand (B, T_o, inhand_dim)`` -> ``(B, T_o * step_dim)`` with
    ``step_dim = feature_dim + 9 + inhand_dim``. For ``T_o = 1`` the time axis may be omitted
    (``shear (B, 4, 13, 18)``, ``proprio (B, 9)``).
    """

    def __init__(
        self,
        config: EncoderConfig,
        proprio_dim: int = 9,
        n_obs_steps: int = 1,
        inhand_dim: int = 0,
    ) -> None:
        super().__init__()
        self.shear_encoder = ShearEncoder(config)
        self.proprio_dim = proprio_dim
        self.n_obs_steps = n_obs_steps
        self.inhand_dim = inhand_dim
        self.step_dim = config.feature_dim + proprio_dim + inhand_dim
        self.output_dim = n_obs_steps * self.step_dim

    def _timed(self, name: str, x: torch.Tensor, tail: tuple[int, ...]) -> torch.Tensor:
        if x.ndim == 1 + len(tail) and self.n_obs_steps == 1:
            x = x.unsqueeze(1)
        if x.ndim != 2 + len(tail) or tuple(x.shape[1:]) != (self.n_obs_steps, *tail):
            dims = ", ".join(map(str, (self.n_obs_steps, *tail)))
            raise ValueError(f"{name} must be (B, {dims}), got {tuple(x.shape)}")
        return x

    def forward(
        self, shear: torch.Tensor, proprio: torch.Tensor, inhand: torch.Tensor | None = None
    ) -> torch.Tensor:
        shear = self._timed("shear", shear, self.shear_encoder.config.shear_shape)
        proprio = self._timed("proprio", proprio, (self.proprio_dim,))
        parts = [proprio]
        if self.inhand_dim:
            if inhand is None:
                raise ValueError("this encoder takes an in-hand pose input: pass inhand")
            parts.append(self._timed("inhand", inhand, (self.inhand_dim,)))
        B = proprio.shape[0]
        sizes = [shear.shape[0]] + [p.shape[0] for p in parts]
        if any(n != B for n in sizes):
            raise ValueError(f"batch sizes differ: shear, proprio(, inhand) have {sizes}")
        To = self.n_obs_steps
        vf = self.shear_encoder(shear.reshape(B * To, *shear.shape[2:])).reshape(B, To, -1)
        return torch.cat([vf, *parts], dim=-1).reshape(B, To * self.step_dim)
