"""Reading GrOMP demonstration datasets for the learning code.

Two consumers: the Diffusion Policy baseline wants per-episode observation/action arrays
(:func:`load_episodes`), the PGA task manifold wants the object's pose trajectories
(:func:`object_pose_trajectories`). Both validate the dataset first (:func:`open_dataset`):
GrOMP schema version, environment version, array shapes and file integrity, and raise a
:class:`~gromp_envs.data.schema.DatasetError` naming the problem.

Alignment: Minari stores ``T + 1`` observations/infos (the reset one first) and ``T`` actions.
The episode dicts drop the last observation/info so that row ``t`` holds the observation, the
ground truth *at that observation* and the action commanded in response to it.

Size: one reader: opening, identity checks, plausibility and the episode/pose views share the
dataset handle and its validation.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gromp_envs.data.schema import (
    EPISODE_KEYS,
    OBS_SHAPES,
    PARTIAL_DIRNAME,
    SCHEMA_VERSION,
    DatasetError,
    DatasetIdentity,
    check_episode_arrays,
    resolve_data_dir,
    split_env_id,
)

_H5_NAME = "main_data.hdf5"

PathOrId = str | os.PathLike[str]
Order = Sequence[int] | np.ndarray | int | np.random.Generator | None


@dataclass(frozen=True)
class DatasetHandle:
    """A validated dataset on disk.

    Attributes:
        data_path: the Minari ``data`` folder (holds ``metadata.json`` and ``main_data.hdf5``).
        metadata: Minari's metadata dict.
        gromp: the GrOMP block of the metadata (env id, seeds, expert, schema version, ...).
    """

    data_path: Path
    metadata: dict[str, Any]
    gromp: dict[str, Any] = field(repr=False)

    @property
    def dataset_id(self) -> str:
        return str(self.metadata.get("dataset_id", self.data_path.parent.name))

    @property
    def total_episodes(self) -> int:
        return int(self.metadata["total_episodes"])

    @property
    def has_tactile_rgb(self) -> bool:
        return bool(self.gromp.get("tactile_rgb", False))

    @property
    def identity(self) -> DatasetIdentity:
        """What the dataset is, as recorded in its metadata (see :class:`DatasetIdentity`)."""
        return DatasetIdentity.from_meta(self.gromp)

    @property
    def episode_digests(self) -> list[str] | None:
        """SHA-256 of every episode as written (``None`` for datasets from before digests)."""
        digests = self.gromp.get("episode_digests")
        return None if digests is None else [str(d) for d in digests]

    @property
    def array_digests(self) -> list[dict[str, str]] | None:
        """Per episode, the SHA-256 of every stored array by key (``obs/proprio``,
        ``action``, ...) as written, or ``None`` for datasets from before per-array digests."""
        digests = self.gromp.get("array_digests")
        if digests is None:
            return None
        if not isinstance(digests, list) or not all(isinstance(d, dict) for d in digests):
            raise DatasetError(f"{self.dataset_id}: metadata 'array_digests' is malformed")
        return [{str(k): str(v) for k, v in d.items()} for d in digests]

    def pool_digest(self, n: int | None = None) -> str | None:
        """One digest of the first ``n`` episodes (all by default), or ``None`` without
        per-episode digests. Equal digests mean bit-identical episodes in the same order."""
        from gromp_envs.data.writer import pool_digest

        digests = self.episode_digests
        if digests is None:
            return None
        n = len(digests) if n is None else n
        if not 0 <= n <= len(digests):
            raise ValueError(f"n={n} outside 0..{len(digests)} episodes")
        return pool_digest(digests[:n])


def _locate(dataset: PathOrId, data_dir: PathOrId | None) -> Path:
    """Resolve an id or a path to the Minari ``data`` folder."""
    p = Path(dataset).expanduser()
    candidates = []
    if p.exists():
        candidates = [p, p / "data"]
    else:
        root = resolve_data_dir(data_dir)
        candidates = [root / str(dataset) / "data"]
    for c in candidates:
        if (c / "metadata.json").is_file():
            return c
    if p.exists():
        raise FileNotFoundError(f"{p} is not a Minari dataset folder (no metadata.json found)")
    root = resolve_data_dir(data_dir)
    partial = root / PARTIAL_DIRNAME / str(dataset).replace("/", "__")
    hint = ""
    if partial.exists():
        hint = (
            f"; an unfinished collection exists at {partial} "
            "(finish it with `python -m gromp_envs.data.collect ... --resume`)"
        )
    raise FileNotFoundError(f"dataset {str(dataset)!r} not found under {root}{hint}")


def check_env_version(env_id: str, expected: str | None) -> None:
    """Raise :class:`DatasetError` unless ``env_id`` is ``expected`` (when given) and its
    ``-v<N>`` version is the one registered with Gymnasium now."""
    if expected is not None and env_id != expected:
        raise DatasetError(f"dataset was recorded on {env_id!r}, expected {expected!r}")
    name, version = split_env_id(env_id)
    import gymnasium as gym

    if name.startswith("gromp_envs/"):
        import gromp_envs  # noqa: F401  (registers the environments)
    registered = []
    for rid in gym.registry:
        try:
            rname, rversion = split_env_id(rid)
        except ValueError:
            continue
        if rname == name:
            registered.append(rversion)
    if registered and version not in registered:
        newest = max(registered)
        raise DatasetError(
            f"environment version mismatch: dataset was recorded on {env_id!r} but this "
            f"installation registers {name}-v{newest}; recollect the dataset"
        )


def open_dataset(
    dataset: PathOrId,
    *,
    data_dir: PathOrId | None = None,
    env_id: str | None = None,
    expect: DatasetIdentity | None = None,
) -> DatasetHandle:
    """Locate and validate a GrOMP demonstration dataset without loading its episodes.

    Args:
        dataset: a Minari dataset id (looked up under ``data_dir``, see
            :func:`~gromp_envs.data.schema.resolve_data_dir`) or a path to the dataset folder
            or to its ``data`` folder.
        data_dir: datasets root for id lookup.
        env_id: if given, the dataset must have been recorded on exactly this env id.
        expect: if given, the dataset's recorded identity must match it in every field it
            sets (task, seed, pool size, tactile mode, expert style, ...).

    Raises:
        FileNotFoundError: nothing there (mentions an unfinished collection if one exists).
        DatasetError: not a GrOMP dataset, wrong schema/env version, bad shapes, corrupt file.
        DatasetMismatchError: the identity differs from ``expect`` (the message names both).
    """
    data_path = _locate(dataset, data_dir)
    try:
        metadata = json.loads((data_path / "metadata.json").read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise DatasetError(f"{data_path / 'metadata.json'} is corrupt: {err}") from None
    gromp = metadata.get("gromp")
    if not isinstance(gromp, dict):
        raise DatasetError(f"{data_path.parent} is a Minari dataset but not a GrOMP one")
    schema = gromp.get("schema_version")
    if schema != SCHEMA_VERSION:
        raise DatasetError(
            f"schema version mismatch: dataset has schema_version={schema!r}, this "
            f"gromp_envs reads schema_version={SCHEMA_VERSION}; recollect the dataset"
        )
    rec_env = gromp.get("env_id")
    if not isinstance(rec_env, str):
        raise DatasetError(f"{data_path.parent}: metadata has no env_id")
    if expect is not None:
        # before the env version check, so that another task's dataset is named as such
        name = metadata.get("dataset_id", data_path.parent.name)
        expect.check(DatasetIdentity.from_meta(gromp), f"dataset {name!r} at {data_path.parent}")
    check_env_version(rec_env, env_id)
    shapes = gromp.get("obs_shapes", {})
    for key, shape in shapes.items():
        if key in OBS_SHAPES and tuple(shape) != OBS_SHAPES[key]:
            raise DatasetError(
                f"shape mismatch: dataset stores {key!r} with shape {tuple(shape)}, "
                f"expected {OBS_SHAPES[key]}"
            )
    h5 = data_path / _H5_NAME
    if not h5.is_file():
        raise DatasetError(f"{data_path}: {_H5_NAME} is missing (truncated dataset)")
    import h5py

    try:
        with h5py.File(h5, "r") as f:
            n_groups = sum(1 for k in f if k.startswith("episode_"))
    except (OSError, RuntimeError) as err:  # RuntimeError: a damaged symbol table
        raise DatasetError(f"{h5} is corrupt or truncated (h5py: {err})") from None
    total = metadata.get("total_episodes")
    if n_groups != total:
        raise DatasetError(
            f"{h5} holds {n_groups} episodes but metadata says {total} (truncated dataset)"
        )
    for key in ("episode_digests", "array_digests"):
        recorded = gromp.get(key)
        if recorded is not None and (not isinstance(recorded, list) or len(recorded) != total):
            raise DatasetError(
                f"{data_path / 'metadata.json'}: {key!r} does not list one entry per episode "
                f"({total}); the metadata is corrupt"
            )
    return DatasetHandle(data_path=data_path, metadata=metadata, gromp=gromp)


def _order_indices(n: int, order: Order, max_episodes: int | None) -> list[int]:
    if order is None:
        idx = np.arange(n)
    elif isinstance(order, np.random.Generator):
        idx = order.permutation(n)
    elif isinstance(order, int | np.integer) and not isinstance(order, bool):
        idx = np.random.default_rng(int(order)).permutation(n)
    else:
        idx = np.asarray(order)
        if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer):
            raise TypeError("order must be None, an int seed, a Generator or 1-D int indices")
        if idx.size and (idx.min() < 0 or idx.max() >= n):
            raise ValueError(f"order has indices outside [0, {n})")
        if len(np.unique(idx)) != len(idx):
            raise ValueError("order has repeated indices")
    if max_episodes is not None:
        if (
            isinstance(max_episodes, bool)
            or not isinstance(max_episodes, int | np.integer)
            or max_episodes < 0
        ):
            raise ValueError(f"max_episodes must be an int >= 0 or None, got {max_episodes!r}")
        if max_episodes > len(idx):
            raise ValueError(f"max_episodes={max_episodes} but the dataset has {len(idx)}")
        idx = idx[:max_episodes]
    return [int(i) for i in idx]


def _digests_for(handle: DatasetHandle, verify: bool | None) -> tuple[list | None, list | None]:
    """``(array_digests, episode_digests)`` to verify against (``None`` where not checked)."""
    if verify is False:
        return None, None
    per_array = handle.array_digests
    per_episode = handle.episode_digests
    if verify and per_array is None and per_episode is None:
        raise DatasetError(
            f"{handle.dataset_id} records no episode digests to verify against "
            "(collected before digests; recollect it or pass verify=False / "
            "gromp-train-dp --no-verify)"
        )
    return per_array, per_episode


def _verify_arrays(
    handle: DatasetHandle,
    i: int,
    arrays: dict[str, Any],
    per_array: list | None,
    per_episode: list | None,
    complete: bool,
) -> None:
    """Compare the arrays read of episode ``i`` with the digests recorded when it was written."""
    from gromp_envs.data.writer import array_digest, episode_digest

    name = f"{handle.dataset_id} episode_{i}"
    if per_array is not None:
        recorded = per_array[i]
        for key in sorted(arrays):
            if key in recorded and array_digest(arrays[key]) != recorded[key]:
                raise DatasetError(
                    f"{name}: {key!r} differs from the digest recorded when it was written "
                    "(modified or corrupt file; verify=False / gromp-train-dp --no-verify "
                    "skips this check)"
                )
        missing = sorted(set(recorded) - set(arrays)) if complete else []
        if missing:
            raise DatasetError(f"{name}: arrays {missing} recorded at collection are missing")
    elif per_episode is not None and complete and episode_digest(arrays) != per_episode[i]:
        raise DatasetError(
            f"{name}: contents differ from the digest recorded when it was written "
            "(modified or corrupt file; verify=False / gromp-train-dp --no-verify "
            "skips this check)"
        )


def read_raw_episodes(
    handle: DatasetHandle, indices: Sequence[int], *, verify: bool | None = None
) -> list[dict[str, Any]]:
    """Episodes in the stored layout (``obs/*``, ``info/*``, ``action``, ...), validated.

    Every episode's arrays are hashed and compared with the digests recorded when it was
    written (:attr:`DatasetHandle.array_digests`, else the whole-episode
    :attr:`DatasetHandle.episode_digests`), then checked for physical plausibility
    (:func:`~gromp_envs.data.plausibility.check_plausible`: finite, inside the task's
    workspace, rigid, ...).

    Args:
        handle: the dataset (:func:`open_dataset`).
        indices: episodes to read.
        verify: ``None`` (default): verify the digests the dataset records (none for datasets
            from before digests); ``True``: also refuse a dataset without digests;
            ``False``: skip the digests (faster; the plausibility checks still run).

    Raises:
        DatasetError: naming the episode and the array: a digest mismatch, an implausible
            value, a missing or mis-shaped array, a corrupt file.
    """
    import h5py

    from gromp_envs.data.plausibility import check_plausible, proprio_tolerance, workspace_of

    per_array, per_episode = _digests_for(handle, verify)
    workspace = workspace_of(str(handle.gromp.get("env_id")))
    proprio_tol = proprio_tolerance(handle.gromp)
    out = []
    tactile = handle.has_tactile_rgb
    try:
        with h5py.File(handle.data_path / _H5_NAME, "r") as f:
            for i in indices:
                name = f"episode_{i}"
                if name not in f:
                    raise DatasetError(f"{handle.dataset_id}: {name} missing (truncated dataset)")
                g = f[name]
                arrays: dict[str, Any] = {
                    "action": g["actions"][()],
                    "reward": g["rewards"][()],
                    "terminated": g["terminations"][()],
                    "truncated": g["truncations"][()],
                }
                for k in g["observations"]:
                    arrays[f"obs/{k}"] = g["observations"][k][()]
                for k in g["infos"]:
                    arrays[f"info/{k}"] = g["infos"][k][()]
                source = f"{handle.dataset_id} {name}"
                check_episode_arrays(arrays, source=source, tactile_rgb=tactile)
                _verify_arrays(handle, i, arrays, per_array, per_episode, complete=True)
                check_plausible(arrays, source=source, workspace=workspace, proprio_tol=proprio_tol)
                arrays["seed"] = g.attrs.get("seed")
                out.append(arrays)
    except (OSError, KeyError, RuntimeError) as err:
        raise DatasetError(
            f"{handle.data_path / _H5_NAME} is corrupt or truncated ({type(err).__name__}: {err})"
        ) from None
    return out


def load_episodes(
    dataset: PathOrId,
    max_episodes: int | None = None,
    order: Order = None,
    *,
    data_dir: PathOrId | None = None,
    env_id: str | None = None,
    include_tactile_rgb: bool = False,
    expect: DatasetIdentity | None = None,
    verify: bool | None = None,
) -> list[dict[str, np.ndarray]]:
    """Load demonstration episodes as plain dicts of numpy arrays.

    Args:
        dataset: Minari dataset id (e.g. ``"gromp/peg-insertion/expert-v0"``) or path.
        max_episodes: keep only the first ``max_episodes`` episodes *after* ordering, so
            ``order=seed`` with growing ``max_episodes`` gives nested subsets (the paper adds
            demonstrations 10, 20, 40, ... in a random order per replication).
        order: ``None`` (stored order), an int seed or ``np.random.Generator`` (random
            permutation), or explicit episode indices.
        data_dir: datasets root used to resolve an id.
        env_id: require the dataset to come from exactly this environment id.
        include_tactile_rgb: also return ``"tactile_rgb"`` ``(T, 2, 104, 144, 3)`` uint8
            (only for datasets collected with ``--tactile-rgb``).
        expect: required identity (see :func:`open_dataset`).
        verify: digest verification (see :func:`read_raw_episodes`; physical plausibility is
            always checked).

    Returns:
        One dict per episode: ``proprio (T, 9) float32``, ``shear (T, 4, 13, 18) float32``,
        ``action (T, 9) float32``, ``T_so``, ``T_st``, ``T_to`` ``(T, 4, 4) float64``,
        ``inhand_se2 (T, 3) float64``. Row ``t``: observation and ground truth before action
        ``t``, and action ``t``.

    Raises:
        DatasetError: see :func:`open_dataset`.
    """
    handle = open_dataset(dataset, data_dir=data_dir, env_id=env_id, expect=expect)
    if include_tactile_rgb and not handle.has_tactile_rgb:
        raise ValueError(f"{handle.dataset_id} has no tactile_rgb; collect it with --tactile-rgb")
    idx = _order_indices(handle.total_episodes, order, max_episodes)
    episodes = []
    for raw in read_raw_episodes(handle, idx, verify=verify):
        ep = {
            "proprio": raw["obs/proprio"][:-1],
            "shear": raw["obs/shear"][:-1],
            "action": raw["action"],
            "T_so": raw["info/T_so"][:-1],
            "T_st": raw["info/T_st"][:-1],
            "T_to": raw["info/T_to"][:-1],
            "inhand_se2": raw["info/inhand_se2"][:-1],
        }
        ep = {k: np.ascontiguousarray(v, dtype=EPISODE_KEYS[k]) for k, v in ep.items()}
        if include_tactile_rgb:
            ep["tactile_rgb"] = np.ascontiguousarray(raw["obs/tactile_rgb"][:-1])
        episodes.append(ep)
    return episodes


def pose_trajectories(
    dataset: PathOrId,
    keys: Sequence[str] = ("T_so", "T_st"),
    max_episodes: int | None = None,
    order: Order = None,
    *,
    data_dir: PathOrId | None = None,
    env_id: str | None = None,
    expect: DatasetIdentity | None = None,
    verify: bool | None = None,
) -> list[dict[str, np.ndarray]]:
    """Ground-truth pose trajectories of every episode, the final (assembled) pose included.

    Reads only the requested ``info`` arrays (not the observations), so it is cheap even for
    datasets with raw gel images.

    Args:
        dataset: dataset id or path.
        keys: ``info`` keys to read (``"T_so"``, ``"T_st"``, ``"T_to"``).
        max_episodes, order, data_dir, env_id, expect, verify: as in :func:`load_episodes`
            (the arrays read are verified against their per-array digests and checked for
            plausibility).

    Returns:
        One dict per episode mapping each key to a ``(T + 1, 4, 4)`` float64 array (the pose
        at every observation, the one after the last action last); the dicts are what
        ``TaskManifold.fit(..., frame=...)`` reads.
    """
    import h5py

    bad = [k for k in keys if k not in ("T_so", "T_st", "T_to")]
    if bad:
        raise ValueError(f"unknown pose key(s) {bad}; choose from T_so, T_st, T_to")
    from gromp_envs.data.plausibility import check_plausible, proprio_tolerance, workspace_of

    handle = open_dataset(dataset, data_dir=data_dir, env_id=env_id, expect=expect)
    idx = _order_indices(handle.total_episodes, order, max_episodes)
    per_array, _ = _digests_for(handle, verify)
    if verify and per_array is None:
        raise DatasetError(
            f"{handle.dataset_id} records no per-array digests to verify the poses against "
            "(pass verify=None to accept that)"
        )
    workspace = workspace_of(str(handle.gromp.get("env_id")))
    proprio_tol = proprio_tolerance(handle.gromp)
    out = []
    try:
        with h5py.File(handle.data_path / _H5_NAME, "r") as f:
            for i in idx:
                g = f[f"episode_{i}"]
                T = g["actions"].shape[0]
                raw = {f"info/{k}": g["infos"][k][()] for k in keys}
                for key, arr in raw.items():
                    if arr.shape != (T + 1, 4, 4):
                        raise DatasetError(
                            f"{handle.dataset_id} episode_{i}: {key!r} has shape "
                            f"{arr.shape}, expected {(T + 1, 4, 4)}"
                        )
                _verify_arrays(handle, i, raw, per_array, None, complete=False)
                source = f"{handle.dataset_id} episode_{i}"
                check_plausible(raw, source=source, workspace=workspace, proprio_tol=proprio_tol)
                out.append(
                    {k: np.ascontiguousarray(raw[f"info/{k}"], dtype=np.float64) for k in keys}
                )
    except (OSError, KeyError, RuntimeError) as err:
        raise DatasetError(
            f"{handle.data_path / _H5_NAME} is corrupt or truncated ({type(err).__name__}: {err})"
        ) from None
    return out


def object_pose_trajectories(
    dataset: PathOrId | Sequence[dict[str, np.ndarray]],
    max_episodes: int | None = None,
    order: Order = None,
    *,
    data_dir: PathOrId | None = None,
    env_id: str | None = None,
    include_final: bool = True,
    expect: DatasetIdentity | None = None,
    verify: bool | None = None,
) -> list[np.ndarray]:
    """Object pose trajectories ``T_so`` for ``TaskManifold.fit``.

    Args:
        dataset: dataset id/path, or a list of episode dicts from :func:`load_episodes`.
        max_episodes, order, data_dir, env_id, expect, verify: as in :func:`load_episodes`.
        include_final: append the pose reached after the last action (the assembled pose),
            giving ``T + 1`` poses per episode. Ignored for episode dicts (they hold ``T``).

    Returns:
        List of ``(T, 4, 4)`` (or ``(T + 1, 4, 4)``) float64 arrays, one per episode.
    """
    if isinstance(dataset, Sequence) and not isinstance(dataset, str | bytes):
        eps = list(dataset)
        idx = _order_indices(len(eps), order, max_episodes)
        for i in idx:
            if not isinstance(eps[i], dict) or "T_so" not in eps[i]:
                raise TypeError("episode dicts must hold a 'T_so' array")
        return [np.asarray(eps[i]["T_so"], dtype=np.float64) for i in idx]
    handle = open_dataset(dataset, data_dir=data_dir, env_id=env_id, expect=expect)
    idx = _order_indices(handle.total_episodes, order, max_episodes)
    raws = read_raw_episodes(handle, idx, verify=verify)
    sl = slice(None) if include_final else slice(None, -1)
    out = PoseTrajectories(np.ascontiguousarray(r["info/T_so"][sl], dtype=np.float64) for r in raws)
    ident = handle.identity
    out.metadata = {
        k: v
        for k, v in (
            ("task", ident.task),
            ("env_id", ident.env_id),
            ("dataset_id", handle.dataset_id),
        )
        if v is not None
    }
    return out


class PoseTrajectories(list):
    """The list :func:`object_pose_trajectories` returns for a dataset, with ``metadata``: the
    dataset's task, env id and dataset id. ``TaskManifold.fit`` records them, so that
    :class:`~gromp_policies.wrapper.GrOMPWrapper` refuses the manifold on another task."""

    metadata: dict[str, Any]
