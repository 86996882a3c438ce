"""Crash-safe dataset writing: a resumable partial store and the final Minari dataset.

Collection never writes into the place a reader looks. Finished episodes go, one compressed
``.npz`` each, into a *partial store* under ``<root>/.gromp-partial/<key>/`` (hidden, so Minari
never lists it), and a ``progress.json`` records which attempts are done. Each file is written
to a temporary name and moved into place with :func:`os.replace`, so a crash at any moment
leaves either the old or the new state, never half a file. When the requested number of
episodes is reached the Minari dataset is built inside the partial store and moved to
``<root>/<dataset_id>`` with a single :func:`os.replace`: a dataset that loads is complete.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import shutil
import sys
import threading
import time
import warnings
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from gromp_envs.atomic_files import atomic_savez, atomic_write_bytes, atomic_write_json
from gromp_envs.data.schema import LOCK_DIRNAME, MINARI_PATH_ENV, PARTIAL_DIRNAME, SCHEMA_VERSION

_PROGRESS = "progress.json"
_MANIFEST = "manifest.json"
_BUILD = "build"

#: Config keys that may differ between an interrupted run and its ``--resume``.
_RESUMABLE_KEYS = frozenset({"n_episodes"})


def episode_digest(arrays: Mapping[str, np.ndarray]) -> str:
    """SHA-256 of an episode's arrays (names, dtypes, shapes and bytes, in name order).

    Stored per episode in the dataset metadata, so that a consumer can tell whether the
    episodes it used are still the ones on disk (:meth:`DatasetHandle.pool_digest`).
    """
    h = hashlib.sha256()
    for key in sorted(arrays):
        a = np.ascontiguousarray(arrays[key])
        h.update(f"{key}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def array_digest(a: np.ndarray) -> str:
    """SHA-256 of one array (dtype, shape and bytes), as recorded per episode and key in
    ``array_digests`` so that a reader can verify exactly the arrays it reads."""
    a = np.ascontiguousarray(a)
    h = hashlib.sha256(f"{a.dtype.str}|{a.shape}|".encode())
    h.update(a.tobytes())
    return h.hexdigest()


def array_digests(arrays: Mapping[str, np.ndarray]) -> dict[str, str]:
    """:func:`array_digest` of every array of an episode (stored layout), by key."""
    return {key: array_digest(arrays[key]) for key in sorted(arrays)}


def pool_digest(episode_digests: list[str]) -> str:
    """SHA-256 over a sequence of episode digests (identifies a pool of episodes, in order)."""
    return hashlib.sha256("\n".join(episode_digests).encode()).hexdigest()


_LOCKS_HELD: dict[str, tuple[int, int]] = {}  # lock path -> (fd, depth) in this process
_LOCKS_GUARD = threading.Lock()


def lock_path(root: Path, key: str) -> Path:
    """File locked while ``key`` (a dataset id or file path) is being collected."""
    return Path(root) / LOCK_DIRNAME / (key.strip("/").replace("/", "__") + ".lock")


@contextlib.contextmanager
def collection_lock(root: Path, key: str, *, announce: bool = True) -> Iterator[Path]:
    """Hold an exclusive lock on the collection of ``key`` under datasets root ``root``.

    Collections of the same dataset, from several processes on one machine or several
    machines sharing the datasets root, run one after the other: the second waits here and
    then finds the first one's finished dataset. The lock is an advisory ``flock`` on
    ``<root>/.gromp-locks/<key>.lock`` (on NFS, Linux emulates it with POSIX byte-range
    locks); the kernel drops it when its holder dies, so a killed collector never leaves a
    stale lock. It is re-entrant within a process: it excludes other processes, not other
    threads of the holder. On a root this process cannot write to (a read-only shared
    datasets folder) no lock is taken: its published datasets are read as they are.

    Args:
        root: datasets root.
        key: dataset id or in-hand file path.
        announce: print a line to stderr while waiting for another holder.

    Yields:
        The lock file's path.
    """
    import fcntl

    path = lock_path(root, key)
    name = str(path)
    with _LOCKS_GUARD:
        if name in _LOCKS_HELD:
            fd, depth = _LOCKS_HELD[name]
            _LOCKS_HELD[name] = (fd, depth + 1)
            reentered = True
        else:
            reentered = False
    if not reentered:
        read_only = False
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as err:
            if err.errno not in (errno.EROFS, errno.EACCES, errno.EPERM):
                raise
            read_only = True
        if read_only:
            # A datasets root this process cannot write to is read without a lock: nothing
            # can be collected into it from here, and what it holds is complete (published).
            yield path
            return
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                if announce:
                    print(
                        f"waiting for another collection of {key} (lock {path}, held by "
                        f"{lock_holder(fd)})",
                        file=sys.stderr,
                        flush=True,
                    )
                fcntl.flock(fd, fcntl.LOCK_EX)
            sign_lock(fd)
        except BaseException:
            os.close(fd)
            raise
        with _LOCKS_GUARD:
            _LOCKS_HELD[name] = (fd, 1)
    try:
        yield path
    finally:
        with _LOCKS_GUARD:
            fd, depth = _LOCKS_HELD[name]
            if depth > 1:
                _LOCKS_HELD[name] = (fd, depth - 1)
            else:
                del _LOCKS_HELD[name]
                fcntl.flock(fd, fcntl.LOCK_UN)
                os.close(fd)


def sign_lock(fd: int) -> None:
    """Write who holds the lock open on ``fd`` into its file (``pid N on HOST``)."""
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"pid {os.getpid()} on {os.uname().nodename}\n".encode(), 0)


def lock_holder(fd: int) -> str:
    """Who signed the lock file open on ``fd`` (:func:`sign_lock`), or ``"?"``."""
    return os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"


def partial_dir(root: Path, key: str) -> Path:
    """Folder of the partial store for ``key`` (a dataset id or in-hand file path)."""
    return root / PARTIAL_DIRNAME / key.replace("/", "__")


class PartialStore:
    """Episodes of an unfinished collection, kept so a run can resume where it stopped.

    Args:
        path: the store's folder.
        config: everything that determines the collected data (env id and kwargs, base seed,
            expert name/version, ...). A resume must present the same config, except for
            ``n_episodes``.
        resume: continue an existing store instead of refusing.
        overwrite: discard an existing store and start afresh.

    Raises:
        FileExistsError: a store exists and neither ``resume`` nor ``overwrite`` is set.
        ValueError: ``resume`` with a different config (the mismatching keys are named).
    """

    def __init__(
        self,
        path: Path,
        config: Mapping[str, Any],
        *,
        resume: bool = False,
        overwrite: bool = False,
    ) -> None:
        if resume and overwrite:
            raise ValueError("resume and overwrite are mutually exclusive")
        self.path = Path(path)
        self.config = json.loads(json.dumps(dict(config)))
        manifest = self.path / _MANIFEST
        if self.path.exists() and overwrite:
            shutil.rmtree(self.path)
        if manifest.exists():
            if not resume:
                n_done = len(self._read_progress()["episodes"])
                raise FileExistsError(
                    f"an unfinished collection ({n_done} episodes done) exists at {self.path}; "
                    "pass resume=True (--resume) to continue it or overwrite=True (--overwrite) "
                    "to discard it"
                )
            old = json.loads(manifest.read_text())
            diff = sorted(
                k
                for k in set(old) | set(self.config)
                if k not in _RESUMABLE_KEYS and old.get(k) != self.config.get(k)
            )
            if diff:
                details = ", ".join(f"{k}: {old.get(k)!r} != {self.config.get(k)!r}" for k in diff)
                raise ValueError(
                    f"cannot resume the collection at {self.path}: settings differ ({details})"
                )
            self.progress = self._read_progress()
            # Drop entries whose file vanished (should not happen, but never trust the disk).
            self.progress["episodes"] = [
                e for e in self.progress["episodes"] if (self.path / e["file"]).exists()
            ]
        else:
            if self.path.exists():  # a store whose manifest never got written: nothing usable
                shutil.rmtree(self.path)
            self.path.mkdir(parents=True)
            self.progress = {"next_attempt": 0, "episodes": [], "failures": [], "seconds": 0.0}
            atomic_write_json(self.path / _PROGRESS, self.progress)
            atomic_write_json(manifest, self.config)
        self._t0 = time.perf_counter()
        self._seconds0 = float(self.progress.get("seconds", 0.0))

    def _read_progress(self) -> dict[str, Any]:
        try:
            return json.loads((self.path / _PROGRESS).read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise ValueError(
                f"the partial store at {self.path} is unreadable ({err}); rerun with --overwrite"
            ) from None

    @property
    def n_episodes(self) -> int:
        """Number of finished (kept) episodes."""
        return len(self.progress["episodes"])

    @property
    def next_attempt(self) -> int:
        """Index of the next attempt to run (attempt seeds are derived from it)."""
        return int(self.progress["next_attempt"])

    @property
    def failures(self) -> list[dict[str, Any]]:
        """Attempts that were run and discarded (index, steps, reason)."""
        return list(self.progress["failures"])

    @property
    def seconds(self) -> float:
        """Wall-clock seconds spent collecting, summed over resumed runs."""
        return self._seconds0 + time.perf_counter() - self._t0

    @property
    def entries(self) -> list[dict[str, Any]]:
        """Per-episode bookkeeping (file, attempt, seeds, steps), in collection order."""
        return list(self.progress["episodes"])

    def _commit(self) -> None:
        self.progress["seconds"] = self.seconds
        atomic_write_json(self.path / _PROGRESS, self.progress)

    def add_episode(self, arrays: Mapping[str, np.ndarray], entry: Mapping[str, Any]) -> None:
        """Store one finished episode (arrays to its own file) and advance ``next_attempt``."""
        attempt = int(entry["attempt"])
        fname = f"episode_{self.n_episodes:05d}_attempt_{attempt:05d}.npz"
        atomic_savez(self.path / fname, arrays, uncompressed=True)  # read once, then deleted
        self.progress["episodes"].append({**json.loads(json.dumps(dict(entry))), "file": fname})
        self.progress["next_attempt"] = attempt + 1
        self._commit()

    def add_failure(self, entry: Mapping[str, Any]) -> None:
        """Record a discarded attempt and advance ``next_attempt``."""
        self.progress["failures"].append(json.loads(json.dumps(dict(entry))))
        self.progress["next_attempt"] = int(entry["attempt"]) + 1
        self._commit()

    def load(self, index: int) -> dict[str, np.ndarray]:
        """Arrays of the ``index``-th kept episode."""
        with np.load(self.path / self.progress["episodes"][index]["file"]) as z:
            return {k: z[k] for k in z.files}

    def iter_episodes(self) -> Iterator[tuple[dict[str, np.ndarray], dict[str, Any]]]:
        """Yield ``(arrays, entry)`` for every kept episode, loading one at a time."""
        for i, entry in enumerate(self.progress["episodes"]):
            yield self.load(i), dict(entry)

    def build_dir(self) -> Path:
        """Scratch folder (inside the store) in which the final dataset is assembled."""
        d = self.path / _BUILD
        if d.exists():
            shutil.rmtree(d)
        d.mkdir()
        return d

    def remove(self) -> None:
        """Delete the store (after the final dataset was moved into place).

        Ctrl-C is held off while it runs: the dataset is already published, and an interrupted
        removal would leave half a store that makes the finished collection look unfinished.
        """
        with _interrupt_held_off():
            shutil.rmtree(self.path, ignore_errors=True)
            with contextlib.suppress(OSError):  # tidy the hidden parent when it is empty
                self.path.parent.rmdir()


@contextlib.contextmanager
def _interrupt_held_off() -> Iterator[None]:
    """Ignore SIGINT for the block (main thread only; elsewhere a no-op)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def _minari_root(path: Path) -> Iterator[None]:
    """Point Minari's datasets root at ``path`` for the duration of the block."""
    old = os.environ.get(MINARI_PATH_ENV)
    os.environ[MINARI_PATH_ENV] = str(path)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(MINARI_PATH_ENV, None)
        else:
            os.environ[MINARI_PATH_ENV] = old


def _episode_buffer(index: int, arrays: Mapping[str, np.ndarray], seed: int | None):
    from minari.data_collector import EpisodeBuffer

    obs = {k[4:]: arrays[k] for k in arrays if k.startswith("obs/")}
    infos = {k[5:]: arrays[k] for k in arrays if k.startswith("info/")}
    return EpisodeBuffer(
        id=index,
        seed=seed,
        observations=obs,
        actions=arrays["action"],
        rewards=list(arrays["reward"].astype(np.float64)),
        terminations=list(arrays["terminated"].astype(bool)),
        truncations=list(arrays["truncated"].astype(bool)),
        infos=infos,
    )


def _serializable_spec(env):
    """The env's spec in a form Minari can store as JSON, or ``None``.

    Specs registered with a class (not a ``"module:Class"`` string) as entry point cannot be
    serialised by Gymnasium; they are stored with the equivalent string.
    """
    import dataclasses

    spec = getattr(env, "spec", None)
    if spec is None:
        return None
    try:
        spec.to_json()
        return spec
    except (TypeError, ValueError):
        pass
    ep = spec.entry_point
    if callable(ep):
        spec = dataclasses.replace(spec, entry_point=f"{ep.__module__}:{ep.__qualname__}")
    try:
        spec.to_json()
        return spec
    except (TypeError, ValueError):
        return None


def publish_dataset(
    store: PartialStore,
    root: Path,
    dataset_id: str,
    env,
    *,
    gromp_meta: dict,
    description: str,
    overwrite: bool = False,
) -> Path:
    """Build the Minari dataset from ``store`` and move it to ``root / dataset_id`` atomically.

    Args:
        store: the finished partial store.
        root: the datasets root.
        dataset_id: Minari id, e.g. ``gromp/peg-insertion/expert-v0``.
        env: the (unwrapped or wrapped) environment the data came from; its spec and spaces
            go into the dataset metadata.
        gromp_meta: GrOMP-specific metadata (stored under the ``"gromp"`` key, with
            ``schema_version``, ``episode_digests`` (one :func:`episode_digest` per episode)
            and ``array_digests`` (per episode, :func:`array_digests`, verified on read)).
        description: human-readable dataset description.
        overwrite: replace an existing dataset at the destination.

    Returns:
        The dataset folder.
    """
    import minari

    target = root / dataset_id
    if target.exists() and not overwrite:
        raise FileExistsError(
            f"dataset {dataset_id!r} already exists at {target}; pass overwrite=True "
            "(--overwrite) to replace it"
        )
    build_root = store.build_dir()
    entries = store.entries
    with _minari_root(build_root), warnings.catch_warnings():
        # Minari nags about optional provenance fields (permalink, e-mail, eval env); our
        # provenance lives in the "gromp" metadata block instead.
        warnings.filterwarnings("ignore", message=r"`(code_permalink|author_email|eval_env)`")
        ds = minari.create_dataset_from_buffers(
            dataset_id=dataset_id,
            buffer=[],
            env=_serializable_spec(env),
            observation_space=env.observation_space,
            action_space=env.action_space,
            algorithm_name=f"{gromp_meta['expert_name']}-v{gromp_meta['expert_version']}",
            author="gromp-gym",
            description=description,
            jpeg_encoding=False,  # lossless: tactile images and all arrays round-trip exactly
        )
        storage = ds.storage
        digests: list[str] = []
        per_array: list[dict[str, str]] = []

        def buffers() -> Iterator[Any]:
            for i, (arrays, entry) in enumerate(store.iter_episodes()):
                digests.append(episode_digest(arrays))
                per_array.append(array_digests(arrays))
                yield _episode_buffer(i, arrays, int(entry["env_seed"]))

        storage.update_episodes(buffers())
        storage.update_episode_metadata(
            (
                {
                    "attempt": int(e["attempt"]),
                    "expert_seed": int(e["expert_seed"]),
                    "is_success": bool(e["is_success"]),
                }
                for e in entries
            ),
            range(len(entries)),
        )
        storage.update_metadata(
            {
                "gromp": {
                    **gromp_meta,
                    "schema_version": SCHEMA_VERSION,
                    "episode_digests": digests,
                    "array_digests": per_array,
                }
            }
        )
    built = build_root / dataset_id
    # Copy Minari namespace markers that do not exist yet at the destination.
    rel_parts = Path(dataset_id).parts[:-1]
    for depth in range(1, len(rel_parts) + 1):
        rel = Path(*rel_parts[:depth])
        src = build_root / rel / "namespace_metadata.json"
        dst = root / rel / "namespace_metadata.json"
        if src.exists() and not dst.exists():
            dst.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(dst, src.read_bytes())
    target.parent.mkdir(parents=True, exist_ok=True)
    if target.exists():
        trash = target.parent / f".{target.name}.old-{os.getpid()}"
        os.replace(target, trash)
        os.replace(built, target)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        os.replace(built, target)
    return target
