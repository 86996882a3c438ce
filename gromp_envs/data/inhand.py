"""Tactile in-hand pose dataset: raw gel images with the true in-hand pose.

The paper trains its in-hand pose estimator on GelSlim images recorded while a person moves the
grasped object within the grasp (regrasps, pushes, twists), with AprilTag ground truth. Here a
scripted handler does the same in simulation (see :mod:`gromp_envs.experts.inhand`) and the
env's ``info["inhand_se2"]`` is the ground truth.

File format (one compressed ``.npz``):

=================  ==========================  ==============================================
key                shape / dtype               meaning
=================  ==========================  ==============================================
``tactile_rgb``    ``(N, 2, 104, 144, 3)`` u8  raw gel images, left and right finger
``inhand_se2``     ``(N, 3)`` float64          ``(y, z, theta)`` of the object in the grasp
``T_to``           ``(N, 4, 4)`` float64       full in-hand pose (for SE(3) extensions)
``task``           ``(N,)`` str                task short name per frame (``peg``, ...)
``session``        ``(N,)`` int64              handling session (or rollout) index per frame
``meta_json``      ``()`` str                  JSON metadata (schema/env version, seeds, ...)
``shear``          ``(N, 4, 13, 18)`` float32  ``obs["shear"]`` of the frame (optional)
``step``           ``(N,)`` int64              step of the frame in its session (optional)
``held``           ``(N,)`` bool               both pads hold the object (optional)
``kind``           ``(N,)`` str                how the frame was recorded (optional)
=================  ==========================  ==============================================

The optional keys are written by this version's collector; files without them still load.
Handling sessions (``kind="session"``) keep only held frames; policy rollouts
(``keep_all=True``) keep every frame so that each rollout is a complete sequence for a
temporal filter, with ``held`` marking the frames whose labels are meaningful.

Default location: ``<datasets root>/gromp/inhand/<task-slug>-v0.npz``. Written atomically
(sessions accumulate in a partial store; the file appears only when complete).
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gromp_envs.data.schema import (
    OBS_SHAPES,
    SCHEMA_VERSION,
    DatasetError,
    get_task,
    resolve_data_dir,
)
from gromp_envs.data.writer import PartialStore, atomic_savez, partial_dir

_IMG_SHAPE = OBS_SHAPES["tactile_rgb"]
_SHEAR_SHAPE = OBS_SHAPES["shear"]
#: Optional per-frame arrays of the format and their dtypes.
OPTIONAL_ARRAYS: dict[str, Any] = {
    "shear": np.float32,
    "step": np.int64,
    "held": np.bool_,
    "kind": str,
}


def _check_inhand_arrays(images: np.ndarray, se2: np.ndarray, task: np.ndarray, src: str) -> None:
    if images.dtype != np.uint8 or images.ndim != 5 or images.shape[1:] != _IMG_SHAPE:
        raise DatasetError(
            f"{src}: tactile_rgb has shape {images.shape} dtype {images.dtype}, expected "
            f"(N, {', '.join(map(str, _IMG_SHAPE))}) uint8"
        )
    n = images.shape[0]
    if se2.shape != (n, 3):
        raise DatasetError(f"{src}: inhand_se2 has shape {se2.shape}, expected ({n}, 3)")
    if task.shape != (n,):
        raise DatasetError(f"{src}: task has shape {task.shape}, expected ({n},)")


def save_inhand(
    path: str | Path,
    images: np.ndarray,
    se2: np.ndarray,
    task: np.ndarray | str,
    meta: Mapping[str, Any],
    *,
    T_to: np.ndarray | None = None,
    session: np.ndarray | None = None,
    extra: Mapping[str, np.ndarray] | None = None,
) -> Path:
    """Atomically write an in-hand pose dataset (see the module docstring for the layout).

    ``meta`` must hold ``env_ids`` (list of env ids the frames came from); ``schema_version``
    is added. ``extra`` holds optional per-frame arrays (:data:`OPTIONAL_ARRAYS`).
    """
    images = np.asarray(images)
    se2 = np.asarray(se2, dtype=np.float64)
    n = images.shape[0] if images.ndim else 0
    task_arr = np.full(n, task) if isinstance(task, str) else np.asarray(task).astype(str)
    _check_inhand_arrays(images, se2, task_arr, str(path))
    if "env_ids" not in meta:
        raise ValueError("meta must list the 'env_ids' the frames were recorded on")
    meta_full = {**json.loads(json.dumps(dict(meta))), "schema_version": SCHEMA_VERSION}
    arrays = {
        "tactile_rgb": images,
        "inhand_se2": se2,
        "task": task_arr,
        "session": np.zeros(n, np.int64) if session is None else np.asarray(session, np.int64),
        "meta_json": np.array(json.dumps(meta_full)),
    }
    if T_to is not None:
        arrays["T_to"] = np.asarray(T_to, dtype=np.float64)
    for key, value in (extra or {}).items():
        if key not in OPTIONAL_ARRAYS:
            raise ValueError(f"unknown in-hand array {key!r}; known: {sorted(OPTIONAL_ARRAYS)}")
        arr = np.asarray(value).astype(OPTIONAL_ARRAYS[key])
        if arr.shape[:1] != (n,):
            raise DatasetError(f"{path}: {key} has {arr.shape[:1]} rows, expected {n}")
        if key == "shear" and arr.shape[1:] != _SHEAR_SHAPE:
            raise DatasetError(f"{path}: shear has shape {arr.shape}, expected (N, 4, 13, 18)")
        arrays[key] = arr
    path = Path(path)
    # The speckled gel images barely deflate (by under a fifth) at a second per 37 MB.
    atomic_savez(path, arrays, uncompressed=("tactile_rgb",))
    return path


def _resolve_inhand_path(path: str | Path, data_dir: str | Path | None) -> Path:
    p = Path(path).expanduser()
    if p.exists():
        return p
    try:
        info = get_task(str(path))
    except ValueError:
        raise FileNotFoundError(f"in-hand dataset {p} not found") from None
    q = resolve_data_dir(data_dir) / info.inhand_relpath()
    if not q.exists():
        raise FileNotFoundError(
            f"in-hand dataset for {info.name!r} not found at {q}; collect it with "
            f"`python -m gromp_envs.data.collect --task {info.name} --kind inhand`"
        )
    return q


def load_inhand(
    path: str | Path, *, data_dir: str | Path | None = None
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Load an in-hand pose dataset.

    Args:
        path: the ``.npz`` file, or a task name (``"peg"``) for the default location.
        data_dir: datasets root used for a task name.

    Returns:
        ``(images, se2, meta)``: ``images`` ``(N, 2, 104, 144, 3)`` uint8, ``se2`` ``(N, 3)``
        float64 ``(y, z, theta)``, and ``meta`` (the stored metadata plus ``"task"`` ``(N,)``,
        ``"session"`` ``(N,)`` and, when stored, ``"T_to"`` ``(N, 4, 4)`` and the optional
        arrays of :data:`OPTIONAL_ARRAYS`).

    Raises:
        FileNotFoundError: no such file.
        DatasetError: corrupt/truncated file, wrong schema or env version, wrong shapes.
    """
    from gromp_envs.data.reader import check_env_version

    p = _resolve_inhand_path(path, data_dir)
    from gromp_envs.atomic_files import open_npz

    try:
        with open_npz(p, "in-hand dataset") as z:
            missing = {"tactile_rgb", "inhand_se2", "task", "meta_json"} - set(z.files)
            if missing:
                raise DatasetError(f"{p}: not an in-hand dataset (missing {sorted(missing)})")
            data = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as err:
        if isinstance(err, DatasetError):
            raise
        raise DatasetError(f"{p} is corrupt or truncated ({type(err).__name__}: {err})") from None
    try:
        meta = json.loads(str(data["meta_json"]))
    except json.JSONDecodeError as err:
        raise DatasetError(f"{p}: metadata is corrupt ({err})") from None
    if meta.get("schema_version") != SCHEMA_VERSION:
        raise DatasetError(
            f"schema version mismatch: {p} has schema_version={meta.get('schema_version')!r}, "
            f"this gromp_envs reads schema_version={SCHEMA_VERSION}"
        )
    for env_id in meta.get("env_ids", []):
        check_env_version(env_id, None)
    images, se2, task = data["tactile_rgb"], data["inhand_se2"], data["task"]
    _check_inhand_arrays(images, se2, task, str(p))
    meta["task"] = task
    meta["session"] = data.get("session", np.zeros(len(task), np.int64))
    if "T_to" in data:
        meta["T_to"] = data["T_to"]
    for key in OPTIONAL_ARRAYS:
        if key in data:
            meta[key] = data[key]
    return images, se2.astype(np.float64), meta


@dataclass(frozen=True)
class InhandSummary:
    """Outcome of an in-hand collection run."""

    path: str
    sessions: int
    frames: int
    seconds: float
    size_bytes: int
    se2_min: tuple[float, float, float]
    se2_max: tuple[float, float, float]

    def format(self) -> str:
        lo = ", ".join(f"{v:+.4f}" for v in self.se2_min)
        hi = ", ".join(f"{v:+.4f}" for v in self.se2_max)
        return (
            f"{self.path}: {self.frames} frames from {self.sessions} sessions, "
            f"in-hand (y, z, theta) range [{lo}] .. [{hi}], {self.seconds:.1f} s, "
            f"{self.size_bytes / 2**20:.1f} MiB"
        )


HandlerFactory = Callable[[Any], Any]


def _default_handler_factory(env) -> Any:
    from gromp_envs.experts.inhand import make_inhand_handler

    return make_inhand_handler(env)


def object_held(env, info: Mapping[str, Any]) -> bool:
    """Whether both pads touch the object and it is not lost (its in-hand label is meaningful).

    An env without the GrOMP physics read-outs (a test double) counts as holding the object
    unless its info says it is lost.
    """
    if info.get("object_lost", False):
        return False
    physics = getattr(env.unwrapped, "physics", None)
    if physics is None:
        return True
    left, right = physics.finger_contacts()
    return left.count > 0 and right.count > 0


def record_session(
    env, handler, env_seed: int, handler_seed: int, *, keep_all: bool = False
) -> dict[str, np.ndarray]:
    """One handling session or policy rollout: reset (a fresh grasp), then run ``handler``.

    ``handler`` follows the policy API (``reset(seed=...)``, ``predict(obs, ...)``) and may also
    implement ``keep(obs, info) -> bool`` (default: :func:`object_held`) and ``done() -> bool``
    (default: run until the episode terminates or is truncated). Frames are recorded at the
    reset and after every step: only the kept ones, or all with ``keep_all`` (then ``held``
    marks the kept ones, and the rollout is a complete sequence).

    Returns:
        ``tactile_rgb``, ``inhand_se2``, ``T_to``, ``shear``, ``step`` and ``held`` arrays
        (one row per recorded frame).
    """
    obs, info = env.reset(seed=env_seed)
    handler.reset(seed=handler_seed)
    keep = getattr(handler, "keep", None)
    if keep is None:
        keep = lambda o, i: object_held(env, i)  # noqa: E731
    done = getattr(handler, "done", lambda: False)
    rows: dict[str, list] = {k: [] for k in ("tactile_rgb", "inhand_se2", "T_to", "shear")}
    steps: list[int] = []
    held: list[bool] = []

    def push(o, i, t):
        ok = bool(keep(o, i))
        if not (ok or keep_all):
            return
        rows["tactile_rgb"].append(np.array(o["tactile_rgb"], dtype=np.uint8, copy=True))
        rows["inhand_se2"].append(np.array(i["inhand_se2"], dtype=np.float64, copy=True))
        rows["T_to"].append(np.array(i["T_to"], dtype=np.float64, copy=True))
        rows["shear"].append(np.array(o["shear"], dtype=np.float32, copy=True))
        steps.append(t)
        held.append(ok)

    push(obs, info, 0)
    start, t = True, 0
    while not done():
        action, _ = handler.predict(obs, episode_start=start)
        start = False
        obs, _r, terminated, truncated, info = env.step(np.asarray(action, np.float32))
        t += 1
        push(obs, info, t)
        if terminated or truncated:
            break
    if not steps:
        return {
            "tactile_rgb": np.zeros((0, *_IMG_SHAPE), np.uint8),
            "inhand_se2": np.zeros((0, 3)),
            "T_to": np.zeros((0, 4, 4)),
            "shear": np.zeros((0, *_SHEAR_SHAPE), np.float32),
            "step": np.zeros(0, np.int64),
            "held": np.zeros(0, bool),
        }
    out = {k: np.stack(v) for k, v in rows.items()}
    out["step"] = np.asarray(steps, np.int64)
    out["held"] = np.asarray(held, bool)
    return out


def collect_inhand(
    task: str,
    n_sessions: int,
    seed: int = 0,
    *,
    data_dir: str | Path | None = None,
    path: str | Path | None = None,
    resume: bool = False,
    overwrite: bool = False,
    env_kwargs: Mapping[str, Any] | None = None,
    handler_factory: HandlerFactory | None = None,
    progress: bool = True,
    env_wrapper: Callable[[Any], Any] | None = None,
    keep_all: bool = False,
    kind: str = "session",
) -> InhandSummary:
    """Collect an in-hand pose dataset of ``n_sessions`` handling sessions (or rollouts).

    Args:
        task: short task name or Gymnasium env id (then ``path`` is required).
        n_sessions: number of handling sessions (each a fresh grasp of the object).
        seed: base seed; session ``k`` uses :func:`~gromp_envs.data.collect.attempt_seeds`.
        data_dir: datasets root for the default path.
        path: output ``.npz``; default ``<root>/gromp/inhand/<slug>-v0.npz``.
        resume, overwrite: as for :func:`~gromp_envs.data.collect.collect_demos`.
        env_kwargs: extra ``gym.make`` keyword arguments (``obs_tactile_rgb=True`` is forced).
        handler_factory: ``env -> handler``; default
            :func:`gromp_envs.experts.inhand.make_inhand_handler`. Any policy with
            ``reset(seed=...)`` and ``predict`` works (e.g. a scripted expert: its rollouts).
        progress: tqdm progress bar.
        env_wrapper: applied to the env after ``gym.make`` (e.g. a ``GrOMPWrapper``); the
            handler is built on the wrapped env.
        keep_all: record every frame of a session (see :func:`record_session`).
        kind: name stored per frame (``"session"``, ``"expert"``, ...).
    """
    import gymnasium as gym

    from gromp_envs.data.collect import attempt_seeds, check_count, rung_of
    from gromp_envs.data.schema import split_env_id

    check_count("n_sessions", n_sessions)
    attempt_seeds(seed, 0)  # a bad seed is refused before anything is written
    if resume and overwrite:
        raise ValueError("resume and overwrite are mutually exclusive")
    root = resolve_data_dir(data_dir)
    try:
        tinfo = get_task(task)
        env_id, task_name = tinfo.env_id, tinfo.name
        rung = rung_of(env_kwargs)
        out = Path(path) if path is not None else root / tinfo.inhand_relpath(rung=rung)
    except ValueError:
        env_id, task_name = task, task
        split_env_id(env_id)
        if path is None:
            raise ValueError(f"{task!r} is not a known task; pass path") from None
        out = Path(path)
    out = out.expanduser().resolve()
    if out.exists() and not overwrite:
        raise FileExistsError(f"in-hand dataset {out} already exists; pass --overwrite")
    if env_id.startswith("gromp_envs/"):
        import gromp_envs  # noqa: F401
    kwargs = {**dict(env_kwargs or {}), "obs_tactile_rgb": True}
    env = gym.make(env_id, **kwargs)
    if env_wrapper is not None:
        env = env_wrapper(env)
    try:
        handler = (handler_factory or _default_handler_factory)(env)
        name = str(getattr(handler, "name", type(handler).__name__))
        version = int(getattr(handler, "version", 0))
        config = {
            "kind": "inhand",
            "schema_version": SCHEMA_VERSION,
            "path": str(out),
            "env_id": env_id,
            "env_kwargs": kwargs,
            "base_seed": int(seed),
            "n_episodes": int(n_sessions),
            "handler_name": name,
            "handler_version": version,
            "keep_all": bool(keep_all),
            "frame_kind": str(kind),
        }
        store = PartialStore(
            partial_dir(root, "inhand" + str(out)), config, resume=resume, overwrite=overwrite
        )
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(
                total=n_sessions,
                initial=min(store.n_episodes, n_sessions),
                desc=out.name,
                unit="session",
            )
        try:
            while store.n_episodes < n_sessions:
                k = store.next_attempt
                env_seed, h_seed = attempt_seeds(seed, k)
                arrays = record_session(env, handler, env_seed, h_seed, keep_all=keep_all)
                entry = {
                    "attempt": k,
                    "env_seed": env_seed,
                    "expert_seed": h_seed,
                    "steps": int(arrays["inhand_se2"].shape[0]),
                    "is_success": True,
                }
                if arrays["inhand_se2"].shape[0] > 0:
                    store.add_episode(arrays, entry)
                    if bar is not None:
                        bar.update(1)
                else:
                    store.add_failure({**entry, "is_success": False})
                if k > 2 * n_sessions + 20:
                    raise RuntimeError(f"too many empty handling sessions on {env_id}")
        finally:
            if bar is not None:
                bar.close()
        entries = store.entries[:n_sessions]
        parts = [store.load(i) for i in range(len(entries))]
        images = np.concatenate([p["tactile_rgb"] for p in parts])
        se2 = np.concatenate([p["inhand_se2"] for p in parts])
        tto = np.concatenate([p["T_to"] for p in parts])
        session = np.concatenate([np.full(len(p["inhand_se2"]), i) for i, p in enumerate(parts)])
        extra = {
            key: np.concatenate([p[key] for p in parts])
            for key in ("shear", "step", "held")
            if all(key in p for p in parts)
        }
        extra["kind"] = np.full(len(se2), str(kind))
        seconds = store.seconds
        meta = {
            "kind": "inhand",
            "env_ids": [env_id],
            "env_version": split_env_id(env_id)[1],
            "env_kwargs": kwargs,
            "base_seed": int(seed),
            "session_seeds": [int(e["env_seed"]) for e in entries],
            "handler_seeds": [int(e["expert_seed"]) for e in entries],
            "handler_name": name,
            "handler_version": version,
            "collection_seconds": seconds,
            "frame_kind": str(kind),
        }
        save_inhand(out, images, se2, task_name, meta, T_to=tto, session=session, extra=extra)
        store.remove()
    finally:
        env.close()
    return InhandSummary(
        path=str(out),
        sessions=len(entries),
        frames=int(se2.shape[0]),
        seconds=float(seconds),
        size_bytes=out.stat().st_size,
        se2_min=tuple(float(v) for v in se2.min(axis=0)),
        se2_max=tuple(float(v) for v in se2.max(axis=0)),
    )
