"""Dataset schema: task table, array shapes, versions, dataset ids and validation.

Everything here is pure and cheap to import (no h5py, no minari), so readers, writers and
tests share one definition of what a GrOMP demonstration looks like.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from gromp_envs.layout import IMAGE_SHAPE, PROPRIO_SHAPE, SHEAR_SHAPE
from gromp_envs.tasks.registry import TASKS, TaskSpec, get_task  # noqa: F401 (re-exported)

#: Version of the on-disk layout written by :mod:`gromp_envs.data`. Bump it whenever the set
#: of stored keys, their meaning or their alignment changes; readers refuse other versions.
SCHEMA_VERSION = 1

#: Per-step shapes (without the leading time axis) of the observation keys.
OBS_SHAPES: dict[str, tuple[int, ...]] = {
    "proprio": PROPRIO_SHAPE,
    "shear": SHEAR_SHAPE,
    "tactile_rgb": IMAGE_SHAPE,
}
#: Per-step shape of an action (absolute tool pose as pose9).
ACTION_SHAPE: tuple[int, ...] = (9,)
#: Per-step shapes of the ground-truth ``info`` keys stored with every step.
INFO_SHAPES: dict[str, tuple[int, ...]] = {
    "T_so": (4, 4),
    "T_st": (4, 4),
    "T_to": (4, 4),
    "inhand_se2": (3,),
    "is_success": (),
}
#: Keys (and dtypes) of one episode dict returned by :func:`gromp_envs.data.load_episodes`.
EPISODE_KEYS: dict[str, np.dtype] = {
    "proprio": np.dtype(np.float32),
    "shear": np.dtype(np.float32),
    "action": np.dtype(np.float32),
    "T_so": np.dtype(np.float64),
    "T_st": np.dtype(np.float64),
    "T_to": np.dtype(np.float64),
    "inhand_se2": np.dtype(np.float64),
}
EPISODE_SHAPES: dict[str, tuple[int, ...]] = {
    "proprio": OBS_SHAPES["proprio"],
    "shear": OBS_SHAPES["shear"],
    "action": ACTION_SHAPE,
    "T_so": INFO_SHAPES["T_so"],
    "T_st": INFO_SHAPES["T_st"],
    "T_to": INFO_SHAPES["T_to"],
    "inhand_se2": INFO_SHAPES["inhand_se2"],
}

#: Environment variable Minari itself reads for its datasets root.
MINARI_PATH_ENV = "MINARI_DATASETS_PATH"
#: Hidden folder (inside the datasets root) holding unfinished collections. Minari's
#: ``list_local_datasets`` skips hidden folders, so nothing in it is ever listed as a dataset.
PARTIAL_DIRNAME = ".gromp-partial"
#: Hidden folder (inside the datasets root) holding the collection locks.
LOCK_DIRNAME = ".gromp-locks"

_ENV_ID_RE = re.compile(r"^(?P<name>.+)-v(?P<version>\d+)$")


class DatasetError(ValueError):
    """A dataset on disk does not match what this version of ``gromp_envs`` expects.

    Raised for a wrong schema or environment version, wrong array shapes, inconsistent
    episode lengths, missing keys, and for corrupt or truncated files.
    """


class DatasetMismatchError(DatasetError):
    """A dataset is valid but is not the one the caller asked for (see
    :class:`DatasetIdentity`): another task, seed, pool size, tactile mode, expert style, ..."""


#: Expert styles of the scripted demonstrations (``make_expert(env, style=...)``).
EXPERT_STYLES = ("clean", "kinesthetic")


def _canonical(value: Any) -> Any:
    """JSON round trip (tuples become lists, keys sorted on comparison) for comparisons."""
    return json.loads(json.dumps(value, sort_keys=True))


@dataclass(frozen=True)
class DatasetIdentity:
    """What a demonstration dataset *is*: everything that decides its contents.

    Recorded in the ``"gromp"`` metadata block of every dataset written by
    :func:`gromp_envs.data.collect_demos` (:meth:`to_meta`) and read back with
    :meth:`from_meta`. A reader given an expected identity (``open_dataset(..., expect=...)``)
    refuses a dataset whose identity differs in any field the expectation sets; ``None`` in
    an expectation means "any".

    Attributes:
        task: short task name (``"peg"``) or, for unregistered tasks, the env id.
        env_id: Gymnasium id the episodes were recorded on.
        seed: base collection seed (per-attempt seeds derive from it).
        n_episodes: number of episodes (the pool size).
        tactile: tactile pipeline of the env (``"flow"`` or ``"direct"``).
        tactile_rgb: whether the raw gel images were recorded (``obs_tactile_rgb``).
        style: expert style (``"clean"`` or ``"kinesthetic"``).
        judge_version: ``gromp_envs.core.base.JUDGE_VERSION`` of the success test that decided
            which attempts became demonstrations (1 before the gated judge existed).
        expert: expert name and version, e.g. ``"peg-insertion-expert-v1"``.
        env_kwargs: the remaining ``gym.make`` keyword arguments.
        physics_digest: the env's ``unwrapped.physics_digest`` (compiled model, effective
            configuration, gel parameters, judge version and simulation source): it changes
            when the simulation is revised under the same env id. ``None`` for envs without it.
        realism: the realism rung the episodes were recorded at (``"ideal"``, ``"lab"``,
            ``"field"``, ``"lab+"`` when keywords changed a rung; see
            :mod:`gromp_envs.core.realism`); its settings are in the physics digest too.
            ``None`` in datasets written before the ladder existed.
    """

    task: str | None = None
    env_id: str | None = None
    seed: int | None = None
    n_episodes: int | None = None
    tactile: str | None = None
    tactile_rgb: bool | None = None
    style: str | None = None
    judge_version: int | None = None
    expert: str | None = None
    env_kwargs: dict[str, Any] | None = field(default=None, hash=False)
    physics_digest: str | None = None
    realism: str | None = None

    #: Metadata keys (in the ``"gromp"`` block) of the fields, where they differ from the name.
    _META_KEYS: ClassVar[dict[str, str]] = {
        "seed": "base_seed",
        "style": "expert_style",
        "expert": "expert_id",
    }

    def to_meta(self) -> dict[str, Any]:
        """The identity as ``"gromp"`` metadata entries."""
        return {self._META_KEYS.get(f.name, f.name): getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_meta(cls, meta: Mapping[str, Any]) -> DatasetIdentity:
        """The identity recorded in a ``"gromp"`` metadata block (missing entries: ``None``)."""
        values = {f.name: meta.get(cls._META_KEYS.get(f.name, f.name)) for f in fields(cls)}
        if values["n_episodes"] is None and "episode_seeds" in meta:
            values["n_episodes"] = len(meta["episode_seeds"])
        return cls(**values)

    def mismatches(self, found: DatasetIdentity) -> list[str]:
        """Fields set in ``self`` (the expectation) that ``found`` does not match."""
        out = []
        for f in fields(self):
            want = getattr(self, f.name)
            if want is not None and _canonical(want) != _canonical(getattr(found, f.name)):
                out.append(f.name)
        return out

    def describe(self, only: list[str] | None = None) -> str:
        """``task=peg, seed=0, ...`` (all fields, or those in ``only``)."""
        names = only if only is not None else [f.name for f in fields(self)]
        return ", ".join(f"{n}={getattr(self, n)!r}" for n in names)

    def check(self, found: DatasetIdentity, what: str) -> None:
        """Raise :class:`DatasetMismatchError` naming both identities if ``found`` differs.

        Args:
            found: the identity read from the dataset.
            what: how to name the dataset in the message (id and path).
        """
        bad = self.mismatches(found)
        if bad:
            diff = "; ".join(
                f"{n}: expected {getattr(self, n)!r}, found {getattr(found, n)!r}" for n in bad
            )
            raise DatasetMismatchError(
                f"{what} is not the dataset asked for ({diff}). Expected [{self.describe()}], "
                f"found [{found.describe()}]. Remove it or use another data directory."
            )


#: One assembly task (kept name; the spec itself lives in :mod:`gromp_envs.tasks.registry`).
TaskInfo = TaskSpec


#: A Minari dataset id as this package writes it: ``[namespace/]name-v<N>``, ASCII letters,
#: digits, ``-`` and ``_``; the namespace (``/``-separated, no empty part) has >= 2 characters,
#: as Minari's own parser requires.
_DATASET_ID_RE = re.compile(
    r"^(?:(?P<namespace>[-\w][-\w/]*[-\w])/)?(?P<name>[-\w]+?)-v(?P<version>\d+)$", re.ASCII
)


def check_dataset_id(dataset_id: object, what: str = "dataset id") -> str:
    """Validate a Minari dataset id before any work is done; return it.

    The id names a folder *relative to the datasets root*: ``gromp/peg-insertion/expert-v0``.
    Absolute paths, ``.``/``..`` components, empty components, characters outside
    ``[A-Za-z0-9_-]`` and a missing ``-v<N>`` version suffix are refused (Minari itself would
    only fail after the whole collection, and an absolute id would write outside the root).

    Args:
        dataset_id: the id to check.
        what: how to name it in the message (e.g. ``"--dataset-id"``).

    Raises:
        ValueError: naming ``what``, the id and the rule it breaks.
    """
    if not isinstance(dataset_id, str):
        raise ValueError(f"{what} must be a string, got {type(dataset_id).__name__}")
    if dataset_id.startswith(("/", "~")) or Path(dataset_id).is_absolute():
        raise ValueError(
            f"{what} {dataset_id!r} is a path; a dataset id is relative to the datasets root "
            "(e.g. gromp/peg-insertion/expert-v0; choose the root with --data-dir)"
        )
    parts = dataset_id.split("/")
    if any(p in ("", ".", "..") for p in parts):
        raise ValueError(
            f"{what} {dataset_id!r} has an empty, '.' or '..' component (ids stay inside the "
            "datasets root)"
        )
    if _DATASET_ID_RE.fullmatch(dataset_id) is None:
        if re.search(r"-v\d+$", dataset_id) is None:
            reason = "has no '-v<N>' version suffix (e.g. gromp/peg-insertion/expert-v0)"
        else:
            reason = (
                "must look like [namespace/]name-v<N> with letters, digits, '-' and '_' "
                "(a namespace of at least two characters)"
            )
        raise ValueError(f"{what} {dataset_id!r} {reason}")
    return dataset_id


def split_env_id(env_id: str) -> tuple[str, int]:
    """``"gromp_envs/PegInsertion-v1"`` -> ``("gromp_envs/PegInsertion", 0)``."""
    m = _ENV_ID_RE.match(env_id)
    if m is None:
        raise ValueError(f"environment id {env_id!r} has no '-vN' version suffix")
    return m.group("name"), int(m.group("version"))


def resolve_data_dir(data_dir: str | os.PathLike[str] | None = None) -> Path:
    """Datasets root: ``data_dir`` if given, else ``$MINARI_DATASETS_PATH``, else Minari's
    default ``~/.minari/datasets``.

    Using Minari's own rule means ``minari.load_dataset(dataset_id)`` finds what
    ``python -m gromp_envs.data.collect`` wrote. Inside the repository, pass
    ``--data-dir datasets`` (gitignored) to keep everything local.
    """
    if data_dir is not None:
        return Path(data_dir).expanduser().resolve()
    env = os.environ.get(MINARI_PATH_ENV)
    if env:
        return Path(env).expanduser().resolve()
    return (Path.home() / ".minari" / "datasets").resolve()


def check_episode_arrays(
    arrays: Mapping[str, np.ndarray], *, source: str = "episode", tactile_rgb: bool | None = None
) -> int:
    """Validate one episode in the stored (Minari-aligned) layout; return its length ``T``.

    The stored layout has ``T + 1`` observations and infos (the reset one first) and ``T``
    actions, rewards, terminations and truncations. Keys are ``obs/<key>``, ``info/<key>``,
    ``action``, ``reward``, ``terminated``, ``truncated``.

    Raises:
        DatasetError: naming the first missing key, wrong shape or length mismatch.
    """
    if "action" not in arrays:
        raise DatasetError(f"{source}: missing 'action'")
    action = np.asarray(arrays["action"])
    if action.ndim != 2 or action.shape[1:] != ACTION_SHAPE:
        raise DatasetError(
            f"{source}: 'action' has shape {action.shape}, expected (T, {ACTION_SHAPE[0]})"
        )
    T = action.shape[0]
    if T < 1:
        raise DatasetError(f"{source}: episode has no steps")
    for key in ("reward", "terminated", "truncated"):
        if key not in arrays:
            raise DatasetError(f"{source}: missing {key!r}")
        if np.shape(arrays[key]) != (T,):
            raise DatasetError(
                f"{source}: {key!r} has shape {np.shape(arrays[key])}, expected ({T},)"
            )
    obs_keys = ["proprio", "shear"]
    if tactile_rgb:
        obs_keys.append("tactile_rgb")
    checks = [(f"obs/{k}", OBS_SHAPES[k]) for k in obs_keys]
    checks += [(f"info/{k}", shape) for k, shape in INFO_SHAPES.items()]
    for key, shape in checks:
        if key not in arrays:
            raise DatasetError(f"{source}: missing {key!r}")
        got = np.shape(arrays[key])
        if got != (T + 1, *shape):
            raise DatasetError(
                f"{source}: {key!r} has shape {got}, expected {(T + 1, *shape)} "
                f"(T + 1 = {T + 1} entries for an episode of {T} steps)"
            )
    if tactile_rgb and np.asarray(arrays["obs/tactile_rgb"]).dtype != np.uint8:
        raise DatasetError(f"{source}: 'obs/tactile_rgb' must be uint8")
    return T
