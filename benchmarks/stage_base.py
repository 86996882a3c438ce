"""What every stage of the sweep shares: derived seeds, file digests, the physics digest of a
task's env, the realism keywords, progress reporting and the worker's thread count.

:mod:`benchmarks.pipeline` re-exports every public name.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .config import TASK_ENV_IDS, SweepConfig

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


def data_root(data_dir: str | os.PathLike) -> Path:
    """The datasets root of ``data_dir`` (``gromp_envs.data.resolve_data_dir``)."""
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


def weights_digest(module: Any) -> str:
    """16 hex digits of a torch module's ``state_dict`` (names and float64 values, on the CPU):
    what a result that ran a trained policy records of it."""
    import torch

    h = hashlib.sha256()
    for name, tensor in sorted(module.state_dict().items()):
        h.update(name.encode())
        h.update(tensor.detach().to("cpu", torch.float64).numpy().tobytes())
    return h.hexdigest()[:16]


def realism_kwargs(config: SweepConfig) -> dict[str, Any]:
    """The ``gym.make`` keyword of the sweep's realism rung (none at ``"ideal"``, the default,
    so that ideal envs are made exactly as before the ladder existed)."""
    return {} if config.realism == "ideal" else {"realism": config.realism}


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
