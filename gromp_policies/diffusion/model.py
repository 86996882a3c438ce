"""Noise-prediction network: a conditional 1D temporal CNN U-Net with FiLM (Diffusion Policy).

Shapes use Diffusion Policy's letters: ``B`` batch, ``T`` action horizon, ``Da`` action
dimension, ``Dc`` global conditioning (observation feature) dimension.

Structure (Chi et al., 2023): the diffusion step ``k`` is embedded with a sinusoidal
embedding followed by an MLP; it is concatenated with the observation feature into the
conditioning vector. Every :class:`ConditionalResidualBlock1D` applies two
``Conv1d -> GroupNorm -> Mish`` blocks; after the first, the conditioning vector is mapped
(``Mish -> Linear``) to a per-channel scale and bias (FiLM) applied to the feature map. The
U-Net has one level per entry of ``down_dims``, two residual blocks per level, strided-conv
downsampling between levels, two residual blocks in the middle, transposed-conv upsampling with
skip connections on the way up, and a final conv block plus 1x1 projection back to ``Da``.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from .config import UnetConfig


class SinusoidalPosEmb(nn.Module):
    """Sinusoidal embedding of a (diffusion step) scalar, ``(B,) -> (B, dim)``.

    Half of the features are ``sin(k * f_j)``, half ``cos(k * f_j)`` with frequencies
    ``f_j = 10000 ** (-j / (dim / 2 - 1))`` as in the Transformer positional encoding.
    """

    def __init__(self, dim: int) -> None:
        super().__init__()
        if dim < 4 or dim % 2:
            raise ValueError(f"SinusoidalPosEmb dim must be even and >= 4, got {dim}")
        self.dim = dim
        half = dim // 2
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32) / (half - 1))
        self.register_buffer("freqs", freqs, persistent=False)

    def forward(self, k: torch.Tensor) -> torch.Tensor:
        arg = k.to(torch.float32)[:, None] * self.freqs[None, :]
        return torch.cat([arg.sin(), arg.cos()], dim=-1)


class Conv1dBlock(nn.Module):
    """``Conv1d(k, same padding) -> GroupNorm -> Mish``, ``(B, Cin, T) -> (B, Cout, T)``."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, n_groups: int):
        super().__init__()
        self.block = nn.Sequential(
            nn.Conv1d(in_channels, out_channels, kernel_size, padding=kernel_size // 2),
            nn.GroupNorm(n_groups, out_channels),
            nn.Mish(),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.block(x)


class ConditionalResidualBlock1D(nn.Module):
    """Residual block with FiLM conditioning.

    ``h = block0(x); h = scale(c) * h + bias(c); h = block1(h); out = h + residual(x)`` with
    ``(scale, bias) = Linear(Mish(c))`` per output channel and ``residual`` a 1x1 conv when the
    channel count changes.

    Shapes: ``x (B, Cin, T)``, ``cond (B, Dcond)`` -> ``(B, Cout, T)``.
    """

    def __init__(
        self, in_channels: int, out_channels: int, cond_dim: int, kernel_size: int, n_groups: int
    ) -> None:
        super().__init__()
        self.out_channels = out_channels
        self.block0 = Conv1dBlock(in_channels, out_channels, kernel_size, n_groups)
        self.block1 = Conv1dBlock(out_channels, out_channels, kernel_size, n_groups)
        self.cond_encoder = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * out_channels))
        self.residual = (
            nn.Conv1d(in_channels, out_channels, 1)
            if in_channels != out_channels
            else nn.Identity()
        )

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        h = self.block0(x)
        film = self.cond_encoder(cond).unsqueeze(-1)  # (B, 2 * Cout, 1)
        scale, bias = film[:, : self.out_channels], film[:, self.out_channels :]
        h = scale * h + bias
        h = self.block1(h)
        return h + self.residual(x)


class ConditionalUnet1D(nn.Module):
    """Noise-prediction network ``eps_theta(a_k, O, k)``.

    Args:
        input_dim: ``Da``, action dimension (9 for pose9).
        global_cond_dim: ``Dc``, observation feature dimension.
        config: sizes (:class:`~gromp_policies.diffusion.config.UnetConfig`).

    Forward:
        ``sample (B, T, Da)``, ``timestep`` int tensor ``(B,)`` or scalar, ``global_cond (B, Dc)``
        -> predicted noise ``(B, T, Da)``. ``T`` must be divisible by
        ``2 ** (len(down_dims) - 1)``.
    """

    def __init__(self, input_dim: int, global_cond_dim: int, config: UnetConfig) -> None:
        super().__init__()
        self.input_dim = input_dim
        self.global_cond_dim = global_cond_dim
        self.config = config
        dsed = config.diffusion_step_embed_dim
        k, g = config.kernel_size, config.n_groups
        self.step_encoder = nn.Sequential(
            SinusoidalPosEmb(dsed),
            nn.Linear(dsed, 4 * dsed),
            nn.Mish(),
            nn.Linear(4 * dsed, dsed),
        )
        cond_dim = dsed + global_cond_dim
        dims = (input_dim, *config.down_dims)
        pairs = list(zip(dims[:-1], dims[1:]))
        n_levels = len(pairs)

        self.down_modules = nn.ModuleList()
        for i, (cin, cout) in enumerate(pairs):
            last = i == n_levels - 1
            self.down_modules.append(
                nn.ModuleList(
                    [
                        ConditionalResidualBlock1D(cin, cout, cond_dim, k, g),
                        ConditionalResidualBlock1D(cout, cout, cond_dim, k, g),
                        nn.Identity() if last else nn.Conv1d(cout, cout, 3, stride=2, padding=1),
                    ]
                )
            )
        mid = dims[-1]
        self.mid_modules = nn.ModuleList(
            [
                ConditionalResidualBlock1D(mid, mid, cond_dim, k, g),
                ConditionalResidualBlock1D(mid, mid, cond_dim, k, g),
            ]
        )
        self.up_modules = nn.ModuleList()
        # Each up level consumes the skip of the matching down level and undoes one
        # downsampling; the finest level's skip is not concatenated (as in Diffusion Policy).
        for cin, cout in reversed(pairs[1:]):
            self.up_modules.append(
                nn.ModuleList(
                    [
                        ConditionalResidualBlock1D(cout * 2, cin, cond_dim, k, g),
                        ConditionalResidualBlock1D(cin, cin, cond_dim, k, g),
                        nn.ConvTranspose1d(cin, cin, 4, stride=2, padding=1),
                    ]
                )
            )
        start = config.down_dims[0]
        self.final_conv = nn.Sequential(
            Conv1dBlock(start, start, k, g),
            nn.Conv1d(start, input_dim, 1),
        )
        self._down_factor = 2 ** (n_levels - 1)

    def forward(
        self, sample: torch.Tensor, timestep: torch.Tensor | int, global_cond: torch.Tensor
    ) -> torch.Tensor:
        if sample.ndim != 3 or sample.shape[-1] != self.input_dim:
            raise ValueError(f"sample must be (B, T, {self.input_dim}), got {tuple(sample.shape)}")
        B, T, _ = sample.shape
        if T % self._down_factor:
            raise ValueError(f"horizon T={T} must be divisible by {self._down_factor}")
        if global_cond.shape != (B, self.global_cond_dim):
            raise ValueError(
                f"global_cond must be ({B}, {self.global_cond_dim}), got {tuple(global_cond.shape)}"
            )
        t = torch.as_tensor(timestep, device=sample.device)
        if t.ndim == 0:
            t = t.expand(B)
        elif t.shape != (B,):
            raise ValueError(f"timestep must be a scalar or ({B},), got {tuple(t.shape)}")
        cond = torch.cat([self.step_encoder(t), global_cond], dim=-1)

        x = sample.transpose(1, 2)  # (B, Da, T)
        skips = []
        for res0, res1, down in self.down_modules:
            x = res1(res0(x, cond), cond)
            skips.append(x)
            x = down(x)
        for res in self.mid_modules:
            x = res(x, cond)
        for res0, res1, up in self.up_modules:
            x = torch.cat([x, skips.pop()], dim=1)
            x = res1(res0(x, cond), cond)
            x = up(x)
        x = self.final_conv(x)
        return x.transpose(1, 2)
