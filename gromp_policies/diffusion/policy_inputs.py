"""What a Diffusion Policy reads: observations, the in-hand pose input, and its identity.

Part of :mod:`gromp_policies.diffusion.policy`, which re-exports every public name here.

- :class:`PolicyIdentity`: the record of what a policy was trained on (task, env id, dataset,
  tactile mode, number of demonstrations), saved with the policy;
- :class:`PolicyInputsMixin`: the part of
  :class:`~gromp_policies.diffusion.policy.DiffusionPolicy` that turns an env observation into
  raw per-step features: checking and batching ``shear`` and ``proprio``, running the in-hand
  pose estimator (or reading the oracle's ``info["T_to"]``) for the in-hand input, and
  refusing an env whose id, tactile mode or observation keys do not match the identity. It
  reads the policy's ``config``, ``identity`` and ``_inhand``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from ..lie import matrix_to_inhand_se2

__all__ = [
    "BASE_OBS_KEYS",
    "DEFAULT_IHP_OBS_KEYS",
    "InHandEstimator",
    "PolicyIdentity",
    "PolicyInputsMixin",
]

#: Observation keys every policy reads.
BASE_OBS_KEYS = ("proprio", "shear")
#: What an estimator without ``required_obs_keys`` reads (the project's IHP: the gel images).
DEFAULT_IHP_OBS_KEYS = ("tactile_rgb",)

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


class PolicyInputsMixin:
    """Observation parsing, in-hand input and env checks of
    :class:`~gromp_policies.diffusion.policy.DiffusionPolicy` (a mixin of it)."""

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
        ``identity.env_id``, the env's tactile mode against ``identity.tactile``, that its
        action space takes the policy's absolute pose9 commands (not ``action_mode="delta"``),
        and that the env's observation space has every key in :attr:`required_obs_keys`.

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
        shape = getattr(getattr(env, "action_space", None), "shape", None)
        if shape and shape[-1] != self.config.action_dim:
            mode = getattr(getattr(env, "unwrapped", env), "action_mode", None)
            raise ValueError(
                f"this policy commands absolute pose9 targets ({self.config.action_dim} values); "
                f"the env {got!r} takes actions of shape {tuple(shape)} (action_mode={mode!r}): "
                "make it with action_mode='absolute'"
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

    # ------------------------------------------------------------------ observations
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


def _index_info(value: Any, i: int, batch: int) -> Any:
    """Entry ``i`` of a vector env's info value (arrays with a leading batch dim)."""
    arr = np.asarray(value) if isinstance(value, np.ndarray | Sequence) else None
    if arr is not None and arr.ndim >= 1 and arr.shape[0] == batch:
        return arr[i]
    return value
