"""Collect demonstration datasets with the scripted experts.

Command line::

    python -m gromp_envs.data.collect --task peg --episodes 100 --seed 0 \
        [--data-dir D] [--tactile-rgb] [--tactile flow|direct] [--style clean|kinesthetic] \
        [--realism ideal|lab|field] [--kind demos|inhand] [--resume | --overwrite]

Demonstrations (``--kind demos``, the default) go to a Minari dataset
``gromp/<task-slug>/expert-v0`` (``expert-rgb-v0`` with ``--tactile-rgb``) under the datasets
root: ``--data-dir`` if given, else ``$MINARI_DATASETS_PATH``, else ``~/.minari/datasets``
(Minari's default, so ``minari.load_dataset`` finds it). In this repository use
``--data-dir datasets`` (gitignored). ``--kind inhand`` writes the tactile in-hand pose dataset
(see :mod:`gromp_envs.data.inhand`). ``--realism lab`` (or ``field``) records at that rung of
the realism ladder (:mod:`gromp_envs.core.realism`); its default id carries the rung
(``gromp/<task-slug>/expert-lab-v0``, ``gromp/inhand/<task-slug>-lab-v0.npz``) so that it never
meets the ideal dataset.

Seeding: attempt ``k`` of a run with base seed ``s`` resets the env and the expert with seeds
drawn from ``numpy.random.SeedSequence(s, spawn_key=(k,))``. Only successful attempts
(``info["is_success"]`` true at the episode's end) become demonstrations; failed attempts are
counted, recorded in the metadata, and the next attempt follows. The same base seed therefore
always gives the same dataset, whether collected in one run or resumed after an interruption.

Writing is atomic: episodes accumulate in a hidden partial store and the dataset appears under
its id only when all episodes are done (see :mod:`gromp_envs.data.writer`). Two collections of
the same dataset id never run at once: the second waits on a file lock
(:func:`~gromp_envs.data.writer.collection_lock`) and then finds the first one's dataset.

Identity: the metadata records what the dataset is (:class:`~gromp_envs.data.schema.
DatasetIdentity`: task, env id, base seed, number of episodes, tactile mode, raw gel images or
not, expert style and version, judge version, env keyword arguments, the env's physics digest)
and a SHA-256 digest of every episode; readers given an expected identity refuse a dataset that
differs.

The command line is :mod:`gromp_envs.data.collect_cli` (``main`` here runs it).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gromp_envs.data.schema import (
    EXPERT_STYLES,
    INFO_SHAPES,
    OBS_SHAPES,
    SCHEMA_VERSION,
    DatasetIdentity,
    check_dataset_id,
    check_episode_arrays,
    get_task,
    resolve_data_dir,
    split_env_id,
)
from gromp_envs.data.writer import PartialStore, collection_lock, partial_dir, publish_dataset

ExpertFactory = Callable[[Any], Any]


def rung_of(env_kwargs: Mapping[str, Any] | None) -> str:
    """The realism ``env_kwargs`` ask for, as it goes into a default dataset id: the rung's
    name (``"ideal"`` when none is named), ``"lab-custom"`` for a rung changed by realism
    keywords, ``"custom"`` for a :class:`~gromp_envs.core.realism.Realism` of no rung.

    Raises:
        ValueError, TypeError: as :func:`~gromp_envs.core.realism.resolve_realism`.
    """
    from gromp_envs.core.realism import REALISM_KEYS, resolve_realism

    kwargs = dict(env_kwargs or {})
    overrides = {k: v for k, v in kwargs.items() if k in REALISM_KEYS}
    name, _ = resolve_realism(kwargs.get("realism", "ideal"), overrides)
    return name.replace("+", "-custom")


def judge_version() -> int:
    """Version of the success test of the installed envs (``gromp_envs.core.base.JUDGE_VERSION``;
    1 for installations from before the gated judge, which had no version number)."""
    from gromp_envs.core import base

    return int(getattr(base, "JUDGE_VERSION", 1))


def check_count(name: str, value: Any, minimum: int = 1) -> int:
    """``value`` as an int, refused unless it is an integer (not a bool) ``>= minimum``."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")
    return int(value)


def attempt_seeds(base_seed: int, attempt: int) -> tuple[int, int]:
    """``(env_seed, expert_seed)`` for attempt ``attempt`` of a run with ``base_seed``."""
    if not isinstance(base_seed, int | np.integer) or base_seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {base_seed!r}")
    if attempt < 0:
        raise ValueError(f"attempt must be >= 0, got {attempt}")
    state = np.random.SeedSequence(int(base_seed), spawn_key=(int(attempt),)).generate_state(2)
    return int(state[0]), int(state[1])


def record_episode(
    env, policy, env_seed: int, policy_seed: int, *, tactile_rgb: bool = False
) -> tuple[dict[str, np.ndarray], bool]:
    """Run one episode of ``policy`` in ``env`` and return its arrays and success.

    The arrays use the stored layout (``obs/<key>`` and ``info/<key>`` with ``T + 1`` rows,
    ``action``, ``reward``, ``terminated``, ``truncated`` with ``T`` rows).
    """
    obs, info = env.reset(seed=env_seed)
    policy.reset(seed=policy_seed)
    obs_keys = ["proprio", "shear"] + (["tactile_rgb"] if tactile_rgb else [])
    cols: dict[str, list] = {f"obs/{k}": [] for k in obs_keys}
    cols.update({f"info/{k}": [] for k in INFO_SHAPES})
    for k in ("action", "reward", "terminated", "truncated"):
        cols[k] = []

    def push(o: Mapping[str, Any], inf: Mapping[str, Any]) -> None:
        for k in obs_keys:
            cols[f"obs/{k}"].append(np.array(o[k], copy=True))
        for k in INFO_SHAPES:
            cols[f"info/{k}"].append(np.array(inf[k], copy=True))

    push(obs, info)
    spec = getattr(env, "spec", None)
    limit = (spec.max_episode_steps if spec is not None else None) or 100_000
    episode_start = True
    for _ in range(limit):
        action, _state = policy.predict(obs, episode_start=episode_start, deterministic=False)
        episode_start = False
        action = np.asarray(action, dtype=np.float32).reshape(9)
        obs, reward, terminated, truncated, info = env.step(action)
        cols["action"].append(action)
        cols["reward"].append(float(reward))
        cols["terminated"].append(bool(terminated))
        cols["truncated"].append(bool(truncated))
        push(obs, info)
        if terminated or truncated:
            break
    dtypes = {"obs/proprio": np.float32, "obs/shear": np.float32, "obs/tactile_rgb": np.uint8}
    dtypes.update({f"info/{k}": np.float64 for k in INFO_SHAPES if k != "is_success"})
    dtypes.update({"info/is_success": bool, "action": np.float32, "reward": np.float64})
    dtypes.update({"terminated": bool, "truncated": bool})
    arrays = {k: np.asarray(v, dtype=dtypes[k]) for k, v in cols.items()}
    check_episode_arrays(arrays, source="recorded episode", tactile_rgb=tactile_rgb)
    return arrays, bool(arrays["info/is_success"][-1])


@dataclass(frozen=True)
class CollectionSummary:
    """Outcome of a collection run (printed by the CLI)."""

    dataset_id: str
    path: str
    episodes: int
    attempts: int
    failed_attempts: int
    mean_length: float
    std_length: float
    seconds: float
    size_bytes: int

    def format(self) -> str:
        return (
            f"{self.dataset_id}: {self.episodes} demos from {self.attempts} attempts "
            f"({self.failed_attempts} failed), length {self.mean_length:.1f} +- "
            f"{self.std_length:.1f} steps, {self.seconds:.1f} s, "
            f"{self.size_bytes / 2**20:.1f} MiB at {self.path}"
        )


def _dir_size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def physics_digest(env) -> str | None:
    """``env.unwrapped.physics_digest`` (see :class:`gromp_envs.core.base.GrompEnv`), or
    ``None`` for an env that has none."""
    digest = getattr(env.unwrapped, "physics_digest", None)
    return None if digest is None else str(digest)


def make_styled_expert(env, style: str = "clean") -> Any:
    """``gromp_envs.experts.make_expert(env, style=style)``; ``"clean"`` is the default expert.

    Raises:
        ValueError: an unknown style, or a style this installation's experts do not offer.
    """
    from gromp_envs.experts import make_expert

    if style not in EXPERT_STYLES:
        raise ValueError(f"unknown expert style {style!r}; choose from {list(EXPERT_STYLES)}")
    if style == "clean":
        return make_expert(env)
    try:
        return make_expert(env, style=style)
    except TypeError as err:
        raise ValueError(
            f"expert style {style!r} is not available in this installation "
            f"(make_expert has no style keyword: {err})"
        ) from None


def collect_demos(
    task: str,
    n_episodes: int,
    seed: int = 0,
    *,
    data_dir: str | Path | None = None,
    dataset_id: str | None = None,
    tactile_rgb: bool = False,
    style: str = "clean",
    resume: bool = False,
    overwrite: bool = False,
    env_kwargs: Mapping[str, Any] | None = None,
    expert_factory: ExpertFactory | None = None,
    max_attempts: int | None = None,
    progress: bool = True,
) -> CollectionSummary:
    """Collect ``n_episodes`` successful expert demonstrations into a Minari dataset.

    Args:
        task: short task name (``peg``, ``nut``, ``usb``, ``battery``) or a Gymnasium env id.
        n_episodes: number of successful demonstrations to keep.
        seed: base seed; per-attempt seeds come from :func:`attempt_seeds`.
        data_dir: datasets root (see :func:`~gromp_envs.data.schema.resolve_data_dir`).
        dataset_id: Minari id; defaults to ``gromp/<slug>/expert[-rgb]-v0`` for known tasks.
        tactile_rgb: also record the raw gel images (env built with ``obs_tactile_rgb=True``).
        style: expert style, ``"clean"`` (default) or ``"kinesthetic"`` (see
            :func:`make_styled_expert`); recorded in the metadata. With ``expert_factory`` it
            is only recorded.
        resume: continue an interrupted collection with the same settings.
        overwrite: discard an interrupted collection and replace an existing dataset.
        env_kwargs: extra keyword arguments for ``gym.make``.
        expert_factory: ``env -> policy``; defaults to :func:`gromp_envs.experts.make_expert`.
        max_attempts: give up (``RuntimeError``) after this many attempts in total; default
            ``2 * n_episodes + 20``.
        progress: show a tqdm progress bar.

    The collection holds :func:`~gromp_envs.data.writer.collection_lock` on ``dataset_id``
    from the existence check to the publication, so concurrent collectors of one dataset run
    one after the other.

    Raises:
        FileExistsError: the dataset or an unfinished collection exists and neither
            ``resume`` nor ``overwrite`` was given.
        RuntimeError: the expert failed too often.
    """
    check_count("n_episodes", n_episodes)
    attempt_seeds(seed, 0)  # a bad seed is refused before anything is written
    if resume and overwrite:
        raise ValueError("resume and overwrite are mutually exclusive")
    if style not in EXPERT_STYLES:
        raise ValueError(f"unknown expert style {style!r}; choose from {list(EXPERT_STYLES)}")
    if dataset_id is not None:
        check_dataset_id(dataset_id)
    try:
        info = get_task(task)
        env_id, task_name = info.env_id, info.name
        dataset_id = dataset_id or info.dataset_id(tactile_rgb, rung=rung_of(env_kwargs))
    except ValueError:
        env_id = task_name = task
        split_env_id(env_id)
        if dataset_id is None:
            raise ValueError(f"{task!r} is not a known task; pass dataset_id") from None
    if env_id.startswith("gromp_envs/"):
        import gromp_envs  # noqa: F401
    root = resolve_data_dir(data_dir)
    with collection_lock(root, dataset_id, announce=progress):
        return _collect_locked(
            root,
            dataset_id,
            env_id,
            task_name,
            n_episodes,
            seed,
            tactile_rgb=tactile_rgb,
            style=style,
            resume=resume,
            overwrite=overwrite,
            env_kwargs=env_kwargs,
            expert_factory=expert_factory,
            max_attempts=max_attempts,
            progress=progress,
        )


def _collect_locked(
    root: Path,
    dataset_id: str,
    env_id: str,
    task_name: str,
    n_episodes: int,
    seed: int,
    *,
    tactile_rgb: bool,
    style: str,
    resume: bool,
    overwrite: bool,
    env_kwargs: Mapping[str, Any] | None,
    expert_factory: ExpertFactory | None,
    max_attempts: int | None,
    progress: bool,
) -> CollectionSummary:
    import gymnasium as gym

    target = root / dataset_id
    if target.exists() and not overwrite:
        raise FileExistsError(
            f"dataset {dataset_id!r} already exists at {target}; pass --overwrite to replace it "
            "(or choose another --data-dir)"
        )
    kwargs = dict(env_kwargs or {})
    if tactile_rgb:
        kwargs["obs_tactile_rgb"] = True
    env = gym.make(env_id, **kwargs)
    try:
        if expert_factory is None:
            policy = make_styled_expert(env, style)
        else:
            policy = expert_factory(env)
        expert_name = str(getattr(policy, "name", type(policy).__name__))
        expert_version = int(getattr(policy, "version", 0))
        identity = DatasetIdentity(
            task=task_name,
            env_id=env_id,
            seed=int(seed),
            n_episodes=int(n_episodes),
            tactile=getattr(env.unwrapped, "tactile_mode", kwargs.get("tactile")),
            tactile_rgb=bool(tactile_rgb),
            style=style,
            judge_version=judge_version(),
            expert=f"{expert_name}-v{expert_version}",
            env_kwargs=json.loads(json.dumps(kwargs, sort_keys=True)),
            physics_digest=physics_digest(env),
            realism=str(getattr(env.unwrapped, "realism_name", "ideal")),
        )
        config = {
            "kind": "demos",
            "schema_version": SCHEMA_VERSION,
            "dataset_id": dataset_id,
            "env_id": env_id,
            "env_kwargs": kwargs,
            "base_seed": int(seed),
            "n_episodes": int(n_episodes),
            "tactile_rgb": bool(tactile_rgb),
            "expert_name": expert_name,
            "expert_version": expert_version,
            "expert_style": style,
            "tactile": identity.tactile,
            "judge_version": identity.judge_version,
            "physics_digest": identity.physics_digest,
            "realism": identity.realism,
        }
        store = PartialStore(
            partial_dir(root, dataset_id), config, resume=resume, overwrite=overwrite
        )
        limit = max_attempts if max_attempts is not None else 2 * n_episodes + 20
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(
                total=n_episodes,
                initial=min(store.n_episodes, n_episodes),
                desc=dataset_id,
                unit="demo",
            )
        try:
            while store.n_episodes < n_episodes:
                attempt = store.next_attempt
                if attempt >= limit:
                    raise RuntimeError(
                        f"expert {expert_name} reached only {store.n_episodes}/{n_episodes} "
                        f"successes in {attempt} attempts on {env_id}; partial store kept at "
                        f"{store.path}"
                    )
                env_seed, expert_seed = attempt_seeds(seed, attempt)
                arrays, ok = record_episode(
                    env, policy, env_seed, expert_seed, tactile_rgb=tactile_rgb
                )
                entry = {
                    "attempt": attempt,
                    "env_seed": env_seed,
                    "expert_seed": expert_seed,
                    "steps": int(arrays["action"].shape[0]),
                    "is_success": ok,
                }
                if ok:
                    store.add_episode(arrays, entry)
                    if bar is not None:
                        bar.update(1)
                else:
                    store.add_failure(entry)
                if bar is not None:
                    bar.set_postfix(failed=len(store.failures))
        finally:
            if bar is not None:
                bar.close()
        entries = store.entries[:n_episodes]
        if len(entries) != store.n_episodes:  # resumed with a smaller n_episodes
            raise ValueError(
                f"the partial store holds {store.n_episodes} episodes, more than the "
                f"{n_episodes} requested; rerun with --episodes {store.n_episodes} or --overwrite"
            )
        lengths = np.array([e["steps"] for e in entries], dtype=float)
        seconds = store.seconds
        gromp_meta = {
            **identity.to_meta(),
            "kind": "demos",
            "env_id": env_id,
            "env_version": split_env_id(env_id)[1],
            "env_kwargs": kwargs,
            "base_seed": int(seed),
            "episode_seeds": [int(e["env_seed"]) for e in entries],
            "expert_seeds": [int(e["expert_seed"]) for e in entries],
            "attempts": store.next_attempt,
            "failed_attempts": [int(f["attempt"]) for f in store.failures],
            "expert_name": expert_name,
            "expert_version": expert_version,
            "tactile_rgb": bool(tactile_rgb),
            "obs_shapes": {
                k: list(OBS_SHAPES[k])
                for k in (["proprio", "shear"] + (["tactile_rgb"] if tactile_rgb else []))
            },
            "collection_seconds": seconds,
            "gromp_envs_version": _package_version(),
        }
        description = (
            f"{n_episodes} successful scripted-expert demonstrations ({expert_name} "
            f"v{expert_version}, style {style}, judge v{identity.judge_version}, tactile "
            f"{identity.tactile}, seed {seed}) on {env_id}; observations proprio/shear"
            f"{'/tactile_rgb' if tactile_rgb else ''}, actions = absolute tool pose (pose9), "
            "ground-truth T_so/T_st/T_to/inhand_se2/is_success in infos."
        )
        path = publish_dataset(
            store,
            root,
            dataset_id,
            env,
            gromp_meta=gromp_meta,
            description=description,
            overwrite=overwrite,
        )
        store.remove()
    finally:
        env.close()
    return CollectionSummary(
        dataset_id=dataset_id,
        path=str(path),
        episodes=len(entries),
        attempts=int(gromp_meta["attempts"]),
        failed_attempts=len(gromp_meta["failed_attempts"]),
        mean_length=float(lengths.mean()),
        std_length=float(lengths.std()),
        seconds=float(seconds),
        size_bytes=_dir_size(path),
    )


def _package_version() -> str:
    try:
        from importlib.metadata import version

        return version("gromp-gym")
    except Exception:  # not installed as a distribution (plain checkout)
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    """The command line's parser (:mod:`gromp_envs.data.collect_cli`)."""
    from gromp_envs.data.collect_cli import build_parser as _build

    return _build()


def main(argv: list[str] | None = None) -> int:
    """Command line (``gromp-collect``, :mod:`gromp_envs.data.collect_cli`); returns the exit
    status (2 with one line on stderr for a user error, 130 when interrupted; finished episodes
    are kept for ``--resume``)."""
    from gromp_envs.data.collect_cli import main as _main

    return _main(argv)


def summary_dict(summary: CollectionSummary) -> dict[str, Any]:
    """Plain-dict view of a summary (for JSON logs)."""
    return asdict(summary)


if __name__ == "__main__":
    sys.exit(main())
