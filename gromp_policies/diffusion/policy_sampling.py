"""The denoising side of a Diffusion Policy: training loss, DDIM sampling, chunk prediction.

Part of :mod:`gromp_policies.diffusion.policy`, which re-exports every public name here.

:class:`SamplingMixin` is the part of
:class:`~gromp_policies.diffusion.policy.DiffusionPolicy` that runs the observation encoder and
the noise-prediction U-Net with the noise schedules: the diffusion loss of a normalised
training batch, DDIM sampling of chunks from normalised or raw observations (with the change
to and from the object frame), the cached ``torch.jit`` trace of the U-Net used while sampling,
the choice of the initial noise (fixed, fresh or correlated per env) and the stateless
:meth:`~SamplingMixin.predict_chunk`. It reads the policy's ``config``, ``normalizer``,
``obs_encoder``, ``model``, schedulers and sampling state. :func:`orthonormalize_pose9` fixes
the rotation columns of sampled poses.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from .inhand_input import object_to_tool, tool_to_object

__all__ = [
    "DETERMINISTIC_SEED",
    "MAX_TRACES",
    "ORTHO_EPS",
    "SamplingMixin",
    "orthonormalize_pose9",
]

#: Seed of the sampling noise when ``deterministic=True``.
DETERMINISTIC_SEED = 0
#: Norm clamp of the Gram-Schmidt orthonormalisation of returned rotations.
ORTHO_EPS = 1e-8
#: Traced U-Nets kept by one policy (one per batch size / device / dtype).
MAX_TRACES = 8


def orthonormalize_pose9(x: torch.Tensor) -> torch.Tensor:
    """Gram-Schmidt the rotation columns of ``(..., 9)`` pose9 tensors (translation kept)."""
    r1, r2 = x[..., 3:6], x[..., 6:9]
    b1 = r1 / r1.norm(dim=-1, keepdim=True).clamp_min(ORTHO_EPS)
    u2 = r2 - (b1 * r2).sum(dim=-1, keepdim=True) * b1
    b2 = u2 / u2.norm(dim=-1, keepdim=True).clamp_min(ORTHO_EPS)
    return torch.cat([x[..., :3], b1, b2], dim=-1)


class SamplingMixin:
    """Loss, sampling and chunk prediction of
    :class:`~gromp_policies.diffusion.policy.DiffusionPolicy` (a mixin of it)."""

    # ------------------------------------------------------------------ training
    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    def _encode(self, batch: Mapping[str, torch.Tensor]) -> torch.Tensor:
        dev = self.device
        inhand = batch.get("inhand") if self.config.inhand_dim else None
        return self.obs_encoder(
            batch["shear"].to(dev),
            batch["proprio"].to(dev),
            None if inhand is None else inhand.to(dev),
        )

    def compute_loss(
        self, batch: Mapping[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """Diffusion loss ``|| eps - eps_theta(a_k, O, k) ||^2`` (mean squared error).

        Args:
            batch: *normalised* ``"shear" (B, T_o, 4, 13, 18)``, ``"proprio" (B, T_o, 9)``,
                ``"inhand" (B, T_o, 3)`` (with an in-hand input) and ``"action" (B, H, 9)``
                (the time axis may be omitted when ``T_o = 1``).
            generator: CPU generator for the noise and diffusion steps (reproducible training).
        """
        dev = self.device
        action = batch["action"].to(dev)
        if action.ndim != 3 or tuple(action.shape[1:]) != (
            self.config.horizon,
            self.config.action_dim,
        ):
            raise ValueError(
                f"batch['action'] must be (B, {self.config.horizon}, {self.config.action_dim}), "
                f"got {tuple(action.shape)}"
            )
        cond = self._encode(batch)
        B = action.shape[0]
        noise = torch.randn(action.shape, generator=generator).to(dev)
        k = torch.randint(0, self.config.noise.num_train_timesteps, (B,), generator=generator).to(
            dev
        )
        noisy = self.noise_scheduler.add_noise(action, noise, k)
        pred = self.model(noisy, k, cond)
        target = noise if self.config.noise.prediction_type == "epsilon" else action
        return F.mse_loss(pred, target)

    # ------------------------------------------------------------------ sampling
    @torch.inference_mode()
    def predict_action(
        self,
        obs: Mapping[str, torch.Tensor],
        generator: torch.Generator | None = None,
        noise: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """Sample action chunks for a batch of *raw* (unnormalised) observation windows.

        Args:
            obs: ``"shear" (B, T_o, 4, 13, 18)``, ``"proprio" (B, T_o, 9)`` and, with an in-hand
                input, ``"inhand" (B, T_o, 3)`` tensors (``T_o = 1``: the time axis may be
                omitted).
            generator: CPU generator for the initial noise (and DDIM noise when ``eta > 0``).
            noise: the initial noise ``(B, H, 9)`` instead of a draw from ``generator``.

        Returns:
            ``"action_pred"`` ``(B, H, 9)``: the whole predicted chunk, and ``"action"``
            ``(B, H_e, 9)``: its executed part; raw pose9 (rotations orthonormalised when
            ``config.orthonormalize_actions``).
        """
        dev = self.device
        norm = self.normalizer
        proprio = obs["proprio"]
        if self.config.inhand_dim:
            if "inhand" not in obs:
                raise ValueError(
                    f"inhand_input={self.config.inhand_input!r}: obs needs an 'inhand' entry"
                )
            inhand = obs["inhand"].to(torch.float32)
            if self.config.action_frame == "object":
                proprio = self._tensor_frame(tool_to_object, proprio, inhand)
        batch = {
            "shear": norm.shear.normalize(obs["shear"].to(dev, torch.float32)),
            "proprio": norm.proprio.normalize(proprio.to(dev, torch.float32)),
        }
        if self.config.inhand_dim:
            batch["inhand"] = norm.inhand.normalize(inhand.to(dev))
        action = self.sample_normalized(batch, generator, noise)
        if self.config.action_frame == "object":  # back to tool commands, decision-step grasp
            latest = inhand if inhand.ndim == 2 else inhand[:, -1]
            action = self._tensor_frame(object_to_tool, action, latest[:, None]).to(dev)
        return {"action_pred": action, "action": action[:, : self.config.n_action_steps]}

    @staticmethod
    def _tensor_frame(fn: Callable, pose9: torch.Tensor, inhand: torch.Tensor) -> torch.Tensor:
        """``fn(pose9, inhand)`` (:func:`~.inhand_input.tool_to_object` or its inverse) on
        tensors, in float64 numpy, returned as float32 on the CPU."""
        out = fn(pose9.detach().cpu().double().numpy(), inhand.detach().cpu().double().numpy())
        return torch.from_numpy(out.astype(np.float32))

    @torch.inference_mode()
    def sample_normalized(
        self,
        batch: Mapping[str, torch.Tensor],
        generator: torch.Generator | None = None,
        noise: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """DDIM-sample chunks for *normalised* observations (a training batch without
        ``"action"``), returned as raw pose9 ``(B, H, 9)`` (rotations orthonormalised when
        ``config.orthonormalize_actions``). ``noise`` ``(B, H, 9)``: the initial noise (drawn
        from ``generator`` when ``None``). ``generator`` may be a sequence of ``B`` generators,
        one per row: row ``j`` then draws all its noise from its own, as it would alone."""
        dev = self.device
        cond = self._encode(batch)
        B = cond.shape[0]
        shape = (B, self.config.horizon, self.config.action_dim)
        if noise is None:
            x = _randn(shape, generator).to(dev)
        else:
            if tuple(noise.shape) != shape:
                raise ValueError(f"noise must have shape {shape}, got {tuple(noise.shape)}")
            x = noise.to(dev, torch.float32)
        sched = self.inference_scheduler
        eta = self.config.noise.eta
        unet = self._inference_unet(x, cond)
        for t in sched.timesteps:
            eps = unet(x, t.to(dev).expand(B), cond)
            variance_noise = _randn(shape, generator).to(dev) if eta > 0 else None
            x = sched.step(eps, int(t), x, eta=eta, variance_noise=variance_noise).prev_sample
        action = self.normalizer.action.unnormalize(x)
        if self.config.orthonormalize_actions:
            action = orthonormalize_pose9(action)
        return action

    def _inference_unet(self, x: torch.Tensor, cond: torch.Tensor) -> Callable[..., torch.Tensor]:
        """The U-Net to sample with: eager, or a cached trace when ``jit_inference``."""
        if not self.jit_inference or self.training:
            return self.model
        key = (x.shape[0], str(x.device), x.dtype)
        traced = self._traced.get(key)
        if traced is None:
            if len(self._traced) >= MAX_TRACES:
                self._traced.clear()
            t = torch.zeros(x.shape[0], dtype=torch.long, device=x.device)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the shape checks are constant for one key
                traced = torch.jit.trace(self.model, (x, t, cond), check_trace=False)
            self._traced[key] = traced
        return traced

    def seed(self, seed: int | None) -> None:
        """Seed the noise of non-deterministic predictions (``None``: torch's global RNG)."""
        self._generator = None if seed is None else torch.Generator().manual_seed(int(seed))

    def _sample_np(
        self,
        obs: dict[str, np.ndarray],
        deterministic: bool | None,
        env_ids: Sequence[int] | None = None,
    ) -> np.ndarray:
        """Sample chunks for raw observation windows ``(n, T_o, ...)`` (numpy in and out).

        ``deterministic=None`` follows ``config.noise.sample_noise``; with ``"correlated"``
        the initial noise of env ``env_ids[j]`` continues that env's autoregressive noise
        (without ``env_ids``, e.g. :meth:`predict_chunk`, it is fresh)."""
        mode = self.config.noise.sample_noise
        if deterministic is not None:
            mode = "fixed" if deterministic else "fresh"
        # fixed noise: one generator per row, each seeded alike, so a row's chunk does not
        # depend on the batch it is sampled in (same observation -> same chunk)
        rows = len(next(iter(obs.values())))
        gen = (
            [torch.Generator().manual_seed(DETERMINISTIC_SEED) for _ in range(rows)]
            if mode == "fixed"
            else self._generator
        )
        noise = None
        if mode == "correlated" and env_ids is not None:
            n = len(env_ids)
            shape = (n, self.config.horizon, self.config.action_dim)
            fresh = torch.randn(shape, generator=gen)
            rho = float(self.config.noise.noise_correlation)
            rows = []
            for j, i in enumerate(env_ids):
                prev = self._noise[i]
                x = fresh[j] if prev is None else rho * prev + (1.0 - rho**2) ** 0.5 * fresh[j]
                self._noise[i] = x
                rows.append(x)
            noise = torch.stack(rows)
        out = self.predict_action({k: torch.from_numpy(v) for k, v in obs.items()}, gen, noise)
        return out["action_pred"].cpu().numpy().astype(np.float32)

    def predict_chunk(
        self,
        obs: Mapping[str, Any],
        deterministic: bool | None = None,
        info: Mapping[str, Any] | None = None,
    ) -> np.ndarray:
        """Predict a whole chunk of ``H`` pose9 targets from one observation (stateless).

        With ``n_obs_steps > 1`` the observation stands in for the earlier steps too (as at an
        episode start); :meth:`predict` keeps the real history. With ``inhand_input="ihp"``
        the estimator is called on ``obs`` (a temporal filter in it advances by one frame).

        Args:
            obs: env observation dict (``"shear" (4, 13, 18)``, ``"proprio" (9,)``; extra keys
                ignored unless the in-hand estimator reads them), or the same with a leading
                batch dim (vector envs).
            deterministic: ``True`` fixes the sampling noise (same observation -> same chunk,
                in any batch), ``False`` draws fresh noise; ``None``: ``config.noise.sample_noise``.
            info: the env's info (``inhand_input="oracle"`` reads ``info["T_to"]``).

        Returns:
            float32 ``(H, 9)``, or ``(B, H, 9)`` for batched observations.
        """
        feats, batched = self._step_features(obs, info)
        To = self.config.n_obs_steps
        window = {k: np.repeat(v[:, None], To, axis=1) for k, v in feats.items()}
        chunk = self._sample_np(window, deterministic)
        return chunk if batched else chunk[0]


def _randn(
    shape: tuple[int, ...], generator: torch.Generator | Sequence[torch.Generator] | None
) -> torch.Tensor:
    """Standard normal noise of ``shape`` from ``generator``, or row ``j`` of it from
    ``generator[j]`` when it is a sequence of one generator per row."""
    if isinstance(generator, Sequence):
        if len(generator) != shape[0]:
            raise ValueError(f"{len(generator)} generators for a batch of {shape[0]}")
        return torch.stack([torch.randn(shape[1:], generator=g) for g in generator])
    return torch.randn(shape, generator=generator)
