"""Diffusion Policy with the paper's tactile + proprioceptive observation encoding.

:class:`DiffusionPolicy` bundles the observation encoder, the noise-prediction U-Net, the
normaliser and the noise schedules, and offers three levels of API:

- training: :meth:`DiffusionPolicy.compute_loss` on a normalised batch (Diffusion Policy's
  ``compute_loss``);
- chunk level: :meth:`DiffusionPolicy.predict_action` (torch, batched, Diffusion Policy's
  ``predict_action``) and :meth:`DiffusionPolicy.predict_chunk` (numpy in, numpy ``(8, 9)`` or
  ``(B, 8, 9)`` out);
- step level, the project's policy API (SB3 style): :meth:`DiffusionPolicy.predict` returns one
  pose9 action per call and keeps the rest of the executed part of the chunk (``H_e = 4`` of
  ``H_a = 8``) in a queue, predicting a new chunk when the queue is empty; :meth:`reset`
  clears it.

Composing with GrOMP
--------------------
GrOMP projects commanded tool poses onto the task manifold. Two ways fit this policy:

1. Step level: wrap the env, ``env = GrOMPWrapper(env, manifold, inhand=...)`` and call
   ``policy.predict(obs)`` as with any policy; the wrapper projects every action it receives.
2. Chunk level (projection of a whole predicted sequence at once, as in the paper): install a
   hook, ``policy.chunk_hook = lambda chunk, obs: wrapper.project_chunk(chunk)``; it is called
   on every newly predicted chunk (``(n, 8, 9)`` float32 and the batched raw observations of the
   ``n`` envs predicting) before the first ``H_e`` poses are queued. Equivalently, drive the
   loop yourself with ``predict_chunk`` and an external executor, or replace what is queued
   with :meth:`set_queue`. Step the *unwrapped* env then (or accept that the wrapper's per-step
   projection re-projects already projected poses, which only matters if ``T_to`` changed).
"""

from __future__ import annotations

import dataclasses
import json
import os
import warnings
from collections import deque
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from diffusers import DDIMScheduler, DDPMScheduler
from safetensors.torch import load_file, save_file
from torch import nn

from .config import PolicyConfig, policy_config_from_dict
from .encoder import ObservationEncoder
from .model import ConditionalUnet1D
from .normalizer import PolicyNormalizer

#: Version of the on-disk format written by :meth:`DiffusionPolicy.save`.
FORMAT_VERSION = 1
FORMAT_NAME = "gromp_diffusion_policy"
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
NORMALIZER_FILE = "normalizer.json"
#: Seed of the sampling noise when ``deterministic=True``.
DETERMINISTIC_SEED = 0
#: Norm clamp of the Gram-Schmidt orthonormalisation of returned rotations.
ORTHO_EPS = 1e-8
#: Traced U-Nets kept by one policy (one per batch size / device / dtype).
MAX_TRACES = 8

ChunkHook = Callable[[np.ndarray, dict[str, np.ndarray]], np.ndarray]


def orthonormalize_pose9(x: torch.Tensor) -> torch.Tensor:
    """Gram-Schmidt the rotation columns of ``(..., 9)`` pose9 tensors (translation kept)."""
    r1, r2 = x[..., 3:6], x[..., 6:9]
    b1 = r1 / r1.norm(dim=-1, keepdim=True).clamp_min(ORTHO_EPS)
    u2 = r2 - (b1 * r2).sum(dim=-1, keepdim=True) * b1
    b2 = u2 / u2.norm(dim=-1, keepdim=True).clamp_min(ORTHO_EPS)
    return torch.cat([x[..., :3], b1, b2], dim=-1)


class DiffusionPolicy(nn.Module):
    """Diffusion Policy conditioned on ``O = VF(shear) (+) proprio``, predicting pose9 chunks.

    Args:
        config: network and schedule configuration.
        normalizer: fitted :class:`~gromp_policies.diffusion.normalizer.PolicyNormalizer`.

    Attributes:
        chunk_hook: optional callable ``(chunk (n, H, 9), obs) -> chunk (n, H', 9)`` applied to
            every newly predicted chunk in :meth:`predict` before queueing (see module doc).
    """

    def __init__(self, config: PolicyConfig, normalizer: PolicyNormalizer) -> None:
        super().__init__()
        if not isinstance(config, PolicyConfig):
            raise TypeError(f"config must be a PolicyConfig, got {type(config).__name__}")
        if not isinstance(normalizer, PolicyNormalizer):
            raise TypeError(
                f"normalizer must be a PolicyNormalizer, got {type(normalizer).__name__}"
            )
        self._check_normalizer(config, normalizer)
        self.config = config
        self.normalizer = normalizer
        self.obs_encoder = ObservationEncoder(config.encoder, config.proprio_dim)
        self.model = ConditionalUnet1D(config.action_dim, config.obs_feature_dim, config.unet)
        nc = config.noise
        sched_kwargs = dict(
            num_train_timesteps=nc.num_train_timesteps,
            beta_schedule=nc.beta_schedule,
            clip_sample=nc.clip_sample,
            prediction_type=nc.prediction_type,
        )
        self.noise_scheduler = DDPMScheduler(**sched_kwargs)
        self.inference_scheduler = DDIMScheduler(**sched_kwargs, set_alpha_to_one=True)
        self.inference_scheduler.set_timesteps(nc.num_inference_steps)
        self.chunk_hook: ChunkHook | None = None
        self._queues: list[deque[np.ndarray]] = []
        self._generator: torch.Generator | None = None
        #: Sample with a ``torch.jit.trace`` of the U-Net (about 2x faster for the small CPU
        #: networks, whose cost is per-op overhead). Traces share the module's parameters, are
        #: cached per (batch size, device, dtype) and dropped on ``.to()``/``load_state_dict``.
        self.jit_inference = True
        self._traced: dict[tuple[int, str, torch.dtype], torch.jit.ScriptModule] = {}

    @staticmethod
    def _check_normalizer(config: PolicyConfig, normalizer: PolicyNormalizer) -> None:
        expected = {
            "shear": (config.encoder.shear_shape[0], -3),
            "proprio": (config.proprio_dim, -1),
            "action": (config.action_dim, -1),
        }
        for key, (channels, axis) in expected.items():
            n = getattr(normalizer, key)
            if n.num_channels != channels or n.channel_axis != axis:
                raise ValueError(
                    f"normaliser {key!r} has {n.num_channels} channels on axis {n.channel_axis}, "
                    f"the policy needs {channels} on axis {axis}"
                )

    # ------------------------------------------------------------------ training
    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    def compute_loss(
        self, batch: Mapping[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """Diffusion loss ``|| eps - eps_theta(a_k, O, k) ||^2`` (mean squared error).

        Args:
            batch: *normalised* ``"shear" (B, 4, 13, 18)``, ``"proprio" (B, 9)``,
                ``"action" (B, H, 9)``.
            generator: CPU generator for the noise and diffusion steps (reproducible training).
        """
        dev = self.device
        shear, proprio, action = (batch[k].to(dev) for k in ("shear", "proprio", "action"))
        if action.ndim != 3 or tuple(action.shape[1:]) != (
            self.config.horizon,
            self.config.action_dim,
        ):
            raise ValueError(
                f"batch['action'] must be (B, {self.config.horizon}, {self.config.action_dim}), "
                f"got {tuple(action.shape)}"
            )
        cond = self.obs_encoder(shear, proprio)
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
        self, obs: Mapping[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> dict[str, torch.Tensor]:
        """Sample action chunks for a batch of *raw* (unnormalised) observations.

        Args:
            obs: ``"shear" (B, 4, 13, 18)`` and ``"proprio" (B, 9)`` tensors.
            generator: CPU generator for the initial noise (and DDIM noise when ``eta > 0``).

        Returns:
            ``"action_pred"`` ``(B, H, 9)``: the whole predicted chunk, and ``"action"``
            ``(B, H_e, 9)``: its executed part; raw pose9 (rotations orthonormalised when
            ``config.orthonormalize_actions``).
        """
        dev = self.device
        shear = self.normalizer.shear.normalize(obs["shear"].to(dev, torch.float32))
        proprio = self.normalizer.proprio.normalize(obs["proprio"].to(dev, torch.float32))
        cond = self.obs_encoder(shear, proprio)
        B = cond.shape[0]
        shape = (B, self.config.horizon, self.config.action_dim)
        x = torch.randn(shape, generator=generator).to(dev)
        sched = self.inference_scheduler
        eta = self.config.noise.eta
        unet = self._inference_unet(x, cond)
        for t in sched.timesteps:
            eps = unet(x, t.to(dev).expand(B), cond)
            variance_noise = torch.randn(shape, generator=generator).to(dev) if eta > 0 else None
            x = sched.step(eps, int(t), x, eta=eta, variance_noise=variance_noise).prev_sample
        action = self.normalizer.action.unnormalize(x)
        if self.config.orthonormalize_actions:
            action = orthonormalize_pose9(action)
        return {"action_pred": action, "action": action[:, : self.config.n_action_steps]}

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

    def __getstate__(self) -> dict[str, Any]:  # pickle / deepcopy: traces are rebuilt lazily
        state = super().__getstate__() if hasattr(super(), "__getstate__") else self.__dict__
        return {**state, "_traced": {}}

    def _apply(self, fn, *args, **kwargs):  # .to(), .cuda(), .float(), ...
        self._traced = {}
        return super()._apply(fn, *args, **kwargs)

    def load_state_dict(self, *args, **kwargs):
        self._traced = {}
        return super().load_state_dict(*args, **kwargs)

    def seed(self, seed: int | None) -> None:
        """Seed the noise of non-deterministic predictions (``None``: torch's global RNG)."""
        self._generator = None if seed is None else torch.Generator().manual_seed(int(seed))

    def _parse_obs(self, obs: Mapping[str, Any]) -> tuple[dict[str, np.ndarray], bool]:
        if not isinstance(obs, Mapping):
            raise TypeError(
                f"obs must be a dict with 'shear' and 'proprio', got {type(obs).__name__}"
            )
        missing = [k for k in ("shear", "proprio") if k not in obs]
        if missing:
            raise ValueError(f"obs misses keys {missing}")
        shear = np.asarray(obs["shear"], dtype=np.float32)
        proprio = np.asarray(obs["proprio"], dtype=np.float32)
        s_shape = self.config.encoder.shear_shape
        batched = proprio.ndim == 2
        if batched:
            ok = shear.shape[1:] == s_shape and shear.shape[0] == proprio.shape[0]
        else:
            ok = shear.shape == s_shape
        if proprio.shape[-1:] != (self.config.proprio_dim,) or proprio.ndim > 2 or not ok:
            raise ValueError(
                f"obs must hold 'proprio' (9,) and 'shear' {s_shape}, or both with a leading batch "
                f"dim; got proprio {proprio.shape}, shear {shear.shape}"
            )
        if not (np.all(np.isfinite(shear)) and np.all(np.isfinite(proprio))):
            raise ValueError("obs contains NaN or inf")
        if not batched:
            shear, proprio = shear[None], proprio[None]
        return {"shear": shear, "proprio": proprio}, batched

    def _sample_np(self, obs: dict[str, np.ndarray], deterministic: bool) -> np.ndarray:
        gen = (
            torch.Generator().manual_seed(DETERMINISTIC_SEED) if deterministic else self._generator
        )
        out = self.predict_action({k: torch.from_numpy(v) for k, v in obs.items()}, gen)
        return out["action_pred"].cpu().numpy().astype(np.float32)

    def predict_chunk(self, obs: Mapping[str, Any], deterministic: bool = False) -> np.ndarray:
        """Predict a whole chunk of ``H`` pose9 targets.

        Args:
            obs: env observation dict (``"shear" (4, 13, 18)``, ``"proprio" (9,)``; extra keys
                ignored), or the same with a leading batch dim (vector envs).
            deterministic: fix the sampling noise seed (same observation -> same chunk).

        Returns:
            float32 ``(H, 9)``, or ``(B, H, 9)`` for batched observations.
        """
        parsed, batched = self._parse_obs(obs)
        chunk = self._sample_np(parsed, deterministic)
        return chunk if batched else chunk[0]

    # ------------------------------------------------------------------ policy API
    def reset(self) -> None:
        """Forget queued actions (call at every episode start)."""
        self._queues = []

    def set_queue(self, actions: np.ndarray, env_index: int = 0) -> None:
        """Replace the queued actions of env ``env_index`` with ``actions (n, 9)`` (e.g. a
        projected chunk); :meth:`predict` returns them first, then predicts anew."""
        actions = np.asarray(actions, dtype=np.float32)
        if actions.ndim != 2 or actions.shape[1] != self.config.action_dim:
            raise ValueError(f"actions must be (n, {self.config.action_dim}), got {actions.shape}")
        while len(self._queues) <= env_index:
            self._queues.append(deque())
        self._queues[env_index] = deque(actions)

    def queued_actions(self, env_index: int = 0) -> np.ndarray:
        """The actions still queued for env ``env_index``, ``(n, 9)``."""
        if env_index >= len(self._queues) or not self._queues[env_index]:
            return np.zeros((0, self.config.action_dim), dtype=np.float32)
        return np.stack(self._queues[env_index])

    def predict(
        self,
        obs: Mapping[str, Any],
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, None]:
        """Next pose9 action (SB3-style policy API).

        A chunk of ``H`` poses is predicted when the queue is empty; its first ``H_e`` poses
        (after ``chunk_hook``, if set) are queued and returned one per call.

        Args:
            obs: env observation, or a batch of them (leading dim ``B``, one queue per env).
            state: unused (the queue is internal); accepted for API compatibility.
            episode_start: ``(B,)`` bools; a true entry clears that env's queue first.
            deterministic: fix the sampling noise seed of new chunks.

        Returns:
            ``(action, None)`` with ``action`` float32 ``(9,)`` or ``(B, 9)``.
        """
        parsed, batched = self._parse_obs(obs)
        B = parsed["proprio"].shape[0]
        if len(self._queues) != B:
            self._queues = [deque() for _ in range(B)]
        if episode_start is not None:
            starts = np.asarray(episode_start, dtype=bool).reshape(-1)
            if starts.shape[0] != B:
                raise ValueError(f"episode_start must have {B} entries, got {starts.shape[0]}")
            for i in np.flatnonzero(starts):
                self._queues[i].clear()
        need = [i for i in range(B) if not self._queues[i]]
        if need:
            sub = {k: v[need] for k, v in parsed.items()}
            chunk = self._sample_np(sub, deterministic)
            if self.chunk_hook is not None:
                chunk = np.asarray(self.chunk_hook(chunk, sub), dtype=np.float32)
                if chunk.ndim != 3 or chunk.shape[0] != len(need) or chunk.shape[2] != 9:
                    raise ValueError(
                        f"chunk_hook must return ({len(need)}, n, 9), got {chunk.shape}"
                    )
            for row, i in enumerate(need):
                self._queues[i].extend(chunk[row, : self.config.n_action_steps])
        action = np.stack([q.popleft() for q in self._queues]).astype(np.float32)
        return (action if batched else action[0]), None

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike) -> None:
        """Write the policy to directory ``path``: ``config.json`` (format name + version +
        policy config), ``model.safetensors`` (weights), ``normalizer.json``."""
        path = os.fspath(path)
        os.makedirs(path, exist_ok=True)
        meta = {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "policy_config": self.config_dict(),
        }
        with open(os.path.join(path, CONFIG_FILE), "w") as f:
            json.dump(meta, f, indent=1)
        state = {k: v.detach().cpu().contiguous() for k, v in self.state_dict().items()}
        save_file(state, os.path.join(path, WEIGHTS_FILE))
        self.normalizer.save(os.path.join(path, NORMALIZER_FILE))

    def config_dict(self) -> dict[str, Any]:
        """The policy config as a JSON-serialisable dict."""
        return dataclasses.asdict(self.config)

    @classmethod
    def load(cls, path: str | os.PathLike, device: str | torch.device = "cpu") -> DiffusionPolicy:
        """Load a policy written by :meth:`save`.

        Raises:
            FileNotFoundError: when a file is missing.
            ValueError: on another format or format version, or weights whose names/shapes do
                not match the stored config.
        """
        path = os.fspath(path)
        for name in (CONFIG_FILE, WEIGHTS_FILE, NORMALIZER_FILE):
            if not os.path.isfile(os.path.join(path, name)):
                raise FileNotFoundError(f"{path!r} is not a saved DiffusionPolicy: no {name}")
        with open(os.path.join(path, CONFIG_FILE)) as f:
            meta = json.load(f)
        if meta.get("format") != FORMAT_NAME:
            raise ValueError(f"{path!r} holds format {meta.get('format')!r}, not {FORMAT_NAME!r}")
        if meta.get("format_version") != FORMAT_VERSION:
            raise ValueError(
                f"{path!r} has format version {meta.get('format_version')!r}; this code reads "
                f"version {FORMAT_VERSION}"
            )
        config = policy_config_from_dict(meta["policy_config"])
        normalizer = PolicyNormalizer.load(os.path.join(path, NORMALIZER_FILE))
        policy = cls(config, normalizer)
        policy.load_weights(load_file(os.path.join(path, WEIGHTS_FILE)))
        return policy.to(device)

    def load_weights(self, state: Mapping[str, torch.Tensor]) -> None:
        """``load_state_dict`` that reports missing/unexpected/mis-shaped tensors as ValueError."""
        own = self.state_dict()
        missing = sorted(set(own) - set(state))
        unexpected = sorted(set(state) - set(own))
        shapes = [
            f"{k}: saved {tuple(state[k].shape)} vs model {tuple(own[k].shape)}"
            for k in own
            if k in state and tuple(state[k].shape) != tuple(own[k].shape)
        ]
        if missing or unexpected or shapes:
            raise ValueError(
                "weights do not match the policy config: "
                f"missing {missing[:5]}, unexpected {unexpected[:5]}, shape mismatches {shapes[:5]}"
            )
        self.load_state_dict(state)
