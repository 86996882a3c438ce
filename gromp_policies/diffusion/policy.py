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
  clears it. Call it at *every* env step: it also records the observation history
  (``n_obs_steps > 1``) and feeds the in-hand pose estimator every frame.

Observation options (:class:`~gromp_policies.diffusion.config.PolicyConfig`)
---------------------------------------------------------------------------
- ``n_obs_steps``: the features of the last ``T_o`` steps condition the chunk.
- ``inhand_input="ihp"``: the tactile in-hand pose estimator's ``(y, z, theta)`` is a third
  observation part. The policy needs the estimator object (``DiffusionPolicy.load(dir,
  inhand=estimator)`` or :meth:`set_inhand`), any callable ``(obs, info) -> T_to`` such as
  :class:`gromp_policies.inhand.InHandPoseEstimator`; it is called once per :meth:`predict`
  call on the live observation (the env must be made with ``obs_tactile_rgb=True``), and
  ``estimator.reset()`` (when it has one) at every episode start. One estimator may be shared
  with a ``GrOMPWrapper`` in the same loop: the estimator's per-frame cache makes the second
  call of a step free and keeps its filter advancing once per frame.
- ``inhand_input="oracle"``: the simulator's ground truth ``info["T_to"]``; pass the env's
  ``info`` to :meth:`predict` (``policy.predict(obs, info=info)``). An upper bound for
  reports, never a deployable policy.
- ``action_frame="object"`` (with an in-hand input): the network sees and predicts the held
  object's pose ``T_st · T_to(y, z, theta)``; :meth:`predict_action` maps the measured tool
  pose into that frame with the in-hand input of each observed step and the sampled object
  chunk back to tool commands with the in-hand input of the decision step, so everything
  this class returns is a tool pose, whatever the frame inside.

Identity
--------
A policy trained by :func:`~gromp_policies.diffusion.train.train_policy` with an ``identity``
(task, env id, dataset id, tactile mode; the observation keys it reads are derived from its
config) saves it, and :meth:`DiffusionPolicy.check_env` refuses an env that does not match
(another task or env version, another tactile mode, missing observation keys) with a message
naming both sides. Rollout code calls it once per env.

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

Size: one class, the policy (an ``nn.Module`` with its SB3-style ``predict``), and its identity
record.
"""

from __future__ import annotations

import dataclasses
import json
import os
import warnings
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from diffusers import DDIMScheduler, DDPMScheduler
from safetensors.torch import load_file, save_file
from torch import nn

from ..lie import matrix_to_inhand_se2
from .config import PolicyConfig, policy_config_from_dict
from .encoder import ObservationEncoder
from .inhand_input import object_to_tool, tool_to_object
from .model import ConditionalUnet1D
from .normalizer import PolicyNormalizer

#: Version of the on-disk format written by :meth:`DiffusionPolicy.save` (2: observation
#: options and identity; version 1 files load with the paper's defaults and no identity).
FORMAT_VERSION = 2
READABLE_FORMAT_VERSIONS = (1, 2)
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
#: Observation keys every policy reads.
BASE_OBS_KEYS = ("proprio", "shear")
#: What an estimator without ``required_obs_keys`` reads (the project's IHP: the gel images).
DEFAULT_IHP_OBS_KEYS = ("tactile_rgb",)

ChunkHook = Callable[[np.ndarray, dict[str, np.ndarray]], np.ndarray]
#: In-hand pose estimator: ``(obs, info) -> T_to (4, 4)``.
InHandEstimator = Callable[[Mapping[str, Any], Mapping[str, Any]], Any]


@dataclasses.dataclass(frozen=True)
class PolicyIdentity:
    """What a policy was trained on, saved with it and checked against envs.

    Attributes:
        task: short task name (``peg``, ``nut``, ``usb``, ``battery``) or ``None``.
        env_id: Gymnasium id of the env the demonstrations came from (with version).
        dataset_id: id (or path) of the demonstration dataset.
        tactile: tactile mode of the demonstrations (``"flow"`` / ``"direct"``).
        num_demos: demonstrations used for training.
        extra: any further JSON-serialisable facts (e.g. the dataset's collection seed).
    """

    task: str | None = None
    env_id: str | None = None
    dataset_id: str | None = None
    tactile: str | None = None
    num_demos: int | None = None
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None) -> PolicyIdentity:
        d = dict(d or {})
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown PolicyIdentity field(s): {unknown}")
        return cls(**d)


def _env_id(env: Any) -> str | None:
    for e in (env, getattr(env, "unwrapped", None)):
        spec = getattr(e, "spec", None)
        if spec is not None and getattr(spec, "id", None):
            return str(spec.id)
    return None


def orthonormalize_pose9(x: torch.Tensor) -> torch.Tensor:
    """Gram-Schmidt the rotation columns of ``(..., 9)`` pose9 tensors (translation kept)."""
    r1, r2 = x[..., 3:6], x[..., 6:9]
    b1 = r1 / r1.norm(dim=-1, keepdim=True).clamp_min(ORTHO_EPS)
    u2 = r2 - (b1 * r2).sum(dim=-1, keepdim=True) * b1
    b2 = u2 / u2.norm(dim=-1, keepdim=True).clamp_min(ORTHO_EPS)
    return torch.cat([x[..., :3], b1, b2], dim=-1)


class DiffusionPolicy(nn.Module):
    """Diffusion Policy conditioned on ``O = [VF(shear), proprio(, inhand)]`` over ``T_o``
    steps, predicting pose9 chunks.

    Args:
        config: network, observation and schedule configuration.
        normalizer: fitted :class:`~gromp_policies.diffusion.normalizer.PolicyNormalizer`
            (with an ``inhand`` part when ``config.inhand_input != "none"``).
        inhand: the in-hand pose estimator for ``inhand_input="ihp"`` (see :meth:`set_inhand`).
        identity: what the policy was trained on (see :meth:`check_env`).

    Attributes:
        chunk_hook: optional callable ``(chunk (n, H, 9), obs) -> chunk (n, H', 9)`` applied to
            every newly predicted chunk in :meth:`predict` before queueing (see module doc).
        identity: :class:`PolicyIdentity` (empty when unknown).
        train_history: validation records of the training run (set by ``train_policy``).
    """

    def __init__(
        self,
        config: PolicyConfig,
        normalizer: PolicyNormalizer,
        *,
        inhand: InHandEstimator | None = None,
        identity: PolicyIdentity | Mapping[str, Any] | None = None,
    ) -> None:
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
        self.obs_encoder = ObservationEncoder(
            config.encoder, config.proprio_dim, config.n_obs_steps, config.inhand_dim
        )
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
        self.identity = (
            identity if isinstance(identity, PolicyIdentity) else PolicyIdentity.from_dict(identity)
        )
        self.train_history: list[dict[str, float]] = []
        #: Training step of the deployed EMA weights (set by ``train_policy``).
        self.selected_step: int | None = None
        self._inhand: InHandEstimator | None = None
        if inhand is not None:
            self.set_inhand(inhand)
        self._queues: list[deque[np.ndarray]] = []
        self._history: list[deque[dict[str, np.ndarray]]] = []
        #: Per env: the previous chunk's poses for the steps after its executed part.
        self._tails: list[np.ndarray | None] = []
        #: Per env: the initial noise of the previous chunk ("correlated" sampling).
        self._noise: list[torch.Tensor | None] = []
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
        if config.inhand_dim:
            expected["inhand"] = (config.inhand_dim, -1)
            if normalizer.inhand is None:
                raise ValueError(
                    f"inhand_input={config.inhand_input!r} needs a normaliser with an 'inhand' "
                    "part (PolicyNormalizer.fit(episodes, inhand=True))"
                )
        for key, (channels, axis) in expected.items():
            n = getattr(normalizer, key)
            if n.num_channels != channels or n.channel_axis != axis:
                raise ValueError(
                    f"normaliser {key!r} has {n.num_channels} channels on axis {n.channel_axis}, "
                    f"the policy needs {channels} on axis {axis}"
                )

    # ------------------------------------------------------------------ in-hand input
    @property
    def inhand(self) -> InHandEstimator | None:
        """The in-hand pose estimator of an ``inhand_input="ihp"`` policy (``None`` if unset)."""
        return self._inhand

    def set_inhand(self, estimator: InHandEstimator | None) -> None:
        """Give an ``inhand_input="ihp"`` policy its estimator, a callable
        ``(obs, info) -> T_to (4, 4)`` (e.g. :class:`gromp_policies.inhand.InHandPoseEstimator`;
        ``None`` removes it).

        Raises:
            ValueError: when the policy takes no estimated in-hand input.
            TypeError: when ``estimator`` is not callable.
        """
        if estimator is not None:
            if self.config.inhand_input != "ihp":
                raise ValueError(
                    f"this policy has inhand_input={self.config.inhand_input!r}; only an "
                    "inhand_input='ihp' policy takes an estimator"
                )
            if not callable(estimator):
                raise TypeError(
                    f"estimator must be a callable (obs, info) -> T_to, got "
                    f"{type(estimator).__name__}"
                )
        self._inhand = estimator

    @property
    def required_obs_keys(self) -> tuple[str, ...]:
        """Observation keys the policy reads (with an ``"ihp"`` input: the estimator's too)."""
        keys = list(BASE_OBS_KEYS)
        if self.config.inhand_input == "ihp":
            est_keys = getattr(self._inhand, "required_obs_keys", None)
            keys += list(est_keys if est_keys is not None else DEFAULT_IHP_OBS_KEYS)
        return tuple(dict.fromkeys(keys))

    def check_env(self, env: Any) -> None:
        """Refuse an env this policy was not trained for.

        Checks, where both sides are known: the env id (task and version) against
        ``identity.env_id``, the env's tactile mode against ``identity.tactile``, and that the
        env's observation space has every key in :attr:`required_obs_keys`.

        Raises:
            ValueError: naming what the policy expects and what the env offers.
        """
        want = self.identity.env_id
        got = _env_id(env)
        if want is not None and got is not None and want != got:
            raise ValueError(
                f"this policy was trained on {want!r} (dataset {self.identity.dataset_id!r}) "
                f"and refuses the env {got!r}"
            )
        tactile = getattr(getattr(env, "unwrapped", env), "tactile_mode", None)
        if self.identity.tactile is not None and tactile is not None:
            if tactile != self.identity.tactile:
                raise ValueError(
                    f"this policy was trained on tactile={self.identity.tactile!r} shear fields "
                    f"and refuses an env with tactile={tactile!r}"
                )
        space = getattr(env, "observation_space", None)
        keys = getattr(space, "spaces", None)
        if keys is not None:
            missing = [k for k in self.required_obs_keys if k not in keys]
            if missing:
                hint = (
                    " (make the env with obs_tactile_rgb=True)" if "tactile_rgb" in missing else ""
                )
                raise ValueError(
                    f"this policy reads observation keys {list(self.required_obs_keys)}; the env "
                    f"{got!r} lacks {missing}{hint}"
                )
        if self.config.inhand_input == "ihp" and self._inhand is None:
            raise ValueError(
                "this policy takes the estimated in-hand pose: give it the estimator with "
                "policy.set_inhand(estimator) or DiffusionPolicy.load(path, inhand=estimator)"
            )

    def _reset_inhand(self) -> None:
        reset = getattr(self._inhand, "reset", None)
        if callable(reset):
            reset()

    def _inhand_features(
        self, obs: Mapping[str, Any], info: Mapping[str, Any] | None, batch: int, batched: bool
    ) -> np.ndarray:
        """``(batch, 3)`` raw in-hand input ``(y, z, theta)`` of the current step."""
        mode = self.config.inhand_input
        if mode == "oracle":
            if info is None or "T_to" not in info:
                raise ValueError(
                    "inhand_input='oracle' reads the ground truth info['T_to']: call "
                    "policy.predict(obs, info=info) with the env's info"
                )
            T_to = np.asarray(info["T_to"], dtype=np.float64)
            se2 = matrix_to_inhand_se2(T_to.reshape(-1, 4, 4))
        else:
            est = self._inhand
            if est is None:
                raise ValueError(
                    "inhand_input='ihp' needs the in-hand pose estimator: policy.set_inhand(est) "
                    "or DiffusionPolicy.load(path, inhand=est)"
                )
            if batch > 1 and callable(getattr(est, "reset", None)):
                raise ValueError(
                    "one stateful in-hand estimator (it has reset()) cannot serve a batch of "
                    f"{batch} envs; run one policy per env"
                )
            rows = []
            for i in range(batch):
                o = {k: np.asarray(v)[i] for k, v in obs.items()} if batched else obs
                inf = {} if info is None else info
                if batched and info is not None:
                    inf = {k: _index_info(v, i, batch) for k, v in info.items()}
                rows.append(matrix_to_inhand_se2(np.asarray(est(o, inf), dtype=np.float64)))
            se2 = np.stack(rows)
        if se2.shape != (batch, 3) or not np.all(np.isfinite(se2)):
            raise ValueError(f"in-hand input must be {batch} finite (y, z, theta), got {se2}")
        return se2.astype(np.float32)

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
        from ``generator`` when ``None``)."""
        dev = self.device
        cond = self._encode(batch)
        B = cond.shape[0]
        shape = (B, self.config.horizon, self.config.action_dim)
        if noise is None:
            x = torch.randn(shape, generator=generator).to(dev)
        else:
            if tuple(noise.shape) != shape:
                raise ValueError(f"noise must have shape {shape}, got {tuple(noise.shape)}")
            x = noise.to(dev, torch.float32)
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
        missing = [k for k in BASE_OBS_KEYS if k not in obs]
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

    def _step_features(
        self, obs: Mapping[str, Any], info: Mapping[str, Any] | None
    ) -> tuple[dict[str, np.ndarray], bool]:
        """Raw per-step features ``shear (B, ...)``, ``proprio (B, 9)`` (, ``inhand (B, 3)``)."""
        parsed, batched = self._parse_obs(obs)
        if self.config.inhand_dim:
            B = parsed["proprio"].shape[0]
            parsed["inhand"] = self._inhand_features(obs, info, B, batched)
        return parsed, batched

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
        gen = (
            torch.Generator().manual_seed(DETERMINISTIC_SEED)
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
            deterministic: ``True`` fixes the sampling noise (same observation -> same chunk),
                ``False`` draws fresh noise; ``None``: ``config.noise.sample_noise``.
            info: the env's info (``inhand_input="oracle"`` reads ``info["T_to"]``).

        Returns:
            float32 ``(H, 9)``, or ``(B, H, 9)`` for batched observations.
        """
        feats, batched = self._step_features(obs, info)
        To = self.config.n_obs_steps
        window = {k: np.repeat(v[:, None], To, axis=1) for k, v in feats.items()}
        chunk = self._sample_np(window, deterministic)
        return chunk if batched else chunk[0]

    # ------------------------------------------------------------------ policy API
    def reset(self) -> None:
        """Forget queued actions and the observation history and reset the in-hand estimator
        (call at every episode start)."""
        self._queues = []
        self._history = []
        self._tails = []
        self._noise = []
        self._reset_inhand()

    def set_queue(self, actions: np.ndarray, env_index: int = 0) -> None:
        """Replace the queued actions of env ``env_index`` with ``actions (n, 9)`` (e.g. a
        projected chunk); :meth:`predict` returns them first, then predicts anew."""
        actions = np.asarray(actions, dtype=np.float32)
        if actions.ndim != 2 or actions.shape[1] != self.config.action_dim:
            raise ValueError(f"actions must be (n, {self.config.action_dim}), got {actions.shape}")
        while len(self._queues) <= env_index:
            self._queues.append(deque())
        while len(self._tails) <= env_index:
            self._tails.append(None)
        self._queues[env_index] = deque(actions)
        self._tails[env_index] = None  # nothing to blend the next chunk with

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
        deterministic: bool | None = None,
        info: Mapping[str, Any] | None = None,
    ) -> tuple[np.ndarray, None]:
        """Next pose9 action (SB3-style policy API); call it at every env step.

        Every call records the observation in the per-env history (and runs the in-hand
        estimator on it). A chunk of ``H`` poses is predicted from the last ``T_o`` recorded
        observations when the queue is empty; its first ``H_e`` poses (after ``chunk_hook``, if
        set) are queued and returned one per call.

        Args:
            obs: env observation, or a batch of them (leading dim ``B``, one queue per env).
            state: unused (the queue is internal); accepted for API compatibility.
            episode_start: ``(B,)`` bools; a true entry clears that env's queue and history
                first (and resets the in-hand estimator).
            deterministic: ``True`` fixes the sampling noise of new chunks, ``False`` draws
                fresh noise; ``None`` (default): ``config.noise.sample_noise`` ("fresh" in the
                quick and paper presets; a fixed noise makes the policy deterministic, and it
                then stalls wherever the demonstrations dwell).
            info: the env's info of this observation (needed by ``inhand_input="oracle"``).

        Returns:
            ``(action, None)`` with ``action`` float32 ``(9,)`` or ``(B, 9)``.
        """
        parsed, batched = self._parse_obs(obs)
        B = parsed["proprio"].shape[0]
        if len(self._queues) != B or len(self._history) != B:
            self._queues = [deque() for _ in range(B)]
            self._history = [deque(maxlen=self.config.n_obs_steps) for _ in range(B)]
        if len(self._tails) != B:
            self._tails = [None] * B
        if len(self._noise) != B:
            self._noise = [None] * B
        if episode_start is not None:
            starts = np.asarray(episode_start, dtype=bool).reshape(-1)
            if starts.shape[0] != B:
                raise ValueError(f"episode_start must have {B} entries, got {starts.shape[0]}")
            if starts.any():
                self._reset_inhand()
            for i in np.flatnonzero(starts):
                self._queues[i].clear()
                self._history[i].clear()
                self._tails[i] = None
                self._noise[i] = None
        if self.config.inhand_dim:
            parsed["inhand"] = self._inhand_features(obs, info, B, batched)
        for i in range(B):
            step = {k: v[i] for k, v in parsed.items()}
            hist = self._history[i]
            while len(hist) < self.config.n_obs_steps - 1:
                hist.append(step)  # episode start: the first frame stands in for earlier ones
            hist.append(step)
        need = [i for i in range(B) if not self._queues[i]]
        if need:
            window = {
                k: np.stack([np.stack([h[k] for h in self._history[i]]) for i in need])
                for k in parsed
            }
            chunk = self._sample_np(window, deterministic, need)
            if self.chunk_hook is not None:
                sub = {k: parsed[k][need] for k in BASE_OBS_KEYS}
                chunk = np.asarray(self.chunk_hook(chunk, sub), dtype=np.float32)
                if chunk.ndim != 3 or chunk.shape[0] != len(need) or chunk.shape[2] != 9:
                    raise ValueError(
                        f"chunk_hook must return ({len(need)}, n, 9), got {chunk.shape}"
                    )
            He = self.config.n_action_steps
            for row, i in enumerate(need):
                executed = self._blend(chunk[row, :He], self._tails[i])
                self._tails[i] = chunk[row, He:].copy() if self.config.blend_steps else None
                self._queues[i].extend(executed)
        action = np.stack([q.popleft() for q in self._queues]).astype(np.float32)
        return (action if batched else action[0]), None

    def _blend(self, new: np.ndarray, tail: np.ndarray | None) -> np.ndarray:
        """The first ``blend_steps`` poses of ``new`` blended with the previous chunk's
        ``tail`` (:attr:`PolicyConfig.blend_steps`)."""
        m = min(self.config.blend_steps, len(new), 0 if tail is None else len(tail))
        if m == 0:
            return new
        out = np.array(new, dtype=np.float32, copy=True)
        w = (np.arange(1, m + 1, dtype=np.float32) / (m + 1))[:, None]
        mixed = (1.0 - w) * np.asarray(tail[:m], dtype=np.float32) + w * out[:m]
        out[:m] = orthonormalize_pose9(torch.from_numpy(mixed)).numpy()
        return out

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike) -> None:
        """Write the policy to directory ``path``: ``config.json`` (format name + version +
        policy config + identity), ``model.safetensors`` (weights), ``normalizer.json``.
        The in-hand estimator is not part of the policy; save it separately.

        The folder is written under a temporary name and swapped in whole
        (:func:`gromp_envs.atomic_files.atomic_dir`): an interrupted save leaves the previous policy
        (or nothing), never a mix of old and new files."""
        from gromp_envs.atomic_files import atomic_dir

        with atomic_dir(path) as tmp:
            self._write(os.fspath(tmp))

    def _write(self, path: str) -> None:
        meta = {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "policy_config": self.config_dict(),
            "identity": self.identity.to_dict(),
            "obs_keys": list(self.required_obs_keys),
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
    def load(
        cls,
        path: str | os.PathLike,
        device: str | torch.device = "cpu",
        inhand: InHandEstimator | None = None,
    ) -> DiffusionPolicy:
        """Load a policy written by :meth:`save`.

        Args:
            path: the policy directory.
            device: torch device.
            inhand: the in-hand pose estimator of an ``inhand_input="ihp"`` policy.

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
        if meta.get("format_version") not in READABLE_FORMAT_VERSIONS:
            raise ValueError(
                f"{path!r} has format version {meta.get('format_version')!r}; this code reads "
                f"versions {list(READABLE_FORMAT_VERSIONS)}"
            )
        config = policy_config_from_dict(meta["policy_config"])
        normalizer = PolicyNormalizer.load(os.path.join(path, NORMALIZER_FILE))
        policy = cls(config, normalizer, inhand=inhand, identity=meta.get("identity"))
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


def _index_info(value: Any, i: int, batch: int) -> Any:
    """Entry ``i`` of a vector env's info value (arrays with a leading batch dim)."""
    arr = np.asarray(value) if isinstance(value, np.ndarray | Sequence) else None
    if arr is not None and arr.ndim >= 1 and arr.shape[0] == batch:
        return arr[i]
    return value
