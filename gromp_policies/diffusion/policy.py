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

The class is put together from two mixins: :class:`~.policy_inputs.PolicyInputsMixin`
(observations, the in-hand input, the identity check against an env) and
:class:`~.policy_sampling.SamplingMixin` (training loss, DDIM sampling, chunk prediction). This
module holds the constructor, the step-level queue, saving and loading, and re-exports the
public names of both.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections import deque
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import torch
from diffusers import DDIMScheduler, DDPMScheduler
from safetensors.torch import load_file, save_file
from torch import nn

from gromp_envs.atomic_files import read_json

from .config import PolicyConfig, policy_config_from_dict
from .encoder import ObservationEncoder
from .model import ConditionalUnet1D
from .normalizer import PolicyNormalizer
from .policy_inputs import (  # noqa: F401 (re-exported: observation keys, identity)
    BASE_OBS_KEYS,
    DEFAULT_IHP_OBS_KEYS,
    InHandEstimator,
    PolicyIdentity,
    PolicyInputsMixin,
)
from .policy_sampling import (  # noqa: F401 (re-exported: sampling constants, orthonormalize_pose9)
    DETERMINISTIC_SEED,
    MAX_TRACES,
    ORTHO_EPS,
    SamplingMixin,
    orthonormalize_pose9,
)

#: Version of the on-disk format written by :meth:`DiffusionPolicy.save` (2: observation
#: options and identity; version 1 files load with the paper's defaults and no identity).
FORMAT_VERSION = 2
READABLE_FORMAT_VERSIONS = (1, 2)
FORMAT_NAME = "gromp_diffusion_policy"
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
NORMALIZER_FILE = "normalizer.json"

ChunkHook = Callable[[np.ndarray, dict[str, np.ndarray]], np.ndarray]


class DiffusionPolicy(PolicyInputsMixin, SamplingMixin, nn.Module):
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

    # ------------------------------------------------------------------ traced U-Nets
    def __getstate__(self) -> dict[str, Any]:  # pickle / deepcopy: traces are rebuilt lazily
        state = super().__getstate__() if hasattr(super(), "__getstate__") else self.__dict__
        return {**state, "_traced": {}}

    def _apply(self, fn, *args, **kwargs):  # .to(), .cuda(), .float(), ...
        self._traced = {}
        return super()._apply(fn, *args, **kwargs)

    def load_state_dict(self, *args, **kwargs):
        self._traced = {}
        return super().load_state_dict(*args, **kwargs)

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
        (or nothing), never a mix of old and new files. ``path`` must be new, empty or an earlier
        policy folder: a file or a folder of other things raises :class:`FileExistsError`
        before anything is written."""
        from gromp_envs.atomic_files import atomic_dir

        files = (CONFIG_FILE, WEIGHTS_FILE, NORMALIZER_FILE)
        with atomic_dir(path, FORMAT_NAME, files, "Diffusion Policy folder") as tmp:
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
            ValueError: naming the file, on a corrupt or truncated file, another format or
                format version, or weights whose names/shapes do not match the stored config.
        """
        path = os.fspath(path)
        for name in (CONFIG_FILE, WEIGHTS_FILE, NORMALIZER_FILE):
            if not os.path.isfile(os.path.join(path, name)):
                raise FileNotFoundError(f"{path!r} is not a saved DiffusionPolicy: no {name}")
        hint = "save the policy again or train it anew"
        meta = read_json(os.path.join(path, CONFIG_FILE), "DiffusionPolicy config", hint)
        if not isinstance(meta, dict):
            raise ValueError(f"{path!r}: {CONFIG_FILE} is not a DiffusionPolicy config (a dict)")
        if meta.get("format") != FORMAT_NAME:
            raise ValueError(f"{path!r} holds format {meta.get('format')!r}, not {FORMAT_NAME!r}")
        if meta.get("format_version") not in READABLE_FORMAT_VERSIONS:
            raise ValueError(
                f"{path!r} has format version {meta.get('format_version')!r}; this code reads "
                f"versions {list(READABLE_FORMAT_VERSIONS)}"
            )
        try:
            config = policy_config_from_dict(meta["policy_config"])
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{path!r}: invalid policy_config in {CONFIG_FILE} ({e})") from None
        normalizer = PolicyNormalizer.load(os.path.join(path, NORMALIZER_FILE))
        policy = cls(config, normalizer, inhand=inhand, identity=meta.get("identity"))
        weights = os.path.join(path, WEIGHTS_FILE)
        try:
            state = load_file(weights)
        except Exception as e:  # safetensors' own error type on a cut or overwritten file
            raise ValueError(f"{weights}: corrupt DiffusionPolicy weights ({e}); {hint}") from None
        policy.load_weights(state)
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
