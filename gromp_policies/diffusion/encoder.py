"""Observation encoder: the paper's shear-field CNN ``VF`` and ``O = VF(shear) (+) proprio``.

``VF`` (paper, table "VF encoder layers"):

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
"""

from __future__ import annotations

import torch
from torch import nn

from .config import EncoderConfig


class ShearEncoder(nn.Module):
    """Shear-field CNN, ``(B, 4, 13, 18) -> (B, feature_dim)``.

    Args:
        config: layer sizes (:class:`~gromp_policies.diffusion.config.EncoderConfig`).

    Raises:
        ValueError: when ``shear_shape`` is too small for the convolutions and poolings.
    """

    def __init__(self, config: EncoderConfig) -> None:
        super().__init__()
        self.config = config
        c_in, H, W = config.shear_shape
        layers: list[nn.Module] = []
        k = config.kernel_size
        # "same" as PyTorch defines it for even kernels (the extra row/column at the end),
        # written as an explicit pad so no padded copy warning is raised per call.
        lo, hi = (k - 1) // 2, k - 1 - (k - 1) // 2
        for c_out in config.channels:
            if config.padding == "same":
                layers.append(nn.ZeroPad2d((lo, hi, lo, hi)))
            layers += [nn.Conv2d(c_in, c_out, k), nn.ReLU(), nn.MaxPool2d(config.pool)]
            c_in = c_out
        self.conv = nn.Sequential(*layers)
        h, w = H, W
        for _ in config.channels:
            if config.padding == "valid":
                h, w = h - config.kernel_size + 1, w - config.kernel_size + 1
            h, w = h // config.pool, w // config.pool
            if h < 1 or w < 1:
                raise ValueError(
                    f"shear_shape {config.shear_shape} is too small for {len(config.channels)} "
                    f"conv({config.kernel_size}, {config.padding}) + maxpool({config.pool}) stages"
                )
        self.flat_dim = c_in * h * w
        self.proj = nn.Linear(self.flat_dim, config.feature_dim)

    def forward(self, shear: torch.Tensor) -> torch.Tensor:
        if tuple(shear.shape[1:]) != self.config.shear_shape:
            raise ValueError(
                f"shear must be (B, {', '.join(map(str, self.config.shear_shape))}), got "
                f"{tuple(shear.shape)}"
            )
        return self.proj(self.conv(shear).flatten(1))


class ObservationEncoder(nn.Module):
    """``O = VF(shear) (+) proprio`` for an observation horizon of 1.

    Forward: normalised ``shear (B, 4, 13, 18)`` and normalised ``proprio (B, 9)`` ->
    ``(B, feature_dim + 9)``.
    """

    def __init__(self, config: EncoderConfig, proprio_dim: int = 9) -> None:
        super().__init__()
        self.shear_encoder = ShearEncoder(config)
        self.proprio_dim = proprio_dim
        self.output_dim = config.feature_dim + proprio_dim

    def forward(self, shear: torch.Tensor, proprio: torch.Tensor) -> torch.Tensor:
        if proprio.ndim != 2 or proprio.shape[-1] != self.proprio_dim:
            raise ValueError(f"proprio must be (B, {self.proprio_dim}), got {tuple(proprio.shape)}")
        if proprio.shape[0] != shear.shape[0]:
            raise ValueError(
                f"batch sizes differ: shear {shear.shape[0]}, proprio {proprio.shape[0]}"
            )
        return torch.cat([self.shear_encoder(shear), proprio], dim=-1)
