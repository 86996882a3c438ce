"""LeRobot on GrOMP: our demonstrations as a ``LeRobotDataset``, LeRobot policies on our envs.

Needs ``lerobot`` (0.4.x; ``pip install "gromp-gym[lerobot]"``). lerobot pins its own torch, so
give it an environment of its own (``make test-lerobot`` builds one); nothing else in
``gromp_envs`` / ``gromp_policies`` imports it.

Feature mapping (GrOMP key -> LeRobot feature):

* ``proprio`` (measured tool pose9) -> ``observation.state``, (9,) float32;
* ``shear`` (4, 13, 18), flattened in C order -> ``observation.environment_state``, (936,)
  float32;
* ``tactile_rgb[0]`` / ``[1]`` (left / right gel) -> ``observation.images.gel_left`` /
  ``observation.images.gel_right``, (104, 144, 3) images;
* ``action`` (commanded tool pose9) -> ``action``, (9,) float32.

Images are exported only from datasets collected with ``--tactile-rgb`` (and only when
``images=True``); they are stored as images, not videos, so no video codec is needed.

:class:`LeRobotPolicy` turns a LeRobot policy (its ``select_action``, with the pre/post
processor pipelines that normalise inputs and unnormalise actions) into what our envs and
:class:`~gromp_policies.wrapper.GrOMPWrapper` take: a callable ``policy(obs) -> action`` that
also has an SB3-style ``predict(obs) -> (action, None)``.

Example (in an environment with lerobot; ``make test-lerobot`` runs it)::

    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy

    ds = export_lerobot_dataset("gromp/peg-insertion/expert-v0", "local/peg", "out/peg")
    policy = LeRobotPolicy.from_config(ACTPolicy, ACTConfig(), ds.meta)
    env = GrOMPWrapper(gym.make("gromp_envs/PegInsertion-v1"), manifold)
    obs, info = env.reset(seed=0)
    obs, *_ = env.step(policy(obs))
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gromp_envs import layout
from gromp_envs.data.reader import load_episodes, open_dataset

try:  # the optional dependency; a clear message instead of a bare ImportError
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
except ImportError as _exc:  # pragma: no cover - exercised where lerobot is absent
    raise ImportError(
        "gromp_policies.integrations.lerobot needs lerobot 0.4 (pip install 'gromp-gym[lerobot]' "
        "in an environment of its own, or `make test-lerobot`): " + str(_exc)
    ) from _exc

__all__ = [
    "ACTION",
    "ENV_STATE",
    "IMAGE_KEYS",
    "STATE",
    "LeRobotPolicy",
    "export_lerobot_dataset",
    "lerobot_features",
    "observation_to_lerobot",
]

STATE = "observation.state"
ENV_STATE = "observation.environment_state"
ACTION = "action"
#: LeRobot image keys of the left and right gel (``tactile_rgb[0]``, ``tactile_rgb[1]``).
IMAGE_KEYS = ("observation.images.gel_left", "observation.images.gel_right")
SHEAR_SHAPE = layout.SHEAR_SHAPE
#: One gel image, ``(H, W, 3)``.
IMAGE_SHAPE = layout.GEL_IMAGE_SHAPE


def lerobot_features(images: bool = False) -> dict[str, dict[str, Any]]:
    """LeRobot ``features`` of an exported GrOMP dataset (see the module table)."""
    n_shear = int(np.prod(SHEAR_SHAPE))
    feats: dict[str, dict[str, Any]] = {
        STATE: {"dtype": "float32", "shape": (9,), "names": _POSE9_NAMES},
        ENV_STATE: {"dtype": "float32", "shape": (n_shear,), "names": None},
        ACTION: {"dtype": "float32", "shape": (9,), "names": _POSE9_NAMES},
    }
    if images:
        for key in IMAGE_KEYS:
            feats[key] = {
                "dtype": "image",
                "shape": IMAGE_SHAPE,
                "names": ["height", "width", "channels"],
            }
    return feats


_POSE9_NAMES = ["x", "y", "z", "r1x", "r1y", "r1z", "r2x", "r2y", "r2z"]


def export_lerobot_dataset(
    dataset: str | os.PathLike[str],
    repo_id: str,
    root: str | os.PathLike[str],
    *,
    data_dir: str | os.PathLike[str] | None = None,
    max_episodes: int | None = None,
    images: bool | None = None,
    task: str | None = None,
    fps: int | None = None,
    overwrite: bool = False,
) -> LeRobotDataset:
    """Write a GrOMP demonstration dataset as a local ``LeRobotDataset`` and load it back.

    Args:
        dataset: our Minari dataset id (e.g. ``"gromp/peg-insertion/expert-v0"``) or path.
        repo_id: the LeRobot dataset's ``repo_id`` (a name; nothing is uploaded).
        root: folder of the LeRobot dataset (must not exist unless ``overwrite``).
        data_dir: our datasets root for an id (default ``$MINARI_DATASETS_PATH``/Minari's).
        max_episodes: export only the first episodes.
        images: export the gel images; default: when the dataset has them.
        task: the LeRobot task string of every frame; default the env id.
        fps: frames per second; default ``1 / control_dt`` of the collection (10 Hz).
        overwrite: replace an existing ``root``.

    Returns:
        The exported dataset, opened from ``root`` with :class:`LeRobotDataset`.

    Raises:
        FileExistsError: if ``root`` exists and ``overwrite`` is false.
        ValueError: if ``images=True`` and the dataset has no gel images.
    """
    handle = open_dataset(dataset, data_dir=data_dir)
    has_rgb = handle.has_tactile_rgb
    if images is None:
        images = has_rgb
    if images and not has_rgb:
        raise ValueError(f"{handle.dataset_id} has no tactile_rgb; collect it with --tactile-rgb")
    env_id = str(handle.gromp.get("env_id", "gromp"))
    if fps is None:
        control_dt = float(handle.gromp.get("env_kwargs", {}).get("control_dt", 0.1))
        fps = max(1, round(1.0 / control_dt))
    root = Path(root)
    if root.exists():
        if not overwrite:
            raise FileExistsError(f"{root} exists; pass overwrite=True to replace it")
        shutil.rmtree(root)
    episodes = load_episodes(
        handle.data_path, max_episodes=max_episodes, data_dir=data_dir, include_tactile_rgb=images
    )
    out = LeRobotDataset.create(
        repo_id=repo_id,
        fps=int(fps),
        features=lerobot_features(images=bool(images)),
        root=root,
        robot_type="gromp-gel-gripper",
        use_videos=False,
    )
    label = task or env_id
    for ep in episodes:
        for t in range(len(ep["action"])):
            frame: dict[str, Any] = {
                STATE: ep["proprio"][t].astype(np.float32),
                ENV_STATE: ep["shear"][t].reshape(-1).astype(np.float32),
                ACTION: ep["action"][t].astype(np.float32),
                "task": label,
            }
            if images:
                for k, key in enumerate(IMAGE_KEYS):
                    frame[key] = ep["tactile_rgb"][t, k]
            out.add_frame(frame)
        out.save_episode()
    out.finalize()
    return LeRobotDataset(repo_id, root=root)


def observation_to_lerobot(obs: dict[str, Any], images: bool = True) -> dict[str, torch.Tensor]:
    """One GrOMP observation as an unbatched LeRobot observation (the module's mapping).

    Images become float ``(3, H, W)`` in ``[0, 1]``, LeRobot's image convention.
    """
    out = {
        STATE: torch.as_tensor(np.asarray(obs["proprio"], dtype=np.float32)),
        ENV_STATE: torch.as_tensor(np.asarray(obs["shear"], dtype=np.float32).reshape(-1)),
    }
    if images and "tactile_rgb" in obs:
        rgb = np.asarray(obs["tactile_rgb"])
        for k, key in enumerate(IMAGE_KEYS):
            out[key] = torch.as_tensor(rgb[k]).permute(2, 0, 1).float().div_(255.0)
    return out


class LeRobotPolicy:
    """A LeRobot policy as a GrOMP policy: ``policy(obs) -> action`` (and SB3-style ``predict``).

    Every call maps the observation (:func:`observation_to_lerobot`), runs the pre-processor
    (batching, device, normalisation), ``policy.select_action`` (which keeps the policy's own
    action queue, e.g. ACT's chunks) and the post-processor (unnormalisation), and returns the
    action as a float32 numpy array of the env's action shape (pose9 for policies trained on
    our datasets). Call :meth:`reset` at the start of every episode (``predict`` does when
    ``episode_start`` is true).

    Args:
        policy: a LeRobot ``PreTrainedPolicy`` (ACT, Diffusion, ...).
        preprocessor: its input pipeline (``make_pre_post_processors``); ``None`` feeds the
            mapped observation to ``select_action`` as it is (batched).
        postprocessor: its output pipeline; ``None`` returns the raw action.
    """

    def __init__(self, policy: Any, preprocessor: Any = None, postprocessor: Any = None) -> None:
        if not callable(getattr(policy, "select_action", None)):
            raise TypeError(f"policy must have select_action (LeRobot), got {type(policy)!r}")
        self.policy = policy
        self.preprocessor = preprocessor
        self.postprocessor = postprocessor
        self._images = any(k in getattr(policy.config, "input_features", {}) for k in IMAGE_KEYS)

    @classmethod
    def from_config(
        cls, policy_cls: type, config: Any, dataset_meta: Any, device: str = "cpu"
    ) -> LeRobotPolicy:
        """A new (untrained) policy whose features and normalisation come from a dataset.

        Args:
            policy_cls: e.g. ``lerobot.policies.act.modeling_act.ACTPolicy``.
            config: its config (e.g. ``ACTConfig()``); features are filled in from
                ``dataset_meta``.
            dataset_meta: ``LeRobotDataset.meta`` of an exported dataset (features, stats).
            device: torch device.
        """
        from lerobot.configs.types import FeatureType
        from lerobot.datasets.utils import dataset_to_policy_features
        from lerobot.policies.factory import make_pre_post_processors

        features = dataset_to_policy_features(dataset_meta.features)
        config.device = device
        config.output_features = {k: f for k, f in features.items() if f.type is FeatureType.ACTION}
        config.input_features = {
            k: f for k, f in features.items() if k not in config.output_features
        }
        policy = policy_cls(config)
        policy.to(device)
        policy.eval()
        pre, post = make_pre_post_processors(config, dataset_stats=dataset_meta.stats)
        return cls(policy, pre, post)

    @classmethod
    def from_pretrained(cls, policy_cls: type, path: str | os.PathLike[str]) -> LeRobotPolicy:
        """A trained policy and its processors saved under ``path`` (a local folder)."""
        from lerobot.policies.factory import make_pre_post_processors

        policy = policy_cls.from_pretrained(str(path))
        policy.eval()
        pre, post = make_pre_post_processors(policy.config, pretrained_path=str(path))
        return cls(policy, pre, post)

    def reset(self) -> None:
        """Start a new episode (clears the policy's action queue and processor state)."""
        self.policy.reset()
        for pipeline in (self.preprocessor, self.postprocessor):
            if pipeline is not None and callable(getattr(pipeline, "reset", None)):
                pipeline.reset()

    def __call__(self, obs: dict[str, Any]) -> NDArray[np.float32]:
        batch = observation_to_lerobot(obs, images=self._images)
        if self.preprocessor is not None:
            batch = self.preprocessor(batch)
        else:
            batch = {k: v.unsqueeze(0) for k, v in batch.items()}
        with torch.inference_mode():
            action = self.policy.select_action(batch)
        if self.postprocessor is not None:
            action = self.postprocessor(action)
        action = action.detach().to("cpu").numpy().astype(np.float32)
        return action.reshape(action.shape[-1])

    def predict(
        self,
        obs: dict[str, Any],
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], None]:
        """SB3-style: ``(action, None)``; resets first when ``episode_start`` is true."""
        if episode_start is not None and bool(np.any(episode_start)):
            self.reset()
        return self(obs), None
