"""The steps of the sweep, each a thin call into the project's packages.

Data (collected once per task and datasets root, identity-checked on every read):

- :func:`ensure_demos`: the task's pool of expert demonstrations, a Minari dataset whose id
  names everything that decides its contents (task, expert style, tactile mode, raw gel images
  or not, seed and pool size), collected under a file lock;
- :func:`ensure_inhand`: the task's tactile in-hand pose dataset (``collect_inhand``);
- :func:`ensure_estimator`: the tactile in-hand pose estimator trained on it (``train_ihp``),
  cached by the digest of its dataset and its training configuration.

Learning and acting:

- :func:`train_policy`: the Diffusion Policy baseline (``gromp_policies.diffusion``);
- :func:`run_trial`: one trial of one arm (policy, policy through ``GrOMPWrapper``, the hold
  control or the scripted expert), judged by ``env.unwrapped.check_success()`` after the
  policy horizon.

Size: the sweep's job graph: every job (demos, in-hand data, IHP, DP, manifold, trials) and the
identities that key its cache.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .config import TASK_ENV_IDS, ArmSpec, SweepConfig, resolve_arm

#: Steps of a rollout trace kept for the report (every step up to this many).
TRACE_MAX_STEPS = 512
#: Torch CPU threads per sweep worker (workers run in parallel, one per core).
WORKER_THREADS = 1
#: Manifold dimensions (bandit arms) ``0..6``.
N_DIMS = 7

#: ``reporter(stage, n=None, total=None, **postfix)``: progress of a long step.
Reporter = Callable[..., None]


def quiet_reporter(
    stage: str, n: int | None = None, total: int | None = None, **postfix: Any
) -> None:
    """A reporter that reports nothing."""


def _key_words(key: int | str) -> list[int]:
    """Entropy words of one ``derive_seed`` key: an int as itself, a string as the four 32-bit
    words of its SHA-256 digest (the whole string counts, so ``"gromp"`` and ``"gromp-oracle"``
    differ), behind a marker word that keeps strings and ints apart."""
    if isinstance(key, str):
        digest = hashlib.sha256(key.encode("utf-8")).digest()
        return [0x5354] + [int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4)]
    if isinstance(key, bool) or int(key) < 0:
        raise ValueError(f"derive_seed keys must be non-negative ints or strings, got {key!r}")
    return [0x494E, int(key)]


def derive_seed(config: SweepConfig, *keys: int | str) -> int:
    """A 32-bit seed derived from the master seed and ``keys`` (stable across runs and machines).

    Every key counts in full: distinct key tuples give independent streams (``derive_seed(c,
    "bandit", "peg", 0, "gromp")`` and ``(..., "gromp-oracle")`` differ).
    """
    words = [int(config.seed)]
    for k in keys:
        words.extend(_key_words(k))
    return int(np.random.SeedSequence(words).generate_state(1)[0])


def _root(data_dir: str | os.PathLike) -> Path:
    from gromp_envs.data import resolve_data_dir

    return resolve_data_dir(data_dir)


def file_digest(path: str | os.PathLike, exclude: tuple[str, ...] = ()) -> str:
    """SHA-256 of a file, or of every file of a directory (relative names and bytes) except
    those named in ``exclude``."""
    p = Path(path)
    h = hashlib.sha256()
    files = sorted(q for q in p.rglob("*") if q.is_file()) if p.is_dir() else [p]
    files = [q for q in files if q.name not in exclude]
    for q in files:
        h.update(str(q.relative_to(p) if p.is_dir() else q.name).encode() + b"\0")
        with q.open("rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


# --------------------------------------------------------------------------------- demos


def demos_need_tactile_rgb(config: SweepConfig) -> bool:
    """Whether the demonstrations must carry raw gel images (a DP that reads the in-hand
    pose estimate is trained on the estimator run over the demonstrations' own frames)."""
    return config.dp_inhand == "ihp"


def realism_kwargs(config: SweepConfig) -> dict[str, Any]:
    """The ``gym.make`` keyword of the sweep's realism rung (none at ``"ideal"``, the default,
    so that ideal envs are made exactly as before the ladder existed)."""
    return {} if config.realism == "ideal" else {"realism": config.realism}


def _demo_env_kwargs(config: SweepConfig) -> dict[str, Any]:
    kwargs: dict[str, Any] = {"tactile": config.tactile, **realism_kwargs(config)}
    if demos_need_tactile_rgb(config):
        kwargs["obs_tactile_rgb"] = True
    return kwargs


@functools.lru_cache(maxsize=16)
def _physics_digest(env_id: str, kwargs_json: str) -> str | None:
    import gymnasium as gym

    import gromp_envs  # noqa: F401
    from gromp_envs.data import physics_digest

    env = gym.make(env_id, **json.loads(kwargs_json))
    try:
        return physics_digest(env)
    finally:
        env.close()


def physics_digest_for(task: str, kwargs: dict[str, Any]) -> str:
    """``env.unwrapped.physics_digest`` of ``task``'s env made with ``kwargs`` (cached)."""
    digest = _physics_digest(TASK_ENV_IDS[task], json.dumps(kwargs, sort_keys=True))
    if digest is None:
        raise ValueError(f"{TASK_ENV_IDS[task]} has no physics_digest")
    return digest


def demo_identity(task: str, config: SweepConfig):
    """The :class:`~gromp_envs.data.DatasetIdentity` the sweep requires of ``task``'s pool."""
    from gromp_envs.data import DatasetIdentity, judge_version

    kwargs = _demo_env_kwargs(config)
    return DatasetIdentity(
        task=task,
        env_id=TASK_ENV_IDS[task],
        seed=config.seed,
        n_episodes=config.demo_pool,
        tactile=config.tactile,
        tactile_rgb=demos_need_tactile_rgb(config),
        style=config.demo_style,
        judge_version=judge_version(),
        env_kwargs=kwargs,
        physics_digest=physics_digest_for(task, kwargs),
        realism=config.realism,
    )


def demo_dataset_id(task: str, config: SweepConfig) -> str:
    """Minari id of the sweep's demonstration pool of ``task``.

    Everything that decides the contents is in the id: expert style, tactile mode, raw gel
    images, seed, pool size, the judge version that decided which attempts became
    demonstrations and the env's physics digest (model, configuration, gel and simulation
    source, which can change under the same env id). Sweeps with other settings or another
    revision of the envs never share (let alone overwrite) a dataset; the metadata records the
    same identity and is checked on every read. The same seed makes a smaller pool the prefix
    of a larger one, but the sweep does not rely on it.
    """
    from gromp_envs.data import get_task, judge_version

    rgb = "-rgb" if demos_need_tactile_rgb(config) else ""
    digest = physics_digest_for(task, _demo_env_kwargs(config))[:8]
    return (
        f"gromp/{get_task(task).slug}/sweep-{config.demo_style}-{config.tactile}{rgb}"
        f"-s{config.seed}-n{config.demo_pool}-j{judge_version()}-p{digest}-v0"
    )


@dataclass(frozen=True)
class DemoPool:
    """A task's demonstration pool as the sweep uses it.

    Attributes:
        dataset_id, path, digest: the Minari dataset and the digest of its episodes.
        episodes: the episode dicts of :func:`gromp_envs.data.load_episodes` (Diffusion
            Policy training).
        trajectories: per episode ``{"T_so", "T_st"}`` pose arrays *with* the final
            (assembled) pose (``TaskManifold.fit``).
    """

    dataset_id: str
    path: str
    digest: str
    episodes: tuple[dict[str, np.ndarray], ...] = field(repr=False)
    trajectories: tuple[dict[str, np.ndarray], ...] = field(repr=False, default=())

    def record(self) -> dict[str, Any]:
        """What results record about the pool (id, path, digest, size)."""
        return {
            "dataset_id": self.dataset_id,
            "path": self.path,
            "digest": self.digest,
            "episodes": len(self.episodes),
        }


def _open_pool(task: str, config: SweepConfig, root: Path):
    from gromp_envs.data import open_dataset

    return open_dataset(
        demo_dataset_id(task, config), data_dir=root, expect=demo_identity(task, config)
    )


@functools.lru_cache(maxsize=4)
def _read_pool(path: str, digest: str, tactile_rgb: bool) -> tuple[tuple, tuple]:
    from gromp_envs.data import load_episodes, pose_trajectories

    episodes = tuple(load_episodes(path, include_tactile_rgb=tactile_rgb))
    return episodes, tuple(pose_trajectories(path, ("T_so", "T_st")))


def ensure_demos(
    task: str,
    config: SweepConfig,
    data_dir: str | os.PathLike,
    *,
    expect_digest: str | None = None,
    reporter: Reporter = quiet_reporter,
) -> DemoPool:
    """``task``'s pool of ``config.demo_pool`` expert demonstrations, collected if absent.

    The check and the collection run under the dataset's collection lock, so concurrent
    sweeps (processes, Ray workers, machines sharing ``data_dir``) collect it once.

    Args:
        task: short task name.
        config: the sweep (pool size, seed, tactile mode, expert style).
        data_dir: datasets root.
        expect_digest: refuse the pool unless its episodes have this digest (the one this
            sweep's results were computed on).
        reporter: progress reporter.

    Raises:
        DatasetMismatchError: a dataset under the pool's id that is another one (names both).
        ValueError: the pool's digest is not ``expect_digest``.
    """
    from gromp_envs.data import collect_demos, collection_lock

    root = _root(data_dir)
    dataset_id = demo_dataset_id(task, config)
    identity = demo_identity(task, config)
    with collection_lock(root, dataset_id, announce=False):
        if not (root / dataset_id).exists():
            reporter(f"collect {config.demo_pool} demos")
            collect_demos(
                task,
                config.demo_pool,
                config.seed,
                data_dir=root,
                dataset_id=dataset_id,
                tactile_rgb=bool(identity.tactile_rgb),
                style=config.demo_style,
                resume=True,  # an interrupted collection continues where it stopped
                env_kwargs={"tactile": config.tactile, **realism_kwargs(config)},
                progress=False,
            )
        handle = _open_pool(task, config, root)
    digest = handle.pool_digest()
    if digest is None:
        raise ValueError(f"{dataset_id} at {handle.data_path.parent} records no episode digests")
    if expect_digest is not None and digest != expect_digest:
        raise ValueError(
            f"the demonstrations {dataset_id} at {handle.data_path.parent} changed since this "
            f"sweep used them (digest {digest[:12]} != {expect_digest[:12]}); use another --out"
        )
    episodes, trajectories = _read_pool(str(handle.data_path), digest, bool(identity.tactile_rgb))
    return DemoPool(dataset_id, str(handle.data_path.parent), digest, episodes, trajectories)


def load_demos(task: str, config: SweepConfig, data_dir: str | os.PathLike) -> list[dict]:
    """The task's pool of ``config.demo_pool`` expert demonstrations (collected on first use)."""
    return list(ensure_demos(task, config, data_dir).episodes)


# ------------------------------------------------------------------------ in-hand estimator


def inhand_env_kwargs(config: SweepConfig) -> dict[str, Any]:
    """``gym.make`` keywords of the in-hand collection env (``collect_inhand`` forces the gel
    images on)."""
    return {"tactile": config.tactile, "obs_tactile_rgb": True, **realism_kwargs(config)}


def inhand_path(task: str, config: SweepConfig, data_dir: str | os.PathLike) -> Path:
    """File of the sweep's in-hand pose dataset of ``task`` (tactile mode, seed, number of
    sessions and the physics digest of the env it is recorded in, see :func:`demo_dataset_id`,
    in the name)."""
    from gromp_envs.data import get_task

    digest = physics_digest_for(task, inhand_env_kwargs(config))
    name = (
        f"sweep-{get_task(task).slug}-{config.tactile}-s{config.seed}-n{config.ihp_sessions}"
        f"-p{digest[:8]}-v0.npz"
    )
    return _root(data_dir) / "gromp" / "inhand" / name


def _inhand_record_path(path: Path) -> Path:
    return path.with_name(path.name + ".identity.json")


def _inhand_identity(
    task: str, config: SweepConfig, n: int | None = None, base_seed: int | None = None
) -> dict[str, Any]:
    """What the sweep requires of one of ``task``'s in-hand frame files: the handling sessions
    by default, or ``n`` rollouts from ``base_seed``."""
    return {
        "env_ids": [TASK_ENV_IDS[task]],
        "base_seed": config.seed if base_seed is None else int(base_seed),
        "sessions": config.ihp_sessions if n is None else int(n),
        "tactile": config.tactile,
        "physics_digest": physics_digest_for(task, inhand_env_kwargs(config)),
    }


def _check_inhand_meta(
    path: Path, task: str, config: SweepConfig, want: dict[str, Any] | None = None
) -> None:
    """Refuse an in-hand frame file that is not the one ``config`` asks for (``want``: its
    :func:`_inhand_identity`, the handling sessions' by default). The physics digest comes from
    the file's metadata when ``collect_inhand`` records it, else from the identity record the
    sweep writes next to the files it collected."""
    from gromp_envs.data import DatasetMismatchError, load_inhand

    _images, _se2, meta = load_inhand(path)
    record = _inhand_record_path(path)
    digest = meta.get("physics_digest")
    if digest is None and record.exists():
        digest = json.loads(record.read_text()).get("physics_digest")
    found = {
        "env_ids": meta.get("env_ids"),
        "base_seed": meta.get("base_seed"),
        "sessions": len(meta.get("session_seeds", [])),
        "tactile": (meta.get("env_kwargs") or {}).get("tactile"),
        "physics_digest": digest,
    }
    want = _inhand_identity(task, config) if want is None else want
    if found != want:
        bad = "; ".join(
            f"{k}: expected {want[k]!r}, found {found[k]!r}" for k in want if found[k] != want[k]
        )
        raise DatasetMismatchError(
            f"in-hand dataset {path} is not the one asked for ({bad}); remove it or use "
            "another data directory"
        )


def ensure_inhand(
    task: str,
    config: SweepConfig,
    data_dir: str | os.PathLike,
    *,
    reporter: Reporter = quiet_reporter,
) -> Path:
    """``task``'s in-hand pose dataset (``config.ihp_sessions`` handling sessions), collected
    under its lock if absent (with an identity record naming the env's physics digest) and
    checked (env, seed, sessions, tactile mode, physics digest) when present."""
    from gromp_envs.atomic_files import atomic_write_json
    from gromp_envs.data import collect_inhand, collection_lock

    path = inhand_path(task, config, data_dir)
    with collection_lock(_root(data_dir), str(path.relative_to(_root(data_dir))), announce=False):
        if not path.exists():
            reporter(f"collect {config.ihp_sessions} in-hand sessions")
            collect_inhand(
                task,
                config.ihp_sessions,
                config.seed,
                data_dir=_root(data_dir),
                path=path,
                resume=True,
                env_kwargs={"tactile": config.tactile, **realism_kwargs(config)},
                progress=False,
            )
            atomic_write_json(_inhand_record_path(path), _inhand_identity(task, config), 0o644)
    _check_inhand_meta(path, task, config)
    return path


#: Rollout kinds (of :mod:`gromp_policies.inhand.rollouts`) the sweep adds to the estimator's
#: training frames, ``config.ihp_rollouts`` of each: the scripted expert, its kinesthetic
#: style (presses until the grasp slips) and the expert with a controller's command errors
#: (wrong in-hand pose, jitter, shoves). The policy kinds of ``benchmarks.inhand_eval`` are
#: left out: they would need a Diffusion Policy before the estimator it reads.
IHP_ROLLOUT_KINDS = ("expert", "kinesthetic", "expert-noisy")


def inhand_rollouts_seed(config: SweepConfig, task: str, kind: str) -> int:
    """Base seed of the sweep's in-hand rollouts of ``kind``: a stream of its own, apart from
    the demonstrations (``config.seed``) and the trials (:func:`derive_seed` of ``"trial"``)."""
    return derive_seed(config, "ihp-rollouts", task, kind) % (2**31)


def ensure_inhand_rollouts(
    task: str,
    config: SweepConfig,
    data_dir: str | os.PathLike,
    *,
    reporter: Reporter = quiet_reporter,
) -> list[Path]:
    """The frame files of ``config.ihp_rollouts`` rollouts of each :data:`IHP_ROLLOUT_KINDS`
    on ``task`` (every frame, labelled with the simulator's in-hand pose), recorded at the
    sweep's tactile mode and realism rung if absent and identity-checked when present."""
    if config.ihp_rollouts == 0:
        return []
    from gromp_envs.atomic_files import atomic_write_json
    from gromp_envs.data import collect_inhand, collection_lock, get_task
    from gromp_policies.inhand.rollouts import expert_factory

    digest = physics_digest_for(task, inhand_env_kwargs(config))
    root = _root(data_dir)
    paths = []
    for kind in IHP_ROLLOUT_KINDS:
        seed = inhand_rollouts_seed(config, task, kind)
        name = (
            f"sweep-{get_task(task).slug}-{config.tactile}-{kind}-s{seed}-n{config.ihp_rollouts}"
            f"-p{digest[:8]}-v0.npz"
        )
        path = root / "gromp" / "inhand" / name
        want = _inhand_identity(task, config, config.ihp_rollouts, seed)
        with collection_lock(root, str(path.relative_to(root)), announce=False):
            if not path.exists():
                reporter(f"record {config.ihp_rollouts} {kind} rollouts for the estimator")
                collect_inhand(
                    task,
                    config.ihp_rollouts,
                    seed,
                    data_dir=root,
                    path=path,
                    resume=True,
                    env_kwargs={"tactile": config.tactile, **realism_kwargs(config)},
                    handler_factory=expert_factory(kind),
                    progress=False,
                    keep_all=True,
                    kind=kind,
                )
                atomic_write_json(_inhand_record_path(path), want, 0o644)
        _check_inhand_meta(path, task, config, want)
        paths.append(path)
    return paths


def ihp_config(task: str, config: SweepConfig):
    """The estimator's training configuration: the package's defaults with the task's options
    (:meth:`gromp_envs.tasks.registry.TaskSpec.inhand_options`, e.g. the nut's spin), the
    sweep's epochs and a seed derived from the sweep's, one thread."""
    from gromp_envs.data import get_task
    from gromp_policies.inhand import IHPConfig

    return IHPConfig(
        epochs=config.ihp_epochs,
        seed=derive_seed(config, "ihp", task) % (2**31),
        num_threads=WORKER_THREADS,
        **get_task(task).inhand_options(),
    )


#: File of a cached estimator's folder recording what it was trained on.
_ESTIMATOR_MANIFEST = "sweep-estimator.json"


@dataclass(frozen=True)
class EstimatorRecord:
    """Where an estimator came from: its directory, digest and held-out errors."""

    path: str
    digest: str
    dataset: str | None
    dataset_digest: str | None
    metrics: dict[str, float]

    def record(self) -> dict[str, Any]:
        return dict(self.__dict__)


def ensure_estimator(
    task: str,
    config: SweepConfig,
    data_dir: str | os.PathLike,
    *,
    reporter: Reporter = quiet_reporter,
) -> EstimatorRecord:
    """The tactile in-hand pose estimator the ``ihp`` arms of ``task`` use.

    ``config.ihp_dir`` if set; otherwise one trained with :func:`train_ihp` on the task's
    in-hand dataset (:func:`ensure_inhand`), cached under ``<data_dir>/gromp/ihp/`` in a folder
    named by the digest of the dataset and of the training configuration (so a changed
    dataset or configuration never reuses a stale estimator).
    """
    if config.ihp_dir:
        path = Path(config.ihp_dir)
        digest = file_digest(path, exclude=(_ESTIMATOR_MANIFEST,))
        return EstimatorRecord(str(path), digest, None, None, {})
    from gromp_envs.data import collection_lock

    dataset = ensure_inhand(task, config, data_dir, reporter=reporter)
    rollouts = ensure_inhand_rollouts(task, config, data_dir, reporter=reporter)
    dataset_digest = file_digest(dataset)
    if rollouts:
        dataset_digest = hashlib.sha256(
            "".join([dataset_digest, *(file_digest(p) for p in rollouts)]).encode()
        ).hexdigest()
    ihp = ihp_config(task, config)
    key = hashlib.sha256(
        json.dumps(
            {"dataset": dataset_digest, "config": _jsonable(ihp), "T_nominal": "auto"},
            sort_keys=True,
        ).encode()
    ).hexdigest()[:16]
    root = _root(data_dir)
    target = root / "gromp" / "ihp" / f"{dataset.stem}-{key}"
    with collection_lock(root, str(target.relative_to(root)), announce=False):
        if not (target / _ESTIMATOR_MANIFEST).exists():
            from gromp_policies.inhand import train_ihp
            from gromp_policies.inhand.rollouts import load_frames

            from .inhand_eval import restrict_to_range

            reporter(f"train in-hand estimator ({config.ihp_epochs} epochs)")
            tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent.parent))
            try:
                frames = restrict_to_range(load_frames([dataset, *rollouts]), task)
                result = train_ihp(frames, ihp, tmp / "ihp", progress=False)
                manifest = {
                    "dataset": str(dataset),
                    "rollouts": [str(p) for p in rollouts],
                    "dataset_digest": dataset_digest,
                    "config": _jsonable(ihp),
                    "metrics": {k: float(v) for k, v in result.metrics.items()},
                }
                (tmp / "ihp" / _ESTIMATOR_MANIFEST).write_text(json.dumps(manifest, indent=1))
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(tmp / "ihp", target)
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
    manifest = json.loads((target / _ESTIMATOR_MANIFEST).read_text())
    if manifest.get("dataset_digest") != dataset_digest:
        raise ValueError(f"estimator cache {target} was trained on other data; remove it")
    return EstimatorRecord(
        str(target),
        file_digest(target, exclude=(_ESTIMATOR_MANIFEST,)),
        str(dataset),
        dataset_digest,
        manifest["metrics"],
    )


def _jsonable(obj: Any) -> Any:
    import dataclasses

    d = dataclasses.asdict(obj) if dataclasses.is_dataclass(obj) else obj
    return json.loads(json.dumps(d, default=str))


@functools.lru_cache(maxsize=2)
def _estimator(path: str, digest: str):
    from gromp_policies.inhand import InHandPoseEstimator

    found = file_digest(path, exclude=(_ESTIMATOR_MANIFEST,))
    if found != digest:
        raise ValueError(
            f"the in-hand estimator at {path} changed since this sweep used it (digest "
            f"{found[:12]} != {digest[:12]}); use another --out"
        )
    return InHandPoseEstimator.load(path)


def estimator_for(
    record: dict[str, Any], task: str, config: SweepConfig, data_dir: str | os.PathLike
):
    """The estimator of a job's input ``record`` (an :class:`EstimatorRecord` as a dict).

    A worker without the driver's disk (a remote Ray node) builds it with
    :func:`ensure_estimator` and must arrive at the same digest.
    """
    rec = EstimatorRecord(**record)
    if not Path(rec.path).exists():
        rebuilt = ensure_estimator(task, config, data_dir)
        if rebuilt.digest != rec.digest:
            raise ValueError(
                f"the in-hand estimator rebuilt on this worker ({rebuilt.digest[:12]}) differs "
                f"from the driver's ({rec.digest[:12]})"
            )
        rec = rebuilt
    estimator = load_estimator(rec)
    if isinstance(getattr(estimator, "metadata", None), dict):
        estimator.metadata.setdefault("task", task)  # GrOMPWrapper refuses another task's
    return estimator


def load_estimator(record: EstimatorRecord | SweepConfig | str):
    """The estimator of an :class:`EstimatorRecord` (loaded once per process), or
    ``"oracle"`` for a configuration whose ``gromp`` arm runs on the oracle (legacy use)."""
    if isinstance(record, SweepConfig):
        if record.inhand == "oracle":
            return "oracle"
        if not record.ihp_dir:
            raise ValueError("load_estimator(config) needs config.ihp_dir; use ensure_estimator")
        record = EstimatorRecord(
            record.ihp_dir,
            file_digest(record.ihp_dir, exclude=(_ESTIMATOR_MANIFEST,)),
            None,
            None,
            {},
        )
    if isinstance(record, str):
        digest = file_digest(record, exclude=(_ESTIMATOR_MANIFEST,))
        record = EstimatorRecord(record, digest, None, None, {})
    return _estimator(record.path, record.digest)


# ------------------------------------------------------------------------ diffusion policy


def diffusion_config(config: SweepConfig, seed: int, progress: bool = False):
    """The :class:`DiffusionConfig` of the sweep's preset (CPU fallback for CUDA presets),
    with the sweep's in-hand input (``config.dp_inhand``) when it is not ``"none"``, its pose
    frame (``config.dp_frame``) and the
    sweep's executed actions per prediction (``config.actions_per_prediction``).

    Raises:
        ValueError: ``dp_inhand`` set but this ``gromp_policies.diffusion`` has no
            ``PolicyConfig.inhand_input``.
    """
    import dataclasses

    import torch

    from gromp_policies.diffusion import DiffusionConfig

    cfg = DiffusionConfig.preset(
        config.dp_profile,
        seed=seed,
        num_steps=config.dp_train_steps,
        progress=progress,
        num_threads=WORKER_THREADS,
    )
    if cfg.train.device.startswith("cuda") and not torch.cuda.is_available():
        cfg = cfg.with_train(device="cpu")
    preset_inhand = getattr(cfg.policy, "inhand_input", "none")
    if config.dp_inhand != preset_inhand:
        if not hasattr(cfg.policy, "inhand_input"):
            raise ValueError(
                f"dp_inhand={config.dp_inhand!r} needs PolicyConfig.inhand_input, which this "
                "installation's gromp_policies.diffusion does not have"
            )
        cfg = cfg.replace(policy=dataclasses.replace(cfg.policy, inhand_input=config.dp_inhand))
    dp_frame = config.dp_frame
    if dp_frame != getattr(cfg.policy, "action_frame", "tool"):
        if not hasattr(cfg.policy, "action_frame"):
            raise ValueError(
                f"dp_frame={dp_frame!r} needs PolicyConfig.action_frame, which this "
                "installation's gromp_policies.diffusion does not have"
            )
        cfg = cfg.with_policy(action_frame=dp_frame)
    if cfg.policy.n_action_steps != config.actions_per_prediction:  # the sweep's H_e rules
        cfg = cfg.with_policy(n_action_steps=config.actions_per_prediction)
    return cfg


def train_policy(
    episodes: list[dict],
    config: SweepConfig,
    seed: int,
    *,
    reporter: Reporter = quiet_reporter,
    estimator: Any = None,
):
    """Train the Diffusion Policy baseline of the configured preset on ``episodes``.

    A thin call into :func:`gromp_policies.diffusion.train_policy` with the preset's
    configuration (:func:`diffusion_config`); ``reporter`` gets the step and the training
    loss. With ``config.dp_inhand == "ihp"`` the estimator is passed as ``inhand=`` (its
    estimates over the demonstrations' gel images are training inputs, and it is attached to
    the policy). Cells run in parallel worker processes, so each trains on one CPU thread
    (which also makes a cell's numbers independent of the backend it ran on).
    """
    from gromp_policies.diffusion import train_policy as train

    cfg = diffusion_config(config, seed)
    total = cfg.train.num_steps
    every = max(1, total // 200)

    def callback(step: int, metrics: dict[str, float]) -> None:
        if step % every == 0 or step == total:
            reporter("train dp", step, total, loss=float(metrics.get("train_loss", np.nan)))

    if config.dp_inhand == "ihp":
        if estimator is None:
            raise ValueError("dp_inhand='ihp' trains on the in-hand estimator: pass estimator")
        return train(episodes, cfg, callback=callback, inhand=estimator)
    return train(episodes, cfg, callback=callback)


def attach_estimator(policy: Any, estimator: Any) -> None:
    """Give a policy that reads the in-hand pose estimate its estimator (``set_inhand``); the
    same instance drives the GrOMP wrapper of the trial, so the two share its filter."""
    if estimator is None:
        raise ValueError("the Diffusion Policy reads the in-hand estimate: pass estimator")
    policy.set_inhand(estimator)


# ------------------------------------------------------------------------------- rollouts


@dataclass
class TrialOutcome:
    """What one trial produced."""

    success: bool
    steps: int
    dim: int | None
    residual: np.ndarray  # (steps,) off-manifold residual of T_so at ``dim`` (if known)
    residual_by_dim: np.ndarray = field(default_factory=lambda: np.zeros((0, N_DIMS)))
    raw_action: list = field(default_factory=list)
    projected_action: list = field(default_factory=list)
    object_position: list = field(default_factory=list)

    def residual_at(self, dim: int) -> np.ndarray:
        """Off-manifold residual of the object pose over the trial, at dimension ``dim``."""
        return self.residual_by_dim[:, dim] if self.residual_by_dim.size else np.zeros(0)

    def trace(self) -> dict[str, Any]:
        """A JSON-serialisable trace for the report's plots."""
        n = TRACE_MAX_STEPS
        return {
            "dim": self.dim,
            "residual": self.residual[:n].tolist(),
            "residual_by_dim": self.residual_by_dim[:n].tolist(),
            "raw_action": np.asarray(self.raw_action[:n]).tolist(),
            "projected_action": np.asarray(self.projected_action[:n]).tolist(),
            "object_position": np.asarray(self.object_position[:n]).tolist(),
        }


def make_env(
    task: str, config: SweepConfig, tactile_rgb: bool | None = None, render_mode: str | None = None
):
    """The task's env as the sweep evaluates it (policy horizon as the time limit).

    ``tactile_rgb`` (default: whether some arm needs the estimator) adds the raw gel images;
    ``render_mode="rgb_array"`` renders frames (videos; the physics is the same).
    """
    import gymnasium as gym

    import gromp_envs  # noqa: F401  (registers the envs)

    if tactile_rgb is None:
        tactile_rgb = config.needs_estimator or demos_need_tactile_rgb(config)
    return gym.make(
        TASK_ENV_IDS[task],
        tactile=config.tactile,
        obs_tactile_rgb=bool(tactile_rgb),
        max_episode_steps=config.max_episode_steps,
        render_mode=render_mode,
        **realism_kwargs(config),
    )


class HoldPolicy:
    """The ``hold`` control: commands the tool pose of the reset (the env's reset target)
    at every step, so the hand keeps its handoff pose."""

    def __init__(self, env) -> None:
        self.env = env
        self._action: np.ndarray | None = None

    def reset(self) -> None:
        from gromp_policies.lie import matrix_to_pose9

        self._action = matrix_to_pose9(self.env.unwrapped.target_pose).astype(np.float32)

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        if self._action is None:
            raise RuntimeError("HoldPolicy.reset() must follow env.reset()")
        return self._action.copy(), state


def wrapper_options(arm: ArmSpec, config: SweepConfig) -> dict[str, Any]:
    """``GrOMPWrapper`` keywords of a GrOMP arm: the paper reads the in-hand pose at every step
    and never gates; the default GrOMP holds it over each executed chunk
    (``actions_per_prediction`` steps, as the Diffusion Policy holds its observation) and gates
    the directions the estimator reports as unresolved."""
    from gromp_policies.wrapper import DEFAULT_STD_GATE

    if arm.paper:
        return {"inhand_every": 1, "std_gate": None}
    return {"inhand_every": config.actions_per_prediction, "std_gate": DEFAULT_STD_GATE}


def expert_seed(seed: int) -> int:
    """Seed of the scripted expert in the trial with env seed ``seed``."""
    return int(np.random.SeedSequence([int(seed), 0x6578]).generate_state(1)[0])


def run_trial(
    task: str,
    arm: ArmSpec | str,
    config: SweepConfig,
    seed: int,
    *,
    policy: Any = None,
    manifold: Any = None,
    dim: int | None = None,
    estimator: Any = None,
    score_manifold: Any = None,
    video: str | os.PathLike | None = None,
) -> TrialOutcome:
    """Run one trial of ``arm`` from the env reset with ``seed`` and judge it as the paper does.

    Args:
        task: short task name.
        arm: the arm (or its name under ``config``).
        config: the sweep.
        seed: env reset seed, shared by every arm of the trial; also seeds torch (the
            diffusion noise), so the policy arms start from the same noise.
        policy: the cell's Diffusion Policy (policy arms).
        manifold: the task manifold GrOMP arms project onto.
        score_manifold: the manifold the object pose ``T_so`` is scored against at every
            step and dimension (``residual_by_dim``); default ``manifold``.
        dim: manifold dimension of a GrOMP arm.
        estimator: the in-hand pose estimator of an ``ihp`` arm (``reset()`` is called at the
            start of the trial when it has one).
        video: write the rollout (the task's default camera, after the reset and every step)
            to this MP4 file (needs moviepy, the ``[bench]`` extra).

    Returns:
        The outcome; ``success`` is the in-episode success or, after the policy horizon,
        ``env.unwrapped.check_success()`` (the task's gated success primitive).
    """
    import torch

    if isinstance(arm, str):
        arm = resolve_arm(arm, config)
    torch.set_num_threads(WORKER_THREADS)
    env = make_env(task, config, tactile_rgb=None, render_mode="rgb_array" if video else None)
    frames: list[np.ndarray] | None = [] if video else None
    try:
        if arm.gromp:
            from gromp_policies.wrapper import GrOMPWrapper

            inhand = "oracle" if arm.inhand == "oracle" else estimator
            if inhand is None:
                raise ValueError(f"arm {arm.name!r} runs on the in-hand estimator: pass estimator")
            env = GrOMPWrapper(
                env,
                manifold,
                dim=dim,
                inhand=inhand,
                frame=arm.frame,
                **wrapper_options(arm, config),
            )
        if estimator is not None and hasattr(estimator, "reset"):
            estimator.reset()
        if arm.controller == "policy":
            if policy is None:
                raise ValueError(f"arm {arm.name!r} needs the cell's policy")
            actor = policy
        elif arm.controller == "hold":
            actor = HoldPolicy(env)
        else:
            from gromp_envs.data import make_styled_expert

            actor = make_styled_expert(env, config.demo_style)
        torch.manual_seed(seed)
        obs, info = env.reset(seed=seed)
        if frames is not None:
            frames.append(env.render())
        if arm.controller == "expert":
            actor.reset(seed=expert_seed(seed))
        else:
            actor.reset()
        out = TrialOutcome(success=False, steps=0, dim=dim, residual=np.zeros(0))
        scoring = manifold if score_manifold is None else score_manifold
        by_dim: list[np.ndarray] = []
        terminated = truncated = False
        start = True
        while not (terminated or truncated):
            if arm.controller == "expert":
                action, _ = actor.predict(obs, episode_start=start)
            else:
                action, _ = actor.predict(obs)
            start = False
            obs, _, terminated, truncated, info = env.step(action)
            out.steps += 1
            if frames is not None:
                frames.append(env.render())
            if scoring is not None:
                T_so = np.asarray(info["T_so"])
                by_dim.append(np.array([float(scoring.residual(T_so, d)) for d in range(N_DIMS)]))
            if "gromp" in info:
                out.raw_action.append(np.asarray(info["gromp"]["raw_action"], dtype=float))
                out.projected_action.append(
                    np.asarray(info["gromp"]["projected_action"], dtype=float)
                )
            else:
                out.raw_action.append(np.asarray(action, dtype=float))
                out.projected_action.append(np.asarray(action, dtype=float))
            out.object_position.append(np.asarray(info["T_so"])[:3, 3].copy())
        out.residual_by_dim = np.asarray(by_dim).reshape(-1, N_DIMS)
        out.residual = out.residual_at(dim) if dim is not None else np.zeros(0)
        # The paper's success test runs after the policy horizon (release-and-fall, lift,
        # straight insertion primitive); an episode that already succeeded keeps its success.
        out.success = bool(info.get("is_success", False)) or bool(env.unwrapped.check_success())
        if frames is not None:
            from gromp_envs.core.rendering import write_video

            write_video(frames, video, fps=env.metadata["render_fps"])
        return out
    finally:
        env.close()


def rollout(
    task: str,
    policy,
    config: SweepConfig,
    seed: int,
    manifold=None,
    dim: int | None = None,
    inhand: Any = None,
) -> TrialOutcome:
    """One trial of ``policy``: through ``GrOMPWrapper(env, manifold, dim=dim, inhand=inhand)``
    when ``inhand`` is set (``"oracle"`` or an estimator), else the policy alone."""
    if inhand is None:
        arm = resolve_arm("dp", config)
        estimator = None
    elif isinstance(inhand, str):
        arm = resolve_arm("gromp-oracle", config)
        estimator = None
    else:
        arm = ArmSpec("gromp", "GrOMP + DP (ihp)", "policy", True, "ihp")
        estimator = inhand
    return run_trial(
        task, arm, config, seed, policy=policy, manifold=manifold, dim=dim, estimator=estimator
    )
