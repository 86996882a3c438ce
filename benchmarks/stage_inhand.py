"""The sweep's tactile in-hand pose estimator: its data (handling sessions, optionally wide
ones, plus expert, kinesthetic and command-error rollouts on seeds of their own, each file
identity-checked) and its training, cached by the digest of that data and of the training
configuration.

Size: one stage: the frame files and the estimator trained on them share one identity scheme
(names, records, the digests the estimator's cache key is made of).
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .config import TASK_ENV_IDS, SweepConfig
from .stage_base import (
    WORKER_THREADS,
    Reporter,
    data_root,
    derive_seed,
    file_digest,
    physics_digest_for,
    quiet_reporter,
    realism_kwargs,
)


def inhand_env_kwargs(config: SweepConfig) -> dict[str, Any]:
    """``gym.make`` keywords of the in-hand collection env (``collect_inhand`` forces the gel
    images on)."""
    return {"tactile": config.tactile, "obs_tactile_rgb": True, **realism_kwargs(config)}


def inhand_path(task: str, config: SweepConfig, data_dir: str | os.PathLike) -> Path:
    """File of the sweep's in-hand pose dataset of ``task`` (tactile mode, seed, number of
    sessions and the physics digest of the env it is recorded in, see :func:`demo_dataset_id`,
    in the name)."""
    return _frames_path(task, config, data_dir, config.seed, config.ihp_sessions)


def _frames_path(
    task: str,
    config: SweepConfig,
    data_dir: str | os.PathLike,
    seed: int,
    n: int,
    label: str | None = None,
) -> Path:
    """The one naming scheme of the sweep's in-hand frame files: task, tactile mode, ``label``
    (a rollout kind, the wide sessions; none for the handling sessions), seed, count and the
    physics digest of the env they are recorded in."""
    from gromp_envs.data import get_task

    digest = physics_digest_for(task, inhand_env_kwargs(config))
    kind = "" if label is None else f"-{label}"
    name = f"sweep-{get_task(task).slug}-{config.tactile}{kind}-s{seed}-n{n}-p{digest[:8]}-v0.npz"
    return data_root(data_dir) / "gromp" / "inhand" / name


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


def _ensure_frames(
    root: Path,
    path: Path,
    task: str,
    config: SweepConfig,
    want: dict[str, Any],
    announce: str,
    reporter: Reporter,
    **collect_kwargs: Any,
) -> Path:
    """The one pattern of the sweep's in-hand frame files: under the file's lock, collect it
    if absent (``collect_inhand`` with ``want``'s seed and count, at the sweep's tactile mode
    and rung) and write its identity record next to it; then check it against ``want``."""
    from gromp_envs.atomic_files import atomic_write_json
    from gromp_envs.data import collect_inhand, collection_lock

    with collection_lock(root, str(path.relative_to(root)), announce=False):
        if not path.exists():
            reporter(announce)
            collect_inhand(
                task,
                want["sessions"],
                want["base_seed"],
                data_dir=root,
                path=path,
                resume=True,
                env_kwargs={"tactile": config.tactile, **realism_kwargs(config)},
                progress=False,
                **collect_kwargs,
            )
            atomic_write_json(_inhand_record_path(path), want, 0o644)
    _check_inhand_meta(path, task, config, want)
    return path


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
    return _ensure_frames(
        data_root(data_dir),
        inhand_path(task, config, data_dir),
        task,
        config,
        _inhand_identity(task, config),
        f"collect {config.ihp_sessions} in-hand sessions",
        reporter,
    )


#: Regrasp spread of the wide handling sessions (``SweepConfig.ihp_wide_sessions``): twice the
#: default along the pads (y), as the default in z and theta. At the ``lab`` rung a drifting
#: Diffusion Policy slides the nut 8 mm and the battery cover 9 mm and more along the pads
#: (``benchmarks/README.md``, "An estimate that saturates"), beyond the default sessions' y
#: range (nut +-4 mm, battery cover +-6 mm), where the estimate stops following.
WIDE_REGRASP_WIDEN = (4.0, 2.0, 6.0)


def estimator_range_widen(config: SweepConfig) -> tuple[float, float, float] | None:
    """The regrasp widening of the estimator's training range under ``config``
    (:func:`benchmarks.inhand_eval_rollouts.operating_range`): :data:`WIDE_REGRASP_WIDEN`
    with wide sessions, else ``None`` (the default range)."""
    return WIDE_REGRASP_WIDEN if config.ihp_wide_sessions > 0 else None


def ensure_inhand_wide(
    task: str,
    config: SweepConfig,
    data_dir: str | os.PathLike,
    *,
    reporter: Reporter = quiet_reporter,
) -> Path:
    """``config.ihp_wide_sessions`` handling sessions whose regrasps spread the part over
    :data:`WIDE_REGRASP_WIDEN`, on a seed of their own, collected if absent and identity-checked
    when present (as :func:`ensure_inhand`)."""
    if config.ihp_wide_sessions < 1:
        raise ValueError("config.ihp_wide_sessions is 0: no wide sessions to record")
    from gromp_envs.experts.inhand import InhandHandler

    seed = derive_seed(config, "ihp-wide", task) % (2**31)
    widen = "x".join(f"{v:g}" for v in WIDE_REGRASP_WIDEN)
    n = config.ihp_wide_sessions
    return _ensure_frames(
        data_root(data_dir),
        _frames_path(task, config, data_dir, seed, n, f"wide{widen}"),
        task,
        config,
        _inhand_identity(task, config, config.ihp_wide_sessions, seed),
        f"collect {config.ihp_wide_sessions} wide in-hand sessions",
        reporter,
        handler_factory=functools.partial(InhandHandler, regrasp_widen=WIDE_REGRASP_WIDEN),
    )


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


def ensure_inhand_rollout_kind(
    task: str,
    config: SweepConfig,
    data_dir: str | os.PathLike,
    kind: str,
    *,
    reporter: Reporter = quiet_reporter,
) -> Path:
    """The frame file of ``config.ihp_rollouts`` rollouts of one of :data:`IHP_ROLLOUT_KINDS`
    on ``task`` (every frame, labelled with the simulator's in-hand pose), recorded at the
    sweep's tactile mode and realism rung on its own seed (:func:`inhand_rollouts_seed`) if
    absent and identity-checked when present. Each file depends on nothing but its own
    arguments, so the files can be recorded in any order and in separate processes."""
    if kind not in IHP_ROLLOUT_KINDS:
        raise ValueError(
            f"unknown in-hand rollout kind {kind!r}; expected one of {IHP_ROLLOUT_KINDS}"
        )
    if config.ihp_rollouts < 1:
        raise ValueError(f"config.ihp_rollouts is {config.ihp_rollouts}: no rollouts to record")
    from gromp_policies.inhand.rollouts import expert_factory

    seed = inhand_rollouts_seed(config, task, kind)
    return _ensure_frames(
        data_root(data_dir),
        _frames_path(task, config, data_dir, seed, config.ihp_rollouts, kind),
        task,
        config,
        _inhand_identity(task, config, config.ihp_rollouts, seed),
        f"record {config.ihp_rollouts} {kind} rollouts for the estimator",
        reporter,
        handler_factory=expert_factory(kind),
        keep_all=True,
        kind=kind,
    )


def ensure_inhand_rollouts(
    task: str,
    config: SweepConfig,
    data_dir: str | os.PathLike,
    *,
    reporter: Reporter = quiet_reporter,
) -> list[Path]:
    """The frame files of every :data:`IHP_ROLLOUT_KINDS` (:func:`ensure_inhand_rollout_kind`),
    in that order; none when ``config.ihp_rollouts`` is 0."""
    if config.ihp_rollouts == 0:
        return []
    return [
        ensure_inhand_rollout_kind(task, config, data_dir, kind, reporter=reporter)
        for kind in IHP_ROLLOUT_KINDS
    ]


#: The estimator's frame files as separate pieces of work: the handling sessions, then one
#: file per rollout kind (the sweep records them as parallel jobs before training).
FRAME_PARTS = ("sessions", *IHP_ROLLOUT_KINDS)


def frame_parts(config: SweepConfig) -> tuple[str, ...]:
    """The :data:`FRAME_PARTS` ``config`` records (none with a given ``ihp_dir``; the handling
    sessions alone without rollouts), with ``"sessions-wide"`` after the sessions when
    ``config.ihp_wide_sessions`` is set."""
    if config.ihp_dir:
        return ()
    parts = FRAME_PARTS if config.ihp_rollouts > 0 else FRAME_PARTS[:1]
    if config.ihp_wide_sessions > 0:
        parts = (parts[0], "sessions-wide", *parts[1:])
    return parts


def ensure_frame_part(
    task: str,
    config: SweepConfig,
    data_dir: str | os.PathLike,
    part: str,
    *,
    reporter: Reporter = quiet_reporter,
) -> Path:
    """One of :func:`frame_parts`: the handling sessions (:func:`ensure_inhand`), the wide ones
    (:func:`ensure_inhand_wide`) or one rollout kind's file (:func:`ensure_inhand_rollout_kind`)."""
    if part == "sessions":
        return ensure_inhand(task, config, data_dir, reporter=reporter)
    if part == "sessions-wide":
        return ensure_inhand_wide(task, config, data_dir, reporter=reporter)
    return ensure_inhand_rollout_kind(task, config, data_dir, part, reporter=reporter)


#: Metadata an in-hand frame file records that says how long it took, not what it holds.
_TIMING_META = ("collection_seconds",)


def frames_digest(path: str | os.PathLike) -> str:
    """SHA-256 of what an in-hand frame file holds: its name, and every array by name, dtype,
    shape and bytes, the metadata without the collection time it records. Two recordings of
    the same frames have one digest (the ``.npz`` bytes differ: a zip stores write times)."""
    import numpy as np

    p = Path(path)
    h = hashlib.sha256(p.name.encode() + b"\0")
    with np.load(p, allow_pickle=False) as z:
        for key in sorted(z.files):
            a = z[key]
            if key == "meta_json":
                meta = json.loads(str(a))
                for k in _TIMING_META:
                    meta.pop(k, None)
                a = np.array(json.dumps(meta, sort_keys=True))
            h.update(f"{key}\0{a.dtype.str}\0{a.shape}\0".encode())
            h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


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

    # the files the sweep's frame jobs record (handling sessions first), checked here again
    dataset, *rollouts = (
        ensure_frame_part(task, config, data_dir, part, reporter=reporter)
        for part in frame_parts(config)
    )
    dataset_digest = frames_digest(dataset)
    if rollouts:
        dataset_digest = hashlib.sha256(
            "".join([dataset_digest, *(frames_digest(p) for p in rollouts)]).encode()
        ).hexdigest()
    ihp = ihp_config(task, config)
    widen = estimator_range_widen(config)
    keyed: dict[str, Any] = {
        "dataset": dataset_digest,
        "config": _jsonable(ihp),
        "T_nominal": "auto",
    }
    if widen is not None:  # only then: the default estimators keep their cache keys
        keyed["range_widen"] = list(widen)
    key = hashlib.sha256(json.dumps(keyed, sort_keys=True).encode()).hexdigest()[:16]
    root = data_root(data_dir)
    target = root / "gromp" / "ihp" / f"{dataset.stem}-{key}"
    with collection_lock(root, str(target.relative_to(root)), announce=False):
        if not (target / _ESTIMATOR_MANIFEST).exists():
            from gromp_policies.inhand import train_ihp
            from gromp_policies.inhand.rollouts import load_frames

            from .inhand_eval_rollouts import restrict_to_range

            reporter(f"train in-hand estimator ({config.ihp_epochs} epochs)")
            tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent.parent))
            try:
                frames = restrict_to_range(load_frames([dataset, *rollouts]), task, widen)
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
