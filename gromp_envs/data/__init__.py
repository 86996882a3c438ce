"""Demonstration and in-hand pose datasets: collection, storage, loading.

Collect with ``python -m gromp_envs.data.collect --task peg --episodes 100`` (see
:mod:`gromp_envs.data.collect`); read with :func:`load_episodes` (Diffusion Policy),
:func:`object_pose_trajectories` (``TaskManifold.fit``) and :func:`load_inhand` (in-hand pose
estimator). Datasets are Minari datasets (HDF5) with ids like ``gromp/peg-insertion/expert-v0``;
the datasets root is ``data_dir`` / ``--data-dir``, else ``$MINARI_DATASETS_PATH``, else
``~/.minari/datasets``.
"""

from typing import Any

from gromp_envs.data.inhand import InhandSummary, collect_inhand, load_inhand, save_inhand
from gromp_envs.data.reader import (
    DatasetHandle,
    load_episodes,
    object_pose_trajectories,
    open_dataset,
    pose_trajectories,
)
from gromp_envs.data.schema import (
    EXPERT_STYLES,
    SCHEMA_VERSION,
    TASKS,
    DatasetError,
    DatasetIdentity,
    DatasetMismatchError,
    TaskInfo,
    get_task,
    resolve_data_dir,
)
from gromp_envs.data.writer import collection_lock

__all__ = [
    "EXPERT_STYLES",
    "SCHEMA_VERSION",
    "TASKS",
    "CollectionSummary",
    "DatasetError",
    "DatasetHandle",
    "DatasetIdentity",
    "DatasetMismatchError",
    "InhandSummary",
    "TaskInfo",
    "attempt_seeds",
    "collect_demos",
    "collect_inhand",
    "collection_lock",
    "get_task",
    "judge_version",
    "load_episodes",
    "load_inhand",
    "make_styled_expert",
    "object_pose_trajectories",
    "open_dataset",
    "physics_digest",
    "pose_trajectories",
    "record_episode",
    "resolve_data_dir",
    "save_inhand",
]

#: Names served lazily from :mod:`gromp_envs.data.collect`, so that
#: ``python -m gromp_envs.data.collect`` does not find its module pre-imported by the package.
_FROM_COLLECT = (
    "CollectionSummary",
    "attempt_seeds",
    "collect_demos",
    "judge_version",
    "make_styled_expert",
    "physics_digest",
    "record_episode",
)


def __getattr__(name: str) -> Any:
    if name in _FROM_COLLECT:
        from gromp_envs.data import collect

        return getattr(collect, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
